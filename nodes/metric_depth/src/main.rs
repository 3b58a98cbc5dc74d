//! `metric_depth` node: `/metric_depth` (32FC1 metres, REP 118: the image's header and
//! size, NaN where invalid), the product's main output.
//!
//! - `mode: student` (default): the metric student (`weights`, a file from `metriscope
//!   train metric`) on each `/camera/image_raw`: one image, no warm-up.
//! - `mode: teacher`: `/depth/relative` × the latest valid `/scale` whose stamp is not
//!   newer than the depth's (and at most `max_scale_age` s older). Until a valid scale
//!   arrives there is no output, and one log line says why.
//!
//! Live, the input subscription keeps only the newest frame (KeepLast 1), so a node that
//! falls behind drops frames instead of queueing them. A frame older than the last one
//! answered is rejected by name (a looped bag, a late duplicate).

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use metric_depth::teacher::{NoScale, ScaleHistory, to_metric};
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_msgs::image_convert::{depth_f32, float_image, rgb8};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::Image;
use metriscope_node_kit::{Node, Qos};

/// The shipped student weights, relative to the workspace root.
const DEFAULT_WEIGHTS: &str = "weights/metric_depth_sim.safetensors";
/// Valid scales kept for the stamp lookup in teacher mode.
const SCALES_KEPT: usize = 512;

fn workspace_root() -> PathBuf {
    std::env::var_os("METRISCOPE_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."))
}

/// Rejects a frame older than the last one answered.
struct StampGuard(i64);

impl StampGuard {
    fn check(&self, stamp: i64) -> anyhow::Result<()> {
        if stamp < self.0 {
            bail!(
                "frame stamped {stamp} ns is older than the last one ({} ns); skipped",
                self.0
            );
        }
        Ok(())
    }
}

fn student(node: &mut Node, weights: PathBuf) -> anyhow::Result<()> {
    let weights = if weights.is_relative() && !weights.exists() {
        workspace_root().join(weights)
    } else {
        weights
    };
    let net = DepthEstimator::load(&weights, None)
        .with_context(|| format!("parameter weights = {}", weights.display()))?;
    if !net.metric {
        bail!(
            "parameter weights = {}: these are relative-depth weights (mono_depth's), not a \
             metric student's (`metriscope train metric`); use mode: teacher with them",
            weights.display()
        );
    }
    let (lo, hi) = net.depth_range();
    log::info!(
        "{}: student, network input {}x{}, depth range {:.1}–{:.1} mm, weights {}",
        node.name(),
        net.width,
        net.height,
        lo * 1e3,
        hi * 1e3,
        weights.display()
    );
    let out = node.publisher::<Image>("/metric_depth", Qos::SENSOR_DATA)?;
    let mut last = StampGuard(i64::MIN);
    node.subscribe::<Image, _>(
        "/camera/image_raw",
        Qos::SENSOR_DATA.with_depth(1),
        move |img| {
            let stamp = img.header.stamp.to_nanos();
            last.check(stamp)?;
            let rgb = rgb8(&img).context("/camera/image_raw")?;
            let depth = net.predict(&rgb, img.width as usize, img.height as usize)?;
            last.0 = stamp;
            out.publish(float_image(img.header, img.width, img.height, &depth))
        },
    )
}

struct Teacher {
    scales: ScaleHistory,
    /// Why the last frame had no scale (logged once per change of reason, not per frame:
    /// a too-old scale's age changes every frame).
    waiting: Option<std::mem::Discriminant<NoScale>>,
    last: StampGuard,
}

fn teacher(node: &mut Node, max_age: f64) -> anyhow::Result<()> {
    if !(max_age.is_finite() && max_age > 0.0) {
        bail!("max_scale_age must be a positive number of seconds, not {max_age}");
    }
    log::info!(
        "{}: teacher, /depth/relative × the latest valid /scale (at most {max_age} s old)",
        node.name()
    );
    let state = Rc::new(RefCell::new(Teacher {
        scales: ScaleHistory::new(SCALES_KEPT, max_age),
        waiting: None,
        last: StampGuard(i64::MIN),
    }));
    let out = node.publisher::<Image>("/metric_depth", Qos::SENSOR_DATA)?;
    let s = state.clone();
    node.subscribe::<ScaleEstimate, _>("/scale", Qos::RELIABLE.with_depth(50), move |e| {
        s.borrow_mut()
            .scales
            .push(e.header.stamp.to_nanos(), e.scale, e.valid);
        Ok(())
    })?;
    node.subscribe::<Image, _>(
        "/depth/relative",
        Qos::SENSOR_DATA.with_depth(1),
        move |d| {
            let mut st = state.borrow_mut();
            let stamp = d.header.stamp.to_nanos();
            st.last.check(stamp)?;
            let relative: Vec<f32> = depth_f32(&d).context("/depth/relative")?;
            let scale = match st.scales.scale_for(stamp) {
                Ok(s) => s,
                Err(why) => {
                    let kind = std::mem::discriminant(&why);
                    if st.waiting != Some(kind) {
                        log::info!("no /metric_depth until a usable scale arrives: {why}");
                        st.waiting = Some(kind);
                    }
                    return Ok(());
                }
            };
            if st.waiting.take().is_some() {
                log::info!("valid scale {scale:.5} m per unit: /metric_depth starts");
            }
            st.last.0 = stamp;
            let metric = to_metric(&relative, scale);
            out.publish(float_image(d.header, d.width, d.height, &metric))
        },
    )
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let mode: String = node.param("mode", "student".to_owned())?;
    // Both modes' parameters are read in either, so that one params file serves both
    // without an unused-parameter warning.
    let weights: PathBuf = node.param("weights", PathBuf::from(DEFAULT_WEIGHTS))?;
    let max_age: f64 = node.param("max_scale_age", 5.0)?;
    match mode.as_str() {
        "student" => student(node, weights),
        "teacher" => teacher(node, max_age),
        other => bail!("mode must be student or teacher, not {other:?}"),
    }
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("metric_depth", setup)
}
