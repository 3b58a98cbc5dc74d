//! `mode: teacher`: metric depth = the latest valid kinematic scale (whose stamp is not
//! newer than the image's) × the network's relative depth.

use std::collections::BTreeMap;

/// Why a frame gets no metric depth in teacher mode.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NoScale {
    #[error("no valid /scale yet (ddso_scale is warming up or the scope has not moved enough)")]
    NoneYet,
    #[error(
        "the latest valid /scale not newer than the image is {age_s:.2} s older than it \
         (more than max_scale_age)"
    )]
    TooOld { age_s: f64 },
}

/// The valid scales received, by stamp (the newest `capacity` kept).
#[derive(Debug, Clone)]
pub struct ScaleHistory {
    scales: BTreeMap<i64, f64>,
    capacity: usize,
    max_age_ns: i64,
}

impl ScaleHistory {
    /// `max_age_s`: a scale older than this (relative to the image) is not used.
    pub fn new(capacity: usize, max_age_s: f64) -> Self {
        Self {
            scales: BTreeMap::new(),
            capacity: capacity.max(1),
            max_age_ns: (max_age_s.max(0.0) * 1e9).min(i64::MAX as f64) as i64,
        }
    }

    /// Keeps a scale if it is valid (flag set, finite, positive); returns whether it did.
    pub fn push(&mut self, stamp_ns: i64, scale: f64, valid: bool) -> bool {
        if !(valid && scale.is_finite() && scale > 0.0) {
            return false;
        }
        self.scales.insert(stamp_ns, scale);
        while self.scales.len() > self.capacity {
            self.scales.pop_first();
        }
        true
    }

    pub fn len(&self) -> usize {
        self.scales.len()
    }

    pub fn is_empty(&self) -> bool {
        self.scales.is_empty()
    }

    /// The scale for an image stamped `stamp_ns`: the latest valid one not newer than it.
    pub fn scale_for(&self, stamp_ns: i64) -> Result<f64, NoScale> {
        let (&t, &s) = self
            .scales
            .range(..=stamp_ns)
            .next_back()
            .ok_or(NoScale::NoneYet)?;
        let age = stamp_ns - t;
        if age > self.max_age_ns {
            return Err(NoScale::TooOld {
                age_s: age as f64 / 1e9,
            });
        }
        Ok(s)
    }
}

/// `scale × relative`, NaN where the relative depth is not finite and positive (REP 118:
/// NaN = invalid).
pub fn to_metric(relative: &[f32], scale: f64) -> Vec<f32> {
    relative
        .iter()
        .map(|&r| {
            if r.is_finite() && r > 0.0 {
                (f64::from(r) * scale) as f32
            } else {
                f32::NAN
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latest_valid_scale_not_newer_than_the_image() {
        let mut h = ScaleHistory::new(3, 1.0);
        assert_eq!(h.scale_for(10), Err(NoScale::NoneYet));
        assert!(h.push(100, 0.5, true));
        assert!(!h.push(150, 0.7, false), "an invalid scale is not kept");
        assert!(!h.push(160, f64::NAN, true));
        assert!(!h.push(170, -1.0, true));
        assert!(h.push(200, 0.6, true));
        assert_eq!(h.scale_for(99), Err(NoScale::NoneYet));
        assert_eq!(h.scale_for(100), Ok(0.5));
        assert_eq!(h.scale_for(199), Ok(0.5));
        assert_eq!(h.scale_for(250), Ok(0.6));
        // Out of order arrival.
        assert!(h.push(120, 0.55, true));
        assert_eq!(h.scale_for(130), Ok(0.55));
        // Bounded: the oldest goes.
        assert!(h.push(300, 0.65, true));
        assert_eq!(h.len(), 3);
        assert_eq!(h.scale_for(110), Err(NoScale::NoneYet));
        // Too old.
        let far = 300 + 2_000_000_000;
        assert!(
            matches!(h.scale_for(far), Err(NoScale::TooOld { age_s }) if (age_s - 2.0).abs() < 1e-9)
        );
    }

    #[test]
    fn invalid_relative_pixels_stay_invalid() {
        let m = to_metric(&[2.0, f32::NAN, 0.0, -1.0, f32::INFINITY, 0.5], 0.04);
        assert_eq!(m[0], 0.08);
        assert!(m[1..5].iter().all(|v| v.is_nan()));
        assert_eq!(m[5], 0.02);
    }
}
