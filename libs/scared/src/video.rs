//! Left-eye frames: decoded from `rgb.mp4` by ffmpeg (a real H.264 decoder, streamed
//! through a pipe frame by frame), or read from a folder of PNGs.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use crate::{ScaredError, index_of};

/// One left-eye frame, rgb8.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbFrame {
    pub index: usize,
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// A video source in frame order.
#[derive(Debug)]
pub enum VideoSource {
    /// ffmpeg decoding a vertically stacked stereo video (left eye = top half).
    Ffmpeg {
        child: Child,
        width: usize,
        height: usize,
        next: usize,
        path: PathBuf,
    },
    Pngs {
        files: std::vec::IntoIter<(usize, PathBuf)>,
    },
}

fn probe(path: &Path) -> Result<(usize, usize), ScaredError> {
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .output()
        .map_err(|e| ScaredError::Video(format!("cannot run ffprobe (install ffmpeg): {e}")))?;
    if !out.status.success() {
        return Err(ScaredError::format(
            path,
            format!("ffprobe: {}", String::from_utf8_lossy(&out.stderr).trim()),
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut it = text.trim().split(',').map(|v| v.trim().parse::<usize>());
    match (it.next(), it.next()) {
        (Some(Ok(w)), Some(Ok(h))) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(ScaredError::format(
            path,
            format!("ffprobe gave no video size ({text:?})"),
        )),
    }
}

impl VideoSource {
    /// Starts decoding a stacked stereo video.
    pub fn ffmpeg(path: &Path) -> Result<Self, ScaredError> {
        let (width, height) = probe(path)?;
        if height % 2 != 0 {
            return Err(ScaredError::format(
                path,
                format!("video is {width}x{height}: an odd height cannot hold two stacked eyes"),
            ));
        }
        let child = Command::new("ffmpeg")
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| ScaredError::Video(format!("cannot run ffmpeg (install it): {e}")))?;
        Ok(Self::Ffmpeg {
            child,
            width,
            height,
            next: 0,
            path: path.to_owned(),
        })
    }

    /// PNG frames of the left eye in a folder (index = the digits of each name).
    pub fn pngs(dir: &Path) -> Result<Self, ScaredError> {
        let mut files: Vec<(usize, PathBuf)> = std::fs::read_dir(dir)
            .map_err(|e| ScaredError::io(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .filter_map(|p| Some((index_of(&p.file_name()?.to_string_lossy())?, p)))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(ScaredError::Layout(format!(
                "{}: no PNG frames",
                dir.display()
            )));
        }
        Ok(Self::Pngs {
            files: files.into_iter(),
        })
    }

    /// The next left-eye frame, or `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<RgbFrame>, ScaredError> {
        match self {
            Self::Ffmpeg {
                child,
                width,
                height,
                next,
                path,
            } => {
                let (w, h) = (*width, *height);
                let mut buf = vec![0u8; w * h * 3];
                let out = child
                    .stdout
                    .as_mut()
                    .ok_or_else(|| ScaredError::Video("no ffmpeg output".into()))?;
                let mut filled = 0;
                while filled < buf.len() {
                    match out.read(&mut buf[filled..]) {
                        Ok(0) => break,
                        Ok(n) => filled += n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(e) => return Err(ScaredError::io(path, e)),
                    }
                }
                if filled == 0 {
                    let status = child.wait().map_err(|e| ScaredError::io(path, e))?;
                    if !status.success() {
                        let mut err = String::new();
                        if let Some(mut s) = child.stderr.take() {
                            let _ = s.read_to_string(&mut err);
                        }
                        return Err(ScaredError::format(
                            path,
                            format!("ffmpeg failed after {} frames: {}", next, err.trim()),
                        ));
                    }
                    return Ok(None);
                }
                if filled < buf.len() {
                    return Err(ScaredError::format(
                        path,
                        format!(
                            "frame {next} is truncated ({filled} of {} bytes)",
                            buf.len()
                        ),
                    ));
                }
                // The left eye is the top half of the stack.
                buf.truncate(w * (h / 2) * 3);
                let f = RgbFrame {
                    index: *next,
                    width: w,
                    height: h / 2,
                    rgb: buf,
                };
                *next += 1;
                Ok(Some(f))
            }
            Self::Pngs { files } => {
                let Some((index, p)) = files.next() else {
                    return Ok(None);
                };
                let img = image::open(&p)
                    .map_err(|e| ScaredError::format(&p, e.to_string()))?
                    .to_rgb8();
                Ok(Some(RgbFrame {
                    index,
                    width: img.width() as usize,
                    height: img.height() as usize,
                    rgb: img.into_raw(),
                }))
            }
        }
    }
}

impl Drop for VideoSource {
    fn drop(&mut self) {
        if let Self::Ffmpeg { child, .. } = self {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
