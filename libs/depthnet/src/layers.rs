//! Small layers composed from candle ops that have correct backward passes.

use candle_core::{Result, Tensor};

/// Space-to-depth: `[B, C, H, W]` → `[B, C·r², H/r, W/r]` (PyTorch `pixel_unshuffle`).
/// Lets a network run its convolutions at low resolution with many channels, where
/// candle's CPU convolution is fast, without discarding input pixels.
pub fn pixel_unshuffle(x: &Tensor, r: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if !h.is_multiple_of(r) || !w.is_multiple_of(r) {
        candle_core::bail!("pixel_unshuffle: {h}x{w} is not divisible by {r}");
    }
    x.reshape((b, c, h / r, r, w / r, r))?
        .permute((0, 1, 3, 5, 2, 4))?
        .reshape((b, c * r * r, h / r, w / r))
}

/// Depth-to-space: `[B, C·r², H, W]` → `[B, C, H·r, W·r]` (PyTorch `pixel_shuffle`).
pub fn pixel_shuffle(x: &Tensor, r: usize) -> Result<Tensor> {
    let (b, cr, h, w) = x.dims4()?;
    if !cr.is_multiple_of(r * r) {
        candle_core::bail!("pixel_shuffle: {cr} channels are not divisible by {r}²");
    }
    let c = cr / (r * r);
    x.reshape((b, c, r, r, h, w))?
        .permute((0, 1, 4, 2, 5, 3))?
        .reshape((b, c, h * r, w * r))
}

/// Monodepth2's `disp_to_depth`: sigmoid output σ → depth = 1 / (1/max + (1/min − 1/max)·σ).
pub fn disp_to_depth(sigmoid: &Tensor, min_depth: f64, max_depth: f64) -> Result<Tensor> {
    let (min_disp, max_disp) = (1.0 / max_depth, 1.0 / min_depth);
    sigmoid.affine(max_disp - min_disp, min_disp)?.recip()
}

/// Bilinear ×r upsampling with pixel-centre alignment (OpenCV / PyTorch
/// `align_corners=False` sampling positions, border clamped), through the differentiable
/// sampler: candle's `upsample_bilinear2d` has no backward.
pub fn upsample_bilinear(x: &Tensor, r: usize) -> Result<Tensor> {
    let (b, _, h, w) = x.dims4()?;
    let (ho, wo) = (h * r, w * r);
    let mut grid = Vec::with_capacity(ho * wo * 2);
    for v in 0..ho {
        let sy = (v as f64 + 0.5) / r as f64 - 0.5;
        for u in 0..wo {
            grid.push((u as f64 + 0.5) / r as f64 - 0.5);
            grid.push(sy);
        }
    }
    let coords = Tensor::from_vec(grid, (1, ho, wo, 2), x.device())?
        .to_dtype(x.dtype())?
        .broadcast_as((b, ho, wo, 2))?
        .contiguous()?;
    crate::sampler::bilinear_sample(x, &coords)
}
