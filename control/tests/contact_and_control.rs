//! Paper oracles and invariants for the contact channel and the compliant
//! controller on the bundled hands.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use control::compliant::CompliantController;
use control::contact::{FingerJacobian, descriptors, fingertip_force};
use control::params::{CompliantParams, ControlParams};
use nalgebra::{Matrix3xX, Vector3};
use proptest::prelude::*;
use retarget::{FingerName, LinkPoses, bundled};

/// A point force on the proximal, middle and distal phalanx of the wuji
/// index finger, through τ = Jᵀ F: c rises and ρ rises from 1 (the
/// distal-load rule of paper Sec. 3).
#[test]
fn distal_load_rule() {
    let hand = bundled::find("wuji").unwrap().load().unwrap();
    let m = &hand.model;
    let mut q = m.rest_configuration();
    let f = hand.finger(FingerName::Index).unwrap();
    // A light curl so every joint has leverage.
    for (k, &d) in f.dofs.iter().enumerate() {
        if k != 1 {
            q[d] = 0.3;
        }
    }
    let mut poses = LinkPoses::new(m);
    m.forward(&q, &mut poses).unwrap();
    let mut jac = Matrix3xX::zeros(m.dof_count());
    // Phalanx links: proximal (after MCP), middle (after PIP), distal (after DIP).
    let link_of = |d: usize| m.joints[m.dofs[d].joint].child_link;
    let phalanges = [link_of(f.dofs[1]), link_of(f.dofs[2]), link_of(f.dofs[3])];
    let mut last = (0.0, 0.0);
    for (k, &link) in phalanges.iter().enumerate() {
        // The middle of the phalanx, pushed back against closing (−x of the link).
        let point = Vector3::new(0.0, 0.0, 0.012);
        m.point_jacobian(&poses, link, &point, &mut jac).unwrap();
        let force_root = poses.root_from_link[link].rotation * Vector3::new(-1.0, 0.0, 0.0);
        let tau: Vec<f64> = f
            .dofs
            .iter()
            .map(|&d| jac.column(d).dot(&force_root))
            .collect();
        let g = descriptors(&tau, Some(1));
        eprintln!(
            "phalanx {k}: tau {tau:?} c {:.3} rho {:.3} l {:.3}",
            g.c, g.rho, g.lateral
        );
        if k == 0 {
            // Proximal contact loads only the base joint(s).
            assert!(tau[2].abs() < 1e-12 && tau[3].abs() < 1e-12);
            assert!((g.rho - 1.0).abs() < 0.05, "rho {}", g.rho);
        } else {
            assert!(g.c > last.0 + 0.1, "c must rise: {} after {}", g.c, last.0);
            assert!(
                g.rho > last.1 + 0.05,
                "rho must rise: {} after {}",
                g.rho,
                last.1
            );
        }
        assert!(g.rho >= 1.0 - 1e-3 && g.rho <= 4.0 + 1e-9);
        last = (g.c, g.rho);
    }
}

#[test]
fn tip_force_round_trip_on_every_bundled_finger() {
    for b in bundled::HANDS {
        let hand = b.load().unwrap();
        let m = &hand.model;
        let q = m.mid_configuration();
        let mut poses = LinkPoses::new(m);
        m.forward(&q, &mut poses).unwrap();
        let mut jac = Matrix3xX::zeros(m.dof_count());
        for f in &hand.fingers {
            let tip = poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
            m.point_jacobian_root(&poses, f.tip_link, &tip, &mut jac);
            let mut jf = FingerJacobian::zeros();
            for (i, &d) in f.dofs.iter().enumerate() {
                jf.set_column(i, &jac.column(d).into_owned());
            }
            let force = Vector3::new(0.5, -1.0, 2.0);
            let tau: Vec<f64> = (0..f.dofs.len())
                .map(|i| jf.column(i).dot(&force))
                .collect();
            let got = fingertip_force(&jf, f.dofs.len(), &tau);
            assert!(got.force_n.iter().all(|v| v.is_finite()));
            if f.dofs.len() >= 3 && !got.rank_deficient {
                assert!(
                    (got.force_n - force).norm() < 1e-6,
                    "{} {:?}: {}",
                    b.name,
                    f.name,
                    got.force_n
                );
            } else if f.dofs.len() >= 3 {
                // A direction the joints barely sense was left out: the
                // estimate is the true force projected onto the others.
                assert!(got.force_n.norm() <= force.norm() + 1e-9);
                assert!(
                    (force - got.force_n).dot(&got.force_n).abs() < 1e-6,
                    "{} {:?}",
                    b.name,
                    f.name
                );
            } else {
                // Fewer than three joints: the minimum-norm solution, flagged,
                // and it still explains the torques.
                assert!(got.rank_deficient, "{} {:?}", b.name, f.name);
                let back: Vec<f64> = (0..f.dofs.len())
                    .map(|i| jf.column(i).dot(&got.force_n))
                    .collect();
                for (a, t) in back.iter().zip(&tau) {
                    assert!(
                        (a - t).abs() < 1e-3 * (1.0 + t.abs()),
                        "{} {:?}",
                        b.name,
                        f.name
                    );
                }
            }
        }
    }
}

fn params() -> CompliantParams {
    ControlParams::for_family(retarget::HandFamily::Wuji)
        .unwrap()
        .compliant
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Never closes past q_ref, never opens more than o_max (plus the
    /// reference band a loaded joint's held reference may lag by),
    /// integrator in [0, o_max/k_i] — for any torques, targets, gains and
    /// bands in range.
    #[test]
    fn one_sided_and_bounded(
        steps in proptest::collection::vec((proptest::collection::vec(-2.0f64..2.0, 4), proptest::collection::vec(0.0f64..0.5, 4), proptest::collection::vec(-1.0f64..2.0, 4)), 1..60),
        kp in 0.0f64..5.0, ki in 0.1f64..20.0, kd in 0.0f64..1.0, o_max in 0.01f64..0.6, dt in 0.001f64..0.1, band in 0.0f64..0.05,
    ) {
        let p = CompliantParams { force_target_n: 1.0, kp_rad_per_nm: kp, ki_rad_per_nm_s: ki, kd_rad_s_per_nm: kd, o_max_rad: o_max, reference_band_rad: band };
        let mut c = CompliantController::new(4, p);
        let mut q_cmd = [0.0; 4];
        let mut r = [0.0; 4];
        for (tau, tau_des, q_ref) in &steps {
            c.step(q_ref, tau, tau_des, dt, &mut q_cmd, &mut r);
            for j in 0..4 {
                prop_assert!(q_cmd[j] <= q_ref[j] + 1e-15);
                prop_assert!(q_ref[j] - q_cmd[j] <= o_max + band + 1e-12);
                prop_assert!(c.integrator()[j] >= 0.0 && c.integrator()[j] <= o_max / ki + 1e-12);
            }
        }
    }

    /// A grasp loaded below its target — steady or varying — is untouched.
    #[test]
    fn lightly_loaded_grasp_is_untouched(loads in proptest::collection::vec(proptest::collection::vec(0.0f64..0.099, 3), 1..80)) {
        let mut c = CompliantController::new(3, params());
        let q_ref = [0.4, 0.8, 1.0];
        let mut q_cmd = [0.0; 3];
        let mut r = [0.0; 3];
        for tau in &loads {
            c.step(&q_ref, tau, &[0.1; 3], 0.05, &mut q_cmd, &mut r);
            prop_assert_eq!(q_cmd, q_ref);
        }
    }
}

/// On a spring contact (τ = k (q − q_c) beyond q_c) with a perfect position
/// servo, the controller settles where |τ| = τ_des.
#[test]
fn settles_on_a_spring_contact() {
    // Contacts within reach (the needed retreat is below o_max) and
    // stiffnesses from a soft object to the simulated world's finger pad
    // (≈ 30 N·m/rad in joint space), which the default gains are stable on
    // (k_p k < 1 and k_i k Δt < 1 — see compliant.rs).
    for (k_spring, tau_des, q_contact) in [
        (0.5f64, 0.1f64, 0.75f64),
        (1.0, 0.15, 0.8),
        (1.2, 0.12, 0.85),
        (30.0, 0.2, 0.9),
    ] {
        let mut c = CompliantController::new(1, params());
        let q_ref = [1.0];
        let mut q_cmd = q_ref;
        let mut r = [0.0];
        let mut tau = 0.0;
        for _ in 0..4000 {
            tau = k_spring * (q_cmd[0] - q_contact).max(0.0);
            c.step(&q_ref, &[tau], &[tau_des], 0.01, &mut q_cmd, &mut r);
        }
        assert!(
            (tau - tau_des).abs() < 1e-3,
            "k {k_spring}: settled at {tau}, target {tau_des}"
        );
    }
}
