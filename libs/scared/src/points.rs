//! Scene-point TIFFs (`scene_pointsNNNNNN.tiff`): float32 H×W×3 (X, Y, Z in mm), the left
//! eye in the top half when the image is the stereo stack. Streamed from the tar.gz one
//! member at a time, or read from a folder.

use std::io::{Cursor, Read};
use std::path::{Path, PathBuf};

use crate::{ScaredError, index_of};

/// The Z channel (mm, NaN = unknown) of a point image's left half.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFrame {
    pub index: usize,
    pub width: usize,
    pub height: usize,
    pub z_mm: Vec<f32>,
}

/// Decodes a float32 XYZ TIFF and keeps the Z of the rows that belong to the left eye:
/// all rows if `left_height` equals the image height, the top `left_height` rows if the
/// image is the stacked pair. (0, 0, 0) and NaN mean unknown.
pub fn decode(
    name: &str,
    index: usize,
    bytes: &[u8],
    left_height: Option<usize>,
) -> Result<DepthFrame, String> {
    let mut dec =
        tiff::decoder::Decoder::new(Cursor::new(bytes)).map_err(|e| format!("{name}: {e}"))?;
    let (w, h) = dec.dimensions().map_err(|e| format!("{name}: {e}"))?;
    let (w, h) = (w as usize, h as usize);
    let colortype = dec.colortype().map_err(|e| format!("{name}: {e}"))?;
    if colortype != tiff::ColorType::RGB(32) {
        return Err(format!(
            "{name}: colour type {colortype:?}, expected 3 × float32 (X, Y, Z)"
        ));
    }
    let data = match dec.read_image().map_err(|e| format!("{name}: {e}"))? {
        tiff::decoder::DecodingResult::F32(v) => v,
        _ => return Err(format!("{name}: samples are not float32")),
    };
    if data.len() != w * h * 3 {
        return Err(format!("{name}: {} samples for {w}x{h}x3", data.len()));
    }
    let rows = match left_height {
        Some(lh) if lh == h || 2 * lh == h => lh,
        Some(lh) => {
            return Err(format!(
                "{name}: {h} rows, neither the {lh} rows of one eye nor a stack of two"
            ));
        }
        // Without a hint, an image twice as tall as wide·0.8 is the stack; SCARED's eyes
        // are 1280×1024, so a 2048-row image is two eyes.
        None => {
            if h % 2 == 0 && h > w {
                h / 2
            } else {
                h
            }
        }
    };
    let mut z_mm = Vec::with_capacity(w * rows);
    for i in 0..w * rows {
        let (x, y, z) = (data[3 * i], data[3 * i + 1], data[3 * i + 2]);
        let unknown = !z.is_finite() || (x == 0.0 && y == 0.0 && z == 0.0) || z <= 0.0;
        z_mm.push(if unknown { f32::NAN } else { z });
    }
    Ok(DepthFrame {
        index,
        width: w,
        height: rows,
        z_mm,
    })
}

/// A source of scene-point members in stored order.
pub enum PointSource {
    Archive {
        path: PathBuf,
        archive: Box<tar::Archive<flate2::read::GzDecoder<std::fs::File>>>,
    },
    Folder {
        files: std::vec::IntoIter<PathBuf>,
    },
}

impl std::fmt::Debug for PointSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("PointSource")
    }
}

/// One member: (name, index, bytes).
pub type Member = (String, usize, Vec<u8>);

impl PointSource {
    pub fn open(path: &Path) -> Result<Self, ScaredError> {
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| ScaredError::io(path, e))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "tiff" || x == "tif"))
                .collect();
            files.sort();
            return Ok(Self::Folder {
                files: files.into_iter(),
            });
        }
        let file = std::fs::File::open(path).map_err(|e| ScaredError::io(path, e))?;
        Ok(Self::Archive {
            path: path.to_owned(),
            archive: Box::new(tar::Archive::new(flate2::read::GzDecoder::new(file))),
        })
    }

    /// Visits every member in stored order; `f` returns false to stop.
    pub fn for_each(
        &mut self,
        mut f: impl FnMut(Result<Member, String>) -> bool,
    ) -> Result<(), ScaredError> {
        match self {
            Self::Folder { files } => {
                for p in files {
                    let name = p
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    let Some(index) = index_of(&name) else {
                        continue;
                    };
                    let item = std::fs::read(&p)
                        .map(|b| (name.clone(), index, b))
                        .map_err(|e| format!("{name}: {e}"));
                    if !f(item) {
                        break;
                    }
                }
            }
            Self::Archive { path, archive } => {
                let entries = archive.entries().map_err(|e| ScaredError::io(path, e))?;
                for entry in entries {
                    let mut entry = match entry {
                        Ok(e) => e,
                        Err(e) => {
                            // A damaged archive ends the stream; what came before is kept.
                            f(Err(format!("{}: damaged archive: {e}", path.display())));
                            break;
                        }
                    };
                    let name = entry
                        .path()
                        .map(|p| p.to_string_lossy().into_owned())
                        .unwrap_or_default();
                    if !(name.ends_with(".tiff") || name.ends_with(".tif")) {
                        continue;
                    }
                    let Some(index) = index_of(&name) else {
                        continue;
                    };
                    let mut bytes = Vec::with_capacity(entry.size() as usize);
                    let item = entry
                        .read_to_end(&mut bytes)
                        .map(|_| (name.clone(), index, bytes))
                        .map_err(|e| format!("{name}: {e}"));
                    let stop = item.is_err();
                    if !f(item) || stop {
                        break;
                    }
                }
            }
        }
        Ok(())
    }
}
