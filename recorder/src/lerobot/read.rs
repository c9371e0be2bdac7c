//! Reading back a LeRobot v3.0 dataset that dexstudio exported (the inverse
//! of the writer; `dexstudio import lerobot`): `meta/info.json`, the
//! episodes and data tables into typed [`Column`]s, and each video stream's
//! frames decoded by an ffmpeg subprocess, one frame at a time.
//!
//! Refused: a dataset without info.json's `dexstudio` section or the
//! episodes table's `source_start_ns` column (not written by dexstudio:
//! the recording clock, the hand and the annotations would be missing), and
//! one split over several data or video files (the export writes one).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{Array, RecordBatch};
use arrow_schema::{DataType, Schema};
use serde_json::Value;

use super::table::{Column, read};
use super::{
    CODEBASE_VERSION, DATA_PATH_0, EPISODES_PATH, ImageFeature, StreamKind, VectorFeature,
    stream_file,
};
use crate::error::{IoContext, RecorderError, Result};

/// A dexstudio-exported LeRobot dataset, its tables in memory.
#[derive(Clone, Debug)]
pub struct LeRobotDataset {
    pub root: PathBuf,
    pub fps: u32,
    pub robot_type: String,
    /// The float32 vector features, in info.json's order.
    pub vectors: Vec<VectorFeature>,
    /// Colour streams (`observation.images.<camera>`).
    pub videos: Vec<ImageFeature>,
    /// Depth streams (`observation.depth.<camera>`, from `dexstudio.depth`).
    pub depths: Vec<ImageFeature>,
    /// `meta/info.json` as read.
    pub info: Value,
    /// One row per episode.
    pub episodes: Vec<(String, Column)>,
    /// One row per frame.
    pub data: Vec<(String, Column)>,
}

fn not_ours(root: &Path, reason: impl Into<String>) -> RecorderError {
    RecorderError::Format {
        path: root.to_path_buf(),
        reason: format!(
            "{}: only a LeRobot dataset exported by `dexstudio export lerobot` can be imported",
            reason.into()
        ),
    }
}

impl LeRobotDataset {
    /// Opens the dataset at `root`; see the module documentation for what
    /// is refused.
    pub fn open(root: &Path) -> Result<Self> {
        let info_path = root.join("meta/info.json");
        if !info_path.is_file() {
            return Err(not_ours(root, "no meta/info.json (not a LeRobot dataset)"));
        }
        let text = std::fs::read_to_string(&info_path).at(&info_path)?;
        let info: Value = serde_json::from_str(&text).map_err(|e| RecorderError::Format {
            path: info_path.clone(),
            reason: e.to_string(),
        })?;
        let version = info["codebase_version"].as_str().unwrap_or_default();
        if version != CODEBASE_VERSION {
            return Err(not_ours(
                root,
                format!("codebase_version {version:?}, not {CODEBASE_VERSION:?}"),
            ));
        }
        let dex = &info["dexstudio"];
        if !dex.is_object() {
            return Err(not_ours(root, "info.json has no `dexstudio` section"));
        }
        let fps = info["fps"]
            .as_u64()
            .and_then(|f| u32::try_from(f).ok())
            .filter(|f| *f > 0)
            .ok_or_else(|| not_ours(root, "info.json has no positive integer fps"))?;
        let bad_feature = |key: &str, what: &str| not_ours(root, format!("feature {key}: {what}"));
        let mut vectors = Vec::new();
        let mut videos = Vec::new();
        if let Some(features) = info["features"].as_object() {
            for (key, f) in features {
                match f["dtype"].as_str() {
                    Some("float32") if f["names"].is_array() => vectors.push(VectorFeature {
                        key: key.clone(),
                        names: f["names"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .map(|n| n.as_str().unwrap_or_default().to_string())
                            .collect(),
                    }),
                    Some("video") => {
                        let dim = |i: usize| {
                            f["shape"][i]
                                .as_u64()
                                .and_then(|v| u32::try_from(v).ok())
                                .ok_or_else(|| bad_feature(key, "no [height, width, 3] shape"))
                        };
                        videos.push(ImageFeature {
                            key: key.clone(),
                            height: dim(0)?,
                            width: dim(1)?,
                        });
                    }
                    _ => {}
                }
            }
        }
        let mut depths = Vec::new();
        if let Some(d) = dex["depth"].as_object() {
            for (key, f) in d {
                let dim = |i: usize| {
                    f["shape"][i]
                        .as_u64()
                        .and_then(|v| u32::try_from(v).ok())
                        .ok_or_else(|| bad_feature(key, "no [height, width, 1] shape"))
                };
                depths.push(ImageFeature {
                    key: key.clone(),
                    height: dim(0)?,
                    width: dim(1)?,
                });
            }
        }
        let episodes = read_columns(&root.join(EPISODES_PATH))?;
        if !episodes.iter().any(|(n, _)| n == "source_start_ns") {
            return Err(not_ours(
                root,
                "the episodes table has no `source_start_ns` column",
            ));
        }
        let ds = Self {
            root: root.to_path_buf(),
            fps,
            robot_type: info["robot_type"].as_str().unwrap_or_default().to_string(),
            vectors,
            videos,
            depths,
            data: read_columns(&root.join(DATA_PATH_0))?,
            info,
            episodes,
        };
        // One data file and one file per stream: what the export writes.
        let mut index_columns = vec!["data/chunk_index".to_string(), "data/file_index".into()];
        for (dir, features) in [("videos", &ds.videos), ("depth", &ds.depths)] {
            for f in features {
                index_columns.push(format!("{dir}/{}/chunk_index", f.key));
                index_columns.push(format!("{dir}/{}/file_index", f.key));
            }
        }
        for c in &index_columns {
            if ds.i64s(c)?.iter().any(|v| *v != 0) {
                return Err(not_ours(
                    root,
                    format!("{c} is not 0 everywhere: split files are not supported"),
                ));
            }
        }
        Ok(ds)
    }

    pub fn episode_count(&self) -> usize {
        self.episodes.first().map_or(0, |(_, c)| c.len())
    }

    fn column<'a>(&'a self, table: &'a [(String, Column)], name: &str) -> Result<&'a Column> {
        table
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c)
            .ok_or_else(|| not_ours(&self.root, format!("no column {name}")))
    }

    fn wrong_type(&self, name: &str, want: &str) -> RecorderError {
        not_ours(&self.root, format!("column {name} is not {want}"))
    }

    /// An int64 column of the episodes table.
    pub fn i64s(&self, name: &str) -> Result<&[i64]> {
        match self.column(&self.episodes, name)? {
            Column::I64(v) => Ok(v),
            _ => Err(self.wrong_type(name, "int64")),
        }
    }

    /// A double column of the episodes table (nullable or not).
    pub fn f64s(&self, name: &str) -> Result<Vec<Option<f64>>> {
        match self.column(&self.episodes, name)? {
            Column::F64(v) => Ok(v.iter().map(|x| Some(*x)).collect()),
            Column::OptF64(v) => Ok(v.clone()),
            _ => Err(self.wrong_type(name, "double")),
        }
    }

    /// A string column of the episodes table.
    pub fn strs(&self, name: &str) -> Result<&[String]> {
        match self.column(&self.episodes, name)? {
            Column::Str(v) => Ok(v),
            _ => Err(self.wrong_type(name, "string")),
        }
    }

    /// A list-of-strings column of the episodes table.
    pub fn str_lists(&self, name: &str) -> Result<&[Vec<String>]> {
        match self.column(&self.episodes, name)? {
            Column::StrList(v) => Ok(v),
            _ => Err(self.wrong_type(name, "a list of strings")),
        }
    }

    /// A list-of-doubles column of the episodes table.
    pub fn f64_lists(&self, name: &str) -> Result<&[Vec<f64>]> {
        match self.column(&self.episodes, name)? {
            Column::F64List(v) => Ok(v),
            _ => Err(self.wrong_type(name, "a list of doubles")),
        }
    }

    /// An int64 column of the data table (`source_time_ns`, ...).
    pub fn data_i64s(&self, name: &str) -> Result<&[i64]> {
        match self.column(&self.data, name)? {
            Column::I64(v) => Ok(v),
            _ => Err(self.wrong_type(name, "int64")),
        }
    }

    /// A float32 vector feature of the data table: (width, row-major values).
    pub fn vector(&self, key: &str) -> Result<(usize, &[f32])> {
        match self.column(&self.data, key)? {
            Column::F32Fixed { width, values } => Ok((*width, values)),
            _ => Err(self.wrong_type(key, "a fixed-size float32 list")),
        }
    }

    /// The first stream file of `key` (absolute).
    pub fn stream_path(&self, kind: StreamKind, key: &str) -> PathBuf {
        self.root.join(stream_file(kind, key))
    }
}

/// A Parquet file's columns, its batches concatenated.
fn read_columns(path: &Path) -> Result<Vec<(String, Column)>> {
    let (schema, batches) = read(path)?;
    columns_of(path, &schema, &batches)
}

fn columns_of(
    path: &Path,
    schema: &Schema,
    batches: &[RecordBatch],
) -> Result<Vec<(String, Column)>> {
    let mut out = Vec::new();
    for (i, field) in schema.fields().iter().enumerate() {
        let unsupported = || RecorderError::Format {
            path: path.to_path_buf(),
            reason: format!(
                "column {}: type {} not read",
                field.name(),
                field.data_type()
            ),
        };
        let mut col = match field.data_type() {
            DataType::Int64 => Column::I64(Vec::new()),
            DataType::Float32 => Column::F32(Vec::new()),
            DataType::Float64 if field.is_nullable() => Column::OptF64(Vec::new()),
            DataType::Float64 => Column::F64(Vec::new()),
            DataType::Utf8 => Column::Str(Vec::new()),
            DataType::List(item) if item.data_type() == &DataType::Utf8 => {
                Column::StrList(Vec::new())
            }
            DataType::List(item) if item.data_type() == &DataType::Float64 => {
                Column::F64List(Vec::new())
            }
            DataType::FixedSizeList(item, w) if item.data_type() == &DataType::Float32 => {
                Column::F32Fixed {
                    width: usize::try_from(*w).unwrap_or(0),
                    values: Vec::new(),
                }
            }
            // Columns we never write (and cannot import) are left out.
            _ => continue,
        };
        for b in batches {
            let a = b.column(i);
            match &mut col {
                Column::I64(v) => v.extend(a.as_primitive::<Int64Type>().values().iter()),
                Column::F32(v) => v.extend(a.as_primitive::<Float32Type>().values().iter()),
                Column::F64(v) => v.extend(a.as_primitive::<Float64Type>().values().iter()),
                Column::OptF64(v) => v.extend(a.as_primitive::<Float64Type>().iter()),
                Column::Str(v) => v.extend(
                    a.as_string::<i32>()
                        .iter()
                        .map(|s| s.unwrap_or_default().into()),
                ),
                Column::StrList(v) => {
                    let l = a.as_list::<i32>();
                    for r in 0..l.len() {
                        let row = l.value(r);
                        v.push(
                            row.as_string::<i32>()
                                .iter()
                                .map(|s| s.unwrap_or_default().to_string())
                                .collect(),
                        );
                    }
                }
                Column::F64List(v) => {
                    let l = a.as_list::<i32>();
                    for r in 0..l.len() {
                        let row = l.value(r);
                        v.push(row.as_primitive::<Float64Type>().values().to_vec());
                    }
                }
                Column::F32Fixed { width, values } => {
                    let l = a.as_fixed_size_list();
                    if l.null_count() > 0 || usize::try_from(l.value_length()).ok() != Some(*width)
                    {
                        return Err(unsupported());
                    }
                    let inner = l.values().as_primitive::<Float32Type>();
                    let start = l.offset() * *width;
                    values.extend_from_slice(&inner.values()[start..start + l.len() * *width]);
                }
            }
        }
        out.push((field.name().clone(), col));
    }
    Ok(out)
}

/// One stream's frames, decoded by an ffmpeg process (`-f rawvideo`:
/// `rgb24` for colour, `gray16le` for depth), read one at a time in file
/// order.
#[derive(Debug)]
pub struct FrameReader {
    pub kind: StreamKind,
    pub width: u32,
    pub height: u32,
    pub path: PathBuf,
    ffmpeg: PathBuf,
    child: Child,
    stdout: ChildStdout,
    stderr: Option<std::thread::JoinHandle<String>>,
    /// The index of the next frame to be read.
    pub next: u64,
    bytes: Vec<u8>,
}

impl FrameReader {
    pub fn spawn(
        ffmpeg: &Path,
        kind: StreamKind,
        width: u32,
        height: u32,
        path: &Path,
    ) -> Result<Self> {
        let fail = |reason: String| RecorderError::Ffmpeg {
            ffmpeg: ffmpeg.to_path_buf(),
            reason,
        };
        if !path.is_file() {
            return Err(RecorderError::Format {
                path: path.to_path_buf(),
                reason: "missing: the dataset's stream file".into(),
            });
        }
        let pix_fmt = match kind {
            StreamKind::Color => "rgb24",
            StreamKind::Depth => "gray16le",
        };
        let mut child = Command::new(ffmpeg)
            .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-i"])
            .arg(path)
            // Every coded frame once, whatever its timestamp.
            .args([
                "-fps_mode",
                "passthrough",
                "-f",
                "rawvideo",
                "-pix_fmt",
                pix_fmt,
                "-",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                fail(format!(
                    "cannot run it ({e}): install Debian's ffmpeg (apt-get install ffmpeg)"
                ))
            })?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| fail("no stdout".into()))?;
        let stderr = child.stderr.take().map(|mut e| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = e.read_to_string(&mut s);
                s
            })
        });
        let frame_bytes =
            width as usize * height as usize * if kind == StreamKind::Color { 3 } else { 2 };
        Ok(Self {
            kind,
            width,
            height,
            path: path.to_path_buf(),
            ffmpeg: ffmpeg.to_path_buf(),
            child,
            stdout,
            stderr,
            next: 0,
            bytes: vec![0; frame_bytes],
        })
    }

    fn read_frame(&mut self) -> Result<()> {
        if let Err(e) = self.stdout.read_exact(&mut self.bytes) {
            let log = self
                .stderr
                .take()
                .and_then(|h| h.join().ok())
                .unwrap_or_default();
            return Err(RecorderError::Ffmpeg {
                ffmpeg: self.ffmpeg.clone(),
                reason: format!(
                    "{}: frame {} of {} × {}: {e} {}",
                    self.path.display(),
                    self.next,
                    self.width,
                    self.height,
                    log.trim()
                ),
            });
        }
        self.next += 1;
        Ok(())
    }

    /// Reads and drops frames up to (not including) `frame`; a frame
    /// already read is refused (the stream only goes forward).
    pub fn skip_to(&mut self, frame: u64) -> Result<()> {
        if frame < self.next {
            return Err(RecorderError::Format {
                path: self.path.clone(),
                reason: format!(
                    "frame {frame} asked for after frame {}: the episodes' frames are not in file order",
                    self.next - 1
                ),
            });
        }
        while self.next < frame {
            self.read_frame()?;
        }
        Ok(())
    }

    /// The next colour frame, interleaved RGB8.
    pub fn next_rgb8(&mut self) -> Result<&[u8]> {
        debug_assert_eq!(self.kind, StreamKind::Color);
        self.read_frame()?;
        Ok(&self.bytes)
    }

    /// The next depth frame, millimetres, into `mm`.
    pub fn next_depth_mm(&mut self, mm: &mut Vec<u16>) -> Result<()> {
        debug_assert_eq!(self.kind, StreamKind::Depth);
        self.read_frame()?;
        mm.clear();
        mm.extend(
            self.bytes
                .chunks_exact(2)
                .map(|b| u16::from_le_bytes([b[0], b[1]])),
        );
        Ok(())
    }
}

impl Drop for FrameReader {
    fn drop(&mut self) {
        // Stop a decoder that has frames left (an import that stopped).
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::lerobot::{
        DatasetSpec, EpisodeData, Extra, LeRobotWriter, StreamSink, check_ffmpeg,
    };

    const W: u32 = 8;
    const H: u32 = 6;

    fn spec() -> DatasetSpec {
        DatasetSpec {
            fps: 10,
            robot_type: "inspire".into(),
            vectors: vec![VectorFeature {
                key: "observation.state".into(),
                names: vec!["a".into(), "b".into()],
            }],
            int_features: vec!["source_time_ns".into()],
            videos: vec![ImageFeature {
                key: "observation.images.scene".into(),
                width: W,
                height: H,
            }],
            depths: vec![ImageFeature {
                key: "observation.depth.scene".into(),
                width: W,
                height: H,
            }],
            info_extra: serde_json::json!({"source": "test"}),
        }
    }

    fn depth(frame: u16) -> Vec<u16> {
        (0..W * H).map(|i| frame * 1000 + i as u16).collect()
    }

    fn write(out: &Path) {
        let ffmpeg = Path::new("ffmpeg");
        check_ffmpeg(ffmpeg).expect("these tests need ffmpeg (`./x test` installs it)");
        let mut w = LeRobotWriter::create(out, spec(), false, ffmpeg).unwrap();
        let mut frame = 0u16;
        for (e, len) in [3usize, 2].into_iter().enumerate() {
            let ep = EpisodeData {
                task: "pick_place guava".into(),
                len,
                vectors: vec![(0..len * 2).map(|i| e as f32 + i as f32 * 0.5).collect()],
                ints: vec![(0..len as i64).map(|i| 1_000 + e as i64 + 7 * i).collect()],
                extra: vec![
                    ("source_start_ns".into(), Extra::I64(1_000 + e as i64)),
                    ("trim_in_s".into(), Extra::OptF64((e == 1).then_some(0.25))),
                    ("phase_labels".into(), Extra::StrList(vec!["reach".into()])),
                    ("phase_start_s".into(), Extra::F64List(vec![-0.5])),
                ],
            };
            w.write_episode(ep, |sinks: &mut [StreamSink]| {
                for _ in 0..len {
                    sinks[0].push_rgb8(&vec![(frame * 40) as u8; (W * H * 3) as usize])?;
                    sinks[1].push_depth_mm(&depth(frame))?;
                    frame += 1;
                }
                Ok(())
            })
            .unwrap();
        }
        w.finish().unwrap();
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "dexstudio-lerobot-read-{}-{name}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn reads_back_what_the_writer_wrote() {
        let out = tmp("round-trip");
        write(&out);
        let ds = LeRobotDataset::open(&out).unwrap();
        assert_eq!((ds.fps, ds.robot_type.as_str()), (10, "inspire"));
        assert_eq!(ds.episode_count(), 2);
        assert_eq!(ds.vectors, spec().vectors);
        assert_eq!(ds.videos, spec().videos);
        assert_eq!(ds.depths, spec().depths);
        assert_eq!(ds.i64s("source_start_ns").unwrap(), [1_000, 1_001]);
        assert_eq!(ds.i64s("length").unwrap(), [3, 2]);
        assert_eq!(
            ds.data_i64s("source_time_ns").unwrap(),
            [1_000, 1_007, 1_014, 1_001, 1_008]
        );
        assert_eq!(ds.f64s("trim_in_s").unwrap(), [None, Some(0.25)]);
        assert_eq!(ds.str_lists("phase_labels").unwrap()[1], ["reach"]);
        assert_eq!(ds.f64_lists("phase_start_s").unwrap()[0], [-0.5]);
        let (width, v) = ds.vector("observation.state").unwrap();
        assert_eq!((width, v.len()), (2, 10));
        assert_eq!(v[6..], [1.0, 1.5, 2.0, 2.5]);

        let path = ds.stream_path(StreamKind::Depth, "observation.depth.scene");
        let mut d =
            FrameReader::spawn(Path::new("ffmpeg"), StreamKind::Depth, W, H, &path).unwrap();
        let mut mm = Vec::new();
        d.skip_to(1).unwrap();
        for f in 1..5 {
            d.next_depth_mm(&mut mm).unwrap();
            assert_eq!(mm, depth(f), "depth frame {f}");
        }
        assert!(d.next_depth_mm(&mut mm).is_err(), "only 5 frames");
        let path = ds.stream_path(StreamKind::Color, "observation.images.scene");
        let mut c =
            FrameReader::spawn(Path::new("ffmpeg"), StreamKind::Color, W, H, &path).unwrap();
        for f in 0..5u16 {
            let rgb = c.next_rgb8().unwrap();
            let want = f64::from(f * 40);
            let mean = rgb.iter().map(|x| f64::from(*x)).sum::<f64>() / rgb.len() as f64;
            assert!(
                (mean - want).abs() < 8.0,
                "colour frame {f}: {mean} for {want}"
            );
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn refuses_a_dataset_dexstudio_did_not_write() {
        let out = tmp("foreign");
        write(&out);
        let info_path = out.join("meta/info.json");
        let mut info: Value =
            serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
        info.as_object_mut().unwrap().remove("dexstudio");
        std::fs::write(&info_path, info.to_string()).unwrap();
        let e = LeRobotDataset::open(&out).unwrap_err().to_string();
        assert!(e.contains("no `dexstudio` section"), "{e}");
        assert!(e.contains("exported by `dexstudio export lerobot`"), "{e}");
        let e = LeRobotDataset::open(&out.join("meta"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no meta/info.json"), "{e}");
        let _ = std::fs::remove_dir_all(&out);
    }
}
