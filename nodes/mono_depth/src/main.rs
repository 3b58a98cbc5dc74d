//! `mono_depth` node: `/camera/image_raw` → `/depth/relative` (32FC1, unitless relative
//! depth at the image's size, same stamp and frame), with the DepthNet weights of the
//! `weights` parameter. Live, the subscription keeps only the newest frame (KeepLast 1):
//! when inference falls behind, older frames are dropped by DDS, never queued. Offline
//! (`--input BAG --output BAG`) every frame is processed, in order.

use std::path::PathBuf;

use anyhow::Context as _;
use metriscope_depthnet::inference::DepthEstimator;
use metriscope_msgs::image_convert::{float_image, rgb8};
use metriscope_msgs::sensor_msgs::Image;
use metriscope_node_kit::{Node, Qos};

/// The shipped weights, relative to the workspace root.
const DEFAULT_WEIGHTS: &str = "weights/mono_depth_sim.safetensors";

fn workspace_root() -> PathBuf {
    std::env::var_os("METRISCOPE_ROOT")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.."))
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let weights: PathBuf = node.param("weights", PathBuf::from(DEFAULT_WEIGHTS))?;
    let weights = if weights.is_relative() && !weights.exists() {
        workspace_root().join(weights)
    } else {
        weights
    };
    // Both or neither: the network input size (default: the size stored with the weights).
    let w: Option<i64> = node.param_opt("input_width")?;
    let h: Option<i64> = node.param_opt("input_height")?;
    let size = match (w, h) {
        (Some(w), Some(h)) if w > 0 && h > 0 => Some((w as usize, h as usize)),
        (None, None) => None,
        _ => anyhow::bail!("input_width and input_height must both be given and positive"),
    };
    let net = DepthEstimator::load(&weights, size)
        .with_context(|| format!("parameter weights = {}", weights.display()))?;
    log::info!(
        "{}: network input {}x{}, weights {}",
        node.name(),
        net.width,
        net.height,
        weights.display()
    );
    let out = node.publisher::<Image>("/depth/relative", Qos::SENSOR_DATA)?;
    let mut last_stamp = i64::MIN;
    node.subscribe::<Image, _>(
        "/camera/image_raw",
        Qos::SENSOR_DATA.with_depth(1),
        move |img| {
            let stamp = img.header.stamp.to_nanos();
            // A frame older than one already answered is stale (e.g. a replayed bag looped).
            if stamp < last_stamp {
                anyhow::bail!(
                    "frame stamped {stamp} ns is older than the last one ({last_stamp} ns); skipped"
                );
            }
            let rgb = rgb8(&img).context("/camera/image_raw")?;
            let depth = net.predict(&rgb, img.width as usize, img.height as usize)?;
            last_stamp = stamp;
            out.publish(float_image(img.header, img.width, img.height, &depth))
        },
    )
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("mono_depth", setup)
}
