//! `dexstudio sim`: one scripted episode on the simulated world, headless.

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use control::episode::{Controller, run_episode_observed};
use std::path::PathBuf;

use crate::session::judge::{Criteria, Judge};
use crate::session::sim::SimTask;
use crate::sim_recording::SimRecording;
use devices::sim::{OperatorConfig, Phase, SceneSpec, TaskKind, WorldConfig};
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
    /// q_cmd = q_ref: no force feedback.
    Position,
    /// The compliant controller on the simulator's true joint torque.
    Compliant,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// A bundled hand.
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
    /// Fingertip force target f_d of the compliant controller, N.
    #[arg(long, default_value_t = 2.0)]
    pub force_n: f64,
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
    /// Control rate, Hz (the world steps at 1 kHz).
    #[arg(long, default_value_t = 50.0)]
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
    seed: u64,
    simulated_s: f64,
    realtime_factor: f64,
    step_median_us: f64,
    step_p99_us: f64,
    step_max_us: f64,
    lifted_m: f64,
    carried_m: f64,
    crushed: bool,
    /// The judge's verdict (world truth) and why.
    success: bool,
    verdict: String,
    scene_seed: Option<u64>,
    object_xy_m: [f64; 2],
    object_yaw_rad: f64,
    max_grip_n: f64,
    phases: Vec<(String, f64)>,
}

pub fn run(args: &SimArgs) -> Result<()> {
    let object = crate::session::sim::object_named(&args.object)?;
    if !(args.rate_hz.is_finite() && args.rate_hz >= 1.0 && args.rate_hz <= 1000.0) {
        bail!("--rate-hz must be in [1, 1000]");
    }
    if !(args.force_n.is_finite() && (0.0..=20.0).contains(&args.force_n)) {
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
    scene.validate().context("refusing the episode's scene")?;
    let mut operator = OperatorConfig {
        task: match args.task {
            Task::PickPlace => TaskKind::PickPlace,
            Task::Handover => TaskKind::Handover,
        },
        object,
        squeeze: args.squeeze,
        seed: args.seed,
        ..OperatorConfig::default()
    };
    scene.apply_to(&mut operator);
    let sim_task = SimTask {
        hand: args.hand.clone(),
        task: operator.task,
        object,
        seed: args.seed,
        squeeze: args.squeeze,
        scene: Some(scene.clone()),
        ..SimTask::default()
    };
    let controller = match args.controller {
        ControllerKind::Position => Controller::Position,
        ControllerKind::Compliant => Controller::Compliant {
            force_target_n: args.force_n,
        },
    };
    let world = WorldConfig {
        seed: args.seed,
        root_in_world: scene.start_root_in_world,
        ..WorldConfig::default()
    };
    let mut recording = match &args.record {
        Some(path) => Some(SimRecording::start(
            path,
            &args.hand,
            recorder::EpisodeMeta {
                hand: args.hand.clone(),
                task: operator.task.name().to_string(),
                object: object.name().to_string(),
                operator: "scripted".into(),
                wall_start_unix_ns: recorder::meta::unix_now_ns(),
                software_version: env!("CARGO_PKG_VERSION").into(),
                seed: Some(args.seed),
                scene: Some(sim_task.scene_meta()),
                ..Default::default()
            },
            args.force_n,
        )?),
        None => None,
    };
    let mut judge = Judge::new(&operator, Criteria::default());
    let e = run_episode_observed(
        &args.hand,
        operator.clone(),
        controller,
        args.rate_hz,
        world,
        &mut |v| {
            let crushed = v.world.crush_events().iter().any(|c| c.object == v.object);
            if let Some(p) = v.world.object_pose(v.object) {
                judge.observe(
                    v.t_ns as f64 * 1e-9,
                    v.operator.phase,
                    p.translation.vector,
                    crushed,
                );
            }
            if let Some(r) = recording.as_mut() {
                r.on_tick(v);
            }
        },
    )
    .with_context(|| format!("simulating {} with {}", object.name(), args.hand))?;
    let rest = object.spec().rest_height_m;
    let verdict = judge.verdict();
    let mut phases: Vec<(String, f64)> = Vec::new();
    for f in &e.frames {
        if phases.last().is_none_or(|(p, _)| p != f.phase.name()) {
            phases.push((f.phase.name().to_string(), f.t_s));
        }
    }
    let report = Report {
        hand: args.hand.clone(),
        object: object.name().to_string(),
        task: operator.task.name().to_string(),
        seed: args.seed,
        simulated_s: e.frames.last().map_or(0.0, |f| f.t_s),
        realtime_factor: e.realtime_factor,
        step_median_us: e.step_median_us,
        step_p99_us: e.step_p99_us,
        step_max_us: e.step_max_us,
        lifted_m: (e.max_height_in(Phase::Lift) - rest).max(0.0),
        carried_m: (e.last_height_in(Phase::Transport) - rest).max(0.0),
        crushed: e.crushed,
        success: verdict.success,
        verdict: verdict.reason.clone(),
        scene_seed: scene.seed,
        object_xy_m: scene.object_xy_m,
        object_yaw_rad: scene.object_yaw_rad,
        max_grip_n: e.frames.iter().map(|f| f.grip_force_n).fold(0.0, f64::max),
        phases,
    };
    let recorded = match recording {
        Some(r) => {
            // Scripted episodes are labelled by the judge (world truth).
            let outcome = if verdict.success {
                recorder::Outcome::Success
            } else {
                recorder::Outcome::Failure
            };
            let done = r
                .recorder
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
            "{} · {} · {} (seed {}): {:.1} s simulated at {:.0}× real time",
            report.hand,
            report.object,
            report.task,
            report.seed,
            report.simulated_s,
            report.realtime_factor
        );
        println!(
            "  physics step (1 ms simulated): median {:.1} µs, p99 {:.1} µs, worst {:.1} µs",
            report.step_median_us, report.step_p99_us, report.step_max_us
        );
        println!(
            "  lifted {:.0} mm, carried {:.0} mm above the table, max grip {:.1} N, crushed: {}",
            report.lifted_m * 1e3,
            report.carried_m * 1e3,
            report.max_grip_n,
            if report.crushed { "yes" } else { "no" }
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

/// Arguments for tests: inspire, pick-and-place, compliant at 2 N, 50 Hz.
#[cfg(test)]
pub fn test_args(object: &str) -> SimArgs {
    SimArgs {
        hand: "inspire".into(),
        object: object.into(),
        task: Task::PickPlace,
        controller: ControllerKind::Compliant,
        force_n: 2.0,
        squeeze: 1.0,
        seed: 0,
        scene_seed: None,
        nominal_scene: false,
        rate_hz: 50.0,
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
