//! Photometric and smoothness losses (AF-SfMLearner `layers.py`): SSIM with a 3×3 box
//! window and reflection padding, `0.85·(1 − SSIM)/2 + 0.15·L1`, and the edge-aware
//! smoothness of mean-normalised disparity. candle has no reflection padding or stride-1
//! average pooling with a correct backward, so both are composed from `narrow` and `cat`.

use candle_core::{D, Result, Tensor};

/// Reflection padding by one pixel on H and W (PyTorch `ReflectionPad2d(1)`).
pub fn reflect_pad1(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let top = x.narrow(2, 1, 1)?;
    let bottom = x.narrow(2, h - 2, 1)?;
    let x = Tensor::cat(&[&top, x, &bottom], 2)?;
    let left = x.narrow(3, 1, 1)?;
    let right = x.narrow(3, w - 2, 1)?;
    Tensor::cat(&[&left, &x, &right], 3)
}

/// 3×3 mean of an already padded tensor (output is 2 smaller in H and W).
pub fn box3(x: &Tensor) -> Result<Tensor> {
    let (_, _, hp, wp) = x.dims4()?;
    let (h, w) = (hp - 2, wp - 2);
    let rows = (x.narrow(2, 0, h)? + x.narrow(2, 1, h)?)?.add(&x.narrow(2, 2, h)?)?;
    let cols = (rows.narrow(3, 0, w)? + rows.narrow(3, 1, w)?)?.add(&rows.narrow(3, 2, w)?)?;
    cols.affine(1.0 / 9.0, 0.0)
}

/// Per-pixel (1 − SSIM)/2 clamped to [0, 1], as Monodepth2's `SSIM` module.
pub fn ssim_loss(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    const C1: f64 = 0.01 * 0.01;
    const C2: f64 = 0.03 * 0.03;
    let xp = reflect_pad1(x)?;
    let yp = reflect_pad1(y)?;
    let mu_x = box3(&xp)?;
    let mu_y = box3(&yp)?;
    let sigma_x = (box3(&xp.sqr()?)? - mu_x.sqr()?)?;
    let sigma_y = (box3(&yp.sqr()?)? - mu_y.sqr()?)?;
    let sigma_xy = (box3(&(&xp * &yp)?)? - (&mu_x * &mu_y)?)?;
    let n = ((&mu_x * &mu_y)?.affine(2.0, C1)? * sigma_xy.affine(2.0, C2)?)?;
    let d =
        ((mu_x.sqr()? + mu_y.sqr()?)?.affine(1.0, C1)? * (sigma_x + sigma_y)?.affine(1.0, C2)?)?;
    (1.0 - (n / d)?)?.affine(0.5, 0.0)?.clamp(0.0, 1.0)
}

/// Photometric error per pixel `[B, 1, H, W]`: 0.85·(1 − SSIM)/2 + 0.15·|x − y|, channel mean.
pub fn photometric(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    let l1 = (pred - target)?.abs()?.mean_keepdim(1)?;
    let ssim = ssim_loss(pred, target)?.mean_keepdim(1)?;
    ssim.affine(0.85, 0.0)? + l1.affine(0.15, 0.0)?
}

/// Edge-aware smoothness of disparity `[B, 1, H, W]` (normalise by its mean first, as
/// Monodepth2) guided by the image `[B, 3, H, W]`.
pub fn edge_aware_smoothness(disp: &Tensor, image: &Tensor) -> Result<Tensor> {
    let mean = disp.mean_keepdim(2)?.mean_keepdim(3)?;
    edge_weighted_variation(&disp.broadcast_div(&(mean + 1e-7)?)?, image)
}

/// Mean over pixels of the channel-mean first differences |∂x| (along x and y), each
/// weighted by exp(−|∂image|): flat where the image is flat, free at image edges.
fn edge_weighted_variation(x: &Tensor, image: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let diff = |t: &Tensor, dim: usize, len: usize| -> Result<Tensor> {
        (t.narrow(dim, 0, len - 1)? - t.narrow(dim, 1, len - 1)?)?
            .abs()?
            .mean_keepdim(1)
    };
    let gx = (diff(x, 3, w)? * diff(image, 3, w)?.neg()?.exp()?)?.mean_all()?;
    let gy = (diff(x, 2, h)? * diff(image, 2, h)?.neg()?.exp()?)?.mean_all()?;
    gx + gy
}

/// Mean over all dimensions but the batch (helper for per-sample terms).
pub fn mean_per_sample(x: &Tensor) -> Result<Tensor> {
    x.flatten_from(1)?.mean(D::Minus1)
}

/// Monodepth2's per-pixel minimum reprojection with auto-masking: for every pixel, the
/// smallest photometric error over the warped sources and the *unwarped* sources; pixels
/// where an unwarped source wins (static scene, camera still, or moving with the camera)
/// contribute that smaller error and are reported as masked out. Identity errors get a
/// +1e-5 tie-break (Monodepth2 adds random noise of that size; a constant keeps training
/// deterministic). Returns (mean loss, fraction of pixels kept).
pub fn min_reprojection_automask(
    target: &Tensor,
    warped: &[Tensor],
    sources: &[Tensor],
) -> Result<(Tensor, Tensor)> {
    let refined: Vec<Tensor> = warped.iter().map(|_| target.clone()).collect();
    min_reprojection_automask_refined(target, &refined, warped, sources)
}

/// As [`min_reprojection_automask`], with each warped source compared with its own
/// refined target (the target corrected by that source's appearance flow); the identity
/// errors that decide the auto-mask still use the raw target.
pub fn min_reprojection_automask_refined(
    target: &Tensor,
    refined: &[Tensor],
    warped: &[Tensor],
    sources: &[Tensor],
) -> Result<(Tensor, Tensor)> {
    if warped.is_empty() || warped.len() != sources.len() || refined.len() != warped.len() {
        candle_core::bail!(
            "min_reprojection_automask: need one warped image and one refined target per source"
        );
    }
    let mut errors = Vec::new();
    for s in sources {
        errors.push((photometric(s, target)? + 1e-5)?);
    }
    let n_identity = errors.len();
    for (w, r) in warped.iter().zip(refined) {
        errors.push(photometric(w, r)?);
    }
    let all = Tensor::cat(&errors, 1)?; // [B, 2S, H, W]
    let min = all.min_keepdim(1)?;
    let best = all.argmin_keepdim(1)?;
    let kept = best
        .ge(n_identity as u32)?
        .to_dtype(target.dtype())?
        .mean_all()?;
    Ok((min.mean_all()?, kept))
}

/// AF-SfMLearner's `get_smooth_bright`: the first differences of the appearance flow
/// `[B, 3, H, W]`, down-weighted at image edges (no mean normalisation: the flow is an
/// offset, not a scale-free quantity).
pub fn appearance_flow_smoothness(flow: &Tensor, image: &Tensor) -> Result<Tensor> {
    edge_weighted_variation(flow, image)
}
