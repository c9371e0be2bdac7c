#![allow(clippy::unwrap_used, clippy::expect_used)]
use devices::sim::{ObjectKind, Phase, WorldConfig};
use scenarios::{Controller, operator_for, run_episode};

#[test]
fn explore() {
    let hand = std::env::var("HAND").unwrap_or("wuji".into());
    let seed: u64 = std::env::var("SEED").map(|s| s.parse().unwrap()).unwrap_or(0);
    for (obj, ctl, squeeze) in [
        (ObjectKind::Egg, Controller::Compliant { force_target_n: 2.0 }, 1.0),
        (ObjectKind::Egg, Controller::Compliant { force_target_n: 1.5 }, 1.0),
        (ObjectKind::Egg, Controller::Compliant { force_target_n: 3.0 }, 1.0),
        (ObjectKind::Mango, Controller::Compliant { force_target_n: 2.0 }, 1.0),
        (ObjectKind::Mango, Controller::Compliant { force_target_n: 0.5 }, 1.0),
        (ObjectKind::Mango, Controller::Compliant { force_target_n: 4.0 }, 1.0),
    ] {
        let e = run_episode(&hand, operator_for(obj, seed, squeeze), ctl, 50.0, WorldConfig::default()).unwrap();
        println!(
            "{obj:?} {ctl:?} {squeeze}: crushed={} lift={:.3} transport_end={:.3} max_grip={:.1} rt={:.1}",
            e.crushed,
            e.max_height_in(Phase::Lift),
            e.last_height_in(Phase::Transport),
            e.frames.iter().map(|f| f.grip_force_n).fold(0.0, f64::max),
            e.realtime_factor
        );
    }
}
