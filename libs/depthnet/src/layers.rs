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

/// Forward-only 3×3 convolution (padding 1, stride 1 or 2) for inference: im2col in
/// plain loops (row-wise copies) into one contiguous matrix and one candle `matmul`.
/// candle's CPU `conv2d` spends most of its time in strided copies at the channel counts
/// of a small depth network (10–20 GFLOP/s where its matmul reaches ~150, ADR 0005);
/// composing im2col from candle's `narrow`/`stack` is no faster for the same reason.
/// Training keeps candle's `conv2d`, whose backward is verified; this has no gradient.
/// `weight` `[out, in, 3, 3]`, `bias` `[out]` (the layout of `candle_nn::Conv2d`).
pub fn conv3x3_forward(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let (cout, cin, kh, kw) = weight.dims4()?;
    if c != cin || kh != 3 || kw != 3 {
        candle_core::bail!(
            "conv3x3_forward: input {:?} does not fit weights {:?}",
            x.dims(),
            weight.dims()
        );
    }
    if stride != 1 && stride != 2 {
        candle_core::bail!("conv3x3_forward: stride {stride} (1 or 2)");
    }
    let (ho, wo) = (h.div_ceil(stride), w.div_ceil(stride));
    let data = x.flatten_all()?.to_vec1::<f32>()?;
    let mut outs = Vec::with_capacity(b);
    let wm = weight.reshape((cout, cin * 9))?;
    for n in 0..b {
        let img = &data[n * c * h * w..(n + 1) * c * h * w];
        // cols[(ci·9 + ky·3 + kx), oy·wo + ox] = img[ci, s·oy + ky − 1, s·ox + kx − 1] or 0.
        let mut cols = vec![0f32; c * 9 * ho * wo];
        for ci in 0..c {
            let plane = &img[ci * h * w..(ci + 1) * h * w];
            for ky in 0..3 {
                for kx in 0..3 {
                    let row0 = ((ci * 9 + ky * 3 + kx) * ho) * wo;
                    for oy in 0..ho {
                        let iy = (stride * oy + ky) as isize - 1;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                        let dst = &mut cols[row0 + oy * wo..row0 + (oy + 1) * wo];
                        if stride == 1 {
                            // dst[ox] = src[ox + kx − 1] where inside.
                            match kx {
                                0 => dst[1..].copy_from_slice(&src[..w - 1]),
                                1 => dst.copy_from_slice(src),
                                _ => dst[..w - 1].copy_from_slice(&src[1..]),
                            }
                        } else {
                            for (ox, d) in dst.iter_mut().enumerate() {
                                let ix = (stride * ox + kx) as isize - 1;
                                if ix >= 0 && (ix as usize) < w {
                                    *d = src[ix as usize];
                                }
                            }
                        }
                    }
                }
            }
        }
        let cols = Tensor::from_vec(cols, (c * 9, ho * wo), x.device())?;
        let mut y = wm.matmul(&cols)?;
        if let Some(bias) = bias {
            y = y.broadcast_add(&bias.reshape((cout, 1))?)?;
        }
        outs.push(y.reshape((1, cout, ho, wo))?);
    }
    Tensor::cat(&outs, 0)
}
