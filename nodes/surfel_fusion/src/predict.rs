//! Prediction: the model seen from a pose, by CPU splatting of surfel discs into an index
//! map at the working resolution (ElasticFusion renders the same with OpenGL).
//!
//! Each disc is rasterised over the pixels its radius covers; a pixel takes the depth
//! where its ray meets the disc's plane (not the centre's depth, which would make the
//! prediction a staircase of fronto-parallel tiles and bias point-to-plane ICP).
//!
//! Where discs overlap, a disc clearly in front (by more than `layer` of the depth) wins;
//! among discs of one layer the one whose centre is nearest to the pixel wins. A plain
//! z-buffer would pick the nearest of the 3–4 discs that overlap at each pixel, i.e. the
//! most negative of their depth errors: the prediction would sit about one noise σ in
//! front of the surface, and frame-to-model tracking on noisy depth would drift by it
//! every frame (measured: 0.1 mm after one frame at 0.1 % noise).

use metriscope_camera::Camera;
use nalgebra::{Isometry3, Point3};

use crate::frame::{Level, NONE3, luma};
use crate::map::Surfel;

/// The model rendered at a pose: vertex, normal (camera frame), grey, colour and the
/// surfel index of each pixel (`u32::MAX` = none).
#[derive(Debug, Clone)]
pub struct Prediction {
    pub(crate) level: Level,
    pub color: Vec<[u8; 3]>,
    pub id: Vec<u32>,
}

impl Prediction {
    /// z-depth (m) per pixel, NaN where the model shows nothing.
    pub fn depth(&self) -> Vec<f32> {
        self.level.vertex.iter().map(|v| v[2]).collect()
    }

    /// Pixels that show the model.
    pub fn coverage(&self) -> usize {
        self.id.iter().filter(|&&i| i != u32::MAX).count()
    }
}

/// The largest squared normalised radius (x² + y² of a unit-depth ray) inside the image,
/// with a margin. Points beyond it are not projected: a distortion polynomial can fold far
/// outside the image and map such a point back inside.
pub(crate) fn max_ray2(rays: &[(f32, f32)], w: usize, h: usize) -> f32 {
    let corners = [0, w - 1, (h - 1) * w, h * w - 1];
    let r2 = corners
        .iter()
        .map(|&i| rays[i].0 * rays[i].0 + rays[i].1 * rays[i].1)
        .filter(|r| r.is_finite())
        .fold(0f32, f32::max);
    r2 * 1.44
}

/// A surfel seen from a camera: its index, position and normal in the camera frame, and
/// the pixel its centre projects to.
struct Seen {
    k: usize,
    p: Point3<f32>,
    n: nalgebra::Vector3<f32>,
    u: f64,
    v: f64,
}

/// The surfels for which `include` holds that face `cam` at `camera_in_map`, in front of
/// it and within the image's field of view (with a margin), with their projections.
fn visible<'a>(
    surfels: &'a [Surfel],
    include: impl Fn(&Surfel) -> bool + 'a,
    cam: &'a Camera,
    rays: &[(f32, f32)],
    camera_in_map: &Isometry3<f64>,
) -> impl Iterator<Item = Seen> + 'a {
    let limit = max_ray2(rays, cam.width as usize, cam.height as usize);
    let to_cam = camera_in_map.inverse().cast::<f32>();
    let rot = to_cam.rotation.to_rotation_matrix();
    surfels.iter().enumerate().filter_map(move |(k, s)| {
        if !include(s) {
            return None;
        }
        let p = to_cam * s.position;
        if p.z <= 1e-4 || (p.x * p.x + p.y * p.y) > limit * p.z * p.z {
            return None;
        }
        let n = rot * s.normal;
        // Back-facing discs are the far side of a surface.
        if n.dot(&p.coords) >= 0.0 {
            return None;
        }
        let (u, v) = cam.project(&Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))?;
        Some(Seen { k, p, n, u, v })
    })
}

/// Renders the surfels for which `include` holds, seen by `cam` at `camera_in_map`.
pub fn render(
    surfels: &[Surfel],
    include: impl Fn(&Surfel) -> bool,
    cam: &Camera,
    rays: &[(f32, f32)],
    camera_in_map: &Isometry3<f64>,
    layer: f32,
) -> Prediction {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let n = w * h;
    let mut zbuf = vec![f32::INFINITY; n];
    // Squared pixel distance of the winning disc's centre.
    let mut cbuf = vec![f32::INFINITY; n];
    let mut id = vec![u32::MAX; n];
    let mut vertex = vec![NONE3; n];
    let mut normal = vec![NONE3; n];
    let mut color = vec![[0u8; 3]; n];
    let f = ((cam.fx + cam.fy) * 0.5) as f32;
    for Seen { k, p, n: nrm, u, v } in visible(surfels, include, cam, rays, camera_in_map) {
        let s = &surfels[k];
        let rp = s.radius * f / p.z;
        let (u, v) = (u as f32, v as f32);
        // Pixels whose centres the disc can cover (truncation is floor here: the bounds
        // are clamped to ≥ 0 first).
        let u0 = (u - rp).max(0.0).ceil() as usize;
        let v0 = (v - rp).max(0.0).ceil() as usize;
        let u1 = (u + rp).min(w as f32 - 1.0);
        let v1 = (v + rp).min(h as f32 - 1.0);
        if u1 < 0.0 || v1 < 0.0 {
            continue;
        }
        let (u1, v1) = (u1 as usize, v1 as usize);
        let np = nrm.dot(&p.coords);
        let r2 = s.radius * s.radius;
        // The disc seen at an angle is an ellipse inside the circle of radius rp: pixels
        // outside it need no ray–plane test.
        let rpx2 = rp * rp;
        for y in v0..=v1 {
            let dy2 = (y as f32 - v) * (y as f32 - v);
            for x in u0..=u1 {
                let c2 = (x as f32 - u) * (x as f32 - u) + dy2;
                if c2 > rpx2 {
                    continue;
                }
                let i = y * w + x;
                let (rx, ry) = rays[i];
                let denom = nrm.x * rx + nrm.y * ry + nrm.z;
                if denom.is_nan() || denom.abs() <= 1e-3 {
                    continue;
                }
                let z = np / denom;
                if z.is_nan() || z <= 0.0 {
                    continue;
                }
                let zb = zbuf[i];
                let in_front = z < zb - layer * zb;
                let same_layer = z <= zb + layer * zb && c2 < cbuf[i];
                if !(in_front || same_layer) {
                    continue;
                }
                let q = [rx * z, ry * z, z];
                let d2 = (q[0] - p.x).powi(2) + (q[1] - p.y).powi(2) + (q[2] - p.z).powi(2);
                if d2 > r2 {
                    continue;
                }
                zbuf[i] = z;
                cbuf[i] = c2;
                id[i] = k as u32;
                vertex[i] = q;
                normal[i] = [nrm.x, nrm.y, nrm.z];
                color[i] = s.color;
            }
        }
    }
    let gray = color.iter().map(|c| luma(c)).collect();
    Prediction {
        level: Level {
            cam: *cam,
            width: w,
            height: h,
            gray,
            vertex,
            normal,
        },
        color,
        id,
    }
}

/// The surfel whose centre falls in each pixel (the nearest when several do), with its
/// position and normal in the camera frame: data association and cleaning use it.
#[derive(Debug, Clone)]
pub(crate) struct CentreIndex {
    pub id: Vec<u32>,
    pub position: Vec<[f32; 3]>,
    pub normal: Vec<[f32; 3]>,
}

/// The centre index of the surfels for which `include` holds, seen by `cam` at
/// `camera_in_map` (back-facing ones left out).
pub(crate) fn centre_index(
    surfels: &[Surfel],
    include: impl Fn(&Surfel) -> bool,
    cam: &Camera,
    rays: &[(f32, f32)],
    camera_in_map: &Isometry3<f64>,
) -> CentreIndex {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut out = CentreIndex {
        id: vec![u32::MAX; w * h],
        position: vec![NONE3; w * h],
        normal: vec![NONE3; w * h],
    };
    for Seen { k, p, n, u, v } in visible(surfels, include, cam, rays, camera_in_map) {
        let (x, y) = ((u + 0.5).floor(), (v + 0.5).floor());
        if x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
            continue;
        }
        let i = y as usize * w + x as usize;
        if out.id[i] == u32::MAX || p.z < out.position[i][2] {
            out.id[i] = k as u32;
            out.position[i] = [p.x, p.y, p.z];
            out.normal[i] = [n.x, n.y, n.z];
        }
    }
    out
}
