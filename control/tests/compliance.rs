//! The compliant controller at the rates the product runs, and its lateral
//! joints: the stability condition of `compliant.rs` on a spring contact,
//! and an abduction joint that yields away from a push from either side.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use control::compliant::CompliantController;
use control::params::{CompliantParams, ControlParams};
use control::tick::{ContactTick, synthetic_predictor};
use retarget::{FingerName, bundled};

/// The control rates the session runs at.
const RATES_HZ: [f64; 3] = [20.0, 50.0, 100.0];

/// A spring contact τ = k (q − q_c) beyond q_c under a position servo that
/// reaches q_cmd within the tick (the harshest servo: no smoothing), for
/// `seconds`, from a reference `overshoot` τ_des past the target. Returns
/// (time from first contact, |τ|) per tick.
fn spring_run(
    params: CompliantParams,
    k_nm_per_rad: f64,
    rate_hz: f64,
    seconds: f64,
) -> Vec<(f64, f64)> {
    jittery_spring_run(params, k_nm_per_rad, rate_hz, seconds, 0.0)
}

/// `spring_run` with the operator's reference jittering: q_ref + n_t, n
/// Gaussian with `jitter_rad` SD, seeded (a held glove through R_h; 0: a
/// still reference).
fn jittery_spring_run(
    params: CompliantParams,
    k_nm_per_rad: f64,
    rate_hz: f64,
    seconds: f64,
    jitter_rad: f64,
) -> Vec<(f64, f64)> {
    let tau_des = 0.1;
    let q_ref = 1.0;
    // The reference presses three times the target into the contact.
    let q_contact = q_ref - 3.0 * tau_des / k_nm_per_rad;
    let dt = 1.0 / rate_hz;
    let mut rng = retarget::rng::Rng::new(7);
    let mut c = CompliantController::new(1, params);
    let mut q = q_ref;
    let mut q_cmd = [q_ref];
    let mut r = [0.0];
    let mut out = Vec::new();
    for i in 0..(seconds * rate_hz) as usize {
        let tau = k_nm_per_rad * (q - q_contact).max(0.0);
        out.push((i as f64 * dt, tau));
        let noisy = q_ref + jitter_rad * rng.normal();
        c.step(&[noisy], &[tau], &[tau_des], dt, &mut q_cmd, &mut r);
        assert!(q_cmd[0] <= noisy + 1e-12, "closed past q_ref");
        q = q_cmd[0];
    }
    out
}

/// A loaded joint under a jittering reference (0.004 rad SD, what the sim
/// glove gives a held pose; the stiffness of a quarter of the design one, so
/// the jitter is ±12 % of τ_des): with the shipped reference band the grip
/// settles to ±10 % within 1 s and holds it within 5 %; without the band
/// the jitter goes through to the grip.
#[test]
fn the_reference_band_keeps_glove_jitter_out_of_a_loaded_grip() {
    for hand in ["wuji", "inspire"] {
        let p = ControlParams::for_family(retarget::HandFamily::from_hand_name(hand))
            .unwrap()
            .compliant;
        assert!(p.reference_band_rad > 0.0, "{hand}");
        let k = 0.25 * CompliantParams::DESIGN_STIFFNESS_NM_PER_RAD;
        for rate in RATES_HZ {
            let (worst, p2p) = settle(&jittery_spring_run(p, k, rate, 6.0, 0.004));
            assert!(
                worst <= 0.10 && p2p <= 0.05,
                "{hand} at {rate} Hz: off by {:.1} %, oscillating {:.1} %",
                100.0 * worst,
                100.0 * p2p
            );
            let no_band = CompliantParams {
                reference_band_rad: 0.0,
                ..p
            };
            let (worst, _) = settle(&jittery_spring_run(no_band, k, rate, 6.0, 0.004));
            assert!(worst > 0.2, "{hand} at {rate} Hz without the band: {worst}");
        }
    }
}

/// After the first second: the largest |τ − τ_des| / τ_des, and the
/// largest swing between consecutive turning points of |τ| over τ_des (a
/// monotone approach has none: it does not oscillate).
fn settle(run: &[(f64, f64)]) -> (f64, f64) {
    let tau_des = 0.1;
    let after: Vec<f64> = run.iter().filter(|(t, _)| *t >= 1.0).map(|r| r.1).collect();
    let worst = after
        .iter()
        .map(|t| (t - tau_des).abs() / tau_des)
        .fold(0.0, f64::max);
    let mut turns = Vec::new();
    for w in after.windows(3) {
        if (w[1] - w[0]) * (w[2] - w[1]) < 0.0 {
            turns.push(w[1]);
        }
    }
    let swing = turns
        .windows(2)
        .map(|t| (t[1] - t[0]).abs() / tau_des)
        .fold(0.0, f64::max);
    (worst, swing)
}

/// The shipped gains of every hand family meet the stability condition of
/// `compliant.rs` at 20, 50 and 100 Hz on every contact stiffness up to the
/// one it is stated for: |τ| within ±10 % of τ_des after 1 s and no
/// oscillation above 5 % after it.
#[test]
fn shipped_gains_settle_at_every_rate() {
    for hand in ["wuji", "inspire"] {
        let p = ControlParams::for_family(retarget::HandFamily::from_hand_name(hand))
            .unwrap()
            .compliant;
        let k_max = CompliantParams::DESIGN_STIFFNESS_NM_PER_RAD;
        for rate in RATES_HZ {
            assert!(
                p.is_stable_on(k_max, 1.0 / rate),
                "{hand}: the stated condition fails at {rate} Hz"
            );
            for k in [0.25 * k_max, 0.5 * k_max, k_max] {
                let (worst, p2p) = settle(&spring_run(p, k, rate, 4.0));
                assert!(
                    worst <= 0.10 && p2p <= 0.05,
                    "{hand} at {rate} Hz on {k} N·m/rad: off by {:.1} %, oscillating {:.1} %",
                    100.0 * worst,
                    100.0 * p2p
                );
            }
        }
    }
}

/// The gains shipped before (k_p 0.05, k_i 1.0) limit-cycle on the stated
/// stiffness at the session's 20 Hz: the condition refuses them and the
/// spring run shows why.
#[test]
fn the_old_gains_limit_cycle_at_20_hz() {
    let old = CompliantParams {
        kp_rad_per_nm: 0.05,
        ki_rad_per_nm_s: 1.0,
        ..ControlParams::for_family(retarget::HandFamily::Wuji)
            .unwrap()
            .compliant
    };
    let k = CompliantParams::DESIGN_STIFFNESS_NM_PER_RAD;
    assert!(!old.is_stable_on(k, 0.05));
    let (_, p2p) = settle(&spring_run(old, k, 20.0, 4.0));
    assert!(p2p > 0.5, "peak-to-peak {p2p}");
}

/// The wuji index finger's abduction joint against a sideways spring, from
/// either side: it yields away from the push (toward −q when the load is
/// on its +q side, toward +q when on its −q side) and settles at its τ_des.
#[test]
fn a_lateral_push_from_either_side_makes_the_finger_yield_away() {
    let hand = bundled::find("wuji").unwrap().load().unwrap();
    let n = hand.model.dof_count();
    let index = hand.finger(FingerName::Index).unwrap().dofs.clone();
    let params = ControlParams::for_family(retarget::HandFamily::Wuji).unwrap();
    let predictor = synthetic_predictor(&hand, 0).unwrap();
    let mut tick = ContactTick::new(hand.clone(), params, predictor).unwrap();
    let lateral = *index.iter().find(|&&d| tick.is_lateral(d)).unwrap();
    let k = 5.0;
    for side in [1.0f64, -1.0] {
        tick.reset();
        let mut q = hand.model.rest_configuration();
        let q_contact = q[lateral];
        let mut q_ref = q.clone();
        // The operator pushes 0.1 rad into the obstacle.
        q_ref[lateral] = q_contact + side * 0.1;
        q[lateral] = q_ref[lateral];
        let mut tau = vec![0.0; n];
        let mut last = 0.0;
        for _ in 0..400 {
            // The servo pushes into the obstacle: torque toward it.
            let pen = side * (q[lateral] - q_contact);
            tau[lateral] = side * k * pen.max(0.0);
            let cmd = tick
                .step_with_torque(&q, &tau, &q_ref, 0.05)
                .unwrap()
                .to_vec();
            q.copy_from_slice(&cmd);
            last = tau[lateral];
        }
        let tau_des = tick.output().tau_des_nm[lateral];
        assert!(tau_des > 0.05, "lateral τ_des {tau_des}");
        let moved = q[lateral] - q_ref[lateral];
        assert!(
            moved * side < -0.01,
            "side {side}: the joint moved {moved} rad, not away from the push"
        );
        assert!(
            (last.abs() - tau_des).abs() < 0.1 * tau_des,
            "side {side}: settled at |τ| {} for τ_des {tau_des}",
            last.abs()
        );
        // Every other joint stays on its reference.
        for j in (0..n).filter(|&j| j != lateral) {
            assert!((q[j] - q_ref[j]).abs() < 1e-9, "joint {j} moved");
        }
    }
}
