//! Self-supervised training of DepthNet + PoseNet on 3-frame snippets (t−1, t, t+1):
//! view synthesis of the target from both neighbours with the predicted depth and motion,
//! per-pixel minimum reprojection with auto-masking, edge-aware smoothness, at four scales
//! (each at its own resolution), Adam. Deterministic for a seed. No ground truth is used.

use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};

use crate::depth_net::{DepthNet, DepthNetConfig};
use crate::geometry::{Intrinsics, pixel_rays, project_to_source, rodrigues};
use crate::layers::disp_to_depth;
use crate::losses::{edge_aware_smoothness, min_reprojection_automask};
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
    pub seed: u64,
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
            seed: 0,
        }
    }
}

/// Three consecutive rgb8 frames at the training size and their camera.
#[derive(Debug, Clone)]
pub struct Snippet {
    /// t−1, t, t+1; each `3 · width · height` bytes, row major.
    pub frames: [Vec<u8>; 3],
    pub k: Intrinsics,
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
    opt: AdamW,
    rng: Rng,
    pub step: usize,
    device: Device,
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
        let m = depth_cfg
            .size_multiple()
            .max(pose_cfg.fold << (pose_cfg.channels.len() - 1));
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
                let values: Vec<f32> = if dims.len() == 4 {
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
            opt,
            rng,
            step: 0,
            device,
        })
    }

    /// Loads weights (safetensors) into the networks, e.g. to fine-tune or resume.
    pub fn load(&mut self, path: &std::path::Path) -> Result<()> {
        self.varmap.load(path)
    }

    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        self.varmap.save(path)
    }

    /// The snippet as `[1, 3, H, W]` tensors in [0, 1], augmented (same flip and colour
    /// change for all three frames) and its camera (cx mirrored on a flip).
    fn tensors(&mut self, s: &Snippet) -> Result<([Tensor; 3], Intrinsics)> {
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
        let mut k = s.k;
        if flip {
            k.cx = (w - 1) as f64 - k.cx;
        }
        let mut out = Vec::with_capacity(3);
        for f in &s.frames {
            if f.len() != 3 * w * h {
                candle_core::bail!(
                    "snippet frame has {} bytes, expected {}",
                    f.len(),
                    3 * w * h
                );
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
            out.push(Tensor::from_vec(planes, (1, 3, h, w), &self.device)?);
        }
        let [a, b, c]: [Tensor; 3] = out
            .try_into()
            .map_err(|_| candle_core::Error::msg("3 frames"))?;
        Ok(([a, b, c], k))
    }

    /// The loss of one snippet (a graph to differentiate) and its auto-mask fraction.
    pub fn loss(&mut self, s: &Snippet) -> Result<(Tensor, f64)> {
        let ([prev, target, next], k) = self.tensors(s)?;
        let disps = self.depth.forward(&target)?;
        let mut motions = Vec::new();
        for src in [&prev, &next] {
            let (aa, t) = self.pose.forward(&target, src)?;
            motions.push((rodrigues(&aa)?, t));
        }
        let mut total: Option<Tensor> = None;
        let mut kept0 = 0.0;
        for (scale, disp) in disps.iter().enumerate() {
            let f = 1usize << scale;
            let (h, w) = (self.cfg.height / f, self.cfg.width / f);
            let ks = k.scaled(1.0 / f as f64);
            let rays = pixel_rays(&ks, h, w, DType::F32, &self.device)?;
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
            let (photo, kept) = min_reprojection_automask(&tgt, &warped, &srcs)?;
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
        let lr = if (self.step as f64) < self.cfg.decay_at * total_steps as f64 {
            self.cfg.learning_rate
        } else {
            self.cfg.learning_rate * 0.1
        };
        self.opt.set_learning_rate(lr);
        let mut loss: Option<Tensor> = None;
        let mut kept = 0.0;
        for s in batch {
            let (l, k) = self.loss(s)?;
            kept += k / batch.len() as f64;
            loss = Some(match loss {
                None => l,
                Some(t) => (t + l)?,
            });
        }
        let loss =
            (loss.ok_or_else(|| candle_core::Error::msg("empty batch"))? / batch.len() as f64)?;
        self.opt.backward_step(&loss)?;
        self.step += 1;
        Ok(StepStats {
            loss: loss.to_scalar::<f32>()? as f64,
            kept,
        })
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
