//! `viz` node: subscribes to the contract topics and logs them to rerun (see the crate
//! docs for the entity tree). Parameters: `save` (FILE.rrd), `connect` (a viewer's
//! address, `rerun+http://127.0.0.1:9876/proxy`; `default` for that one), `spawn` (start a
//! viewer), any combination; `image_every` (log every n-th image and depth), `blueprint`.
//!
//! Live it shows the graph as it runs; offline (`viz --input OUT.mcap -p save:=X.rrd`) it
//! turns a recording into an `.rrd`. A message it cannot show is counted and logged by
//! name; the node keeps going.

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;

use anyhow::{Context as _, bail};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use metriscope_node_kit::{Node, Qos};
use viz::{Sinks, Viz, VizOptions, default_viewer_address};

type Shared = Rc<RefCell<Option<Viz>>>;

/// Subscribes `topic`, handing each message to `f` on the shared logger.
fn show<T, F>(node: &mut Node, viz: &Shared, topic: &str, qos: Qos, f: F) -> anyhow::Result<()>
where
    T: metriscope_msgs::RosMessage + ros2_client::Message + 'static,
    F: Fn(&mut Viz, &T) -> Result<(), viz::VizError> + 'static,
{
    let v = viz.clone();
    let name = topic.to_owned();
    node.subscribe::<T, _>(topic, qos, move |msg| {
        let mut guard = v.borrow_mut();
        match guard.as_mut() {
            Some(viz) => f(viz, &msg).with_context(|| name.clone()),
            None => Ok(()),
        }
    })
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let save: String = node.param("save", String::new())?;
    let connect: String = node.param("connect", String::new())?;
    let spawn: bool = node.param("spawn", false)?;
    let image_every: usize = node.param("image_every", 1usize)?;
    let blueprint: bool = node.param("blueprint", true)?;
    if image_every == 0 {
        bail!("image_every must be at least 1");
    }
    let sinks = Sinks {
        save: (!save.is_empty()).then(|| PathBuf::from(&save)),
        connect: match connect.as_str() {
            "" => None,
            "default" => Some(default_viewer_address()),
            a => Some(a.to_owned()),
        },
        spawn,
    };
    let rec = sinks.open("metriscope")?;
    let viz = Viz::new(
        rec,
        VizOptions {
            image_every: image_every as u64,
            blueprint,
            ..VizOptions::default()
        },
    )?;
    log::info!(
        "{}: logging to rerun:{}{}{}",
        node.name(),
        sinks
            .save
            .as_ref()
            .map(|p| format!(" file {}", p.display()))
            .unwrap_or_default(),
        sinks
            .connect
            .as_ref()
            .map(|a| format!(" viewer {a}"))
            .unwrap_or_default(),
        if spawn { " (spawned viewer)" } else { "" }
    );
    let shared: Shared = Rc::new(RefCell::new(Some(viz)));

    // The publishers' QoS: best effort for sensor data, reliable for the rest (a reliable
    // reader would not match a best-effort writer).
    show::<CameraInfo, _>(
        node,
        &shared,
        "/camera/camera_info",
        Qos::SENSOR_DATA,
        Viz::camera_info,
    )?;
    show::<Image, _>(
        node,
        &shared,
        "/camera/image_raw",
        Qos::SENSOR_DATA,
        Viz::image,
    )?;
    show::<Image, _>(
        node,
        &shared,
        "/metric_depth",
        Qos::SENSOR_DATA,
        Viz::metric_depth,
    )?;
    show::<Image, _>(
        node,
        &shared,
        "/depth/relative",
        Qos::SENSOR_DATA,
        Viz::relative_depth,
    )?;
    show::<PoseStamped, _>(
        node,
        &shared,
        "/kinematics/camera_pose",
        Qos::RELIABLE.with_depth(50),
        Viz::kinematic_pose,
    )?;
    show::<PoseStamped, _>(
        node,
        &shared,
        "/tracker/pose",
        Qos::RELIABLE,
        Viz::tracker_pose,
    )?;
    show::<PoseStamped, _>(
        node,
        &shared,
        "/fusion/pose",
        Qos::RELIABLE,
        Viz::fusion_pose,
    )?;
    show::<PointCloud2, _>(
        node,
        &shared,
        "/surfel_cloud",
        Qos::RELIABLE,
        Viz::surfel_cloud,
    )?;
    show::<ScaleEstimate, _>(node, &shared, "/scale", Qos::RELIABLE, Viz::scale)?;

    let name = node.name().to_owned();
    node.on_finish(move || {
        let Some(viz) = shared.borrow_mut().take() else {
            return Ok(());
        };
        let c = viz.finish()?;
        log::info!(
            "{name}: received {} images, {} metric and {} relative depths (1 in {image_every} logged), {} kinematic / {} tracker / {} fusion poses, {} clouds, {} scales",
            c.images,
            c.metric_depths,
            c.relative_depths,
            c.kinematic_poses,
            c.tracker_poses,
            c.fusion_poses,
            c.clouds,
            c.scales
        );
        Ok(())
    });
    Ok(())
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("viz", setup)
}
