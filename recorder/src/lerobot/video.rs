//! Video streams through Debian's `ffmpeg` as a subprocess: raw frames on
//! its stdin, one file per stream.
//!
//! - Colour: `rgb24` in, H.264 (libx264 `ultrafast`, `yuv420p`, a keyframe
//!   every 2 frames as LeRobot encodes, CRF 20) in `.mp4` — what LeRobot's
//!   decoders (torchcodec, PyAV) read.
//! - Depth: `gray16le` millimetres in, FFV-Huffyuv (`ffvhuff`, lossless,
//!   intra-only) `gray16le` in `.mkv`: every value comes back exactly. FFV1
//!   would be half the size but encodes 5× slower (320 × 240 depth: 2 ms a
//!   frame against 0.4 ms), and the export's target is 10× real time with
//!   two RGB-D cameras; docs/lerobot.md has the figures.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use crate::error::{RecorderError, Result};

/// What a stream carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamKind {
    /// Interleaved RGB8.
    Color,
    /// 16-bit millimetres, 0 = no return.
    Depth,
}

impl StreamKind {
    pub fn extension(self) -> &'static str {
        match self {
            StreamKind::Color => "mp4",
            StreamKind::Depth => "mkv",
        }
    }

    pub fn codec(self) -> &'static str {
        match self {
            StreamKind::Color => "h264",
            StreamKind::Depth => "ffvhuff",
        }
    }

    pub fn pix_fmt(self) -> &'static str {
        match self {
            StreamKind::Color => "yuv420p",
            StreamKind::Depth => "gray16le",
        }
    }

    fn bytes_per_pixel(self) -> usize {
        match self {
            StreamKind::Color => 3,
            StreamKind::Depth => 2,
        }
    }
}

/// Checks that `ffmpeg` runs and has the encoders the export uses.
pub fn check_ffmpeg(ffmpeg: &Path) -> Result<()> {
    let missing = |reason: String| RecorderError::Ffmpeg {
        ffmpeg: ffmpeg.to_path_buf(),
        reason,
    };
    let out = Command::new(ffmpeg)
        .args(["-hide_banner", "-encoders"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            missing(format!(
                "cannot run it ({e}); the LeRobot export encodes its videos with ffmpeg: \
                 install Debian's ffmpeg (`apt-get install ffmpeg`; `./x test` installs it)"
            ))
        })?;
    let list = String::from_utf8_lossy(&out.stdout);
    for enc in ["libx264", "ffvhuff"] {
        if !list.split_whitespace().any(|w| w == enc) {
            return Err(missing(format!(
                "it has no {enc} encoder (Debian's ffmpeg has both)"
            )));
        }
    }
    Ok(())
}

/// One stream's encoder: an ffmpeg process fed frame by frame.
#[derive(Debug)]
pub struct Encoder {
    pub kind: StreamKind,
    pub width: u32,
    pub height: u32,
    pub path: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    stderr: Option<std::thread::JoinHandle<String>>,
    ffmpeg: PathBuf,
    /// Frames written so far.
    pub frames: u64,
}

impl Encoder {
    pub fn spawn(
        ffmpeg: &Path,
        kind: StreamKind,
        width: u32,
        height: u32,
        fps: u32,
        path: &Path,
    ) -> Result<Self> {
        if kind == StreamKind::Color && (!width.is_multiple_of(2) || !height.is_multiple_of(2)) {
            return Err(RecorderError::Invalid {
                what: path.display().to_string(),
                reason: format!("{width} × {height}: yuv420p video needs an even width and height"),
            });
        }
        let size = format!("{width}x{height}");
        let rate = fps.to_string();
        let mut cmd = Command::new(ffmpeg);
        cmd.args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
            .args(["-f", "rawvideo", "-s", &size, "-r", &rate]);
        match kind {
            StreamKind::Color => cmd.args(["-pix_fmt", "rgb24", "-i", "-"]).args([
                "-c:v",
                "libx264",
                "-pix_fmt",
                "yuv420p",
                "-g",
                "2",
                "-crf",
                "20",
                "-preset",
                "ultrafast",
                "-bf",
                "0",
            ]),
            StreamKind::Depth => cmd
                .args(["-pix_fmt", "gray16le", "-i", "-"])
                .args(["-c:v", "ffvhuff", "-pix_fmt", "gray16le"]),
        };
        cmd.arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().map_err(|e| RecorderError::Ffmpeg {
            ffmpeg: ffmpeg.to_path_buf(),
            reason: format!("cannot start it for {}: {e}", path.display()),
        })?;
        let stdin = child.stdin.take();
        let stderr = child.stderr.take().map(|mut s| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = s.read_to_string(&mut text);
                text
            })
        });
        Ok(Self {
            kind,
            width,
            height,
            path: path.to_path_buf(),
            child,
            stdin,
            stderr,
            ffmpeg: ffmpeg.to_path_buf(),
            frames: 0,
        })
    }

    fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * self.kind.bytes_per_pixel()
    }

    fn check_len(&self, got: usize) -> Result<()> {
        if got != self.frame_bytes() {
            return Err(RecorderError::Invalid {
                what: self.path.display().to_string(),
                reason: format!(
                    "a frame of {got} bytes; the stream is {} × {} ({} bytes per frame)",
                    self.width,
                    self.height,
                    self.frame_bytes()
                ),
            });
        }
        Ok(())
    }

    /// Writes one RGB8 frame (colour streams).
    pub fn push_rgb8(&mut self, rgb: &[u8]) -> Result<()> {
        self.check_len(rgb.len())?;
        self.write(rgb)
    }

    /// Writes one frame of millimetres (depth streams).
    pub fn push_depth_mm(&mut self, mm: &[u16]) -> Result<()> {
        self.check_len(mm.len() * 2)?;
        let bytes: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.write(&bytes)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        let r = match self.stdin.as_mut() {
            Some(s) => s.write_all(bytes),
            None => Err(std::io::Error::from(std::io::ErrorKind::BrokenPipe)),
        };
        if let Err(e) = r {
            // ffmpeg stopped: its own message says why.
            let why = self.stop().err().map_or(e.to_string(), |e| e.to_string());
            return Err(RecorderError::Ffmpeg {
                ffmpeg: self.ffmpeg.clone(),
                reason: format!("writing {}: {why}", self.path.display()),
            });
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes the stream and waits for ffmpeg to finish the file.
    pub fn finish(mut self) -> Result<()> {
        self.stop()
    }

    fn stop(&mut self) -> Result<()> {
        drop(self.stdin.take());
        let status = self.child.wait().map_err(|e| RecorderError::Ffmpeg {
            ffmpeg: self.ffmpeg.clone(),
            reason: e.to_string(),
        })?;
        let stderr = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        if !status.success() {
            return Err(RecorderError::Ffmpeg {
                ffmpeg: self.ffmpeg.clone(),
                reason: format!(
                    "encoding {} failed ({status}): {}",
                    self.path.display(),
                    stderr.trim()
                ),
            });
        }
        Ok(())
    }
}

impl Drop for Encoder {
    fn drop(&mut self) {
        if self.stdin.is_some() {
            // Abandoned (the export failed): no half-written file is
            // waited for.
            drop(self.stdin.take());
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
