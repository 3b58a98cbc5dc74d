//! Checked views of `sensor_msgs/Image` and `PointCloud2` payloads: the conversion is where
//! bad input is caught, with an error naming the field and the value.

use crate::sensor_msgs::{Image, PointCloud2, PointField};

/// Why a message's payload cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PayloadError {
    #[error("image encoding `{got}` is not supported here (expected {expected})")]
    Encoding { got: String, expected: &'static str },
    #[error("image {width}x{height}: step {step} is smaller than width × {bytes_per_pixel} bytes")]
    Step {
        width: u32,
        height: u32,
        step: u32,
        bytes_per_pixel: u32,
    },
    #[error("image {width}x{height} with step {step} needs {need} data bytes, has {have}")]
    DataLength {
        width: u32,
        height: u32,
        step: u32,
        need: usize,
        have: usize,
    },
    #[error("image is empty ({width}x{height})")]
    Empty { width: u32, height: u32 },
    #[error("point cloud has no FLOAT32 field `{0}`")]
    MissingField(&'static str),
    #[error("point cloud: {0}")]
    Cloud(String),
    #[error("pose: {0}")]
    Pose(String),
    #[error(
        "sizes disagree: camera_info {}x{}, image {}x{}, depth {}x{}",
        camera.0, camera.1, image.0, image.1, depth.0, depth.1
    )]
    Sizes {
        camera: (u32, u32),
        image: (u32, u32),
        depth: (u32, u32),
    },
}

/// That an image and its depth are both the camera's size (`camera`: camera_info's width
/// and height): a pixel of one is then the same pixel of the other.
pub fn same_size(camera: (u32, u32), image: &Image, depth: &Image) -> Result<(), PayloadError> {
    let (i, d) = ((image.width, image.height), (depth.width, depth.height));
    if i == camera && d == camera {
        Ok(())
    } else {
        Err(PayloadError::Sizes {
            camera,
            image: i,
            depth: d,
        })
    }
}

fn check(img: &Image, bpp: u32) -> Result<(), PayloadError> {
    if img.width == 0 || img.height == 0 {
        return Err(PayloadError::Empty {
            width: img.width,
            height: img.height,
        });
    }
    if u64::from(img.step) < u64::from(img.width) * u64::from(bpp) {
        return Err(PayloadError::Step {
            width: img.width,
            height: img.height,
            step: img.step,
            bytes_per_pixel: bpp,
        });
    }
    let need = img.step as usize * img.height as usize;
    if img.data.len() < need {
        return Err(PayloadError::DataLength {
            width: img.width,
            height: img.height,
            step: img.step,
            need,
            have: img.data.len(),
        });
    }
    Ok(())
}

/// A depth image (REP 118: `32FC1` metres or `16UC1` millimetres; NaN, ±inf and 0 are
/// invalid) as millimetres, row major, invalid = NaN.
pub fn depth_mm(img: &Image) -> Result<Vec<f64>, PayloadError> {
    depth_values(img, |m| f64::from(m) * 1000.0, f64::from, f64::NAN)
}

/// A depth image in its own unit, row major, invalid = NaN: `32FC1` as stored (metres,
/// or a relative depth's unit), `16UC1` millimetres as metres. What a core that works in
/// the depth's unit takes (the same checks and encodings as [`depth_mm`]).
pub fn depth_f32(img: &Image) -> Result<Vec<f32>, PayloadError> {
    depth_values(img, |m| m, |mm| (f64::from(mm) / 1000.0) as f32, f32::NAN)
}

/// The valid pixels of a depth image through `from_f32` (`32FC1`) or `from_u16`
/// (`16UC1`), the invalid ones as `invalid`.
fn depth_values<T>(
    img: &Image,
    from_f32: impl Fn(f32) -> T,
    from_u16: impl Fn(u16) -> T,
    invalid: T,
) -> Result<Vec<T>, PayloadError>
where
    T: Copy,
{
    let (w, h) = (img.width as usize, img.height as usize);
    let mut out = Vec::with_capacity(w * h);
    match img.encoding.as_str() {
        "32FC1" => {
            check(img, 4)?;
            for v in 0..h {
                let row = &img.data[v * img.step as usize..];
                for u in 0..w {
                    let b = [row[4 * u], row[4 * u + 1], row[4 * u + 2], row[4 * u + 3]];
                    let m = if img.is_bigendian != 0 {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    out.push(if m.is_finite() && m > 0.0 {
                        from_f32(m)
                    } else {
                        invalid
                    });
                }
            }
        }
        "16UC1" | "mono16" => {
            check(img, 2)?;
            for v in 0..h {
                let row = &img.data[v * img.step as usize..];
                for u in 0..w {
                    let b = [row[2 * u], row[2 * u + 1]];
                    let mm = if img.is_bigendian != 0 {
                        u16::from_be_bytes(b)
                    } else {
                        u16::from_le_bytes(b)
                    };
                    out.push(if mm == 0 { invalid } else { from_u16(mm) });
                }
            }
        }
        other => {
            return Err(PayloadError::Encoding {
                got: other.to_owned(),
                expected: "32FC1 (m) or 16UC1 (mm)",
            });
        }
    }
    Ok(out)
}

/// A colour image (`rgb8`, `bgr8`, `rgba8`, `bgra8` or `mono8`) as tightly packed rgb8,
/// row major.
pub fn rgb8(img: &Image) -> Result<Vec<u8>, PayloadError> {
    // (bytes per pixel, index of r, g, b within a pixel)
    let (bpp, idx) = match img.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" => (1, [0, 0, 0]),
        other => {
            return Err(PayloadError::Encoding {
                got: other.to_owned(),
                expected: "rgb8, bgr8, rgba8, bgra8 or mono8",
            });
        }
    };
    check(img, bpp)?;
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let mut out = Vec::with_capacity(3 * w * h);
    for v in 0..h {
        let row = &img.data[v * step..v * step + bpp as usize * w];
        for p in row.chunks_exact(bpp as usize) {
            out.extend(idx.iter().map(|&i| p[i]));
        }
    }
    Ok(out)
}

/// A `32FC1` image (little endian, tightly packed) of `width × height` values.
pub fn float_image(
    header: crate::std_msgs::Header,
    width: u32,
    height: u32,
    values: &[f32],
) -> Image {
    Image {
        header,
        height,
        width,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: 4 * width,
        data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
    }
}

/// The x, y, z of every finite point of a cloud (FLOAT32 fields, any point layout).
pub fn cloud_xyz(cloud: &PointCloud2) -> Result<Vec<[f64; 3]>, PayloadError> {
    let field = |name: &'static str| -> Result<usize, PayloadError> {
        cloud
            .fields
            .iter()
            .find(|f| f.name == name && f.datatype == PointField::FLOAT32)
            .map(|f| f.offset as usize)
            .ok_or(PayloadError::MissingField(name))
    };
    let (ox, oy, oz) = (field("x")?, field("y")?, field("z")?);
    let step = cloud.point_step as usize;
    if step < 12 || ox.max(oy).max(oz) + 4 > step {
        return Err(PayloadError::Cloud(format!(
            "point_step {step} does not hold fields at offsets {ox}, {oy}, {oz}"
        )));
    }
    let n = cloud.width as usize * cloud.height as usize;
    let row = cloud.row_step as usize;
    if cloud.height > 1 && row < cloud.width as usize * step {
        return Err(PayloadError::Cloud(format!(
            "row_step {row} < width × point_step"
        )));
    }
    let need = if cloud.height > 1 {
        row * (cloud.height as usize - 1) + cloud.width as usize * step
    } else {
        n * step
    };
    if cloud.data.len() < need {
        return Err(PayloadError::Cloud(format!(
            "{n} points need {need} data bytes, have {}",
            cloud.data.len()
        )));
    }
    let read = |at: usize| {
        let b = [
            cloud.data[at],
            cloud.data[at + 1],
            cloud.data[at + 2],
            cloud.data[at + 3],
        ];
        f64::from(if cloud.is_bigendian {
            f32::from_be_bytes(b)
        } else {
            f32::from_le_bytes(b)
        })
    };
    // Unordered clouds (height 1) may leave row_step unset; rows are then contiguous.
    let row = if cloud.height > 1 {
        row
    } else {
        cloud.width as usize * step
    };
    let mut out = Vec::with_capacity(n);
    for r in 0..cloud.height as usize {
        for c in 0..cloud.width as usize {
            let base = r * row + c * step;
            let p = [read(base + ox), read(base + oy), read(base + oz)];
            if p.iter().all(|v| v.is_finite()) {
                out.push(p);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mono16(width: u32, height: u32, mm: &[u16], big_endian: bool) -> Image {
        Image {
            header: Default::default(),
            height,
            width,
            encoding: "16UC1".into(),
            is_bigendian: u8::from(big_endian),
            step: 2 * width,
            data: mm
                .iter()
                .flat_map(|v| {
                    if big_endian {
                        v.to_be_bytes()
                    } else {
                        v.to_le_bytes()
                    }
                })
                .collect(),
        }
    }

    #[test]
    fn depth_in_its_own_unit_keeps_32fc1_values_and_reads_16uc1_as_metres() {
        // A relative depth (no unit) keeps its values bit for bit; invalid ones are NaN.
        let values = [
            0.125f32,
            3.7,
            1e-7,
            0.0,
            -1.0,
            f32::INFINITY,
            f32::NAN,
            65.5,
        ];
        let img = float_image(Default::default(), 4, 2, &values);
        let got = depth_f32(&img).expect("32FC1");
        for (g, v) in got.iter().zip(values) {
            if v.is_finite() && v > 0.0 {
                assert_eq!(g.to_bits(), v.to_bits(), "{v}");
            } else {
                assert!(g.is_nan(), "{v} → {g}");
            }
        }
        // 16UC1 millimetres in either byte order, 0 invalid.
        for big in [false, true] {
            let got = depth_f32(&mono16(3, 1, &[1500, 0, 65535], big)).expect("16UC1");
            assert_eq!(got[0], 1.5);
            assert!(got[1].is_nan());
            assert_eq!(got[2], 65.535);
        }
        // The millimetre reading of the same images agrees.
        let mm = depth_mm(&mono16(3, 1, &[1500, 0, 65535], false)).expect("16UC1");
        assert_eq!((mm[0], mm[2]), (1500.0, 65535.0));
        // Wrong encodings and short payloads are named.
        let mut rgb = img.clone();
        rgb.encoding = "rgb8".into();
        assert!(matches!(
            depth_f32(&rgb),
            Err(PayloadError::Encoding { .. })
        ));
        let mut short = img.clone();
        short.data.truncate(20);
        assert!(matches!(
            depth_f32(&short),
            Err(PayloadError::DataLength {
                need: 32,
                have: 20,
                ..
            })
        ));
    }

    #[test]
    fn an_image_and_its_depth_must_both_be_the_cameras_size() {
        let depth = float_image(Default::default(), 4, 2, &[1.0; 8]);
        let image = mono16(4, 2, &[1; 8], false);
        assert_eq!(same_size((4, 2), &image, &depth), Ok(()));
        let small = float_image(Default::default(), 2, 2, &[1.0; 4]);
        let err = same_size((4, 2), &image, &small).expect_err("a smaller depth");
        assert_eq!(
            err.to_string(),
            "sizes disagree: camera_info 4x2, image 4x2, depth 2x2"
        );
        assert!(
            same_size((4, 3), &image, &depth).is_err(),
            "camera_info differs"
        );
    }
}
