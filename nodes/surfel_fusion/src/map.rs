//! The surfel map: what ElasticFusion keeps per surfel (position, normal, colour, radius,
//! confidence, init and last-update time), in the map frame, with a bounded capacity.

use nalgebra::{Point3, Vector3};

/// One surface element (map frame, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surfel {
    pub position: Point3<f32>,
    /// Unit normal, facing the cameras that saw it.
    pub normal: Vector3<f32>,
    pub color: [u8; 3],
    /// Disc radius (m): √2·z/f at the observation, corrected for the viewing angle.
    pub radius: f32,
    /// Sum of the observations' weights (radial and motion weighting).
    pub confidence: f32,
    /// Frame index of the first and of the latest observation.
    pub init_time: u32,
    pub last_update: u32,
}

/// What to give up when the map is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CapacityPolicy {
    /// Free room by dropping unstable surfels (least recently seen first), then inactive
    /// ones (least recently seen first); new surfels that still do not fit are dropped.
    EvictStale,
    /// Keep the map as it is; new surfels that do not fit are dropped.
    RefuseNew,
}

/// The surfels, with a hard bound on their number.
#[derive(Debug, Clone)]
pub struct SurfelMap {
    surfels: Vec<Surfel>,
    capacity: usize,
    policy: CapacityPolicy,
}

impl SurfelMap {
    pub fn new(capacity: usize, policy: CapacityPolicy) -> Self {
        Self {
            surfels: Vec::with_capacity(capacity.min(1 << 20)),
            capacity,
            policy,
        }
    }

    pub fn surfels(&self) -> &[Surfel] {
        &self.surfels
    }

    pub(crate) fn surfels_mut(&mut self) -> &mut [Surfel] {
        &mut self.surfels
    }

    pub fn len(&self) -> usize {
        self.surfels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.surfels.is_empty()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Scales the map about `centre` by `lambda` (positions and radii; normals keep).
    pub(crate) fn scale_about(&mut self, centre: Point3<f32>, lambda: f32) {
        for s in &mut self.surfels {
            s.position = centre + (s.position - centre) * lambda;
            s.radius *= lambda;
        }
    }

    /// Keeps the surfels for which `keep` is true; returns how many were removed.
    pub(crate) fn retain(&mut self, keep: &[bool]) -> usize {
        let before = self.surfels.len();
        let mut i = 0;
        self.surfels.retain(|_| {
            let k = keep[i];
            i += 1;
            k
        });
        before - self.surfels.len()
    }

    /// Makes room for `wanted` new surfels at frame `now` under the policy. Returns how
    /// many surfels were evicted; afterwards `room()` may still be below `wanted`.
    pub(crate) fn make_room(
        &mut self,
        wanted: usize,
        now: u32,
        confidence_threshold: f32,
        time_window: u32,
    ) -> usize {
        if self.surfels.len() + wanted <= self.capacity || self.policy == CapacityPolicy::RefuseNew
        {
            return 0;
        }
        // Free a tenth of the capacity beyond what is needed, so that a full map does not
        // sort itself every frame.
        let target =
            (self.surfels.len() + wanted + self.capacity / 10).saturating_sub(self.capacity);
        // Eviction rank: unstable before stable-inactive, then least recently seen. Active
        // stable surfels (the ones tracking uses) are never evicted.
        let mut candidates: Vec<(u8, u32, usize)> = self
            .surfels
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let unstable = s.confidence < confidence_threshold;
                let inactive = now.saturating_sub(s.last_update) > time_window;
                match (unstable, inactive) {
                    (true, _) => Some((0, s.last_update, i)),
                    (false, true) => Some((1, s.last_update, i)),
                    (false, false) => None,
                }
            })
            .collect();
        candidates.sort_unstable();
        let mut keep = vec![true; self.surfels.len()];
        for &(_, _, i) in candidates.iter().take(target) {
            keep[i] = false;
        }
        self.retain(&keep)
    }

    /// Free slots.
    pub fn room(&self) -> usize {
        self.capacity.saturating_sub(self.surfels.len())
    }

    /// Adds a surfel if there is room; false when the map is full.
    pub(crate) fn push(&mut self, s: Surfel) -> bool {
        if self.surfels.len() >= self.capacity {
            return false;
        }
        self.surfels.push(s);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn surfel(conf: f32, last: u32) -> Surfel {
        Surfel {
            position: Point3::origin(),
            normal: Vector3::z(),
            color: [0; 3],
            radius: 1e-4,
            confidence: conf,
            init_time: 0,
            last_update: last,
        }
    }

    #[test]
    fn eviction_takes_unstable_then_inactive_and_spares_active_stable() {
        let mut m = SurfelMap::new(10, CapacityPolicy::EvictStale);
        // 4 active stable, 3 inactive stable (seen at 1, 2, 3), 3 unstable.
        for _ in 0..4 {
            assert!(m.push(surfel(20.0, 300)));
        }
        for t in 1..=3 {
            assert!(m.push(surfel(20.0, t)));
        }
        for _ in 0..3 {
            assert!(m.push(surfel(1.0, 299)));
        }
        assert!(!m.push(surfel(1.0, 300)), "a full map refuses a push");
        // 4 wanted + 1 headroom = 5: the 3 unstable, then the two oldest inactive.
        let evicted = m.make_room(4, 300, 10.0, 200);
        assert_eq!(evicted, 5);
        let lasts: Vec<u32> = m.surfels().iter().map(|s| s.last_update).collect();
        assert_eq!(lasts, vec![300, 300, 300, 300, 3]);
        // Only active stable left: nothing more can go.
        let mut full = SurfelMap::new(4, CapacityPolicy::EvictStale);
        for _ in 0..4 {
            full.push(surfel(20.0, 300));
        }
        assert_eq!(full.make_room(2, 300, 10.0, 200), 0);
        assert_eq!(full.room(), 0);
        let mut refuse = SurfelMap::new(2, CapacityPolicy::RefuseNew);
        refuse.push(surfel(1.0, 0));
        refuse.push(surfel(1.0, 0));
        assert_eq!(refuse.make_room(1, 500, 10.0, 200), 0);
        assert_eq!(refuse.len(), 2);
    }
}
