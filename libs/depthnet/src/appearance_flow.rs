//! AFNet (AF-SfMLearner's "transform" network): per-pixel brightness offsets (appearance
//! flow, tanh, 3 channels) that explain what rigid view synthesis cannot — the light
//! moves with the scope, so the same tissue is brighter when the scope comes closer, and
//! specular highlights move. The target is refined as `clamp(target + AF, 0, 1)` before
//! the photometric comparison, so those changes no longer pull the depth.
//!
//! Input: [warped source, target], folded ×4 like the other networks; output predicted at
//! 1/4 resolution and upsampled bilinearly (brightness changes are smooth).

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, VarBuilder};

use crate::depth_net::{conv, upsample2};
use crate::layers::{pixel_unshuffle, upsample_bilinear};

/// Architecture hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct AppearanceFlowConfig {
    pub fold: usize,
    /// Channels at 1/fold and at 1/(2·fold).
    pub channels: [usize; 2],
}

impl AppearanceFlowConfig {
    pub fn small() -> Self {
        Self {
            fold: 4,
            channels: [48, 64],
        }
    }

    /// The input size must be divisible by this.
    pub fn size_multiple(&self) -> usize {
        2 * self.fold
    }
}

/// The appearance-flow network. Weights under `enc.{0,1,2}`, `dec`, `out`; `out` should
/// start at zero (no correction) — the trainer initialises it so.
#[derive(Debug, Clone)]
pub struct AppearanceFlowNet {
    cfg: AppearanceFlowConfig,
    enc: [Conv2d; 3],
    dec: Conv2d,
    out: Conv2d,
}

impl AppearanceFlowNet {
    pub fn new(cfg: &AppearanceFlowConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.fold == 0 {
            candle_core::bail!("AppearanceFlowNet: fold must be ≥ 1");
        }
        let [c0, c1] = cfg.channels;
        let cin = 6 * cfg.fold * cfg.fold;
        Ok(Self {
            cfg: cfg.clone(),
            enc: [
                conv(vb.pp("enc.0"), cin, c0, 1)?,
                conv(vb.pp("enc.1"), c0, c1, 2)?,
                conv(vb.pp("enc.2"), c1, c1, 1)?,
            ],
            dec: conv(vb.pp("dec"), c1 + c0, c0, 1)?,
            out: conv(vb.pp("out"), c0, 3, 1)?,
        })
    }

    /// Appearance flow `[B, 3, H, W]` in (−1, 1) for a warped source and its target.
    pub fn forward(&self, warped: &Tensor, target: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = target.dims4()?;
        let m = self.cfg.size_multiple();
        if !h.is_multiple_of(m) || !w.is_multiple_of(m) {
            candle_core::bail!("AppearanceFlowNet: input {w}x{h} must be a multiple of {m}");
        }
        let x = pixel_unshuffle(&Tensor::cat(&[warped, target], 1)?, self.cfg.fold)?;
        let e0 = self.enc[0].forward(&x)?.relu()?;
        let e1 = self.enc[1].forward(&e0)?.relu()?;
        let e2 = self.enc[2].forward(&e1)?.relu()?;
        let d = self
            .dec
            .forward(&Tensor::cat(&[&upsample2(&e2)?, &e0], 1)?)?
            .relu()?;
        upsample_bilinear(&self.out.forward(&d)?.tanh()?, self.cfg.fold)
    }
}
