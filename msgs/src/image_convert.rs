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
                        f64::from(m) * 1000.0
                    } else {
                        f64::NAN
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
                    out.push(if mm == 0 { f64::NAN } else { f64::from(mm) });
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
