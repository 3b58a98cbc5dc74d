//! PoseNet: the relative motion between two frames as axis-angle + translation (Monodepth2
//! PoseDecoder semantics: spatially averaged, scaled by 0.01 so training starts near the
//! identity), on the same folded input as DepthNet.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, VarBuilder};

use crate::layers::pixel_unshuffle;

/// Architecture hyper-parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseNetConfig {
    pub fold: usize,
    /// Channels of the stride-2 stages after the folded input.
    pub channels: Vec<usize>,
    /// Output scale (Monodepth2 0.01, AF-SfMLearner 0.001).
    pub output_scale: f64,
}

impl PoseNetConfig {
    pub fn small() -> Self {
        Self {
            fold: 4,
            channels: vec![32, 48, 64, 96, 128],
            output_scale: 0.01,
        }
    }
}

/// The pose network. Weights under `stage.N` and `out`.
#[derive(Debug, Clone)]
pub struct PoseNet {
    cfg: PoseNetConfig,
    stages: Vec<Conv2d>,
    out: Conv2d,
}

impl PoseNet {
    pub fn new(cfg: &PoseNetConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.channels.is_empty() || cfg.fold == 0 {
            candle_core::bail!("PoseNet: need at least one stage and fold ≥ 1");
        }
        let mut cin = 6 * cfg.fold * cfg.fold;
        let mut stages = Vec::new();
        for (i, &c) in cfg.channels.iter().enumerate() {
            stages.push(candle_nn::conv2d(
                cin,
                c,
                3,
                Conv2dConfig {
                    padding: 1,
                    stride: if i == 0 { 1 } else { 2 },
                    ..Default::default()
                },
                vb.pp(format!("stage.{i}")),
            )?);
            cin = c;
        }
        let out = candle_nn::conv2d(cin, 6, 1, Conv2dConfig::default(), vb.pp("out"))?;
        Ok(Self {
            cfg: cfg.clone(),
            stages,
            out,
        })
    }

    /// (axis-angle `[B, 3]`, translation `[B, 3]`) of the motion taking points of the
    /// `target` camera into the `source` camera.
    pub fn forward(&self, target: &Tensor, source: &Tensor) -> Result<(Tensor, Tensor)> {
        // Every stride-2 stage must see an even size: candle's strided conv2d backward
        // fails when H and W need different output padding (candle 0.11).
        let (_, _, h, w) = target.dims4()?;
        let m = self.cfg.fold << (self.cfg.channels.len() - 1);
        if !h.is_multiple_of(m) || !w.is_multiple_of(m) {
            candle_core::bail!("PoseNet: input {w}x{h} must be a multiple of {m} in both sides");
        }
        let x = Tensor::cat(&[target, source], 1)?;
        let mut x = pixel_unshuffle(&x, self.cfg.fold)?;
        for s in &self.stages {
            x = s.forward(&x)?.relu()?;
        }
        let y = self
            .out
            .forward(&x)?
            .mean(3)?
            .mean(2)?
            .affine(self.cfg.output_scale, 0.0)?;
        Ok((y.narrow(1, 0, 3)?, y.narrow(1, 3, 3)?))
    }
}
