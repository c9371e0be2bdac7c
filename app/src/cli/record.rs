//! `dexstudio record`: collects N demonstrations headless with the scripted
//! operator through the full session loop (glove → E → D → R_h → G_h →
//! controller → hand, tracker → clutch → arm, cameras, recorder), labels
//! each by what the physics shows, and prints where the files are.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use devices::sim::Phase;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::cli::sim::Task;
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask, object_named};
use crate::session::workflow::{RecCommand, Workflow};
use crate::session::{SessionConfig, TorqueSource};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CameraMode {
    /// No cameras.
    None,
    /// Scene and wrist RGB-D cameras at 30 Hz, every frame rendered.
    Sync,
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// A bundled hand, or a URDF file.
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND)]
    pub hand: String,
    #[arg(long, value_enum, default_value_t = Task::PickPlace)]
    pub task: Task,
    /// The task object (see `dexstudio sim --help`).
    #[arg(long, default_value = "guava")]
    pub object: String,
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Dataset directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Control rate, Hz (1–500).
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    #[arg(long, value_enum, default_value_t = CameraMode::Sync)]
    pub cameras: CameraMode,
    /// τ from the shipped calibration (G_h) or the simulator's truth.
    #[arg(long)]
    pub ideal_torque: bool,
    /// Fingertip force target f_d of the compliant controller, N (default:
    /// the hand family's, `assets/control/`).
    #[arg(long)]
    pub force_n: Option<f64>,
    /// Retarget the glove keypoints directly, not through the latent E → D.
    #[arg(long)]
    pub raw_keypoints: bool,
    /// Successful episodes wanted per hand and task (shown as progress).
    #[arg(long, default_value_t = 50)]
    pub quota: usize,
    #[arg(long)]
    pub json: bool,
}

impl RecordArgs {
    /// `episodes` scripted pick-and-place episodes of `hand` with the guava
    /// into `out`, no cameras, JSON (for tests).
    pub fn test_args(hand: &str, out: PathBuf, episodes: usize) -> Self {
        Self {
            hand: hand.into(),
            task: Task::PickPlace,
            object: "guava".into(),
            episodes,
            out,
            seed: 0,
            rate_hz: 20.0,
            cameras: CameraMode::None,
            ideal_torque: false,
            force_n: None,
            raw_keypoints: false,
            quota: 50,
            json: true,
        }
    }
}

#[derive(Debug, Serialize)]
pub struct RecordedEpisode {
    pub path: PathBuf,
    pub outcome: String,
    pub messages: u64,
    pub dropped: u64,
    pub carried_m: f64,
    pub crushed: bool,
}

#[derive(Debug, Serialize)]
pub struct RecordReport {
    pub episodes: Vec<RecordedEpisode>,
    pub quota: String,
    /// Glove sample → hand command inside the tick, µs (all episodes).
    pub glove_to_command_p99_us: f32,
    pub glove_to_command_median_us: f32,
    pub tick_p99_us: f32,
    pub recorder_dropped: u64,
    pub wall_s: f64,
}

pub fn run(args: &RecordArgs) -> Result<RecordReport> {
    let object = object_named(&args.object)?;
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let base = SimTask {
        hand: args.hand.clone(),
        task: args.task.kind(),
        object,
        seed: args.seed,
        ..SimTask::default()
    };
    let first = SimSetup::build(&base)?;
    let mut workflow = Workflow::new(
        &args.out,
        &first.hand_name,
        base.task.name(),
        object.name(),
        args.quota,
    )?;
    workflow.operator = "scripted".into();
    let per_episode_s = first.duration_s + 0.5;
    let bar = ProgressBar::new((per_episode_s * args.episodes as f64).ceil() as u64).with_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} simulated s · episode {msg} · eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = std::time::Instant::now();
    let mut episodes = Vec::new();
    let mut latency = Vec::new();
    let mut ticks = Vec::new();
    let mut dropped = 0;
    let mut setup = Some(first);
    for i in 0..args.episodes {
        bar.set_message(format!("{}/{}", i + 1, args.episodes));
        let task = SimTask {
            seed: args.seed + i as u64,
            ..base.clone()
        };
        let setup = match setup.take() {
            Some(s) => s,
            None => SimSetup::build(&task)?,
        };
        let cameras = match args.cameras {
            CameraMode::None => Cameras::None,
            CameraMode::Sync => Cameras::Synchronous,
        };
        let devices = setup.devices(&InputSource::Scripted, cameras)?;
        let config = SessionConfig {
            rate_hz: args.rate_hz,
            torque: if args.ideal_torque {
                TorqueSource::Ideal
            } else {
                TorqueSource::Calibrated
            },
            latent: !args.raw_keypoints,
            force_target_n: args.force_n,
            ..SessionConfig::default()
        };
        let mut session = setup.session(devices, false, config)?;
        workflow.seed = Some(task.seed);
        workflow.apply(&mut session, RecCommand::Start)?;
        let t0 = session.now_ns();
        let end = t0 + (per_episode_s * 1e9) as u64;
        let mut carried_m = 0.0;
        let rest = object.spec().rest_height_m;
        let sim = setup.sim.clone();
        let obj = setup.object;
        let done_before = i as f64 * per_episode_s;
        session.run_until(end, |now| {
            // The physics' view of the task: the object's height while the
            // operator transports it.
            sim.with_shared(|s| {
                let t = s.world.time_s();
                if s.operator.as_ref().map(|o| o.phase(t)) == Some(Phase::Transport) {
                    carried_m = s
                        .world
                        .object_pose(obj)
                        .map_or(0.0, |p| (p.translation.vector.z - rest).max(0.0));
                }
            });
            bar.set_position((done_before + (now - t0) as f64 * 1e-9) as u64);
        })?;
        let crushed = setup
            .sim
            .with_world(|w| w.crush_events().iter().any(|c| c.object == obj));
        let outcome = if !crushed && carried_m > 0.02 {
            recorder::Outcome::Success
        } else {
            recorder::Outcome::Failure
        };
        let stats = session.stats();
        latency.extend_from_slice(stats.glove_to_command_us.values());
        ticks.extend_from_slice(stats.tick_us.values());
        dropped += stats.recorder_dropped;
        let saved = workflow
            .apply(&mut session, RecCommand::Save(outcome))?
            .context("the episode was not saved")?;
        dropped += saved.dropped;
        episodes.push(RecordedEpisode {
            path: saved.path,
            outcome: outcome.name().into(),
            messages: saved.messages,
            dropped: saved.dropped,
            carried_m,
            crushed,
        });
    }
    bar.finish_and_clear();
    let pct = |v: &mut Vec<f32>, q: f64| {
        v.sort_by(f32::total_cmp);
        v.get(((v.len().max(1) - 1) as f64 * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let report = RecordReport {
        quota: workflow.quota_label(),
        glove_to_command_p99_us: pct(&mut latency, 0.99),
        glove_to_command_median_us: pct(&mut latency, 0.5),
        tick_p99_us: pct(&mut ticks, 0.99),
        recorder_dropped: dropped,
        wall_s: started.elapsed().as_secs_f64(),
        episodes,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for e in &report.episodes {
            println!(
                "{} [{}] {} messages, carried {:.0} mm{}",
                e.path.display(),
                e.outcome,
                e.messages,
                e.carried_m * 1e3,
                if e.crushed { ", crushed" } else { "" }
            );
        }
        println!(
            "{} · glove → command median {:.0} µs, p99 {:.0} µs · tick p99 {:.0} µs · {} dropped · {:.0} s",
            report.quota,
            report.glove_to_command_median_us,
            report.glove_to_command_p99_us,
            report.tick_p99_us,
            report.recorder_dropped,
            report.wall_s
        );
    }
    Ok(report)
}
