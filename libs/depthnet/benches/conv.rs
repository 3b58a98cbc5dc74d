//! Candle conv2d speed on this CPU for the layer shapes a depth network at 320×256 would
//! use, forward and forward+backward: the numbers the architecture is chosen by; and the
//! forward-only im2col + matmul kernel the inference path uses instead
//! (`layers::conv3x3_forward`).
//! `cargo bench -p metriscope_depthnet --bench conv` prints a table (release profile).

use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use metriscope_depthnet::layers::conv3x3_forward;

fn main() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    println!(
        "| input (C×H×W) | out C | k | stride | GFLOP | fwd ms | fwd GFLOP/s | fwd+bwd ms | im2col fwd ms | speed-up |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    // (in channels, h, w, out channels, kernel, stride)
    let shapes = [
        (3, 256, 320, 16, 3, 1),
        (16, 256, 320, 16, 3, 1),
        (3, 256, 320, 32, 3, 2),
        (32, 128, 160, 32, 3, 1),
        (64, 64, 80, 64, 3, 1),
        (48, 64, 80, 64, 3, 1),
        (128, 32, 40, 128, 3, 1),
        (256, 16, 20, 256, 3, 1),
        // DepthNet `fast` at 320×256 (fold ×8): its first and a typical level-0 layer.
        (192, 32, 40, 48, 3, 1),
        (48, 32, 40, 48, 3, 1),
    ];
    for (ci, h, w, co, k, s) in shapes {
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, ci, h, w), &dev)?)?;
        let wt = Var::from_tensor(&Tensor::randn(0f32, 0.1, (co, ci, k, k), &dev)?)?;
        let (ho, wo) = (h / s, w / s);
        let flop = 2.0 * (ho * wo * co * ci * k * k) as f64 / 1e9;
        let run = |backward: bool| -> candle_core::Result<f64> {
            let reps = 5;
            let t = Instant::now();
            for _ in 0..reps {
                let y = x.as_tensor().conv2d(wt.as_tensor(), k / 2, s, 1, 1)?;
                if backward {
                    let g = y.sqr()?.sum_all()?.backward()?;
                    std::hint::black_box(g);
                } else {
                    std::hint::black_box(y.to_dtype(DType::F32)?);
                }
            }
            Ok(t.elapsed().as_secs_f64() * 1e3 / reps as f64)
        };
        run(false)?;
        let fwd = run(false)?;
        let both = run(true)?;
        let (xt, wtt) = (x.as_tensor().detach(), wt.as_tensor().detach());
        let im2col = || -> candle_core::Result<f64> {
            let reps = 5;
            let t = Instant::now();
            for _ in 0..reps {
                std::hint::black_box(conv3x3_forward(&xt, &wtt, None, s)?);
            }
            Ok(t.elapsed().as_secs_f64() * 1e3 / reps as f64)
        };
        im2col()?;
        let fast = im2col()?;
        println!(
            "| {ci}×{h}×{w} | {co} | {k} | {s} | {flop:.3} | {fwd:.1} | {:.1} | {both:.1} | {fast:.1} | {:.1}× |",
            flop / (fwd / 1e3),
            fwd / fast
        );
    }
    Ok(())
}
