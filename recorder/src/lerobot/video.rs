//! Video streams through Debian's `ffmpeg` as a subprocess: raw frames on
//! its stdin, one file per stream.
//!
//! - Colour: converted to `yuv420p` here, H.264 (libx264 `ultrafast`, a keyframe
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
    /// The frame being written (yuv420p, or little-endian depth), reused.
    yuv: Vec<u8>,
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
            StreamKind::Color => cmd.args(["-pix_fmt", "yuv420p", "-i", "-"]).args([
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
            yuv: Vec::new(),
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

    /// Writes one RGB8 frame (colour streams), converted here to the
    /// stream's yuv420p: ffmpeg's own rgb24 → yuv420p path (swscale's C
    /// fallback) took an eighth of the export's CPU, and the pipe carries
    /// half the bytes.
    pub fn push_rgb8(&mut self, rgb: &[u8]) -> Result<()> {
        self.check_len(rgb.len())?;
        let mut yuv = std::mem::take(&mut self.yuv);
        rgb_to_yuv420p(rgb, self.width as usize, self.height as usize, &mut yuv);
        let r = self.write(&yuv);
        self.yuv = yuv;
        r
    }

    /// Writes one frame of millimetres (depth streams).
    pub fn push_depth_mm(&mut self, mm: &[u16]) -> Result<()> {
        self.check_len(mm.len() * 2)?;
        let mut bytes = std::mem::take(&mut self.yuv);
        bytes.clear();
        bytes.extend(mm.iter().flat_map(|v| v.to_le_bytes()));
        let r = self.write(&bytes);
        self.yuv = bytes;
        r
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

/// RGB8 → planar yuv420p, BT.601 limited range (what ffmpeg's rgb24 →
/// yuv420p conversion writes and what decoders assume of an untagged
/// stream), chroma from each 2 × 2 block's mean; `width`, `height` even.
fn rgb_to_yuv420p(rgb: &[u8], width: usize, height: usize, out: &mut Vec<u8>) {
    let (cw, ch) = (width / 2, height / 2);
    out.clear();
    out.resize(width * height + 2 * cw * ch, 0);
    let (y_plane, chroma) = out.split_at_mut(width * height);
    let (u_plane, v_plane) = chroma.split_at_mut(cw * ch);
    for (y, px) in y_plane.iter_mut().zip(rgb.chunks_exact(3)) {
        let (r, g, b) = (i32::from(px[0]), i32::from(px[1]), i32::from(px[2]));
        *y = (((66 * r + 129 * g + 25 * b + 128) >> 8) + 16) as u8;
    }
    for j in 0..ch {
        for i in 0..cw {
            let (mut r, mut g, mut b) = (0i32, 0i32, 0i32);
            for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let p = ((2 * j + dy) * width + 2 * i + dx) * 3;
                r += i32::from(rgb[p]);
                g += i32::from(rgb[p + 1]);
                b += i32::from(rgb[p + 2]);
            }
            // Sums of four: the shift by 10 divides by 4 · 256.
            u_plane[j * cw + i] = (((-38 * r - 74 * g + 112 * b + 512) >> 10) + 128) as u8;
            v_plane[j * cw + i] = (((112 * r - 94 * g - 18 * b + 512) >> 10) + 128) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bt601_limited_range_extremes_and_greys() {
        let mut out = Vec::new();
        for (rgb, y) in [
            ([0u8, 0, 0], 16u8),
            ([255, 255, 255], 235),
            ([128, 128, 128], 126),
        ] {
            let frame: Vec<u8> = rgb.iter().copied().cycle().take(4 * 2 * 3).collect();
            rgb_to_yuv420p(&frame, 4, 2, &mut out);
            assert_eq!(out.len(), 8 + 2 + 2);
            assert!(out[..8].iter().all(|v| *v == y), "{rgb:?}: {out:?}");
            assert!(out[8..].iter().all(|v| *v == 128), "{rgb:?}: {out:?}");
        }
        // Pure red: Y 82, U 90, V 240 (BT.601 limited).
        let red: Vec<u8> = [255u8, 0, 0]
            .iter()
            .copied()
            .cycle()
            .take(2 * 2 * 3)
            .collect();
        rgb_to_yuv420p(&red, 2, 2, &mut out);
        assert_eq!(out, [82, 82, 82, 82, 90, 240]);
    }
}
