//! `dexstudio sim`: one scripted episode on the simulated world, headless.

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use std::ops::ControlFlow;
use std::path::PathBuf;

use crate::session::scripted::run_scripted;
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use crate::session::{MAX_RATE_HZ, SessionConfig, TorqueSource};
use devices::sim::{SceneSpec, TaskKind};
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Task {
    PickPlace,
    Handover,
}

impl Task {
    pub fn kind(self) -> TaskKind {
        match self {
            Task::PickPlace => TaskKind::PickPlace,
            Task::Handover => TaskKind::Handover,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerKind {
    /// q_cmd = q_ref: no force feedback (the baseline).
    Position,
    /// The compliant controller on τ from the shipped calibration G_h (or
    /// the simulator's truth with `--ideal-torque`).
    Compliant,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// A bundled hand, or a URDF file.
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND)]
    pub hand: String,
    /// mango, starfruit, guava, ice_cream_scoop, tongs, marker, soft_cookie,
    /// brioche_bun, stacked_cups or egg.
    #[arg(long, default_value = "mango")]
    pub object: String,
    #[arg(long, value_enum, default_value_t = Task::PickPlace)]
    pub task: Task,
    #[arg(long, value_enum, default_value_t = ControllerKind::Compliant)]
    pub controller: ControllerKind,
    /// Fingertip force target f_d of the compliant controller, N (default:
    /// the hand family's, `assets/control/`).
    #[arg(long)]
    pub force_n: Option<f64>,
    /// τ from the simulator's true joint torque (an ideal calibration, for
    /// comparison) instead of the shipped calibration G_h.
    #[arg(long)]
    pub ideal_torque: bool,
    /// For a hand with no calibration: run the compliant controller on a
    /// synthetic G_h anyway (without it such a hand runs position control).
    #[arg(long)]
    pub uncalibrated: bool,
    /// How hard the operator closes: 1 = the gesture, up to 2 = a fist.
    #[arg(long, default_value_t = 1.0)]
    pub squeeze: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the scene (default: --seed): the object anywhere in ±6 cm ×
    /// ±6 cm around the nominal spot, turned (any yaw if round, ±30° if
    /// not), the hand's start jittered by ±3 cm, ±8°
    /// (`devices::sim::SceneSpec`).
    #[arg(long)]
    pub scene_seed: Option<u64>,
    /// The object at the nominal spot, the hand at the nominal start.
    #[arg(long, conflicts_with = "scene_seed")]
    pub nominal_scene: bool,
    /// Control rate of the session, Hz (1–500; the world steps at 1 kHz).
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    #[arg(long)]
    pub json: bool,
    /// Record the episode into this MCAP file (it must not exist).
    #[arg(long)]
    pub record: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct Report {
    hand: String,
    object: String,
    task: String,
    controller: String,
    /// Where τ came from (the calibration's id, `sim-true-torque`, or
    /// `none-position-control`).
    torque_source: String,
    seed: u64,
    simulated_s: f64,
    realtime_factor: f64,
    /// Session ticks per wall second.
    ticks_per_s: f64,
    tick_median_us: f32,
    tick_p99_us: f32,
    lifted_m: f64,
    carried_m: f64,
    crushed: bool,
    crushed_by: Option<String>,
    /// The judge's verdict (world truth) and why.
    success: bool,
    verdict: String,
    scene_seed: Option<u64>,
    object_xy_m: [f64; 2],
    object_yaw_rad: f64,
    max_grip_n: f64,
    phases: Vec<(String, f64)>,
}

/// The session settings of a `sim` run.
pub fn session_config(args: &SimArgs) -> SessionConfig {
    SessionConfig {
        rate_hz: args.rate_hz,
        torque: if args.ideal_torque {
            TorqueSource::Ideal
        } else {
            TorqueSource::Calibrated
        },
        force_target_n: args.force_n,
        uncalibrated: args.uncalibrated,
        position_control: args.controller == ControllerKind::Position,
        ..SessionConfig::default()
    }
}

pub fn run(args: &SimArgs) -> Result<()> {
    let object = crate::session::sim::object_named(&args.object)?;
    if !(args.rate_hz.is_finite() && args.rate_hz >= 1.0 && args.rate_hz <= MAX_RATE_HZ) {
        bail!("--rate-hz must be in [1, {MAX_RATE_HZ}]");
    }
    if let Some(f) = args.force_n
        && !(f.is_finite() && (0.0..=20.0).contains(&f))
    {
        bail!("--force-n must be in [0, 20] N");
    }
    if !(args.squeeze.is_finite() && (0.0..=2.0).contains(&args.squeeze)) {
        bail!("--squeeze must be in [0, 2]");
    }
    let scene = if args.nominal_scene {
        SceneSpec::nominal(object)
    } else {
        SceneSpec::draw(object, args.scene_seed.unwrap_or(args.seed))
    };
    let task = SimTask {
        hand: args.hand.clone(),
        task: args.task.kind(),
        object,
        seed: args.seed,
        squeeze: args.squeeze,
        uncalibrated: args.uncalibrated,
        scene: Some(scene.clone()),
        ..SimTask::default()
    };
    let setup = SimSetup::build(&task)?;
    let devices = setup.devices(&InputSource::Scripted, Cameras::None)?;
    let mut session = setup.session(devices, false, session_config(args))?;
    if let Some(path) = &args.record {
        let meta = recorder::EpisodeMeta {
            hand: setup.hand_name.clone(),
            task: task.task.name().to_string(),
            object: object.name().to_string(),
            operator: "scripted".into(),
            wall_start_unix_ns: recorder::meta::unix_now_ns(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            seed: Some(args.seed),
            scene: Some(task.scene_meta()),
            ..Default::default()
        };
        session.start_recording(path, meta)?;
    }
    let run = run_scripted(&setup, &mut session, |_, _| ControlFlow::Continue(()))
        .with_context(|| format!("simulating {} with {}", object.name(), setup.hand_name))?;
    let verdict = &run.verdict;
    let tick = session.stats().tick_us.summary().unwrap_or_default();
    let report = Report {
        hand: setup.hand_name.clone(),
        object: object.name().to_string(),
        task: task.task.name().to_string(),
        controller: match args.controller {
            ControllerKind::Position => "position",
            ControllerKind::Compliant => "compliant",
        }
        .into(),
        torque_source: session.calibration_id().to_owned(),
        seed: args.seed,
        simulated_s: run.simulated_s,
        realtime_factor: run.realtime_factor(),
        ticks_per_s: session.stats().ticks as f64 / run.wall_s.max(1e-9),
        tick_median_us: tick.median,
        tick_p99_us: tick.p99,
        lifted_m: verdict.max_lift_m,
        carried_m: verdict.carried_m,
        crushed: verdict.crushed,
        crushed_by: run.crushed_by.clone(),
        success: verdict.success,
        verdict: verdict.reason.clone(),
        scene_seed: scene.seed,
        object_xy_m: scene.object_xy_m,
        object_yaw_rad: scene.object_yaw_rad,
        max_grip_n: run.max_grip_n,
        phases: run
            .phases
            .iter()
            .map(|(p, t)| ((*p).to_owned(), *t))
            .collect(),
    };
    let recorded = match session.take_recording() {
        Some(r) => {
            // Scripted episodes are labelled by the judge (world truth).
            let outcome = if verdict.success {
                recorder::Outcome::Success
            } else {
                recorder::Outcome::Failure
            };
            let done = r
                .finish_judged(outcome, None, Some(verdict.to_meta()))
                .context("finishing the recording")?;
            Some((done, outcome))
        }
        None => None,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} · {} · {} · {} on {} (seed {}): {:.1} s simulated at {:.0}× real time",
            report.hand,
            report.object,
            report.task,
            report.controller,
            report.torque_source,
            report.seed,
            report.simulated_s,
            report.realtime_factor
        );
        println!(
            "  session tick: median {:.0} µs, p99 {:.0} µs ({:.0} ticks/s)",
            report.tick_median_us, report.tick_p99_us, report.ticks_per_s
        );
        println!(
            "  lifted {:.0} mm, carried {:.0} mm above the table, max grip {:.1} N, crushed: {}",
            report.lifted_m * 1e3,
            report.carried_m * 1e3,
            report.max_grip_n,
            report
                .crushed_by
                .as_deref()
                .map_or_else(|| "no".to_owned(), |l| format!("yes, by {l}"))
        );
        let line: Vec<String> = report
            .phases
            .iter()
            .map(|(p, t)| format!("{p} {t:.1}s"))
            .collect();
        println!("  phases: {}", line.join(" → "));
        println!(
            "  scene {}: object at ({:.0}, {:.0}) mm, yaw {:.0}° · {}: {}",
            report
                .scene_seed
                .map_or_else(|| "nominal".to_owned(), |s| format!("seed {s}")),
            report.object_xy_m[0] * 1e3,
            report.object_xy_m[1] * 1e3,
            report.object_yaw_rad.to_degrees(),
            if report.success { "success" } else { "failure" },
            report.verdict
        );
    }
    if let Some((done, outcome)) = recorded {
        eprintln!(
            "recorded {} messages ({} dropped) → {} [{}]",
            done.messages,
            done.stats.dropped(),
            done.path.display(),
            outcome.name()
        );
    }
    Ok(())
}

/// Arguments for tests: inspire, pick-and-place, compliant on the shipped
/// calibration at the family's f_d, 20 Hz.
#[cfg(test)]
pub fn test_args(object: &str) -> SimArgs {
    SimArgs {
        hand: "inspire".into(),
        object: object.into(),
        task: Task::PickPlace,
        controller: ControllerKind::Compliant,
        force_n: None,
        ideal_torque: false,
        uncalibrated: false,
        squeeze: 1.0,
        seed: 0,
        scene_seed: None,
        nominal_scene: false,
        rate_hz: 20.0,
        json: true,
        record: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(object: &str) -> SimArgs {
        test_args(object)
    }

    #[test]
    fn runs_an_episode_and_names_bad_input() {
        run(&args("guava")).unwrap();
        let e = run(&args("pineapple")).unwrap_err().to_string();
        assert!(e.contains("pineapple") && e.contains("stacked_cups"), "{e}");
        let mut a = args("egg");
        a.rate_hz = 0.0;
        assert!(run(&a).unwrap_err().to_string().contains("--rate-hz"));
        let mut a = args("egg");
        a.hand = "nohand".into();
        assert!(format!("{:#}", run(&a).unwrap_err()).contains("nohand"));
    }
}
