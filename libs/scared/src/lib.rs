//! Reading the real SCARED layout (`docs/scared.md`) one frame at a time:
//! `endoscope_calibration.yaml` (OpenCV FileStorage), `data/frame_data.tar.gz` (or an
//! extracted `frame_data/` folder) of `frame_dataNNNNNN.json`, `data/rgb.mp4` (left eye on
//! top of right, decoded by ffmpeg) or a folder of left PNG frames, and
//! `data/scene_points.tar.gz` (or a folder) of float32 XYZ TIFFs. Archives and video are
//! streamed: one member and one frame are held at a time.

pub mod calibration;
pub mod frames;
pub mod points;
pub mod video;

/// What went wrong reading a keyframe directory.
#[derive(Debug, thiserror::Error)]
pub enum ScaredError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Format { path: String, reason: String },
    #[error("{0}")]
    Layout(String),
    #[error("video decoder: {0}")]
    Video(String),
}

impl ScaredError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.display().to_string(),
            source,
        }
    }

    pub(crate) fn format(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self::Format {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}

/// The frame index in a member name like `frame_data000123.json` (the last digit run).
pub fn index_of(name: &str) -> Option<usize> {
    let stem = std::path::Path::new(name).file_stem()?.to_str()?;
    let digits: String = stem
        .chars()
        .rev()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect();
    if digits.is_empty() {
        return None;
    }
    digits.chars().rev().collect::<String>().parse().ok()
}
