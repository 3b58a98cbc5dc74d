//! `/surfel_cloud`'s point layout (PCL `PointSurfel`'s fields, packed): 36 bytes a point,
//! little-endian.
//!
//! | field | offset | type |
//! |---|---|---|
//! | x, y, z | 0, 4, 8 | FLOAT32 (m, map frame) |
//! | normal_x, normal_y, normal_z | 12, 16, 20 | FLOAT32 (unit) |
//! | rgba | 24 | UINT32, PCL's packing: `a << 24 | r << 16 | g << 8 | b` |
//! | radius | 28 | FLOAT32 (m) |
//! | confidence | 32 | FLOAT32 |
//!
//! PCL itself pads `PointSurfel` to 48 bytes (x y z _ n n n _ rgba radius confidence
//! curvature); readers that go by the field offsets, as PointCloud2 readers must, read
//! either.

use crate::image_convert::PayloadError;
use crate::sensor_msgs::{PointCloud2, PointField};
use crate::std_msgs::Header;

/// One surfel as it travels on `/surfel_cloud`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfelPoint {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    /// Red, green, blue, alpha.
    pub rgba: [u8; 4],
    pub radius: f32,
    pub confidence: f32,
}

/// Bytes per point.
pub const POINT_STEP: u32 = 36;

fn fields() -> Vec<PointField> {
    let f = |name: &str, offset| PointField::new(name, offset, PointField::FLOAT32);
    vec![
        f("x", 0),
        f("y", 4),
        f("z", 8),
        f("normal_x", 12),
        f("normal_y", 16),
        f("normal_z", 20),
        PointField::new("rgba", 24, PointField::UINT32),
        f("radius", 28),
        f("confidence", 32),
    ]
}

/// An unordered cloud (height 1) of the points.
pub fn to_cloud(header: Header, points: &[SurfelPoint]) -> PointCloud2 {
    let mut data = Vec::with_capacity(points.len() * POINT_STEP as usize);
    let mut dense = true;
    for p in points {
        for v in p.position.iter().chain(&p.normal) {
            dense &= v.is_finite();
            data.extend_from_slice(&v.to_le_bytes());
        }
        let [r, g, b, a] = p.rgba;
        let packed =
            (u32::from(a) << 24) | (u32::from(r) << 16) | (u32::from(g) << 8) | u32::from(b);
        data.extend_from_slice(&packed.to_le_bytes());
        data.extend_from_slice(&p.radius.to_le_bytes());
        data.extend_from_slice(&p.confidence.to_le_bytes());
    }
    PointCloud2 {
        header,
        height: 1,
        width: points.len() as u32,
        fields: fields(),
        is_bigendian: false,
        point_step: POINT_STEP,
        row_step: POINT_STEP * points.len() as u32,
        data,
        is_dense: dense,
    }
}

/// The surfels of a cloud with this layout's fields at any offsets (our 36-byte layout or
/// PCL's padded 48-byte one).
pub fn from_cloud(cloud: &PointCloud2) -> Result<Vec<SurfelPoint>, PayloadError> {
    if cloud.is_bigendian {
        return Err(PayloadError::Cloud(
            "big-endian clouds are not supported".into(),
        ));
    }
    let field = |name: &'static str, datatype: u8| -> Result<usize, PayloadError> {
        cloud
            .fields
            .iter()
            .find(|f| f.name == name && f.datatype == datatype)
            .map(|f| f.offset as usize)
            .ok_or(PayloadError::MissingField(name))
    };
    let names = [
        "x",
        "y",
        "z",
        "normal_x",
        "normal_y",
        "normal_z",
        "radius",
        "confidence",
    ];
    let mut offsets = [0usize; 8];
    for (o, n) in offsets.iter_mut().zip(names) {
        *o = field(n, PointField::FLOAT32)?;
    }
    let rgba = field("rgba", PointField::UINT32)?;
    let step = cloud.point_step as usize;
    if offsets.iter().chain([&rgba]).any(|&o| o + 4 > step) {
        return Err(PayloadError::Cloud(format!(
            "point_step {step} is too small for the surfel fields' offsets"
        )));
    }
    let n = cloud.width as usize * cloud.height as usize;
    let row = cloud.row_step as usize;
    let width = cloud.width as usize;
    if cloud.height > 1 && row < width * step {
        return Err(PayloadError::Cloud(format!(
            "row_step {row} < width × point_step"
        )));
    }
    let need = if cloud.height > 1 {
        row * (cloud.height as usize - 1) + width * step
    } else {
        n * step
    };
    if cloud.data.len() < need {
        return Err(PayloadError::Cloud(format!(
            "{n} points need {need} data bytes, have {}",
            cloud.data.len()
        )));
    }
    let word = |at: usize| {
        [
            cloud.data[at],
            cloud.data[at + 1],
            cloud.data[at + 2],
            cloud.data[at + 3],
        ]
    };
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let base = if cloud.height > 1 {
            (k / width) * row + (k % width) * step
        } else {
            k * step
        };
        let f = |i: usize| f32::from_le_bytes(word(base + offsets[i]));
        let packed = u32::from_le_bytes(word(base + rgba));
        out.push(SurfelPoint {
            position: [f(0), f(1), f(2)],
            normal: [f(3), f(4), f(5)],
            rgba: [
                (packed >> 16) as u8,
                (packed >> 8) as u8,
                packed as u8,
                (packed >> 24) as u8,
            ],
            radius: f(6),
            confidence: f(7),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_pcl_packing() {
        let p = SurfelPoint {
            position: [0.01, -0.02, 0.05],
            normal: [0.0, 0.6, -0.8],
            rgba: [200, 100, 50, 255],
            radius: 3e-4,
            confidence: 12.5,
        };
        let cloud = to_cloud(Header::default(), &[p, p]);
        assert_eq!(cloud.data.len(), 72);
        assert_eq!(cloud.row_step, 72);
        // rgba at offset 24 reads as PCL's 0xAARRGGBB.
        let packed = u32::from_le_bytes([
            cloud.data[24],
            cloud.data[25],
            cloud.data[26],
            cloud.data[27],
        ]);
        assert_eq!(packed, 0xFFC8_6432);
        assert_eq!(from_cloud(&cloud).expect("read"), vec![p, p]);
        let xyz = crate::image_convert::cloud_xyz(&cloud).expect("xyz");
        assert_eq!(
            xyz[1],
            [f64::from(0.01f32), f64::from(-0.02f32), f64::from(0.05f32)]
        );
        let mut short = cloud.clone();
        short.data.truncate(50);
        assert!(from_cloud(&short).is_err());
        let mut no_radius = cloud;
        no_radius.fields.retain(|f| f.name != "radius");
        assert!(matches!(
            from_cloud(&no_radius),
            Err(PayloadError::MissingField("radius"))
        ));
    }
}
