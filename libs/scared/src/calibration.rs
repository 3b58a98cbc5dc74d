//! `endoscope_calibration.yaml`: OpenCV FileStorage YAML with `!!opencv-matrix` entries
//! M1 D1 M2 D2 R T (left/right intrinsics and distortion, stereo extrinsics, mm).

use std::path::Path;

use serde_yaml::Value;

use crate::ScaredError;

/// A matrix in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

/// The stereo calibration of a keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Left camera matrix (3×3, row major) and distortion (k1 k2 p1 p2 k3).
    pub k_left: [f64; 9],
    pub d_left: Vec<f64>,
    pub k_right: Option<[f64; 9]>,
    pub d_right: Option<Vec<f64>>,
}

fn matrix(path: &Path, doc: &Value, key: &str) -> Result<Option<Matrix>, ScaredError> {
    let Some(v) = doc.get(key) else {
        return Ok(None);
    };
    let v = match v {
        Value::Tagged(t) => &t.value,
        other => other,
    };
    let err = |r: String| ScaredError::format(path, format!("{key}: {r}"));
    let rows = v
        .get("rows")
        .and_then(Value::as_u64)
        .ok_or_else(|| err("no `rows`".into()))? as usize;
    let cols = v
        .get("cols")
        .and_then(Value::as_u64)
        .ok_or_else(|| err("no `cols`".into()))? as usize;
    let data: Vec<f64> = v
        .get("data")
        .and_then(Value::as_sequence)
        .ok_or_else(|| err("no `data` list".into()))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| err(format!("non-numeric entry {x:?}")))
        })
        .collect::<Result<_, _>>()?;
    if data.len() != rows * cols {
        return Err(err(format!("{rows}x{cols} but {} values", data.len())));
    }
    if data.iter().any(|x| !x.is_finite()) {
        return Err(err("non-finite value".into()));
    }
    Ok(Some(Matrix { rows, cols, data }))
}

fn k3(path: &Path, m: Matrix, key: &str) -> Result<[f64; 9], ScaredError> {
    if (m.rows, m.cols) != (3, 3) {
        return Err(ScaredError::format(
            path,
            format!("{key} is {}x{}, expected 3x3", m.rows, m.cols),
        ));
    }
    let mut k = [0.0; 9];
    k.copy_from_slice(&m.data);
    if k[0] <= 0.0 || k[4] <= 0.0 {
        return Err(ScaredError::format(
            path,
            format!("{key} has non-positive focal lengths"),
        ));
    }
    Ok(k)
}

impl Calibration {
    /// Parses the file. `%YAML:1.0` (OpenCV's directive, not valid YAML 1.2) is skipped.
    pub fn from_file(path: &Path) -> Result<Self, ScaredError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScaredError::io(path, e))?;
        Self::from_str(path, &text)
    }

    pub fn from_str(path: &Path, text: &str) -> Result<Self, ScaredError> {
        let body: String = text
            .lines()
            .filter(|l| !l.trim_start().starts_with('%'))
            .collect::<Vec<_>>()
            .join("\n");
        let doc: Value =
            serde_yaml::from_str(&body).map_err(|e| ScaredError::format(path, e.to_string()))?;
        // The toolkit falls back from K1/K2 to M1/M2; accept both spellings.
        let left = matrix(path, &doc, "M1")?
            .or(matrix(path, &doc, "K1")?)
            .ok_or_else(|| ScaredError::format(path, "no left camera matrix (M1 or K1)"))?;
        let k_left = k3(path, left, "M1")?;
        let d_left = matrix(path, &doc, "D1")?
            .map(|m| m.data)
            .unwrap_or_else(|| vec![0.0; 5]);
        let k_right = match matrix(path, &doc, "M2")?.or(matrix(path, &doc, "K2")?) {
            Some(m) => Some(k3(path, m, "M2")?),
            None => None,
        };
        let d_right = matrix(path, &doc, "D2")?.map(|m| m.data);
        Ok(Self {
            k_left,
            d_left,
            k_right,
            d_right,
        })
    }
}
