//! Depth metrics (AF-SfMLearner `evaluate_depth.py` conventions, in mm).

use serde::Serialize;

/// GT depths outside (MIN, MAX] mm are not evaluated.
pub const MIN_DEPTH_MM: f64 = 1e-3;
pub const MAX_DEPTH_MM: f64 = 150.0;

/// A depth map in millimetres (NaN or ≤ 0 = invalid), row major.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub mm: Vec<f64>,
}

impl DepthMap {
    /// Bilinear resize (OpenCV `INTER_LINEAR` pixel-centre alignment); a sample touching
    /// an invalid pixel is invalid.
    pub fn resized(&self, width: usize, height: usize) -> DepthMap {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let sx = self.width as f64 / width as f64;
        let sy = self.height as f64 / height as f64;
        let mut mm = vec![f64::NAN; width * height];
        for v in 0..height {
            let fy = ((v as f64 + 0.5) * sy - 0.5).clamp(0.0, (self.height - 1) as f64);
            let y0 = fy.floor() as usize;
            let y1 = (y0 + 1).min(self.height - 1);
            let b = fy - y0 as f64;
            for u in 0..width {
                let fx = ((u as f64 + 0.5) * sx - 0.5).clamp(0.0, (self.width - 1) as f64);
                let x0 = fx.floor() as usize;
                let x1 = (x0 + 1).min(self.width - 1);
                let a = fx - x0 as f64;
                let at = |x: usize, y: usize| self.mm[y * self.width + x];
                let (p00, p10, p01, p11) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
                mm[v * width + u] =
                    (p00 * (1.0 - a) + p10 * a) * (1.0 - b) + (p01 * (1.0 - a) + p11 * a) * b;
            }
        }
        DepthMap { width, height, mm }
    }
}

/// Errors of one frame (or their mean over frames).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct DepthErrors {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
}

/// One evaluated frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrameResult {
    pub stamp_ns: i64,
    pub errors: DepthErrors,
    /// Pixels evaluated.
    pub pixels: usize,
    /// The median-scaling ratio applied (1 without median scaling).
    pub ratio: f64,
}

/// Why a frame cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("no ground-truth pixel in (1e-3, 150] mm with a valid prediction")]
    NoValidPixels,
}

/// Evaluates one prediction (already at the GT size) against GT.
pub fn evaluate_frame(
    pred: &DepthMap,
    gt: &DepthMap,
    median_scaling: bool,
    stamp_ns: i64,
) -> Result<FrameResult, DepthError> {
    let mut p = Vec::new();
    let mut g = Vec::new();
    for (&pv, &gv) in pred.mm.iter().zip(&gt.mm) {
        if gv.is_finite() && gv > MIN_DEPTH_MM && gv <= MAX_DEPTH_MM && pv.is_finite() && pv > 0.0 {
            p.push(pv);
            g.push(gv);
        }
    }
    if g.is_empty() {
        return Err(DepthError::NoValidPixels);
    }
    let ratio = if median_scaling {
        let mg = crate::median(&mut g.clone()).unwrap_or(1.0);
        let mp = crate::median(&mut p.clone()).unwrap_or(1.0);
        mg / mp
    } else {
        1.0
    };
    let n = g.len() as f64;
    let mut e = DepthErrors::default();
    let (mut sq, mut sq_log) = (0.0, 0.0);
    for (&pv, &gv) in p.iter().zip(&g) {
        let pv = (pv * ratio).clamp(MIN_DEPTH_MM, MAX_DEPTH_MM);
        let d = gv - pv;
        e.abs_rel += d.abs() / gv;
        e.sq_rel += d * d / gv;
        sq += d * d;
        sq_log += (gv.ln() - pv.ln()).powi(2);
        let thresh = (gv / pv).max(pv / gv);
        e.a1 += f64::from(u8::from(thresh < 1.25));
        e.a2 += f64::from(u8::from(thresh < 1.25f64.powi(2)));
        e.a3 += f64::from(u8::from(thresh < 1.25f64.powi(3)));
    }
    e.abs_rel /= n;
    e.sq_rel /= n;
    e.rmse = (sq / n).sqrt();
    e.rmse_log = (sq_log / n).sqrt();
    e.a1 /= n;
    e.a2 /= n;
    e.a3 /= n;
    Ok(FrameResult {
        stamp_ns,
        errors: e,
        pixels: g.len(),
        ratio,
    })
}

/// The mean of per-frame errors (frames weigh equally, as in AF-SfMLearner).
pub fn mean(frames: &[FrameResult]) -> DepthErrors {
    let n = frames.len().max(1) as f64;
    let mut m = DepthErrors::default();
    for f in frames {
        let e = &f.errors;
        m.abs_rel += e.abs_rel / n;
        m.sq_rel += e.sq_rel / n;
        m.rmse += e.rmse / n;
        m.rmse_log += e.rmse_log / n;
        m.a1 += e.a1 / n;
        m.a2 += e.a2 / n;
        m.a3 += e.a3 / n;
    }
    m
}
