//! Our FK against pinocchio's on 1000 random in-limit configurations, for the endoscope
//! arm and for a branchy URDF with mimic joints (pinocchio resolves the mimics itself).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use kinematics::RobotModel;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let p = std::env::var_os("METRISCOPE_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} not found: run scripts/test.sh, which creates the venv with pinocchio",
        p.display()
    );
    p
}

fn compare(urdf: &Path) {
    let model = RobotModel::from_urdf_file(urdf).expect("urdf");
    let root = model.root_link().to_owned();
    let links: Vec<String> = model.links().to_vec();
    let mut rng = Lcg(20261214);
    let mut configs = Vec::new();
    let mut qs = Vec::new();
    for _ in 0..1000 {
        let mut q = vec![0.0; model.joints().len()];
        let mut cfg = serde_json::Map::new();
        for j in model.actuated() {
            let joint = &model.joints()[j];
            let (lo, hi) = joint
                .limits
                .unwrap_or((-std::f64::consts::PI, std::f64::consts::PI));
            q[j] = lo + (hi - lo) * rng.next();
            cfg.insert(joint.name.clone(), serde_json::json!(q[j]));
        }
        model.resolve_mimics(&mut q);
        configs.push(serde_json::Value::Object(cfg));
        qs.push(q);
    }
    let request = serde_json::json!({
        "urdf": urdf.canonicalize().expect("path"),
        "links": links,
        "configs": configs,
    });
    let mut child = Command::new(python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pinocchio_fk.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(request.to_string().as_bytes())
        .expect("write");
    let out = child.wait_with_output().expect("pinocchio");
    assert!(
        out.status.success(),
        "pinocchio failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reply: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let poses = reply["poses"].as_array().expect("poses");
    assert_eq!(poses.len(), qs.len());
    let chains: Vec<_> = links
        .iter()
        .map(|l| model.chain(&root, l).expect("chain"))
        .collect();
    let (mut worst_t, mut worst_r) = (0.0f64, 0.0f64);
    for (q, row) in qs.iter().zip(poses) {
        for (chain, p) in chains.iter().zip(row.as_array().expect("row")) {
            let v: Vec<f64> = p
                .as_array()
                .expect("pose")
                .iter()
                .map(|x| x.as_f64().expect("f64"))
                .collect();
            let ours = chain.pose(q);
            let t_ref = Vector3::new(v[0], v[1], v[2]);
            let r_ref = UnitQuaternion::from_quaternion(Quaternion::new(v[6], v[3], v[4], v[5]));
            worst_t = worst_t.max((ours.translation.vector - t_ref).norm());
            worst_r = worst_r.max(ours.rotation.angle_to(&r_ref));
        }
    }
    assert!(
        worst_t <= 1e-9 && worst_r <= 1e-9,
        "{}: worst translation error {worst_t:e} m, rotation {worst_r:e} rad",
        urdf.display()
    );
    println!(
        "{}: {} configs x {} links, worst {worst_t:e} m, {worst_r:e} rad",
        urdf.display(),
        qs.len(),
        links.len()
    );
}

#[test]
fn endoscope_arm_matches_pinocchio() {
    compare(&kinematics::default_urdf_path());
}

#[test]
fn branchy_mimic_urdf_matches_pinocchio() {
    compare(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/branchy.urdf"));
}
