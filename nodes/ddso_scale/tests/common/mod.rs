//! A rendered textured plane for the stereo tests.

use metriscope_camera::Camera;
use nalgebra::{Isometry3, Vector3};

pub const W: usize = 160;
pub const H: usize = 128;

pub fn camera() -> Camera {
    Camera::pinhole(W as u32, H as u32, 150.0, 150.0, 79.5, 63.5)
}

/// The tissue: the plane z = 0.05 + 0.5·x (m, depths ±25 % across the view) with a smooth random texture of
/// wavelengths 2–6 mm (6–18 px at 50 mm).
pub struct Plane {
    waves: Vec<(f64, f64, f64, f64)>,
}

impl Plane {
    pub fn new() -> Self {
        // A fixed LCG: the texture is the same on every machine.
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let waves = (0..24)
            .map(|_| {
                let angle = next() * std::f64::consts::TAU;
                let wavelength = 0.002 + 0.004 * next();
                let k = std::f64::consts::TAU / wavelength;
                (
                    k * angle.cos(),
                    k * angle.sin(),
                    next() * std::f64::consts::TAU,
                    0.5 + next(),
                )
            })
            .collect();
        Self { waves }
    }

    fn texture(&self, x: f64, y: f64) -> f64 {
        let n = self.waves.len() as f64;
        self.waves
            .iter()
            .map(|(kx, ky, phase, a)| a * (kx * x + ky * y + phase).sin())
            .sum::<f64>()
            / n.sqrt()
    }

    /// Where the ray from `origin` along `dir` meets the plane (ray parameter).
    fn hit(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> f64 {
        (0.05 - origin.z + 0.5 * origin.x) / (dir.z - 0.5 * dir.x)
    }

    /// The image of a camera at `pose` (camera → world), and its z-depth.
    pub fn render(&self, cam: &Camera, pose: &Isometry3<f64>) -> (Vec<u8>, Vec<f32>) {
        let mut rgb = Vec::with_capacity(W * H * 3);
        let mut depth = Vec::with_capacity(W * H);
        let origin = pose.translation.vector;
        for v in 0..H {
            for u in 0..W {
                let ray = cam.unproject(u as f64, v as f64, 1.0).coords;
                let dir = pose.rotation * ray;
                let s = self.hit(&origin, &dir);
                let p = origin + dir * s;
                let g = (128.0 + 50.0 * self.texture(p.x, p.y)).clamp(0.0, 240.0) as u8;
                rgb.extend([g, g, g]);
                depth.push(s as f32);
            }
        }
        (rgb, depth)
    }
}
