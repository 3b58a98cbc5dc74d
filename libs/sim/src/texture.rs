//! Procedural tissue appearance over the surface's (x, y), in one of three styles
//! ([`Style`]): mottled or cellular mucosa, darker vessel-like curves, yellowish fat
//! patches or lobules, low-texture regions, and (for the newer styles) a low-frequency
//! albedo gain. Colours are linear RGB albedo in [0, 1].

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

/// Cellular (Worley) noise on a unit lattice with one feature point per cell: the
/// distances to the nearest and the second-nearest point (F1, F2).
pub fn worley(x: f64, y: f64, seed: u64) -> (f64, f64) {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (mut f1, mut f2) = (f64::INFINITY, f64::INFINITY);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (cx, cy) = (ix + dx, iy + dy);
            let px = cx as f64 + lattice(cx, cy, seed);
            let py = cy as f64 + lattice(cx, cy, seed ^ 0x5EED);
            let d = ((px - x).powi(2) + (py - y).powi(2)).sqrt();
            if d < f1 {
                f2 = f1;
                f1 = d;
            } else if d < f2 {
                f2 = d;
            }
        }
    }
    (f1, f2)
}

/// Appearance families, clearly different in texture synthesis, reflectance, colour and
/// lighting, so that a network can be trained on some and scored on another.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Style {
    /// Mottled mucosa (fBm), branching vessels, fat patches; Blinn–Phong (the simulator's
    /// first and only family before styles; the shipped bags use it).
    #[default]
    Mottled,
    /// Wet, glossy red mucosa: a cellular (crypt-like) pattern, dense fine vessels, strong
    /// highlights with a Fresnel rise at grazing angles. Like `Fatty`, sensor noise at the
    /// native resolution ([`crate::NATIVE_WIDTH`]), averaged down.
    Glossy,
    /// Pale, fatty tissue: yellow lobules separated by pink septa, few vessels, rough
    /// diffuse reflectance (wrapped lighting) with strong sub-surface light, weak highlights.
    Fatty,
}

impl Style {
    pub const ALL: [Style; 3] = [Style::Mottled, Style::Glossy, Style::Fatty];

    pub fn name(self) -> &'static str {
        match self {
            Style::Mottled => "mottled",
            Style::Glossy => "glossy",
            Style::Fatty => "fatty",
        }
    }
}

impl std::str::FromStr for Style {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        crate::parse_named(s, "style", &Self::ALL, Style::name)
    }
}

/// A style's colour and texture ranges (drawn per seed in a fixed order).
struct Recipe {
    base: [f64; 3],
    dark: [f64; 3],
    vessel: [f64; 3],
    fat: [f64; 3],
    vessel_count: (usize, usize),
    vessel_width: (f64, f64),
    fat_amount: (f64, f64),
    flat_amount: (f64, f64),
    mottle_scale: (f64, f64),
    mottle_contrast: (f64, f64),
}

impl Recipe {
    fn of(style: Style) -> Self {
        match style {
            Style::Mottled => Self {
                base: [0.78, 0.36, 0.30],
                dark: [0.55, 0.16, 0.15],
                vessel: [0.35, 0.05, 0.09],
                fat: [0.86, 0.70, 0.38],
                vessel_count: (8, 50),
                vessel_width: (0.25e-3, 1.0e-3),
                fat_amount: (0.0, 0.25),
                flat_amount: (0.1, 0.35),
                mottle_scale: (1.5e-3, 6e-3),
                mottle_contrast: (0.35, 0.85),
            },
            Style::Glossy => Self {
                base: [0.70, 0.14, 0.14],
                dark: [0.42, 0.05, 0.07],
                vessel: [0.28, 0.02, 0.06],
                fat: [0.80, 0.55, 0.35],
                vessel_count: (60, 80),
                vessel_width: (0.1e-3, 0.4e-3),
                fat_amount: (0.0, 0.08),
                flat_amount: (0.05, 0.2),
                mottle_scale: (0.8e-3, 2.5e-3),
                mottle_contrast: (0.3, 0.7),
            },
            Style::Fatty => Self {
                base: [0.85, 0.55, 0.22],
                dark: [0.70, 0.26, 0.22],
                vessel: [0.55, 0.12, 0.12],
                fat: [0.92, 0.72, 0.30],
                vessel_count: (2, 10),
                vessel_width: (0.3e-3, 1.2e-3),
                fat_amount: (0.3, 0.6),
                flat_amount: (0.1, 0.3),
                mottle_scale: (3e-3, 10e-3),
                mottle_contrast: (0.4, 0.75),
            },
        }
    }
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
    pub style: Style,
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
    /// Cellular feature size (m; glossy crypts, fatty lobules).
    cell_scale: f64,
    /// Low-frequency albedo gain: ×(1 ± `gain_amount`) over features of `gain_scale` (m),
    /// so that brightness alone does not tell distance (0 for mottled).
    gain_amount: f64,
    gain_scale: f64,
}

impl Appearance {
    /// A seed's appearance in `style`. Mottled draws exactly what it drew before styles
    /// existed (so its renders are unchanged); the others draw more after it.
    pub fn random_style(
        rng: &mut SimRng,
        centre: (f64, f64),
        half_extent: f64,
        style: Style,
    ) -> Self {
        let r = Recipe::of(style);
        let jitter = |rng: &mut SimRng, c: [f64; 3], s: f64| {
            [
                (c[0] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
                (c[1] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
                (c[2] * (1.0 + rng.uniform(-s, s))).clamp(0.02, 1.0),
            ]
        };
        let base = jitter(rng, r.base, 0.25);
        let dark = jitter(rng, r.dark, 0.3);
        let vessel = jitter(rng, r.vessel, 0.3);
        let fat = jitter(rng, r.fat, 0.15);
        let seed = rng.index(1 << 30) as u64;
        let n = 1024;
        let mut vessels = Map::new(n, centre, half_extent);
        let count = rng.index(r.vessel_count.1) + r.vessel_count.0;
        for _ in 0..count {
            let mut x = centre.0 + rng.uniform(-half_extent, half_extent);
            let mut y = centre.1 + rng.uniform(-half_extent, half_extent);
            let mut heading = rng.uniform(0.0, std::f64::consts::TAU);
            let mut width = rng.uniform(r.vessel_width.0, r.vessel_width.1);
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
        let fat_amount = rng.uniform(r.fat_amount.0, r.fat_amount.1);
        let flat_amount = rng.uniform(r.flat_amount.0, r.flat_amount.1);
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
        let mottle_scale = rng.uniform(r.mottle_scale.0, r.mottle_scale.1);
        let mottle_contrast = rng.uniform(r.mottle_contrast.0, r.mottle_contrast.1);
        let (cell_scale, gain_amount, gain_scale) = match style {
            Style::Mottled => (1.0, 0.0, 1.0),
            Style::Glossy => (
                rng.uniform(0.6e-3, 1.6e-3),
                rng.uniform(0.25, 0.5),
                rng.uniform(0.01, 0.03),
            ),
            Style::Fatty => (
                rng.uniform(3e-3, 8e-3),
                rng.uniform(0.25, 0.5),
                rng.uniform(0.01, 0.03),
            ),
        };
        Self {
            style,
            base,
            dark,
            vessel,
            fat,
            mottle_scale,
            mottle_contrast,
            seed,
            vessels,
            fat_map,
            flat_map,
            cell_scale,
            gain_amount,
            gain_scale,
        }
    }

    /// Linear RGB albedo at surface point (x, y).
    pub fn albedo(&self, x: f64, y: f64) -> [f64; 3] {
        let flat = self.flat_map.sample(x, y);
        let contrast = self.mottle_contrast * (1.0 - 0.85 * flat);
        let mut m = fbm(x / self.mottle_scale, y / self.mottle_scale, 4, self.seed);
        let cell = || worley(x / self.cell_scale, y / self.cell_scale, self.seed ^ 0xCE11);
        match self.style {
            Style::Mottled => {}
            // Crypt openings: dark pits at the cell centres.
            Style::Glossy => {
                let (f1, _) = cell();
                m = 0.4 * m + 0.6 * (1.0 - (f1 / 0.6).min(1.0));
            }
            // Lobules: bright inside, darker septa where two cells meet.
            Style::Fatty => {
                let (f1, f2) = cell();
                m = 0.5 * m + 0.5 * (1.0 - ((f2 - f1) / 0.15).min(1.0));
            }
        }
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
        if self.gain_amount > 0.0 {
            let g = fbm(
                x / self.gain_scale,
                y / self.gain_scale,
                2,
                self.seed ^ 0x6A1,
            );
            let gain = 1.0 + self.gain_amount * (2.0 * g - 1.0);
            for v in &mut c {
                *v = (*v * gain).min(1.0);
            }
        }
        c
    }
}
