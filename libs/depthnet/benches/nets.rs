//! DepthNet / PoseNet speed on this CPU: inference and one training step (forward of both
//! nets on a 3-frame snippet, view synthesis, loss, backward), at 320×256.
//! `cargo bench -p metriscope_depthnet --bench nets` prints a table (release profile).

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use metriscope_depthnet::depth_net::{DepthNet, DepthNetConfig};
use metriscope_depthnet::geometry::{Camera, pixel_rays, project_to_source, rodrigues};
use metriscope_depthnet::inference::{DepthEstimator, export_depth_weights};
use metriscope_depthnet::layers::disp_to_depth;
use metriscope_depthnet::losses::{edge_aware_smoothness, min_reprojection_automask};
use metriscope_depthnet::pose_net::{PoseNet, PoseNetConfig};
use metriscope_depthnet::sampler::bilinear_sample;

fn main() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    let (w, h) = (320, 256);
    let map = VarMap::new();
    let vb = VarBuilder::from_varmap(&map, DType::F32, &dev);
    let depth = DepthNet::new(&DepthNetConfig::small(), vb.pp("depth"))?;
    let pose = PoseNet::new(&PoseNetConfig::small(), vb.pp("pose"))?;
    let params: usize = map.all_vars().iter().map(|v| v.elem_count()).sum();
    println!("| what | ms | per second |");
    println!("|---|---|---|");
    let img = Tensor::rand(0f32, 1.0, (1, 3, h, w), &dev)?;
    let _ = depth.forward(&img)?;
    let n = 10;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(depth.forward(&img)?);
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    println!(
        "| DepthNet inference, batch 1, {w}x{h} (graph recorded: weights are Vars) | {ms:.1} | {:.1} fps |",
        1e3 / ms
    );

    // What the mono_depth node runs: a 320×256 rgb8 frame → relative depth at 320×256,
    // weights as plain tensors, finest scale only, resizing included, per architecture
    // and network input size.
    let frame: Vec<u8> = (0..3 * w * h).map(|i| (i * 7 % 251) as u8).collect();
    let dir = std::env::temp_dir().join(format!("metriscope_nets_bench_{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let variants = [
        ("small", DepthNetConfig::small(), (320, 256)),
        ("small", DepthNetConfig::small(), (192, 128)),
        ("fast", DepthNetConfig::fast(), (320, 256)),
        ("fast", DepthNetConfig::fast(), (256, 192)),
    ];
    for (name, cfg, (nw, nh)) in variants {
        let vmap = VarMap::new();
        let _net = DepthNet::new(
            &cfg,
            VarBuilder::from_varmap(&vmap, DType::F32, &dev).pp("depth"),
        )?;
        let n_params: usize = vmap.all_vars().iter().map(|v| v.elem_count()).sum();
        let path = dir.join(format!("depth_{name}_{nw}x{nh}.safetensors"));
        export_depth_weights(&vmap, &path, nw, nh, 0.1, 150.0)?;
        let est = DepthEstimator::load(&path, None).map_err(candle_core::Error::wrap)?;
        let _ = est
            .predict(&frame, w, h)
            .map_err(candle_core::Error::wrap)?;
        let n = 20;
        let t = Instant::now();
        for _ in 0..n {
            std::hint::black_box(
                est.predict(&frame, w, h)
                    .map_err(candle_core::Error::wrap)?,
            );
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        println!(
            "| mono_depth inference: {w}x{h} frame, DepthNet `{name}` ({:.2} M params) at {nw}x{nh}, plain tensors, resize in and out | {ms:.1} | {:.1} fps |",
            n_params as f64 / 1e6,
            1e3 / ms
        );
    }
    let _ = std::fs::remove_dir_all(&dir);

    let k = Camera::pinhole(w as u32, h as u32, 262.4, 261.1, 159.5, 127.5);
    let rays = pixel_rays(&k, h, w, DType::F32, &dev)?;
    let frames: Vec<Tensor> = (0..3)
        .map(|_| Tensor::rand(0f32, 1.0, (1, 3, h, w), &dev))
        .collect::<Result<_, _>>()?;
    let step = || -> candle_core::Result<()> {
        let disp = depth.forward(&frames[1])?;
        let d = disp_to_depth(&disp[0], 0.1, 150.0)?;
        let mut warped = Vec::new();
        for s in [0, 2] {
            let (aa, tr) = pose.forward(&frames[1], &frames[s])?;
            let r = rodrigues(&aa)?;
            let c = project_to_source(&d, &k, &rays, &r, &tr)?;
            warped.push(bilinear_sample(&frames[s], &c)?);
        }
        let (loss, _) = min_reprojection_automask(
            &frames[1],
            &warped,
            &[frames[0].clone(), frames[2].clone()],
        )?;
        let loss = (loss + edge_aware_smoothness(&disp[0], &frames[1])?.affine(1e-3, 0.0)?)?;
        std::hint::black_box(loss.backward()?);
        Ok(())
    };
    step()?;
    let n = 3;
    let t = Instant::now();
    for _ in 0..n {
        step()?;
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    println!(
        "| training step, 1 snippet (depth + pose, 2 sources, full-scale loss only) | {ms:.0} | {:.2} snippets/s |",
        1e3 / ms
    );
    println!(
        "\n{params} parameters ({:.1} MB in f32)",
        params as f64 * 4.0 / 1e6
    );
    Ok(())
}
