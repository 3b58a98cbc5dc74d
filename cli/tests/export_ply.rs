//! `metriscope export ply`: the last `/surfel_cloud` of a bag becomes a PLY that Open3D
//! reads with the same points, normals and colours; a bag without the topic is named.

mod common;

use common::{metriscope, python};
use metriscope_bag::{BagWriter, OfferedQos};
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::surfel_cloud::{SurfelPoint, to_cloud};

fn point(k: usize) -> SurfelPoint {
    let a = k as f32 * 0.1;
    let (s, c) = a.sin_cos();
    SurfelPoint {
        position: [0.01 * k as f32, -0.002 * k as f32, 0.05 + 0.001 * k as f32],
        normal: [0.6 * s, 0.6 * c, -0.8],
        rgba: [(10 * k) as u8, 200, (255 - k) as u8, 255],
        radius: 2e-4 + 1e-5 * k as f32,
        confidence: 10.0 + k as f32,
    }
}

#[test]
fn the_last_surfel_cloud_becomes_a_ply_open3d_reads() {
    let dir = tempfile::tempdir().expect("tmp");
    let bag = dir.path().join("in.mcap");
    let mut w = BagWriter::create(&bag).expect("bag");
    let first: Vec<SurfelPoint> = (0..3).map(point).collect();
    let last: Vec<SurfelPoint> = (0..20).map(point).collect();
    for (t, pts) in [(1u64, &first), (2, &last)] {
        let cloud = to_cloud(Header::new(t as i64, "map"), pts);
        w.write("/surfel_cloud", t, &cloud, OfferedQos::DEFAULT)
            .expect("write");
    }
    w.finish().expect("finish");
    let ply = dir.path().join("map.ply");
    let out = metriscope()
        .args([
            "export",
            "ply",
            bag.to_str().expect("utf8"),
            "--out",
            ply.to_str().expect("utf8"),
        ])
        .output()
        .expect("run");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let script = "import sys, open3d as o3d, numpy as np\n\
                  pc = o3d.io.read_point_cloud(sys.argv[1])\n\
                  for a in (np.asarray(pc.points), np.asarray(pc.normals), np.asarray(pc.colors)):\n\
                  \x20   print(' '.join(repr(float(v)) for v in a.ravel()))\n";
    let o = std::process::Command::new(python())
        .args(["-c", script, ply.to_str().expect("utf8")])
        .output()
        .expect("python");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(|v| v.parse().expect("number"))
                .collect()
        })
        .collect();
    assert_eq!(rows.len(), 3, "{text}");
    assert_eq!(
        rows[0].len(),
        3 * last.len(),
        "the last cloud, not the first"
    );
    for (k, p) in last.iter().enumerate() {
        for c in 0..3 {
            // Points and normals are the float32 values exactly; colours are 8-bit / 255.
            assert_eq!(rows[0][3 * k + c], f64::from(p.position[c]));
            assert_eq!(rows[1][3 * k + c], f64::from(p.normal[c]));
            assert!((rows[2][3 * k + c] - f64::from(p.rgba[c]) / 255.0).abs() < 1e-9);
        }
    }
    // Radius and confidence are in the file too (as the last two properties).
    let bytes = std::fs::read(&ply).expect("ply");
    let header_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .expect("header")
        + 11;
    let header = String::from_utf8_lossy(&bytes[..header_end]);
    assert!(header.contains("property float radius\nproperty float confidence\nend_header"));
    let body = &bytes[header_end..];
    assert_eq!(body.len(), 35 * last.len());
    let at = |k: usize, off: usize| {
        f32::from_le_bytes(body[35 * k + off..35 * k + off + 4].try_into().expect("4"))
    };
    assert_eq!(at(7, 27), last[7].radius);
    assert_eq!(at(7, 31), last[7].confidence);

    let empty = dir.path().join("empty.mcap");
    BagWriter::create(&empty)
        .expect("bag")
        .finish()
        .expect("finish");
    let out = metriscope()
        .args([
            "export",
            "ply",
            empty.to_str().expect("utf8"),
            "--out",
            ply.to_str().expect("utf8"),
        ])
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no message on /surfel_cloud"), "{err}");
}
