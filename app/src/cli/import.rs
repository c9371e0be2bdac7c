//! `dexstudio import lerobot`: a LeRobot dataset that `dexstudio export
//! lerobot` wrote → one MCAP episode per LeRobot episode (docs/lerobot.md,
//! "Import"), read by [`recorder::lerobot::LeRobotDataset`] and written by
//! [`recorder::EpisodeWriter`].
//!
//! What comes back is what the export carried, one message per row at the
//! row's tick, its `source_time_ns` (the recorded tick's log time; a
//! dataset exported before that column: `source_start_ns + frame_index /
//! fps`): the
//! end effector and its target (`/arm/end_effector`, no velocities),
//! the contact (`/hand/contact`: each finger's force and descriptors; no
//! rank-deficiency flag), the torque (`/hand/torque`, no desired torque),
//! ψ (`/latent`, the action's), each camera's colour and depth
//! (`/camera/<name>/…`, full resolution; no intrinsics or camera pose: the
//! export has none), the task phases as they changed (`/task/phase`), the
//! episode metadata and the annotations. The rest of a recording (joints,
//! glove, tracker, fingertips, `/tf` links, controller, …) was never
//! exported and cannot come back.
//!
//! Refused: a dataset that dexstudio did not write, an existing `--out`
//! (unless `--overwrite`, and then only a directory of `.mcap` files).
//! Everything is written into `OUT.partial` and renamed at the end.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Subcommand};
use control::policy::spec::{ACTION_DIM, LATENT_DIM, STEP_DIM, finger_slot, offset, pose_from_9};
use indicatif::{ProgressBar, ProgressStyle};
use recorder::lerobot::{FrameReader, LeRobotDataset, StreamKind, partial_path};
use recorder::record::{Dofs, FingerRec, MAX_FINGERS, PoseRec};
use recorder::{
    Annotations, EpisodeLayout, EpisodeMeta, EpisodeWriter, Outcome, Record, RecorderConfig,
    Segment, VerdictMeta,
};

use crate::hands::{HandSource, load};

#[derive(Debug, Subcommand)]
pub enum ImportCommand {
    /// A LeRobot v3.0 dataset exported by `dexstudio export lerobot` back
    /// into MCAP episodes (the streams the export carried).
    Lerobot(ImportLerobotArgs),
}

#[derive(Debug, Args)]
pub struct ImportLerobotArgs {
    /// The dataset's root (with meta/info.json).
    pub dataset: PathBuf,
    /// The directory of episodes to write (refused if it exists, unless
    /// --overwrite).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace --out if it holds only episode files (.mcap), once the
    /// import is complete.
    #[arg(long)]
    pub overwrite: bool,
    /// The ffmpeg to decode the videos with.
    #[arg(long, default_value = "ffmpeg")]
    pub ffmpeg: PathBuf,
}

pub fn run(cmd: &ImportCommand) -> Result<()> {
    match cmd {
        ImportCommand::Lerobot(args) => run_lerobot(args).map(|_| ()),
    }
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    pub episodes: Vec<PathBuf>,
    pub frames: usize,
    pub elapsed_s: f64,
}

/// Written first into `OUT.partial`: a leftover directory with it is ours
/// to remove.
const PARTIAL_MARKER: &str = ".dexstudio-import-in-progress";

/// An existing `out` is refused unless `overwrite`, and then replaced only
/// if it holds nothing but episode files (what an import writes): never a
/// directory of anything else.
fn check_target(out: &Path, overwrite: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    ensure!(
        overwrite,
        "{} exists (pass --overwrite to replace it)",
        out.display()
    );
    ensure!(
        out.is_dir(),
        "{} exists and is not a directory: not replaced",
        out.display()
    );
    for entry in std::fs::read_dir(out).with_context(|| format!("listing {}", out.display()))? {
        let p = entry?.path();
        ensure!(
            p.is_file() && p.extension().is_some_and(|e| e == "mcap"),
            "{} holds {}, not only episode files: not replaced",
            out.display(),
            p.display()
        );
    }
    Ok(())
}

/// One camera's two streams.
struct Camera {
    name: String,
    color: FrameReader,
    depth: FrameReader,
    /// `{videos,depth}/<key>/from_timestamp` per episode, s.
    color_from_s: Vec<Option<f64>>,
    depth_from_s: Vec<Option<f64>>,
}

pub fn run_lerobot(args: &ImportLerobotArgs) -> Result<ImportReport> {
    let start = Instant::now();
    check_target(&args.out, args.overwrite)?;
    let ds = LeRobotDataset::open(&args.dataset)?;
    let n_eps = ds.episode_count();
    ensure!(n_eps > 0, "{}: no episodes", args.dataset.display());
    let hand_name = ds.strs("hand")?.first().cloned().unwrap_or_default();
    ensure!(
        ds.strs("hand")?.iter().all(|h| *h == hand_name),
        "{}: episodes of several hands (the export refuses that)",
        args.dataset.display()
    );
    let hand = load(&HandSource::Bundled(&hand_name))
        .with_context(|| format!("the dataset's hand {hand_name:?}"))?;
    let joints = devices::HandInfo::from_hand(&hand).joint_names.len();

    let fps = f64::from(ds.fps);
    let (sw, state) = ds.vector("observation.state")?;
    let (aw, action) = ds.vector("action")?;
    ensure!(
        sw == STEP_DIM && aw == ACTION_DIM,
        "observation.state has {sw} values and action {aw}; dexstudio writes {STEP_DIM} and {ACTION_DIM}"
    );
    let torque = match ds.vector("observation.torque") {
        Ok((w, v)) => {
            ensure!(
                w == joints,
                "observation.torque has {w} joints; hand {hand_name} has {joints}"
            );
            Some(v)
        }
        Err(_) => None,
    };

    // Cameras: a colour and a depth stream each.
    let mut cameras = Vec::new();
    for v in &ds.videos {
        let name = v
            .key
            .strip_prefix("observation.images.")
            .unwrap_or(&v.key)
            .to_string();
        let dkey = format!("observation.depth.{name}");
        let Some(d) = ds.depths.iter().find(|d| d.key == dkey) else {
            bail!("camera {name} has colour but no depth stream: not supported");
        };
        ensure!(
            (d.width, d.height) == (v.width, v.height),
            "camera {name}: colour {} × {} but depth {} × {}",
            v.width,
            v.height,
            d.width,
            d.height
        );
        cameras.push(Camera {
            color: FrameReader::spawn(
                &args.ffmpeg,
                StreamKind::Color,
                v.width,
                v.height,
                &ds.stream_path(StreamKind::Color, &v.key),
            )?,
            depth: FrameReader::spawn(
                &args.ffmpeg,
                StreamKind::Depth,
                d.width,
                d.height,
                &ds.stream_path(StreamKind::Depth, &d.key),
            )?,
            color_from_s: ds.f64s(&format!("videos/{}/from_timestamp", v.key))?,
            depth_from_s: ds.f64s(&format!("depth/{}/from_timestamp", d.key))?,
            name,
        });
    }
    ensure!(
        ds.depths.len() == cameras.len(),
        "a depth stream without its colour stream: not supported"
    );

    let partial = partial_path(&args.out);
    if partial.exists() {
        ensure!(
            partial.join(PARTIAL_MARKER).exists(),
            "{} exists and is not an interrupted import of ours: move it away",
            partial.display()
        );
        std::fs::remove_dir_all(&partial)
            .with_context(|| format!("removing the leftover {}", partial.display()))?;
    }
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    std::fs::write(partial.join(PARTIAL_MARKER), b"")
        .with_context(|| format!("writing into {}", partial.display()))?;

    let cam_names: Vec<&str> = cameras.iter().map(|c| c.name.as_str()).collect();
    let layout = EpisodeLayout::for_hand(&hand, &cam_names, "unknown (imported from LeRobot)");
    let slots: Vec<Option<usize>> = layout.fingers.iter().map(|f| finger_slot(f)).collect();
    ensure!(
        slots.len() <= MAX_FINGERS,
        "hand {hand_name}: too many fingers"
    );
    let sources = ds.strs("source_file")?;
    let mut seen = HashMap::new();
    for s in sources {
        *seen.entry(s.as_str()).or_insert(0) += 1;
    }
    let col_s = |name: &str| ds.strs(name);
    let (tasks, objects, operators) = (col_s("task_name")?, col_s("object")?, col_s("operator")?);
    let (outcomes, reasons, seeds, notes) = (
        col_s("outcome")?,
        col_s("verdict_reason")?,
        col_s("seed")?,
        col_s("note")?,
    );
    let start_ns = ds.i64s("source_start_ns")?;
    // Each row's recorded tick (absent from older exports).
    let source_ns = ds.data_i64s("source_time_ns").ok();
    if let Some(v) = source_ns {
        ensure!(
            v.len() == state.len() / STEP_DIM,
            "source_time_ns has {} rows, the data table {}",
            v.len(),
            state.len() / STEP_DIM
        );
    }
    let (from, length) = (ds.i64s("dataset_from_index")?, ds.i64s("length")?);
    let (phase_labels, phase_start) = (
        ds.str_lists("phase_labels")?,
        ds.f64_lists("phase_start_s")?,
    );
    let (seg_labels, seg_start, seg_end) = (
        ds.str_lists("segment_labels")?,
        ds.f64_lists("segment_start_s")?,
        ds.f64_lists("segment_end_s")?,
    );
    let (trim_in, trim_out) = (ds.f64s("trim_in_s")?, ds.f64s("trim_out_s")?);
    // `Record::Phase` holds a static name: the few distinct labels, once.
    let mut phase_names: HashMap<String, &'static str> = HashMap::new();

    let bar = ProgressBar::new(n_eps as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {msg} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    let mut written = Vec::new();
    let mut frames = 0;
    let mut depth_mm = Vec::new();
    for e in 0..n_eps {
        let name = match sources[e].as_str() {
            s if !s.is_empty() && seen.get(s) == Some(&1) && !s.contains(['/', '\\']) => {
                s.to_string()
            }
            _ => format!("episode_{e:06}.mcap"),
        };
        bar.set_message(name.clone());
        let t0 = u64::try_from(start_ns[e]).context("a negative source_start_ns")?;
        let at = |s: f64| -> u64 { (t0 as f64 + (s * 1e9).round()).max(0.0) as u64 };
        let outcome = Outcome::from_name(&outcomes[e])
            .with_context(|| format!("episode {e}: outcome {:?}", outcomes[e]))?;
        let len = usize::try_from(length[e]).context("a negative length")?;
        let first = usize::try_from(from[e]).context("a negative dataset_from_index")?;
        ensure!(
            first + len <= state.len() / STEP_DIM,
            "episode {e}: rows {first}..{} beyond the data table's {}",
            first + len,
            state.len() / STEP_DIM
        );
        let row_ns = |k: usize| -> Result<u64> {
            match source_ns {
                Some(v) => u64::try_from(v[first + k]).context("a negative source_time_ns"),
                None => Ok(t0 + (k as f64 * 1e9 / fps).round() as u64),
            }
        };
        let meta = EpisodeMeta {
            hand: hand_name.clone(),
            task: tasks[e].clone(),
            object: objects[e].clone(),
            operator: operators[e].clone(),
            outcome,
            start_ns: t0,
            end_ns: None,
            wall_start_unix_ns: 0,
            // The writer anchors the log times to the wall clock now: the
            // dataset does not say when the episode was recorded.
            clock_anchor_unix_ns: None,
            software_version: format!("dexstudio {} (import lerobot)", env!("CARGO_PKG_VERSION")),
            calibration_id: String::new(),
            // The exporter names the latent its ψ columns are in.
            latent_id: ds.info["dexstudio"]["latent_id"]
                .as_str()
                .unwrap_or_default()
                .to_owned(),
            // The dataset does not carry the retargeter's operator scale.
            operator_scale: None,
            seed: seeds[e].parse().ok(),
            scene: None,
            verdict: (!reasons[e].is_empty()).then(|| VerdictMeta {
                success: outcome == Outcome::Success,
                reason: reasons[e].clone(),
            }),
        };
        let path = partial.join(&name);
        let mut w = EpisodeWriter::create(&path, meta, layout.clone(), &RecorderConfig::default())
            .with_context(|| format!("creating {}", path.display()))?;

        let mut phases: Vec<(u64, &'static str)> = Vec::new();
        for (label, s) in phase_labels[e].iter().zip(&phase_start[e]) {
            let n: &'static str = match phase_names.get(label) {
                Some(n) => n,
                None => {
                    let n: &'static str = Box::leak(label.clone().into_boxed_str());
                    phase_names.insert(label.clone(), n);
                    n
                }
            };
            phases.push((at(*s), n));
        }
        let mut next_phase = 0;
        for c in &mut cameras {
            let skip = |f: &[Option<f64>]| (f[e].unwrap_or(0.0) * fps).round().max(0.0) as u64;
            c.color.skip_to(skip(&c.color_from_s))?;
            c.depth.skip_to(skip(&c.depth_from_s))?;
        }
        for k in 0..len {
            let r = first + k;
            let t_ns = row_ns(k)?;
            while next_phase < phases.len() && phases[next_phase].0 <= t_ns {
                let (t, phase) = phases[next_phase];
                w.write(&Record::Phase { t_ns: t, phase })?;
                next_phase += 1;
            }
            let s = &state[r * STEP_DIM..(r + 1) * STEP_DIM];
            let a = &action[r * ACTION_DIM..(r + 1) * ACTION_DIM];
            let mut psi = [0f32; LATENT_DIM];
            psi.copy_from_slice(&a[..LATENT_DIM]);
            w.write(&Record::Latent { t_ns, psi })?;
            let pose = |v: &[f32]| {
                let mut p = [0f32; 9];
                p.copy_from_slice(&v[..9]);
                PoseRec::from_isometry(&pose_from_9(&p))
            };
            w.write(&Record::EndEffector {
                t_ns,
                ee_in_world: pose(&s[offset::EE_POSE..]),
                target_in_world: pose(&a[LATENT_DIM..]),
                linear_velocity_m_s: [0.0; 3],
                angular_velocity_rad_s: [0.0; 3],
            })?;
            // The hand's fingers in its own order (the writer names them
            // by position); a finger the state has no slot for reads 0.
            let mut fingers = [FingerRec::default(); MAX_FINGERS];
            for (rec, slot) in fingers.iter_mut().zip(&slots) {
                let Some(slot) = *slot else { continue };
                let f = |base: usize, i: usize| f64::from(s[base + 3 * slot + i]);
                *rec = FingerRec {
                    force_in_root_n: [
                        f(offset::TIP_FORCE, 0),
                        f(offset::TIP_FORCE, 1),
                        f(offset::TIP_FORCE, 2),
                    ],
                    rank_deficient: false,
                    c: f(offset::DESCRIPTOR, 0),
                    rho: f(offset::DESCRIPTOR, 1),
                    lateral: f(offset::DESCRIPTOR, 2),
                };
            }
            let n = slots.len();
            w.write(&Record::Contact { t_ns, n, fingers })?;
            if let Some(tau) = torque {
                let v: Vec<f64> = tau[r * joints..(r + 1) * joints]
                    .iter()
                    .map(|x| f64::from(*x))
                    .collect();
                w.write(&Record::Torque {
                    t_ns,
                    tau_nm: Dofs::from_slice(&v),
                    tau_des_nm: Dofs::default(),
                })?;
            }
            for c in &mut cameras {
                c.depth.next_depth_mm(&mut depth_mm)?;
                let rgb = c.color.next_rgb8()?.to_vec();
                w.write(&Record::Camera(std::sync::Arc::new(devices::RgbdFrame {
                    t_ns,
                    camera: c.name.clone(),
                    // Not exported: the image size only.
                    intrinsics: devices::Intrinsics {
                        width: c.color.width,
                        height: c.color.height,
                        fx: 0.0,
                        fy: 0.0,
                        cx: 0.0,
                        cy: 0.0,
                    },
                    camera_in_world: nalgebra::Isometry3::identity(),
                    rgb,
                    depth_mm: std::mem::take(&mut depth_mm),
                })))?;
            }
        }
        // Phases after the last row (none the export writes, but keep them).
        for &(t, phase) in &phases[next_phase..] {
            w.write(&Record::Phase { t_ns: t, phase })?;
        }
        let annotations = Annotations {
            outcome,
            segments: seg_labels[e]
                .iter()
                .zip(&seg_start[e])
                .zip(&seg_end[e])
                .map(|((label, s), end)| Segment {
                    label: label.clone(),
                    start_ns: at(*s),
                    end_ns: at(*end),
                })
                .collect(),
            trim_in_ns: trim_in[e].map(at),
            trim_out_ns: trim_out[e].map(at),
            note: notes[e].clone(),
        };
        let annotated = !annotations.segments.is_empty()
            || annotations.trim_in_ns.is_some()
            || annotations.trim_out_ns.is_some()
            || !annotations.note.is_empty();
        w.finish(outcome, annotated.then_some(&annotations))
            .with_context(|| format!("finishing {}", path.display()))?;
        frames += len;
        written.push(args.out.join(&name));
        bar.inc(1);
    }
    bar.finish_and_clear();
    drop(cameras);
    std::fs::remove_file(partial.join(PARTIAL_MARKER))
        .with_context(|| format!("finishing {}", partial.display()))?;
    if args.out.exists() {
        let mut old = args.out.as_os_str().to_owned();
        old.push(".replaced");
        let old = PathBuf::from(old);
        if old.exists() {
            std::fs::remove_dir_all(&old).with_context(|| format!("removing {}", old.display()))?;
        }
        std::fs::rename(&args.out, &old)
            .with_context(|| format!("replacing {}", args.out.display()))?;
        std::fs::rename(&partial, &args.out)
            .with_context(|| format!("renaming {} to {}", partial.display(), args.out.display()))?;
        std::fs::remove_dir_all(&old).with_context(|| format!("removing {}", old.display()))?;
    } else {
        std::fs::rename(&partial, &args.out)
            .with_context(|| format!("renaming {} to {}", partial.display(), args.out.display()))?;
    }
    let elapsed_s = start.elapsed().as_secs_f64();
    println!(
        "{}: {} episodes, {frames} frames at {} Hz from {} in {elapsed_s:.1} s",
        args.out.display(),
        written.len(),
        ds.fps,
        args.dataset.display()
    );
    Ok(ImportReport {
        episodes: written,
        frames,
        elapsed_s,
    })
}
