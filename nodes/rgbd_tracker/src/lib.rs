//! RGB-D frame-to-frame tracking in the depth's own (unknown) scale (paper §II.B,
//! eq. 6–8): the motion `T` taking points of frame i into camera i+1 minimises
//!
//! - the geometric residual `D_{i+1}(W(p, T)) − [T · π⁻¹(p, D_i(p))]_z` (eq. 6), and
//! - the photometric residual `I_{i+1}(W(p, T)) − (α·I_i(p) + β)` (eq. 8 with a per-frame
//!   affine brightness change: the light moves with the scope and exposure drifts),
//!
//! by Gauss–Newton over 6 + 2 parameters, coarse to fine on an image pyramid, with Huber
//! weights on residuals whitened by their robust (MAD) spread. Every threshold is relative
//! to the reference frame's median depth, because that depth's unit is unknown. The result
//! carries its covariance; a failure is reported with its reason instead of a pose.

use std::sync::{Arc, Mutex};

pub mod stream;
pub use stream::{DualTracker, Failure, FramePoses, RestartingOdometry, StaleFrame, StampMatcher};

use nalgebra::{Isometry3, Matrix6, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

pub use metriscope_camera::Camera;

/// The camera, usable for tracking: valid ([`Camera::validate`]) and at least 16×16.
fn check_camera(cam: &Camera) -> Result<(), TrackError> {
    cam.validate()
        .map_err(|e| TrackError::Input(e.to_string()))?;
    if cam.width < 16 || cam.height < 16 {
        return Err(TrackError::Input(format!(
            "camera {}x{} is too small to track",
            cam.width, cam.height
        )));
    }
    Ok(())
}

/// Tracker settings. Scale-dependent ones are fractions of the reference's median depth.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Pyramid levels (each half the previous size).
    pub levels: usize,
    /// Gauss–Newton iterations per level, coarsest first.
    pub iterations: Vec<usize>,
    /// Use every n-th pixel (in x and y) of the finest level, and every (n − 1)-th of the
    /// next one (the coarser levels use all pixels).
    pub finest_stride: usize,
    /// Huber threshold in units of the robust residual spread.
    pub huber: f64,
    /// Relative weight of the photometric term against the geometric one (both whitened).
    pub photometric_weight: f64,
    /// Fail when fewer than this fraction of the reference's valid pixels have a match.
    pub min_overlap: f64,
    /// Fail when fewer than this fraction of the matches are inliers (|r| < 3 σ).
    pub min_inliers: f64,
    /// Largest plausible motion between consecutive frames: translation as a fraction of
    /// the median depth, and rotation (rad).
    pub max_translation: f64,
    pub max_rotation: f64,
    /// Fail when the final robust spread of the geometric residuals exceeds this fraction
    /// of the median depth (the two depth maps do not agree: wrong match or bad depth),
    /// or that of the photometric residuals exceeds this many grey levels / 255.
    pub max_geometric_sigma: f64,
    pub max_photometric_sigma: f64,
    /// Estimate a depth gain of the current frame against the reference (for depth from
    /// a monocular network, whose scale drifts between frames).
    pub depth_gain: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            levels: 3,
            iterations: vec![10, 8, 5],
            finest_stride: 3,
            huber: 1.345,
            photometric_weight: 1.0,
            min_overlap: 0.3,
            min_inliers: 0.5,
            max_translation: 0.25,
            max_rotation: 0.35,
            max_geometric_sigma: 0.02,
            max_photometric_sigma: 0.05,
            depth_gain: true,
        }
    }
}

impl TrackerConfig {
    /// For depth from a monocular network (the shipped pipeline): the photometric term
    /// weighs 100× the geometric one. Network depth is temporally inconsistent by a few
    /// per cent of the depth, with smooth (not noise-like) structure, while the depth
    /// change between frames is well under 1 %: the geometric term mostly fits that
    /// inconsistency, and pulls the motion with it. On six held-out simulated scenes
    /// with the shipped weights this took the ATE (after Sim(3) alignment) from 1.4–5.6 %
    /// of the path to 0.9–2.5 % (`ddso_scale`'s `tests/network_scale.rs` prints both).
    /// With ground-truth depth the default weighting is the better one.
    pub fn network_depth() -> Self {
        Self {
            photometric_weight: 100.0,
            ..Self::default()
        }
    }
}

/// One pyramid level of a frame.
#[derive(Debug, Clone)]
struct Level {
    cam: Camera,
    gray: Vec<f32>,
    depth: Vec<f32>,
    /// Unit-depth undistorted ray (x, y) of every pixel (shared by all frames of a camera).
    rays: Rays,
}

/// A frame ready for tracking: grey image and depth (any unit, NaN/≤ 0 = none) with
/// their pyramids.
#[derive(Debug, Clone)]
pub struct Frame {
    levels: Vec<Level>,
    /// Median of the valid depths (the scale every gate is relative to).
    pub median_depth: f64,
}

/// Why a frame could not be built or a pair not tracked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error("{0}")]
    Input(String),
    #[error("tracking failed: {0}")]
    Failed(String),
}

impl Frame {
    /// From rgb8 (or grey when `rgb.len() == w·h`) and depth of the camera's size.
    pub fn new(cam: &Camera, rgb: &[u8], depth: &[f32], levels: usize) -> Result<Self, TrackError> {
        let rays = rays(cam)?;
        let n = cam.width as usize * cam.height as usize;
        if depth.len() != n {
            return Err(TrackError::Input(format!(
                "depth has {} values, the camera is {}x{}",
                depth.len(),
                cam.width,
                cam.height
            )));
        }
        let gray: Vec<f32> = if rgb.len() == 3 * n {
            rgb.chunks_exact(3)
                .map(|p| {
                    (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
                        / 255.0
                })
                .collect()
        } else if rgb.len() == n {
            rgb.iter().map(|&v| f32::from(v) / 255.0).collect()
        } else {
            return Err(TrackError::Input(format!(
                "image has {} bytes, expected {} (rgb8) or {n} (mono8) for {}x{}",
                rgb.len(),
                3 * n,
                cam.width,
                cam.height
            )));
        };
        let depth: Vec<f32> = depth
            .iter()
            .map(|&d| {
                if d.is_finite() && d > 0.0 {
                    d
                } else {
                    f32::NAN
                }
            })
            .collect();
        let mut valid: Vec<f32> = depth.iter().copied().filter(|d| d.is_finite()).collect();
        if valid.len() < n / 10 {
            return Err(TrackError::Input(format!(
                "only {} of {n} depth values are valid",
                valid.len()
            )));
        }
        let mid = valid.len() / 2;
        let median_depth = f64::from(*valid.select_nth_unstable_by(mid, f32::total_cmp).1);
        let levels = levels.max(1);
        let mut out = Vec::with_capacity(levels);
        let mut level = Level {
            cam: *cam,
            rays,
            gray,
            depth,
        };
        for l in 0..levels {
            let next = if l + 1 < levels && level.cam.width >= 32 && level.cam.height >= 32 {
                Some(level.downsample()?)
            } else {
                None
            };
            out.push(level);
            match next {
                Some(n) => level = n,
                None => break,
            }
        }
        Ok(Self {
            levels: out,
            median_depth,
        })
    }
}

/// Specular highlights: pixels where any channel reaches `threshold` (0–255), dilated
/// by `dilation` pixels. The light sits at the scope tip, so a highlight sits where the
/// surface faces the scope and slides over the tissue as the scope moves: tracked, it
/// pulls the motion towards zero. Masked before tracking (their depth made invalid),
/// they no longer bias the scale from network depth (README, "RGB-D tracker and DDSO
/// scale"); a threshold above 255 masks nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HighlightMask {
    pub threshold: u16,
    pub dilation: usize,
}

impl HighlightMask {
    /// Whether any pixel can be a highlight (a threshold above 255 turns the mask off).
    pub fn is_on(&self) -> bool {
        self.threshold <= 255
    }

    /// The highlights of a `width` × `height` rgb8 (or mono8) image, row major.
    pub fn pixels(
        &self,
        width: usize,
        height: usize,
        image: &[u8],
    ) -> Result<Vec<bool>, TrackError> {
        let n = width * height;
        let channels = match image.len() {
            l if l == 3 * n && n > 0 => 3,
            l if l == n && n > 0 => 1,
            l => {
                return Err(TrackError::Input(format!(
                    "image has {l} bytes, expected {} (rgb8) or {n} (mono8) for {width}x{height}",
                    3 * n
                )));
            }
        };
        let bright: Vec<bool> = image
            .chunks_exact(channels)
            .map(|p| p.iter().any(|&c| u16::from(c) >= self.threshold))
            .collect();
        // Separable square dilation: along rows, then along columns.
        let r = self.dilation;
        let mut rows = vec![false; n];
        for y in 0..height {
            for x in (0..width).filter(|&x| bright[y * width + x]) {
                let (lo, hi) = (x.saturating_sub(r), (x + r).min(width - 1));
                rows[y * width + lo..=y * width + hi].fill(true);
            }
        }
        let mut out = vec![false; n];
        for y in 0..height {
            for x in (0..width).filter(|&x| rows[y * width + x]) {
                for yy in y.saturating_sub(r)..=(y + r).min(height - 1) {
                    out[yy * width + x] = true;
                }
            }
        }
        Ok(out)
    }

    /// Makes `depth` (of the image's size) invalid at the highlights of `image`, so the
    /// tracker uses them neither as reference pixels nor as matches. Returns how many
    /// pixels are highlights.
    pub fn mask_depth(
        &self,
        width: usize,
        height: usize,
        image: &[u8],
        depth: &mut [f32],
    ) -> Result<usize, TrackError> {
        if depth.len() != width * height {
            return Err(TrackError::Input(format!(
                "depth has {} values, the image is {width}x{height}",
                depth.len()
            )));
        }
        let pixels = self.pixels(width, height, image)?;
        let mut n = 0;
        for (d, _) in depth.iter_mut().zip(&pixels).filter(|(_, h)| **h) {
            *d = f32::NAN;
            n += 1;
        }
        Ok(n)
    }
}

/// The rays of a camera, computed once per calibration (undistorting every pixel costs
/// more than tracking a frame) and shared.
type Rays = Arc<Vec<(f32, f32)>>;

/// The rays of a usable camera. A calibration is checked ([`check_camera`]) and its rays
/// computed the first time it is seen, not per frame.
fn rays(cam: &Camera) -> Result<Rays, TrackError> {
    static CACHE: Mutex<Vec<(Camera, Rays)>> = Mutex::new(Vec::new());
    let mut cache = CACHE.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((_, r)) = cache.iter().find(|(c, _)| c == cam) {
        return Ok(r.clone());
    }
    check_camera(cam)?;
    let r = Arc::new(compute_rays(cam));
    // A handful of calibrations × pyramid levels; a changing camera_info must not grow it.
    if cache.len() >= 16 {
        cache.remove(0);
    }
    cache.push((*cam, r.clone()));
    Ok(r)
}

fn compute_rays(cam: &Camera) -> Vec<(f32, f32)> {
    let mut r = Vec::with_capacity(cam.width as usize * cam.height as usize);
    for v in 0..cam.height {
        for u in 0..cam.width {
            // NaN where undistortion does not converge (never inside a validated
            // camera's image): such a pixel is never matched.
            let (x, y) = cam.ray(f64::from(u), f64::from(v));
            r.push((x as f32, y as f32));
        }
    }
    r
}

impl Level {
    /// 2×2 block means; depth averages the valid values of a block (NaN if none).
    fn downsample(&self) -> Result<Level, TrackError> {
        let cam = self.cam.binned(2);
        let (w, h, sw) = (
            cam.width as usize,
            cam.height as usize,
            self.cam.width as usize,
        );
        let mut gray = vec![0f32; w * h];
        let mut depth = vec![f32::NAN; w * h];
        for y in 0..h {
            for x in 0..w {
                let idx = [
                    2 * y * sw + 2 * x,
                    2 * y * sw + 2 * x + 1,
                    (2 * y + 1) * sw + 2 * x,
                    (2 * y + 1) * sw + 2 * x + 1,
                ];
                gray[y * w + x] = idx.iter().map(|&i| self.gray[i]).sum::<f32>() / 4.0;
                let (s, c) = idx
                    .iter()
                    .map(|&i| self.depth[i])
                    .filter(|d| d.is_finite())
                    .fold((0.0, 0), |(s, c), d| (s + d, c + 1));
                // A block straddling a depth edge would invent a surface between the two.
                if c == 4 {
                    depth[y * w + x] = s / 4.0;
                }
            }
        }
        Ok(Level {
            rays: rays(&cam)?,
            cam,
            gray,
            depth,
        })
    }

    /// Bilinear value and gradient (∂/∂u, ∂/∂v) of `img` at (u, v); None when a needed
    /// sample is missing (outside or NaN).
    #[inline]
    fn sample(&self, img: &[f32], u: f64, v: f64) -> Option<(f64, f64, f64)> {
        let (w, h) = (self.cam.width as usize, self.cam.height as usize);
        if !(u >= 0.0 && v >= 0.0) || u > (w - 2) as f64 || v > (h - 2) as f64 {
            return None;
        }
        let (x0, y0) = (u as usize, v as usize);
        let (a, b) = (u - x0 as f64, v - y0 as f64);
        let i = y0 * w + x0;
        let (p00, p10, p01, p11) = (
            f64::from(img[i]),
            f64::from(img[i + 1]),
            f64::from(img[i + w]),
            f64::from(img[i + w + 1]),
        );
        let val = (p00 * (1.0 - a) + p10 * a) * (1.0 - b) + (p01 * (1.0 - a) + p11 * a) * b;
        if !val.is_finite() {
            return None;
        }
        let du = (p10 - p00) * (1.0 - b) + (p11 - p01) * b;
        let dv = (p01 - p00) * (1.0 - a) + (p11 - p10) * a;
        Some((val, du, dv))
    }
}

/// A tracked pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// Takes points of the reference camera into the current camera (ᴵT^{i+1}_i), in the
    /// depth's unit.
    pub transform: Isometry3<f64>,
    /// Covariance of the twist (translation, rotation) at the solution, in the depth's
    /// unit and radians (inverse Gauss–Newton Hessian of the whitened residuals).
    pub covariance: Matrix6<f64>,
    /// Brightness change: current ≈ gain · reference + bias.
    pub gain: f64,
    pub bias: f64,
    /// Depth scale of the current frame relative to the reference (1 when disabled).
    pub depth_gain: f64,
    /// Fraction of the reference's valid pixels that matched, and of those, inliers.
    pub overlap: f64,
    pub inliers: f64,
    pub iterations: usize,
    /// Robust spread (1.4826·MAD) of the final residuals: geometric as a fraction of the
    /// median depth, photometric in grey levels / 255.
    pub geometric_sigma: f64,
    pub photometric_sigma: f64,
}

/// Exponential map of a twist (v, ω) as an isometry (SE(3), exact).
pub fn exp_se3(v: &Vector3<f64>, w: &Vector3<f64>) -> Isometry3<f64> {
    let rot = UnitQuaternion::from_scaled_axis(*w);
    let theta = w.norm();
    let t = if theta < 1e-9 {
        *v + 0.5 * w.cross(v)
    } else {
        let k = nalgebra::Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0);
        let a = (1.0 - theta.cos()) / (theta * theta);
        let b = (theta - theta.sin()) / (theta * theta * theta);
        (nalgebra::Matrix3::identity() + k * a + k * k * b) * v
    };
    Isometry3::from_parts(Translation3::from(t), rot)
}

/// Unknowns: twist (v, ω), brightness gain and bias, and the depth gain of the current
/// frame relative to the reference (a monocular network's scale drifts from frame to
/// frame; without this unknown the drift is absorbed by the translation along z).
const P: usize = 9;
type M9 = SMatrix<f64, P, P>;
type V9 = SVector<f64, P>;

/// The pose tracker.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    pub cfg: TrackerConfig,
}

/// The unknowns during the optimisation.
struct Estimate {
    transform: Isometry3<f64>,
    gain: f64,
    bias: f64,
    depth_gain: f64,
}

struct Residual {
    geo: f64,
    photo: f64,
    jg: [f64; P],
    jp: [f64; P],
}

fn median_abs(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, |a, b| a.abs().total_cmp(&b.abs()));
    v[mid].abs()
}

impl Tracker {
    pub fn new(cfg: TrackerConfig) -> Self {
        Self { cfg }
    }

    /// Residuals and Jacobians (twist v, ω, then gain, bias) of every usable pixel of
    /// `level` under `t` (and the brightness `gain`, `bias`).
    fn residuals(
        r: &Level,
        c: &Level,
        x: &Estimate,
        stride: usize,
        scale: f64,
        out: &mut Vec<Residual>,
    ) -> usize {
        let (t, gain, bias, depth_gain) = (&x.transform, x.gain, x.bias, x.depth_gain);
        out.clear();
        let cam = c.cam;
        let rot = t.rotation.to_rotation_matrix();
        let rm = rot.matrix();
        let tr = t.translation.vector;
        let mut candidates = 0;
        let (rw, rh) = (r.cam.width as usize, r.cam.height as usize);
        for v in (1..rh - 1).step_by(stride) {
            for u in (1..rw - 1).step_by(stride) {
                let i = v * rw + u;
                let d = f64::from(r.depth[i]);
                if !d.is_finite() {
                    continue;
                }
                candidates += 1;
                let (rx, ry) = r.rays[i];
                let p = Vector3::new(f64::from(rx) * d, f64::from(ry) * d, d);
                let q = rm * p + tr;
                if q.z <= 1e-3 * scale {
                    continue;
                }
                let (x, y) = (q.x / q.z, q.y / q.z);
                let ((xd, yd), jd) = if cam.is_distorted() {
                    cam.distort_with_jacobian(x, y)
                } else {
                    ((x, y), [1.0, 0.0, 0.0, 1.0])
                };
                let (pu, pv) = (cam.fx * xd + cam.cx, cam.fy * yd + cam.cy);
                let Some((ic, igu, igv)) = c.sample(&c.gray, pu, pv) else {
                    continue;
                };
                let Some((dc, dgu, dgv)) = c.sample(&c.depth, pu, pv) else {
                    continue;
                };
                // ∂(u, v)/∂q through the normalised coordinates and the distortion.
                let iz = 1.0 / q.z;
                let dn = [[iz, 0.0, -x * iz], [0.0, iz, -y * iz]]; // ∂(x, y)/∂q
                let mut duv = [[0.0; 3]; 2];
                for k in 0..3 {
                    let dxd = jd[0] * dn[0][k] + jd[1] * dn[1][k];
                    let dyd = jd[2] * dn[0][k] + jd[3] * dn[1][k];
                    duv[0][k] = cam.fx * dxd;
                    duv[1][k] = cam.fy * dyd;
                }
                // ∂q/∂ξ for a left perturbation: [I | −[q]×].
                let dq = |k: usize| -> [f64; 6] {
                    match k {
                        0 => [1.0, 0.0, 0.0, 0.0, q.z, -q.y],
                        1 => [0.0, 1.0, 0.0, -q.z, 0.0, q.x],
                        _ => [0.0, 0.0, 1.0, q.y, -q.x, 0.0],
                    }
                };
                let rows = [dq(0), dq(1), dq(2)];
                let mut jp = [0.0; P];
                let mut jg = [0.0; P];
                for k in 0..3 {
                    let gi = igu * duv[0][k] + igv * duv[1][k];
                    let gd = depth_gain * (dgu * duv[0][k] + dgv * duv[1][k])
                        - if k == 2 { 1.0 } else { 0.0 };
                    for j in 0..6 {
                        jp[j] += gi * rows[k][j];
                        jg[j] += gd * rows[k][j] / scale;
                    }
                }
                let iref = f64::from(r.gray[i]);
                jp[6] = -iref;
                jp[7] = -1.0;
                jg[8] = dc / scale;
                out.push(Residual {
                    geo: (depth_gain * dc - q.z) / scale,
                    photo: ic - (gain * iref + bias),
                    jg,
                    jp,
                });
            }
        }
        candidates
    }

    /// The motion from `reference` to `current` starting from `initial` (e.g. identity,
    /// or the previous motion for a constant-velocity guess).
    pub fn track(
        &self,
        reference: &Frame,
        current: &Frame,
        initial: &Isometry3<f64>,
    ) -> Result<Motion, TrackError> {
        let cfg = &self.cfg;
        let nl = reference.levels.len().min(current.levels.len());
        if nl == 0 || reference.levels[0].cam != current.levels[0].cam {
            return Err(TrackError::Input(
                "reference and current frames have different cameras".into(),
            ));
        }
        let scale = reference.median_depth;
        let mut t = *initial;
        let (mut gain, mut bias) = (1.0, 0.0);
        let mut res = Vec::new();
        let mut iterations = 0;
        let mut depth_gain = 1.0;
        let mut last_h = M9::identity();
        let (mut overlap, mut inliers) = (0.0, 0.0);
        let (mut sigma_g, mut sigma_p) = (0.0, 0.0);
        for l in (0..nl).rev() {
            let (r, c) = (&reference.levels[l], &current.levels[l]);
            let stride = match l {
                0 => cfg.finest_stride.max(1),
                1 => cfg.finest_stride.saturating_sub(1).max(1),
                _ => 1,
            };
            let iters = cfg
                .iterations
                .get(nl - 1 - l)
                .or(cfg.iterations.last())
                .copied()
                .unwrap_or(5);
            for _ in 0..iters {
                iterations += 1;
                let est = Estimate {
                    transform: t,
                    gain,
                    bias,
                    depth_gain,
                };
                // (Splitting this over the 2 vCPUs here was slower: they share a core.)
                let candidates = Self::residuals(r, c, &est, stride, scale, &mut res);
                let matched = res.len();
                if matched < 64 {
                    return Err(TrackError::Failed(format!(
                        "only {matched} of {candidates} pixels overlap at pyramid level {l}"
                    )));
                }
                // Robust spreads (MAD), floored so a perfect match does not divide by 0.
                let mut g: Vec<f64> = res.iter().map(|x| x.geo).collect();
                let mut p: Vec<f64> = res.iter().map(|x| x.photo).collect();
                let sg = (1.4826 * median_abs(&mut g)).max(1e-5);
                let sp = (1.4826 * median_abs(&mut p)).max(1e-4);
                let (hu, bv, n_in) = accumulate(&res, sg, sp, cfg.photometric_weight, cfg.huber);
                let mut h = M9::zeros();
                let mut k = 0;
                for i in 0..P {
                    for j in i..P {
                        h[(i, j)] = hu[k];
                        h[(j, i)] = hu[k];
                        k += 1;
                    }
                }
                let b = V9::from_column_slice(&bv);
                overlap = matched as f64 / candidates.max(1) as f64;
                (sigma_g, sigma_p) = (sg, sp);
                inliers = n_in as f64 / matched as f64;
                // Levenberg damping keeps the first coarse steps sane.
                let mut hd = h;
                for k in 0..P {
                    hd[(k, k)] *= 1.0 + 1e-4;
                }
                if !cfg.depth_gain {
                    // Held at 1: a stiff prior instead of a smaller system.
                    hd[(8, 8)] += 1e12;
                }
                let Some(delta) = hd.cholesky().map(|ch| ch.solve(&(-b))) else {
                    return Err(TrackError::Failed(format!(
                        "the problem is degenerate at pyramid level {l} (textureless, flat or no overlap)"
                    )));
                };
                last_h = h;
                let v = Vector3::new(delta[0], delta[1], delta[2]);
                let w = Vector3::new(delta[3], delta[4], delta[5]);
                t = exp_se3(&v, &w) * t;
                gain += delta[6];
                bias += delta[7];
                depth_gain += delta[8];
                if !(t.translation.vector.iter().all(|x| x.is_finite()) && gain.is_finite()) {
                    return Err(TrackError::Failed("the solution diverged (NaN)".into()));
                }
                if v.norm() < 1e-5 * scale && w.norm() < 1e-5 {
                    break;
                }
            }
        }
        let moved = t.translation.vector.norm() / scale;
        let turned = t.rotation.angle();
        if moved > cfg.max_translation || turned > cfg.max_rotation {
            return Err(TrackError::Failed(format!(
                "implausible motion between consecutive frames: {:.3} × the median depth, {:.1}°",
                moved,
                turned.to_degrees()
            )));
        }
        if overlap < cfg.min_overlap {
            return Err(TrackError::Failed(format!(
                "only {:.0} % of the reference overlaps the current frame",
                overlap * 100.0
            )));
        }
        if inliers < cfg.min_inliers {
            return Err(TrackError::Failed(format!(
                "only {:.0} % of the matches are inliers",
                inliers * 100.0
            )));
        }
        if sigma_g > cfg.max_geometric_sigma || sigma_p > cfg.max_photometric_sigma {
            return Err(TrackError::Failed(format!(
                "the frames do not agree after alignment: residual spread {:.2} % of the depth, \
                 {:.1} grey levels",
                sigma_g * 100.0,
                sigma_p * 255.0
            )));
        }
        if !(0.5..2.0).contains(&depth_gain) {
            return Err(TrackError::Failed(format!(
                "implausible depth scale change between frames ({depth_gain:.2})"
            )));
        }
        if !(0.2..5.0).contains(&gain) {
            return Err(TrackError::Failed(format!(
                "implausible brightness change (gain {gain:.2})"
            )));
        }
        let cov = last_h
            .try_inverse()
            .map(|m| m.fixed_view::<6, 6>(0, 0).into_owned())
            .ok_or_else(|| TrackError::Failed("singular information matrix".into()))?;
        Ok(Motion {
            transform: t,
            covariance: cov,
            gain,
            bias,
            depth_gain,
            overlap,
            inliers,
            iterations,
            geometric_sigma: sigma_g,
            photometric_sigma: sigma_p,
        })
    }
}

/// When to replace the keyframe (fractions of the keyframe's median depth, radians,
/// overlap fraction).
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframePolicy {
    pub max_translation: f64,
    pub max_rotation: f64,
    pub min_overlap: f64,
}

impl Default for KeyframePolicy {
    fn default() -> Self {
        Self {
            max_translation: 0.05,
            max_rotation: 0.1,
            min_overlap: 0.8,
        }
    }
}

/// Visual odometry: every frame is tracked against the current keyframe (not the
/// previous frame), so the error accumulates per keyframe instead of per frame; the
/// keyframe moves on when the scope has moved or turned enough, or the overlap shrinks.
///
/// Camera poses start at the first frame; each frame's step from the previous one is
/// expressed in *that frame's* depth unit (the keyframe-unit step divided by the frame's
/// depth gain). With depth of a fixed unit this is simply the depth's unit; with depth
/// from a monocular network, whose scale drifts with the view (up to 27 % within 150
/// simulated frames, 0.1 % per frame), the trajectory's unit follows the depth, so the
/// motion over the last frames is in the current depth's unit — the unit DDSO must scale.
/// In keyframe units instead, every frame was scaled like its keyframe (tested with a
/// drifting ground-truth depth in `tests/sim_tracking.rs`).
#[derive(Debug, Clone)]
pub struct Odometry {
    pub tracker: Tracker,
    pub policy: KeyframePolicy,
    keyframe: Option<Frame>,
    /// Motion keyframe → latest frame (keyframe units; the next frame's initial guess).
    last: Isometry3<f64>,
    /// The latest frame's camera pose.
    pose: Isometry3<f64>,
    restart_pose: Option<Isometry3<f64>>,
}

impl Odometry {
    pub fn new(tracker: Tracker, policy: KeyframePolicy) -> Self {
        Self {
            tracker,
            policy,
            keyframe: None,
            last: Isometry3::identity(),
            pose: Isometry3::identity(),
            restart_pose: None,
        }
    }

    /// Starts over: the next frame becomes the first keyframe at `pose`.
    pub fn reset(&mut self, pose: Isometry3<f64>) {
        self.keyframe = None;
        self.last = Isometry3::identity();
        self.restart_pose = Some(pose);
    }

    /// Tracks `frame`; returns its camera pose and the motion from the keyframe.
    pub fn push(&mut self, frame: Frame) -> Result<(Isometry3<f64>, Option<Motion>), TrackError> {
        let Some(kf) = &self.keyframe else {
            self.pose = self.restart_pose.take().unwrap_or_else(Isometry3::identity);
            self.keyframe = Some(frame);
            self.last = Isometry3::identity();
            return Ok((self.pose, None));
        };
        let m = self.tracker.track(kf, &frame, &self.last)?;
        // The step previous frame → this frame in the keyframe's camera, keyframe units,
        // then in this frame's depth unit.
        let mut step = self.last * m.transform.inverse();
        step.translation.vector /= m.depth_gain;
        self.pose *= step;
        let moved = m.transform.translation.vector.norm() / kf.median_depth;
        let switch = moved > self.policy.max_translation
            || m.transform.rotation.angle() > self.policy.max_rotation
            || m.overlap < self.policy.min_overlap;
        if switch {
            // The new keyframe is this frame: it was just tracked, so its pose is known.
            self.keyframe = Some(frame);
            self.last = Isometry3::identity();
        } else {
            self.last = m.transform;
        }
        Ok((self.pose, Some(m)))
    }
}

/// Upper triangle of JᵀWJ, JᵀWr and the inlier count of some residuals (the hot loop).
fn accumulate(
    res: &[Residual],
    sg: f64,
    sp: f64,
    photometric_weight: f64,
    huber: f64,
) -> ([f64; P * (P + 1) / 2], [f64; P], usize) {
    let mut hu = [0.0f64; P * (P + 1) / 2];
    let mut bv = [0.0f64; P];
    let mut n_in = 0usize;
    for x in res {
        let (zg, zp) = (x.geo / sg, x.photo / sp);
        if zg.abs() < 3.0 && zp.abs() < 3.0 {
            n_in += 1;
        }
        let wg = huber_weight(zg, huber) / (sg * sg);
        let wp = photometric_weight * huber_weight(zp, huber) / (sp * sp);
        let mut k = 0;
        for i in 0..P {
            let (gi, pi) = (wg * x.jg[i], wp * x.jp[i]);
            bv[i] += gi * x.geo + pi * x.photo;
            for j in i..P {
                hu[k] += gi * x.jg[j] + pi * x.jp[j];
                k += 1;
            }
        }
    }
    (hu, bv, n_in)
}

#[inline]
fn huber_weight(z: f64, k: f64) -> f64 {
    let a = z.abs();
    if a <= k { 1.0 } else { k / a }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn highlight_mask_covers_the_bright_pixels_and_their_dilation() {
        let (w, h) = (12, 9);
        let mut rgb = vec![100u8; 3 * w * h];
        // One pixel with a saturated green channel at (5, 4), one just below threshold.
        rgb[3 * (4 * w + 5) + 1] = 255;
        rgb[3 * (w + 10)] = 244;
        let m = HighlightMask {
            threshold: 245,
            dilation: 1,
        };
        let px = m.pixels(w, h, &rgb).expect("mask");
        for y in 0..h {
            for x in 0..w {
                let want = (4..=6).contains(&x) && (3..=5).contains(&y);
                assert_eq!(px[y * w + x], want, "({x}, {y})");
            }
        }
        // At the image border the dilation is clipped; mono8 works the same way.
        let mut mono = vec![0u8; w * h];
        mono[0] = 250;
        let px = m.pixels(w, h, &mono).expect("mono");
        let set: Vec<usize> = (0..w * h).filter(|&i| px[i]).collect();
        assert_eq!(set, vec![0, 1, w, w + 1]);
        let mut depth = vec![1.0f32; w * h];
        assert_eq!(m.mask_depth(w, h, &mono, &mut depth).expect("depth"), 4);
        assert!(depth[w + 1].is_nan() && depth[2] == 1.0);
        // Off masks nothing, even saturated pixels.
        let off = HighlightMask {
            threshold: 256,
            dilation: 2,
        };
        assert!(!off.is_on() && m.is_on());
        assert!(
            !off.pixels(w, h, &vec![255u8; w * h])
                .expect("off")
                .iter()
                .any(|&b| b)
        );
        // Wrong sizes are named.
        let e = m.pixels(w, h, &rgb[1..]).expect_err("short image");
        assert!(e.to_string().contains("12x9"), "{e}");
        let e = m
            .mask_depth(w, h, &mono, &mut depth[1..])
            .expect_err("short depth");
        assert!(e.to_string().contains("depth has 107"), "{e}");
    }
}
