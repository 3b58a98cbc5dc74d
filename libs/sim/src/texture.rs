//! Procedural tissue appearance over the surface's (x, y): mottled mucosa, darker
//! vessel-like curves, yellowish fat patches and low-texture regions. Colours are linear
//! RGB albedo in [0, 1].

use crate::rng::SimRng;

/// Hash-based value noise in [0, 1) on a unit lattice.
fn lattice(ix: i64, iy: i64, seed: u64) -> f64 {
    let mut h = (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 31;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// Smooth value noise in [0, 1).
pub fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let a = lattice(ix, iy, seed);
    let b = lattice(ix + 1, iy, seed);
    let c = lattice(ix, iy + 1, seed);
    let d = lattice(ix + 1, iy + 1, seed);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// Fractal (fBm) noise in about [0, 1).
pub fn fbm(x: f64, y: f64, octaves: u32, seed: u64) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 0.5, 1.0, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(x * freq, y * freq, seed.wrapping_add(u64::from(o) * 7919));
        norm += amp;
        amp *= 0.5;
        freq *= 2.03;
    }
    sum / norm
}

/// A scalar map over the surface domain, sampled bilinearly.
#[derive(Debug, Clone)]
struct Map {
    n: usize,
    x0: f64,
    y0: f64,
    texel: f64,
    data: Vec<f32>,
}

impl Map {
    fn new(n: usize, centre: (f64, f64), half_extent: f64) -> Self {
        Self {
            n,
            x0: centre.0 - half_extent,
            y0: centre.1 - half_extent,
            texel: 2.0 * half_extent / n as f64,
            data: vec![0.0; n * n],
        }
    }

    fn sample(&self, x: f64, y: f64) -> f64 {
        let u = (x - self.x0) / self.texel - 0.5;
        let v = (y - self.y0) / self.texel - 0.5;
        if !(u >= 0.0 && v >= 0.0 && u < (self.n - 1) as f64 && v < (self.n - 1) as f64) {
            return 0.0;
        }
        let (i, j) = (u as usize, v as usize);
        let (fu, fv) = (u - i as f64, v - j as f64);
        let at = |i: usize, j: usize| f64::from(self.data[j * self.n + i]);
        let top = at(i, j) + (at(i + 1, j) - at(i, j)) * fu;
        let bottom = at(i, j + 1) + (at(i + 1, j + 1) - at(i, j + 1)) * fu;
        top + (bottom - top) * fv
    }

    /// Soft disk of `radius` (m) at (x, y), combined with max.
    fn splat(&mut self, x: f64, y: f64, radius: f64, value: f32) {
        let r = radius / self.texel;
        let cu = (x - self.x0) / self.texel;
        let cv = (y - self.y0) / self.texel;
        let reach = r + 1.5;
        let (u0, u1) = (
            (cu - reach).floor().max(0.0) as usize,
            (cu + reach).ceil() as usize,
        );
        let (v0, v1) = (
            (cv - reach).floor().max(0.0) as usize,
            (cv + reach).ceil() as usize,
        );
        for j in v0..v1.min(self.n) {
            for i in u0..u1.min(self.n) {
                let d = ((i as f64 + 0.5 - cu).powi(2) + (j as f64 + 0.5 - cv).powi(2)).sqrt();
                let w = (1.0 - (d - r).max(0.0) / 1.5).clamp(0.0, 1.0) as f32;
                let cell = &mut self.data[j * self.n + i];
                *cell = cell.max(w * value);
            }
        }
    }
}

/// Per-seed appearance parameters.
#[derive(Debug, Clone)]
pub struct Appearance {
    pub base: [f64; 3],
    pub dark: [f64; 3],
    pub vessel: [f64; 3],
    pub fat: [f64; 3],
    /// Mottle feature size (m).
    pub mottle_scale: f64,
    pub mottle_contrast: f64,
    seed: u64,
    vessels: Map,
    fat_map: Map,
    flat_map: Map,
}

impl Appearance {
    pub fn random(rng: &mut SimRng, centre: (f64, f64), half_extent: f64) -> Self {
        let jitter = |rng: &mut SimRng, c: [f64; 3], s: f64| {
            [
                (c[0] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
                (c[1] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
                (c[2] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
            ]
        };
        let base = jitter(rng, [0.78, 0.36, 0.30], 0.25);
        let dark = jitter(rng, [0.55, 0.16, 0.15], 0.3);
        let vessel = jitter(rng, [0.35, 0.05, 0.09], 0.3);
        let fat = jitter(rng, [0.86, 0.70, 0.38], 0.15);
        let seed = rng.index(1 << 30) as u64;
        let n = 1024;
        let mut vessels = Map::new(n, centre, half_extent);
        let count = rng.index(50) + 8;
        for _ in 0..count {
            let mut x = centre.0 + rng.uniform(-half_extent, half_extent);
            let mut y = centre.1 + rng.uniform(-half_extent, half_extent);
            let mut heading = rng.uniform(0.0, std::f64::consts::TAU);
            let mut width = rng.uniform(0.25e-3, 1.0e-3);
            let length = rng.uniform(0.02, 0.14);
            let strength = rng.uniform(0.45, 1.0) as f32;
            let step = 0.3e-3;
            let mut branches: Vec<(f64, f64, f64, f64)> = Vec::new();
            let mut travelled = 0.0;
            while travelled < length {
                vessels.splat(x, y, width * 0.5, strength);
                heading += rng.normal() * 0.08;
                x += heading.cos() * step;
                y += heading.sin() * step;
                travelled += step;
                width *= 0.9995;
                if rng.chance(0.004) && branches.len() < 4 {
                    branches.push((x, y, heading + rng.uniform(-1.0, 1.0), width * 0.7));
                }
            }
            for (mut bx, mut by, mut bh, bw) in branches {
                for _ in 0..rng.index(150) + 30 {
                    vessels.splat(bx, by, bw * 0.5, strength * 0.8);
                    bh += rng.normal() * 0.1;
                    bx += bh.cos() * step;
                    by += bh.sin() * step;
                }
            }
        }
        // Fat and low-texture regions: thresholded low-frequency noise, baked to maps.
        let m = 256;
        let mut fat_map = Map::new(m, centre, half_extent);
        let mut flat_map = Map::new(m, centre, half_extent);
        let fat_amount = rng.uniform(0.0, 0.25);
        let flat_amount = rng.uniform(0.1, 0.35);
        let fat_seed = seed ^ 0xFA7;
        let flat_seed = seed ^ 0xF1A7;
        let feature = rng.uniform(0.015, 0.04);
        for j in 0..m {
            for i in 0..m {
                let x = fat_map.x0 + (i as f64 + 0.5) * fat_map.texel;
                let y = fat_map.y0 + (j as f64 + 0.5) * fat_map.texel;
                let f = fbm(x / feature, y / feature, 3, fat_seed);
                fat_map.data[j * m + i] =
                    (((f - (1.0 - fat_amount)) / 0.08).clamp(0.0, 1.0)) as f32;
                let g = fbm(x / (feature * 1.5), y / (feature * 1.5), 3, flat_seed);
                flat_map.data[j * m + i] =
                    (((g - (1.0 - flat_amount)) / 0.1).clamp(0.0, 1.0)) as f32;
            }
        }
        Self {
            base,
            dark,
            vessel,
            fat,
            mottle_scale: rng.uniform(1.5e-3, 6e-3),
            mottle_contrast: rng.uniform(0.35, 0.85),
            seed,
            vessels,
            fat_map,
            flat_map,
        }
    }

    /// Linear RGB albedo at surface point (x, y).
    pub fn albedo(&self, x: f64, y: f64) -> [f64; 3] {
        let flat = self.flat_map.sample(x, y);
        let contrast = self.mottle_contrast * (1.0 - 0.85 * flat);
        let m = fbm(x / self.mottle_scale, y / self.mottle_scale, 4, self.seed);
        let t = (0.5 + (m - 0.5) * 2.0 * contrast).clamp(0.0, 1.0);
        let mut c = [0.0; 3];
        for k in 0..3 {
            c[k] = self.base[k] + (self.dark[k] - self.base[k]) * t;
        }
        let fat = self.fat_map.sample(x, y);
        let v = self.vessels.sample(x, y) * (1.0 - 0.7 * flat) * (1.0 - fat);
        for k in 0..3 {
            c[k] += (self.fat[k] - c[k]) * fat;
            c[k] += (self.vessel[k] - c[k]) * v;
        }
        c
    }
}
