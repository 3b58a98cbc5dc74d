//! Frame-to-model tracking (ElasticFusion's `RGBDOdometry`, on the CPU): the motion of the
//! current frame against the model predicted at a guessed pose, minimising
//!
//! - point-to-plane ICP `n_m · (T p − v_m)`, with projective association and gates on
//!   distance (a fraction of the depth, not ElasticFusion's 0.1 m) and normal angle, and
//! - a photometric term `I_m(π(T p)) − (a·I_c(p) + b)` on the model's grey levels, with an
//!   affine brightness change (the light moves with the scope, exposure drifts),
//!
//! jointly, by Gauss–Newton on a 3-level pyramid (coarse to fine), with Huber weights on
//! residuals whitened by their robust (MAD) spread, and optionally a weak prior that
//! keeps the motion near the guess (the robot's kinematics).
//!
//! **Depth scale.** Optionally the frame's depth is scaled too (`p → s·p`, a seventh
//! degree of freedom, with a prior on `ln s` around 0). Metric depth from a network and a
//! kinematic scale is consistent in shape from frame to frame but not in unit: a scale
//! that jumps a few percent between frames moves every point along its ray, which ICP
//! alone reads as motion along the axis. The two differ in the image: motion along the
//! axis magnifies it, a depth scale does not, so the photometric term (and the relief,
//! for ICP) tells them apart.
//!
//! **Weighting.** ElasticFusion solves `A_rgb + w²·A_icp` with `w = 10`: the ICP residual
//! counts ten times the photometric one. Its ICP residuals are metres at Kinect range
//! (1–3 m), its photometric ones intensities, so `w` mixes units and would not carry over
//! to a 50 mm scene. Here both residuals are whitened first (unit-free), and the
//! photometric information is weighted by `1/w² = 0.01` — ElasticFusion's ratio, now
//! independent of the scene's size and the image's brightness.

use nalgebra::{Isometry3, Matrix6, SMatrix, SVector, Vector3};

use crate::frame::{Level, p3, v3, valid3};

/// Tracking settings; distances are fractions of the current frame's median depth.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackConfig {
    /// Gauss–Newton iterations per level, finest first (ElasticFusion: 10, 5, 4).
    pub iterations: Vec<usize>,
    /// Use every n-th pixel (x and y) of the finest level.
    pub finest_stride: usize,
    /// ICP association gates: point distance (fraction of the depth) and normal angle (rad).
    pub icp_distance: f64,
    pub icp_max_angle: f64,
    /// Information weight of the whitened photometric residuals against the ICP ones.
    pub photometric_weight: f64,
    /// Smallest model grey-level gradient (per pixel, grey 0…1) used by the photometric
    /// term, per level finest first (ElasticFusion: 5, 3, 1 of 255).
    pub min_gradient: Vec<f64>,
    /// Huber threshold in units of the robust spread.
    pub huber: f64,
    /// Fail with fewer ICP inliers than this, or than this fraction of the sampled valid
    /// pixels, at the finest level.
    pub min_inliers: usize,
    pub min_inlier_fraction: f64,
    /// Fail when the solution moves from the guess by more than this (fraction of the
    /// median depth; rad). ElasticFusion rejects 0.3 m steps, about 20 % of its depth.
    pub max_step_translation: f64,
    pub max_step_rotation: f64,
    /// Estimate the frame's depth scale against the model, with this prior standard
    /// deviation on its logarithm around 0 (the depth as given); None: the depth's scale
    /// is trusted.
    pub depth_scale_prior: Option<f64>,
    /// Fail when the depth scale found is further than this from 1 (log).
    pub max_depth_scale_step: f64,
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self {
            iterations: vec![10, 5, 4],
            finest_stride: 2,
            icp_distance: 0.05,
            icp_max_angle: 20f64.to_radians(),
            photometric_weight: 10.0,
            min_gradient: vec![5.0 / 255.0, 3.0 / 255.0, 1.0 / 255.0],
            huber: 1.345,
            min_inliers: 300,
            min_inlier_fraction: 0.25,
            max_step_translation: 0.15,
            max_step_rotation: 15f64.to_radians(),
            depth_scale_prior: None,
            max_depth_scale_step: 0.2,
        }
    }
}

/// A weak prior on the motion: the guess (the robot's relative motion) is right within
/// these standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionPrior {
    /// Metres.
    pub sigma_translation: f64,
    /// Radians.
    pub sigma_rotation: f64,
}

/// A successful solve.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackResult {
    /// Takes points of the current camera into the predicted (guessed) camera.
    pub correction: Isometry3<f64>,
    /// Covariance of the twist (translation m, rotation rad) of the correction.
    pub covariance: Matrix6<f64>,
    /// ICP inliers at the finest level, and how many valid pixels were sampled.
    pub icp_inliers: usize,
    pub sampled: usize,
    /// Pixels in the photometric term at the finest level.
    pub photometric_pixels: usize,
    /// Robust spread of the final residuals: ICP in metres, photometric in grey (0…1).
    pub icp_sigma: f64,
    pub photometric_sigma: f64,
    pub iterations: usize,
    /// Brightness change: model ≈ gain · current + bias.
    pub gain: f64,
    pub bias: f64,
    /// The frame's depth scale against the model (1 unless estimated): the correction
    /// applies to the frame's points scaled by it.
    pub depth_scale: f64,
}

/// Why tracking failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackFailure {
    #[error("too few ICP inliers: {found} of {sampled} sampled pixels (needed {needed})")]
    TooFewInliers {
        found: usize,
        sampled: usize,
        needed: usize,
    },
    #[error(
        "step too large: {translation_fraction:.3} × the median depth and {rotation_deg:.1}° from the guess"
    )]
    StepTooLarge {
        translation_fraction: f64,
        rotation_deg: f64,
    },
    #[error(
        "the problem is degenerate at pyramid level {level} (flat and textureless, or no overlap)"
    )]
    Degenerate { level: usize },
    #[error("depth scale too far from the model's: {depth_scale:.3}")]
    DepthScaleTooLarge { depth_scale: f64 },
    #[error("the solution diverged (not finite)")]
    Diverged,
    #[error("the model shows only {coverage} pixels at the guessed pose")]
    NoModel { coverage: usize },
    #[error("the frame has only {valid} valid depth pixels")]
    NoDepth { valid: usize },
}

// The exponential map is the RGB-D tracker's (same twist order: v, then ω).
pub use rgbd_tracker::exp_se3;

// Twist (6), brightness gain and bias, log depth scale.
const P: usize = 9;
type M8 = SMatrix<f64, P, P>;
type V8 = SVector<f64, P>;

struct Row {
    r: f64,
    j: [f64; P],
}

fn robust_sigma(rows: &[Row], floor: f64) -> f64 {
    if rows.is_empty() {
        return floor;
    }
    let mut a: Vec<f64> = rows.iter().map(|x| x.r.abs()).collect();
    let m = a.len() / 2;
    a.select_nth_unstable_by(m, f64::total_cmp);
    (1.4826 * a[m]).max(floor)
}

fn accumulate(rows: &[Row], sigma: f64, huber: f64, weight: f64, h: &mut M8, b: &mut V8) {
    let k = huber * sigma;
    let inv = weight / (sigma * sigma);
    for row in rows {
        let a = row.r.abs();
        let w = if a <= k { 1.0 } else { k / a } * inv;
        for i in 0..P {
            if row.j[i] == 0.0 {
                continue;
            }
            let wi = w * row.j[i];
            b[i] += wi * row.r;
            for jj in i..P {
                h[(i, jj)] += wi * row.j[jj];
            }
        }
    }
}

/// ICP and photometric rows of one level under the correction `t` (current → predicted
/// camera), brightness (gain, bias) and the frame's depth scale.
#[allow(clippy::too_many_arguments)]
fn rows(
    model: &Level,
    current: &Level,
    t: &Isometry3<f64>,
    gain: f64,
    bias: f64,
    depth_scale: f64,
    stride: usize,
    cfg: &TrackConfig,
    level: usize,
    scale: f64,
    icp: &mut Vec<Row>,
    photo: &mut Vec<Row>,
) -> usize {
    icp.clear();
    photo.clear();
    let rot = t.rotation.to_rotation_matrix();
    let cos_max = cfg.icp_max_angle.cos();
    let min_grad = cfg
        .min_gradient
        .get(level)
        .or(cfg.min_gradient.last())
        .copied()
        .unwrap_or(0.0);
    let gate = cfg.icp_distance * scale;
    let mut sampled = 0;
    for y in (0..current.height).step_by(stride) {
        for x in (0..current.width).step_by(stride) {
            let i = y * current.width + x;
            let pv = &current.vertex[i];
            if !valid3(pv) {
                continue;
            }
            sampled += 1;
            let q = t * (p3(pv) * depth_scale);
            let Some(((u, v), jpi)) = model.cam.project_with_jacobian(&q) else {
                continue;
            };
            let qc = q.coords;
            // ∂q/∂(ln s) = R·s·p = q − t.
            let dq_ds = qc - t.translation.vector;
            // ICP: nearest model pixel.
            if let Some(j) = model.pixel(u, v) {
                let (mv, mn) = (&model.vertex[j], &model.normal[j]);
                if valid3(mv) && valid3(mn) && valid3(&current.normal[i]) {
                    let (mv, mn) = (v3(mv), v3(mn));
                    let diff = qc - mv;
                    let nc = rot * v3(&current.normal[i]);
                    if diff.norm() < gate && nc.dot(&mn) > cos_max {
                        let c = qc.cross(&mn);
                        icp.push(Row {
                            r: mn.dot(&diff),
                            j: [mn.x, mn.y, mn.z, c.x, c.y, c.z, 0.0, 0.0, mn.dot(&dq_ds)],
                        });
                    }
                }
            }
            // Photometric: the model's grey at the projection, where the model's surface
            // is the point's (not an occluder).
            let Some((im, du, dv)) = model.gray_at(u, v) else {
                continue;
            };
            if (du * du + dv * dv).sqrt() < min_grad {
                continue;
            }
            let Some(j) = model.pixel(u, v) else {
                continue;
            };
            if (f64::from(model.vertex[j][2]) - q.z).abs() > gate {
                continue;
            }
            let ic = f64::from(current.gray[i]);
            let gu = [
                du * jpi[0][0] + dv * jpi[1][0],
                du * jpi[0][1] + dv * jpi[1][1],
                du * jpi[0][2] + dv * jpi[1][2],
            ];
            let g = Vector3::new(gu[0], gu[1], gu[2]);
            // ∂q/∂ξ = [I | −[q]×] for a left perturbation: g·(ω × q) = ω·(q × g).
            let c = qc.cross(&g);
            photo.push(Row {
                r: im - (gain * ic + bias),
                j: [g.x, g.y, g.z, c.x, c.y, c.z, -ic, -1.0, g.dot(&dq_ds)],
            });
        }
    }
    sampled
}

/// The frame's depth scale against the model at the guess, to start the solve from: the
/// median ratio of the model's depth to the frame's along the same pixel, over the
/// coarsest level. The ICP gates are a few percent of the depth, and a frame whose unit
/// is further off than that would have no inliers to begin with.
fn initial_log_scale(model: &Level, current: &Level) -> Option<f64> {
    let mut ratios: Vec<f64> = Vec::new();
    for (i, pv) in current.vertex.iter().enumerate() {
        if !valid3(pv) {
            continue;
        }
        let q = p3(pv);
        let Some((u, v)) = model.cam.project(&q) else {
            continue;
        };
        let Some(j) = model.pixel(u, v) else {
            continue;
        };
        let mv = &model.vertex[j];
        if valid3(mv) && valid3(&current.normal[i]) && mv[2] > 0.0 && pv[2] > 0.0 {
            ratios.push((f64::from(mv[2]) / q.z).ln());
        }
    }
    if ratios.len() < 50 {
        return None;
    }
    let m = ratios.len() / 2;
    ratios.select_nth_unstable_by(m, f64::total_cmp);
    Some(ratios[m])
}

/// Tracks `current` (its pyramid) against the model `prediction` (rendered at the guess):
/// returns the correction taking current-camera points into the guessed camera.
pub(crate) fn track(
    prediction: &[Level],
    current: &[Level],
    scale: f64,
    cfg: &TrackConfig,
    prior: Option<MotionPrior>,
) -> Result<TrackResult, TrackFailure> {
    let nl = prediction.len().min(current.len());
    let mut t = Isometry3::identity();
    let (mut gain, mut bias) = (1.0, 0.0);
    let mut log_scale = 0.0f64;
    if cfg.depth_scale_prior.is_some()
        && nl > 0
        && let Some(l0) = initial_log_scale(&prediction[nl - 1], &current[nl - 1])
    {
        log_scale = l0.clamp(-cfg.max_depth_scale_step, cfg.max_depth_scale_step);
    }
    let (mut icp, mut photo) = (Vec::new(), Vec::new());
    let mut last_h = M8::identity();
    let mut iterations = 0;
    let (mut inliers, mut sampled, mut n_photo) = (0, 0, 0);
    let (mut s_icp, mut s_photo) = (0.0, 0.0);
    for l in (0..nl).rev() {
        let stride = if l == 0 { cfg.finest_stride.max(1) } else { 1 };
        let iters = cfg
            .iterations
            .get(l)
            .or(cfg.iterations.last())
            .copied()
            .unwrap_or(5);
        for _ in 0..iters {
            iterations += 1;
            sampled = rows(
                &prediction[l],
                &current[l],
                &t,
                gain,
                bias,
                log_scale.exp(),
                stride,
                cfg,
                l,
                scale,
                &mut icp,
                &mut photo,
            );
            inliers = icp.len();
            n_photo = photo.len();
            if inliers < 6 {
                return Err(TrackFailure::TooFewInliers {
                    found: inliers,
                    sampled,
                    needed: cfg.min_inliers,
                });
            }
            s_icp = robust_sigma(&icp, 1e-5 * scale);
            s_photo = robust_sigma(&photo, 1e-3);
            let mut h = M8::zeros();
            let mut b = V8::zeros();
            accumulate(&icp, s_icp, cfg.huber, 1.0, &mut h, &mut b);
            let photometric = photo.len() >= 16 && cfg.photometric_weight > 0.0;
            if photometric {
                accumulate(
                    &photo,
                    s_photo,
                    cfg.huber,
                    cfg.photometric_weight,
                    &mut h,
                    &mut b,
                );
            }
            for i in 0..P {
                for j in 0..i {
                    h[(i, j)] = h[(j, i)];
                }
            }
            if let Some(p) = prior {
                // Deviation from the guess: the correction's twist (small-angle).
                let e_t = t.translation.vector;
                let e_r = t.rotation.scaled_axis();
                let wt = 1.0 / (p.sigma_translation * p.sigma_translation);
                let wr = 1.0 / (p.sigma_rotation * p.sigma_rotation);
                for k in 0..3 {
                    h[(k, k)] += wt;
                    b[k] += wt * e_t[k];
                    h[(k + 3, k + 3)] += wr;
                    b[k + 3] += wr * e_r[k];
                }
            }
            match cfg.depth_scale_prior {
                Some(sigma) => {
                    let w = 1.0 / (sigma * sigma);
                    h[(8, 8)] += w;
                    b[8] += w * log_scale;
                }
                // Off: the 8-parameter solve exactly (no coupling to a held scale).
                None => {
                    for k in 0..P {
                        h[(8, k)] = 0.0;
                        h[(k, 8)] = 0.0;
                    }
                    h[(8, 8)] = 1.0;
                    b[8] = 0.0;
                }
            }
            // Without photometric rows the brightness is unobserved: hold it.
            if !photometric {
                h[(6, 6)] += 1e12;
                h[(7, 7)] += 1e12;
            }
            let mut hd = h;
            for k in 0..P {
                hd[(k, k)] *= 1.0 + 1e-6;
            }
            let Some(delta) = hd.cholesky().map(|c| c.solve(&(-b))) else {
                return Err(TrackFailure::Degenerate { level: l });
            };
            last_h = h;
            let v = Vector3::new(delta[0], delta[1], delta[2]);
            let w = Vector3::new(delta[3], delta[4], delta[5]);
            t = exp_se3(&v, &w) * t;
            gain += delta[6];
            bias += delta[7];
            if cfg.depth_scale_prior.is_some() {
                log_scale += delta[8];
            }
            if !(t.translation.vector.iter().all(|x| x.is_finite())
                && gain.is_finite()
                && log_scale.is_finite())
            {
                return Err(TrackFailure::Diverged);
            }
            if v.norm() < 1e-5 * scale && w.norm() < 1e-5 && delta[8].abs() < 1e-5 {
                break;
            }
        }
    }
    let needed = cfg
        .min_inliers
        .max((cfg.min_inlier_fraction * sampled as f64).ceil() as usize);
    if inliers < needed {
        return Err(TrackFailure::TooFewInliers {
            found: inliers,
            sampled,
            needed,
        });
    }
    let moved = t.translation.vector.norm() / scale;
    let turned = t.rotation.angle();
    if moved > cfg.max_step_translation || turned > cfg.max_step_rotation {
        return Err(TrackFailure::StepTooLarge {
            translation_fraction: moved,
            rotation_deg: turned.to_degrees(),
        });
    }
    if log_scale.abs() > cfg.max_depth_scale_step {
        return Err(TrackFailure::DepthScaleTooLarge {
            depth_scale: log_scale.exp(),
        });
    }
    let covariance = last_h
        .try_inverse()
        .map(|m| m.fixed_view::<6, 6>(0, 0).into_owned())
        .ok_or(TrackFailure::Degenerate { level: 0 })?;
    Ok(TrackResult {
        correction: t,
        covariance,
        icp_inliers: inliers,
        sampled,
        photometric_pixels: n_photo,
        icp_sigma: s_icp,
        photometric_sigma: s_photo,
        iterations,
        gain,
        bias,
        depth_scale: log_scale.exp(),
    })
}
