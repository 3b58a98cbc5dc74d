//! Integer binning of the images a node works on, to go with [`Camera::binned`]: a node
//! that tracks or fuses at a coarser resolution than its input (1280×1024 endoscope
//! frames at 320×256) bins the image, the depth and the camera by the same factor, so
//! that binned pixel u covers input pixels factor·u … factor·u + factor − 1 and the
//! camera's centres stay consistent with the pixels. A partial block at the right or
//! bottom edge is dropped, as in [`Camera::binned`].
//!
//! [`Camera::binned`]: crate::Camera::binned

use crate::{Camera, CameraError};

/// How far a depth block's samples may spread (relative to its nearest) and still be
/// averaged: 3 % of the depth, the fusion's along-ray gate. A 4× block of a 1280-pixel
/// image spans 0.4 % of the depth laterally, so a surface tilted 80° still passes.
pub const DEPTH_AGREEMENT: f32 = 0.03;

/// The camera a node works with when it bins its input by `factor`: refused by name
/// unless the factor is 1 to 16 and at least 32×32 pixels are left (a pyramid of three
/// levels still has 8×8 at its coarsest).
pub fn working_camera(cam: &Camera, factor: u32) -> Result<Camera, CameraError> {
    let small = cam.binned(factor.max(1));
    if !(1..=16).contains(&factor) || small.width < 32 || small.height < 32 {
        return Err(CameraError::Binning {
            factor,
            width: small.width,
            height: small.height,
        });
    }
    Ok(small)
}

/// The binned size of a `width × height` image (partial edge blocks dropped).
pub fn binned_size(width: usize, height: usize, factor: usize) -> (usize, usize) {
    let f = factor.max(1);
    (width / f, height / f)
}

/// rgb8 (or any 3-channel 8-bit) image binned by block means, rounded to nearest.
/// `rgb` must hold `3 · width · height` bytes.
pub fn bin_rgb8(rgb: &[u8], width: usize, height: usize, factor: usize) -> Vec<u8> {
    assert_eq!(
        rgb.len(),
        3 * width * height,
        "rgb8 buffer of {width}x{height}"
    );
    let f = factor.max(1);
    if f == 1 {
        return rgb.to_vec();
    }
    let (w, h) = binned_size(width, height, f);
    let n = (f * f) as u32;
    let mut out = vec![0u8; 3 * w * h];
    let mut sums = vec![0u32; 3 * w];
    for by in 0..h {
        sums.iter_mut().for_each(|s| *s = 0);
        for y in by * f..(by + 1) * f {
            let row = &rgb[3 * y * width..3 * (y * width + w * f)];
            for (bx, block) in row.chunks_exact(3 * f).enumerate() {
                for px in block.chunks_exact(3) {
                    for c in 0..3 {
                        sums[3 * bx + c] += u32::from(px[c]);
                    }
                }
            }
        }
        for (o, &s) in out[3 * by * w..3 * (by + 1) * w].iter_mut().zip(&sums) {
            *o = ((s + n / 2) / n) as u8;
        }
    }
    out
}

/// Depth binned by block means over blocks whose samples are all valid (finite, > 0)
/// and agree within `agree` of their smallest value; any other block is NaN. A block
/// straddling an occlusion edge would otherwise invent a surface between the near and the
/// far side, and a half-valid block would move the surface towards its valid part.
/// `depth` must hold `width · height` values.
pub fn bin_depth(
    depth: &[f32],
    width: usize,
    height: usize,
    factor: usize,
    agree: f32,
) -> Vec<f32> {
    assert_eq!(
        depth.len(),
        width * height,
        "depth buffer of {width}x{height}"
    );
    let f = factor.max(1);
    if f == 1 {
        return depth.to_vec();
    }
    let (w, h) = binned_size(width, height, f);
    let n = (f * f) as f32;
    let mut out = vec![f32::NAN; w * h];
    for by in 0..h {
        for bx in 0..w {
            let (mut sum, mut lo, mut hi, mut ok) = (0f32, f32::INFINITY, 0f32, true);
            'block: for y in by * f..(by + 1) * f {
                for &d in &depth[y * width + bx * f..y * width + (bx + 1) * f] {
                    if !(d.is_finite() && d > 0.0) {
                        ok = false;
                        break 'block;
                    }
                    sum += d;
                    lo = lo.min(d);
                    hi = hi.max(d);
                }
            }
            if ok && hi - lo <= agree * lo {
                out[by * w + bx] = sum / n;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb_blocks_are_rounded_means_and_edges_are_dropped() {
        // 5×3 image, factor 2 → 2×1; channel c of pixel (x, y) = 10·x + y + 100·c.
        let (w, h) = (5, 3);
        let mut rgb = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    rgb[3 * (y * w + x) + c] = (10 * x + y + 100 * c) as u8;
                }
            }
        }
        let out = bin_rgb8(&rgb, w, h, 2);
        assert_eq!(binned_size(w, h, 2), (2, 1));
        // Block (0,0): x ∈ {0,1}, y ∈ {0,1}: mean 5.5 → 6 (round half up); block (1,0): 25.5 → 26.
        assert_eq!(out, vec![6, 106, 206, 26, 126, 226]);
        assert_eq!(bin_rgb8(&rgb, w, h, 1), rgb);
    }

    #[test]
    fn the_working_camera_is_the_binned_one_or_a_named_refusal() {
        let cam = Camera::pinhole(1280, 1024, 1050.0, 1048.0, 640.3, 511.2);
        assert_eq!(working_camera(&cam, 4), Ok(cam.binned(4)));
        assert_eq!(working_camera(&cam, 1), Ok(cam));
        for bad in [0, 17, 40] {
            let e = working_camera(&cam, bad).expect_err("refused").to_string();
            assert!(e.contains(&format!("binning {bad} ")), "{e}");
        }
        let small = Camera::pinhole(320, 256, 260.0, 260.0, 160.0, 128.0);
        assert!(working_camera(&small, 8).is_ok(), "40x32 is enough");
        assert!(working_camera(&small, 9).is_err(), "35x28 is not");
    }

    #[test]
    fn depth_blocks_need_every_sample_valid_and_in_agreement() {
        let (w, h) = (6, 2);
        #[rustfmt::skip]
        let depth = vec![
            1.0, 1.02, 2.0, 2.0, 1.0, f32::NAN,
            1.0, 1.02, 2.0, 3.0, 1.0, 1.0,
        ];
        let out = bin_depth(&depth, w, h, 2, 0.03);
        assert_eq!(out.len(), 3);
        assert!((out[0] - 1.01).abs() < 1e-6, "{}", out[0]);
        assert!(out[1].is_nan(), "an occlusion edge (2 vs 3) gives no depth");
        assert!(out[2].is_nan(), "a NaN sample gives no depth");
        let zero = vec![0.0, 1.0, 1.0, 1.0];
        assert!(bin_depth(&zero, 2, 2, 2, 0.03)[0].is_nan());
    }
}
