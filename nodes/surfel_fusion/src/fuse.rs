//! Fusion and cleaning (ElasticFusion's `data.vert`, `update.vert`, `copy_unstable.vert`),
//! with every gate a fraction of the depth.
//!
//! - **Association**: a pixel looks for model surfels whose centres project within ±1
//!   pixel; a candidate is accepted when the along-ray distance is under `depth_gate` of
//!   the depth and the normals agree (or the model normal is grazing); of the accepted,
//!   the one nearest to the pixel's ray wins. A surfel takes at most one pixel per frame
//!   (the nearest to its centre): the others that chose it are dropped, so that a surface
//!   seen from closer does not grow a second layer.
//! - **Update**: confidence-weighted averages of position, colour and normal, and the
//!   radius when the new one is not much larger; the confidence adds up.
//! - **New surfels** where nothing was accepted; they are unstable (below the confidence
//!   threshold) and tracking ignores them until confirmed.
//! - **Cleaning**: unstable surfels not seen for `unstable_age` frames go; a surfel that
//!   the current depth sees *through* (most of its 3×3 neighbourhood measures more than
//!   `free_space_gate` of the depth behind it, for a face-on surfel) goes. A specular
//!   depth spike thus leaves nothing: in front of the surface it is seen through by the
//!   next frames, behind it it is never confirmed.

use metriscope_camera::Camera;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::frame::{FramePyramid, valid3};
use crate::map::{Surfel, SurfelMap};
use crate::predict::centre_index;

/// Fusion settings (fractions of the depth, radians, frames).
#[derive(Debug, Clone, PartialEq)]
pub struct FuseConfig {
    /// Along-ray distance gate, fraction of the depth (ElasticFusion: 0.05 m at ~1.5 m).
    pub depth_gate: f32,
    /// Normal gate (rad), applied unless the model normal is grazing (|n_z| < 0.75).
    pub normal_gate: f32,
    /// Confidence from which a surfel is stable (ElasticFusion: 10).
    pub confidence_threshold: f32,
    /// An unstable surfel not seen for this many frames is removed (ElasticFusion: 20).
    pub unstable_age: u32,
    /// A surfel not seen for this many frames is inactive (ElasticFusion: 200).
    pub time_window: u32,
    /// Free-space violation: the measured depth lies this fraction of the depth behind.
    pub free_space_gate: f32,
}

impl Default for FuseConfig {
    fn default() -> Self {
        Self {
            depth_gate: 0.03,
            normal_gate: 0.5,
            confidence_threshold: 10.0,
            unstable_age: 20,
            time_window: 200,
            free_space_gate: 0.05,
        }
    }
}

/// What fusing one frame did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuseStats {
    /// Surfels updated by a pixel, and pixels dropped because their surfel had a better one.
    pub updated: usize,
    pub duplicates_dropped: usize,
    pub created: usize,
    /// New surfels that did not fit in the map.
    pub dropped_full: usize,
    pub evicted: usize,
    pub removed_unstable: usize,
    pub removed_free_space: usize,
}

/// ElasticFusion's radial confidence of each pixel, exp(−(d/d_max)²/0.72): d the distance
/// from the principal point, d_max the half diagonal (its 400 px is 640×480's).
pub(crate) fn radial_confidence(cam: &Camera) -> Vec<f32> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let dmax2 = ((w * w + h * h) as f64) / 4.0;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let d2 = (x as f64 - cam.cx).powi(2) + (y as f64 - cam.cy).powi(2);
            out.push((-(d2 / dmax2) / 0.72).exp() as f32);
        }
    }
    out
}

/// Whether a surfel is in the active window at frame `now`.
#[inline]
pub(crate) fn is_active(s: &Surfel, now: u32, window: u32) -> bool {
    now.saturating_sub(s.last_update) <= window
}

/// Fuses the frame seen at `camera_in_map` at time `now`; `weight` is the frame's motion
/// weighting (ElasticFusion: 1 when still, down to 0.5 when fast).
#[allow(clippy::too_many_arguments)]
pub(crate) fn fuse(
    map: &mut SurfelMap,
    frame: &FramePyramid,
    rgb: &[u8],
    rays: &[(f32, f32)],
    radial: &[f32],
    camera_in_map: &Isometry3<f64>,
    now: u32,
    weight: f32,
    cfg: &FuseConfig,
) -> FuseStats {
    let level = &frame.levels[0];
    let cam: &Camera = &level.cam;
    let (w, h) = (level.width, level.height);
    let mut stats = FuseStats::default();
    let index = centre_index(
        map.surfels(),
        |s| is_active(s, now, cfg.time_window),
        cam,
        rays,
        camera_in_map,
    );
    let f = ((cam.fx + cam.fy) * 0.5) as f32;
    let cos_gate = cfg.normal_gate.cos();
    // Per pixel: the accepted surfel (index into the map) and its ray distance; per
    // centre-index pixel: the best pixel that chose its surfel.
    let mut chosen: Vec<(u32, f32)> = vec![(u32::MAX, f32::INFINITY); w * h];
    let mut best_for: Vec<(u32, f32)> = vec![(u32::MAX, f32::INFINITY); w * h];
    let mut new_pixels = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (p, n) = (&level.vertex[i], &level.normal[i]);
            if !(valid3(p) && valid3(n)) {
                continue;
            }
            let (rx, ry) = rays[i];
            let ray_len = (rx * rx + ry * ry + 1.0).sqrt();
            let dir = [rx / ray_len, ry / ray_len, 1.0 / ray_len];
            let z = p[2];
            let mut best: Option<(usize, f32)> = None;
            for dy in -1i64..=1 {
                let yy = y as i64 + dy;
                if yy < 0 || yy >= h as i64 {
                    continue;
                }
                for dx in -1i64..=1 {
                    let xx = x as i64 + dx;
                    if xx < 0 || xx >= w as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if index.id[j] == u32::MAX {
                        continue;
                    }
                    let (sp, sn) = (&index.position[j], &index.normal[j]);
                    if (sp[2] - z).abs() * ray_len >= cfg.depth_gate * z {
                        continue;
                    }
                    let agree = sn[0] * n[0] + sn[1] * n[1] + sn[2] * n[2];
                    if sn[2].abs() >= 0.75 && agree < cos_gate {
                        continue;
                    }
                    // Distance of the centre from the pixel's ray.
                    let along = sp[0] * dir[0] + sp[1] * dir[1] + sp[2] * dir[2];
                    let d2 = sp[0] * sp[0] + sp[1] * sp[1] + sp[2] * sp[2] - along * along;
                    if best.is_none_or(|(_, b)| d2 < b) {
                        best = Some((j, d2));
                    }
                }
            }
            match best {
                Some((j, d2)) => {
                    chosen[i] = (j as u32, d2);
                    if d2 < best_for[j].1 {
                        best_for[j] = (i as u32, d2);
                    }
                }
                None => new_pixels.push(i),
            }
        }
    }
    let to_map = camera_in_map.cast::<f32>();
    let rot = to_map.rotation.to_rotation_matrix();
    let observation = |i: usize| -> (Point3<f32>, Vector3<f32>, [u8; 3], f32, f32) {
        let p = level.vertex[i];
        let n = level.normal[i];
        let conf = radial[i] * weight;
        let r = std::f32::consts::SQRT_2 * p[2] / f;
        let radius = (r / n[2].abs().max(1e-3)).min(2.0 * r);
        let c = [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]];
        (
            to_map * Point3::new(p[0], p[1], p[2]),
            rot * Vector3::new(n[0], n[1], n[2]),
            c,
            radius,
            conf,
        )
    };
    let mut seen_now = vec![false; map.len()];
    let surfels = map.surfels_mut();
    for i in 0..w * h {
        let (j, _) = chosen[i];
        if j == u32::MAX {
            continue;
        }
        if best_for[j as usize].0 != i as u32 {
            stats.duplicates_dropped += 1;
            continue;
        }
        let k = index.id[j as usize] as usize;
        let (pos, nrm, col, radius, a) = observation(i);
        let s = &mut surfels[k];
        if radius < 1.5 * s.radius {
            let c = s.confidence;
            let t = c + a;
            s.position = Point3::from((s.position.coords * c + pos.coords * a) / t);
            let mut nn = s.normal * c + nrm * a;
            let len = nn.norm();
            if len > 1e-6 {
                nn /= len;
                s.normal = nn;
            }
            for ch in 0..3 {
                s.color[ch] =
                    ((f32::from(s.color[ch]) * c + f32::from(col[ch]) * a) / t).round() as u8;
            }
            s.radius = (s.radius * c + radius * a) / t;
        }
        s.confidence += a;
        s.last_update = now;
        seen_now[k] = true;
        stats.updated += 1;
    }
    // Cleaning, before new surfels are added (they are all "seen now").
    let mut keep = vec![true; map.len()];
    for j in 0..w * h {
        let k = index.id[j];
        if k == u32::MAX || seen_now[k as usize] {
            continue;
        }
        let sp = index.position[j];
        if index.normal[j][2].abs() <= 0.85 {
            continue;
        }
        let (x, y) = (j % w, j / w);
        let mut behind = 0;
        for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
            for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                let z = level.vertex[yy * w + xx][2];
                if z.is_finite() && z > sp[2] * (1.0 + cfg.free_space_gate) {
                    behind += 1;
                }
            }
        }
        if behind >= 5 {
            keep[k as usize] = false;
            stats.removed_free_space += 1;
        }
    }
    for (k, s) in map.surfels().iter().enumerate() {
        if keep[k]
            && s.confidence < cfg.confidence_threshold
            && now.saturating_sub(s.last_update) > cfg.unstable_age
        {
            keep[k] = false;
            stats.removed_unstable += 1;
        }
    }
    map.retain(&keep);
    stats.evicted = map.make_room(
        new_pixels.len(),
        now,
        cfg.confidence_threshold,
        cfg.time_window,
    );
    for &i in &new_pixels {
        let (position, normal, color, radius, confidence) = observation(i);
        let ok = map.push(Surfel {
            position,
            normal,
            color,
            radius,
            confidence,
            init_time: now,
            last_update: now,
        });
        if ok {
            stats.created += 1;
        } else {
            stats.dropped_full += 1;
        }
    }
    stats
}
