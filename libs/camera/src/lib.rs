//! One camera model for every crate: pinhole intrinsics with pixel centres at integer
//! coordinates, and the distortion of `sensor_msgs/CameraInfo` and OpenCV. `plumb_bob`
//! (k1 k2 p1 p2 k3) and `rational_polynomial` (k1 k2 p1 p2 k3 k4 k5 k6) are one formula:
//!
//! ```text
//! radial = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)
//! x_d = x·radial + 2 p1 x y + p2 (r² + 2x²)
//! y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y
//! ```
//!
//! with k4 = k5 = k6 = 0 for plumb_bob. Undistortion is iterative (Newton on the 2×2
//! Jacobian) with a convergence bound and a named failure; [`Camera::validate`] checks
//! that it converges over the whole image, so that [`Camera::ray`] cannot fail on a
//! validated camera. Checked against OpenCV (`cv2.projectPoints`,
//! `cv2.undistortPointsIter`, `cv2.initUndistortRectifyMap`) in `tests/opencv.rs`.

pub mod binning;

use nalgebra::Point3;

/// Distortion coefficients in OpenCV's order: k1, k2, p1, p2, k3, k4, k5, k6.
pub type Coefficients = [f64; 8];

/// ∂(u, v)/∂p of a projection: rows u and v, columns x, y, z.
pub type PixelJacobian = [[f64; 3]; 2];

/// The 8-coefficient form of plumb_bob's five.
pub const fn plumb_bob(d: [f64; 5]) -> Coefficients {
    [d[0], d[1], d[2], d[3], d[4], 0.0, 0.0, 0.0]
}

/// Why a calibration or a point was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("camera size {width}x{height} is not usable")]
    Size { width: u32, height: u32 },
    #[error(
        "camera matrix K {0:?} is not a pinhole matrix [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0"
    )]
    Matrix(Vec<f64>),
    #[error(
        "distortion model {model:?} with {len} coefficients is not supported (plumb_bob: 5, rational_polynomial: 8, or none)"
    )]
    Model { model: String, len: usize },
    #[error("distortion coefficients {0:?} are not finite")]
    NonFinite(Vec<f64>),
    #[error(
        "undistortion does not converge at normalised ({x:.4}, {y:.4}): the distortion folds over inside the image"
    )]
    NotInvertible { x: f64, y: f64 },
    #[error(
        "binning {factor} leaves {width}x{height} of the camera's image (factor 1 to 16, at least 32x32 left)"
    )]
    Binning {
        factor: u32,
        width: u32,
        height: u32,
    },
}

/// Pinhole camera with distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub dist: Coefficients,
}

/// Newton iterations of [`Camera::undistort`] and its convergence bound (normalised
/// units, ~10⁻⁹ px at f = 1000).
const UNDISTORT_ITERATIONS: usize = 50;
const UNDISTORT_TOLERANCE: f64 = 1e-12;

impl Camera {
    /// A camera without distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            dist: [0.0; 8],
        }
    }

    /// From the values of a `sensor_msgs/CameraInfo`: its size, row-major K, D and
    /// distortion model, checked ([`Camera::validate`] included).
    pub fn from_camera_info(
        width: u32,
        height: u32,
        k: &[f64],
        d: &[f64],
        model: &str,
    ) -> Result<Self, CameraError> {
        let pinhole = k.len() == 9
            && k.iter().all(|v| v.is_finite())
            && k[0] > 0.0
            && k[4] > 0.0
            && k[1] == 0.0
            && k[3] == 0.0
            && k[6] == 0.0
            && k[7] == 0.0
            && k[8] == 1.0;
        if !pinhole {
            return Err(CameraError::Matrix(k.to_vec()));
        }
        let mut dist = [0.0; 8];
        match (model, d.len()) {
            ("plumb_bob", 5) | ("rational_polynomial", 8) => dist[..d.len()].copy_from_slice(d),
            ("" | "none", _) if d.iter().all(|&v| v == 0.0) => {}
            _ => {
                return Err(CameraError::Model {
                    model: model.to_owned(),
                    len: d.len(),
                });
            }
        }
        let cam = Self {
            width,
            height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            dist,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// The CameraInfo distortion model and D of this camera: plumb_bob (5) unless a
    /// rational coefficient is set.
    pub fn camera_info_distortion(&self) -> (&'static str, Vec<f64>) {
        if self.dist[5..].iter().all(|&v| v == 0.0) {
            ("plumb_bob", self.dist[..5].to_vec())
        } else {
            ("rational_polynomial", self.dist.to_vec())
        }
    }

    /// Row-major K.
    pub fn k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    #[inline]
    pub fn is_distorted(&self) -> bool {
        self.dist.iter().any(|&d| d != 0.0)
    }

    /// Size, intrinsics and coefficients usable, and undistortion converging at every
    /// border pixel and on a grid inside (the fold of a strong distortion, if any, lies
    /// outside the image).
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::Size {
                width: self.width,
                height: self.height,
            });
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !(positive(self.fx) && positive(self.fy) && self.cx.is_finite() && self.cy.is_finite()) {
            return Err(CameraError::Matrix(self.k().to_vec()));
        }
        if self.dist.iter().any(|v| !v.is_finite()) {
            return Err(CameraError::NonFinite(self.dist.to_vec()));
        }
        if !self.is_distorted() {
            return Ok(());
        }
        let (w, h) = (f64::from(self.width - 1), f64::from(self.height - 1));
        let mut points: Vec<(f64, f64)> = Vec::new();
        for i in 0..=32 {
            let f = f64::from(i) / 32.0;
            points.extend([(f * w, 0.0), (f * w, h), (0.0, f * h), (w, f * h)]);
            for j in 0..=8 {
                points.push((f * w, f64::from(j) / 8.0 * h));
            }
        }
        for (u, v) in points {
            self.try_ray(u, v)?;
        }
        Ok(())
    }

    #[inline]
    fn radial(&self, r2: f64) -> (f64, f64) {
        let [k1, k2, _, _, k3, k4, k5, k6] = self.dist;
        let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        // plumb_bob (the common case, in the tracker's inner loop): no denominator.
        if k4 == 0.0 && k5 == 0.0 && k6 == 0.0 {
            return (num, dnum);
        }
        let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        let dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
        // radial and ∂radial/∂(r²).
        (num / den, (dnum * den - num * dden) / (den * den))
    }

    /// Normalised undistorted (x, y) → normalised distorted.
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        self.distort_with_jacobian(x, y).0
    }

    /// [`Camera::distort`] and its 2×2 Jacobian, row major: [∂xd/∂x, ∂xd/∂y, ∂yd/∂x,
    /// ∂yd/∂y].
    #[inline]
    pub fn distort_with_jacobian(&self, x: f64, y: f64) -> ((f64, f64), [f64; 4]) {
        let [_, _, p1, p2, ..] = self.dist;
        let r2 = x * x + y * y;
        let (rad, drad) = self.radial(r2);
        let xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let cross = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y;
        let j = [
            rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x,
        ];
        ((xd, yd), j)
    }

    /// Normalised distorted → normalised undistorted: Newton's method from (xd, yd) until
    /// the distorted point is within 10⁻¹² of the target, on the lens's own branch
    /// (positive radial factor and Jacobian); an error where it does not converge (beyond
    /// the fold of a strong distortion).
    pub fn undistort(&self, xd: f64, yd: f64) -> Result<(f64, f64), CameraError> {
        if !self.is_distorted() {
            return Ok((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_ITERATIONS {
            let ((dx, dy), j) = self.distort_with_jacobian(x, y);
            let (ex, ey) = (dx - xd, dy - yd);
            let det = j[0] * j[3] - j[1] * j[2];
            if ex.hypot(ey) < UNDISTORT_TOLERANCE {
                // Only the branch that a lens images: beyond the fold of a strong barrel
                // distortion the radial factor turns negative and a point on the far side
                // of the axis maps here too.
                if self.radial(x * x + y * y).0 > 0.0 && det > 0.0 {
                    return Ok((x, y));
                }
                break;
            }
            if det.is_nan() || det.abs() <= 1e-12 {
                break;
            }
            x -= (j[3] * ex - j[1] * ey) / det;
            y -= (j[0] * ey - j[2] * ex) / det;
            if !(x.is_finite() && y.is_finite()) {
                break;
            }
        }
        Err(CameraError::NotInvertible { x: xd, y: yd })
    }

    /// Pixel of a point in the optical frame, if in front of the camera.
    #[inline]
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let (xd, yd) = self.distort(p.x / p.z, p.y / p.z);
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// [`Camera::project`] and the 2×3 Jacobian ∂(u, v)/∂p, rows u and v.
    #[inline]
    pub fn project_with_jacobian(&self, p: &Point3<f64>) -> Option<((f64, f64), PixelJacobian)> {
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let iz = 1.0 / p.z;
        let (x, y) = (p.x * iz, p.y * iz);
        let ((xd, yd), jd) = self.distort_with_jacobian(x, y);
        // ∂(x, y)/∂p.
        let dn = [[iz, 0.0, -x * iz], [0.0, iz, -y * iz]];
        let mut j = [[0.0; 3]; 2];
        for k in 0..3 {
            j[0][k] = self.fx * (jd[0] * dn[0][k] + jd[1] * dn[1][k]);
            j[1][k] = self.fy * (jd[2] * dn[0][k] + jd[3] * dn[1][k]);
        }
        Some(((self.fx * xd + self.cx, self.fy * yd + self.cy), j))
    }

    /// The unit-depth ray (x, y), i.e. direction (x, y, 1), through pixel (u, v).
    pub fn try_ray(&self, u: f64, v: f64) -> Result<(f64, f64), CameraError> {
        self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// [`Camera::try_ray`] for a pixel of a validated camera, where undistortion
    /// converges; elsewhere (a pixel far outside the image of a strongly distorted
    /// camera) NaN, never a wrong ray.
    pub fn ray(&self, u: f64, v: f64) -> (f64, f64) {
        self.try_ray(u, v).unwrap_or((f64::NAN, f64::NAN))
    }

    /// The point at z-depth `depth` seen at pixel (u, v).
    pub fn unproject(&self, u: f64, v: f64, depth: f64) -> Point3<f64> {
        let (x, y) = self.ray(u, v);
        Point3::new(x * depth, y * depth, depth)
    }

    /// The camera of the image binned by `factor` (factor × factor block means; a partial
    /// block at the right or bottom edge dropped): binned pixel u covers pixels
    /// factor·u … factor·u + factor − 1, so centres map as (u + ½)/factor − ½.
    pub fn binned(&self, factor: u32) -> Self {
        let f = f64::from(factor.max(1));
        Self {
            width: self.width / factor.max(1),
            height: self.height / factor.max(1),
            fx: self.fx / f,
            fy: self.fy / f,
            cx: (self.cx + 0.5) / f - 0.5,
            cy: (self.cy + 0.5) / f - 0.5,
            dist: self.dist,
        }
    }

    /// The same camera for the image resampled to `width × height` (area or bilinear
    /// resampling of the whole image): with pixel centres at integers, pixel u of the
    /// original lies at (u + ½)·s − ½ in the new one; focal lengths scale by s.
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            dist: self.dist,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strong() -> Camera {
        Camera {
            dist: [-0.32, 0.11, 0.001, -0.0015, -0.02, 0.0, 0.0, 0.0],
            ..Camera::pinhole(1280, 1024, 1050.0, 1048.0, 640.3, 511.2)
        }
    }

    #[test]
    fn the_jacobian_is_the_derivative() {
        for cam in [
            strong(),
            Camera {
                dist: [0.4, -0.2, 0.002, 0.001, 0.05, 0.3, -0.1, 0.02],
                ..strong()
            },
        ] {
            for &(x, y) in &[(0.1, -0.2), (-0.35, 0.27), (0.5, 0.4)] {
                let (_, j) = cam.distort_with_jacobian(x, y);
                // Central differences: error h² ≈ 10⁻¹² times the third derivative.
                let h = 1e-6;
                let d = |dx: f64, dy: f64| cam.distort(x + dx, y + dy);
                let (a, b) = (d(h, 0.0), d(-h, 0.0));
                let (c, e) = (d(0.0, h), d(0.0, -h));
                let num = [
                    (a.0 - b.0) / (2.0 * h),
                    (c.0 - e.0) / (2.0 * h),
                    (a.1 - b.1) / (2.0 * h),
                    (c.1 - e.1) / (2.0 * h),
                ];
                for k in 0..4 {
                    assert!((j[k] - num[k]).abs() < 1e-7, "{k}: {} vs {}", j[k], num[k]);
                }
            }
        }
    }

    #[test]
    fn undistort_inverts_distort_and_names_where_it_cannot() {
        let cam = strong();
        cam.validate().expect("valid");
        for &(u, v) in &[(0.0, 0.0), (1279.0, 1023.0), (640.0, 3.0), (100.0, 900.0)] {
            let (x, y) = cam.ray(u, v);
            let (pu, pv) = cam.project(&Point3::new(x, y, 1.0)).expect("in front");
            assert!((pu - u).abs() < 1e-8 && (pv - v).abs() < 1e-8, "({u}, {v})");
        }
        // Barrel distortion this strong folds over: far outside the image there is no
        // inverse.
        let e = cam
            .undistort(3.0, 2.5)
            .expect_err("converged past the fold");
        assert!(matches!(e, CameraError::NotInvertible { .. }));
        assert!(e.to_string().contains("does not converge"), "{e}");
        assert!(cam.ray(1e5, 1e5).0.is_nan());
        // A calibration whose fold lies inside the image is refused as a whole.
        let folded = Camera {
            dist: [-0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Camera::pinhole(1280, 1024, 600.0, 600.0, 640.0, 512.0)
        };
        assert!(matches!(
            folded.validate(),
            Err(CameraError::NotInvertible { .. })
        ));
    }

    #[test]
    fn camera_info_values_are_checked_by_name() {
        let k = [500.0, 0.0, 320.0, 0.0, 501.0, 240.0, 0.0, 0.0, 1.0];
        let cam =
            Camera::from_camera_info(640, 480, &k, &[0.1, -0.05, 0.0, 0.0, 0.01], "plumb_bob")
                .expect("plumb_bob");
        assert_eq!(cam.dist, plumb_bob([0.1, -0.05, 0.0, 0.0, 0.01]));
        assert_eq!(cam.camera_info_distortion().0, "plumb_bob");
        let rational = [0.1, -0.05, 0.0, 0.0, 0.01, 0.02, 0.0, 0.0];
        let cam = Camera::from_camera_info(640, 480, &k, &rational, "rational_polynomial")
            .expect("rational");
        assert_eq!(
            cam.camera_info_distortion(),
            ("rational_polynomial", rational.to_vec())
        );
        assert!(Camera::from_camera_info(640, 480, &k, &[], "").is_ok());
        let err = |r: Result<Camera, CameraError>| r.expect_err("accepted").to_string();
        assert!(
            err(Camera::from_camera_info(
                640,
                480,
                &k,
                &[0.1; 4],
                "plumb_bob"
            ))
            .contains("\"plumb_bob\" with 4")
        );
        assert!(
            err(Camera::from_camera_info(
                640,
                480,
                &k,
                &[0.1; 4],
                "equidistant"
            ))
            .contains("equidistant")
        );
        assert!(
            err(Camera::from_camera_info(640, 480, &k, &[0.1; 5], "")).contains("not supported")
        );
        let mut skew = k;
        skew[1] = 0.5;
        assert!(err(Camera::from_camera_info(640, 480, &skew, &[], "")).contains("pinhole matrix"));
        assert!(
            err(Camera::from_camera_info(640, 480, &k[..8], &[], "")).contains("pinhole matrix")
        );
        let mut nan = [0.0; 5];
        nan[0] = f64::NAN;
        assert!(
            err(Camera::from_camera_info(640, 480, &k, &nan, "plumb_bob")).contains("not finite")
        );
        assert!(err(Camera::from_camera_info(0, 480, &k, &[], "")).contains("0x480"));
    }

    #[test]
    fn rescaling_keeps_pixel_centres_where_they_were() {
        // A 4×4 block mean: pixel (0, 0) of the small image covers pixels 0–3 of the
        // large one, centre 1.5; the principal point maps the same way.
        let cam = strong();
        let small = cam.scaled(320, 256);
        assert_eq!((small.fx, small.fy), (cam.fx / 4.0, cam.fy / 4.0));
        assert!((small.cx - ((cam.cx - 1.5) / 4.0)).abs() < 1e-12);
        // The same ray through corresponding points.
        let (u, v) = (1.5 + 4.0 * 37.0, 1.5 + 4.0 * 201.0);
        let (a, b) = (cam.ray(u, v), small.ray(37.0, 201.0));
        assert!((a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12);
        // Binning by 4 is the same camera here; on an odd width it keeps the factor exact.
        assert_eq!(cam.binned(4), small);
        let odd = Camera::pinhole(321, 257, 260.0, 260.0, 160.0, 128.0).binned(2);
        assert_eq!(
            (odd.width, odd.height, odd.fx, odd.cx),
            (160, 128, 130.0, 79.75)
        );
    }
}
