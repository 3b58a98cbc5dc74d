//! The hand-built differentiable pieces against finite differences (f64), and their
//! forward values against direct computations.

use candle_core::{Device, Tensor, Var};
use metriscope_depthnet::losses::{box3, photometric, reflect_pad1, ssim_loss};
use metriscope_depthnet::sampler::bilinear_sample;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n).map(|_| lo + (hi - lo) * self.next()).collect()
    }
}

fn t(v: &[f64], shape: &[usize]) -> Tensor {
    Tensor::from_vec(v.to_vec(), shape, &Device::Cpu).expect("tensor")
}

fn values(x: &Tensor) -> Vec<f64> {
    x.flatten_all()
        .expect("flat")
        .to_vec1::<f64>()
        .expect("vec")
}

/// Central differences of `f` at `x` for every element, compared with `grad`.
fn check(name: &str, x: &[f64], grad: &[f64], f: impl Fn(&[f64]) -> f64) {
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..x.len() {
        let mut a = x.to_vec();
        let mut b = x.to_vec();
        a[i] += h;
        b[i] -= h;
        let num = (f(&a) - f(&b)) / (2.0 * h);
        worst = worst.max((num - grad[i]).abs() / (1.0 + num.abs()));
    }
    assert!(
        worst < 1e-6,
        "{name}: worst relative gradient error {worst:e}"
    );
}

#[test]
fn sampler_gradient_reaches_image_and_coordinates() {
    let (b, c, h, w, ho, wo) = (2, 3, 5, 6, 4, 3);
    let mut rng = Lcg(3);
    let img = rng.vec(b * c * h * w, 0.0, 1.0);
    // Coordinates away from integers and from the clamp borders (floor is not smooth there).
    let mut coords = Vec::new();
    for _ in 0..b * ho * wo {
        coords.push((rng.next() * (w as f64 - 2.0)).floor() + 0.05 + 0.9 * rng.next());
        coords.push((rng.next() * (h as f64 - 2.0)).floor() + 0.05 + 0.9 * rng.next());
    }
    let weights = rng.vec(b * c * ho * wo, -1.0, 1.0);
    let wt = t(&weights, &[b, c, ho, wo]);
    let loss = |img: &Tensor, coords: &Tensor| -> Tensor {
        (bilinear_sample(img, coords).expect("sample") * &wt)
            .expect("mul")
            .sum_all()
            .expect("sum")
    };
    let iv = Var::from_tensor(&t(&img, &[b, c, h, w])).expect("var");
    let cv = Var::from_tensor(&t(&coords, &[b, ho, wo, 2])).expect("var");
    let l = loss(iv.as_tensor(), cv.as_tensor());
    let grads = l.backward().expect("backward");
    let gi = values(grads.get(iv.as_tensor()).expect("image grad"));
    let gc = values(grads.get(cv.as_tensor()).expect("coord grad"));
    let scalar = |x: &Tensor| x.to_scalar::<f64>().expect("scalar");
    check("image", &img, &gi, |v| {
        scalar(&loss(&t(v, &[b, c, h, w]), &t(&coords, &[b, ho, wo, 2])))
    });
    check("coords", &coords, &gc, |v| {
        scalar(&loss(&t(&img, &[b, c, h, w]), &t(v, &[b, ho, wo, 2])))
    });
}

#[test]
fn sampler_forward_is_bilinear_and_clamps_at_the_border() {
    let (h, w) = (3, 4);
    let img: Vec<f64> = (0..h * w).map(|i| (i * i) as f64 * 0.1).collect();
    let at = |x: usize, y: usize| img[y * w + x];
    let coords = [1.25, 0.5, 0.0, 0.0, 2.0, 1.0, -3.0, 1.5, 2.7, 9.0];
    let out = values(
        &bilinear_sample(&t(&img, &[1, 1, h, w]), &t(&coords, &[1, 1, 5, 2])).expect("sample"),
    );
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let expect = [
        lerp(
            lerp(at(1, 0), at(2, 0), 0.25),
            lerp(at(1, 1), at(2, 1), 0.25),
            0.5,
        ),
        at(0, 0),
        at(2, 1),
        lerp(at(0, 1), at(0, 2), 0.5),
        lerp(at(2, 2), at(3, 2), 0.7),
    ];
    for (o, e) in out.iter().zip(expect) {
        assert!((o - e).abs() < 1e-12, "{o} vs {e}");
    }
}

#[test]
fn photometric_loss_gradient_and_values() {
    let (b, c, h, w) = (1, 3, 6, 7);
    let mut rng = Lcg(11);
    let x = rng.vec(b * c * h * w, 0.0, 1.0);
    let y = rng.vec(b * c * h * w, 0.0, 1.0);
    let yt = t(&y, &[b, c, h, w]);
    let loss = |x: &Tensor| {
        photometric(x, &yt)
            .expect("photo")
            .mean_all()
            .expect("mean")
    };
    let xv = Var::from_tensor(&t(&x, &[b, c, h, w])).expect("var");
    let g = loss(xv.as_tensor()).backward().expect("backward");
    let gx = values(g.get(xv.as_tensor()).expect("grad"));
    check("photometric", &x, &gx, |v| {
        loss(&t(v, &[b, c, h, w])).to_scalar::<f64>().expect("s")
    });

    // Reflection padding and the 3×3 box against direct loops.
    let pad = values(&reflect_pad1(&t(&x, &[b, c, h, w])).expect("pad"));
    let idx = |k: usize, yy: usize, xx: usize| x[(k * h + yy) * w + xx];
    let refl = |i: isize, n: usize| {
        if i < 0 {
            1
        } else if i as usize >= n {
            n - 2
        } else {
            i as usize
        }
    };
    for k in 0..c {
        for yy in 0..h + 2 {
            for xx in 0..w + 2 {
                let v = pad[(k * (h + 2) + yy) * (w + 2) + xx];
                assert_eq!(
                    v,
                    idx(k, refl(yy as isize - 1, h), refl(xx as isize - 1, w))
                );
            }
        }
    }
    let boxed = values(&box3(&reflect_pad1(&t(&x, &[b, c, h, w])).expect("pad")).expect("box"));
    let mean3 = |k: usize, yy: usize, xx: usize| {
        let mut s = 0.0;
        for dy in -1..=1isize {
            for dx in -1..=1isize {
                s += idx(k, refl(yy as isize + dy, h), refl(xx as isize + dx, w));
            }
        }
        s / 9.0
    };
    for k in 0..c {
        for yy in 0..h {
            for xx in 0..w {
                assert!((boxed[(k * h + yy) * w + xx] - mean3(k, yy, xx)).abs() < 1e-12);
            }
        }
    }
    // SSIM of an image with itself is 1, so the loss is 0.
    let same = ssim_loss(&yt, &yt)
        .expect("ssim")
        .max_all()
        .expect("max")
        .to_scalar::<f64>()
        .expect("s");
    assert!(same.abs() < 1e-9, "{same}");
}

#[test]
fn pixel_shuffles_invert_each_other_and_match_pytorch_layout() {
    use metriscope_depthnet::layers::{disp_to_depth, pixel_shuffle, pixel_unshuffle};
    let (b, c, h, w, r) = (2, 3, 8, 12, 4);
    let x: Vec<f64> = (0..b * c * h * w).map(|i| i as f64).collect();
    let xt = t(&x, &[b, c, h, w]);
    let down = pixel_unshuffle(&xt, r).expect("unshuffle");
    assert_eq!(down.dims(), &[b, c * r * r, h / r, w / r]);
    // PyTorch layout: out[b, c·r² + i·r + j, y, x] = in[b, c, y·r + i, x·r + j].
    let d = values(&down);
    let (hh, ww) = (h / r, w / r);
    for (bi, ci, i, j, y, xx) in [(1, 2, 3, 1, 1, 2), (0, 0, 0, 0, 0, 0), (0, 1, 2, 3, 1, 0)] {
        let o = ((bi * c * r * r + ci * r * r + i * r + j) * hh + y) * ww + xx;
        let src = ((bi * c + ci) * h + y * r + i) * w + xx * r + j;
        assert_eq!(d[o], x[src]);
    }
    let back = pixel_shuffle(&down, r).expect("shuffle");
    assert_eq!(values(&back), x);
    let depth = values(&disp_to_depth(&t(&[0.0, 1.0, 0.5], &[3]), 0.1, 150.0).expect("depth"));
    assert!((depth[0] - 150.0).abs() < 1e-9 && (depth[1] - 0.1).abs() < 1e-12);
}

#[test]
fn automask_prefers_the_better_of_warped_and_identity() {
    use metriscope_depthnet::losses::min_reprojection_automask;
    let (b, c, h, w) = (1, 3, 6, 8);
    let mut rng = Lcg(5);
    let target = t(&rng.vec(b * c * h * w, 0.0, 1.0), &[b, c, h, w]);
    let other = t(&rng.vec(b * c * h * w, 0.0, 1.0), &[b, c, h, w]);
    // A perfect warp: loss 0, every pixel kept.
    let (loss, kept) = min_reprojection_automask(
        &target,
        std::slice::from_ref(&target),
        std::slice::from_ref(&other),
    )
    .expect("loss");
    assert!(loss.to_scalar::<f64>().expect("s").abs() < 1e-9);
    assert_eq!(kept.to_scalar::<f64>().expect("s"), 1.0);
    // A source identical to the target (camera still) masks every pixel out.
    let (_, kept) = min_reprojection_automask(
        &target,
        std::slice::from_ref(&other),
        std::slice::from_ref(&target),
    )
    .expect("loss");
    assert_eq!(kept.to_scalar::<f64>().expect("s"), 0.0);
}

#[test]
fn bilinear_upsampling_matches_pixel_centre_interpolation() {
    use metriscope_depthnet::layers::upsample_bilinear;
    let x = t(&[0.0, 1.0, 2.0, 3.0], &[1, 1, 2, 2]);
    let y = values(&upsample_bilinear(&x, 2).expect("up"));
    // Row 0 of a 2×2 → 4×4 resize (OpenCV INTER_LINEAR): 0, 0.25, 0.75, 1.
    assert_eq!(&y[..4], &[0.0, 0.25, 0.75, 1.0]);
    // Row 1 samples y = 0.25: 0.5, 0.75, 1.25, 1.5.
    assert_eq!(&y[4..8], &[0.5, 0.75, 1.25, 1.5]);
}
