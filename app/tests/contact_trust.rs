//! The contact channel and the compliant controller through the session on
//! the simulated world, with the shipped G_h (not the simulator's truth):
//! a free hand reads no force and its joints stay where the operator puts
//! them; a held object's loaded joints settle at τ_des at every control
//! rate the product runs.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use devices::sim::{ObjectKind, Phase};
use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use dexstudio::session::{Session, SessionConfig};
use nalgebra::Vector3;

/// A session on `setup` driven by `input`, without cameras, flat out.
fn session_on(setup: &SimSetup, input: &InputSource, config: SessionConfig) -> Session {
    let devices = setup.devices(input, Cameras::None).unwrap();
    setup.session(devices, false, config).unwrap()
}

fn free_air_session(
    hand: &str,
    rate_hz: f64,
) -> (Session, dexstudio::session::manual::ManualInput) {
    let (s, manual, _) = free_air_setup(hand, rate_hz);
    (s, manual)
}

fn free_air_setup(
    hand: &str,
    rate_hz: f64,
) -> (Session, dexstudio::session::manual::ManualInput, SimSetup) {
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object: ObjectKind::Guava,
        ..SimTask::default()
    })
    .unwrap();
    let manual = setup.manual_input();
    // Well above the table and the object: nothing to touch.
    manual.update(|s| s.nudge(Vector3::new(0.0, 0.0, 0.3)));
    let s = session_on(
        &setup,
        &InputSource::Manual(manual.clone()),
        SessionConfig {
            rate_hz,
            ..SessionConfig::default()
        },
    );
    (s, manual, setup)
}

/// The operator's free-air motion at full speed: open → power grasp →
/// open → pinch → open → tripod, 0.4 s per move, looped.
fn free_air_blend(t_s: f64) -> [f64; 3] {
    let cycle = 2.4;
    let u = (t_s % cycle) / 0.4;
    let k = u as usize;
    let a = u - k as f64;
    let closing = |pose: usize| {
        let mut b = [0.0; 3];
        b[pose] = a;
        b
    };
    let opening = |pose: usize| {
        let mut b = [0.0; 3];
        b[pose] = 1.0 - a;
        b
    };
    match k {
        0 => closing(0),
        1 => opening(0),
        2 => closing(1),
        3 => opening(1),
        4 => closing(2),
        _ => opening(2),
    }
}

/// One tick of the free-air motion at `t_s` into it.
fn step_free_air(s: &mut Session, manual: &dexstudio::session::manual::ManualInput, t_s: f64) {
    let blend = free_air_blend(t_s);
    manual.update(|m| {
        for (k, w) in blend.iter().enumerate() {
            m.set_blend(k, *w);
        }
    });
    s.step().unwrap();
}

/// Per finger, the p99 of |f| over `seconds` of free-air motion, and the
/// largest retreat any joint made.
fn free_air(hand: &str, seconds: f64) -> (Vec<f64>, f64) {
    let (mut s, manual) = free_air_session(hand, 20.0);
    let t0 = s.now_ns();
    let end = t0 + (seconds * 1e9) as u64;
    let n_fingers = s.output().fingers.len();
    let mut forces: Vec<Vec<f64>> = vec![Vec::new(); n_fingers];
    let mut worst_retreat: f64 = 0.0;
    while s.now_ns() < end {
        let t = (s.now_ns() - t0) as f64 * 1e-9;
        step_free_air(&mut s, &manual, t);
        // The first second fills G_h's history.
        if t < 1.0 {
            continue;
        }
        let o = s.output();
        for (k, f) in o.fingers.iter().enumerate() {
            forces[k].push(f.tip.force_n.norm());
        }
        for &r in &o.retreat_rad {
            worst_retreat = worst_retreat.max(r);
        }
    }
    let p99 = forces
        .iter_mut()
        .map(|f| control::calibration::deadband::quantile(f, 0.99))
        .collect();
    (p99, worst_retreat)
}

/// A free hand in fast free-air motion reads no force through the shipped
/// G_h and its no-contact deadband: under 0.3 N (p99) on every finger of
/// both hands (session 23: Wuji ≤ 0.08 N, Inspire ≤ 0.03 N, since G_h trains
/// on coordinated free moves and the tip force leaves out the directions a
/// finger's joints barely sense; before, the Wuji thumb read 0.98 N and,
/// with the retrained G_h alone, the nearly straight ring finger 1.47 N) —
/// and the controller moves no joint off the operator's reference by more
/// than 0.01 rad over a minute of it.
#[test]
fn a_free_hand_reads_no_force_and_holds_its_reference() {
    for (hand, bound_n) in [("wuji", 0.3), ("inspire", 0.3)] {
        let (p99, retreat) = free_air(hand, 60.0);
        println!("{hand}: |f| p99 per finger {p99:.3?} N, largest retreat {retreat:.4} rad");
        if std::env::var("MEASURE_ONLY").is_ok() {
            continue;
        }
        for (k, f) in p99.iter().enumerate() {
            assert!(
                *f < bound_n,
                "{hand} finger {k}: |f| p99 {f:.3} N in free air"
            );
        }
        assert!(
            retreat <= 0.01,
            "{hand}: a joint retreated {retreat:.4} rad with nothing to touch"
        );
    }
}

/// One scripted pick-and-place of `object` through the session: (crushed,
/// peak grip force on the object (world truth), N).
fn pick(
    hand: &str,
    object: ObjectKind,
    seed: u64,
    squeeze: f64,
    position_control: bool,
) -> (bool, f64) {
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object,
        seed,
        squeeze,
        // A randomised scene per seed (object position and yaw, start pose).
        scene: Some(devices::sim::SceneSpec::draw(object, seed)),
        ..SimTask::default()
    })
    .unwrap();
    let mut s = session_on(
        &setup,
        &InputSource::Scripted,
        SessionConfig {
            position_control,
            torque: if std::env::var("IDEAL").is_ok() {
                dexstudio::session::TorqueSource::Ideal
            } else {
                dexstudio::session::TorqueSource::Calibrated
            },
            ..SessionConfig::default()
        },
    );
    // The one scripted-episode loop (the operator's hand scaled to the
    // reference first, as in `sim`, `record` and `demo-check`).
    let run = dexstudio::session::scripted::run_scripted(&setup, &mut s, |_, _| {
        std::ops::ControlFlow::Continue(())
    })
    .unwrap();
    let peak = run.max_grip_n;
    let obj = setup.object;
    let crushed = setup
        .sim
        .with_world(|w| w.crush_events().iter().any(|c| c.object == obj));
    (crushed, peak)
}

/// The operator's grip depth in `compliance_saves_what_position_control_crushes`
/// (`DEXSTUDIO_SQUEEZE`; 1: the grasp pose the operator closes to).
fn squeeze() -> f64 {
    std::env::var("DEXSTUDIO_SQUEEZE").map_or(1.0, |s| s.parse().unwrap())
}

/// Scenes per object and hand in `compliance_saves_what_position_control_crushes`
/// (20 for the figures in the README: `DEXSTUDIO_SCENES=20`).
fn scenes() -> u64 {
    std::env::var("DEXSTUDIO_SCENES").map_or(3, |s| s.parse().unwrap())
}

/// Through the shipped G_h, the compliant controller crushes no more eggs,
/// cookies and stacked cups than position control, and grips them with a
/// lower peak force — all but the Inspire cookie: on its index pinch
/// (squeeze 0.6) the retreat lets the cookie slip, and the scripted operator,
/// watching the grip, closes further (mean peak 5.9 N against 5.6 N over 20
/// scenes, session 22). It does not save every egg: on a grip that closes
/// fast into the object, the retreat the stability condition allows cannot
/// keep up; the figures over 20 scenes are in `docs/control.md`. The peak
/// forces are compared only over 20 scenes or more (`DEXSTUDIO_SCENES=20`):
/// CI's 3-scene mean moves by more than the difference (the Wuji egg: 14.5
/// against 13.2 N on 3 scenes, 12.9 against 13.8 N on 20).
#[test]
fn compliance_saves_what_position_control_crushes() {
    for hand in ["inspire", "wuji"] {
        for object in [
            ObjectKind::Egg,
            ObjectKind::SoftCookie,
            ObjectKind::StackedCups,
        ] {
            let (mut crushed_pos, mut crushed_comp) = (0, 0);
            let (mut peak_pos, mut peak_comp) = (0.0, 0.0);
            let n = scenes();
            for seed in 0..n {
                let (c, p) = pick(hand, object, seed, squeeze(), true);
                crushed_pos += u64::from(c);
                peak_pos += p / n as f64;
                let (c, p) = pick(hand, object, seed, squeeze(), false);
                crushed_comp += u64::from(c);
                peak_comp += p / n as f64;
            }
            println!(
                "{hand} {}: crushed position {crushed_pos}/{n}, compliant {crushed_comp}/{n}; \
                 mean peak force position {peak_pos:.1} N, compliant {peak_comp:.1} N",
                object.name()
            );
            if std::env::var("MEASURE_ONLY").is_ok() {
                continue;
            }
            assert!(
                crushed_comp <= crushed_pos,
                "{hand} {}: compliant crushed {crushed_comp}, position {crushed_pos}",
                object.name()
            );
            let slips_and_regrips = hand == "inspire" && object == ObjectKind::SoftCookie;
            assert!(
                n < 20 || slips_and_regrips || peak_comp < peak_pos,
                "{hand} {}: compliant peak {peak_comp:.1} N, position {peak_pos:.1} N",
                object.name()
            );
        }
    }
}

/// One steady hold: the scripted operator grasps `object` and holds still
/// from the end of its grasp phase (on the table) for `hold_s`. Per dof,
/// every tick after the freeze: (t from the freeze, |τ̂|, τ_des, retreat).
struct Hold {
    rows: Vec<HoldRow>,
    crushed: bool,
}

/// One tick of a hold, per dof.
struct HoldRow {
    t_s: f64,
    tau_nm: Vec<f64>,
    tau_des_nm: Vec<f64>,
    retreat_rad: Vec<f64>,
    true_tau_nm: Vec<f64>,
    q_ref_rad: Vec<f64>,
}

fn hold(hand: &str, object: ObjectKind, rate_hz: f64, hold_s: f64, seed: u64) -> Hold {
    let squeeze = std::env::var("SQUEEZE").map_or(1.0, |s| s.parse().unwrap());
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object,
        seed,
        squeeze,
        ..SimTask::default()
    })
    .unwrap();
    let freeze = setup.sim.with_shared(|sh| {
        let op = sh.operator.as_mut().unwrap();
        let t = op.phase_end_s(Phase::Grasp).unwrap();
        op.freeze_at(t);
        t
    });
    let mut s = session_on(
        &setup,
        &InputSource::Scripted,
        SessionConfig {
            rate_hz,
            ..SessionConfig::default()
        },
    );
    setup.calibrate_operator(&mut s).unwrap();
    let t0 = s.now_ns();
    let end = t0 + ((freeze + hold_s) * 1e9) as u64;
    let mut rows = Vec::new();
    while s.now_ns() < end {
        s.step().unwrap();
        let t = (s.now_ns() - t0) as f64 * 1e-9 - freeze;
        if t >= 0.0 {
            let truth = setup
                .sim
                .with_world(|w| w.true_torque_nm().iter().map(|x| x.abs()).collect());
            let o = s.output();
            rows.push(HoldRow {
                t_s: t,
                tau_nm: o.tau_nm.iter().map(|x| x.abs()).collect(),
                tau_des_nm: o.tau_des_nm.clone(),
                retreat_rad: o.retreat_rad.clone(),
                true_tau_nm: truth,
                q_ref_rad: o.q_ref_rad.clone(),
            });
        }
    }
    let crushed = setup.sim.with_world(|w| !w.crush_events().is_empty());
    Hold { rows, crushed }
}

/// Per dof that the controller holds engaged at the end of the hold (its
/// retreat is off zero and under o_max): the largest |τ̂ − τ_des| / τ_des
/// after the first second, and the largest swing between consecutive
/// turning points of a 0.25 s running mean of |τ̂| over τ_des after it.
fn settling(h: &Hold) -> Vec<(usize, f64, f64)> {
    let Some(last) = h.rows.last() else {
        return Vec::new();
    };
    let n = last.tau_nm.len();
    let mut out = Vec::new();
    for j in 0..n {
        if !(last.retreat_rad[j] > 1e-3 && last.retreat_rad[j] < 0.39) {
            continue;
        }
        let after: Vec<_> = h.rows.iter().filter(|r| r.t_s >= 1.0).collect();
        let worst = after
            .iter()
            .map(|r| (r.tau_nm[j] - r.tau_des_nm[j]).abs() / r.tau_des_nm[j].max(1e-6))
            .fold(0.0, f64::max);
        let k = (after.len() / 16).max(1);
        let mean: Vec<f64> = after
            .windows(k)
            .map(|w| {
                w.iter()
                    .map(|r| r.tau_nm[j] / r.tau_des_nm[j].max(1e-6))
                    .sum::<f64>()
                    / k as f64
            })
            .collect();
        let mut turns = Vec::new();
        for w in mean.windows(3) {
            if (w[1] - w[0]) * (w[2] - w[1]) < 0.0 {
                turns.push(w[1]);
            }
        }
        let swing = turns
            .windows(2)
            .map(|t| (t[1] - t[0]).abs())
            .fold(0.0, f64::max);
        out.push((j, worst, swing));
    }
    out
}

#[test]
#[ignore = "experiment: prints the steady hold at each rate"]
fn print_holds() {
    let list = |var: &str, default: &str| -> Vec<String> {
        std::env::var(var)
            .unwrap_or(default.into())
            .split(',')
            .map(String::from)
            .collect()
    };
    for hand in list("HANDS", "wuji,inspire") {
        for obj in list("OBJECTS", "egg,stacked_cups,guava") {
            for rate in list("RATES", "20,50,100") {
                let rate: f64 = rate.parse().unwrap();
                let h = hold(&hand, ObjectKind::from_name(&obj).unwrap(), rate, 4.0, 0);
                if let Ok(j) = std::env::var("TRACE_DOF") {
                    let j: usize = j.parse().unwrap();
                    for r in h.rows.iter().step_by((rate / 10.0) as usize) {
                        println!(
                            "  t {:.2} tau {:.3} true {:.3} des {:.3} r {:.3}",
                            r.t_s, r.tau_nm[j], r.true_tau_nm[j], r.tau_des_nm[j], r.retreat_rad[j]
                        );
                    }
                }
                if let Ok(j) = std::env::var("TRACE_DOF") {
                    // The reference's jitter over the hold after 1 s: its SD
                    // and the SD of its tick-to-tick step.
                    let j: usize = j.parse().unwrap();
                    let q: Vec<f64> = h
                        .rows
                        .iter()
                        .filter(|r| r.t_s >= 1.0)
                        .map(|r| r.q_ref_rad[j])
                        .collect();
                    let sd = |v: &[f64]| {
                        let m = v.iter().sum::<f64>() / v.len() as f64;
                        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
                    };
                    let steps: Vec<f64> = q.windows(2).map(|w| w[1] - w[0]).collect();
                    println!(
                        "  q_ref j{j}: SD {:.4} rad, step SD {:.4} rad",
                        sd(&q),
                        sd(&steps)
                    );
                }
                let s = settling(&h);
                let line: Vec<String> = s
                    .iter()
                    .map(|(j, w, sw)| {
                        format!("j{j} off {:.0}% swing {:.0}%", 100.0 * w, 100.0 * sw)
                    })
                    .collect();
                println!(
                    "{hand} {obj} {rate} Hz crushed {}: {}",
                    h.crushed,
                    line.join(", ")
                );
            }
        }
    }
}

/// Where a free-air phantom comes from (`PROBE_HAND`, default wuji;
/// `PROBE_FINGER`, default 0, the thumb): per dof of the finger, over the
/// ticks whose |f| exceeds 0.3 N, how far the dof is from its limits, its
/// speed, and G_h's τ̂ against the deadband and the world's true torque.
#[test]
#[ignore = "a probe: cargo test -p dexstudio --release --test contact_trust phantom_probe -- --ignored --nocapture"]
fn phantom_probe() {
    let hand = std::env::var("PROBE_HAND").unwrap_or_else(|_| "wuji".into());
    let (mut s, manual, setup) = free_air_setup(&hand, 20.0);
    let t0 = s.now_ns();
    let end = t0 + 60_000_000_000;
    let fi: usize = std::env::var("PROBE_FINGER").map_or(0, |v| v.parse().unwrap());
    let finger = s.hand().fingers[fi].clone();
    let m = s.hand().model.clone();
    let dead = s.no_load_deadband().to_vec();
    println!(
        "finger {fi} dofs {:?}, deadband {:?}",
        finger.dofs,
        finger.dofs.iter().map(|&d| dead[d]).collect::<Vec<_>>()
    );
    let mut rows = Vec::new();
    while s.now_ns() < end {
        let t = (s.now_ns() - t0) as f64 * 1e-9;
        step_free_air(&mut s, &manual, t);
        if t < 1.0 {
            continue;
        }
        let o = s.output();
        let st = s.hand_state();
        let f = o.fingers[fi].tip.force_n.norm();
        let truth = setup.sim.with_world(|w| w.true_torque_nm().to_vec());
        let dofs: Vec<(f64, f64, f64, f64)> = finger
            .dofs
            .iter()
            .map(|&d| {
                let q = st.q_rad[d];
                let lim = (q - m.dofs[d].lower).min(m.dofs[d].upper - q);
                (lim, st.q_dot_rad_s[d], o.tau_nm[d], truth[d])
            })
            .collect();
        rows.push((t, f, dofs));
    }
    let hot: Vec<_> = rows.iter().filter(|r| r.1 > 0.3).collect();
    println!("{} of {} ticks over 0.3 N", hot.len(), rows.len());
    for r in hot.iter().take(60) {
        println!(
            "t {:.2} (phase {:.2} of 2.4) |f| {:.2}: {}",
            r.0,
            (r.0 - 1.0) % 2.4,
            r.1,
            r.2.iter()
                .map(|(lim, qd, tau, e)| format!(
                    "[lim {lim:.3} qd {qd:+.2} tau {tau:+.3} true {e:+.3}]"
                ))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
}
