//! DepthNet: a U-Net that runs every convolution at ≤ 1/4 resolution with many channels
//! (where candle's CPU convolution is fast, ADR 0005): the input is folded by
//! `pixel_unshuffle` ×4, the encoder halves the resolution four more times, the decoder
//! climbs back with skip connections, and each decoder level predicts one sigmoid
//! disparity that is upsampled bilinearly ×4 (a sub-pixel `pixel_shuffle` head gave
//! checkerboard artefacts, ADR 0005) — disparity at four scales (full, 1/2, 1/4, 1/8),
//! converted to depth as Monodepth2 does.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

use crate::layers::{conv3x3_forward, pixel_unshuffle, upsample_bilinear};

/// Architecture hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthNetConfig {
    /// Space-to-depth factor of the input (4: 320×256 → 80×64).
    pub fold: usize,
    /// Encoder channels per level (level 0 at 1/fold resolution, each next one half of it).
    pub encoder: Vec<usize>,
    /// Decoder channels per level (same indexing as `encoder`, excluding the deepest).
    pub decoder: Vec<usize>,
}

impl DepthNetConfig {
    /// The shipped size (about 1 M parameters).
    pub fn small() -> Self {
        Self {
            fold: 4,
            encoder: vec![32, 48, 96, 128, 192],
            decoder: vec![32, 48, 96, 128],
        }
    }

    /// Every convolution at ≤ 1/8 resolution (fold 8): candle's CPU convolution is slow
    /// for few channels at high resolution, and this is what reaches 30 fps at 320×256
    /// on 2 cores (ADR 0005). Disparity is predicted at 1/8 and upsampled bilinearly.
    pub fn fast() -> Self {
        Self {
            fold: 8,
            encoder: vec![48, 64, 96, 128],
            decoder: vec![48, 64, 96],
        }
    }

    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.fold == 0 || self.encoder.len() < 2 || self.decoder.len() + 1 != self.encoder.len()
        {
            return Err(
                "DepthNet: need fold ≥ 1, ≥ 2 encoder levels and one decoder level fewer".into(),
            );
        }
        Ok(())
    }

    /// The input size must be divisible by this.
    pub fn size_multiple(&self) -> usize {
        self.fold << (self.encoder.len() - 1)
    }
}

/// A 3×3 convolution with padding 1 (every convolution of the networks here).
pub(crate) fn conv(vb: VarBuilder, cin: usize, cout: usize, stride: usize) -> Result<Conv2d> {
    candle_nn::conv2d(
        cin,
        cout,
        3,
        Conv2dConfig {
            padding: 1,
            stride,
            ..Default::default()
        },
        vb,
    )
}

/// Nearest ×2 upsampling as reshape + broadcast (candle's `upsample_nearest2d` backward
/// loses gradient when its input has another consumer, in candle 0.11).
pub fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    x.reshape((b, c, h, 1, w, 1))?
        .broadcast_as((b, c, h, 2, w, 2))?
        .reshape((b, c, 2 * h, 2 * w))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Training,
    Inference,
}

#[derive(Debug, Clone)]
struct Block {
    a: Conv2d,
    b: Conv2d,
}

/// A convolution of the network: candle's (with backward) for training, the forward-only
/// im2col + matmul kernel for inference.
fn apply(c: &Conv2d, x: &Tensor, inference: bool) -> Result<Tensor> {
    if inference {
        conv3x3_forward(x, c.weight(), c.bias(), c.config().stride)
    } else {
        c.forward(x)
    }
}

impl Block {
    fn forward(&self, x: &Tensor, inference: bool) -> Result<Tensor> {
        apply(&self.b, &apply(&self.a, x, inference)?.relu()?, inference)?.relu()
    }
}

/// The depth network. Weights live under `encoder.N.{a,b}`, `decoder.N.{a,b}`,
/// `head.N` (see `new`).
#[derive(Debug, Clone)]
pub struct DepthNet {
    cfg: DepthNetConfig,
    encoder: Vec<Block>,
    decoder: Vec<Block>,
    heads: Vec<Conv2d>,
}

impl DepthNet {
    pub fn new(cfg: &DepthNetConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate().map_err(candle_core::Error::msg)?;
        let e = &cfg.encoder;
        let mut encoder = Vec::new();
        let mut cin = 3 * cfg.fold * cfg.fold;
        for (i, &c) in e.iter().enumerate() {
            let v = vb.pp(format!("encoder.{i}"));
            encoder.push(Block {
                a: conv(v.pp("a"), cin, c, if i == 0 { 1 } else { 2 })?,
                b: conv(v.pp("b"), c, c, 1)?,
            });
            cin = c;
        }
        let mut decoder = Vec::new();
        let mut heads = Vec::new();
        for (i, &c) in cfg.decoder.iter().enumerate() {
            // Level i takes the upsampled level i+1 (decoder or, deepest, encoder) + skip.
            let below = if i + 1 < cfg.decoder.len() {
                cfg.decoder[i + 1]
            } else {
                e[e.len() - 1]
            };
            let v = vb.pp(format!("decoder.{i}"));
            decoder.push(Block {
                a: conv(v.pp("a"), below + e[i], c, 1)?,
                b: conv(v.pp("b"), c, c, 1)?,
            });
            heads.push(conv(vb.pp(format!("head.{i}")), c, 1, 1)?);
        }
        Ok(Self {
            cfg: cfg.clone(),
            encoder,
            decoder,
            heads,
        })
    }

    pub fn config(&self) -> &DepthNetConfig {
        &self.cfg
    }

    /// Inference: the finest sigmoid disparity at 1/fold resolution, before its bilinear
    /// upsampling (the caller resizes it straight to the frame size); the coarser heads
    /// are skipped and the convolutions use the forward-only kernel. No gradient.
    pub fn infer_low_res(&self, image: &Tensor) -> Result<Tensor> {
        let y = self.decode(image, Mode::Inference)?;
        y.into_iter()
            .next()
            .flatten()
            .ok_or_else(|| candle_core::Error::msg("missing scale"))
    }

    /// Sigmoid disparities for `image` `[B, 3, H, W]` in [0, 1]: scale 0 at H×W, then
    /// H/2, H/4, H/8 (as many scales as decoder levels).
    pub fn forward(&self, image: &Tensor) -> Result<Vec<Tensor>> {
        self.decode(image, Mode::Training)?
            .into_iter()
            .map(|o| o.ok_or_else(|| candle_core::Error::msg("missing scale")))
            .collect()
    }

    fn decode(&self, image: &Tensor, mode: Mode) -> Result<Vec<Option<Tensor>>> {
        let inference = mode == Mode::Inference;
        let (_, _, h, w) = image.dims4()?;
        let m = self.cfg.size_multiple();
        if !h.is_multiple_of(m) || !w.is_multiple_of(m) {
            candle_core::bail!("DepthNet: input {w}x{h} must be a multiple of {m} in both sides");
        }
        let mut x = pixel_unshuffle(image, self.cfg.fold)?;
        let mut skips = Vec::new();
        for block in &self.encoder {
            x = block.forward(&x, inference)?;
            skips.push(x.clone());
        }
        let mut outs = vec![None; self.decoder.len()];
        let mut y = skips
            .pop()
            .ok_or_else(|| candle_core::Error::msg("empty encoder"))?;
        for i in (0..self.decoder.len()).rev() {
            let up = upsample2(&y)?;
            y = self.decoder[i].forward(&Tensor::cat(&[&up, &skips[i]], 1)?, inference)?;
            if !inference {
                let disp = candle_nn::ops::sigmoid(&self.heads[i].forward(&y)?)?;
                outs[i] = Some(upsample_bilinear(&disp, self.cfg.fold)?);
            } else if i == 0 {
                outs[i] = Some(candle_nn::ops::sigmoid(&apply(&self.heads[i], &y, true)?)?);
            }
        }
        Ok(outs)
    }
}
