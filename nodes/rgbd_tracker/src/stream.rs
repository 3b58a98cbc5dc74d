//! The node's logic without the middleware: images and depths matched by stamp, an
//! odometry that restarts after repeated failures, and the second track with all pixels.

use std::collections::BTreeMap;

use nalgebra::Isometry3;

use crate::{Camera, Frame, HighlightMask, KeyframePolicy, Odometry, TrackError, Tracker};

/// Images and depths waiting for their partner, matched by stamp. Each queue holds at
/// most `capacity` items (the oldest goes first), so a stream without its partner never
/// grows without bound.
#[derive(Debug)]
pub struct StampMatcher<A, B> {
    images: BTreeMap<i64, A>,
    depths: BTreeMap<i64, B>,
    capacity: usize,
    last: Option<i64>,
}

/// A matched pair that is not newer than the last one taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("frame stamped {stamp} ns is not after the last tracked one ({last} ns)")]
pub struct StaleFrame {
    pub stamp: i64,
    pub last: i64,
}

impl<A, B> StampMatcher<A, B> {
    pub fn new(capacity: usize) -> Self {
        Self {
            images: BTreeMap::new(),
            depths: BTreeMap::new(),
            capacity: capacity.max(1),
            last: None,
        }
    }

    pub fn push_image(&mut self, stamp: i64, image: A) {
        Self::insert(&mut self.images, stamp, image, self.capacity);
    }

    pub fn push_depth(&mut self, stamp: i64, depth: B) {
        Self::insert(&mut self.depths, stamp, depth, self.capacity);
    }

    fn insert<T>(q: &mut BTreeMap<i64, T>, stamp: i64, item: T, capacity: usize) {
        q.insert(stamp, item);
        while q.len() > capacity {
            q.pop_first();
        }
    }

    /// Images and depths waiting.
    pub fn waiting(&self) -> (usize, usize) {
        (self.images.len(), self.depths.len())
    }

    /// The newest stamp present in both queues, with everything older dropped (it can no
    /// longer be used: frames are tracked in order). None when nothing matches yet.
    pub fn take(&mut self) -> Option<Result<(i64, A, B), StaleFrame>> {
        let stamp = *self
            .images
            .keys()
            .rev()
            .find(|s| self.depths.contains_key(s))?;
        let image = self.images.remove(&stamp)?;
        let depth = self.depths.remove(&stamp)?;
        self.images.retain(|&s, _| s > stamp);
        self.depths.retain(|&s, _| s > stamp);
        if let Some(last) = self.last
            && stamp <= last
        {
            return Some(Err(StaleFrame { stamp, last }));
        }
        self.last = Some(stamp);
        Some(Ok((stamp, image, depth)))
    }
}

/// A frame that did not track.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{error}{}", if *.restarted { format!("; {} failures in a row: odometry restarted", .failures) } else { String::new() })]
pub struct Failure {
    pub error: TrackError,
    /// Tracking failures in a row, this one included (bad input is not counted).
    pub failures: usize,
    /// This failure reached `max_failures`: the next frame starts a new keyframe at the
    /// last good pose.
    pub restarted: bool,
}

/// An odometry that skips a frame that fails (the next is tracked against the same
/// keyframe) and, after `max_failures` failures in a row, restarts at the next frame
/// from the last good pose: downstream sees one implausible step, never garbage.
#[derive(Debug, Clone)]
pub struct RestartingOdometry {
    pub odometry: Odometry,
    max_failures: usize,
    /// The last good pose.
    pose: Isometry3<f64>,
    failures: usize,
}

impl RestartingOdometry {
    pub fn new(odometry: Odometry, max_failures: usize) -> Self {
        Self {
            odometry,
            max_failures: max_failures.max(1),
            pose: Isometry3::identity(),
            failures: 0,
        }
    }

    /// The last good pose.
    pub fn pose(&self) -> Isometry3<f64> {
        self.pose
    }

    /// A frame refused before tracking (bad input): reported like a failure, but it does
    /// not count towards a restart.
    pub fn refuse(&self, error: TrackError) -> Failure {
        Failure {
            error,
            failures: self.failures,
            restarted: false,
        }
    }

    /// Tracks `frame`: its camera pose, or why not.
    pub fn push(&mut self, frame: Frame) -> Result<Isometry3<f64>, Failure> {
        match self.odometry.push(frame) {
            Ok((pose, _)) => {
                self.pose = pose;
                self.failures = 0;
                Ok(pose)
            }
            Err(error) => {
                self.failures += 1;
                let failures = self.failures;
                let restarted = failures >= self.max_failures;
                if restarted {
                    self.odometry.reset(self.pose);
                    self.failures = 0;
                }
                Err(Failure {
                    error,
                    failures,
                    restarted,
                })
            }
        }
    }
}

/// What one frame gave.
#[derive(Debug, Clone, PartialEq)]
pub struct FramePoses {
    /// Without the highlights when they are masked (`/tracker/pose`).
    pub main: Result<Isometry3<f64>, Failure>,
    /// With all pixels (`/tracker/pose_with_highlights`), when masking.
    pub with_highlights: Option<Result<Isometry3<f64>, Failure>>,
}

/// The node's tracking: one odometry without the specular highlights and, when they are
/// masked, a second one with all pixels (its rotation finds the time offset in
/// `ddso_scale`; without the highlights a low-texture view's rotation is too weak).
#[derive(Debug, Clone)]
pub struct DualTracker {
    main: RestartingOdometry,
    with_highlights: Option<RestartingOdometry>,
    highlights: HighlightMask,
    /// Run the two trackings on two threads.
    parallel: bool,
}

impl DualTracker {
    pub fn new(
        tracker: Tracker,
        policy: KeyframePolicy,
        highlights: HighlightMask,
        max_failures: usize,
    ) -> Self {
        let odometry = || {
            RestartingOdometry::new(Odometry::new(tracker.clone(), policy.clone()), max_failures)
        };
        Self {
            main: odometry(),
            with_highlights: highlights.is_on().then(odometry),
            highlights,
            parallel: false,
        }
    }

    /// Run the tracking with the highlights on a second thread, beside the main one.
    pub fn parallel(mut self, on: bool) -> Self {
        self.parallel = on;
        self
    }

    /// Tracks one image (rgb8) and its depth on both tracks. Bad input (sizes, a depth
    /// with too few valid values, which masking can cause) is that track's error and does
    /// not count towards a restart; the other track still runs.
    pub fn track(&mut self, cam: &Camera, rgb: &[u8], depth: &[f32]) -> FramePoses {
        let levels = self.main.odometry.tracker.cfg.levels;
        let (main, highlights) = (&mut self.main, self.highlights);
        let mut track_main = move || {
            let mut masked = depth.to_vec();
            (if highlights.is_on() {
                highlights
                    .mask_depth(cam.width as usize, cam.height as usize, rgb, &mut masked)
                    .map(|_| ())
            } else {
                Ok(())
            })
            .and_then(|()| Frame::new(cam, rgb, &masked, levels))
            .map_err(|e| main.refuse(e))
            .and_then(|frame| main.push(frame))
        };
        let Some(t) = self.with_highlights.as_mut() else {
            return FramePoses {
                main: track_main(),
                with_highlights: None,
            };
        };
        let mut track_all = move || {
            let frame = Frame::new(cam, rgb, depth, levels).map_err(|e| t.refuse(e))?;
            t.push(frame)
        };
        // The two odometries share nothing, so they run side by side when the machine has
        // a core to spare (each result is the same as one after the other).
        let (main, with_highlights) = if self.parallel {
            std::thread::scope(|s| {
                let all = s.spawn(track_all);
                let main = track_main();
                let all = all.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
                (main, all)
            })
        } else {
            (track_main(), track_all())
        };
        FramePoses {
            main,
            with_highlights: Some(with_highlights),
        }
    }
}
