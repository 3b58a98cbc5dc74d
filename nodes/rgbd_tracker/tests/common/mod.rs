//! Shared by this crate's tests (and benches): the simulator's camera as the tracker's.

use rgbd_tracker::Camera;

pub fn tracker_camera(c: &metriscope_sim::Camera) -> Camera {
    Camera {
        width: c.width as usize,
        height: c.height as usize,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        dist: c.dist,
    }
}
