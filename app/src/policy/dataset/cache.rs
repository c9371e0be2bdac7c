//! The decoded-demonstration cache: one file per episode and image size in
//! `<dataset dir>/.policy-cache/`, so that a second load skips the PNG and
//! zstd decoding.
//!
//! The name is `<episode stem>-<key>.bin`; the key hashes the episode file's
//! size and modification time, the image sizes of the config and
//! [`VERSION`], so an edited (re-annotated) episode or another config simply
//! misses. Little-endian throughout:
//!
//! ```text
//! magic "DXPOLDM\0" · u32 version
//! str id · str hand                       (str = u32 length + UTF-8)
//! u64 ticks · states (ticks × STEP_DIM f32) · actions (ticks × ACTION_DIM f32)
//! per stream (N_STREAMS): u32 frames · frame_at (ticks × u32)
//!     per frame: u32 width · u32 height · u8 kind (0 RGB8, 1 depth mm)
//!                · pixels (w·h·3 u8, or w·h u16)
//! u64 FNV-1a of everything above · magic "DXPOLEND"
//! ```
//!
//! A file that does not parse to its end or fails its checksum (truncated,
//! corrupt, another version) reads as a miss and is rewritten. Writes go to a temporary file
//! renamed into place; any failure (a read-only dataset) only costs the
//! next load its time.

use std::path::{Path, PathBuf};

use control::policy::data::{NO_FRAME, Pixels};
use control::policy::{ACTION_DIM, Demo, Image, N_STREAMS, PolicyConfig, STEP_DIM};
use retarget::tensor_file::Fnv1a;

/// The directory beside the episodes.
pub const CACHE_DIR: &str = ".policy-cache";
/// Bumped whenever what a demonstration holds changes (the layout, the
/// trimming, the decoder): old files then miss.
pub const VERSION: u32 = 1;
const MAGIC: &[u8; 8] = b"DXPOLDM\0";
const END: &[u8; 8] = b"DXPOLEND";
const KEY_HEX: usize = 16;

/// Where the cache of `episode` for `cfg` lives, or `None` when the file's
/// size and time cannot be read.
pub fn cache_path(episode: &Path, cfg: &PolicyConfig) -> Option<PathBuf> {
    let meta = std::fs::metadata(episode).ok()?;
    let mtime_ns = meta
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?
        .as_nanos();
    let mut h = Fnv1a::new();
    h.write(&meta.len().to_le_bytes());
    h.write(&mtime_ns.to_le_bytes());
    for v in [cfg.resize_h, cfg.resize_w, cfg.template_size] {
        h.write(&(v as u64).to_le_bytes());
    }
    for v in cfg.scene_roi {
        h.write(&v.to_le_bytes());
    }
    h.write(&VERSION.to_le_bytes());
    let stem = episode.file_stem()?.to_string_lossy();
    let dir = episode.parent().unwrap_or(Path::new("."));
    Some(
        dir.join(CACHE_DIR)
            .join(format!("{stem}-{:0w$x}.bin", h.finish(), w = KEY_HEX)),
    )
}

/// The cached demonstration, or `None` on a miss or an unreadable file.
pub fn read(path: &Path) -> Option<Demo> {
    let bytes = std::fs::read(path).ok()?;
    let demo = parse(&bytes)?;
    demo.validate().ok()?;
    Some(demo)
}

/// Writes `demo` to `path` (best effort), removing this episode's caches
/// under other keys.
pub fn write(path: &Path, demo: &Demo) {
    let Some(dir) = path.parent() else { return };
    if std::fs::create_dir_all(dir).is_err() {
        return;
    }
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        path.file_name()
            .map_or_else(Default::default, |n| n.to_string_lossy()),
        std::process::id()
    ));
    if std::fs::write(&tmp, encode(demo)).is_err() || std::fs::rename(&tmp, path).is_err() {
        let _ = std::fs::remove_file(&tmp);
        return;
    }
    remove_stale(dir, path);
}

/// Other keys of the same episode: `<stem>-<16 hex>.bin` beside `keep`.
fn remove_stale(dir: &Path, keep: &Path) {
    let Some(name) = keep.file_name().and_then(|n| n.to_str()) else {
        return;
    };
    let Some(stem) = name
        .len()
        .checked_sub(KEY_HEX + 4)
        .and_then(|n| name.get(..n))
    else {
        return;
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let other = e.file_name();
        let Some(other) = other.to_str() else {
            continue;
        };
        let is_sibling = other != name
            && other.len() == name.len()
            && other.starts_with(stem)
            && other.ends_with(".bin")
            && other[stem.len()..other.len() - 4]
                .bytes()
                .all(|b| b.is_ascii_hexdigit());
        if is_sibling {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

pub fn encode(d: &Demo) -> Vec<u8> {
    let frame_bytes: usize = d
        .frames
        .iter()
        .flatten()
        .map(|f| match &f.pixels {
            Pixels::Rgb8(p) => p.len(),
            Pixels::DepthMm(p) => 2 * p.len(),
        })
        .sum();
    let ticks = d.states.len();
    let mut out =
        Vec::with_capacity(64 + ticks * 4 * (STEP_DIM + ACTION_DIM + N_STREAMS) + frame_bytes);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    for s in [&d.id, &d.hand] {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }
    out.extend_from_slice(&(ticks as u64).to_le_bytes());
    for v in d.states.iter().flatten().chain(d.actions.iter().flatten()) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for s in 0..N_STREAMS {
        out.extend_from_slice(&(d.frames[s].len() as u32).to_le_bytes());
        for i in &d.frame_at[s] {
            out.extend_from_slice(&i.to_le_bytes());
        }
        for f in &d.frames[s] {
            out.extend_from_slice(&(f.width as u32).to_le_bytes());
            out.extend_from_slice(&(f.height as u32).to_le_bytes());
            match &f.pixels {
                Pixels::Rgb8(p) => {
                    out.push(0);
                    out.extend_from_slice(p);
                }
                Pixels::DepthMm(p) => {
                    out.push(1);
                    for v in p {
                        out.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
        }
    }
    let mut h = Fnv1a::new();
    h.write(&out);
    out.extend_from_slice(&h.finish().to_le_bytes());
    out.extend_from_slice(END);
    out
}

/// `None` unless `bytes` is one whole cache file of this version. Every
/// length is checked against what is left before anything is allocated.
pub fn parse(bytes: &[u8]) -> Option<Demo> {
    let body_len = bytes.len().checked_sub(16)?;
    let (body, tail) = bytes.split_at(body_len);
    let mut h = Fnv1a::new();
    h.write(body);
    if tail[..8] != h.finish().to_le_bytes() || &tail[8..] != END {
        return None;
    }
    let mut r = Reader { bytes: body };
    if r.take(8)? != MAGIC || r.u32()? != VERSION {
        return None;
    }
    let id = r.string()?;
    let hand = r.string()?;
    let ticks = usize::try_from(r.u64()?).ok()?;
    let floats = |r: &mut Reader, dim: usize| -> Option<Vec<f32>> {
        let b = r.take(ticks.checked_mul(dim)?.checked_mul(4)?)?;
        Some(
            b.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        )
    };
    let states = floats(&mut r, STEP_DIM)?;
    let actions = floats(&mut r, ACTION_DIM)?;
    let mut demo = Demo {
        id,
        hand,
        states: states
            .chunks_exact(STEP_DIM)
            .map(|c| std::array::from_fn(|i| c[i]))
            .collect(),
        actions: actions
            .chunks_exact(ACTION_DIM)
            .map(|c| std::array::from_fn(|i| c[i]))
            .collect(),
        ..Demo::default()
    };
    for s in 0..N_STREAMS {
        let n = r.u32()? as usize;
        let at = r.take(ticks.checked_mul(4)?)?;
        demo.frame_at[s] = at
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let mut frames = Vec::new();
        for _ in 0..n {
            let w = r.u32()? as usize;
            let h = r.u32()? as usize;
            let px = w.checked_mul(h)?;
            let image = match r.take(1)?[0] {
                0 => Image::rgb8(w, h, r.take(px.checked_mul(3)?)?.to_vec()).ok()?,
                1 => {
                    let b = r.take(px.checked_mul(2)?)?;
                    let mm = b
                        .chunks_exact(2)
                        .map(|c| u16::from_le_bytes([c[0], c[1]]))
                        .collect();
                    Image::depth_mm(w, h, mm).ok()?
                }
                _ => return None,
            };
            frames.push(image);
        }
        if demo.frame_at[s]
            .iter()
            .any(|&i| i != NO_FRAME && i as usize >= frames.len())
        {
            return None;
        }
        demo.frames[s] = frames;
    }
    r.bytes.is_empty().then_some(demo)
}

struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if n > self.bytes.len() {
            return None;
        }
        let (v, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Some(v)
    }

    fn u32(&mut self) -> Option<u32> {
        let b = self.take(4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Option<u64> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Some(u64::from_le_bytes(a))
    }

    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
}
