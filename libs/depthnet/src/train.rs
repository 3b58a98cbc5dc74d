//! Self-supervised training of DepthNet + PoseNet on 3-frame snippets (t−1, t, t+1):
//! view synthesis of the target from both neighbours with the predicted depth and motion,
//! per-pixel minimum reprojection with auto-masking, edge-aware smoothness, at four scales
//! (each at its own resolution), Adam. Deterministic for a seed. No ground truth is used.

use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};

use crate::appearance_flow::{AppearanceFlowConfig, AppearanceFlowNet};
use crate::depth_net::{DepthNet, DepthNetConfig};
use crate::geometry::{Camera, pixel_rays, project_to_source, rodrigues};
use crate::layers::disp_to_depth;
use crate::losses::{
    appearance_flow_smoothness, box3, edge_aware_smoothness, min_reprojection_automask,
    min_reprojection_automask_refined, reflect_pad1, ssim_loss,
};
use crate::pose_net::{PoseNet, PoseNetConfig};
use crate::sampler::bilinear_sample;

/// Training hyper-parameters (AF-SfMLearner / Monodepth2 defaults where they apply).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    pub width: usize,
    pub height: usize,
    pub learning_rate: f64,
    /// The learning rate is multiplied by 0.1 at this fraction of the steps (StepLR).
    pub decay_at: f64,
    pub smoothness: f64,
    pub min_depth: f64,
    pub max_depth: f64,
    /// Probabilities of a horizontal flip and of colour jitter per snippet.
    pub flip: f64,
    pub jitter: f64,
    /// Probability per snippet of a random smooth illumination change: a gain field
    /// exp(a·u + b·v + c·(u² + v²)) over the image (u, v ∈ [−1, 1]) and a gamma. With the
    /// light at the lens, brightness falls with distance, so a network can read depth
    /// from brightness gradients on renders; real light, albedo and exposure break that
    /// cue, and this makes it unreliable in training too.
    pub illumination: f64,
    pub seed: u64,
    /// Weights of the gradient-matching and the edge-aware smoothness terms of the
    /// depth-supervised loss.
    pub gradient_matching: f64,
    pub depth_smoothness: f64,
    /// Train AFNet and compare warped sources with the refined target (AF-SfMLearner).
    pub appearance_flow: bool,
    /// Weights of the appearance-flow constraint and smoothness (AF-SfMLearner: 0.01).
    pub af_constraint: f64,
    pub af_smoothness: f64,
    /// θ of the metric student's loss (the paper's eq. 11): (1 − θ)·L1 + θ·(1 − SSIM)/2.
    pub metric_theta: f64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            width: 320,
            height: 256,
            learning_rate: 1e-4,
            decay_at: 0.75,
            smoothness: 1e-3,
            min_depth: 0.1,
            max_depth: 150.0,
            flip: 0.5,
            jitter: 0.5,
            illumination: 0.0,
            seed: 0,
            gradient_matching: 0.5,
            depth_smoothness: 0.0,
            appearance_flow: false,
            af_constraint: 0.01,
            af_smoothness: 0.01,
            metric_theta: 0.85,
        }
    }
}

/// Three consecutive rgb8 frames at the training size and their camera.
#[derive(Debug, Clone)]
pub struct Snippet {
    /// t−1, t, t+1; each `3 · width · height` bytes, row major.
    pub frames: [Vec<u8>; 3],
    pub k: Camera,
    /// The known camera motions from the target (t) to each source (t−1, t+1): the
    /// isometry taking points in the target camera's frame to the source camera's, with
    /// the translation in metres (e.g. from the robot's kinematics). With them, the warp
    /// uses their rotations and translation directions, and PoseNet gives only the
    /// depth's unit (see [`Trainer::loss`]).
    pub motions: Option<[nalgebra::Isometry3<f64>; 2]>,
}

/// Known motions shorter than this (m, both together) leave the snippet to PoseNet: a
/// still scope gives no direction, and the unit would be 0/0.
const MIN_KNOWN_MOTION_M: f64 = 1e-5;

/// One rgb8 frame at the training size and its reference depth (`width · height`
/// values, any unit, NaN = none), for training from simulated ground truth.
#[derive(Debug, Clone)]
pub struct DepthSample {
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
}

/// A reference depth (`width · height`, NaN, ∞ or ≤ 0 = none) mirrored like its image
/// when `flip`: `map(d)` where there is one (0 elsewhere), and the mask of those pixels.
fn flipped_reference(
    depth: &[f32],
    w: usize,
    h: usize,
    flip: bool,
    map: impl Fn(f32) -> f32,
) -> (Vec<f32>, Vec<f32>) {
    let mut values = vec![0f32; w * h];
    let mut valid = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let sx = if flip { w - 1 - x } else { x };
            let d = depth[y * w + sx];
            if d.is_finite() && d > 0.0 {
                values[y * w + x] = map(d);
                valid[y * w + x] = 1.0;
            }
        }
    }
    (values, valid)
}

/// `values` ([1, 1, H, W]) at scale 1/f: the masked mean over each f×f block, and the
/// mask of the blocks wholly valid.
fn masked_pool(values: &Tensor, valid: &Tensor, f: usize) -> Result<(Tensor, Tensor)> {
    if f == 1 {
        return Ok((values.clone(), valid.clone()));
    }
    let m = valid.avg_pool2d(f)?;
    let v = (values * valid)?.avg_pool2d(f)?.div(&(&m + 1e-12)?)?;
    Ok((v, m.ge(0.999)?.to_dtype(DType::F32)?))
}

/// A small deterministic generator for augmentation draws.
#[derive(Debug, Clone)]
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// The two networks, their weights and the optimiser.
pub struct Trainer {
    pub cfg: TrainConfig,
    pub varmap: VarMap,
    pub depth: DepthNet,
    pub pose: PoseNet,
    pub appearance: Option<AppearanceFlowNet>,
    opt: AdamW,
    rng: Rng,
    pub step: usize,
    device: Device,
    /// Undistorted pixel rays per (camera, size): computing them undistorts every pixel,
    /// so it is done once, not per step and scale.
    rays: Vec<(Camera, usize, usize, Tensor)>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("step", &self.step).finish()
    }
}

/// One step's numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    pub loss: f64,
    /// Fraction of pixels the auto-mask kept (scale 0).
    pub kept: f64,
}

impl Trainer {
    pub fn new(
        cfg: TrainConfig,
        depth_cfg: &DepthNetConfig,
        pose_cfg: &PoseNetConfig,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let depth = DepthNet::new(depth_cfg, vb.pp("depth"))?;
        let pose = PoseNet::new(pose_cfg, vb.pp("pose"))?;
        let af_cfg = AppearanceFlowConfig::small();
        let appearance = if cfg.appearance_flow {
            Some(AppearanceFlowNet::new(&af_cfg, vb.pp("af"))?)
        } else {
            None
        };
        let m = depth_cfg
            .size_multiple()
            .max(pose_cfg.fold << (pose_cfg.channels.len() - 1))
            .max(af_cfg.size_multiple());
        if !cfg.width.is_multiple_of(m) || !cfg.height.is_multiple_of(m) {
            candle_core::bail!(
                "training size {}x{} must be a multiple of {m}",
                cfg.width,
                cfg.height
            );
        }
        let opt = AdamW::new(
            varmap.all_vars(),
            ParamsAdamW {
                lr: cfg.learning_rate,
                // Monodepth2's Adam has no weight decay (candle's AdamW defaults to 0.01).
                weight_decay: 0.0,
                ..Default::default()
            },
        )?;
        // candle's CPU device cannot be seeded, so the initial weights are drawn here:
        // Kaiming-uniform for ReLU (bound √(6 / fan_in)), zero biases, by sorted name.
        let mut init = Rng(cfg.seed ^ 0x1417);
        {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| candle_core::Error::msg("varmap lock"))?;
            let mut names: Vec<&String> = data.keys().collect();
            names.sort();
            for name in names {
                let var = &data[name];
                let dims = var.dims().to_vec();
                // AFNet's output layer starts at zero: no brightness correction at first.
                let values: Vec<f32> = if dims.len() == 4 && !name.starts_with("af.out") {
                    let fan_in = (dims[1] * dims[2] * dims[3]) as f64;
                    let bound = (6.0 / fan_in).sqrt();
                    (0..var.elem_count())
                        .map(|_| init.range(-bound, bound) as f32)
                        .collect()
                } else {
                    vec![0.0; var.elem_count()]
                };
                var.set(&Tensor::from_vec(values, dims, &device)?)?;
            }
        }
        let rng = Rng(cfg.seed ^ 0x5EED);
        Ok(Self {
            cfg,
            varmap,
            depth,
            pose,
            appearance,
            opt,
            rng,
            step: 0,
            device,
            rays: Vec::new(),
        })
    }

    /// Loads weights (safetensors) into the networks, e.g. to fine-tune or resume.
    pub fn load(&mut self, path: &std::path::Path) -> Result<()> {
        self.varmap.load(path)
    }

    fn rays(&mut self, k: &Camera, h: usize, w: usize) -> Result<Tensor> {
        if let Some((.., t)) = self
            .rays
            .iter()
            .find(|(c, hh, ww, _)| c == k && *hh == h && *ww == w)
        {
            return Ok(t.clone());
        }
        let t = pixel_rays(k, h, w, DType::F32, &self.device)?;
        // A few cameras × flips × scales; a stream of new calibrations must not grow it.
        if self.rays.len() >= 64 {
            self.rays.remove(0);
        }
        self.rays.push((*k, h, w, t.clone()));
        Ok(t)
    }

    /// Initialises from weights that may hold only some of the networks (e.g. the shipped
    /// depth network, which has no PoseNet): every variable present in the file is set
    /// (shapes must agree), the others keep their seeded initialisation. At least the
    /// whole depth network must be there. Returns how many variables were set.
    pub fn init_from(&mut self, path: &std::path::Path) -> Result<usize> {
        let file = candle_core::safetensors::load(path, &self.device)?;
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| candle_core::Error::msg("varmap lock"))?;
        let mut set = 0;
        for (name, var) in data.iter() {
            match file.get(name) {
                Some(t) => {
                    if t.dims() != var.dims() {
                        candle_core::bail!(
                            "{}: `{name}` has shape {:?}, this network needs {:?} (another architecture?)",
                            path.display(),
                            t.dims(),
                            var.dims()
                        );
                    }
                    var.set(&t.to_dtype(DType::F32)?)?;
                    set += 1;
                }
                None if name.starts_with("depth.") => candle_core::bail!(
                    "{}: no `{name}`: not weights of this depth network",
                    path.display()
                ),
                None => {}
            }
        }
        Ok(set)
    }

    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        self.varmap.save(path)
    }

    /// The snippet as `[1, 3, H, W]` tensors in [0, 1], augmented (same flip and colour
    /// change for all three frames) and its camera (cx and p2 mirrored on a flip).
    fn tensors(&mut self, s: &Snippet) -> Result<([Tensor; 3], Camera, bool)> {
        let (out, flip) = self.augment(&[&s.frames[0], &s.frames[1], &s.frames[2]])?;
        let mut k = s.k;
        if flip {
            // x → w − 1 − x: the principal point mirrors and the tangential term p2
            // (the one odd in x) changes sign.
            k.cx = (self.cfg.width - 1) as f64 - k.cx;
            k.dist[3] = -k.dist[3];
        }
        let [a, b, c]: [Tensor; 3] = out
            .try_into()
            .map_err(|_| candle_core::Error::msg("3 frames"))?;
        Ok(([a, b, c], k, flip))
    }

    /// rgb8 frames at the training size as `[1, 3, H, W]` tensors in [0, 1], with one
    /// random flip and colour change for all of them; returns whether they were flipped.
    fn augment(&mut self, frames: &[&[u8]]) -> Result<(Vec<Tensor>, bool)> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        let flip = self.rng.next() < self.cfg.flip;
        let jitter = self.rng.next() < self.cfg.jitter;
        let (bright, contrast, sat) = if jitter {
            (
                self.rng.range(0.8, 1.2),
                self.rng.range(0.8, 1.2),
                self.rng.range(0.8, 1.2),
            )
        } else {
            (1.0, 1.0, 1.0)
        };
        // No draw when off, so that runs without it keep their random stream. One gain
        // field for all frames of the snippet, computed once.
        let illumination = (self.cfg.illumination > 0.0 && self.rng.next() < self.cfg.illumination)
            .then(|| {
                let mut r = |lo, hi| self.rng.range(lo, hi);
                let (a, b, c, gamma) = (r(-0.4, 0.4), r(-0.4, 0.4), r(-0.5, 0.3), r(0.7, 1.4));
                let gain: Vec<f32> = (0..w * h)
                    .map(|i| {
                        let u = 2.0 * (i % w) as f64 / (w - 1).max(1) as f64 - 1.0;
                        let v = 2.0 * (i / w) as f64 / (h - 1).max(1) as f64 - 1.0;
                        (a * u + b * v + c * (u * u + v * v)).exp() as f32
                    })
                    .collect();
                (gain, gamma as f32)
            });
        let mut out = Vec::with_capacity(frames.len());
        for f in frames {
            if f.len() != 3 * w * h {
                candle_core::bail!("frame has {} bytes, expected {}", f.len(), 3 * w * h);
            }
            let mut planes = vec![0f32; 3 * w * h];
            let mut mean = 0.0f64;
            for y in 0..h {
                for x in 0..w {
                    let sx = if flip { w - 1 - x } else { x };
                    let i = 3 * (y * w + sx);
                    let (r, g, b) = (
                        f[i] as f64 / 255.0,
                        f[i + 1] as f64 / 255.0,
                        f[i + 2] as f64 / 255.0,
                    );
                    let gray = 0.299 * r + 0.587 * g + 0.114 * b;
                    let px = [r, g, b].map(|c| (gray + (c - gray) * sat) * bright);
                    for (c, v) in px.iter().enumerate() {
                        planes[c * w * h + y * w + x] = *v as f32;
                        mean += v;
                    }
                }
            }
            let mean = (mean / (3 * w * h) as f64) as f32;
            for v in &mut planes {
                *v = ((*v - mean) * contrast as f32 + mean).clamp(0.0, 1.0);
            }
            if let Some((gain, gamma)) = &illumination {
                for plane in planes.chunks_mut(w * h) {
                    for (p, g) in plane.iter_mut().zip(gain) {
                        *p = (p.powf(*gamma) * g).clamp(0.0, 1.0);
                    }
                }
            }
            out.push(Tensor::from_vec(planes, (1, 3, h, w), &self.device)?);
        }
        Ok((out, flip))
    }

    /// Scale-invariant log-depth loss of one frame against reference depth (any unit;
    /// NaN, ∞ or ≤ 0 = no reference): at every scale the variance over valid pixels of
    /// log(predicted) − log(reference) (Eigen et al.'s SILog with λ = 1), so only the
    /// depth's shape is learnt, never its unit — the network stays a relative-depth
    /// network, as the self-supervised one. Returns the loss and the valid fraction.
    pub fn depth_loss(&mut self, s: &DepthSample) -> Result<(Tensor, f64)> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        if s.depth.len() != w * h {
            candle_core::bail!(
                "reference depth has {} values, expected {}",
                s.depth.len(),
                w * h
            );
        }
        let (img, flip) = self.augment(&[&s.rgb])?;
        let (log_ref, valid) = flipped_reference(&s.depth, w, h, flip, f32::ln);
        let n_valid = valid.iter().sum::<f32>() as f64;
        if n_valid < 16.0 {
            candle_core::bail!("reference depth has only {n_valid} valid pixels");
        }
        let log_ref = Tensor::from_vec(log_ref, (1, 1, h, w), &self.device)?;
        let valid = Tensor::from_vec(valid, (1, 1, h, w), &self.device)?;
        let disps = self.depth.forward(&img[0])?;
        let mut total: Option<Tensor> = None;
        for (scale, disp) in disps.iter().enumerate() {
            let f = 1usize << scale;
            // Reference at this scale: masked average of log depth.
            let (lr, m) = masked_pool(&log_ref, &valid, f)?;
            let depth = disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)?;
            let n = m.sum_all()?.to_scalar::<f32>()? as f64;
            if n < 4.0 {
                continue;
            }
            let diff = ((depth.log()? - lr)? * &m)?;
            let mean = (diff.sum_all()? / n)?;
            // Two passes (Σ(x − x̄)² rather than Σx² − x̄²): the log error carries the
            // reference's unit as an offset (ln 1000 ≈ 6.9 for millimetres), and the
            // one-pass form loses that offset's square to f32 cancellation, so the loss
            // would depend on the unit by rounding.
            let centred = (diff.broadcast_sub(&mean)? * &m)?;
            let var = (centred.sqr()?.sum_all()? / n)?;
            // Gradient matching (MiDaS): first differences of the log-depth error between
            // valid neighbours. The variance alone let the network compress relief
            // (log-log slope 0.81 on a held-out bag), which biases everything that uses
            // parallax downstream; smoothness (which flattens) is off by default here.
            let (_, _, hh, ww) = diff.dims4()?;
            let grad = |dim: usize, len: usize| -> Result<Tensor> {
                let d = (diff.narrow(dim, 1, len - 1)? - diff.narrow(dim, 0, len - 1)?)?;
                let mm = (m.narrow(dim, 1, len - 1)? * m.narrow(dim, 0, len - 1)?)?;
                let cnt = mm.sum_all()?.to_scalar::<f32>()? as f64;
                (d.abs()? * mm)?.sum_all()? / cnt.max(1.0)
            };
            let gm = (grad(3, ww)? + grad(2, hh)?)?.affine(self.cfg.gradient_matching, 0.0)?;
            let mut term = (var + gm)?;
            if self.cfg.depth_smoothness > 0.0 {
                let smooth = edge_aware_smoothness(disp, &img[0].avg_pool2d(f)?)?
                    .affine(self.cfg.depth_smoothness / f as f64, 0.0)?;
                term = (term + smooth)?;
            }
            total = Some(match total {
                None => term,
                Some(t) => (t + term)?,
            });
        }
        let total = total.ok_or_else(|| candle_core::Error::msg("no scale has reference depth"))?;
        Ok(((total / disps.len() as f64)?, n_valid / (w * h) as f64))
    }

    /// The metric student's loss of one frame against a metric label (`s.depth` in metres;
    /// NaN, ∞ or ≤ 0 = no label): the paper's eq. 11, (1 − θ)·L1 + θ·(1 − SSIM)/2 with
    /// θ = [`TrainConfig::metric_theta`], at every scale, over labelled pixels, on the
    /// depth `disp_to_depth(σ, min_depth, max_depth)` in metres. Two changes make the
    /// terms mean what they mean on images, where the paper took them from:
    /// - the L1 term is relative, |D − D*| / D* (the Abs Rel being minimised), because in
    ///   metres a 1 mm error weighs 0.001 and vanishes against the SSIM term;
    /// - SSIM compares D and D* divided by the frame's mean label, because SSIM's
    ///   constants (C1 = 0.01², C2 = 0.03²) are sized for values in [0, 1]: on depths of
    ///   0.03–0.15 m, whose local variances are ~1e-6 m², they dominate, and SSIM would be
    ///   ≈ 1 whatever the prediction's structure.
    ///
    /// SSIM is taken only where the whole 3×3 window is labelled. Returns the loss and
    /// the labelled fraction.
    pub fn metric_loss(&mut self, s: &DepthSample) -> Result<(Tensor, f64)> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        if s.depth.len() != w * h {
            candle_core::bail!("label has {} values, expected {}", s.depth.len(), w * h);
        }
        let (img, flip) = self.augment(&[&s.rgb])?;
        let (label, valid) = flipped_reference(&s.depth, w, h, flip, |d| d);
        let n_valid = valid.iter().sum::<f32>() as f64;
        if n_valid < 16.0 {
            candle_core::bail!("label has only {n_valid} valid pixels");
        }
        let mean_label = label.iter().map(|&v| f64::from(v)).sum::<f64>() / n_valid;
        let label = Tensor::from_vec(label, (1, 1, h, w), &self.device)?;
        let valid = Tensor::from_vec(valid, (1, 1, h, w), &self.device)?;
        let theta = self.cfg.metric_theta;
        let disps = self.depth.forward(&img[0])?;
        let mut total: Option<Tensor> = None;
        for (scale, disp) in disps.iter().enumerate() {
            let f = 1usize << scale;
            // The label at this scale: the masked mean over each f×f block, kept where the
            // whole block is labelled.
            let (lab, m) = masked_pool(&label, &valid, f)?;
            let n = m.sum_all()?.to_scalar::<f32>()? as f64;
            if n < 4.0 {
                continue;
            }
            let depth = disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)?;
            // Unlabelled pixels get the value 1 so that the division and SSIM stay finite;
            // the masks leave them out.
            let unlabelled = m.affine(-1.0, 1.0)?;
            let lab = ((&lab * &m)? + &unlabelled)?;
            let l1 = (((&depth - &lab)?.abs()? / &lab)? * &m)?.sum_all()? / n;
            let pred_n = depth.affine(1.0 / mean_label, 0.0)?;
            let lab_n = lab.affine(1.0 / mean_label, 0.0)?;
            // Windows wholly labelled: the 3×3 mean of the mask is 1.
            let m3 = box3(&reflect_pad1(&m)?)?.ge(0.999)?.to_dtype(DType::F32)?;
            let n3 = m3.sum_all()?.to_scalar::<f32>()? as f64;
            let ssim = if n3 >= 1.0 {
                ((ssim_loss(&pred_n, &lab_n)? * &m3)?.sum_all()? / n3)?
            } else {
                Tensor::zeros((), DType::F32, &self.device)?
            };
            let term = (l1?.affine(1.0 - theta, 0.0)? + ssim.affine(theta, 0.0)?)?;
            total = Some(match total {
                None => term,
                Some(t) => (t + term)?,
            });
        }
        let total = total.ok_or_else(|| candle_core::Error::msg("no scale has a label"))?;
        Ok(((total / disps.len() as f64)?, n_valid / (w * h) as f64))
    }

    /// One optimisation step of the metric student on a batch of labelled frames.
    pub fn train_step_metric(
        &mut self,
        batch: &[DepthSample],
        total_steps: usize,
    ) -> Result<StepStats> {
        self.step_on(batch, total_steps, Self::metric_loss)
    }

    /// One optimisation step on a batch of frames with reference depth.
    pub fn train_step_depth(
        &mut self,
        batch: &[DepthSample],
        total_steps: usize,
    ) -> Result<StepStats> {
        self.step_on(batch, total_steps, Self::depth_loss)
    }

    /// One optimisation step: the batch's mean loss (each item's loss and kept fraction
    /// from `loss`), backward, Adam.
    fn step_on<T>(
        &mut self,
        batch: &[T],
        total_steps: usize,
        loss: fn(&mut Self, &T) -> Result<(Tensor, f64)>,
    ) -> Result<StepStats> {
        self.set_lr(total_steps);
        let mut sum: Option<Tensor> = None;
        let mut kept = 0.0;
        for item in batch {
            let (l, k) = loss(self, item)?;
            kept += k / batch.len() as f64;
            sum = Some(match sum {
                None => l,
                Some(t) => (t + l)?,
            });
        }
        let mean =
            (sum.ok_or_else(|| candle_core::Error::msg("empty batch"))? / batch.len() as f64)?;
        self.opt.backward_step(&mean)?;
        self.step += 1;
        Ok(StepStats {
            loss: mean.to_scalar::<f32>()? as f64,
            kept,
        })
    }

    fn set_lr(&mut self, total_steps: usize) {
        let lr = if (self.step as f64) < self.cfg.decay_at * total_steps as f64 {
            self.cfg.learning_rate
        } else {
            self.cfg.learning_rate * 0.1
        };
        self.opt.set_learning_rate(lr);
    }

    /// The loss of one snippet (a graph to differentiate) and its auto-mask fraction.
    ///
    /// With known motions ([`Snippet::motions`]), each warp takes its rotation and its
    /// translation's direction from them, and one factor λ (depth units per metre) turns
    /// their metres into the depth's unit: λ = Σ‖t_PoseNet‖ / Σ‖t_known‖ over the two
    /// sources, so PoseNet learns only the unit. The ambiguity that self-supervision
    /// otherwise resolves from the images alone (a rotation that mimics a translation,
    /// the ratio of the two motions) is taken away.
    pub fn loss(&mut self, s: &Snippet) -> Result<(Tensor, f64)> {
        let ([prev, target, next], k, flip) = self.tensors(s)?;
        let disps = self.depth.forward(&target)?;
        let mut motions = Vec::new();
        for src in [&prev, &next] {
            let (aa, t) = self.pose.forward(&target, src)?;
            motions.push((rodrigues(&aa)?, t));
        }
        if let Some(known) = &s.motions {
            let metres: f64 = known.iter().map(|m| m.translation.vector.norm()).sum();
            if metres >= MIN_KNOWN_MOTION_M {
                let units = motions.iter().try_fold(None::<Tensor>, |acc, (_, t)| {
                    let n = t.sqr()?.sum_keepdim(1)?.sqrt()?; // [B, 1]
                    Ok::<_, candle_core::Error>(Some(match acc {
                        None => n,
                        Some(a) => (a + n)?,
                    }))
                })?;
                let lambda = units
                    .ok_or_else(|| candle_core::Error::msg("no sources"))?
                    .affine(1.0 / metres, 0.0)?;
                let dev = target.device().clone();
                motions = known
                    .iter()
                    .map(|m| {
                        // A flipped snippet sees the mirrored motion: M R M and M t, with
                        // M = diag(−1, 1, 1).
                        let sign = |i: usize| if flip && i == 0 { -1.0 } else { 1.0 };
                        let r = m.rotation.to_rotation_matrix();
                        let mut rot = [0f32; 9];
                        let mut t = [0f32; 3];
                        for i in 0..3 {
                            for j in 0..3 {
                                rot[3 * i + j] = (sign(i) * sign(j) * r[(i, j)]) as f32;
                            }
                            t[i] = (sign(i) * m.translation.vector[i]) as f32;
                        }
                        let rot = Tensor::from_slice(&rot, (1, 3, 3), &dev)?;
                        let t = Tensor::from_slice(&t, (1, 3), &dev)?.broadcast_mul(&lambda)?;
                        Ok((rot, t))
                    })
                    .collect::<Result<Vec<_>>>()?;
            }
        }
        // Appearance flow of each source, predicted once at full resolution from the
        // full-resolution rigid warp (then pooled per scale).
        let rays0 = self.rays(&k, self.cfg.height, self.cfg.width)?;
        let flows = match &self.appearance {
            None => None,
            Some(af) => {
                let depth0 = disp_to_depth(&disps[0], self.cfg.min_depth, self.cfg.max_depth)?;
                let mut f = Vec::new();
                for ((r, t), src) in motions.iter().zip([&prev, &next]) {
                    let c = project_to_source(&depth0, &k, &rays0, r, t)?;
                    f.push(af.forward(&bilinear_sample(src, &c)?, &target)?);
                }
                Some(f)
            }
        };
        let mut total: Option<Tensor> = None;
        let mut kept0 = 0.0;
        for (scale, disp) in disps.iter().enumerate() {
            let f = 1usize << scale;
            let (h, w) = (self.cfg.height / f, self.cfg.width / f);
            let ks = k.binned(f as u32);
            let rays = self.rays(&ks, h, w)?;
            let down = |x: &Tensor| -> Result<Tensor> {
                if f == 1 {
                    Ok(x.clone())
                } else {
                    x.avg_pool2d(f)
                }
            };
            let (tgt, srcs) = (down(&target)?, [down(&prev)?, down(&next)?]);
            let depth = disp_to_depth(disp, self.cfg.min_depth, self.cfg.max_depth)?;
            let mut warped = Vec::new();
            for ((r, t), src) in motions.iter().zip(&srcs) {
                let c = project_to_source(&depth, &ks, &rays, r, t)?;
                warped.push(bilinear_sample(src, &c)?);
            }
            let (photo, kept) = match &flows {
                None => min_reprojection_automask(&tgt, &warped, &srcs)?,
                Some(flows) => {
                    // Each warped source is compared with the target refined by its own
                    // appearance flow; the flow is held to the (detached) warped source
                    // and kept smooth. AF-SfMLearner takes the optical-flow registration
                    // here; without OFNet the rigid warp stands in for it.
                    let mut refined = Vec::new();
                    let mut af_terms: Option<Tensor> = None;
                    for (flow, w) in flows.iter().zip(&warped) {
                        let flow = down(flow)?;
                        let r = (&tgt + &flow)?.clamp(0.0, 1.0)?;
                        let constraint = (&r - w.detach())?.abs()?.mean_all()?;
                        let smooth = appearance_flow_smoothness(&flow, &tgt)?;
                        let t = (constraint.affine(self.cfg.af_constraint, 0.0)?
                            + smooth.affine(self.cfg.af_smoothness, 0.0)?)?;
                        af_terms = Some(match af_terms {
                            None => t,
                            Some(a) => (a + t)?,
                        });
                        refined.push(r);
                    }
                    let (p, k) = min_reprojection_automask_refined(&tgt, &refined, &warped, &srcs)?;
                    let af = af_terms.ok_or_else(|| candle_core::Error::msg("no sources"))?;
                    ((p + (af / flows.len() as f64)?)?, k)
                }
            };
            if scale == 0 {
                kept0 = kept.to_scalar::<f32>()? as f64;
            }
            let smooth =
                edge_aware_smoothness(disp, &tgt)?.affine(self.cfg.smoothness / f as f64, 0.0)?;
            let term = (photo + smooth)?;
            total = Some(match total {
                None => term,
                Some(t) => (t + term)?,
            });
        }
        let total = total.ok_or_else(|| candle_core::Error::msg("no scales"))?;
        Ok(((total / disps.len() as f64)?, kept0))
    }

    /// One optimisation step on a batch of snippets (gradients averaged).
    pub fn train_step(&mut self, batch: &[Snippet], total_steps: usize) -> Result<StepStats> {
        self.step_on(batch, total_steps, Self::loss)
    }

    /// Disparity (sigmoid, scale 0) of one rgb8 frame at the training size, as `[H, W]`
    /// values, for validation previews.
    pub fn predict_disparity(&self, rgb: &[u8]) -> Result<Vec<f32>> {
        let (w, h) = (self.cfg.width, self.cfg.height);
        let mut planes = vec![0f32; 3 * w * h];
        for i in 0..w * h {
            for c in 0..3 {
                planes[c * w * h + i] = rgb[3 * i + c] as f32 / 255.0;
            }
        }
        let x = Tensor::from_vec(planes, (1, 3, h, w), &self.device)?;
        let d = self.depth.forward(&x)?;
        d[0].flatten_all()?.to_vec1::<f32>()
    }

    /// All trainable variables (for tests and weight export).
    pub fn vars(&self) -> Vec<Var> {
        self.varmap.all_vars()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trainer(illumination: f64) -> Trainer {
        let cfg = TrainConfig {
            width: 64,
            height: 64,
            flip: 0.0,
            jitter: 0.0,
            illumination,
            ..TrainConfig::default()
        };
        Trainer::new(cfg, &DepthNetConfig::fast(), &PoseNetConfig::small()).expect("trainer")
    }

    fn values(t: &Tensor) -> Vec<f32> {
        t.flatten_all().expect("flat").to_vec1().expect("vec")
    }

    /// The illumination change is one smooth field for all frames of a snippet, changes
    /// brightness across the image, and is off at 0 (the input exactly).
    #[test]
    fn illumination_jitter_is_one_smooth_field_per_snippet() {
        // A horizontal ramp, so that the gamma shows too.
        let frame: Vec<u8> = (0..64 * 64)
            .flat_map(|i| [(60 + (i % 64) * 2) as u8; 3])
            .collect();
        let plain: Vec<f32> = frame.iter().map(|&v| f32::from(v) / 255.0).collect();
        let (out, _) = trainer(0.0).augment(&[&frame]).expect("augment");
        let planar: Vec<f32> = (0..3)
            .flat_map(|c| (0..64 * 64).map(move |i| (c, i)))
            .map(|(c, i)| plain[3 * i + c])
            .collect();
        assert_eq!(values(&out[0]), planar);
        let mut t = trainer(1.0);
        let mut changed = 0;
        for _ in 0..5 {
            let (out, _) = t.augment(&[&frame, &frame]).expect("augment");
            let (a, b) = (values(&out[0]), values(&out[1]));
            assert_eq!(a, b, "frames of one snippet changed differently");
            // Smooth: neighbouring pixels differ by little more than the ramp's step.
            for y in 0..64 {
                for x in 1..64 {
                    let d = (a[y * 64 + x] - a[y * 64 + x - 1]).abs();
                    assert!(d < 0.05, "step {d} at ({x}, {y})");
                }
            }
            if a.iter().zip(&planar).any(|(p, q)| (p - q).abs() > 0.02) {
                changed += 1;
            }
        }
        assert!(changed >= 4, "only {changed} of 5 snippets changed");
    }
}
