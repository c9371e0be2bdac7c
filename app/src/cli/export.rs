//! `dexstudio export lerobot`: recorded episodes → a LeRobot v3.0 dataset
//! (docs/lerobot.md), written by [`recorder::lerobot`].
//!
//! One row per output step. The steps are the session ticks (`/latent`)
//! from the first tick at which every stream has a message (end effector,
//! contact, torque, each camera's colour and depth) to the last; with
//! `--fps F` the output steps are `1/F` apart and each takes the latest tick
//! at or before it (within a tenth of a step). State and action come from
//! the policy's own builder ([`crate::policy::dataset::policy_steps`]), at
//! every tick, so ψ_{t−1} is the previous *tick*'s latent whatever `F`.
//! Each camera's frame is the latest at or before the row's tick, at full
//! resolution. Nothing is trimmed: trim points, phases and annotated
//! segments travel as episode columns, in seconds on the rows' `timestamp`
//! clock.
//!
//! Refused: an existing `--out` (unless `--overwrite`), episodes of
//! different hands, camera sets or image sizes in one export (the message
//! names them; export each group with `--episodes`), episodes at different
//! tick rates without `--fps`. Skipped with the reason printed: files that
//! cannot be read (truncated: `dexstudio repair` first), episodes lacking a
//! stream, with no tick once every stream has started, and with
//! `--only-success` those not labelled a success.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Subcommand};
use control::policy::spec::{ACTION_DIM, N_FINGERS, STEP_DIM, action_names, offset, state_names};
use indicatif::{ProgressBar, ProgressStyle};
use recorder::lerobot::{
    DatasetSpec, EpisodeData, Extra, ImageFeature, LeRobotWriter, StreamKind, StreamSink,
    VectorFeature,
};
use recorder::schema::{topic, v1};
use recorder::{EpisodeReader, Outcome};
use retarget::latent::LatentModel;

use crate::policy::dataset::policy_steps;

#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// A LeRobot v3.0 dataset (PyPI `lerobot` 0.4.4's layout): state,
    /// action, contact channels, cameras as videos, depth losslessly.
    Lerobot(LerobotArgs),
}

#[derive(Debug, Args)]
pub struct LerobotArgs {
    /// Episode files (.mcap) or directories of them.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// The dataset directory to write (refused if it exists, unless
    /// --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Output frame rate, Hz (default: the episodes' session tick rate).
    #[arg(long)]
    pub fps: Option<u32>,
    /// Only episodes labelled a success.
    #[arg(long)]
    pub only_success: bool,
    /// Which episodes, by position in the sorted file list from 0:
    /// `0-9,12,20-`.
    #[arg(long, value_name = "SELECTOR")]
    pub episodes: Option<String>,
    /// Replace --out if it is a LeRobot dataset (only once the new one is
    /// complete).
    #[arg(long)]
    pub overwrite: bool,
    /// The ffmpeg to encode the videos with.
    #[arg(long, default_value = "ffmpeg")]
    pub ffmpeg: PathBuf,
}

pub fn run(cmd: &ExportCommand) -> Result<()> {
    match cmd {
        ExportCommand::Lerobot(args) => run_lerobot(args).map(|_| ()),
    }
}

/// What an export did.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    pub summary: recorder::lerobot::ExportSummary,
    pub skipped: Vec<(PathBuf, String)>,
    /// The exported episodes' recorded duration, s, and the MCAPs' size.
    pub source_s: f64,
    pub source_bytes: u64,
    pub elapsed_s: f64,
}

/// One camera of an episode: which of its streams it has, and their sizes.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct CameraStreams {
    name: String,
    color: Option<(u32, u32)>,
    depth: Option<(u32, u32)>,
}

/// An episode that passed the first look.
#[derive(Debug)]
struct Candidate {
    path: PathBuf,
    hand: String,
    joints: Vec<String>,
    cameras: Vec<CameraStreams>,
    tick_hz: f64,
}

pub fn run_lerobot(args: &LerobotArgs) -> Result<ExportReport> {
    let start = Instant::now();
    let mut files = Vec::new();
    for p in &args.paths {
        files.extend(
            recorder::catalog::mcap_files(p, "an episode")
                .with_context(|| format!("listing the episodes of {}", p.display()))?,
        );
    }
    files.sort();
    files.dedup();
    if let Some(sel) = &args.episodes {
        files = select(&files, sel)?;
    }
    ensure!(!files.is_empty(), "no episodes to export");
    if args.out.exists() && !args.overwrite {
        bail!(
            "{} exists (pass --overwrite to replace it)",
            args.out.display()
        );
    }

    let mut skipped = Vec::new();
    let mut candidates = Vec::new();
    for f in &files {
        match first_look(f, args.only_success) {
            Ok(Ok(c)) => candidates.push(c),
            Ok(Err(why)) | Err(why) => {
                eprintln!("skipping {}: {why}", f.display());
                skipped.push((f.clone(), why));
            }
        }
    }
    ensure!(
        !candidates.is_empty(),
        "none of the {} episodes can be exported",
        files.len()
    );
    refuse_mixed(&candidates, "hands", |c| c.hand.clone())?;
    refuse_mixed(&candidates, "camera sets", |c| camera_label(&c.cameras))?;
    let fps = match args.fps {
        Some(0) => bail!("--fps 0"),
        Some(f) => f,
        None => tick_fps(&candidates)?,
    };

    let first = &candidates[0];
    let spec = dataset_spec(first, fps);
    let mut writer = LeRobotWriter::create(&args.out, spec, args.overwrite, &args.ffmpeg)?;
    let mut decoder = LatentModel::default_model().context("loading the latent decoder")?;
    let bar = ProgressBar::new(candidates.len() as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {msg} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    let (mut source_s, mut source_bytes) = (0.0, 0);
    for c in &candidates {
        bar.set_message(
            c.path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
        match load_episode(c, fps, &mut decoder) {
            Ok(ep) => {
                source_s += ep.duration_s;
                source_bytes += std::fs::metadata(&c.path).map_or(0, |m| m.len());
                let (data, streams) = (ep.data, ep.streams);
                writer
                    .write_episode(data, |sinks| fill_streams(sinks, &streams))
                    .with_context(|| format!("writing {}", c.path.display()))?;
            }
            Err(e) => {
                let why = crate::cli::error_line(&e);
                bar.suspend(|| eprintln!("skipping {}: {why}", c.path.display()));
                skipped.push((c.path.clone(), why));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let summary = writer
        .finish()
        .with_context(|| format!("finishing {}", args.out.display()))?;
    let elapsed_s = start.elapsed().as_secs_f64();
    println!(
        "{}: {} episodes, {} frames at {fps} Hz, {} task(s), {:.1} MiB ({:.2}× the MCAPs' {:.1} MiB); \
         {:.1} s for {:.1} s of episodes ({:.1}× real time){}",
        summary.root.display(),
        summary.episodes,
        summary.frames,
        summary.tasks,
        summary.bytes as f64 / (1 << 20) as f64,
        summary.bytes as f64 / source_bytes.max(1) as f64,
        source_bytes as f64 / (1 << 20) as f64,
        elapsed_s,
        source_s,
        source_s / elapsed_s.max(1e-9),
        if skipped.is_empty() {
            String::new()
        } else {
            format!("; {} skipped", skipped.len())
        }
    );
    Ok(ExportReport {
        summary,
        skipped,
        source_s,
        source_bytes,
        elapsed_s,
    })
}

/// `0-9,12,20-` → those positions of `files`.
fn select(files: &[PathBuf], selector: &str) -> Result<Vec<PathBuf>> {
    let n = files.len();
    let mut keep = vec![false; n];
    for part in selector.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let parse = |s: &str| -> Result<usize> {
            s.trim()
                .parse()
                .with_context(|| format!("--episodes {selector:?}: {s:?} is not a position"))
        };
        let (a, b) = match part.split_once('-') {
            Some((a, "")) => (parse(a)?, n.saturating_sub(1)),
            Some((a, b)) => (parse(a)?, parse(b)?),
            None => (parse(part)?, parse(part)?),
        };
        ensure!(
            a <= b && b < n,
            "--episodes {selector:?}: {part} is outside the {n} episodes (0-{})",
            n.saturating_sub(1)
        );
        keep[a..=b].iter_mut().for_each(|k| *k = true);
    }
    Ok(files
        .iter()
        .zip(keep)
        .filter(|(_, k)| *k)
        .map(|(f, _)| f.clone())
        .collect())
}

/// Reads what the checks across episodes need; `Ok(Err(why))` skips.
fn first_look(
    path: &Path,
    only_success: bool,
) -> std::result::Result<Result<Candidate, String>, String> {
    let fail = |e: &dyn std::fmt::Display| e.to_string();
    let mut reader = EpisodeReader::open(path).map_err(|e| fail(&e))?;
    let meta = reader.meta().map_err(|e| fail(&e))?;
    if only_success && meta.outcome != Outcome::Success {
        return Ok(Err(format!(
            "outcome {} (--only-success)",
            meta.outcome.name()
        )));
    }
    let channels = reader.channels();
    let count = |t: &str| {
        channels
            .iter()
            .find(|c| c.topic == t)
            .map_or(0, |c| c.messages)
    };
    for t in [
        topic::LATENT,
        topic::END_EFFECTOR,
        topic::CONTACT,
        topic::TORQUE,
    ] {
        if count(t) == 0 {
            return Ok(Err(format!("no {t} messages")));
        }
    }
    let hand = reader.hand().map_err(|e| fail(&e))?;
    let mut cameras = Vec::new();
    for name in reader.camera_names() {
        let mut cam = CameraStreams {
            name: name.clone(),
            color: None,
            depth: None,
        };
        for (kind, t) in [
            (StreamKind::Color, topic::camera_color(&name)),
            (StreamKind::Depth, topic::camera_depth(&name)),
        ] {
            if count(&t) == 0 {
                continue;
            }
            let first = reader
                .messages(&[t.as_str()])
                .map_err(|e| fail(&e))?
                .next()
                .transpose()
                .map_err(|e| fail(&e))?;
            let Some(m) = first else { continue };
            let size = match kind {
                StreamKind::Color => recorder::image::compressed_image_data(&m.data)
                    .and_then(|png| recorder::image::decode_png_rgb8(&png))
                    .map(|(w, h, _)| (w, h))
                    .map_err(|e| format!("{t}: {e}"))?,
                StreamKind::Depth => recorder::image::decode_depth_mm(&m.data)
                    .map(|(w, h, _)| (w, h))
                    .map_err(|e| format!("{t}: {e}"))?,
            };
            match kind {
                StreamKind::Color => cam.color = Some(size),
                StreamKind::Depth => cam.depth = Some(size),
            }
        }
        if cam.color.is_some() || cam.depth.is_some() {
            cameras.push(cam);
        }
    }
    cameras.sort();
    // The tick rate from the first ticks (the first chunks only).
    let tick_ns: Vec<u64> = reader
        .messages(&[topic::LATENT])
        .map_err(|e| fail(&e))?
        .take(64)
        .map(|m| m.map(|m| m.log_time_ns))
        .collect::<recorder::Result<_>>()
        .map_err(|e| fail(&e))?;
    let mut gaps: Vec<u64> = tick_ns.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort_unstable();
    let Some(&median) = gaps.get(gaps.len() / 2).filter(|g| **g > 0) else {
        return Ok(Err(format!("{} ticks: no tick rate", tick_ns.len())));
    };
    Ok(Ok(Candidate {
        path: path.to_path_buf(),
        hand: hand.info.name.clone(),
        joints: hand.info.joint_names.clone(),
        cameras,
        tick_hz: 1e9 / median as f64,
    }))
}

fn camera_label(cameras: &[CameraStreams]) -> String {
    let size = |s: Option<(u32, u32)>| s.map_or("-".to_string(), |(w, h)| format!("{w}×{h}"));
    cameras
        .iter()
        .map(|c| {
            format!(
                "{} (colour {}, depth {})",
                c.name,
                size(c.color),
                size(c.depth)
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Refuses candidates that differ in `key`, naming the episodes of each.
fn refuse_mixed(cands: &[Candidate], what: &str, key: impl Fn(&Candidate) -> String) -> Result<()> {
    let mut groups: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for c in cands {
        groups.entry(key(c)).or_default().push(
            c.path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        );
    }
    if groups.len() > 1 {
        let list: Vec<String> = groups
            .iter()
            .map(|(k, eps)| format!("{k}: {}", eps.join(", ")))
            .collect();
        bail!(
            "the episodes mix {what}, and one LeRobot dataset has one feature layout; \
             export each group on its own (--episodes): {}",
            list.join("; ")
        );
    }
    Ok(())
}

/// The episodes' common tick rate as an integer fps.
fn tick_fps(cands: &[Candidate]) -> Result<u32> {
    let hz = cands[0].tick_hz;
    if let Some(c) = cands.iter().find(|c| (c.tick_hz - hz).abs() > 0.01 * hz) {
        bail!(
            "{} ticks at {:.2} Hz and {} at {:.2} Hz: give the output rate with --fps",
            cands[0].path.display(),
            hz,
            c.path.display(),
            c.tick_hz
        );
    }
    let fps = hz.round();
    ensure!(
        fps >= 1.0 && (fps - hz).abs() < 0.01 * hz,
        "the session ticks at {hz:.3} Hz, not a whole number (LeRobot's fps is): give --fps"
    );
    Ok(fps as u32)
}

const FINGER_AXES: [&str; 3] = ["x", "y", "z"];

fn dataset_spec(c: &Candidate, fps: u32) -> DatasetSpec {
    let fingers = control::policy::spec::FINGERS;
    let per_finger = |what: &str, parts: [&str; 3]| -> Vec<String> {
        fingers
            .iter()
            .flat_map(|f| parts.map(|p| format!("{what}.{f}.{p}")))
            .collect()
    };
    let mut vectors = vec![
        VectorFeature {
            key: "observation.state".into(),
            names: state_names(),
        },
        VectorFeature {
            key: "action".into(),
            names: action_names(),
        },
        VectorFeature {
            key: "observation.force".into(),
            names: per_finger("force", FINGER_AXES),
        },
        VectorFeature {
            key: "observation.descriptors".into(),
            names: per_finger("descriptor", ["c", "rho", "lateral"]),
        },
    ];
    if !c.joints.is_empty() {
        vectors.push(VectorFeature {
            key: "observation.torque".into(),
            names: c.joints.clone(),
        });
    }
    let feature = |prefix: &str, name: &str, (width, height): (u32, u32)| ImageFeature {
        key: format!("{prefix}.{name}"),
        width,
        height,
    };
    DatasetSpec {
        fps,
        robot_type: c.hand.clone(),
        vectors,
        videos: c
            .cameras
            .iter()
            .filter_map(|k| Some(feature("observation.images", &k.name, k.color?)))
            .collect(),
        depths: c
            .cameras
            .iter()
            .filter_map(|k| Some(feature("observation.depth", &k.name, k.depth?)))
            .collect(),
        info_extra: serde_json::json!({
            "exporter": format!("dexstudio {}", env!("CARGO_PKG_VERSION")),
            "units": {
                "observation.state": "docs/policy.md: m, rotation columns, N, descriptors, ψ, 0/1",
                "observation.force": "N, hand root frame",
                "observation.torque": "N·m, positive closing",
                "action": "ψ, end-effector target (m, rotation columns, world)"
            }
        }),
    }
}

/// One stream's recorded frames and, per row, which of them.
struct StreamFrames {
    kind: StreamKind,
    /// `foxglove.CompressedImage` (PNG) or `foxglove.RawImage` messages.
    frames: Vec<Vec<u8>>,
    at: Vec<usize>,
}

struct LoadedEpisode {
    data: EpisodeData,
    streams: Vec<StreamFrames>,
    duration_s: f64,
}

/// The latest of `times` (sorted) at or before `t`.
fn latest_index(times: &[u64], t: u64) -> Option<usize> {
    times.partition_point(|x| *x <= t).checked_sub(1)
}

fn load_episode(c: &Candidate, fps: u32, decoder: &mut LatentModel) -> Result<LoadedEpisode> {
    let mut reader = EpisodeReader::open(&c.path)?;
    let meta = reader.meta()?;
    let annotations = reader.annotations()?.unwrap_or_default();
    let hand = reader.hand()?;

    // Frames: colour in `videos` order, then depth in `depths` order, as
    // the dataset spec lists them. Every topic in one pass over the chunks.
    let mut stream_topics = Vec::new();
    for kind in [StreamKind::Color, StreamKind::Depth] {
        for cam in &c.cameras {
            match kind {
                StreamKind::Color if cam.color.is_some() => {
                    stream_topics.push((kind, topic::camera_color(&cam.name)));
                }
                StreamKind::Depth if cam.depth.is_some() => {
                    stream_topics.push((kind, topic::camera_depth(&cam.name)));
                }
                _ => {}
            }
        }
    }
    let mut wanted = vec![
        topic::LATENT,
        topic::END_EFFECTOR,
        topic::CONTACT,
        topic::TORQUE,
        topic::PHASE,
    ];
    wanted.extend(stream_topics.iter().map(|(_, t)| t.as_str()));
    let mut raw = reader.messages_by_topic(&wanted)?;
    let mut take = |t: &str| raw.remove(t).unwrap_or_default();
    let latents = reader.decode_topic::<v1::Latent>(topic::LATENT, &take(topic::LATENT))?;
    let ee =
        reader.decode_topic::<v1::EndEffector>(topic::END_EFFECTOR, &take(topic::END_EFFECTOR))?;
    let contact = reader.decode_topic::<v1::Contact>(topic::CONTACT, &take(topic::CONTACT))?;
    let torque = reader.decode_topic::<v1::JointTorque>(topic::TORQUE, &take(topic::TORQUE))?;
    let phases = reader.decode_topic::<v1::TaskPhase>(topic::PHASE, &take(topic::PHASE))?;
    for (t, n) in [
        (topic::LATENT, latents.len()),
        (topic::END_EFFECTOR, ee.len()),
        (topic::CONTACT, contact.len()),
        (topic::TORQUE, torque.len()),
    ] {
        ensure!(n > 0, "no {t} messages");
    }
    let mut streams = Vec::new();
    let mut starts = vec![ee[0].0, contact[0].0, torque[0].0];
    let mut times = Vec::new();
    for (kind, t) in &stream_topics {
        let frames = take(t);
        ensure!(!frames.is_empty(), "no {t} frames");
        starts.push(frames[0].0);
        times.push(frames.iter().map(|(t, _)| *t).collect::<Vec<u64>>());
        streams.push(StreamFrames {
            kind: *kind,
            frames: frames.into_iter().map(|(_, b)| b).collect(),
            at: Vec::new(),
        });
    }
    let start_ns = starts.into_iter().max().unwrap_or(0);
    let ticks: Vec<&(u64, v1::Latent)> = latents.iter().filter(|(t, _)| *t >= start_ns).collect();
    ensure!(
        !ticks.is_empty(),
        "no tick after every stream has started ({:.2} s in)",
        start_ns.saturating_sub(meta.start_ns) as f64 * 1e-9
    );
    let (states, actions) = policy_steps(&hand, &ticks, &ee, &contact, decoder)?;

    // Output rows: every 1/fps from the first tick, the latest tick at or
    // before each (a tenth of a step's slack for clock jitter).
    let tick_ns: Vec<u64> = ticks.iter().map(|(t, _)| *t).collect();
    let (t0, t_end) = (tick_ns[0], tick_ns[tick_ns.len() - 1]);
    let step_ns = 1e9 / f64::from(fps);
    let slack_ns = (step_ns / 10.0) as u64;
    let mut rows = Vec::new();
    for k in 0u64.. {
        let t = t0 + (k as f64 * step_ns).round() as u64;
        if t > t_end + slack_ns {
            break;
        }
        rows.push(latest_index(&tick_ns, t + slack_ns).unwrap_or(0));
    }
    let n = rows.len();

    let joints = c.joints.len();
    let torque_ns: Vec<u64> = torque.iter().map(|(t, _)| *t).collect();
    let mut state = Vec::with_capacity(n * STEP_DIM);
    let mut action = Vec::with_capacity(n * ACTION_DIM);
    let mut force = Vec::with_capacity(n * 3 * N_FINGERS);
    let mut descriptors = Vec::with_capacity(n * 3 * N_FINGERS);
    let mut tau = Vec::with_capacity(n * joints);
    for &r in &rows {
        let s = &states[r];
        state.extend_from_slice(s);
        action.extend_from_slice(&actions[r]);
        force.extend_from_slice(&s[offset::TIP_FORCE..offset::TIP_FORCE + 3 * N_FINGERS]);
        descriptors.extend_from_slice(&s[offset::DESCRIPTOR..offset::DESCRIPTOR + 3 * N_FINGERS]);
        let m = &torque[latest_index(&torque_ns, tick_ns[r]).unwrap_or(0)].1;
        ensure!(
            m.tau_nm.len() == joints,
            "{} at {} ns has {} torques for the hand's {joints} joints",
            topic::TORQUE,
            tick_ns[r],
            m.tau_nm.len()
        );
        tau.extend(m.tau_nm.iter().map(|v| *v as f32));
    }
    for (s, t) in streams.iter_mut().zip(&times) {
        s.at = rows
            .iter()
            .map(|&r| latest_index(t, tick_ns[r]).unwrap_or(0))
            .collect();
    }

    let rel_s = |t: u64| (t as f64 - t0 as f64) * 1e-9;
    let mut phase_labels = Vec::new();
    let mut phase_start = Vec::new();
    for (t, p) in &phases {
        if phase_labels.last() != Some(&p.phase) {
            phase_labels.push(p.phase.clone());
            phase_start.push(rel_s(*t));
        }
    }
    let mut vectors = vec![state, action, force, descriptors];
    if joints > 0 {
        vectors.push(tau);
    }
    let task = if meta.object.is_empty() {
        meta.task.clone()
    } else {
        format!("{} {}", meta.task, meta.object)
    };
    let data = EpisodeData {
        task,
        len: n,
        vectors,
        extra: vec![
            (
                "source_file".into(),
                Extra::Str(
                    c.path
                        .file_name()
                        .map(|f| f.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                ),
            ),
            (
                "source_start_ns".into(),
                Extra::I64(i64::try_from(t0).unwrap_or(i64::MAX)),
            ),
            ("hand".into(), Extra::Str(hand.info.name.clone())),
            ("task_name".into(), Extra::Str(meta.task.clone())),
            ("object".into(), Extra::Str(meta.object.clone())),
            ("operator".into(), Extra::Str(meta.operator.clone())),
            ("outcome".into(), Extra::Str(meta.outcome.name().into())),
            (
                "verdict_reason".into(),
                Extra::Str(
                    meta.verdict
                        .as_ref()
                        .map(|v| v.reason.clone())
                        .unwrap_or_default(),
                ),
            ),
            (
                "seed".into(),
                Extra::Str(meta.seed.map(|s| s.to_string()).unwrap_or_default()),
            ),
            ("phase_labels".into(), Extra::StrList(phase_labels)),
            ("phase_start_s".into(), Extra::F64List(phase_start)),
            (
                "segment_labels".into(),
                Extra::StrList(
                    annotations
                        .segments
                        .iter()
                        .map(|s| s.label.clone())
                        .collect(),
                ),
            ),
            (
                "segment_start_s".into(),
                Extra::F64List(
                    annotations
                        .segments
                        .iter()
                        .map(|s| rel_s(s.start_ns))
                        .collect(),
                ),
            ),
            (
                "segment_end_s".into(),
                Extra::F64List(
                    annotations
                        .segments
                        .iter()
                        .map(|s| rel_s(s.end_ns))
                        .collect(),
                ),
            ),
            (
                "trim_in_s".into(),
                Extra::OptF64(annotations.trim_in_ns.map(rel_s)),
            ),
            (
                "trim_out_s".into(),
                Extra::OptF64(annotations.trim_out_ns.map(rel_s)),
            ),
            ("note".into(), Extra::Str(annotations.note.clone())),
        ],
    };
    Ok(LoadedEpisode {
        data,
        streams,
        duration_s: meta.end_ns.map_or(rel_s(t_end), |e| {
            e.saturating_sub(meta.start_ns) as f64 * 1e-9
        }),
    })
}

/// Decodes each stream's frames (each recorded frame once) and pushes one
/// per row, every stream on a thread of its own.
fn fill_streams(sinks: &mut [StreamSink], streams: &[StreamFrames]) -> recorder::Result<()> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = sinks
            .iter_mut()
            .zip(streams)
            .map(|(sink, s)| scope.spawn(move || fill_stream(sink, s)))
            .collect();
        let mut result = Ok(());
        for h in handles {
            let r = h.join().unwrap_or_else(|_| {
                Err(recorder::RecorderError::Image(
                    "a frame decoder panicked".into(),
                ))
            });
            if result.is_ok() {
                result = r;
            }
        }
        result
    })
}

fn fill_stream(sink: &mut StreamSink, s: &StreamFrames) -> recorder::Result<()> {
    debug_assert_eq!(sink.kind(), s.kind);
    let (w, h) = sink.size();
    let mut last: Option<usize> = None;
    let mut rgb = Vec::new();
    let mut mm = Vec::new();
    for &i in &s.at {
        if last != Some(i) {
            let (fw, fh) = match s.kind {
                StreamKind::Color => {
                    let png = recorder::image::compressed_image_data(&s.frames[i])?;
                    let (fw, fh, px) = recorder::image::decode_png_rgb8(&png)?;
                    rgb = px;
                    (fw, fh)
                }
                StreamKind::Depth => {
                    let (fw, fh, px) = recorder::image::decode_depth_mm(&s.frames[i])?;
                    mm = px;
                    (fw, fh)
                }
            };
            if (fw, fh) != (w, h) {
                return Err(recorder::RecorderError::Image(format!(
                    "a {fw} × {fh} frame in a {w} × {h} stream"
                )));
            }
            last = Some(i);
        }
        match s.kind {
            StreamKind::Color => sink.push_rgb8(&rgb)?,
            StreamKind::Depth => sink.push_depth_mm(&mm)?,
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selectors_pick_positions() {
        let files: Vec<PathBuf> = (0..6)
            .map(|i| PathBuf::from(format!("e{i}.mcap")))
            .collect();
        let names = |sel: &str| -> Vec<String> {
            select(&files, sel)
                .unwrap()
                .iter()
                .map(|p| p.display().to_string())
                .collect()
        };
        assert_eq!(names("0-1,4"), ["e0.mcap", "e1.mcap", "e4.mcap"]);
        assert_eq!(names("4-"), ["e4.mcap", "e5.mcap"]);
        assert_eq!(names("2,2"), ["e2.mcap"]);
        assert!(select(&files, "3-9").is_err());
        assert!(select(&files, "x").is_err());
        assert!(select(&files, "4-2").is_err());
    }

    #[test]
    fn mixed_hands_are_refused_naming_the_episodes() {
        let cand = |f: &str, hand: &str| Candidate {
            path: PathBuf::from(f),
            hand: hand.into(),
            joints: Vec::new(),
            cameras: Vec::new(),
            tick_hz: 20.0,
        };
        let c = [
            cand("a.mcap", "inspire"),
            cand("b.mcap", "wuji"),
            cand("c.mcap", "inspire"),
        ];
        let e = refuse_mixed(&c, "hands", |c| c.hand.clone())
            .unwrap_err()
            .to_string();
        assert!(e.contains("inspire: a.mcap, c.mcap; wuji: b.mcap"), "{e}");
        assert!(refuse_mixed(&c[..1], "hands", |c| c.hand.clone()).is_ok());
    }

    #[test]
    fn the_default_fps_is_the_tick_rate_and_must_agree() {
        let cand = |hz: f64| Candidate {
            path: PathBuf::from(format!("{hz}.mcap")),
            hand: String::new(),
            joints: Vec::new(),
            cameras: Vec::new(),
            tick_hz: hz,
        };
        assert_eq!(tick_fps(&[cand(20.0), cand(20.01)]).unwrap(), 20);
        assert!(
            tick_fps(&[cand(20.0), cand(30.0)])
                .unwrap_err()
                .to_string()
                .contains("--fps")
        );
        assert!(tick_fps(&[cand(12.5)]).is_err());
    }

    #[test]
    fn contact_features_are_the_states_slices() {
        let names = state_names();
        let spec = dataset_spec(
            &Candidate {
                path: PathBuf::new(),
                hand: "inspire".into(),
                joints: vec!["j1".into()],
                cameras: Vec::new(),
                tick_hz: 20.0,
            },
            20,
        );
        let force = &spec.vectors[2];
        assert_eq!(
            force.names[..],
            names[offset::TIP_FORCE..offset::TIP_FORCE + 15]
        );
        let desc = &spec.vectors[3];
        assert_eq!(
            desc.names[..],
            names[offset::DESCRIPTOR..offset::DESCRIPTOR + 15]
        );
        assert_eq!(spec.vectors[4].names, ["j1"]);
    }
}
