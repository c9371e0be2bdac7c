//! The session loop's cost on the simulated world: glove sample → hand
//! command inside the tick (E → D → R_h → G_h → controller → send) for
//! `wuji` and `inspire` (issue target: ≤ 2 ms at p99 for wuji), and a whole
//! tick. Each iteration is one 20 Hz tick; the world steps 50 ms between
//! ticks (outside the measurement, as on the real loop's clock).
//!
//! Group `episode`: one whole scripted guava episode on the nominal scene
//! through the session (`session::scripted`, no cameras, flat out), the
//! world's 1 kHz stepping included, on the shipped G_h and on the ideal
//! torque (the simulator's truth: the loop without G_h's cost); building the
//! world and the session is outside the measurement. Prints the real-time factor
//! (simulated s / wall s), ticks per wall second and where the wall time
//! went (the tick's stages vs stepping the world).
//!
//! Group `live_view` (feature `rerun`): the whole tick's p99 for inspire
//! with no live view and with the rerun live view saving an `.rrd` (its
//! thread doing the conversion), not recording and recording, in one run so
//! that the ratios compare like with like (issue target: the stream adds
//! ≤ 5 % to the tick's p99).

#![allow(clippy::expect_used)]

use std::time::Duration;

use std::ops::ControlFlow;

use criterion::{Criterion, criterion_group, criterion_main};
use devices::sim::{ObjectKind, SceneSpec};
use dexstudio::session::scripted::run_scripted;
use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use dexstudio::session::stats::Stage;
use dexstudio::session::{Session, SessionConfig, TorqueSource};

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
        // No samples when a filter skipped this benchmark.
        if let (Some(l), Some(t)) = (
            s.stats().glove_to_command_us.summary(),
            s.stats().tick_us.summary(),
        ) {
            println!(
                "{hand}: glove to command median {:.0} µs, p99 {:.0} µs, max {:.0} µs over the last {} ticks; whole tick p99 {:.0} µs",
                l.median, l.p99, l.max, l.n, t.p99
            );
            // Where a slow tick's time goes: each stage's median and p99.
            let stages: Vec<String> = Stage::ALL
                .iter()
                .filter_map(|&st| {
                    let r = s.stats().stage_us[st as usize].summary()?;
                    Some(format!("{} {:.0}/{:.0}", st.name(), r.median, r.p99))
                })
                .collect();
            println!("{hand}: stages median/p99 µs: {}", stages.join(", "));
        }
    }
    g.finish();
}

/// The nominal guava episode's world and a session on it.
fn episode_session(hand: &str, torque: TorqueSource) -> (SimSetup, Session) {
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object: ObjectKind::Guava,
        scene: Some(SceneSpec::nominal(ObjectKind::Guava)),
        ..SimTask::default()
    })
    .expect("world");
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .expect("devices");
    let session = setup
        .session(
            devices,
            false,
            SessionConfig {
                torque,
                ..SessionConfig::default()
            },
        )
        .expect("session");
    (setup, session)
}

fn bench_episode(c: &mut Criterion) {
    let mut g = c.benchmark_group("episode");
    g.sample_size(10);
    for hand in ["inspire", "wuji"] {
        for (torque, source) in [
            (TorqueSource::Calibrated, "G_h"),
            (TorqueSource::Ideal, "ideal"),
        ] {
            let (mut simulated_s, mut wall_s, mut ticks, mut tick_s) = (0.0, 0.0, 0_u64, 0.0);
            let mut stage_s = [0.0_f64; Stage::ALL.len()];
            g.bench_function(format!("{hand} guava {source}"), |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    for _ in 0..iters {
                        let (setup, mut session) = episode_session(hand, torque);
                        let run =
                            run_scripted(&setup, &mut session, |_, _| ControlFlow::Continue(()))
                                .expect("episode");
                        total += Duration::from_secs_f64(run.wall_s);
                        simulated_s += run.simulated_s;
                        wall_s += run.wall_s;
                        let st = session.stats();
                        ticks += st.ticks;
                        // An episode's ticks fit in the rings.
                        let sum_s = |r: &dexstudio::session::stats::Ring| {
                            r.values().iter().map(|&v| f64::from(v)).sum::<f64>() * 1e-6
                        };
                        tick_s += sum_s(&st.tick_us);
                        for k in Stage::ALL {
                            stage_s[k as usize] += sum_s(&st.stage_us[k as usize]);
                        }
                    }
                    total
                })
            });
            if wall_s <= 0.0 {
                // Filtered out: nothing ran.
                continue;
            }
            let stages: Vec<String> = Stage::ALL
                .iter()
                .map(|&k| format!("{} {:.0} %", k.name(), 100.0 * stage_s[k as usize] / wall_s))
                .collect();
            println!(
                "{hand} guava on {source}: {:.0}× real time, {:.0} ticks/s; wall time: ticks {:.0} % ({}), the world and the rest {:.0} %",
                simulated_s / wall_s,
                ticks as f64 / wall_s,
                100.0 * tick_s / wall_s,
                stages.join(", "),
                100.0 * (1.0 - tick_s / wall_s)
            );
        }
    }
    g.finish();
}

#[cfg(feature = "rerun")]
fn bench_live_view(c: &mut Criterion) {
    let mut g = c.benchmark_group("live_view");
    g.measurement_time(Duration::from_secs(6));
    let dir = std::env::temp_dir().join(format!("dexstudio-bench-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    // Not recording, the view makes the tick build its records; recording,
    // they are built anyway and the view only adds its queue.
    for (recording, with_view) in [(false, false), (false, true), (true, false), (true, true)] {
        let mut s = session("inspire");
        let tag = format!(
            "{}{}",
            if recording { "rec" } else { "" },
            u8::from(with_view)
        );
        if recording {
            s.start_recording(&dir.join(format!("bench-{tag}.mcap")), Default::default())
                .expect("recording");
        }
        if with_view {
            let target = recorder::live::LiveTarget::Save(dir.join(format!("bench-{tag}.rrd")));
            s.start_live_view(
                recorder::live::LiveViewConfig::new(target),
                Some(&ObjectKind::Guava.spec()),
            )
            .expect("live view");
        }
        let name = match (recording, with_view) {
            (false, false) => "tick",
            (false, true) => "tick with view",
            (true, false) => "recording tick",
            (true, true) => "recording tick with view",
        };
        g.bench_function(format!("inspire {name}"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    s.step().expect("tick");
                    let us = s.stats().tick_us.last().unwrap_or(0.0);
                    total += Duration::from_secs_f64(f64::from(us) * 1e-6);
                }
                total
            })
        });
        let status = |s: &Session| {
            s.live_view_status()
                .unwrap_or_else(|| "no live view".into())
        };
        // The tick's own share: queueing the records (to the recorder and
        // the view), the stage the view adds to.
        let queueing = |s: &Session| {
            s.stats().stage_us[Stage::Record as usize]
                .summary()
                .map_or_else(String::new, |r| {
                    format!("queueing median {:.1} µs, p99 {:.1} µs", r.median, r.p99)
                })
        };
        if let Some(t) = s.stats().tick_us.summary() {
            println!(
                "inspire {name}, flat out: whole tick median {:.0} µs, p99 {:.0} µs over the last {} ticks ({}); {}",
                t.median,
                t.p99,
                t.n,
                queueing(&s),
                status(&s)
            );
        }
        // At the session's own rate (20 Hz, one tick per 50 ms of wall
        // time), as a rollout or a recording runs: flat out, the writer and
        // the view's threads convert a hundred times real time's records
        // and take the tick's cores.
        let ticks = std::env::var("DEXSTUDIO_BENCH_PACED_TICKS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(600_usize);
        if ticks > 0 {
            let period = Duration::from_millis(50);
            let mut us = Vec::with_capacity(ticks);
            let mut next = std::time::Instant::now();
            for _ in 0..ticks {
                next += period;
                s.step().expect("tick");
                us.push(s.stats().tick_us.last().unwrap_or(0.0));
                std::thread::sleep(next.saturating_duration_since(std::time::Instant::now()));
            }
            us.sort_by(f32::total_cmp);
            let at = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
            println!(
                "inspire {name}, at 1×: whole tick median {:.0} µs, p99 {:.0} µs over {ticks} ticks ({}); {}",
                at(0.5),
                at(0.99),
                queueing(&s),
                status(&s)
            );
        }
        drop(s);
        for ext in ["mcap", "rrd"] {
            let _ = std::fs::remove_file(dir.join(format!("bench-{tag}.{ext}")));
        }
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

#[cfg(not(feature = "rerun"))]
fn bench_live_view(_: &mut Criterion) {}

criterion_group!(benches, bench, bench_episode, bench_live_view);
criterion_main!(benches);
