//! Differentiable camera geometry for view synthesis: axis-angle → rotation (Rodrigues),
//! back-projection of a depth map, rigid transform and pinhole projection to the pixel
//! coordinates that `bilinear_sample` takes.

use candle_core::{D, Device, Result, Tensor};

/// Pinhole intrinsics in pixels (pixel centres at integers) with plumb_bob distortion
/// (k1, k2, p1, p2, k3 as `sensor_msgs/CameraInfo` and OpenCV): endoscope lenses distort
/// by several pixels at the image border, enough to break view synthesis there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub dist: [f64; 5],
}

impl Intrinsics {
    /// A camera without distortion.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            fx,
            fy,
            cx,
            cy,
            dist: [0.0; 5],
        }
    }

    /// Normalised undistorted (x, y) → normalised distorted.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Normalised distorted → undistorted (fixed-point iteration, as OpenCV's
    /// `undistortPoints`; converges for the mild distortion of endoscopes).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        (x, y)
    }

    fn distorted(&self) -> bool {
        self.dist.iter().any(|&d| d != 0.0)
    }

    /// The same camera for an image scaled by `s` (pixel centres at integers).
    pub fn scaled(&self, s: f64) -> Self {
        Self {
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx + 0.5) * s - 0.5,
            cy: (self.cy + 0.5) * s - 0.5,
            dist: self.dist,
        }
    }
}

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

/// Unit-depth rays `[3, H·W]` of every pixel (x, y, 1), undistorted.
pub fn pixel_rays(
    k: &Intrinsics,
    h: usize,
    w: usize,
    dtype: candle_core::DType,
    dev: &Device,
) -> Result<Tensor> {
    let mut xs = Vec::with_capacity(h * w);
    let mut ys = Vec::with_capacity(h * w);
    for v in 0..h {
        for u in 0..w {
            let (x, y) = k.undistort((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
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
    k: &Intrinsics,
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
    if k.distorted() {
        let [k1, k2, p1, p2, k3] = k.dist;
        let (xx, yy, xy) = (xn.sqr()?, yn.sqr()?, (&xn * &yn)?);
        let r2 = (&xx + &yy)?;
        // 1 + k1 r² + k2 r⁴ + k3 r⁶ by Horner.
        let radial = r2
            .affine(k3, k2)?
            .mul(&r2)?
            .affine(1.0, k1)?
            .mul(&r2)?
            .affine(1.0, 1.0)?;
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
