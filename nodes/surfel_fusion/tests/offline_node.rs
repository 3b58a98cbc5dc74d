//! `surfel_fusion --input BAG --output OUT` on a shipped bag, with the bag's true depth as
//! `/metric_depth` and its true camera poses as the kinematics (remapped): the poses are
//! within 0.2 mm of the truth, the last `/surfel_cloud` (the whole map) within 0.2 mm of
//! the bag's surface mesh, and the PLY written at shutdown is read by Open3D with the
//! same points. Bad input is named in the log and does not stop the node.

use std::path::{Path, PathBuf};
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_eval::cloud::{SurfaceIndex, distances, stats};
use metriscope_eval::poses::{Alignment, evaluate};
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::image_convert::float_image;
use metriscope_msgs::pose_convert::isometry;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image, PointCloud2};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::surfel_cloud::from_cloud;
use metriscope_msgs::tf2_msgs::TFMessage;
use nalgebra::{Isometry3, Point3, Vector3};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the venv with Open3D",
        p.display()
    );
    p
}

fn run(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_surfel_fusion"))
        .args(args)
        .env("RUST_LOG", "info")
        .output()
        .expect("run surfel_fusion");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn fuses_a_shipped_bag_from_its_true_depth() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = root().join("bags/sim_abdomen_s11.mcap");
    let out = dir.path().join("out.mcap");
    let ply = dir.path().join("map.ply");
    let params = root().join("launch_configs/surfel_fusion.params.yaml");
    let (ok, log) = run(&[
        "--input",
        bag.to_str().expect("utf8"),
        "--output",
        out.to_str().expect("utf8"),
        "--ros-args",
        "--params-file",
        params.to_str().expect("utf8"),
        "-r",
        "/metric_depth:=/ground_truth/depth",
        "-r",
        "/kinematics/camera_pose:=/ground_truth/camera_pose",
        "-p",
        &format!("ply_path:={}", ply.display()),
    ]);
    eprintln!("{log}");
    assert!(ok, "{log}");

    let mut images = Vec::new();
    let mut truth = Vec::new();
    for m in BagReader::open(&bag).expect("bag") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/camera/image_raw" => images.push(m.decode::<Image>().expect("image").header),
            "/ground_truth/camera_pose" => {
                let p = m.decode::<PoseStamped>().expect("pose");
                truth.push((p.header.stamp.to_nanos(), isometry(&p.pose).expect("pose")));
            }
            _ => {}
        }
    }
    let (mut poses, mut tf, mut clouds) = (Vec::new(), Vec::new(), Vec::new());
    for m in BagReader::open(&out).expect("output") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/fusion/pose" => poses.push(m.decode::<PoseStamped>().expect("pose")),
            "/tf" => tf.push(m.decode::<TFMessage>().expect("tf")),
            "/surfel_cloud" => clouds.push(m.decode::<PointCloud2>().expect("cloud")),
            other => panic!("unexpected output topic {other}"),
        }
    }
    // One pose and one transform per image, with its stamp.
    assert_eq!(poses.len(), images.len());
    assert_eq!(tf.len(), images.len());
    for ((p, t), h) in poses.iter().zip(&tf).zip(&images) {
        assert_eq!(p.header.stamp, h.stamp);
        assert_eq!(p.header.frame_id, "map");
        assert_eq!(t.transforms[0].header.frame_id, "map");
        assert_eq!(t.transforms[0].child_frame_id, h.frame_id);
    }
    // Poses against the truth (the map frame is the first camera).
    let first = truth[0].1;
    let est: Vec<Isometry3<f64>> = poses
        .iter()
        .map(|p| isometry(&p.pose).expect("pose"))
        .collect();
    let gt: Vec<Isometry3<f64>> = images
        .iter()
        .map(|h| {
            let t = truth
                .iter()
                .find(|(s, _)| *s == h.stamp.to_nanos())
                .expect("a true pose per image");
            first.inverse() * t.1
        })
        .collect();
    let (e, _) = evaluate(&est, &gt, Alignment::Se3).expect("ate");
    eprintln!(
        "{} frames, ATE {:.4} mm over {:.1} mm",
        est.len(),
        e.ate_rmse_m * 1e3,
        e.path_length_m * 1e3
    );
    assert!(e.ate_rmse_m <= 0.2e-3, "ATE {} m", e.ate_rmse_m);

    // The clouds: at the rate (1 Hz of stamps) and the whole map at the end.
    let span = images.last().expect("images").stamp.to_secs_f64() - images[0].stamp.to_secs_f64();
    assert!(
        clouds.len() > span.floor() as usize,
        "{} clouds over {span} s",
        clouds.len()
    );
    let last = from_cloud(clouds.last().expect("a cloud")).expect("surfel cloud");
    let mesh =
        metriscope_sim::ply::read(&root().join("bags/sim_abdomen_s11.surface.ply")).expect("mesh");
    let surface = SurfaceIndex::new(&mesh.vertices, &mesh.triangles).expect("surface");
    let world: Vec<Vector3<f64>> = last
        .iter()
        .map(|s| {
            let p = Point3::new(
                f64::from(s.position[0]),
                f64::from(s.position[1]),
                f64::from(s.position[2]),
            );
            (first * p).coords
        })
        .collect();
    let d = stats(&distances(&world, &surface));
    eprintln!("{} surfels, RMSE {:.4} mm", last.len(), d.rmse_m * 1e3);
    assert!(last.len() > 50_000, "{} surfels", last.len());
    assert!(d.rmse_m <= 0.2e-3, "RMSE {} m", d.rmse_m);
    for s in &last {
        let n = Vector3::new(s.normal[0], s.normal[1], s.normal[2]).norm();
        assert!((n - 1.0).abs() < 1e-3, "normal of length {n}");
        assert!(s.radius > 0.0 && s.radius < 2e-3 && s.confidence >= 10.0);
    }

    // Open3D reads the PLY: the same number of points, normals and colours, the same
    // first point.
    let script = "import sys, open3d as o3d\n\
                  pc = o3d.io.read_point_cloud(sys.argv[1])\n\
                  p = pc.points[0]\n\
                  print(len(pc.points), pc.has_normals(), pc.has_colors(), p[0], p[1], p[2])\n";
    let o = Command::new(python())
        .args(["-c", script, ply.to_str().expect("utf8")])
        .output()
        .expect("python");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f: Vec<&str> = stdout.split_whitespace().collect();
    assert_eq!(
        f[0].parse::<usize>().expect("count"),
        last.len(),
        "{stdout}"
    );
    assert_eq!((f[1], f[2]), ("True", "True"), "{stdout}");
    for k in 0..3 {
        let v: f64 = f[3 + k].parse().expect("coordinate");
        assert!(
            (v - f64::from(last[0].position[k])).abs() < 1e-9,
            "{stdout}"
        );
    }
}

#[test]
fn bad_input_is_named_and_the_node_goes_on() {
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let (w, h) = (64u32, 48u32);
    let t0 = 1_700_000_000_000_000_000i64;
    let mut bag = BagWriter::create(&input).expect("bag");
    let info = CameraInfo {
        header: Header::new(t0, "cam"),
        width: w,
        height: h,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [60.0, 0.0, 32.0, 0.0, 60.0, 24.0, 0.0, 0.0, 1.0],
        p: [
            60.0, 0.0, 32.0, 0.0, 0.0, 60.0, 24.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..Default::default()
    };
    let image = |stamp: i64| Image {
        header: Header::new(stamp, "cam"),
        height: h,
        width: w,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 3 * w,
        data: (0..3 * w * h).map(|i| (i % 251) as u8).collect(),
    };
    for i in 0..4i64 {
        let stamp = t0 + i * 40_000_000;
        let log = stamp as u64;
        bag.write("/camera/camera_info", log, &info, OfferedQos::SENSOR_DATA)
            .expect("write");
        bag.write(
            "/camera/image_raw",
            log,
            &image(stamp),
            OfferedQos::SENSOR_DATA,
        )
        .expect("write");
        let depth = match i {
            // Half the size of the image.
            0 => float_image(
                Header::new(stamp, "cam"),
                w / 2,
                h / 2,
                &vec![0.05; (w * h / 4) as usize],
            ),
            // An rgb8 image on the depth topic.
            1 => image(stamp),
            _ => float_image(
                Header::new(stamp, "cam"),
                w,
                h,
                &vec![0.05; (w * h) as usize],
            ),
        };
        bag.write("/metric_depth", log + 1, &depth, OfferedQos::SENSOR_DATA)
            .expect("write");
    }
    bag.finish().expect("finish");
    let out = dir.path().join("out.mcap");
    let (ok, log) = run(&[
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        out.to_str().expect("utf8"),
    ]);
    assert!(ok, "{log}");
    assert!(log.contains("sizes disagree"), "{log}");
    assert!(
        log.contains("/metric_depth") && log.contains("rgb8"),
        "{log}"
    );
    // The two good frames were fused (a flat, textureless plane: the first starts the
    // map, the second may fail to track, and says why).
    let poses = BagReader::open(&out)
        .expect("output")
        .filter(|m| m.as_ref().is_ok_and(|m| m.topic.name == "/fusion/pose"))
        .count();
    assert_eq!(poses, 2, "{log}");

    // A bad setting stops the node before it starts, naming the parameter.
    let (ok, log) = run(&[
        "--input",
        input.to_str().expect("utf8"),
        "--output",
        dir.path().join("bad.mcap").to_str().expect("utf8"),
        "--ros-args",
        "-p",
        "depth_scale_prior:=-0.05",
    ]);
    assert!(!ok, "{log}");
    assert!(log.contains("depth_scale_prior must be"), "{log}");
}
