//! What `Viz` writes, read back by rerun's own reader (the Python `rerun-sdk` of the same
//! version, `tests/interop/rrd_summary.py`): entities, counts, stamps and values.

use std::path::{Path, PathBuf};
use std::process::Command;

use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::geometry_msgs::{Point, Pose, PoseStamped, Quaternion};
use metriscope_msgs::image_convert::float_image;
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::surfel_cloud::{SurfelPoint, to_cloud};
use viz::{Sinks, Viz, VizError, VizOptions, paths};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the venv with rerun-sdk",
        p.display()
    );
    p
}

/// rerun's reading of the file, with the values of `columns` (`/path|Archetype:field`).
fn summary(rrd: &Path, columns: &[&str]) -> serde_json::Value {
    let out = Command::new(python())
        .arg(root().join("tests/interop/rrd_summary.py"))
        .arg(rrd)
        .args(columns)
        .output()
        .expect("running python");
    assert!(
        out.status.success(),
        "rrd_summary.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("rrd_summary.py prints JSON")
}

const W: u32 = 8;
const H: u32 = 6;
const T0: i64 = 1_700_000_000_000_000_000;
const DT: i64 = 33_333_333;

fn header(i: i64) -> Header {
    Header {
        stamp: Time::from_nanos(T0 + i * DT),
        frame_id: "camera_optical_frame".into(),
    }
}

fn rgb_image(i: i64) -> Image {
    Image {
        header: header(i),
        height: H,
        width: W,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 3 * W,
        data: (0..3 * W * H).map(|k| (k as i64 + i) as u8).collect(),
    }
}

fn depth_image(i: i64, metres: f32) -> Image {
    let mut values = vec![metres; (W * H) as usize];
    values[0] = f32::NAN;
    float_image(header(i), W, H, &values)
}

fn pose(i: i64, x: f64) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time::from_nanos(T0 + i * DT),
            frame_id: "base_link".into(),
        },
        pose: Pose {
            position: Point {
                x,
                y: 0.01,
                z: 0.02,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        },
    }
}

fn camera_info() -> CameraInfo {
    CameraInfo {
        header: header(0),
        height: H,
        width: W,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [10.0, 0.0, 4.0, 0.0, 11.0, 3.0, 0.0, 0.0, 1.0],
        ..Default::default()
    }
}

fn as_f64(v: &serde_json::Value) -> f64 {
    v.as_f64().expect("a number")
}

#[test]
fn a_saved_recording_holds_every_stream_with_its_stamps_and_values() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rrd = dir.path().join("run.rrd");
    let rec = Sinks {
        save: Some(rrd.clone()),
        ..Sinks::default()
    }
    .open("metriscope")
    .expect("file sink");
    let mut viz = Viz::new(
        rec,
        VizOptions {
            image_every: 2,
            trajectory_every: 4,
            blueprint: true,
        },
    )
    .expect("viz");
    viz.camera_info(&camera_info()).expect("camera_info");
    // The same camera again is not logged again.
    viz.camera_info(&camera_info()).expect("camera_info");
    let frames = 10;
    for i in 0..frames {
        viz.image(&rgb_image(i)).expect("image");
        viz.metric_depth(&depth_image(i, 0.05 + 0.001 * i as f32))
            .expect("metric depth");
        viz.relative_depth(&depth_image(i, 2.0))
            .expect("relative depth");
        viz.kinematic_pose(&pose(i, 0.001 * i as f64))
            .expect("kinematic pose");
        viz.tracker_pose(&pose(i, 0.02 * i as f64))
            .expect("tracker pose");
        viz.fusion_pose(&pose(i, 0.001 * i as f64 + 0.0001))
            .expect("fusion pose");
        viz.scale(&ScaleEstimate {
            header: header(i),
            raw_ratio: if i == 3 {
                f64::NAN
            } else {
                0.05 + 0.001 * i as f64
            },
            scale: 0.05,
            window: i as u32,
            confidence: if i == 6 { f64::NAN } else { 0.1 * i as f64 },
            valid: i >= 5,
        })
        .expect("scale");
    }
    let points: Vec<SurfelPoint> = (0..5)
        .map(|k| SurfelPoint {
            position: [0.001 * k as f32, -0.002, 0.06],
            normal: [0.0, 0.0, -1.0],
            rgba: [200, 100, 50 + k as u8, 255],
            radius: 0.0004 + 0.0001 * k as f32,
            confidence: 12.0,
        })
        .collect();
    viz.surfel_cloud(&to_cloud(header(frames - 1), &points))
        .expect("cloud");
    let counts = viz.finish().expect("finish");
    assert_eq!(counts.images, frames as u64);
    assert_eq!(counts.camera_infos, 1);

    let s = summary(
        &rrd,
        &[
            "/scale/raw|Scalars:scalars",
            "/scale/filtered|Scalars:scalars",
            "/scale/confidence|Scalars:scalars",
            "/world/surfel_cloud|Points3D:positions",
            "/world/surfel_cloud|Points3D:radii",
            "/world/camera|Transform3D:translation",
            "/world/camera/image|Pinhole:image_from_camera",
            "/world/camera/image|Pinhole:resolution",
            "/world/camera/image/metric_depth|DepthImage:meter",
            "/world/trajectory/kinematics|LineStrips3D:strips",
        ],
    );
    // Shown when an assertion below fails.
    eprintln!("{s:#}");
    assert_eq!(s["recordings"], serde_json::json!(["metriscope"]));
    assert_eq!(s["blueprints"], 1, "the default layout is in the file");
    let e = &s["entities"];
    let rows = |p: &str| e[format!("/{p}")]["rows"].as_u64().unwrap_or(0);
    // Every second image and depth (image_every 2), every pose, every scale.
    assert_eq!(rows(paths::RGB), 5);
    assert_eq!(rows(paths::METRIC_DEPTH), 5);
    assert_eq!(rows(paths::RELATIVE_DEPTH), 5);
    assert_eq!(rows(paths::CAMERA), 10);
    assert_eq!(rows(paths::RELATIVE_CAMERA), 10);
    assert_eq!(rows(paths::FUSION_CAMERA), 10);
    assert_eq!(rows(paths::SURFEL_CLOUD), 1);
    assert_eq!(rows(paths::IMAGE_PLANE), 1);
    assert_eq!(rows(paths::RELATIVE_IMAGE_PLANE), 1);
    // Re-logged every 4th pose (4, 8) and once at the end.
    assert_eq!(rows(paths::KINEMATIC_TRAJECTORY), 3);
    assert!(
        e[format!("/{}", paths::WORLD)]["columns"]
            .as_array()
            .is_some_and(|c| c.iter().any(|c| c == "ViewCoordinates:xyz")),
        "world axes: {}",
        e[format!("/{}", paths::WORLD)]
    );
    // One timeline from the header stamps.
    let cam = &e[format!("/{}", paths::CAMERA)];
    assert_eq!(cam["first_stamp"].as_i64(), Some(T0));
    assert_eq!(cam["last_stamp"].as_i64(), Some(T0 + 9 * DT));
    assert!(
        cam["timelines"]
            .as_array()
            .is_some_and(|t| t.contains(&"stamp".into()))
    );

    let v = &s["values"];
    // The raw ratio where finite (not frame 3), the filtered scale only while valid.
    let raw: Vec<f64> = v["/scale/raw|Scalars:scalars"]
        .as_array()
        .expect("raw")
        .iter()
        .map(|r| as_f64(&r[0]))
        .collect();
    let expected_raw: Vec<f64> = (0..10)
        .filter(|&i| i != 3)
        .map(|i| 0.05 + 0.001 * i as f64)
        .collect();
    assert_eq!(raw, expected_raw);
    assert_eq!(
        v["/scale/filtered|Scalars:scalars"]
            .as_array()
            .map(|a| a.len()),
        Some(5)
    );
    // The confidence of every message where finite (not frame 6), valid or not.
    let confidence: Vec<f64> = v["/scale/confidence|Scalars:scalars"]
        .as_array()
        .expect("confidence")
        .iter()
        .map(|r| as_f64(&r[0]))
        .collect();
    let expected_confidence: Vec<f64> = (0..10)
        .filter(|&i| i != 6)
        .map(|i| 0.1 * i as f64)
        .collect();
    assert_eq!(confidence, expected_confidence);
    // The cloud's points and radii exactly (f32 in, f32 out).
    let pos = &v["/world/surfel_cloud|Points3D:positions"][0];
    for (k, p) in points.iter().enumerate() {
        for a in 0..3 {
            assert_eq!(
                as_f64(&pos[k][a]) as f32,
                p.position[a],
                "point {k} axis {a}"
            );
        }
        assert_eq!(
            as_f64(&v["/world/surfel_cloud|Points3D:radii"][0][k]) as f32,
            p.radius
        );
    }
    // Each row is a batch of one: the last kinematic translation and the pinhole (K
    // column-major, as rerun stores it).
    let t = &v["/world/camera|Transform3D:translation"];
    let last = &t[t.as_array().map_or(0, |a| a.len()) - 1][0];
    assert_eq!(as_f64(&last[0]) as f32, 0.009f64 as f32);
    assert_eq!(as_f64(&last[2]) as f32, 0.02f64 as f32);
    let k = &v["/world/camera/image|Pinhole:image_from_camera"][0][0];
    let k: Vec<f64> = k.as_array().expect("K").iter().map(as_f64).collect();
    assert_eq!(k, vec![10.0, 0.0, 0.0, 0.0, 11.0, 0.0, 4.0, 3.0, 1.0]);
    let res: Vec<f64> = v["/world/camera/image|Pinhole:resolution"][0][0]
        .as_array()
        .expect("resolution")
        .iter()
        .map(as_f64)
        .collect();
    assert_eq!(res, vec![W as f64, H as f64]);
    assert_eq!(
        as_f64(&v["/world/camera/image/metric_depth|DepthImage:meter"][0][0]),
        1.0,
        "metric depth is in metres"
    );
    // The final strip holds all ten kinematic positions.
    let strips = v["/world/trajectory/kinematics|LineStrips3D:strips"]
        .as_array()
        .expect("strips");
    let final_strip = &strips[strips.len() - 1][0];
    assert_eq!(final_strip.as_array().map(|a| a.len()), Some(10));
}

#[test]
fn bad_messages_and_settings_are_refused_by_name() {
    assert!(matches!(
        Sinks::default().open("metriscope"),
        Err(VizError::NoSink)
    ));
    let bad = Sinks {
        connect: Some("localhost:9876".into()),
        ..Sinks::default()
    }
    .open("metriscope");
    match bad {
        Err(e @ VizError::Address { .. }) => assert!(e.to_string().contains("localhost:9876")),
        other => panic!("expected an address error, got {other:?}"),
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = Sinks {
        save: Some(dir.path().join("bad.rrd")),
        ..Sinks::default()
    }
    .open("metriscope")
    .expect("file sink");
    let mut viz = Viz::new(rec, VizOptions::default()).expect("viz");
    let mut yuv = rgb_image(0);
    yuv.encoding = "yuv422".into();
    let e = viz.image(&yuv).expect_err("yuv422 refused");
    assert!(e.to_string().contains("yuv422"), "{e}");
    let mut short = depth_image(0, 0.05);
    short.data.truncate(10);
    let e = viz.metric_depth(&short).expect_err("short depth refused");
    assert!(e.to_string().contains("data bytes"), "{e}");
    // Poses are checked as every node checks them (pose_convert::isometry): finite, a
    // quaternion that can be normalised.
    let mut nan = pose(0, f64::NAN);
    let e = viz.kinematic_pose(&nan).expect_err("NaN position refused");
    assert!(
        matches!(e, VizError::Payload(_)) && e.to_string().contains("not finite"),
        "{e}"
    );
    nan.pose.position.x = 0.0;
    nan.pose.orientation.w = 0.0;
    let e = viz.fusion_pose(&nan).expect_err("zero quaternion refused");
    assert!(e.to_string().contains("zero quaternion"), "{e}");
    let mut ci = camera_info();
    ci.k[0] = 0.0;
    assert!(matches!(viz.camera_info(&ci), Err(VizError::CameraInfo(_))));
    let mut ci = camera_info();
    ci.distortion_model = "fisheye".into();
    let e = viz.camera_info(&ci).expect_err("unknown model refused");
    assert!(e.to_string().contains("fisheye"), "{e}");
    // Nothing bad was counted as logged.
    assert_eq!(viz.counts().camera_infos, 0);
    assert_eq!(viz.counts().kinematic_poses, 0);
    viz.finish().expect("finish");
}
