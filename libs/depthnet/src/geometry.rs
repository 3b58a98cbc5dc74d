//! Differentiable camera geometry for view synthesis: axis-angle → rotation (Rodrigues),
//! back-projection of a depth map, rigid transform and pinhole projection to the pixel
//! coordinates that `bilinear_sample` takes.

use candle_core::{D, Device, Result, Tensor};

/// The camera: pinhole intrinsics in pixels (pixel centres at integers) with the
/// distortion of `sensor_msgs/CameraInfo` and OpenCV (endoscope lenses distort by several
/// pixels at the image border, enough to break view synthesis there). The scalar model
/// is `metriscope_camera`'s; [`project_to_source`] is its tensor form, tested equal to it.
pub use metriscope_camera::Camera;

/// Rotation matrices `[B, 3, 3]` from axis-angle vectors `[B, 3]` (Rodrigues:
/// R = I + sin θ K + (1 − cos θ) K², with θ kept away from 0 for a finite gradient).
pub fn rodrigues(axis_angle: &Tensor) -> Result<Tensor> {
    let (b, _) = axis_angle.dims2()?;
    let theta = (axis_angle.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?; // [B, 1]
    let k = axis_angle.broadcast_div(&theta)?;
    let kx = k.narrow(1, 0, 1)?;
    let ky = k.narrow(1, 1, 1)?;
    let kz = k.narrow(1, 2, 1)?;
    let zero = kx.zeros_like()?;
    // Skew matrix rows, each [B, 3].
    let row0 = Tensor::cat(&[&zero, &kz.neg()?, &ky], 1)?;
    let row1 = Tensor::cat(&[&kz, &zero, &kx.neg()?], 1)?;
    let row2 = Tensor::cat(&[&ky.neg()?, &kx, &zero], 1)?;
    let kmat = Tensor::stack(&[&row0, &row1, &row2], 1)?; // [B, 3, 3]
    let k2 = kmat.matmul(&kmat)?;
    let eye = Tensor::eye(3, axis_angle.dtype(), axis_angle.device())?
        .unsqueeze(0)?
        .broadcast_as((b, 3, 3))?;
    let s = theta.sin()?.unsqueeze(D::Minus1)?;
    let c = (1.0 - theta.cos()?)?.unsqueeze(D::Minus1)?;
    (eye + kmat.broadcast_mul(&s)?)? + k2.broadcast_mul(&c)?
}

/// Unit-depth rays `[3, H·W]` of every pixel (x, y, 1), undistorted (`k` at the size
/// `w × h`; NaN where undistortion does not converge, never inside a validated camera).
pub fn pixel_rays(
    k: &Camera,
    h: usize,
    w: usize,
    dtype: candle_core::DType,
    dev: &Device,
) -> Result<Tensor> {
    let mut xs = Vec::with_capacity(h * w);
    let mut ys = Vec::with_capacity(h * w);
    for v in 0..h {
        for u in 0..w {
            let (x, y) = k.ray(u as f64, v as f64);
            xs.push(x);
            ys.push(y);
        }
    }
    let ones = vec![1.0; h * w];
    Tensor::from_vec([xs, ys, ones].concat(), (3, h * w), dev)?.to_dtype(dtype)
}

/// Where each target pixel lands in the source image: depth `[B, 1, H, W]` of the target,
/// `rotation` `[B, 3, 3]` and `translation` `[B, 3]` mapping target-camera points into
/// the source camera. Returns pixel coordinates `[B, H, W, 2]`.
pub fn project_to_source(
    depth: &Tensor,
    k: &Camera,
    rays: &Tensor,
    rotation: &Tensor,
    translation: &Tensor,
) -> Result<Tensor> {
    let (b, _, h, w) = depth.dims4()?;
    let d = depth.reshape((b, 1, h * w))?;
    let points = rays.unsqueeze(0)?.broadcast_mul(&d)?; // [B, 3, HW]
    let moved = rotation
        .matmul(&points)?
        .broadcast_add(&translation.unsqueeze(D::Minus1)?)?;
    let x = moved.narrow(1, 0, 1)?;
    let y = moved.narrow(1, 1, 1)?;
    // Points behind or at the camera are pushed to a tiny positive depth (as Monodepth2's
    // eps), which sends them far outside the image where sampling clamps.
    let z = moved.narrow(1, 2, 1)?.clamp(1e-6, f64::INFINITY)?;
    let (mut xn, mut yn) = ((x / &z)?, (y / &z)?);
    if k.is_distorted() {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = k.dist;
        let (xx, yy, xy) = (xn.sqr()?, yn.sqr()?, (&xn * &yn)?);
        let r2 = (&xx + &yy)?;
        // 1 + a r² + b r⁴ + c r⁶ by Horner.
        let poly = |a: f64, b: f64, c: f64| -> Result<Tensor> {
            r2.affine(c, b)?
                .mul(&r2)?
                .affine(1.0, a)?
                .mul(&r2)?
                .affine(1.0, 1.0)
        };
        let mut radial = poly(k1, k2, k3)?;
        if [k4, k5, k6].iter().any(|&c| c != 0.0) {
            radial = (radial / poly(k4, k5, k6)?)?;
        }
        let xd = ((&xn * &radial)? + xy.affine(2.0 * p1, 0.0)?)?
            .add(&(&r2 + xx.affine(2.0, 0.0)?)?.affine(p2, 0.0)?)?;
        let yd = ((&yn * &radial)? + xy.affine(2.0 * p2, 0.0)?)?
            .add(&(&r2 + yy.affine(2.0, 0.0)?)?.affine(p1, 0.0)?)?;
        (xn, yn) = (xd, yd);
    }
    let u = xn.affine(k.fx, k.cx)?;
    let v = yn.affine(k.fy, k.cy)?;
    Tensor::cat(&[&u, &v], 1)?
        .reshape((b, 2, h, w))?
        .permute((0, 2, 3, 1))?
        .contiguous()
}
