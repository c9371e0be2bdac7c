//! A LeRobot v3.0 dataset writer (the layout PyPI `lerobot` 0.4.4 reads;
//! docs/lerobot.md), and its reader for datasets it wrote ([`read`]).
//!
//! ```text
//! OUT/
//!   meta/info.json                       codebase_version "v3.0", fps, features, paths
//!   meta/stats.json                      per feature min/max/mean/std/count/q01…q99
//!   meta/tasks.parquet                   task_index, the task strings as the pandas index
//!   meta/episodes/chunk-000/file-000.parquet   one row per episode (+ extra columns)
//!   data/chunk-000/file-000.parquet      one row per frame
//!   videos/<key>/chunk-000/file-000.mp4  colour, H.264 yuv420p, episodes back to back
//!   depth/<key>/chunk-000/file-000.mkv   depth, ffvhuff gray16le (lossless), same frames
//! ```
//!
//! The writer knows nothing of episodes' contents: the caller gives the
//! features (names, shapes), then per episode its vector rows, its task,
//! its extra metadata columns, and pushes its frames into one
//! [`StreamSink`] per video stream (each an ffmpeg process, so streams can
//! be fed from threads of their own).
//!
//! Everything is written into `OUT.partial` and renamed to `OUT` by
//! [`LeRobotWriter::finish`]: an export that stops half way leaves no
//! directory that looks like a finished dataset. Replacing an existing
//! `OUT` (`overwrite`) happens only then, and only if `OUT` is a LeRobot
//! dataset (has `meta/info.json`) or empty.
//!
//! Limits: one data file, one file per video stream (no splitting at
//! LeRobot's 100 / 200 MB file sizes; its reader does not need it); no
//! per-episode `stats/…` columns (LeRobot's loader drops them anyway).

pub mod read;
mod stats;
pub mod table;
mod video;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};

pub use read::{FrameReader, LeRobotDataset};
pub use stats::{ColorHistogram, QUANTILES, vector_stats};
pub use table::{Column, Table};
pub use video::{StreamKind, check_ffmpeg};

use crate::error::{IoContext, RecorderError, Result};

/// The format version written.
pub const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's `DEFAULT_CHUNK_SIZE` (files per chunk directory).
pub const CHUNKS_SIZE: u64 = 1000;
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// Where the depth streams go (not a LeRobot feature: LeRobot has no
/// depth convention, and its video decoder would return 8 bits).
pub const DEPTH_PATH: &str = "depth/{depth_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mkv";
pub const TASKS_PATH: &str = "meta/tasks.parquet";
pub const EPISODES_PATH: &str = "meta/episodes/chunk-000/file-000.parquet";
const FIRST_FILE: &str = "chunk-000/file-000";
/// Written first into `OUT.partial`: a leftover directory with it is ours
/// to remove.
const PARTIAL_MARKER: &str = ".dexstudio-export-in-progress";

/// A float32 vector per frame (`observation.state`, `action`, ...).
#[derive(Clone, Debug, PartialEq)]
pub struct VectorFeature {
    pub key: String,
    /// One per dimension; the shape is `[names.len()]`.
    pub names: Vec<String>,
}

/// An image stream: a colour video feature, or a depth stream.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageFeature {
    pub key: String,
    pub width: u32,
    pub height: u32,
}

/// What the dataset holds.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetSpec {
    /// Frames per second (LeRobot's `fps` is an integer).
    pub fps: u32,
    /// `robot_type` in info.json (the hand).
    pub robot_type: String,
    pub vectors: Vec<VectorFeature>,
    /// int64 features of shape [1], one value per frame (dexstudio's
    /// `source_time_ns`), declared in info.json so LeRobot loads them.
    pub int_features: Vec<String>,
    /// Colour streams, `observation.images.<camera>`.
    pub videos: Vec<ImageFeature>,
    /// Depth streams, `observation.depth.<camera>` (millimetres).
    pub depths: Vec<ImageFeature>,
    /// Extra keys for info.json's `dexstudio` section (source, units, ...).
    pub info_extra: Value,
}

/// One extra per-episode metadata value (a column of the episodes table).
#[derive(Clone, Debug, PartialEq)]
pub enum Extra {
    I64(i64),
    Str(String),
    OptF64(Option<f64>),
    StrList(Vec<String>),
    F64List(Vec<f64>),
}

/// One episode's rows.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeData {
    pub task: String,
    /// Frames.
    pub len: usize,
    /// Per [`DatasetSpec::vectors`] entry, `len × names.len()` values,
    /// row-major.
    pub vectors: Vec<Vec<f32>>,
    /// Per [`DatasetSpec::int_features`] entry, `len` values.
    pub ints: Vec<Vec<i64>>,
    /// Extra columns of the episodes table, the same names and kinds for
    /// every episode.
    pub extra: Vec<(String, Extra)>,
}

/// One video stream of the dataset being written.
#[derive(Debug)]
pub struct StreamSink {
    encoder: video::Encoder,
    histogram: Option<ColorHistogram>,
}

impl StreamSink {
    pub fn kind(&self) -> StreamKind {
        self.encoder.kind
    }

    pub fn size(&self) -> (u32, u32) {
        (self.encoder.width, self.encoder.height)
    }

    /// The next frame of a colour stream, interleaved RGB8.
    pub fn push_rgb8(&mut self, rgb: &[u8]) -> Result<()> {
        self.encoder.push_rgb8(rgb)?;
        if let Some(h) = &mut self.histogram {
            h.add_rgb8(rgb);
        }
        Ok(())
    }

    /// The next frame of a depth stream, millimetres.
    pub fn push_depth_mm(&mut self, mm: &[u16]) -> Result<()> {
        self.encoder.push_depth_mm(mm)
    }
}

/// What [`LeRobotWriter::finish`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    pub root: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub bytes: u64,
}

#[derive(Debug)]
struct EpisodeRow {
    len: usize,
    task: String,
    from: usize,
}

/// Writes one LeRobot v3.0 dataset; see the module documentation.
#[derive(Debug)]
pub struct LeRobotWriter {
    out: PathBuf,
    partial: PathBuf,
    overwrite: bool,
    spec: DatasetSpec,
    sinks: Vec<StreamSink>,
    tasks: Vec<String>,
    vectors: Vec<Vec<f32>>,
    ints: Vec<Vec<i64>>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    task_index: Vec<i64>,
    episodes: Vec<EpisodeRow>,
    extra: Vec<(String, Column)>,
    /// A stream failed mid-episode: the videos no longer line up.
    poisoned: bool,
}

/// `OUT.partial` beside `OUT`.
pub fn partial_path(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".partial");
    out.with_file_name(name)
}

impl LeRobotWriter {
    /// Starts a dataset at `out` (written into `OUT.partial`), with ffmpeg
    /// from `ffmpeg` (a name on `PATH` or a path). Refuses an existing
    /// `out` unless `overwrite`, and then only a LeRobot dataset or an
    /// empty directory.
    pub fn create(out: &Path, spec: DatasetSpec, overwrite: bool, ffmpeg: &Path) -> Result<Self> {
        validate_spec(&spec)?;
        check_target(out, overwrite)?;
        if !spec.videos.is_empty() || !spec.depths.is_empty() {
            check_ffmpeg(ffmpeg)?;
        }
        let partial = partial_path(out);
        if partial.exists() {
            if !partial.join(PARTIAL_MARKER).exists() {
                return Err(RecorderError::OutputExists {
                    path: partial,
                    hint: " and is not an interrupted export of ours: move it away".into(),
                });
            }
            std::fs::remove_dir_all(&partial).at(&partial)?;
        }
        for dir in ["meta/episodes/chunk-000", "data/chunk-000"] {
            std::fs::create_dir_all(partial.join(dir)).at(&partial)?;
        }
        std::fs::write(partial.join(PARTIAL_MARKER), b"").at(&partial)?;
        let mut sinks = Vec::new();
        for (kind, features, dir) in [
            (StreamKind::Color, &spec.videos, "videos"),
            (StreamKind::Depth, &spec.depths, "depth"),
        ] {
            for f in features {
                let d = partial.join(dir).join(&f.key).join("chunk-000");
                std::fs::create_dir_all(&d).at(&d)?;
                let path = d.join(format!("file-000.{}", kind.extension()));
                sinks.push(StreamSink {
                    encoder: video::Encoder::spawn(
                        ffmpeg, kind, f.width, f.height, spec.fps, &path,
                    )?,
                    histogram: (kind == StreamKind::Color).then(ColorHistogram::default),
                });
            }
        }
        Ok(Self {
            out: out.to_path_buf(),
            partial,
            overwrite,
            vectors: vec![Vec::new(); spec.vectors.len()],
            ints: vec![Vec::new(); spec.int_features.len()],
            spec,
            sinks,
            tasks: Vec::new(),
            frame_index: Vec::new(),
            episode_index: Vec::new(),
            task_index: Vec::new(),
            episodes: Vec::new(),
            extra: Vec::new(),
            poisoned: false,
        })
    }

    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// Appends one episode: its rows, then `fill` pushes exactly `ep.len`
    /// frames into every sink ([`DatasetSpec::videos`] then
    /// [`DatasetSpec::depths`], in order). If `fill` fails the writer is
    /// unusable (the streams no longer line up) and the export must stop.
    pub fn write_episode(
        &mut self,
        ep: EpisodeData,
        fill: impl FnOnce(&mut [StreamSink]) -> Result<()>,
    ) -> Result<()> {
        let what = format!("episode {} of the export", self.episodes.len());
        let invalid = |reason: String| RecorderError::Invalid {
            what: what.clone(),
            reason,
        };
        if self.poisoned {
            return Err(invalid("an earlier episode's frames failed".into()));
        }
        if ep.len == 0 {
            return Err(invalid("no frames".into()));
        }
        if ep.vectors.len() != self.spec.vectors.len() {
            return Err(invalid(format!(
                "{} vector features; the dataset has {}",
                ep.vectors.len(),
                self.spec.vectors.len()
            )));
        }
        for (v, f) in ep.vectors.iter().zip(&self.spec.vectors) {
            if v.len() != ep.len * f.names.len() {
                return Err(invalid(format!(
                    "{}: {} values for {} frames of {}",
                    f.key,
                    v.len(),
                    ep.len,
                    f.names.len()
                )));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(invalid(format!(
                    "{}: a non-finite value at frame {}, {}",
                    f.key,
                    i / f.names.len(),
                    f.names[i % f.names.len()]
                )));
            }
        }
        if ep.ints.len() != self.spec.int_features.len() {
            return Err(invalid(format!(
                "{} int64 features; the dataset has {}",
                ep.ints.len(),
                self.spec.int_features.len()
            )));
        }
        for (v, k) in ep.ints.iter().zip(&self.spec.int_features) {
            if v.len() != ep.len {
                return Err(invalid(format!(
                    "{k}: {} values for {} frames",
                    v.len(),
                    ep.len
                )));
            }
        }
        self.check_extra(&ep.extra).map_err(invalid)?;

        let before: Vec<u64> = self.sinks.iter().map(|s| s.encoder.frames).collect();
        self.poisoned = true;
        fill(&mut self.sinks)?;
        for (s, b) in self.sinks.iter().zip(before) {
            if s.encoder.frames != b + ep.len as u64 {
                return Err(invalid(format!(
                    "{} got {} frames; the episode has {}",
                    s.encoder.path.display(),
                    s.encoder.frames - b,
                    ep.len
                )));
            }
        }
        self.poisoned = false;

        let task = match self.tasks.iter().position(|t| *t == ep.task) {
            Some(i) => i,
            None => {
                self.tasks.push(ep.task.clone());
                self.tasks.len() - 1
            }
        };
        let e = self.episodes.len();
        let from = self.frame_index.len();
        for (acc, v) in self.vectors.iter_mut().zip(ep.vectors) {
            acc.extend(v);
        }
        for (acc, v) in self.ints.iter_mut().zip(ep.ints) {
            acc.extend(v);
        }
        for i in 0..ep.len {
            self.frame_index.push(i as i64);
            self.episode_index.push(e as i64);
            self.task_index.push(task as i64);
        }
        for ((_, col), (_, value)) in self.extra.iter_mut().zip(ep.extra) {
            match (col, value) {
                (Column::I64(c), Extra::I64(v)) => c.push(v),
                (Column::Str(c), Extra::Str(v)) => c.push(v),
                (Column::OptF64(c), Extra::OptF64(v)) => c.push(v),
                (Column::StrList(c), Extra::StrList(v)) => c.push(v),
                (Column::F64List(c), Extra::F64List(v)) => c.push(v),
                _ => unreachable!("checked by check_extra"),
            }
        }
        self.episodes.push(EpisodeRow {
            len: ep.len,
            task: ep.task,
            from,
        });
        Ok(())
    }

    /// The first episode fixes the extra columns; later ones must match.
    fn check_extra(&mut self, extra: &[(String, Extra)]) -> std::result::Result<(), String> {
        if self.episodes.is_empty() && self.extra.is_empty() {
            for (name, v) in extra {
                if RESERVED_COLUMNS.contains(&name.as_str()) || name.contains('/') {
                    return Err(format!("extra column {name:?} clashes with LeRobot's"));
                }
                self.extra.push((
                    name.clone(),
                    match v {
                        Extra::I64(_) => Column::I64(Vec::new()),
                        Extra::Str(_) => Column::Str(Vec::new()),
                        Extra::OptF64(_) => Column::OptF64(Vec::new()),
                        Extra::StrList(_) => Column::StrList(Vec::new()),
                        Extra::F64List(_) => Column::F64List(Vec::new()),
                    },
                ));
            }
            return Ok(());
        }
        let same = extra.len() == self.extra.len()
            && extra.iter().zip(&self.extra).all(|((n, v), (cn, c))| {
                n == cn
                    && matches!(
                        (v, c),
                        (Extra::I64(_), Column::I64(_))
                            | (Extra::Str(_), Column::Str(_))
                            | (Extra::OptF64(_), Column::OptF64(_))
                            | (Extra::StrList(_), Column::StrList(_))
                            | (Extra::F64List(_), Column::F64List(_))
                    )
            });
        if same {
            Ok(())
        } else {
            Err("its extra columns differ from the first episode's".into())
        }
    }

    /// Closes the streams, writes the tables and the metadata, and renames
    /// `OUT.partial` to `OUT`.
    pub fn finish(self) -> Result<ExportSummary> {
        let Self {
            out,
            partial,
            overwrite,
            spec,
            sinks,
            tasks,
            vectors,
            ints,
            frame_index,
            episode_index,
            task_index,
            episodes,
            extra,
            poisoned,
        } = self;
        if poisoned {
            return Err(RecorderError::Export {
                path: partial,
                reason: "an episode's frames failed; the export is incomplete".into(),
            });
        }
        if episodes.is_empty() {
            return Err(RecorderError::Export {
                path: partial,
                reason: "no episodes to export".into(),
            });
        }
        let mut histograms = Vec::new();
        for s in sinks {
            histograms.push(s.histogram);
            s.encoder.finish()?;
        }
        let fps = f64::from(spec.fps);
        let frames = frame_index.len();
        let timestamp: Vec<f32> = frame_index
            .iter()
            .map(|i| (*i as f64 / fps) as f32)
            .collect();
        let index: Vec<i64> = (0..frames as i64).collect();

        // data/chunk-000/file-000.parquet
        let mut data = Table::default();
        for (f, v) in spec.vectors.iter().zip(&vectors) {
            data.push(
                f.key.clone(),
                Column::F32Fixed {
                    width: f.names.len(),
                    values: v.clone(),
                },
            );
        }
        data.push("timestamp", Column::F32(timestamp.clone()));
        data.push("frame_index", Column::I64(frame_index.clone()));
        data.push("episode_index", Column::I64(episode_index.clone()));
        data.push("index", Column::I64(index.clone()));
        data.push("task_index", Column::I64(task_index.clone()));
        for (k, v) in spec.int_features.iter().zip(&ints) {
            data.push(k.clone(), Column::I64(v.clone()));
        }
        data.write(&partial.join(DATA_PATH_0))?;

        // meta/episodes/chunk-000/file-000.parquet
        let mut eps = Table::default();
        let n = episodes.len();
        let zeros = || Column::I64(vec![0; n]);
        eps.push("episode_index", Column::I64((0..n as i64).collect()));
        eps.push(
            "tasks",
            Column::StrList(episodes.iter().map(|e| vec![e.task.clone()]).collect()),
        );
        eps.push(
            "length",
            Column::I64(episodes.iter().map(|e| e.len as i64).collect()),
        );
        eps.push("data/chunk_index", zeros());
        eps.push("data/file_index", zeros());
        eps.push(
            "dataset_from_index",
            Column::I64(episodes.iter().map(|e| e.from as i64).collect()),
        );
        eps.push(
            "dataset_to_index",
            Column::I64(episodes.iter().map(|e| (e.from + e.len) as i64).collect()),
        );
        let from_s: Vec<f64> = episodes.iter().map(|e| e.from as f64 / fps).collect();
        let to_s: Vec<f64> = episodes
            .iter()
            .map(|e| (e.from + e.len) as f64 / fps)
            .collect();
        for (dir, features) in [("videos", &spec.videos), ("depth", &spec.depths)] {
            for f in features {
                eps.push(format!("{dir}/{}/chunk_index", f.key), zeros());
                eps.push(format!("{dir}/{}/file_index", f.key), zeros());
                eps.push(
                    format!("{dir}/{}/from_timestamp", f.key),
                    Column::F64(from_s.clone()),
                );
                eps.push(
                    format!("{dir}/{}/to_timestamp", f.key),
                    Column::F64(to_s.clone()),
                );
            }
        }
        eps.push("meta/episodes/chunk_index", zeros());
        eps.push("meta/episodes/file_index", zeros());
        for (name, col) in extra {
            eps.push(name, col);
        }
        eps.write(&partial.join(EPISODES_PATH))?;

        // meta/tasks.parquet: task_index with the tasks as pandas' index.
        let mut t = Table::default();
        t.push("task_index", Column::I64((0..tasks.len() as i64).collect()));
        t.push("__index_level_0__", Column::Str(tasks.clone()));
        t.metadata
            .insert("pandas".into(), table::pandas_index_metadata("task_index"));
        t.write(&partial.join(TASKS_PATH))?;

        // meta/stats.json
        let mut st = serde_json::Map::new();
        for (f, v) in spec.vectors.iter().zip(&vectors) {
            let v: Vec<f64> = v.iter().map(|x| f64::from(*x)).collect();
            st.insert(f.key.clone(), vector_stats(&v, f.names.len()));
        }
        for (f, h) in spec.videos.iter().zip(&histograms) {
            if let Some(h) = h {
                st.insert(f.key.clone(), h.stats());
            }
        }
        let as_f64 = |v: &[i64]| v.iter().map(|x| *x as f64).collect::<Vec<_>>();
        let ts: Vec<f64> = timestamp.iter().map(|x| f64::from(*x)).collect();
        st.insert("timestamp".into(), vector_stats(&ts, 1));
        st.insert("frame_index".into(), vector_stats(&as_f64(&frame_index), 1));
        st.insert(
            "episode_index".into(),
            vector_stats(&as_f64(&episode_index), 1),
        );
        st.insert("index".into(), vector_stats(&as_f64(&index), 1));
        st.insert("task_index".into(), vector_stats(&as_f64(&task_index), 1));
        for (k, v) in spec.int_features.iter().zip(&ints) {
            st.insert(k.clone(), vector_stats(&as_f64(v), 1));
        }
        write_json(&partial.join("meta/stats.json"), &Value::Object(st))?;

        // meta/info.json
        let info = info_json(&spec, n, frames, tasks.len());
        write_json(&partial.join("meta/info.json"), &info)?;

        std::fs::remove_file(partial.join(PARTIAL_MARKER)).at(&partial)?;
        let bytes = dir_size(&partial);
        if out.exists() {
            debug_assert!(overwrite, "check_target refused it");
            let mut old = out
                .file_name()
                .map(|n| n.to_os_string())
                .unwrap_or_default();
            old.push(".replaced");
            let old = out.with_file_name(old);
            if old.exists() {
                std::fs::remove_dir_all(&old).at(&old)?;
            }
            std::fs::rename(&out, &old).at(&out)?;
            std::fs::rename(&partial, &out).at(&partial)?;
            std::fs::remove_dir_all(&old).at(&old)?;
        } else {
            std::fs::rename(&partial, &out).at(&partial)?;
        }
        Ok(ExportSummary {
            root: out,
            episodes: n,
            frames,
            tasks: tasks.len(),
            bytes,
        })
    }
}

const DATA_PATH_0: &str = "data/chunk-000/file-000.parquet";

/// Columns LeRobot's episodes table uses itself.
const RESERVED_COLUMNS: [&str; 5] = [
    "episode_index",
    "tasks",
    "length",
    "dataset_from_index",
    "dataset_to_index",
];

fn validate_spec(spec: &DatasetSpec) -> Result<()> {
    let bad = |reason: String| {
        Err(RecorderError::Invalid {
            what: "the LeRobot dataset's features".into(),
            reason,
        })
    };
    if spec.fps == 0 {
        return bad("fps 0".into());
    }
    let mut keys: Vec<&str> = [
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ]
    .into_iter()
    .collect();
    for k in spec
        .vectors
        .iter()
        .map(|f| f.key.as_str())
        .chain(spec.int_features.iter().map(String::as_str))
        .chain(spec.videos.iter().map(|f| f.key.as_str()))
        .chain(spec.depths.iter().map(|f| f.key.as_str()))
    {
        // LeRobot refuses '/' in feature names; keys are also directories.
        if k.is_empty() || k.contains(['/', '\\']) || k.starts_with('.') {
            return bad(format!("feature key {k:?}"));
        }
        if keys.contains(&k) {
            return bad(format!("feature key {k:?} twice"));
        }
        keys.push(k);
    }
    if let Some(f) = spec.vectors.iter().find(|f| f.names.is_empty()) {
        return bad(format!("{} has no dimensions", f.key));
    }
    Ok(())
}

fn check_target(out: &Path, overwrite: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !overwrite {
        return Err(RecorderError::OutputExists {
            path: out.to_path_buf(),
            hint: " (pass --overwrite to replace it)".into(),
        });
    }
    let is_dataset = out.join("meta/info.json").is_file();
    let is_empty = out.is_dir() && std::fs::read_dir(out).at(out)?.next().is_none();
    if !is_dataset && !is_empty {
        return Err(RecorderError::OutputExists {
            path: out.to_path_buf(),
            hint: " and is not a LeRobot dataset (no meta/info.json) or an empty directory: \
                   not replaced"
                .into(),
        });
    }
    Ok(())
}

fn info_json(spec: &DatasetSpec, episodes: usize, frames: usize, tasks: usize) -> Value {
    let mut features = serde_json::Map::new();
    for f in &spec.vectors {
        features.insert(
            f.key.clone(),
            json!({"dtype": "float32", "shape": [f.names.len()], "names": f.names}),
        );
    }
    for f in &spec.videos {
        features.insert(
            f.key.clone(),
            json!({
                "dtype": "video",
                "shape": [f.height, f.width, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": f.height,
                    "video.width": f.width,
                    "video.codec": StreamKind::Color.codec(),
                    "video.pix_fmt": StreamKind::Color.pix_fmt(),
                    "video.is_depth_map": false,
                    "video.fps": spec.fps,
                    "video.channels": 3,
                    "has_audio": false
                }
            }),
        );
    }
    for (k, dtype) in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        features.insert(
            k.into(),
            json!({"dtype": dtype, "shape": [1], "names": null}),
        );
    }
    for k in &spec.int_features {
        features.insert(
            k.clone(),
            json!({"dtype": "int64", "shape": [1], "names": null}),
        );
    }
    let depth: BTreeMap<&str, Value> = spec
        .depths
        .iter()
        .map(|f| {
            (
                f.key.as_str(),
                json!({
                    "shape": [f.height, f.width, 1],
                    "dtype": "uint16",
                    "unit": "mm",
                    "no_return": 0,
                    "codec": StreamKind::Depth.codec(),
                    "pix_fmt": StreamKind::Depth.pix_fmt(),
                    "lossless": true
                }),
            )
        })
        .collect();
    let mut dex = json!({
        "depth_path": DEPTH_PATH,
        "depth": depth,
    });
    if let (Some(d), Value::Object(extra)) = (dex.as_object_mut(), &spec.info_extra) {
        for (k, v) in extra {
            d.insert(k.clone(), v.clone());
        }
    }
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": spec.robot_type,
        "total_episodes": episodes,
        "total_frames": frames,
        "total_tasks": tasks,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": spec.fps,
        "splits": {"train": format!("0:{episodes}")},
        "data_path": DATA_PATH,
        "video_path": if spec.videos.is_empty() { Value::Null } else { json!(VIDEO_PATH) },
        "features": features,
        "dexstudio": dex,
    })
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| RecorderError::Export {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    std::fs::write(path, text).at(path)
}

fn dir_size(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => dir_size(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

/// The first file of a stream, relative to the dataset root.
pub fn stream_file(kind: StreamKind, key: &str) -> String {
    match kind {
        StreamKind::Color => format!("videos/{key}/{FIRST_FILE}.mp4"),
        StreamKind::Depth => format!("depth/{key}/{FIRST_FILE}.mkv"),
    }
}

#[cfg(test)]
mod tests;
