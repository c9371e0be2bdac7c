//! `dexstudio export lerobot`: recorded episodes → a LeRobot v3.0 dataset
//! (docs/lerobot.md), written by [`recorder::lerobot`].
//!
//! One row per output step. The steps are the session ticks (`/latent`)
//! from the first tick at which every stream has a message (end effector,
//! contact, torque, each camera's colour and depth) to the last, every one
//! of them at the default rate; in general the output steps are `1/F` apart
//! from that first tick and each takes the tick nearest to it (the earlier
//! on a tie), and the row's `source_time_ns` is that tick's log time.
//! State and action come from the policy's own builder
//! ([`crate::policy::dataset::policy_steps`]), at every tick, so ψ_{t−1} is
//! the previous *tick*'s latent whatever `F`.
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

mod candidates;
mod episode;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use recorder::lerobot::LeRobotWriter;
use retarget::latent::LatentModel;

use candidates::{camera_label, first_look, refuse_mixed, select, tick_fps};
use episode::{dataset_spec, fill_streams, load_episode};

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
