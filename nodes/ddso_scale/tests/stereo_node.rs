//! `ddso_scale --input BAG --output OUT` with `scale_source: kinematic_stereo`, online and
//! offline, on the shipped abdomen bag (the scope moves 8.5 mm in its 1.3 s; the folds
//! bag's 2.8 mm give too little parallax for the default 3 mm baseline): its images and camera_info, `/depth/relative` =
//! ground-truth depth × k, kinematics = its ground-truth camera poses. No tracker poses:
//! the offset is the configured one. One `/scale` per frame with its stamp, and every
//! valid scale at 1/k, also online with `stereo_prior_range`; a frame with a wrong image
//! encoding is refused by name and the node goes on; a prior range below 1 is refused at
//! start.

use std::path::Path;
use std::process::Command;

use metriscope_bag::{BagReader, BagWriter, OfferedQos};
use metriscope_msgs::metriscope_msgs::ScaleEstimate;
use metriscope_msgs::sensor_msgs::Image;

mod shipped_node;
use shipped_node::shipped_node;

#[test]
fn stereo_scale_of_the_shipped_bag() {
    let k = 2.5f32;
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_abdomen_s11.mcap");
    let dir = tempfile::tempdir().expect("tmp");
    let input = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&input).expect("bag");
    let mut stamps = Vec::new();
    let mut bad_stamp = None;
    for m in BagReader::open(&shipped).expect("shipped") {
        let m = m.expect("message");
        match m.topic.name.as_str() {
            "/ground_truth/camera_pose" => {
                let p: metriscope_msgs::geometry_msgs::PoseStamped = m.decode().expect("pose");
                w.write(
                    "/kinematics/camera_pose",
                    m.log_time,
                    &p,
                    OfferedQos::reliable(10),
                )
                .expect("write");
            }
            "/camera/camera_info" => {
                let ci: metriscope_msgs::sensor_msgs::CameraInfo = m.decode().expect("info");
                w.write(
                    "/camera/camera_info",
                    m.log_time,
                    &ci,
                    OfferedQos::SENSOR_DATA,
                )
                .expect("write");
            }
            "/camera/image_raw" => {
                let mut img: Image = m.decode().expect("image");
                let stamp = img.header.stamp.to_nanos();
                stamps.push(stamp);
                if stamps.len() == 20 {
                    // 16-bit grey is no colour image the node reads.
                    img.encoding = "mono16".into();
                    img.step = img.width * 2;
                    img.data.truncate((img.width * img.height * 2) as usize);
                    bad_stamp = Some(stamp);
                }
                w.write(
                    "/camera/image_raw",
                    m.log_time,
                    &img,
                    OfferedQos::SENSOR_DATA,
                )
                .expect("write");
            }
            "/ground_truth/depth" => {
                let mut d: Image = m.decode().expect("depth");
                assert_eq!(d.encoding, "32FC1");
                for c in d.data.chunks_exact_mut(4) {
                    let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]) * k;
                    c.copy_from_slice(&v.to_le_bytes());
                }
                // The network's depth comes a little after its image.
                w.write(
                    "/depth/relative",
                    m.log_time + 1_000_000,
                    &d,
                    OfferedQos::SENSOR_DATA,
                )
                .expect("write");
            }
            _ => {}
        }
    }
    w.finish().expect("finish");
    let bad_stamp = bad_stamp.expect("a frame made bad");
    let want_stamps: Vec<i64> = stamps.iter().copied().filter(|&s| s != bad_stamp).collect();

    // Online also with the search around the previous frame's scale (the cheaper option).
    for (run_mode, prior_range) in [("offline", "0.0"), ("online", "0.0"), ("online", "1.25")] {
        let output = dir.path().join(format!("{run_mode}_{prior_range}.mcap"));
        // Names the run in the messages below.
        let mode = format!("{run_mode}, stereo_prior_range {prior_range}");
        let out = shipped_node(&input, &output)
            .args(["-p", &format!("mode:={run_mode}")])
            .args(["-p", &format!("stereo_prior_range:={prior_range}")])
            .args(["-p", "scale_source:=kinematic_stereo"])
            .args(["-p", "estimate_time_offset:=false"])
            .args(["-p", "stereo_every:=2"])
            // These kinematics are the exact 25 Hz poses: nothing to smooth, and a window
            // of ±5 samples (±0.2 s) would bend the motion.
            .args(["-p", "kinematic_smoothing:=0"])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{mode}: {stderr}");
        assert!(
            stderr.contains("mono16"),
            "{mode}: the bad encoding is named: {stderr}"
        );
        let mut got = Vec::new();
        for m in BagReader::open(&output).expect("output") {
            let m = m.expect("message");
            assert_eq!(m.topic.name, "/scale");
            got.push(m.decode::<ScaleEstimate>().expect("scale"));
        }
        let got_stamps: Vec<i64> = got.iter().map(|e| e.header.stamp.to_nanos()).collect();
        assert_eq!(
            got_stamps, want_stamps,
            "{mode}: one estimate per good frame"
        );
        let want = 1.0 / f64::from(k);
        let valid: Vec<&ScaleEstimate> = got.iter().filter(|e| e.valid).collect();
        let stereo: Vec<&&ScaleEstimate> = valid.iter().filter(|e| e.window == 0).collect();
        let mut errors: Vec<f64> = valid.iter().map(|e| (e.scale / want - 1.0).abs()).collect();
        errors.sort_by(f64::total_cmp);
        eprintln!(
            "{mode}: {} estimates, {} valid ({} by stereo), median {:.3} %, worst {:.3} % from 1/k",
            got.len(),
            valid.len(),
            stereo.len(),
            errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN) * 100.0,
            errors.last().copied().unwrap_or(f64::NAN) * 100.0,
        );
        // Most frames: the first has no earlier frame, and stereo needs 3 mm of motion.
        assert!(
            valid.len() * 2 >= got.len(),
            "{mode}: {} valid",
            valid.len()
        );
        assert!(stereo.len() >= 3, "{mode}: {} stereo frames", stereo.len());
        for e in &got {
            assert_eq!(
                e.valid,
                e.scale.is_finite(),
                "{mode}: NaN exactly when invalid"
            );
            if e.window == 0 && e.valid {
                assert_eq!(e.raw_ratio, e.scale, "{mode}: a stereo frame's own scale");
            }
        }
        // Exact depth and motion: a stereo pixel's scale is on a 1 % grid (±0.5 %) and the
        // frame's is a fit through hundreds of them; a link lands each pixel on the
        // nearest one (half a pixel of this depth's gradient, either sign), and its
        // median is taken. The median frame within 1 %, every frame within 3 %.
        assert!(errors[errors.len() / 2] < 0.01, "{mode}: {errors:?}");
        assert!(errors[errors.len() - 1] < 0.03, "{mode}: {errors:?}");
    }
    // A prior range that is no widening factor, a reference rule the node does not know,
    // a negative offset margin, no allowed offset error, a negative least reference
    // speed, a scale model it does not know, a negative position ridge, a negative
    // vote window, or filter variances that cannot be (even with the filter off): refused
    // at start, by name.
    for (param, name) in [
        ("stereo_prior_range:=0.8", "stereo_prior_range"),
        ("stereo_reference_rule:=newest", "stereo_reference_rule"),
        (
            "stereo_reference_offset_margin:=-0.01",
            "stereo_reference_offset_margin",
        ),
        (
            "stereo_reference_max_offset_error:=0.0",
            "stereo_reference_max_offset_error",
        ),
        (
            "stereo_min_reference_speed:=-0.005",
            "stereo_min_reference_speed",
        ),
        ("stereo_scale_model:=cubic", "stereo_scale_model"),
        ("stereo_position_ridge:=-0.01", "stereo_position_ridge"),
        ("stereo_vote_window:=-30", "stereo_vote_window"),
        ("stereo_filter_floor:=0.0", "stereo_filter_floor"),
        ("stereo_filter_link:=-0.01", "stereo_filter_link"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_ddso_scale"))
            .args(["--input", input.to_str().expect("utf8")])
            .args([
                "--output",
                dir.path().join("bad.mcap").to_str().expect("utf8"),
            ])
            .args(["--ros-args", "-p", "scale_source:=kinematic_stereo"])
            .args(["-p", param])
            .output()
            .expect("run");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{param}: {stderr}");
        assert!(stderr.contains(name), "{param}: {stderr}");
    }
}
