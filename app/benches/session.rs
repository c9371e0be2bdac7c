//! The session loop's cost on the simulated world: glove sample → hand
//! command inside the tick (E → D → R_h → G_h → controller → send) for
//! `wuji` and `inspire` (issue target: ≤ 2 ms at p99 for wuji), and a whole
//! tick. Each iteration is one 20 Hz tick; the world steps 50 ms between
//! ticks (outside the measurement, as on the real loop's clock).

#![allow(clippy::expect_used)]

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use dexstudio::session::{Session, SessionConfig};

fn session(hand: &str) -> Session {
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    })
    .expect("world");
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .expect("devices");
    setup
        .session(devices, false, SessionConfig::default())
        .expect("session")
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("session");
    g.measurement_time(Duration::from_secs(8));
    for hand in ["wuji", "inspire"] {
        let mut s = session(hand);
        g.bench_function(format!("{hand} glove to command"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    s.step().expect("tick");
                    let us = s.stats().glove_to_command_us.last().unwrap_or(0.0);
                    total += Duration::from_secs_f64(f64::from(us) * 1e-6);
                }
                total
            })
        });
        let summary = |r: &dexstudio::session::stats::Ring| r.summary().expect("samples");
        let l = summary(&s.stats().glove_to_command_us);
        let t = summary(&s.stats().tick_us);
        println!(
            "{hand}: glove to command median {:.0} µs, p99 {:.0} µs, max {:.0} µs over the last {} ticks; whole tick p99 {:.0} µs",
            l.median, l.p99, l.max, l.n, t.p99
        );
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
