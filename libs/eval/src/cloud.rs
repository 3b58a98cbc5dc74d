//! Distance of a reconstructed cloud to the true surface (a triangle mesh): exact
//! point-to-triangle distances through a uniform grid over the triangles, and rigid ICP
//! (closest points + Umeyama) for the registered figure.

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use crate::poses::{Similarity, umeyama};

/// Closest point on triangle (a, b, c) to p (Ericson, Real-Time Collision Detection 5.1.5).
pub fn closest_on_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> Vector3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// A triangle mesh with a uniform grid over triangle bounding boxes.
#[derive(Debug, Clone)]
pub struct SurfaceIndex {
    vertices: Vec<Vector3<f64>>,
    triangles: Vec<[u32; 3]>,
    origin: Vector3<f64>,
    cell: f64,
    dims: [usize; 3],
    cells: Vec<Vec<u32>>,
}

/// A mesh that cannot be indexed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CloudError {
    #[error("the surface mesh has no triangles")]
    EmptyMesh,
    #[error("the cloud has no finite points")]
    EmptyCloud,
    #[error("a triangle refers to vertex {0}, beyond the mesh's vertices")]
    BadIndex(u32),
}

impl SurfaceIndex {
    pub fn new(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Result<Self, CloudError> {
        if triangles.is_empty() {
            return Err(CloudError::EmptyMesh);
        }
        let n = vertices.len() as u32;
        if let Some(&bad) = triangles.iter().flatten().find(|&&i| i >= n) {
            return Err(CloudError::BadIndex(bad));
        }
        let vertices: Vec<Vector3<f64>> = vertices.iter().map(|p| p.coords).collect();
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        let mut edge = 0.0;
        for t in triangles {
            for &i in t {
                lo = lo.inf(&vertices[i as usize]);
                hi = hi.sup(&vertices[i as usize]);
            }
            edge += (vertices[t[1] as usize] - vertices[t[0] as usize]).norm();
        }
        // Cells of about four mean edge lengths.
        let cell = (4.0 * edge / triangles.len() as f64).max(1e-9);
        let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / cell).floor() as usize + 1).min(4096));
        let mut cells = vec![Vec::new(); dims[0] * dims[1] * dims[2]];
        let idx = |v: &Vector3<f64>, k: usize| {
            (((v[k] - lo[k]) / cell).floor().max(0.0) as usize).min(dims[k] - 1)
        };
        for (ti, t) in triangles.iter().enumerate() {
            let (mut a, mut b) = (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            );
            for &i in t {
                a = a.inf(&vertices[i as usize]);
                b = b.sup(&vertices[i as usize]);
            }
            for z in idx(&a, 2)..=idx(&b, 2) {
                for y in idx(&a, 1)..=idx(&b, 1) {
                    for x in idx(&a, 0)..=idx(&b, 0) {
                        cells[(z * dims[1] + y) * dims[0] + x].push(ti as u32);
                    }
                }
            }
        }
        Ok(Self {
            vertices,
            triangles: triangles.to_vec(),
            origin: lo,
            cell,
            dims,
            cells,
        })
    }

    /// The closest surface point to `p` (exact; `p` may lie outside the grid).
    pub fn closest(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let dims = self.dims.map(|d| d as i64);
        let c = [0, 1, 2]
            .map(|k| (((p[k] - self.origin[k]) / self.cell).floor() as i64).clamp(0, dims[k] - 1));
        let mut best = (f64::INFINITY, *p);
        let max_ring = dims.iter().copied().max().unwrap_or(1);
        for ring in 0..=max_ring {
            let lo = [0, 1, 2].map(|k| (c[k] - ring).max(0));
            let hi = [0, 1, 2].map(|k| (c[k] + ring).min(dims[k] - 1));
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let on_shell = (x - c[0]).abs() == ring
                            || (y - c[1]).abs() == ring
                            || (z - c[2]).abs() == ring;
                        if !on_shell {
                            continue;
                        }
                        let cell = ((z * dims[1] + y) * dims[0] + x) as usize;
                        for &t in &self.cells[cell] {
                            let [a, b, cc] =
                                self.triangles[t as usize].map(|i| self.vertices[i as usize]);
                            let q = closest_on_triangle(p, &a, &b, &cc);
                            let d = (q - p).norm_squared();
                            if d < best.0 {
                                best = (d, q);
                            }
                        }
                    }
                }
            }
            // Unexamined triangles lie outside the examined block of cells; bound their
            // distance by p's distance to the block's faces that have cells beyond them.
            let mut bound = f64::INFINITY;
            for k in 0..3 {
                let face_lo = self.origin[k] + lo[k] as f64 * self.cell;
                let face_hi = self.origin[k] + (hi[k] + 1) as f64 * self.cell;
                if lo[k] > 0 {
                    bound = bound.min((p[k] - face_lo).max(0.0));
                }
                if hi[k] < dims[k] - 1 {
                    bound = bound.min((face_hi - p[k]).max(0.0));
                }
            }
            if best.0 <= bound * bound {
                break;
            }
        }
        best.1
    }
}

/// Distance statistics of a cloud to the surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CloudErrors {
    pub points: usize,
    pub rmse_m: f64,
    pub mean_m: f64,
    pub median_m: f64,
}

/// Distances from every point to the surface.
pub fn distances(points: &[Vector3<f64>], surface: &SurfaceIndex) -> Vec<f64> {
    points
        .iter()
        .map(|p| (surface.closest(p) - p).norm())
        .collect()
}

pub fn stats(d: &[f64]) -> CloudErrors {
    let n = d.len().max(1) as f64;
    CloudErrors {
        points: d.len(),
        rmse_m: (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
        mean_m: d.iter().sum::<f64>() / n,
        median_m: crate::median(&mut d.to_vec()).unwrap_or(f64::NAN),
    }
}

/// Rigid point-to-surface ICP: `iterations` rounds of closest points + Umeyama (no scale),
/// stopping early when the RMSE improves by less than `tolerance` (m). Returns the
/// transform (cloud → surface) and the moved points.
pub fn icp(
    points: &[Vector3<f64>],
    surface: &SurfaceIndex,
    iterations: usize,
    tolerance: f64,
) -> Result<(Similarity, Vec<Vector3<f64>>), CloudError> {
    if points.is_empty() {
        return Err(CloudError::EmptyCloud);
    }
    let mut total = Similarity {
        rotation: nalgebra::Rotation3::identity(),
        translation: Vector3::zeros(),
        scale: 1.0,
    };
    let mut moved = points.to_vec();
    let mut last = f64::INFINITY;
    for _ in 0..iterations {
        let targets: Vec<Vector3<f64>> = moved.iter().map(|p| surface.closest(p)).collect();
        let rmse = (moved
            .iter()
            .zip(&targets)
            .map(|(a, b)| (a - b).norm_squared())
            .sum::<f64>()
            / moved.len() as f64)
            .sqrt();
        if last - rmse < tolerance {
            break;
        }
        last = rmse;
        let Ok(step) = umeyama(&moved, &targets, false) else {
            break;
        };
        moved = moved.iter().map(|p| step.apply(p)).collect();
        total = Similarity {
            rotation: step.rotation * total.rotation,
            translation: step.rotation * total.translation + step.translation,
            scale: 1.0,
        };
    }
    Ok((total, moved))
}

/// Points hashed into cubes of side `cell`, for "is any point within `radius` of q"
/// (radius ≤ cell, so the 27 cubes around q's hold every candidate).
#[derive(Debug, Clone)]
pub struct PointGrid {
    cell: f64,
    cells: std::collections::HashMap<[i64; 3], Vec<Vector3<f64>>>,
}

fn cube(p: &Vector3<f64>, cell: f64) -> [i64; 3] {
    [
        (p.x / cell).floor() as i64,
        (p.y / cell).floor() as i64,
        (p.z / cell).floor() as i64,
    ]
}

impl PointGrid {
    /// The finite points of `points` in cubes of side `cell` (m, > 0).
    pub fn new(points: &[Vector3<f64>], cell: f64) -> Self {
        assert!(cell > 0.0, "PointGrid cell must be positive");
        let mut cells: std::collections::HashMap<[i64; 3], Vec<Vector3<f64>>> =
            std::collections::HashMap::new();
        for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
            cells.entry(cube(p, cell)).or_default().push(*p);
        }
        Self { cell, cells }
    }

    /// Whether a point of the grid lies within `radius` of `q` (radius > cell is clamped
    /// to the cell, the farthest the 27 neighbouring cubes cover).
    pub fn any_within(&self, q: &Vector3<f64>, radius: f64) -> bool {
        let r2 = radius.min(self.cell).powi(2);
        let c = cube(q, self.cell);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(pts) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                        && pts.iter().any(|p| (p - q).norm_squared() <= r2)
                    {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// One point per cube of side `cell` (the first in order): a sample of a surface seen
/// from many frames in which each area counts once, however often or closely it was seen.
pub fn thin(points: &[Vector3<f64>], cell: f64) -> Vec<Vector3<f64>> {
    let mut taken = std::collections::HashSet::new();
    points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()) && taken.insert(cube(p, cell)))
        .copied()
        .collect()
}

/// A map's accuracy and completeness at one distance τ: precision, the share of the
/// map's points within τ of the true surface; recall, the share of the seen surface
/// (a thinned sample of it) within τ of a map point; F-score, their harmonic mean. An
/// RMSE alone rewards a map that kept only its best few points; recall does not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Completeness {
    pub tau_m: f64,
    pub precision: f64,
    pub recall: f64,
    pub f_score: f64,
}

/// [`Completeness`] of a map at `tau` (m, > 0), from its points' distances to the surface
/// (as [`distances`] gives them) and the seen surface's sample.
pub fn completeness(
    map: &[Vector3<f64>],
    map_to_surface: &[f64],
    seen: &[Vector3<f64>],
    tau: f64,
) -> Completeness {
    let share = |hits: usize, n: usize| if n == 0 { 0.0 } else { hits as f64 / n as f64 };
    let precision = share(
        map_to_surface.iter().filter(|&&d| d <= tau).count(),
        map_to_surface.len(),
    );
    let grid = PointGrid::new(map, tau);
    let recall = share(
        seen.iter().filter(|q| grid.any_within(q, tau)).count(),
        seen.len(),
    );
    let f_score = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    Completeness {
        tau_m: tau,
        precision,
        recall,
        f_score,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force: any point within r.
    fn any_within_brute(points: &[Vector3<f64>], q: &Vector3<f64>, r: f64) -> bool {
        points.iter().any(|p| (p - q).norm() <= r)
    }

    #[test]
    fn the_grid_answers_as_brute_force_does() {
        // A deterministic scatter (a Weyl sequence) across cube boundaries, negative
        // coordinates included.
        let pts: Vec<Vector3<f64>> = (0..400)
            .map(|i| {
                let f = i as f64;
                Vector3::new(
                    (f * 0.618_034).fract() * 0.02 - 0.01,
                    (f * 0.414_214).fract() * 0.02 - 0.01,
                    (f * 0.732_051).fract() * 0.004 - 0.002,
                )
            })
            .collect();
        let grid = PointGrid::new(&pts, 0.001);
        let mut hits = 0;
        for i in 0..2000 {
            let f = i as f64 + 0.5;
            let q = Vector3::new(
                (f * 0.236_068).fract() * 0.022 - 0.011,
                (f * 0.645_751).fract() * 0.022 - 0.011,
                (f * 0.162_278).fract() * 0.006 - 0.003,
            );
            let want = any_within_brute(&pts, &q, 0.001);
            assert_eq!(grid.any_within(&q, 0.001), want, "query {q:?}");
            hits += usize::from(want);
        }
        // Both answers occur (the test is not vacuous).
        assert!(hits > 100 && hits < 1900, "{hits} hits");
    }

    #[test]
    fn thinning_keeps_one_point_per_cube() {
        let pts = vec![
            Vector3::new(0.0001, 0.0001, 0.0),
            Vector3::new(0.0004, 0.0002, 0.0),
            Vector3::new(0.0006, 0.0001, 0.0),
            Vector3::new(-0.0001, 0.0001, 0.0),
            Vector3::new(f64::NAN, 0.0, 0.0),
        ];
        let kept = thin(&pts, 0.0005);
        assert_eq!(kept, vec![pts[0], pts[2], pts[3]]);
    }

    #[test]
    fn half_a_seen_patch_mapped_is_half_recall() {
        // The seen surface: a 20 × 20 grid at 1 mm; the map: its left half, 0.3 mm off the
        // surface, plus 10 points 5 mm off (spikes).
        let seen: Vec<Vector3<f64>> = (0..400)
            .map(|i| Vector3::new((i % 20) as f64 * 1e-3, (i / 20) as f64 * 1e-3, 0.0))
            .collect();
        let mut map: Vec<Vector3<f64>> = seen
            .iter()
            .filter(|p| p.x < 0.0095)
            .map(|p| p + Vector3::new(0.0, 0.0, 3e-4))
            .collect();
        let mut d = vec![3e-4; map.len()];
        for k in 0..10 {
            map.push(Vector3::new(0.001 * k as f64, 0.0, 5e-3));
            d.push(5e-3);
        }
        let c = completeness(&map, &d, &seen, 5e-4);
        assert_eq!(c.recall, 0.5);
        assert_eq!(c.precision, 200.0 / 210.0);
        let f = 2.0 * c.precision * c.recall / (c.precision + c.recall);
        assert!((c.f_score - f).abs() < 1e-15);
        // At 0.2 mm nothing of the map is close enough.
        let c = completeness(&map, &d, &seen, 2e-4);
        assert_eq!((c.precision, c.recall, c.f_score), (0.0, 0.0, 0.0));
    }
}
