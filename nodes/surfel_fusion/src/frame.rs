//! A depth frame as fusion and tracking use it: per pyramid level the camera, the unit
//! rays, grey levels, and vertex and normal maps in the camera frame.
//!
//! Normals come from a depth-relative bilateral filter of the depth (ElasticFusion takes
//! normals and radii from its filtered depth, positions from the raw one); its range
//! sigma is a fraction of the depth, not ElasticFusion's 30 mm, which is the whole depth
//! of an endoscopic scene.

use std::sync::Arc;

use metriscope_camera::Camera;
use nalgebra::{Point3, Vector3};

pub(crate) type Rays = Arc<Vec<(f32, f32)>>;

/// Unit-depth rays of every pixel (NaN where undistortion fails).
pub(crate) fn rays(cam: &Camera) -> Rays {
    let mut r = Vec::with_capacity(cam.width as usize * cam.height as usize);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let (x, y) = cam.ray(f64::from(u), f64::from(v));
            r.push((x as f32, y as f32));
        }
    }
    Arc::new(r)
}

/// An invalid vertex or normal.
pub(crate) const NONE3: [f32; 3] = [f32::NAN; 3];

#[inline]
pub(crate) fn valid3(v: &[f32; 3]) -> bool {
    v[2].is_finite()
}

#[inline]
pub(crate) fn p3(v: &[f32; 3]) -> Point3<f64> {
    Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

#[inline]
pub(crate) fn v3(v: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
}

/// One pyramid level (camera frame, metres).
#[derive(Debug, Clone)]
pub(crate) struct Level {
    pub cam: Camera,
    pub width: usize,
    pub height: usize,
    pub gray: Vec<f32>,
    pub vertex: Vec<[f32; 3]>,
    pub normal: Vec<[f32; 3]>,
}

impl Level {
    /// Bilinear grey value and gradient at (u, v); None unless all four pixels have a
    /// valid vertex (no interpolation across holes or the image border).
    #[inline]
    pub fn gray_at(&self, u: f64, v: f64) -> Option<(f64, f64, f64)> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let w = self.width;
        let i = y0 * w + x0;
        for j in [i, i + 1, i + w, i + w + 1] {
            if !valid3(&self.vertex[j]) {
                return None;
            }
        }
        let (a, b) = (u - x0 as f64, v - y0 as f64);
        let g = |j: usize| f64::from(self.gray[j]);
        let (p00, p10, p01, p11) = (g(i), g(i + 1), g(i + w), g(i + w + 1));
        let val = (p00 * (1.0 - a) + p10 * a) * (1.0 - b) + (p01 * (1.0 - a) + p11 * a) * b;
        let du = (p10 - p00) * (1.0 - b) + (p11 - p01) * b;
        let dv = (p01 - p00) * (1.0 - a) + (p11 - p10) * a;
        Some((val, du, dv))
    }

    /// The nearest pixel to (u, v), if inside.
    #[inline]
    pub fn pixel(&self, u: f64, v: f64) -> Option<usize> {
        let (x, y) = ((u + 0.5).floor(), (v + 0.5).floor());
        if x < 0.0 || y < 0.0 || x >= self.width as f64 || y >= self.height as f64 {
            return None;
        }
        Some(y as usize * self.width + x as usize)
    }

    /// The next coarser level: 2×2 blocks; a vertex is the mean of the block's valid
    /// vertices when they agree within `agree` of their depth (else none), a normal the
    /// normalised mean, grey the mean.
    pub fn downsampled(&self, agree: f32) -> Level {
        let cam = self.cam.binned(2);
        let (w, h) = (cam.width as usize, cam.height as usize);
        let n = w * h;
        let mut gray = vec![0f32; n];
        let mut vertex = vec![NONE3; n];
        let mut normal = vec![NONE3; n];
        for y in 0..h {
            for x in 0..w {
                let o = y * w + x;
                let idx = [
                    2 * y * self.width + 2 * x,
                    2 * y * self.width + 2 * x + 1,
                    (2 * y + 1) * self.width + 2 * x,
                    (2 * y + 1) * self.width + 2 * x + 1,
                ];
                gray[o] = idx.iter().map(|&i| self.gray[i]).sum::<f32>() / 4.0;
                let mut good = [0usize; 4];
                let mut k = 0;
                let (mut zmin, mut zmax) = (f32::MAX, f32::MIN);
                for &i in &idx {
                    if valid3(&self.vertex[i]) && valid3(&self.normal[i]) {
                        good[k] = i;
                        k += 1;
                        zmin = zmin.min(self.vertex[i][2]);
                        zmax = zmax.max(self.vertex[i][2]);
                    }
                }
                if k < 2 || zmax - zmin > agree * zmin {
                    continue;
                }
                let kf = k as f32;
                let mut p = [0f32; 3];
                let mut nn = [0f32; 3];
                for &i in &good[..k] {
                    for c in 0..3 {
                        p[c] += self.vertex[i][c] / kf;
                        nn[c] += self.normal[i][c];
                    }
                }
                let len = (nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]).sqrt();
                if len < 1e-6 {
                    continue;
                }
                vertex[o] = p;
                normal[o] = [nn[0] / len, nn[1] / len, nn[2] / len];
            }
        }
        Level {
            cam,
            width: w,
            height: h,
            gray,
            vertex,
            normal,
        }
    }
}

/// Grey level (0…1) of an rgb8 pixel (Rec. 601 luma).
#[inline]
pub(crate) fn luma(rgb: &[u8]) -> f32 {
    (0.299 * f32::from(rgb[0]) + 0.587 * f32::from(rgb[1]) + 0.114 * f32::from(rgb[2])) / 255.0
}

/// Normals of a vertex map from central differences (one-sided at holes), facing the
/// camera; none where either direction has no neighbour or the neighbours jump by more
/// than `edge` of the depth (an occlusion edge is not a surface).
pub(crate) fn normals(vertex: &[[f32; 3]], w: usize, h: usize, edge: f32) -> Vec<[f32; 3]> {
    let mut out = vec![NONE3; w * h];
    let close = |a: &[f32; 3], b: &[f32; 3]| valid3(b) && (a[2] - b[2]).abs() <= edge * a[2];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let c = &vertex[i];
            if !valid3(c) {
                continue;
            }
            let pick = |a: Option<usize>, b: Option<usize>| -> Option<[f32; 3]> {
                let pa = a.map(|j| &vertex[j]).filter(|p| close(c, p));
                let pb = b.map(|j| &vertex[j]).filter(|p| close(c, p));
                match (pa, pb) {
                    (Some(p), Some(q)) => Some([q[0] - p[0], q[1] - p[1], q[2] - p[2]]),
                    (Some(p), None) => Some([c[0] - p[0], c[1] - p[1], c[2] - p[2]]),
                    (None, Some(q)) => Some([q[0] - c[0], q[1] - c[1], q[2] - c[2]]),
                    (None, None) => None,
                }
            };
            let dx = pick((x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1));
            let dy = pick((y > 0).then(|| i - w), (y + 1 < h).then(|| i + w));
            let (Some(a), Some(b)) = (dx, dy) else {
                continue;
            };
            let mut n = [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ];
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            // NaN-safe: a NaN length is not a normal either.
            if len.is_nan() || len <= 0.0 {
                continue;
            }
            // Face the camera (the point is at c, the camera at the origin).
            let s = if n[0] * c[0] + n[1] * c[1] + n[2] * c[2] > 0.0 {
                -1.0
            } else {
                1.0
            };
            for k in n.iter_mut() {
                *k *= s / len;
            }
            out[i] = n;
        }
    }
    out
}

/// Bilateral filter of a depth map over a (2·radius + 1)² window: spatial sigma
/// `sigma_px`, range sigma `sigma_rel` of the centre depth; invalid pixels neither
/// contribute nor get a value.
pub(crate) fn bilateral(
    depth: &[f32],
    w: usize,
    h: usize,
    radius: usize,
    sigma_px: f32,
    sigma_rel: f32,
) -> Vec<f32> {
    let r = radius as i64;
    let spatial: Vec<f32> = (-r..=r)
        .flat_map(|dy| (-r..=r).map(move |dx| ((dx * dx + dy * dy) as f32, dx, dy)))
        .map(|(d2, _, _)| (-0.5 * d2 / (sigma_px * sigma_px)).exp())
        .collect();
    let side = (2 * r + 1) as usize;
    let mut out = vec![f32::NAN; w * h];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let c = depth[(y as usize) * w + x as usize];
            if !c.is_finite() {
                continue;
            }
            let inv = 1.0 / (2.0 * (sigma_rel * c).powi(2));
            let (mut sum, mut wsum) = (0f32, 0f32);
            for dy in -r..=r {
                let yy = y + dy;
                if yy < 0 || yy >= h as i64 {
                    continue;
                }
                for dx in -r..=r {
                    let xx = x + dx;
                    if xx < 0 || xx >= w as i64 {
                        continue;
                    }
                    let d = depth[yy as usize * w + xx as usize];
                    if !d.is_finite() {
                        continue;
                    }
                    let k = spatial[((dy + r) as usize) * side + (dx + r) as usize]
                        * (-(d - c) * (d - c) * inv).exp();
                    sum += k * d;
                    wsum += k;
                }
            }
            out[(y as usize) * w + x as usize] = sum / wsum;
        }
    }
    out
}

/// Vertex map of a depth map through the rays (NaN depth → no vertex).
pub(crate) fn vertices(depth: &[f32], rays: &[(f32, f32)]) -> Vec<[f32; 3]> {
    depth
        .iter()
        .zip(rays)
        .map(|(&d, &(x, y))| {
            if d.is_finite() && x.is_finite() {
                [x * d, y * d, d]
            } else {
                NONE3
            }
        })
        .collect()
}

/// The input frame's pyramid: level 0 holds the raw depth's vertices with the filtered
/// depth's normals.
#[derive(Debug, Clone)]
pub(crate) struct FramePyramid {
    pub levels: Vec<Level>,
    /// Median of the valid depths (m): the scale of the scene.
    pub median_depth: f64,
}

/// Neighbour depth jump (fraction of the depth) above which two pixels are not one surface.
pub(crate) const EDGE_JUMP: f32 = 0.05;

impl FramePyramid {
    pub fn new(
        cam: &Camera,
        rays: &[(f32, f32)],
        rgb: &[u8],
        depth: &[f32],
        levels: usize,
    ) -> Self {
        let (w, h) = (cam.width as usize, cam.height as usize);
        // A 3×3 window (ElasticFusion: 13×13 at 640×480 for Kinect noise): the depth here
        // is network output, already smooth, or rendered.
        let filtered = bilateral(depth, w, h, 1, 1.0, 0.01);
        let smooth = vertices(&filtered, rays);
        let normal = normals(&smooth, w, h, EDGE_JUMP);
        let vertex = vertices(depth, rays);
        let gray = rgb.chunks_exact(3).map(luma).collect();
        let mut zs: Vec<f32> = depth.iter().copied().filter(|d| d.is_finite()).collect();
        let median_depth = if zs.is_empty() {
            f64::NAN
        } else {
            let m = zs.len() / 2;
            zs.select_nth_unstable_by(m, f32::total_cmp);
            f64::from(zs[m])
        };
        let mut out = vec![Level {
            cam: *cam,
            width: w,
            height: h,
            gray,
            vertex,
            normal,
        }];
        for _ in 1..levels {
            let next = out.last().map(|l| l.downsampled(EDGE_JUMP));
            out.extend(next);
        }
        Self {
            levels: out,
            median_depth,
        }
    }

    /// The frame with its depth scaled by `s` (vertices along their rays; normals and
    /// grey levels do not change).
    pub fn scale_depth(&mut self, s: f32) {
        for level in &mut self.levels {
            for v in &mut level.vertex {
                for c in v.iter_mut() {
                    *c *= s;
                }
            }
        }
        self.median_depth *= f64::from(s);
    }
}
