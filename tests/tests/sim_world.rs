#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The simulated world through the whole stack — the scripted operator's
//! glove → latent → R_h → G_h → compliant controller → limit guard →
//! simulated hand, its tracker → clutch → arm — on the paper's objects, every
//! episode through the session (`dexstudio::session::scripted`) at the rate
//! `sim` and `record` run, on the nominal scene.

use std::ops::ControlFlow;

use devices::sim::{ObjectKind, Phase, SceneSpec, TaskKind};
use dexstudio::session::scripted::{ScriptedRun, run_scripted};
use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use dexstudio::session::{SessionConfig, TorqueSource};
use nalgebra::Vector3;

/// The world after one session step.
#[derive(Clone, Debug, PartialEq)]
struct Frame {
    t_s: f64,
    phase: Phase,
    object_in_world: Vector3<f64>,
    /// The wrist F/T force (untared: hand weight included), world axes.
    wrist_force_in_world_n: Vector3<f64>,
    q_rad: Vec<f64>,
    /// The command the session sent.
    q_cmd_rad: Vec<f64>,
}

struct Episode {
    run: ScriptedRun,
    frames: Vec<Frame>,
}

impl Episode {
    /// Highest object z during a phase (NaN when the phase never ran).
    fn max_height_in(&self, phase: Phase) -> f64 {
        self.frames
            .iter()
            .filter(|f| f.phase == phase)
            .map(|f| f.object_in_world.z)
            .fold(f64::NAN, f64::max)
    }

    /// Object z at the last frame of a phase.
    fn last_height_in(&self, phase: Phase) -> f64 {
        self.frames
            .iter()
            .rev()
            .find(|f| f.phase == phase)
            .map_or(f64::NAN, |f| f.object_in_world.z)
    }
}

/// Inspire, the egg on the scene of seed 0, seed 0, squeezed harder than
/// the gesture (1.3): what `dexstudio sim --hand inspire --object egg
/// --squeeze 1.3` runs.
fn egg_task() -> SimTask {
    SimTask {
        hand: "inspire".into(),
        object: ObjectKind::Egg,
        squeeze: 1.3,
        scene: Some(SceneSpec::draw(ObjectKind::Egg, 0)),
        ..SimTask::default()
    }
}

/// Wuji on the nominal scene of `object`, seed 0, the operator's gesture.
fn task(object: ObjectKind) -> SimTask {
    SimTask {
        hand: "wuji".into(),
        object,
        scene: Some(SceneSpec::nominal(object)),
        ..SimTask::default()
    }
}

/// The compliant controller on the shipped calibration G_h (the product's
/// path, what `sim` and `record` run).
fn compliant() -> SessionConfig {
    SessionConfig::default()
}

/// q_cmd = q_ref: an operator without force feedback.
fn position() -> SessionConfig {
    SessionConfig {
        position_control: true,
        ..SessionConfig::default()
    }
}

/// Runs `task`'s scripted episode through a session, flat out on the
/// simulated clock, recording the world after every step.
fn episode(task: &SimTask, config: SessionConfig) -> Episode {
    let setup = SimSetup::build(task).unwrap();
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    let mut session = setup.session(devices, false, config).unwrap();
    let obj = setup.object;
    let mut frames = Vec::new();
    let run = run_scripted(&setup, &mut session, |session, _| {
        setup.sim.with_shared(|s| {
            let w = &s.world;
            let t_s = w.time_s();
            frames.push(Frame {
                t_s,
                phase: s.operator.as_ref().unwrap().phase(t_s),
                object_in_world: w.object_pose(obj).unwrap().translation.vector,
                wrist_force_in_world_n: w.root_in_world().rotation * w.wrist_wrench_raw().force_n,
                q_rad: w.q_rad().to_vec(),
                q_cmd_rad: session.q_cmd().to_vec(),
            });
        });
        ControlFlow::Continue(())
    })
    .unwrap();
    Episode { run, frames }
}

#[test]
fn an_operators_grip_crushes_the_egg_the_compliant_controller_lifts_it_intact() {
    let rest = ObjectKind::Egg.spec().rest_height_m;
    // Without force feedback this operator's harder squeeze crushes the
    // shell.
    let tight = episode(&egg_task(), position());
    assert!(
        tight.run.verdict.crushed,
        "position control did not crush the egg: {}",
        tight.run.verdict.reason
    );
    assert!(tight.run.crushed_by.is_some());
    // The same operator, the same motion, with the compliant controller on
    // the shipped G_h: the egg is carried and placed whole.
    let gentle = episode(&egg_task(), compliant());
    assert!(
        !gentle.run.verdict.crushed,
        "the compliant controller crushed the egg (by {:?})",
        gentle.run.crushed_by
    );
    let lifted = gentle.max_height_in(Phase::Lift) - rest;
    assert!(lifted > 0.04, "egg lifted only {lifted} m");
    assert!(gentle.run.verdict.success, "{}", gentle.run.verdict.reason);
}

#[test]
fn a_weak_grip_drops_the_mango_during_transport() {
    let rest = ObjectKind::Mango.spec().rest_height_m;
    let run = |transport_grip: f64| {
        episode(
            &SimTask {
                transport_grip,
                // An operator who relaxes and does not look.
                watches_grip: false,
                ..task(ObjectKind::Mango)
            },
            position(),
        )
    };
    let firm = run(1.0);
    let carried = firm.last_height_in(Phase::Transport) - rest;
    assert!(
        carried > 0.05,
        "a firm grip should carry the mango ({carried} m)"
    );
    // The operator relaxes to 60 % of the grip once the mango is up.
    let weak = run(0.6);
    let lifted = weak.max_height_in(Phase::Lift) - rest;
    assert!(lifted > 0.05, "the grasp should lift it first ({lifted} m)");
    let end = weak.last_height_in(Phase::Transport) - rest;
    assert!(
        end < 0.01,
        "the mango should have slipped out: {end} m above the table"
    );
    assert!(!weak.run.verdict.success, "{}", weak.run.verdict.reason);
}

#[test]
fn the_handover_pull_shows_on_the_wrist_ft() {
    let e = episode(
        &SimTask {
            task: TaskKind::Handover,
            ..task(ObjectKind::Mango)
        },
        position(),
    );
    let handover: Vec<_> = e
        .frames
        .iter()
        .filter(|f| f.phase == Phase::Handover)
        .collect();
    assert!(handover.len() > 10, "{} handover steps", handover.len());
    // Holding still before the person takes it (0.1 s in) vs. while they
    // pull (+y).
    let before = handover[2].wrist_force_in_world_n;
    let pulled = handover
        .iter()
        .map(|f| f.wrist_force_in_world_n.y - before.y)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(pulled > 3.0, "pull seen on the F/T: {pulled} N");
    // The person took it: it ends up at their hand, not on the table.
    let last = e.frames.last().unwrap().object_in_world;
    assert!(last.z > 0.15 && last.y > 0.35, "mango at {last:?}");
}

#[test]
fn holding_the_mango_adds_its_weight_to_the_wrist_ft() {
    let e = episode(&task(ObjectKind::Mango), position());
    let m = ObjectKind::Mango.spec().mass_kg;
    let approach = e
        .frames
        .iter()
        .find(|f| f.phase == Phase::Approach)
        .unwrap();
    let carried: Vec<_> = e
        .frames
        .iter()
        .filter(|f| f.phase == Phase::Transport)
        .collect();
    // Mean vertical load while carried, minus the hand alone.
    let mean_z = carried
        .iter()
        .map(|f| f.wrist_force_in_world_n.z)
        .sum::<f64>()
        / carried.len() as f64;
    let added = approach.wrist_force_in_world_n.z - mean_z;
    assert!(
        (added - m * 9.81).abs() < 0.35 * m * 9.81,
        "added load {added} N, weight {} N",
        m * 9.81
    );
}

#[test]
fn the_same_seed_gives_the_same_episode() {
    let seeded = |seed: u64| {
        episode(
            &SimTask {
                seed,
                ..task(ObjectKind::Guava)
            },
            compliant(),
        )
    };
    let a = seeded(7);
    let b = seeded(7);
    assert!(a.frames.len() > 100);
    assert_eq!(a.frames, b.frames);
    assert_eq!(a.run.verdict, b.run.verdict);
    let c = seeded(8);
    assert_ne!(a.frames, c.frames);
}

/// The ideal torque (the simulator's truth) is still selectable for
/// comparison; on it the compliant controller keeps the egg whole too.
#[test]
fn the_ideal_torque_also_keeps_the_egg_whole() {
    let gentle = episode(
        &egg_task(),
        SessionConfig {
            torque: TorqueSource::Ideal,
            ..SessionConfig::default()
        },
    );
    assert!(
        !gentle.run.verdict.crushed,
        "crushed by {:?}",
        gentle.run.crushed_by
    );
}
