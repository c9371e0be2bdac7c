#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Simulated-world speed: one 1 ms physics step with the hand holding an
//! object (contacts active) and in free air. Real-time factor = 1 ms / step.
//!
//!     cargo bench -p devices --bench sim

use criterion::{Criterion, criterion_group, criterion_main};
use devices::sim::{ObjectKind, OperatorConfig, Phase, ScriptedOperator, SimWorld, WorldConfig};
use retarget::solver::Retargeter;

/// A world where the scripted operator has just lifted the object.
fn lifted(hand_name: &str, object: ObjectKind) -> SimWorld {
    let bundled = retarget::bundled::find(hand_name).expect("bundled hand");
    let hand = bundled.load().expect("hand loads");
    let mut world = SimWorld::new(hand.clone(), WorldConfig::default()).expect("world");
    world.add_object(object, 0.0, 0.0);
    let mut op = ScriptedOperator::new(
        &hand,
        OperatorConfig {
            object,
            ..OperatorConfig::default()
        },
    )
    .expect("operator");
    let mut r = Retargeter::new(
        hand,
        devices::sim::operator::deterministic_retarget_config(),
    )
    .expect("retargeter");
    let until = op.phase_start_s(Phase::Transport).expect("has a transport");
    while world.time_s() < until {
        let s = op.sample(world.time_s());
        let _ = r.solve(&s.keypoints);
        world.command_hand(r.q()).expect("command");
        world.command_arm(&s.wrist_in_tracker);
        world.advance(0.02);
    }
    world
}

fn bench(c: &mut Criterion) {
    for (hand, object) in [
        ("wuji", ObjectKind::Mango),
        ("inspire", ObjectKind::Mango),
        ("wuji", ObjectKind::StackedCups),
    ] {
        let mut w = lifted(hand, object);
        let contacts = w.contacts().len();
        c.bench_function(
            &format!("sim_step_{hand}_{}_held_{contacts}_contacts", object.name()),
            |b| {
                b.iter(|| w.step());
            },
        );
    }
    let bundled = retarget::bundled::find("wuji").expect("wuji");
    let mut free =
        SimWorld::new(bundled.load().expect("hand"), WorldConfig::default()).expect("world");
    free.add_object(ObjectKind::Mango, 0.0, 0.0);
    c.bench_function("sim_step_wuji_mango_free_air", |b| b.iter(|| free.step()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
