#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The simulated world through the whole stack — scripted operator →
//! retargeting → controller → simulated hand — on the paper's objects.

use control::episode::{Controller, Episode, operator_for, run_episode};
use devices::sim::{ObjectKind, OperatorConfig, Phase, TaskKind, WorldConfig};

const CONTROL_HZ: f64 = 50.0;

fn episode(object: ObjectKind, seed: u64, squeeze: f64, controller: Controller) -> Episode {
    run_episode(
        "wuji",
        operator_for(object, seed, squeeze),
        controller,
        CONTROL_HZ,
        WorldConfig::default(),
    )
    .unwrap()
}

#[test]
fn an_operators_grip_crushes_the_egg_the_compliant_controller_lifts_it_intact() {
    let rest = ObjectKind::Egg.spec().rest_height_m;
    // Without force feedback this operator's pinch crushes the shell.
    let tight = episode(ObjectKind::Egg, 0, 1.0, Controller::Position);
    assert!(tight.crushed, "position control did not crush the egg");
    assert_eq!(tight.crushed_by.as_deref(), Some("index_link4"));
    // The same operator, the same motion, with the compliant controller.
    let gentle = episode(
        ObjectKind::Egg,
        0,
        1.0,
        Controller::Compliant {
            force_target_n: 2.0,
        },
    );
    assert!(!gentle.crushed, "the compliant controller crushed the egg");
    let lifted = gentle.max_height_in(Phase::Lift) - rest;
    assert!(lifted > 0.04, "egg lifted only {lifted} m");
}

#[test]
fn a_weak_grip_drops_the_mango_during_transport() {
    let rest = ObjectKind::Mango.spec().rest_height_m;
    let run = |transport_grip: f64| {
        let op = OperatorConfig {
            transport_grip,
            ..operator_for(ObjectKind::Mango, 0, 1.0)
        };
        run_episode(
            "wuji",
            op,
            Controller::Position,
            CONTROL_HZ,
            WorldConfig::default(),
        )
        .unwrap()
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
}

#[test]
fn the_handover_pull_shows_on_the_wrist_ft() {
    let op = OperatorConfig {
        task: TaskKind::Handover,
        ..operator_for(ObjectKind::Mango, 0, 1.0)
    };
    let e = run_episode(
        "wuji",
        op,
        Controller::Position,
        CONTROL_HZ,
        WorldConfig::default(),
    )
    .unwrap();
    let handover: Vec<_> = e
        .frames
        .iter()
        .filter(|f| f.phase == Phase::Handover)
        .collect();
    assert!(handover.len() > 10);
    // Holding still before the person takes it vs. while they pull (+y).
    let before = handover[5].wrist_force_in_world_n;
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
    let e = episode(ObjectKind::Mango, 0, 1.0, Controller::Position);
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
    let a = episode(
        ObjectKind::Guava,
        7,
        1.0,
        Controller::Compliant {
            force_target_n: 2.0,
        },
    );
    let b = episode(
        ObjectKind::Guava,
        7,
        1.0,
        Controller::Compliant {
            force_target_n: 2.0,
        },
    );
    assert_eq!(a.frames, b.frames);
    let c = episode(
        ObjectKind::Guava,
        8,
        1.0,
        Controller::Compliant {
            force_target_n: 2.0,
        },
    );
    assert_ne!(a.frames, c.frames);
}
