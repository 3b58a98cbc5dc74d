//! The `metric_depth` node's work per 320×256 frame, as its callbacks do it, without DDS:
//! student — CDR-decode the image, rgb8, the student's inference (resize in and out),
//! the 32FC1 message, CDR-encode; teacher — CDR-decode the relative depth, the scale
//! lookup, scale × depth, the 32FC1 message, CDR-encode. Student weights: the shipped
//! `weights/metric_depth_sim.safetensors` when present, else the shipped relative
//! network exported as a student (the same architecture, so the same cost).
//!   cargo bench -p metric_depth --bench frame

use std::path::Path;
use std::time::Instant;

use metric_depth::teacher::{ScaleHistory, to_metric};
use metriscope_depthnet::depth_net::DepthNetConfig;
use metriscope_depthnet::inference::{DepthEstimator, export_metric_weights};
use metriscope_depthnet::pose_net::PoseNetConfig;
use metriscope_depthnet::train::{TrainConfig, Trainer};
use metriscope_msgs::image_convert::{depth_mm, float_image, rgb8};
use metriscope_msgs::sensor_msgs::Image;
use metriscope_msgs::std_msgs::Header;
use metriscope_msgs::{from_cdr, to_cdr};

fn time<F: FnMut()>(n: usize, mut f: F) -> f64 {
    f();
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() * 1e3 / n as f64
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let shipped = root.join("weights/metric_depth_sim.safetensors");
    let tmp = std::env::temp_dir().join(format!("metric_depth_bench_{}", std::process::id()));
    let weights = if shipped.exists() {
        shipped
    } else {
        let mut t = Trainer::new(
            TrainConfig::default(),
            &DepthNetConfig::fast(),
            &PoseNetConfig::small(),
        )
        .expect("trainer");
        t.init_from(&root.join("weights/mono_depth_sim.safetensors"))
            .expect("relative weights");
        export_metric_weights(&t.varmap, &tmp, 320, 256, 0.01, 0.3).expect("export");
        tmp.clone()
    };
    let net = DepthEstimator::load(&weights, None).expect("student");
    let (w, h) = (320u32, 256u32);
    let header = Header::new(1_700_000_000_000_000_000, "camera_optical_frame");
    let image = Image {
        header: header.clone(),
        height: h,
        width: w,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 3 * w,
        data: (0..3 * w * h).map(|i| (i * 7 % 251) as u8).collect(),
    };
    let image_cdr = to_cdr(&image).expect("cdr");
    let n = 30;
    println!("| metric_depth, per 320×256 frame | ms | per second |");
    println!("|---|---|---|");
    let infer = time(n, || {
        std::hint::black_box(net.predict(&image.data, 320, 256).expect("predict"));
    });
    println!(
        "| student inference alone (`fast`, {}) | {infer:.1} | {:.1} fps |",
        weights.file_name().and_then(|s| s.to_str()).unwrap_or("?"),
        1e3 / infer
    );
    let student = time(n, || {
        let img: Image = from_cdr(&image_cdr).expect("decode");
        let rgb = rgb8(&img).expect("rgb8");
        let d = net.predict(&rgb, 320, 256).expect("predict");
        let out = float_image(img.header, img.width, img.height, &d);
        std::hint::black_box(to_cdr(&out).expect("encode"));
    });
    println!(
        "| **node, mode: student** (decode, inference, encode) | **{student:.1}** | **{:.1} fps** |",
        1e3 / student
    );
    let relative: Vec<f32> = (0..w * h).map(|i| 0.1 + (i % 97) as f32 * 1e-3).collect();
    let depth_cdr = to_cdr(&float_image(header, w, h, &relative)).expect("cdr");
    let mut scales = ScaleHistory::new(512, 5.0);
    for k in 0..512i64 {
        scales.push(1_700_000_000_000_000_000 - k * 40_000_000, 0.4, true);
    }
    let teacher = time(n * 10, || {
        let d: Image = from_cdr(&depth_cdr).expect("decode");
        let rel: Vec<f32> = depth_mm(&d)
            .expect("32FC1")
            .iter()
            .map(|&v| (v / 1000.0) as f32)
            .collect();
        let s = scales.scale_for(d.header.stamp.to_nanos()).expect("scale");
        let out = float_image(d.header, d.width, d.height, &to_metric(&rel, s));
        std::hint::black_box(to_cdr(&out).expect("encode"));
    });
    println!(
        "| **node, mode: teacher** (decode, scale × relative depth, encode; mono_depth's inference not included) | **{teacher:.2}** | **{:.0} fps** |",
        1e3 / teacher
    );
    let _ = std::fs::remove_file(&tmp);
}
