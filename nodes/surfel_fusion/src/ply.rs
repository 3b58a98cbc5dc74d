//! The surfel map as a binary little-endian PLY point cloud: x y z, nx ny nz (float),
//! red green blue (uchar), radius and confidence (float). Open3D, MeshLab and
//! CloudCompare read the points, normals and colours; the two extra properties are kept
//! by readers that keep custom properties (plyfile, CloudCompare).

use std::io::Write;

use crate::map::Surfel;

/// Writes the surfels (or those for which the caller filtered) to `out`.
pub fn write_surfels<W: Write>(
    out: &mut W,
    surfels: &[Surfel],
    comment: &str,
) -> std::io::Result<()> {
    let comment = comment.replace(['\n', '\r'], " ");
    write!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property float radius\nproperty float confidence\nend_header\n",
        surfels.len()
    )?;
    let mut buf = Vec::with_capacity(surfels.len() * 35);
    for s in surfels {
        for v in [
            s.position.x,
            s.position.y,
            s.position.z,
            s.normal.x,
            s.normal.y,
            s.normal.z,
        ] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&s.color);
        buf.extend_from_slice(&s.radius.to_le_bytes());
        buf.extend_from_slice(&s.confidence.to_le_bytes());
    }
    out.write_all(&buf)
}
