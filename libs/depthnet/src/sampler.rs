//! A differentiable bilinear sampler (candle has no `grid_sample`): gathers of the four
//! neighbours with `index_select` on a `[B·H·W, C]` view, blended by weights computed from
//! the (non-detached) coordinates, so the gradient reaches both the image and the
//! coordinates. Coordinates outside the image are clamped to the border (PyTorch's
//! `padding_mode="border"`), whose gradient with respect to the coordinates is zero.

use candle_core::{D, DType, Result, Tensor};

/// Samples `image` `[B, C, H, W]` at pixel coordinates `coords` `[B, Ho, Wo, 2]` (x, y;
/// pixel centres at integers, i.e. `align_corners=True` in normalised terms). Returns
/// `[B, C, Ho, Wo]`.
pub fn bilinear_sample(image: &Tensor, coords: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = image.dims4()?;
    let (cb, ho, wo, two) = coords.dims4()?;
    if cb != b || two != 2 {
        candle_core::bail!(
            "bilinear_sample: coords {:?} do not fit image {:?}",
            coords.dims(),
            image.dims()
        );
    }
    let dtype = image.dtype();
    let coords = coords.to_dtype(dtype)?;
    let x = coords.narrow(D::Minus1, 0, 1)?.squeeze(D::Minus1)?;
    let y = coords.narrow(D::Minus1, 1, 1)?.squeeze(D::Minus1)?;
    let x = x.clamp(0.0, (w - 1) as f64)?;
    let y = y.clamp(0.0, (h - 1) as f64)?;
    // Integer corners from detached coordinates (floor has no useful gradient).
    let x0 = x.detach().floor()?;
    let y0 = y.detach().floor()?;
    let x1 = (&x0 + 1.0)?.clamp(0.0, (w - 1) as f64)?;
    let y1 = (&y0 + 1.0)?.clamp(0.0, (h - 1) as f64)?;
    let wx1 = (&x - &x0)?;
    let wy1 = (&y - &y0)?;
    let wx0 = (1.0 - &wx1)?;
    let wy0 = (1.0 - &wy1)?;
    // Flat indices b·H·W + y·W + x.
    let base = Tensor::arange(0u32, b as u32, image.device())?
        .to_dtype(dtype)?
        .affine((h * w) as f64, 0.0)?
        .reshape((b, 1, 1))?;
    let index = |yy: &Tensor, xx: &Tensor| -> Result<Tensor> {
        yy.affine(w as f64, 0.0)?
            .add(xx)?
            .broadcast_add(&base)?
            .flatten_all()?
            .to_dtype(DType::U32)
    };
    let flat = image
        .permute((0, 2, 3, 1))?
        .reshape((b * h * w, c))?
        .contiguous()?;
    let gather = |yy: &Tensor, xx: &Tensor| -> Result<Tensor> {
        flat.index_select(&index(yy, xx)?, 0)?
            .reshape((b, ho, wo, c))
    };
    let weight = |a: &Tensor, bb: &Tensor| -> Result<Tensor> { (a * bb)?.unsqueeze(D::Minus1) };
    let v00 = gather(&y0, &x0)?.broadcast_mul(&weight(&wy0, &wx0)?)?;
    let v01 = gather(&y0, &x1)?.broadcast_mul(&weight(&wy0, &wx1)?)?;
    let v10 = gather(&y1, &x0)?.broadcast_mul(&weight(&wy1, &wx0)?)?;
    let v11 = gather(&y1, &x1)?.broadcast_mul(&weight(&wy1, &wx1)?)?;
    ((v00 + v01)? + (v10 + v11)?)?
        .permute((0, 3, 1, 2))?
        .contiguous()
}
