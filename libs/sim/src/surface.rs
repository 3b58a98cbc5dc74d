//! The tissue: a height field `z = z0 + h(x, y)` in the robot base frame (metres), with
//! folds and bumps, meshed on a regular grid. The mesh is what is rendered and what the
//! PLY ground truth holds, so rendered depth and the true surface are the same geometry.

use nalgebra::{Point3, Vector3};

use crate::rng::SimRng;

/// One Gaussian bump: amplitude `a` (m, negative = dent), centre, radius `s`.
#[derive(Debug, Clone, Copy)]
struct Bump {
    a: f64,
    x: f64,
    y: f64,
    s: f64,
}

/// Sinusoidal folds (rugae, haustra) along direction `angle`.
#[derive(Debug, Clone, Copy)]
struct Folds {
    amplitude: f64,
    wavelength: f64,
    angle: f64,
    meander: f64,
    phase: f64,
}

/// Analytic height field.
#[derive(Debug, Clone)]
pub struct HeightField {
    pub z0: f64,
    pub centre: (f64, f64),
    bumps: Vec<Bump>,
    folds: Option<Folds>,
    /// Curvature of a bowl (m⁻¹), 0 for none.
    bowl: f64,
    creases: Vec<Crease>,
    /// Slope of a plane through the centre (dz/dx, dz/dy): turns a wall towards the camera.
    tilt: (f64, f64),
}

/// A narrow straight groove (depth `depth` m, half-width `width` m, a smooth profile: a
/// V would alias into a saw-tooth on the mesh grid) through (x, y) along direction
/// `angle`, fading out beyond `length`.
#[derive(Debug, Clone, Copy)]
struct Crease {
    depth: f64,
    width: f64,
    x: f64,
    y: f64,
    angle: f64,
    length: f64,
}

/// Surface shapes of the scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Large smooth bumps and dents (abdominal wall, liver surface).
    Bumps,
    /// Parallel meandering folds plus a few bumps (stomach rugae, colon haustra).
    Folds,
    /// A bowl with bumps: walls rise around the view (cavity).
    Bowl,
    /// Nearly flat tissue with low, wide swellings and a few narrow creases (little
    /// depth range): what most laparoscopic keyframes see face-on.
    Wall,
}

impl HeightField {
    pub fn random(shape: Shape, z0: f64, centre: (f64, f64), rng: &mut SimRng) -> Self {
        let n_bumps = match shape {
            Shape::Bumps => 10,
            Shape::Folds => 4,
            Shape::Bowl => 6,
            Shape::Wall => 8,
        };
        let bumps = (0..n_bumps)
            .map(|_| match shape {
                // Low and wide: the depth range of a face-on view stays a few per cent.
                Shape::Wall => Bump {
                    a: rng.uniform(-0.006, 0.01),
                    x: centre.0 + rng.uniform(-0.09, 0.09),
                    y: centre.1 + rng.uniform(-0.09, 0.09),
                    s: rng.uniform(0.02, 0.06),
                },
                _ => Bump {
                    a: rng.uniform(-0.012, 0.022) * if shape == Shape::Bumps { 1.0 } else { 0.5 },
                    x: centre.0 + rng.uniform(-0.09, 0.09),
                    y: centre.1 + rng.uniform(-0.09, 0.09),
                    s: rng.uniform(0.012, 0.04),
                },
            })
            .collect();
        let folds = (shape == Shape::Folds).then(|| Folds {
            amplitude: rng.uniform(0.004, 0.009),
            wavelength: rng.uniform(0.022, 0.04),
            angle: rng.uniform(0.0, std::f64::consts::PI),
            meander: rng.uniform(0.2, 0.8),
            phase: rng.uniform(0.0, std::f64::consts::TAU),
        });
        let bowl = if shape == Shape::Bowl {
            rng.uniform(2.0, 4.0)
        } else {
            0.0
        };
        let creases = if shape == Shape::Wall {
            (0..3)
                .map(|_| Crease {
                    depth: rng.uniform(0.001, 0.003),
                    width: rng.uniform(0.003, 0.006),
                    x: centre.0 + rng.uniform(-0.04, 0.04),
                    y: centre.1 + rng.uniform(-0.04, 0.04),
                    angle: rng.uniform(0.0, std::f64::consts::PI),
                    length: rng.uniform(0.02, 0.06),
                })
                .collect()
        } else {
            Vec::new()
        };
        Self {
            z0,
            centre,
            bumps,
            folds,
            bowl,
            creases,
            tilt: (0.0, 0.0),
        }
    }

    /// The same field on a plane through the centre with slopes (dz/dx, dz/dy).
    pub fn tilted(mut self, slope_x: f64, slope_y: f64) -> Self {
        self.tilt = (slope_x, slope_y);
        self
    }

    /// Height above `z0` at (x, y).
    pub fn h(&self, x: f64, y: f64) -> f64 {
        let mut h = self.tilt.0 * (x - self.centre.0) + self.tilt.1 * (y - self.centre.1);
        for b in &self.bumps {
            let d2 = (x - b.x).powi(2) + (y - b.y).powi(2);
            h += b.a * (-d2 / (2.0 * b.s * b.s)).exp();
        }
        if let Some(f) = &self.folds {
            let (s, c) = f.angle.sin_cos();
            let u = c * (x - self.centre.0) + s * (y - self.centre.1);
            let v = -s * (x - self.centre.0) + c * (y - self.centre.1);
            let k = std::f64::consts::TAU / f.wavelength;
            // Ridges (|sin|-like, sharp troughs) meandering along v.
            let w = (k * u + f.phase + f.meander * (v * 40.0).sin()).sin();
            h += f.amplitude * (1.0 - w * w).powf(1.5);
        }
        if self.bowl > 0.0 {
            let r2 = (x - self.centre.0).powi(2) + (y - self.centre.1).powi(2);
            h += self.bowl * r2 * 0.5;
        }
        for c in &self.creases {
            let (s, co) = c.angle.sin_cos();
            let along = co * (x - c.x) + s * (y - c.y);
            let across = (-s * (x - c.x) + co * (y - c.y)).abs();
            if across < c.width {
                // Full depth within `length` of the centre, a smooth fade beyond it.
                let fade =
                    (-(along.abs() - c.length).max(0.0).powi(2) / (2.0 * 0.01f64.powi(2))).exp();
                h -= c.depth * (1.0 - (across / c.width).powi(2)).powi(2) * fade;
            }
        }
        h
    }

    pub fn z(&self, x: f64, y: f64) -> f64 {
        self.z0 + self.h(x, y)
    }

    /// Unit normal (pointing up, +z side) by central differences.
    pub fn normal(&self, x: f64, y: f64) -> Vector3<f64> {
        let e = 1e-5;
        let dx = (self.h(x + e, y) - self.h(x - e, y)) / (2.0 * e);
        let dy = (self.h(x, y + e) - self.h(x, y - e)) / (2.0 * e);
        Vector3::new(-dx, -dy, 1.0).normalize()
    }

    /// First hit of the ray `o + t d` (t > 0) from above the surface, within `t_max`.
    pub fn ray_hit(&self, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
        let f = |t: f64| {
            let p = o + d * t;
            p.z - self.z(p.x, p.y)
        };
        if f(0.0) <= 0.0 {
            return None;
        }
        let step = 5e-4;
        let mut t0 = 0.0;
        let mut t = step;
        while t <= t_max {
            if f(t) <= 0.0 {
                let (mut a, mut b) = (t0, t);
                for _ in 0..40 {
                    let m = 0.5 * (a + b);
                    if f(m) > 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                return Some(0.5 * (a + b));
            }
            t0 = t;
            t += step;
        }
        None
    }
}

/// A regular-grid triangle mesh of a height field.
#[derive(Debug, Clone)]
pub struct Mesh {
    pub vertices: Vec<Point3<f64>>,
    pub normals: Vec<Vector3<f64>>,
    /// Vertex indices of each triangle, counter-clockwise seen from above.
    pub triangles: Vec<[u32; 3]>,
    /// Grid size (vertices per side).
    pub n: usize,
}

impl Mesh {
    /// Meshes `field` on an `n`×`n` grid covering `half_extent` around its centre.
    pub fn from_field(field: &HeightField, half_extent: f64, n: usize) -> Self {
        let n = n.max(2);
        let mut vertices = Vec::with_capacity(n * n);
        let mut normals = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let x =
                    field.centre.0 - half_extent + 2.0 * half_extent * i as f64 / (n - 1) as f64;
                let y =
                    field.centre.1 - half_extent + 2.0 * half_extent * j as f64 / (n - 1) as f64;
                vertices.push(Point3::new(x, y, field.z(x, y)));
                normals.push(field.normal(x, y));
            }
        }
        let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                let b = a + 1;
                let c = a + n as u32;
                let d = c + 1;
                triangles.push([a, b, d]);
                triangles.push([a, d, c]);
            }
        }
        Self {
            vertices,
            normals,
            triangles,
            n,
        }
    }
}
