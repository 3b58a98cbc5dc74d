//! Rendering one endoscope frame: z-buffer rasterisation of the tissue mesh on an
//! undistorted canvas (with a margin), shading with a point light at the scope tip
//! (inverse-square-like fall-off, Lambert + Blinn–Phong highlights), then the lens
//! (distortion remap), vignetting, auto-exposure gain, shot and read noise, gamma, 8 bit.
//! Ground-truth depth is the rasterised z of the same mesh, remapped with the same lens.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::surface::Mesh;
use crate::texture::Appearance;
use metriscope_camera::Camera;

/// Light and surface reflectance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Radiant intensity scale (arbitrary units; the exposure gain normalises it).
    pub power: f64,
    /// Fall-off exponent (2 = inverse square).
    pub falloff: f64,
    /// Light position in the camera optical frame (m): the fibre exit beside the lens.
    pub offset: [f64; 3],
    /// Specular strength (wetness) and Blinn–Phong exponent.
    pub specular: f64,
    pub shininess: f64,
    /// Faint ambient/sub-surface term, relative to the direct light at 50 mm.
    pub ambient: f64,
    /// Wrapped diffuse lighting, (n·l + w)/(1 + w): 0 = Lambert; larger = a rougher,
    /// more translucent surface whose shading says less about its shape.
    pub wrap: f64,
    /// Fresnel rise of the highlights at grazing angles: × (1 + fresnel·(1 − n·v)⁵).
    pub fresnel: f64,
}

/// Sensor and exposure behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// Mean linear brightness the auto exposure aims for.
    pub target: f64,
    /// Fraction of the gain error corrected per frame (slow: 0.05–0.3).
    pub speed: f64,
    /// Vignetting: brightness × (1 − strength · r²), r = 1 at the image corner.
    pub vignetting: f64,
    /// Read noise σ and shot-noise factor (σ² = shot · value), linear units.
    pub read_noise: f64,
    pub shot_noise: f64,
    /// Frame-to-frame exposure flicker: the gain × exp(σ·N(0, 1)) per frame (0 = none).
    pub exposure_flicker: f64,
    /// The sensor's native width (pixels): noise, gamma and 8-bit rounding happen there,
    /// on `n × n` native pixels per output pixel (n = native / output width, rounded),
    /// which are then averaged, as footage downsampled from 1280×1024 is — its noise is
    /// n times smaller than the native pixels', and not banded. 0 = at the output size.
    pub native_width: u32,
}

/// One rendered frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// rgb8, row major, `3 · width` bytes per row.
    pub rgb: Vec<u8>,
    /// z-depth in metres, NaN where no surface is seen.
    pub depth: Vec<f32>,
    /// The exposure gain used.
    pub gain: f64,
}

/// Renders frames of one scene with one camera.
#[derive(Debug)]
pub struct Renderer {
    pub camera: Camera,
    pub lighting: Lighting,
    pub sensor: Sensor,
    mesh: Mesh,
    appearance: Appearance,
    margin: usize,
    canvas_w: usize,
    canvas_h: usize,
    /// For each output pixel: canvas coordinates of its undistorted ray.
    lens_map: Vec<(f32, f32)>,
    gain: Option<f64>,
    frame_index: u64,
    seed: u64,
    /// The 8-bit level (after gamma 2.2) of linear values in [0, 1] on a 2¹⁶ grid: the
    /// native readings look theirs up here rather than calling `powf` 16 times per value
    /// (the grid is finer than the levels' spacing except in the darkest two or three).
    levels: Vec<u8>,
}

/// Per-pixel hash noise in [-1, 1]-ish standard normal approximation (sum of uniforms),
/// independent of thread scheduling.
fn pixel_normal(seed: u64, frame: u64, i: usize) -> f64 {
    let mut h = seed
        ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (i as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let mut s = 0.0;
    for _ in 0..4 {
        h ^= h >> 30;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 27;
        h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
        h ^= h >> 31;
        s += (h >> 11) as f64 / (1u64 << 53) as f64;
    }
    // Sum of 4 uniforms: mean 2, variance 1/3.
    (s - 2.0) * 3f64.sqrt()
}

/// Size of [`Renderer`]'s table of 8-bit levels.
const LEVEL_GRID: usize = 1 << 16;

/// Four independent zero-mean, unit-variance uniform draws from one hash round (its
/// four 16-bit quarters): the native-resolution noise needs 16 draws per output value,
/// and their average is Gaussian for any per-draw distribution of that variance.
fn pixel_uniforms(seed: u64, frame: u64, i: usize) -> [f64; 4] {
    let mut h = seed
        ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (i as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 30;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^= h >> 31;
    [0, 1, 2, 3].map(|q| (((h >> (16 * q)) & 0xFFFF) as f64 / 65536.0 - 0.5) * 12f64.sqrt())
}

/// The depth at canvas position (u, v) on the plane of a triangle whose vertices are on
/// the canvas as (u, v, z): 1/z is affine in screen coordinates over a planar triangle,
/// so evaluating its barycentric form at (u, v), inside or just outside the triangle, is
/// exact for that plane. None for a degenerate triangle or a plane seen edge-on.
fn ray_depth(tri: [(f64, f64, f64); 3], u: f64, v: f64) -> Option<f32> {
    let [a, b, c] = tri;
    let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    if area.abs() < 1e-12 || area.is_nan() {
        return None;
    }
    let w0 = ((b.0 - u) * (c.1 - v) - (b.1 - v) * (c.0 - u)) / area;
    let w1 = ((c.0 - u) * (a.1 - v) - (c.1 - v) * (a.0 - u)) / area;
    let w2 = 1.0 - w0 - w1;
    let iz = w0 / a.2 + w1 / b.2 + w2 / c.2;
    (iz > 0.0 && iz.is_finite()).then(|| (1.0 / iz) as f32)
}

impl Renderer {
    pub fn new(
        camera: Camera,
        lighting: Lighting,
        sensor: Sensor,
        mesh: Mesh,
        appearance: Appearance,
        seed: u64,
    ) -> Self {
        // Margin so that every distorted pixel's undistorted ray lands on the canvas.
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut lens_map = Vec::with_capacity(w * h);
        let mut reach: f64 = 0.0;
        for v in 0..h {
            for u in 0..w {
                let (x, y) = camera.ray(u as f64, v as f64);
                let (cu, cv) = (camera.fx * x + camera.cx, camera.fy * y + camera.cy);
                reach = reach
                    .max(-cu)
                    .max(-cv)
                    .max(cu - (w - 1) as f64)
                    .max(cv - (h - 1) as f64);
                lens_map.push((cu as f32, cv as f32));
            }
        }
        let margin = reach.ceil().max(0.0) as usize + 2;
        for m in &mut lens_map {
            m.0 += margin as f32;
            m.1 += margin as f32;
        }
        Self {
            camera,
            lighting,
            sensor,
            mesh,
            appearance,
            margin,
            canvas_w: w + 2 * margin,
            canvas_h: h + 2 * margin,
            lens_map,
            gain: None,
            frame_index: 0,
            levels: (0..LEVEL_GRID)
                .map(|j| {
                    (((j as f64 + 0.5) / LEVEL_GRID as f64).powf(1.0 / 2.2) * 255.0).round() as u8
                })
                .collect(),
            seed,
        }
    }

    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }

    /// Renders the view of a camera whose optical frame has pose `camera_in_world`.
    pub fn render(&mut self, camera_in_world: &Isometry3<f64>) -> Frame {
        let cam = &self.camera;
        let (cw, ch) = (self.canvas_w, self.canvas_h);
        let m = self.margin as f64;
        let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx + m, cam.cy + m);
        let world_to_cam = camera_in_world.inverse();
        // Vertices into the camera frame and onto the canvas.
        let near = 2e-3;
        let verts: Vec<(f64, f64, f64)> = self
            .mesh
            .vertices
            .iter()
            .map(|p| {
                let q = world_to_cam * p;
                if q.z > near {
                    (fx * q.x / q.z + cx, fy * q.y / q.z + cy, q.z)
                } else {
                    (f64::NAN, f64::NAN, q.z)
                }
            })
            .collect();
        // z-buffer of 1/z, with the triangle and perspective-correct barycentrics.
        let n = cw * ch;
        let mut inv_z = vec![0f32; n];
        let mut tri_of = vec![u32::MAX; n];
        let mut bary = vec![(0f32, 0f32); n];
        for (t, tri) in self.mesh.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| verts[i as usize]);
            if !(a.0.is_finite() && b.0.is_finite() && c.0.is_finite()) {
                continue;
            }
            let min_x = a.0.min(b.0).min(c.0).floor().max(0.0);
            let max_x = a.0.max(b.0).max(c.0).ceil().min((cw - 1) as f64);
            let min_y = a.1.min(b.1).min(c.1).floor().max(0.0);
            let max_y = a.1.max(b.1).max(c.1).ceil().min((ch - 1) as f64);
            if min_x > max_x || min_y > max_y {
                continue;
            }
            let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
            if area.abs() < 1e-12 {
                continue;
            }
            let (ia, ib, ic) = (1.0 / a.2, 1.0 / b.2, 1.0 / c.2);
            for y in min_y as usize..=max_y as usize {
                let py = y as f64;
                for x in min_x as usize..=max_x as usize {
                    let px = x as f64;
                    let w0 = ((b.0 - px) * (c.1 - py) - (b.1 - py) * (c.0 - px)) / area;
                    let w1 = ((c.0 - px) * (a.1 - py) - (c.1 - py) * (a.0 - px)) / area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                        continue;
                    }
                    let iz = w0 * ia + w1 * ib + w2 * ic;
                    let k = y * cw + x;
                    if iz as f32 > inv_z[k] {
                        inv_z[k] = iz as f32;
                        tri_of[k] = t as u32;
                        // Perspective-correct weights of b and c.
                        bary[k] = ((w1 * ib / iz) as f32, (w2 * ic / iz) as f32);
                    }
                }
            }
        }
        // Shade the canvas (linear RGB before gain), two threads by rows.
        let mut shaded = vec![[0f32; 3]; n];
        let light_cam = Vector3::from(self.lighting.offset);
        let light = camera_in_world * Point3::from(light_cam);
        let eye = camera_in_world * Point3::origin();
        let threads = std::thread::available_parallelism()
            .map_or(1, |p| p.get())
            .min(4);
        let rows_per = ch.div_ceil(threads);
        {
            let this = &*self;
            std::thread::scope(|s| {
                for (chunk_i, chunk) in shaded.chunks_mut(rows_per * cw).enumerate() {
                    let (tri_of, bary) = (&tri_of, &bary);
                    s.spawn(move || {
                        for (off, px) in chunk.iter_mut().enumerate() {
                            let k = chunk_i * rows_per * cw + off;
                            let t = tri_of[k];
                            if t == u32::MAX {
                                continue;
                            }
                            *px = this.shade(t as usize, bary[k], &light, &eye);
                        }
                    });
                }
            });
        }
        // Lens: remap to the distorted output, colour bilinear. Depth is that of the
        // output pixel's own ray on the triangle the nearest canvas sample sees (no mixing
        // across occlusion edges): the nearest sample's own depth would be up to half a
        // canvas pixel off the ray, an error fixed in image coordinates that a tracker
        // fitting geometry reads as less motion (a 2–3 % short translation in pans).
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut linear = vec![[0f64; 3]; w * h];
        let mut depth = vec![f32::NAN; w * h];
        for (o, &(u, v)) in self.lens_map.iter().enumerate() {
            let (iu, iv) = (u.round() as usize, v.round() as usize);
            if iu < cw && iv < ch && inv_z[iv * cw + iu] > 0.0 {
                let k = iv * cw + iu;
                depth[o] = match self.mesh.triangles.get(tri_of[k] as usize) {
                    Some(tri) => ray_depth(tri.map(|i| verts[i as usize]), u.into(), v.into())
                        .unwrap_or(1.0 / inv_z[k]),
                    None => 1.0 / inv_z[k],
                };
            }
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            if u0 + 1 < cw && v0 + 1 < ch {
                let (fu, fv) = (f64::from(u - u0 as f32), f64::from(v - v0 as f32));
                let at = |x: usize, y: usize, c: usize| f64::from(shaded[y * cw + x][c]);
                for c in 0..3 {
                    let top = at(u0, v0, c) + (at(u0 + 1, v0, c) - at(u0, v0, c)) * fu;
                    let bot = at(u0, v0 + 1, c) + (at(u0 + 1, v0 + 1, c) - at(u0, v0 + 1, c)) * fu;
                    linear[o][c] = top + (bot - top) * fv;
                }
            }
        }
        // Vignetting, then auto exposure on the mean luminance (slow first-order loop).
        let (hw, hh) = (w as f64 / 2.0, h as f64 / 2.0);
        let corner2 = hw * hw + hh * hh;
        let mut sum = 0.0;
        for v in 0..h {
            for u in 0..w {
                let r2 = ((u as f64 - hw).powi(2) + (v as f64 - hh).powi(2)) / corner2;
                let f = (1.0 - self.sensor.vignetting * r2).max(0.0);
                let p = &mut linear[v * w + u];
                for c in p.iter_mut() {
                    *c *= f;
                }
                sum += 0.3 * p[0] + 0.59 * p[1] + 0.11 * p[2];
            }
        }
        let mean = (sum / (w * h) as f64).max(1e-9);
        let wanted = self.sensor.target / mean;
        let gain = match self.gain {
            None => wanted,
            Some(g) => g + self.sensor.speed * (wanted - g),
        };
        self.gain = Some(gain);
        // Flicker multiplies this frame's exposure only (the loop does not see it).
        let gain = if self.sensor.exposure_flicker > 0.0 {
            gain * (self.sensor.exposure_flicker
                * pixel_normal(self.seed ^ 0xF11C, self.frame_index, 0))
            .exp()
        } else {
            gain
        };
        let mut rgb = vec![0u8; w * h * 3];
        let n = if self.sensor.native_width == 0 {
            1
        } else {
            (f64::from(self.sensor.native_width) / w as f64)
                .round()
                .max(1.0) as usize
        };
        for (i, p) in linear.iter().enumerate() {
            for c in 0..3 {
                let value = (p[c] * gain).min(1.5);
                let sigma = (self.sensor.read_noise.powi(2)
                    + self.sensor.shot_noise * value.max(0.0))
                .sqrt();
                // One 8-bit reading of the value with noise `z`.
                let reading = |z: f64| {
                    let noisy = (value + sigma * z).clamp(0.0, 1.0);
                    (noisy.powf(1.0 / 2.2) * 255.0).round()
                };
                rgb[i * 3 + c] = if n == 1 {
                    reading(pixel_normal(self.seed, self.frame_index, i * 3 + c)) as u8
                } else {
                    let level = |noisy: f64| {
                        let j = (noisy.clamp(0.0, 1.0) * LEVEL_GRID as f64) as usize;
                        usize::from(self.levels[j.min(LEVEL_GRID - 1)])
                    };
                    let hashes = (n * n).div_ceil(4);
                    let first = (i * 3 + c) * hashes;
                    let mut sum = 0usize;
                    for k in 0..hashes {
                        let z = pixel_uniforms(self.seed, self.frame_index, first + k);
                        for z in z.iter().take(n * n - 4 * k) {
                            sum += level(value + sigma * z);
                        }
                    }
                    (sum as f64 / (n * n) as f64).round() as u8
                };
            }
        }
        self.frame_index += 1;
        Frame { rgb, depth, gain }
    }

    fn shade(
        &self,
        t: usize,
        (b1, b2): (f32, f32),
        light: &Point3<f64>,
        eye: &Point3<f64>,
    ) -> [f32; 3] {
        let tri = self.mesh.triangles[t];
        let (b1, b2) = (f64::from(b1), f64::from(b2));
        let b0 = 1.0 - b1 - b2;
        let v = |i: usize| self.mesh.vertices[tri[i] as usize].coords;
        let nn = |i: usize| self.mesh.normals[tri[i] as usize];
        let p = Point3::from(v(0) * b0 + v(1) * b1 + v(2) * b2);
        let n = (nn(0) * b0 + nn(1) * b1 + nn(2) * b2).normalize();
        let albedo = self.appearance.albedo(p.x, p.y);
        let to_light = light - p;
        let r = to_light.norm().max(1e-4);
        let l = to_light / r;
        let view = (eye - p).normalize();
        let ndl = ((n.dot(&l) + self.lighting.wrap) / (1.0 + self.lighting.wrap)).max(0.0);
        let lit = &self.lighting;
        let irradiance = lit.power / r.powf(lit.falloff);
        let half = (l + view).normalize();
        let mut spec = lit.specular * n.dot(&half).max(0.0).powf(lit.shininess) * irradiance;
        if lit.fresnel > 0.0 {
            spec *= 1.0 + lit.fresnel * (1.0 - n.dot(&view).max(0.0)).powi(5);
        }
        let ambient = lit.ambient * lit.power / 0.05f64.powf(lit.falloff);
        let mut out = [0f32; 3];
        for c in 0..3 {
            out[c] = (albedo[c] * (irradiance * ndl + ambient) + spec) as f32;
        }
        out
    }
}
