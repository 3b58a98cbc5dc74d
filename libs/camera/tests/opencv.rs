//! The camera model against OpenCV (`tests/interop/opencv_camera.py`, opencv-python-headless
//! from the test venv): projection of random points, undistortion of random pixels and
//! the undistortion map, on five calibrations from mild to strong, plumb_bob and
//! rational_polynomial.
//!
//! Tolerances, from what each side computes:
//! - projection: the same closed form in f64 on both sides, so only the order of the
//!   operations differs: ~10⁻¹³ relative, 10⁻⁹ px allowed;
//! - undistortion: ours stops when the distorted point is within 10⁻¹² (normalised) of
//!   the target, OpenCV's (run to eps 10⁻¹⁴) likewise; the inverse Jacobian of these
//!   distortions is below 3, so the two agree to ~10⁻¹¹: 10⁻¹⁰ allowed;
//! - the map: OpenCV stores it as f32. Half an ulp at 1024–2048 px is 6·10⁻⁵ px:
//!   2·10⁻⁴ px allowed.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use metriscope_camera::{Camera, plumb_bob};
use nalgebra::Point3;

fn python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the venv with OpenCV",
        p.display()
    );
    p
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn calibrations() -> Vec<(&'static str, Camera)> {
    vec![
        (
            "SCARED-like, mild",
            Camera {
                dist: plumb_bob([-0.0024, 0.0186, 0.0003, -0.0002, -0.021]),
                ..Camera::pinhole(1280, 1024, 1035.3, 1035.1, 597.0, 520.2)
            },
        ),
        (
            "simulator, 320x256",
            Camera {
                dist: plumb_bob([-0.12, 0.05, 0.0, 0.0, 0.0]),
                ..Camera::pinhole(320, 256, 260.0, 261.0, 161.7, 126.4)
            },
        ),
        (
            "strong barrel",
            Camera {
                dist: plumb_bob([-0.32, 0.11, 0.001, -0.0015, -0.02]),
                ..Camera::pinhole(1280, 1024, 1050.0, 1048.0, 640.3, 511.2)
            },
        ),
        (
            "pincushion",
            Camera {
                dist: plumb_bob([0.15, 0.04, -0.002, 0.001, 0.0]),
                ..Camera::pinhole(640, 512, 700.0, 702.0, 318.2, 257.9)
            },
        ),
        (
            "rational_polynomial",
            Camera {
                dist: [2.1, 1.3, 0.0012, -0.0007, 0.08, 2.35, 1.6, 0.21],
                ..Camera::pinhole(1280, 1024, 980.0, 981.5, 643.1, 508.7)
            },
        ),
    ]
}

#[test]
fn projection_undistortion_and_the_map_agree_with_opencv() {
    let mut rng = Lcg(20261216);
    let cams = calibrations();
    let mut request = Vec::new();
    let mut inputs = Vec::new();
    for (name, cam) in &cams {
        cam.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        let (w, h) = (f64::from(cam.width), f64::from(cam.height));
        // Points in the field of view (with a margin beyond it), 3–15 cm away.
        let points: Vec<[f64; 3]> = (0..200)
            .map(|_| {
                let z = rng.uniform(0.03, 0.15);
                let x = rng.uniform(-0.55, 0.55) * w / cam.fx;
                let y = rng.uniform(-0.55, 0.55) * h / cam.fy;
                [x * z, y * z, z]
            })
            .collect();
        let pixels: Vec<[f64; 2]> = (0..200)
            .map(|_| [rng.uniform(0.0, w - 1.0), rng.uniform(0.0, h - 1.0)])
            .collect();
        let (_, d) = cam.camera_info_distortion();
        request.push(serde_json::json!({
            "width": cam.width, "height": cam.height, "k": cam.k(), "d": d,
            "points": points, "pixels": pixels,
        }));
        inputs.push((points, pixels));
    }
    let mut child = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/interop/opencv_camera.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(
            serde_json::json!({ "cameras": request })
                .to_string()
                .as_bytes(),
        )
        .expect("write");
    let out = child.wait_with_output().expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reply: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let as_f = |v: &serde_json::Value| v.as_f64().expect("number");
    for (((name, cam), (points, pixels)), r) in cams
        .iter()
        .zip(&inputs)
        .zip(reply["cameras"].as_array().expect("cameras"))
    {
        let (mut proj, mut und, mut map) = (0.0f64, 0.0f64, 0.0f64);
        for (p, cv) in points
            .iter()
            .zip(r["projected"].as_array().expect("projected"))
        {
            let (u, v) = cam
                .project(&Point3::new(p[0], p[1], p[2]))
                .expect("in front");
            proj = proj
                .max((u - as_f(&cv[0])).abs())
                .max((v - as_f(&cv[1])).abs());
        }
        for (px, cv) in pixels
            .iter()
            .zip(r["undistorted"].as_array().expect("undistorted"))
        {
            let (x, y) = cam.try_ray(px[0], px[1]).expect("in the image");
            und = und
                .max((x - as_f(&cv[0])).abs())
                .max((y - as_f(&cv[1])).abs());
        }
        let samples = r["map"].as_array().expect("map");
        assert!(samples.len() >= 40, "{name}: {} map samples", samples.len());
        for s in samples {
            let (u, v) = (as_f(&s[0]), as_f(&s[1]));
            let (x, y) = ((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
            let (mu, mv) = cam.project(&Point3::new(x, y, 1.0)).expect("in front");
            map = map
                .max((mu - as_f(&s[2])).abs())
                .max((mv - as_f(&s[3])).abs());
        }
        eprintln!(
            "{name}: projection {proj:.1e} px, undistortion {und:.1e} (normalised), map {map:.1e} px"
        );
        assert!(proj < 1e-9, "{name}: projection off by {proj:e} px");
        assert!(und < 1e-10, "{name}: undistortion off by {und:e}");
        assert!(map < 2e-4, "{name}: map off by {map:e} px");
    }
}
