//! Binary little-endian PLY of a triangle mesh or point cloud (x y z [nx ny nz]),
//! readable by MeshLab, Open3D, CloudCompare and trimesh.

use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;

use nalgebra::{Point3, Vector3};

/// Why a PLY file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Format { path: String, reason: String },
}

/// Writes vertices (with normals when given) and triangles (may be empty).
pub fn write(
    path: &Path,
    vertices: &[Point3<f64>],
    normals: Option<&[Vector3<f64>]>,
    triangles: &[[u32; 3]],
) -> Result<(), PlyError> {
    let io = |source| PlyError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = BufWriter::new(file);
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment metriscope (metres, robot base frame)\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        vertices.len()
    );
    if normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
        triangles.len()
    ));
    w.write_all(header.as_bytes()).map_err(io)?;
    for (i, v) in vertices.iter().enumerate() {
        for c in [v.x, v.y, v.z] {
            w.write_all(&(c as f32).to_le_bytes()).map_err(io)?;
        }
        if let Some(n) = normals {
            for c in [n[i].x, n[i].y, n[i].z] {
                w.write_all(&(c as f32).to_le_bytes()).map_err(io)?;
            }
        }
    }
    for t in triangles {
        w.write_all(&[3u8]).map_err(io)?;
        for i in t {
            w.write_all(&i.to_le_bytes()).map_err(io)?;
        }
    }
    w.flush().map_err(io)
}

/// A property: (type, name, list count and item types).
type Property = (String, String, Option<(String, String)>);
/// An element: (name, count, properties).
type Element = (String, usize, Vec<Property>);

/// A mesh or cloud read back: vertices and triangles.
#[derive(Debug, Clone, Default)]
pub struct PlyData {
    pub vertices: Vec<Point3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

/// Reads an ASCII or binary-little-endian PLY with float/double x, y, z (other vertex
/// properties skipped) and optional triangle faces.
pub fn read(path: &Path) -> Result<PlyData, PlyError> {
    let p = path.display().to_string();
    let io = |source| PlyError::Io {
        path: p.clone(),
        source,
    };
    let fmt = |reason: String| PlyError::Format {
        path: p.clone(),
        reason,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut r = BufReader::new(file);
    let mut line = String::new();
    let mut header = Vec::new();
    loop {
        line.clear();
        if r.read_line(&mut line).map_err(io)? == 0 {
            return Err(fmt("no end_header".into()));
        }
        let l = line.trim().to_owned();
        if l == "end_header" {
            break;
        }
        header.push(l);
    }
    if header.first().map(String::as_str) != Some("ply") {
        return Err(fmt("not a PLY file".into()));
    }
    let binary = header
        .iter()
        .any(|l| l == "format binary_little_endian 1.0");
    let ascii = header.iter().any(|l| l == "format ascii 1.0");
    if !binary && !ascii {
        return Err(fmt(
            "only ascii and binary_little_endian PLY are supported".into()
        ));
    }
    // Elements with their properties: (name, count, [(type, name, list types)]).
    let mut elements: Vec<Element> = Vec::new();
    for l in &header {
        let t: Vec<&str> = l.split_whitespace().collect();
        match t.as_slice() {
            ["element", name, count] => elements.push((
                name.to_string(),
                count
                    .parse()
                    .map_err(|_| fmt(format!("bad element count in `{l}`")))?,
                Vec::new(),
            )),
            ["property", "list", ct, it, name] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| fmt("property before element".into()))?;
                e.2.push((
                    "list".into(),
                    name.to_string(),
                    Some((ct.to_string(), it.to_string())),
                ));
            }
            ["property", ty, name] => {
                let e = elements
                    .last_mut()
                    .ok_or_else(|| fmt("property before element".into()))?;
                e.2.push((ty.to_string(), name.to_string(), None));
            }
            _ => {}
        }
    }
    let size = |ty: &str| -> Result<usize, PlyError> {
        Ok(match ty {
            "char" | "uchar" | "int8" | "uint8" => 1,
            "short" | "ushort" | "int16" | "uint16" => 2,
            "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
            "double" | "float64" => 8,
            other => return Err(fmt(format!("unknown property type `{other}`"))),
        })
    };
    let read_scalar = |r: &mut dyn Read, ty: &str| -> Result<f64, PlyError> {
        let n = size(ty)?;
        let mut b = [0u8; 8];
        r.read_exact(&mut b[..n]).map_err(|e| PlyError::Io {
            path: p.clone(),
            source: e,
        })?;
        Ok(match ty {
            "char" | "int8" => f64::from(b[0] as i8),
            "uchar" | "uint8" => f64::from(b[0]),
            "short" | "int16" => f64::from(i16::from_le_bytes([b[0], b[1]])),
            "ushort" | "uint16" => f64::from(u16::from_le_bytes([b[0], b[1]])),
            "int" | "int32" => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            "uint" | "uint32" => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            "float" | "float32" => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            _ => f64::from_le_bytes(b),
        })
    };
    let mut data = PlyData::default();
    let mut tokens: Vec<String> = Vec::new();
    if ascii {
        let mut rest = String::new();
        r.read_to_string(&mut rest).map_err(io)?;
        tokens = rest.split_whitespace().rev().map(str::to_owned).collect();
    }
    let next_ascii = |tokens: &mut Vec<String>| -> Result<f64, PlyError> {
        tokens
            .pop()
            .ok_or_else(|| fmt("file ends early".into()))?
            .parse::<f64>()
            .map_err(|_| fmt("bad number".into()))
    };
    for (name, count, props) in &elements {
        for _ in 0..*count {
            let mut xyz = [f64::NAN; 3];
            for (ty, pname, list) in props {
                if let Some((ct, it)) = list {
                    let n = if ascii {
                        next_ascii(&mut tokens)?
                    } else {
                        read_scalar(&mut r, ct)?
                    } as usize;
                    let mut idx = Vec::with_capacity(n);
                    for _ in 0..n {
                        idx.push(if ascii {
                            next_ascii(&mut tokens)?
                        } else {
                            read_scalar(&mut r, it)?
                        } as u32);
                    }
                    if name == "face" {
                        // Fan-triangulate polygons.
                        for k in 1..idx.len().saturating_sub(1) {
                            data.triangles.push([idx[0], idx[k], idx[k + 1]]);
                        }
                    }
                } else {
                    let v = if ascii {
                        next_ascii(&mut tokens)?
                    } else {
                        read_scalar(&mut r, ty)?
                    };
                    if name == "vertex" {
                        match pname.as_str() {
                            "x" => xyz[0] = v,
                            "y" => xyz[1] = v,
                            "z" => xyz[2] = v,
                            _ => {}
                        }
                    }
                }
            }
            if name == "vertex" {
                data.vertices.push(Point3::new(xyz[0], xyz[1], xyz[2]));
            }
        }
    }
    if data.vertices.iter().any(|v| v.x.is_nan()) {
        return Err(fmt("vertices lack x, y or z".into()));
    }
    let n = data.vertices.len() as u32;
    if data.triangles.iter().any(|t| t.iter().any(|&i| i >= n)) {
        return Err(fmt("a face refers to a vertex that does not exist".into()));
    }
    Ok(data)
}
