//! Forward kinematics and Jacobians against finite differences, on our own
//! hands and on vendor files with chained mimic joints.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Matrix3xX, Vector3};
use proptest::prelude::*;
use retarget::{HandModel, LinkPoses, bundled};

fn models() -> Vec<HandModel> {
    let mut out: Vec<HandModel> = bundled::HANDS
        .iter()
        .map(|h| h.model().expect("bundled"))
        .collect();
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/hands");
    for rel in [
        "inspire_unitree/FTP_right_hand.urdf",
        "wuji_hand/right.urdf",
        "leap_hand/leap_hand_left.urdf",
    ] {
        out.push(HandModel::from_urdf_file(&shared.join(rel)).expect("vendor"));
    }
    out
}

fn point_at(model: &HandModel, q: &[f64], link: usize, p: &Vector3<f64>) -> Vector3<f64> {
    let mut poses = LinkPoses::new(model);
    model.forward(q, &mut poses).expect("fk");
    poses.point_in_root(link, p)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn jacobian_matches_finite_differences(
        which in 0usize..7,
        fractions in proptest::collection::vec(0.02f64..0.98, 20),
        link_pick in 0usize..1000,
        px in -0.03f64..0.03, py in -0.03f64..0.03, pz in -0.03f64..0.05,
    ) {
        let all = models();
        let model = &all[which % all.len()];
        let q: Vec<f64> = model
            .dofs
            .iter()
            .zip(fractions.iter().cycle())
            .map(|(d, f)| d.lower + f * (d.upper - d.lower))
            .collect();
        let link = link_pick % model.links.len();
        let p = Vector3::new(px, py, pz);
        let mut poses = LinkPoses::new(model);
        model.forward(&q, &mut poses).expect("fk");
        let mut jac = Matrix3xX::zeros(model.dof_count());
        model.point_jacobian(&poses, link, &p, &mut jac).expect("jac");
        let h = 1e-6;
        for k in 0..model.dof_count() {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[k] += h;
            qm[k] -= h;
            let fd = (point_at(model, &qp, link, &p) - point_at(model, &qm, link, &p)) / (2.0 * h);
            let col = jac.column(k);
            prop_assert!((fd - col).norm() < 1e-6, "{} link {} dof {}: fd {} jac {}", model.name, model.links[link].name, k, fd, col);
        }
    }

    /// Forward kinematics that reuses the links whose joints did not change
    /// gives exactly the poses a fresh pass gives, whatever moves between
    /// calls (one dof, several, none, a NaN and back).
    #[test]
    fn incremental_forward_equals_a_fresh_pass(
        which in 0usize..7,
        steps in proptest::collection::vec((0usize..64, 0.0f64..1.0, 0u8..4), 1..40),
    ) {
        let all = models();
        let model = &all[which % all.len()];
        let n = model.dof_count();
        let mut q = model.mid_configuration();
        let mut cached = LinkPoses::new(model);
        for (dof, fraction, how) in steps {
            let d = &model.dofs[dof % n];
            match how {
                0 => {}
                1 => q[dof % n] = d.lower + fraction * (d.upper - d.lower),
                2 => q.iter_mut().zip(&model.dofs).for_each(|(v, d)| *v = d.lower + fraction * (d.upper - d.lower)),
                _ => q[dof % n] = f64::NAN,
            }
            model.forward(&q, &mut cached).expect("fk");
            let mut fresh = LinkPoses::new(model);
            model.forward(&q, &mut fresh).expect("fk");
            for (i, (a, b)) in cached.root_from_link.iter().zip(&fresh.root_from_link).enumerate() {
                let same = a.rotation.iter().zip(b.rotation.iter()).chain(a.translation.iter().zip(b.translation.iter()))
                    .all(|(x, y)| x == y || (x.is_nan() && y.is_nan()));
                prop_assert!(same, "{} link {}: cached {:?} fresh {:?}", model.name, model.links[i].name, a, b);
            }
            if how == 3 {
                q[dof % n] = d.lower;
            }
        }
    }

    #[test]
    fn mimic_joints_follow_their_dof(which in 0usize..7, fractions in proptest::collection::vec(0.0f64..1.0, 20)) {
        let all = models();
        let model = &all[which % all.len()];
        let q: Vec<f64> = model.dofs.iter().zip(fractions.iter().cycle()).map(|(d, f)| d.lower + f * (d.upper - d.lower)).collect();
        let mut full = vec![0.0; model.joints.len()];
        model.full_joint_positions(&q, &mut full).expect("full");
        for (j, v) in model.joints.iter().zip(&full) {
            match j.coupling {
                Some(c) => prop_assert!((v - (c.multiplier * q[c.dof] + c.offset)).abs() < 1e-12),
                None => prop_assert_eq!(*v, 0.0),
            }
            // Effective dof bounds keep every moving joint inside its own limits.
            if let (Some(l), true) = (j.limits, j.kind == retarget::JointKind::Revolute) {
                prop_assert!(*v >= l.lower - 1e-9 && *v <= l.upper + 1e-9, "{} {} = {} not in [{}, {}]", model.name, j.name, v, l.lower, l.upper);
            }
        }
    }
}

#[test]
fn wrong_sizes_are_errors() {
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    let mut poses = LinkPoses::new(&model);
    assert!(model.forward(&[0.0; 3], &mut poses).is_err());
    let mut jac = Matrix3xX::zeros(3);
    model
        .forward(&model.rest_configuration(), &mut poses)
        .expect("fk");
    assert!(
        model
            .point_jacobian(&poses, 1, &Vector3::zeros(), &mut jac)
            .is_err()
    );
}

#[test]
fn clamp_keeps_commands_inside_limits_even_for_nan() {
    let model = bundled::find("inspire")
        .expect("inspire")
        .model()
        .expect("model");
    let mut q = vec![f64::NAN, 10.0, -10.0, f64::INFINITY, f64::NEG_INFINITY, 0.3];
    model.clamp_to_limits(&mut q);
    for (v, d) in q.iter().zip(&model.dofs) {
        assert!(v.is_finite() && *v >= d.lower && *v <= d.upper);
    }
}
