//! Inference with trained DepthNet weights: rgb8 frames of any size → relative depth of
//! the same size. Weights are loaded as plain tensors (no autograd graph is recorded,
//! which saves 10–25 % per frame in candle's CPU backend) and the architecture is read
//! from the tensor shapes, so one file is all a node needs.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use crate::depth_net::{DepthNet, DepthNetConfig};

/// Names of the metadata tensors stored beside the weights by [`export_depth_weights`].
pub const META_INPUT_SIZE: &str = "meta.input_size";
pub const META_DEPTH_RANGE: &str = "meta.depth_range";
/// Present (value 1) in the weights of a metric student ([`export_metric_weights`]):
/// its depth is in metres, not in an arbitrary unit.
pub const META_METRIC: &str = "meta.metric";

/// Why weights could not be used or a frame could not be processed.
#[derive(Debug, thiserror::Error)]
pub enum InferenceError {
    #[error("weights {path}: {source}")]
    Load {
        path: String,
        source: candle_core::Error,
    },
    #[error("weights {path}: {what}")]
    Weights { path: String, what: String },
    #[error("frame {width}x{height} has {got} bytes, expected {expected} (rgb8)")]
    FrameSize {
        width: usize,
        height: usize,
        got: usize,
        expected: usize,
    },
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

/// A trained depth network ready to run.
#[derive(Debug)]
pub struct DepthEstimator {
    net: DepthNet,
    /// The network's input size (frames are resized to it and the depth back).
    pub width: usize,
    pub height: usize,
    min_depth: f64,
    max_depth: f64,
    /// The weights are a metric student's: [`DepthEstimator::predict`] gives metres.
    pub metric: bool,
}

/// Writes the depth network's weights of a training var map (names `depth.*`) with the
/// input size and depth range, as the file [`DepthEstimator::load`] reads.
pub fn export_depth_weights(
    varmap: &candle_nn::VarMap,
    path: &Path,
    width: usize,
    height: usize,
    min_depth: f64,
    max_depth: f64,
) -> candle_core::Result<()> {
    export(varmap, path, (width, height), (min_depth, max_depth), false)
}

/// As [`export_depth_weights`] for a metric student: the depth range is in metres and
/// the file is marked metric, so that a node can refuse relative weights where it needs
/// metres (and say so).
pub fn export_metric_weights(
    varmap: &candle_nn::VarMap,
    path: &Path,
    width: usize,
    height: usize,
    min_depth_m: f64,
    max_depth_m: f64,
) -> candle_core::Result<()> {
    export(
        varmap,
        path,
        (width, height),
        (min_depth_m, max_depth_m),
        true,
    )
}

fn export(
    varmap: &candle_nn::VarMap,
    path: &Path,
    (width, height): (usize, usize),
    (min_depth, max_depth): (f64, f64),
    metric: bool,
) -> candle_core::Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| candle_core::Error::msg("varmap lock"))?;
    let mut out: HashMap<String, Tensor> = data
        .iter()
        .filter(|(k, _)| k.starts_with("depth."))
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    out.insert(
        META_INPUT_SIZE.into(),
        Tensor::new(&[width as u32, height as u32], &Device::Cpu)?,
    );
    out.insert(
        META_DEPTH_RANGE.into(),
        Tensor::new(&[min_depth as f32, max_depth as f32], &Device::Cpu)?,
    );
    if metric {
        out.insert(META_METRIC.into(), Tensor::new(&[1u32], &Device::Cpu)?);
    }
    candle_core::safetensors::save(&out, path)
}

impl DepthEstimator {
    /// Loads weights written by [`export_depth_weights`] or a training checkpoint (then
    /// `input_size` must be given). `input_size` overrides the stored size.
    pub fn load(path: &Path, input_size: Option<(usize, usize)>) -> Result<Self, InferenceError> {
        let p = path.display().to_string();
        let tensors = candle_core::safetensors::load(path, &Device::Cpu).map_err(|source| {
            InferenceError::Load {
                path: p.clone(),
                source,
            }
        })?;
        let bad = |what: String| InferenceError::Weights {
            path: p.clone(),
            what,
        };
        let dims = |name: &str| -> Result<Vec<usize>, InferenceError> {
            tensors
                .get(name)
                .map(|t| t.dims().to_vec())
                .ok_or_else(|| bad(format!("no tensor `{name}` (not DepthNet weights?)")))
        };
        // The architecture from the shapes: conv weights are [out, in, 3, 3].
        let first = dims("depth.encoder.0.a.weight")?;
        let fold = ((first[1] / 3) as f64).sqrt().round() as usize;
        if first.len() != 4 || fold == 0 || 3 * fold * fold != first[1] {
            return Err(bad(format!("depth.encoder.0.a.weight has shape {first:?}")));
        }
        let mut encoder = Vec::new();
        while let Some(t) = tensors.get(&format!("depth.encoder.{}.b.weight", encoder.len())) {
            encoder.push(t.dims()[0]);
        }
        let mut decoder = Vec::new();
        while let Some(t) = tensors.get(&format!("depth.decoder.{}.b.weight", decoder.len())) {
            decoder.push(t.dims()[0]);
        }
        let cfg = DepthNetConfig {
            fold,
            encoder,
            decoder,
        };
        cfg.validate().map_err(bad)?;
        let stored = match tensors.get(META_INPUT_SIZE) {
            Some(t) => {
                let v = t
                    .to_dtype(DType::U32)
                    .and_then(|t| t.to_vec1::<u32>())
                    .map_err(|e| bad(format!("{META_INPUT_SIZE}: {e}")))?;
                (v.len() == 2).then(|| (v[0] as usize, v[1] as usize))
            }
            None => None,
        };
        let (width, height) = input_size.or(stored).ok_or_else(|| {
            bad("no stored input size; give the network input size explicitly".into())
        })?;
        let m = cfg.size_multiple();
        if width == 0 || height == 0 || !width.is_multiple_of(m) || !height.is_multiple_of(m) {
            return Err(bad(format!(
                "input size {width}x{height} must be a positive multiple of {m}"
            )));
        }
        let (min_depth, max_depth) = match tensors.get(META_DEPTH_RANGE) {
            Some(t) => {
                let v = t
                    .to_dtype(DType::F32)
                    .and_then(|t| t.to_vec1::<f32>())
                    .map_err(|e| bad(format!("{META_DEPTH_RANGE}: {e}")))?;
                if v.len() != 2 || !(v[0] > 0.0 && v[1] > v[0]) {
                    return Err(bad(format!("{META_DEPTH_RANGE} is {v:?}")));
                }
                (f64::from(v[0]), f64::from(v[1]))
            }
            None => {
                let d = crate::train::TrainConfig::default();
                (d.min_depth, d.max_depth)
            }
        };
        let metric = match tensors.get(META_METRIC) {
            Some(t) => {
                let v = t
                    .to_dtype(DType::U32)
                    .and_then(|t| t.to_vec1::<u32>())
                    .map_err(|e| bad(format!("{META_METRIC}: {e}")))?;
                v == [1]
            }
            None => false,
        };
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
        let net = DepthNet::new(&cfg, vb.pp("depth")).map_err(|source| InferenceError::Load {
            path: p.clone(),
            source,
        })?;
        Ok(Self {
            net,
            width,
            height,
            min_depth,
            max_depth,
            metric,
        })
    }

    pub fn config(&self) -> &DepthNetConfig {
        self.net.config()
    }

    /// The output's bounds (metres for a metric student, else the relative unit's).
    pub fn depth_range(&self) -> (f64, f64) {
        (self.min_depth, self.max_depth)
    }

    /// Depth (relative, unitless, positive; metres for a metric student) of an rgb8 frame `width × height`, at the
    /// frame's size: the frame is resized to the network's input (area-weighted, as in
    /// training), the finest disparity resized bilinearly to the frame (for a frame of
    /// the network's size that is exactly the network's own ×fold upsampling) and
    /// converted to depth.
    pub fn predict(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> Result<Vec<f32>, InferenceError> {
        if width == 0 || height == 0 || rgb.len() != 3 * width * height {
            return Err(InferenceError::FrameSize {
                width,
                height,
                got: rgb.len(),
                expected: 3 * width * height,
            });
        }
        let (w, h) = (self.width, self.height);
        let small = if (width, height) == (w, h) {
            rgb.to_vec()
        } else {
            let im = image::RgbImage::from_raw(width as u32, height as u32, rgb.to_vec()).ok_or(
                InferenceError::FrameSize {
                    width,
                    height,
                    got: rgb.len(),
                    expected: 3 * width * height,
                },
            )?;
            image::imageops::resize(
                &im,
                w as u32,
                h as u32,
                image::imageops::FilterType::Triangle,
            )
            .into_raw()
        };
        let mut planes = vec![0f32; 3 * w * h];
        for i in 0..w * h {
            for c in 0..3 {
                planes[c * w * h + i] = f32::from(small[3 * i + c]) / 255.0;
            }
        }
        let x = Tensor::from_vec(planes, (1, 3, h, w), &Device::Cpu)?;
        let low = self.net.infer_low_res(&x)?;
        let (_, _, lh, lw) = low.dims4()?;
        let low = low.flatten_all()?.to_vec1::<f32>()?;
        // Disparity is resized (as training upsamples it), then converted to depth.
        let disp = resize_bilinear(&low, lw, lh, width, height);
        let (lo, hi) = (1.0 / self.max_depth, 1.0 / self.min_depth);
        Ok(disp
            .iter()
            .map(|&s| (1.0 / (lo + (hi - lo) * f64::from(s))) as f32)
            .collect())
    }
}

/// Bilinear resize of a single-channel map with pixel-centre alignment.
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    if (sw, sh) == (dw, dh) {
        return src.to_vec();
    }
    let (sx, sy) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
    let mut out = vec![0f32; dw * dh];
    for v in 0..dh {
        let fy = ((v as f64 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f64);
        let y0 = fy.floor() as usize;
        let y1 = (y0 + 1).min(sh - 1);
        let b = (fy - y0 as f64) as f32;
        for u in 0..dw {
            let fx = ((u as f64 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f64);
            let x0 = fx.floor() as usize;
            let x1 = (x0 + 1).min(sw - 1);
            let a = (fx - x0 as f64) as f32;
            let at = |x: usize, y: usize| src[y * sw + x];
            out[v * dw + u] = (at(x0, y0) * (1.0 - a) + at(x1, y0) * a) * (1.0 - b)
                + (at(x0, y1) * (1.0 - a) + at(x1, y1) * a) * b;
        }
    }
    out
}
