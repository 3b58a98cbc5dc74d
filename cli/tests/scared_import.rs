//! The SCARED importer on fixtures in the real layout, built here: a stacked-stereo H.264
//! `rgb.mp4` (ffmpeg, lossless RGB so pixels can be compared exactly), `frame_data.tar.gz`
//! of JSON, `scene_points.tar.gz` of float32 XYZ TIFFs, and an OpenCV YAML calibration;
//! and the extracted layout (PNG frames, JSON and TIFF folders). Every stamp, pose,
//! intrinsic and depth value is checked against the fixture's source values.

mod common;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use common::*;
use metriscope_bag::BagReader;
use metriscope_msgs::geometry_msgs::PoseStamped;
use metriscope_msgs::sensor_msgs::{CameraInfo, Image};
use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

const W: usize = 64;
const H: usize = 48;
const N: usize = 7;
const K: [f64; 9] = [70.25, 0.0, 31.5, 0.0, 70.75, 23.25, 0.0, 0.0, 1.0];
const D: [f64; 5] = [
    -0.0005951574421487749,
    -0.0005466293077915907,
    0.0,
    0.0,
    0.0018295900663360953,
];

fn pixel(i: usize, x: usize, y: usize, eye: usize) -> [u8; 3] {
    [
        ((x * 3 + y * 5 + 17 * i) % 256) as u8,
        ((x * 7 + 11 * i + 80 * eye) % 256) as u8,
        ((y * 9 + 3 * i + 40) % 256) as u8,
    ]
}

/// camera-pose of frame i: T_{cam_i <- kf}, mm.
fn camera_pose(i: usize) -> Matrix4<f64> {
    let r = Rotation3::from_euler_angles(0.01 * i as f64, -0.004 * i as f64, 0.002 * i as f64);
    let t = Vector3::new(
        -0.03 * i as f64,
        0.11 * i as f64 - 0.1,
        0.35 + 0.5 * i as f64,
    );
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    )
    .to_homogeneous()
}

fn timestamp_us(i: usize) -> i64 {
    1_558_660_318_896_583 + 33_333 * i as i64
}

/// Z (mm) of pixel (x, y) of eye `eye` in frame i; 0 = unknown.
fn z_mm(i: usize, x: usize, y: usize, eye: usize) -> f32 {
    if (x + y + i).is_multiple_of(11) {
        0.0
    } else {
        50.0 + x as f32 * 0.25 + y as f32 * 0.5 + i as f32 + 100.0 * eye as f32
    }
}

fn json(i: usize) -> String {
    let p = camera_pose(i);
    let rows: Vec<String> = (0..4)
        .map(|r| {
            format!(
                "[{}, {}, {}, {}]",
                p[(r, 0)],
                p[(r, 1)],
                p[(r, 2)],
                p[(r, 3)]
            )
        })
        .collect();
    format!(
        r#"{{"camera-calibration": {{"DL": [[{}, {}, {}, {}, {}]], "KL": [[{}, 0.0, {}], [0.0, {}, {}], [0.0, 0.0, 1.0]]}}, "camera-pose": [{}], "timestamp": {}}}"#,
        D[0],
        D[1],
        D[2],
        D[3],
        D[4],
        K[0],
        K[2],
        K[4],
        K[5],
        rows.join(", "),
        timestamp_us(i)
    )
}

fn tiff_bytes(i: usize) -> Vec<u8> {
    let mut data = Vec::with_capacity(W * 2 * H * 3);
    for eye in 0..2 {
        for y in 0..H {
            for x in 0..W {
                let z = z_mm(i, x, y, eye);
                let (px, py) = if z == 0.0 {
                    (0.0, 0.0)
                } else {
                    (x as f32 - 32.0, y as f32 - 24.0)
                };
                data.extend_from_slice(&[px, py, z]);
            }
        }
    }
    let mut out = std::io::Cursor::new(Vec::new());
    tiff::encoder::TiffEncoder::new(&mut out)
        .expect("tiff")
        .write_image::<tiff::encoder::colortype::RGB32Float>(W as u32, 2 * H as u32, &data)
        .expect("write tiff");
    out.into_inner()
}

fn tar_gz(path: &Path, members: &[(String, Vec<u8>)]) {
    let f = std::fs::File::create(path).expect("tar");
    let mut b = tar::Builder::new(flate2::write::GzEncoder::new(
        f,
        flate2::Compression::fast(),
    ));
    for (name, bytes) in members {
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        b.append_data(&mut h, name, bytes.as_slice())
            .expect("append");
    }
    b.into_inner().expect("tar").finish().expect("gz");
}

const CALIB: &str = "%YAML:1.0\n---\nR: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\nT: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -4.14339017868042, -0.0238, -0.0019 ]\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 7.025e+01, 0., 3.15e+01, 0., 7.075e+01, 2.325e+01, 0., 0., 1. ]\nD1: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -0.0005951574421487749, -0.0005466293077915907, 0., 0., 0.0018295900663360953 ]\nM2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 7.0e+01, 0., 3.3e+01, 0., 7.0e+01, 2.3e+01, 0., 0., 1. ]\nD2: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n";

/// The raw layout: frame 3's JSON is malformed, frame 5 has no TIFF.
fn raw_fixture(dir: &Path) {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).expect("dir");
    std::fs::write(dir.join("endoscope_calibration.yaml"), CALIB).expect("yaml");
    // Stacked stereo video, left eye on top.
    let mut ff = Command::new("ffmpeg")
        .args([
            "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s",
        ])
        .arg(format!("{W}x{}", 2 * H))
        .args(["-r", "30", "-i", "-", "-c:v", "libx264rgb", "-qp", "0"])
        .arg(data.join("rgb.mp4"))
        .stdin(Stdio::piped())
        .spawn()
        .expect("ffmpeg (install it: apt-get install ffmpeg)");
    let mut stdin = ff.stdin.take().expect("stdin");
    for i in 0..N {
        for eye in 0..2 {
            for y in 0..H {
                for x in 0..W {
                    stdin.write_all(&pixel(i, x, y, eye)).expect("pipe");
                }
            }
        }
    }
    drop(stdin);
    assert!(ff.wait().expect("ffmpeg").success());
    let jsons: Vec<(String, Vec<u8>)> = (0..N)
        .map(|i| {
            let text = if i == 3 {
                "{\"camera-pose\": [[1, 0".to_owned()
            } else {
                json(i)
            };
            (format!("frame_data{i:06}.json"), text.into_bytes())
        })
        .collect();
    tar_gz(&data.join("frame_data.tar.gz"), &jsons);
    let tiffs: Vec<(String, Vec<u8>)> = (0..N)
        .filter(|&i| i != 5)
        .map(|i| (format!("scene_points{i:06}.tiff"), tiff_bytes(i)))
        .collect();
    tar_gz(&data.join("scene_points.tar.gz"), &tiffs);
}

/// The extracted layout of the same data: left PNGs, JSON and TIFF folders.
fn extracted_fixture(dir: &Path) {
    let data = dir.join("data");
    for sub in ["left", "frame_data", "scene_points"] {
        std::fs::create_dir_all(data.join(sub)).expect("dir");
    }
    std::fs::write(dir.join("endoscope_calibration.yaml"), CALIB).expect("yaml");
    for i in 0..N {
        let mut img = image::RgbImage::new(W as u32, H as u32);
        for y in 0..H {
            for x in 0..W {
                img.put_pixel(x as u32, y as u32, image::Rgb(pixel(i, x, y, 0)));
            }
        }
        img.save(data.join("left").join(format!("{i:06}.png")))
            .expect("png");
        let text = if i == 3 {
            "not json".to_owned()
        } else {
            json(i)
        };
        std::fs::write(
            data.join("frame_data")
                .join(format!("frame_data{i:06}.json")),
            text,
        )
        .expect("json");
        if i != 5 {
            std::fs::write(
                data.join("scene_points")
                    .join(format!("scene_points{i:06}.tiff")),
                tiff_bytes(i),
            )
            .expect("tiff");
        }
    }
}

struct Imported {
    images: BTreeMap<i64, Image>,
    infos: BTreeMap<i64, CameraInfo>,
    poses: BTreeMap<i64, PoseStamped>,
    depths: BTreeMap<i64, Image>,
}

fn import(dir: &Path, out: &Path, size: Option<(u32, u32)>) -> (Imported, String) {
    let mut cmd = metriscope();
    cmd.args(["scared", "import"])
        .arg(dir)
        .arg("--out")
        .arg(out);
    if let Some((w, h)) = size {
        cmd.args(["--width", &w.to_string(), "--height", &h.to_string()]);
    }
    let o = cmd.output().expect("run");
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", text(&o.stderr));
    let mut r = Imported {
        images: BTreeMap::new(),
        infos: BTreeMap::new(),
        poses: BTreeMap::new(),
        depths: BTreeMap::new(),
    };
    for m in BagReader::open(out).expect("bag") {
        let m = m.expect("msg");
        match m.topic.name.as_str() {
            "/camera/image_raw" => {
                let v: Image = m.decode().expect("img");
                r.images.insert(v.header.stamp.to_nanos(), v);
            }
            "/camera/camera_info" => {
                let v: CameraInfo = m.decode().expect("info");
                r.infos.insert(v.header.stamp.to_nanos(), v);
            }
            "/kinematics/camera_pose" => {
                let v: PoseStamped = m.decode().expect("pose");
                r.poses.insert(v.header.stamp.to_nanos(), v);
            }
            "/ground_truth/depth" => {
                let v: Image = m.decode().expect("depth");
                r.depths.insert(v.header.stamp.to_nanos(), v);
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    (r, stdout)
}

fn check_native(r: &Imported, stdout: &str) {
    let frames: Vec<usize> = (0..N).filter(|&i| i != 3).collect();
    let stamps: Vec<i64> = frames.iter().map(|&i| timestamp_us(i) * 1000).collect();
    assert_eq!(r.images.keys().copied().collect::<Vec<_>>(), stamps);
    assert_eq!(r.poses.keys().copied().collect::<Vec<_>>(), stamps);
    assert_eq!(r.infos.len(), frames.len());
    assert_eq!(r.depths.len(), frames.len() - 1, "frame 5 has no TIFF");
    assert!(stdout.contains("malformed JSON: 1"), "{stdout}");
    for &i in &frames {
        let t = timestamp_us(i) * 1000;
        let img = &r.images[&t];
        assert_eq!(
            (img.width, img.height, img.encoding.as_str()),
            (W as u32, H as u32, "rgb8")
        );
        for y in 0..H {
            for x in 0..W {
                let k = 3 * (y * W + x);
                assert_eq!(
                    img.data[k..k + 3],
                    pixel(i, x, y, 0),
                    "frame {i} pixel ({x}, {y})"
                );
            }
        }
        let info = &r.infos[&t];
        assert_eq!(info.k, K);
        assert_eq!(info.d, D.to_vec());
        assert_eq!(info.distortion_model, "plumb_bob");
        // Pose: the inverse of camera-pose, mm → m.
        let p = &r.poses[&t];
        let expected = camera_pose(i).try_inverse().expect("inv");
        let got = Vector3::new(p.pose.position.x, p.pose.position.y, p.pose.position.z);
        let want = Vector3::new(expected[(0, 3)], expected[(1, 3)], expected[(2, 3)]) * 1e-3;
        assert!(
            (got - want).norm() < 1e-12,
            "frame {i}: {got:?} vs {want:?}"
        );
        let o = p.pose.orientation;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o.w, o.x, o.y, o.z));
        let rot = expected.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((q.to_rotation_matrix().matrix() - rot).norm() < 1e-12);
        if i != 5 {
            let d = &r.depths[&t];
            assert_eq!(
                (d.width, d.height, d.encoding.as_str()),
                (W as u32, H as u32, "32FC1")
            );
            for y in 0..H {
                for x in 0..W {
                    let k = 4 * (y * W + x);
                    let v = f32::from_le_bytes([
                        d.data[k],
                        d.data[k + 1],
                        d.data[k + 2],
                        d.data[k + 3],
                    ]);
                    let z = z_mm(i, x, y, 0);
                    if z == 0.0 {
                        assert!(
                            v.is_nan(),
                            "frame {i} ({x},{y}) unknown should be NaN, got {v}"
                        );
                    } else {
                        assert_eq!(v, z / 1000.0, "frame {i} ({x},{y})");
                    }
                }
            }
        }
    }
}

#[test]
fn raw_layout_round_trips() {
    let dir = tempfile::tempdir().expect("tmp");
    let kf = dir.path().join("dataset_1/keyframe_1");
    raw_fixture(&kf);
    let (r, stdout) = import(&kf, &dir.path().join("kf.mcap"), None);
    check_native(&r, &stdout);

    // Resized: intrinsics scaled (pixel centres at integers), depth sampled.
    let (r, _) = import(&kf, &dir.path().join("half.mcap"), Some((32, 24)));
    let info = r.infos.values().next().expect("info");
    assert_eq!((info.width, info.height), (32, 24));
    assert_eq!(info.k[0], K[0] * 0.5);
    assert_eq!(info.k[2], (K[2] + 0.5) * 0.5 - 0.5);
    assert_eq!(info.k[5], (K[5] + 0.5) * 0.5 - 0.5);
    let (t, d) = r.depths.iter().next().expect("depth");
    let i = (0..N)
        .find(|&i| timestamp_us(i) * 1000 == *t)
        .expect("frame");
    let k = 4 * (3 * 32 + 5);
    let v = f32::from_le_bytes([d.data[k], d.data[k + 1], d.data[k + 2], d.data[k + 3]]);
    let z = z_mm(i, 2 * 5 + 1, 2 * 3 + 1, 0);
    assert!(
        if z == 0.0 {
            v.is_nan()
        } else {
            v == z / 1000.0
        },
        "{v} vs {z}"
    );
}

#[test]
fn extracted_layout_round_trips() {
    let dir = tempfile::tempdir().expect("tmp");
    let kf = dir.path().join("keyframe_2");
    extracted_fixture(&kf);
    let (r, stdout) = import(&kf, &dir.path().join("kf.mcap"), None);
    check_native(&r, &stdout);
}

#[test]
fn bad_keyframe_dirs_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let o = metriscope()
        .args(["scared", "import"])
        .arg(dir.path())
        .args(["--out", "/tmp/x.mcap"])
        .output()
        .expect("run");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("frame_data"),
        "{}",
        text(&o.stderr)
    );
    let kf = dir.path().join("kf");
    raw_fixture(&kf);
    // A truncated scene-point archive: the importer reports it and keeps what it read.
    let bytes = std::fs::read(kf.join("data/scene_points.tar.gz")).expect("read");
    std::fs::write(
        kf.join("data/scene_points.tar.gz"),
        &bytes[..bytes.len() / 2],
    )
    .expect("write");
    let o = metriscope()
        .args(["scared", "import"])
        .arg(&kf)
        .arg("--out")
        .arg(dir.path().join("t.mcap"))
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(stdout.contains("unreadable TIFF: 1"), "{stdout}");
}
