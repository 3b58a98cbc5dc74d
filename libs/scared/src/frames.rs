//! `frame_dataNNNNNN.json`: per-frame calibration, `camera-pose` (the keyframe camera's
//! points in the current camera, mm: T_{cam_i ← kf}) and `timestamp` (µs since the epoch).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::{ScaredError, index_of};

#[derive(Debug, Deserialize)]
struct RawCalibration {
    #[serde(rename = "KL")]
    kl: Option<Vec<Vec<f64>>>,
    #[serde(rename = "DL")]
    dl: Option<Vec<Vec<f64>>>,
}

#[derive(Debug, Deserialize)]
struct RawFrame {
    #[serde(rename = "camera-calibration")]
    calibration: Option<RawCalibration>,
    #[serde(rename = "camera-pose")]
    pose: Vec<Vec<f64>>,
    timestamp: i64,
}

/// One frame's metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameData {
    pub index: usize,
    /// Stamp, ns since the epoch (from the µs timestamp).
    pub stamp_ns: i64,
    /// The current camera in the keyframe camera frame, metres (the inverse of
    /// `camera-pose`, converted from mm).
    pub camera_in_keyframe: Isometry3<f64>,
    /// KL (row major) and DL if the file has them.
    pub k_left: Option<[f64; 9]>,
    pub d_left: Option<Vec<f64>>,
}

/// Parses one JSON document.
pub fn parse(name: &str, index: usize, bytes: &[u8]) -> Result<FrameData, String> {
    let raw: RawFrame = serde_json::from_slice(bytes).map_err(|e| format!("{name}: {e}"))?;
    if raw.pose.len() != 4 || raw.pose.iter().any(|r| r.len() != 4) {
        return Err(format!("{name}: camera-pose is not 4x4"));
    }
    if raw.pose.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format!("{name}: camera-pose has a non-finite value"));
    }
    let p = &raw.pose;
    let r = Matrix3::new(
        p[0][0], p[0][1], p[0][2], p[1][0], p[1][1], p[1][2], p[2][0], p[2][1], p[2][2],
    );
    // Kinematic poses are not exactly orthonormal: take the nearest rotation (U Vᵀ of the
    // SVD, with the sign fixed so it is a rotation, not a reflection).
    let svd = r.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(format!("{name}: camera-pose rotation is degenerate"));
    };
    let mut fix = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        fix[(2, 2)] = -1.0;
    }
    let rot = Rotation3::from_matrix_unchecked(u * fix * v_t);
    if (rot.matrix() - r).norm() > 1e-3 {
        return Err(format!(
            "{name}: camera-pose rotation is not a rotation (off by {:.2e})",
            (rot.matrix() - r).norm()
        ));
    }
    let t_mm = Vector3::new(p[0][3], p[1][3], p[2][3]);
    let kf_to_cam = Isometry3::from_parts(
        Translation3::from(t_mm * 1e-3),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    if raw.timestamp <= 0 || raw.timestamp > i64::MAX / 1000 {
        return Err(format!(
            "{name}: timestamp {} is not microseconds since the epoch",
            raw.timestamp
        ));
    }
    let (mut k_left, mut d_left) = (None, None);
    if let Some(c) = raw.calibration {
        if let Some(kl) = c.kl
            && kl.len() == 3
            && kl.iter().all(|r| r.len() == 3)
        {
            let mut k = [0.0; 9];
            for (i, v) in kl.iter().flatten().enumerate() {
                k[i] = *v;
            }
            k_left = Some(k);
        }
        d_left = c.dl.map(|d| d.into_iter().flatten().collect());
    }
    Ok(FrameData {
        index,
        stamp_ns: raw.timestamp * 1000,
        camera_in_keyframe: kf_to_cam.inverse(),
        k_left,
        d_left,
    })
}

/// All frame JSONs of a keyframe (they are small), from `frame_data.tar.gz` or an
/// extracted folder. Files that do not parse are returned as errors by index, not fatal.
pub fn read_all(path: &Path) -> Result<(BTreeMap<usize, FrameData>, Vec<String>), ScaredError> {
    let mut ok = BTreeMap::new();
    let mut bad = Vec::new();
    let mut take = |name: &str, bytes: &[u8]| {
        let Some(index) = index_of(name) else {
            return;
        };
        match parse(name, index, bytes) {
            Ok(f) => {
                ok.insert(index, f);
            }
            Err(e) => bad.push(e),
        }
    };
    if path.is_dir() {
        let mut names: Vec<_> = std::fs::read_dir(path)
            .map_err(|e| ScaredError::io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        names.sort();
        for p in names {
            let bytes = std::fs::read(&p).map_err(|e| ScaredError::io(&p, e))?;
            take(
                &p.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                &bytes,
            );
        }
    } else {
        let file = std::fs::File::open(path).map_err(|e| ScaredError::io(path, e))?;
        let mut archive = tar::Archive::new(flate2::read::GzDecoder::new(file));
        let entries = archive.entries().map_err(|e| ScaredError::io(path, e))?;
        for entry in entries {
            let mut entry =
                entry.map_err(|e| ScaredError::format(path, format!("damaged archive: {e}")))?;
            let name = entry
                .path()
                .map(|p| p.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !name.ends_with(".json") {
                continue;
            }
            let mut bytes = Vec::new();
            entry
                .read_to_end(&mut bytes)
                .map_err(|e| ScaredError::format(path, format!("{name}: {e}")))?;
            take(&name, &bytes);
        }
    }
    Ok((ok, bad))
}
