//! `kinematics` node: `/joint_states` → `/tf` (moving joints), `/tf_static` (fixed joints,
//! latched, once) and `/kinematics/camera_pose`, with robot_state_publisher semantics.
//! Run live, or offline with `--input BAG --output BAG`.

use std::cell::RefCell;
use std::rc::Rc;

use anyhow::Context as _;
use kinematics::{Config, JointTransform, Kinematics, LimitPolicy, RobotModel};
use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::geometry_msgs::{PoseStamped, TransformStamped};
use metriscope_msgs::pose_convert;
use metriscope_msgs::sensor_msgs::JointState;
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::tf2_msgs::TFMessage;
use metriscope_node_kit::{Node, Qos};

fn transform_msg(stamp: Time, t: &JointTransform) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp,
            frame_id: t.parent.clone(),
        },
        child_frame_id: t.child.clone(),
        transform: pose_convert::transform(&t.transform),
    }
}

fn setup(node: &mut Node) -> anyhow::Result<()> {
    let description: Option<String> = node.param_opt("robot_description")?;
    let model = match description {
        Some(text) => RobotModel::from_urdf_str(&text).context("parameter robot_description")?,
        None => {
            let path = node.param("urdf_path", kinematics::default_urdf_path())?;
            let path = if path.is_relative() {
                kinematics::workspace_root().join(path)
            } else {
                path
            };
            RobotModel::from_urdf_file(&path)
                .with_context(|| format!("urdf_path {}", path.display()))?
        }
    };
    let policy: String = node.param("limit_policy", "clamp".to_owned())?;
    let cfg = Config {
        base_frame: node.param("base_frame", "base_link".to_owned())?,
        camera_frame: node.param("camera_frame", "camera_optical_frame".to_owned())?,
        limit_policy: policy.parse::<LimitPolicy>().map_err(anyhow::Error::msg)?,
        limit_tolerance: node.param("limit_tolerance", Config::default().limit_tolerance)?,
    };
    let core = Kinematics::new(model, cfg).context("kinematics configuration")?;

    let tf = node.publisher::<TFMessage>("/tf", Qos::TF)?;
    let tf_static = node.publisher::<TFMessage>("/tf_static", Qos::LATCHED)?;
    let camera_pose = node.publisher::<PoseStamped>("/kinematics/camera_pose", Qos::RELIABLE)?;

    // /tf_static: all fixed joints in one latched message, as robot_state_publisher does.
    let fixed = core.fixed_transforms();
    if !fixed.is_empty() {
        tf_static.publish(TFMessage {
            transforms: fixed
                .iter()
                .map(|t| transform_msg(Time::default(), t))
                .collect(),
        })?;
    }

    let core = Rc::new(RefCell::new(core));
    node.subscribe::<JointState, _>(
        "/joint_states",
        Qos::SENSOR_DATA.with_depth(50),
        move |js| {
            let stamp = js.header.stamp;
            let mut core = core.borrow_mut();
            let update = core.update(stamp.to_nanos(), &js.name, &js.position)?;
            for (name, given, used) in &update.clamped {
                log::warn!("joint `{name}` at {given} is outside its limits; clamped to {used}");
            }
            if !update.moving.is_empty() {
                tf.publish(TFMessage {
                    transforms: update
                        .moving
                        .iter()
                        .map(|t| transform_msg(stamp, t))
                        .collect(),
                })?;
            }
            camera_pose.publish(pose_convert::pose_stamped(
                Header {
                    stamp,
                    frame_id: core.config().base_frame.clone(),
                },
                &update.camera_pose,
            ))
        },
    )
}

fn main() -> std::process::ExitCode {
    metriscope_node_kit::run_main("kinematics", setup)
}
