//! The project's own hands (assets/hands) have the structure the issue asks
//! for and everything the simulated world needs on every link.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use retarget::bundled::{self, HANDS};
use retarget::{FingerName, JointKind};

fn chains(name: &str) -> (usize, usize, Vec<(FingerName, usize)>) {
    let hand = bundled::find(name)
        .expect("bundled")
        .load()
        .unwrap_or_else(|e| panic!("{e}"));
    let moving = hand
        .model
        .joints
        .iter()
        .filter(|j| j.kind.is_moving())
        .count();
    (
        hand.model.dof_count(),
        moving,
        hand.fingers
            .iter()
            .map(|f| (f.name, f.joints.len()))
            .collect(),
    )
}

use FingerName::*;

#[test]
fn structure_of_each_hand() {
    assert_eq!(
        chains("wuji"),
        (
            20,
            20,
            vec![(Thumb, 4), (Index, 4), (Middle, 4), (Ring, 4), (Pinky, 4)]
        )
    );
    assert_eq!(
        chains("wuji12"),
        (12, 12, vec![(Thumb, 4), (Index, 4), (Middle, 4)])
    );
    assert_eq!(
        chains("wuji15"),
        (
            15,
            15,
            vec![(Thumb, 3), (Index, 3), (Middle, 3), (Ring, 3), (Pinky, 3)]
        )
    );
    assert_eq!(
        chains("inspire"),
        (
            6,
            12,
            vec![(Thumb, 4), (Index, 2), (Middle, 2), (Ring, 2), (Pinky, 2)]
        )
    );
}

#[test]
fn every_link_has_collision_mass_and_inertia() {
    for h in HANDS {
        let model = h.model().unwrap_or_else(|e| panic!("{e}"));
        for link in &model.links {
            assert!(
                !link.collisions.is_empty(),
                "{}: {} has no collision",
                h.name,
                link.name
            );
            let inertial = link
                .inertial
                .as_ref()
                .unwrap_or_else(|| panic!("{}: {}", h.name, link.name));
            assert!(inertial.mass_kg > 0.0);
            let eig = inertial.inertia.symmetric_eigenvalues();
            assert!(
                eig.iter().all(|&e| e > 0.0),
                "{}: {} inertia not positive",
                h.name,
                link.name
            );
            for c in &link.collisions {
                assert!(
                    matches!(
                        c.shape,
                        retarget::model::Shape::Capsule { .. } | retarget::model::Shape::Box { .. }
                    ),
                    "{}: {}",
                    h.name,
                    link.name
                );
            }
        }
        for j in model
            .joints
            .iter()
            .filter(|j| j.kind == JointKind::Revolute)
        {
            let l = j.limits.expect("limits");
            assert!(l.effort > 0.0 && l.velocity > 0.0, "{}: {}", h.name, j.name);
        }
    }
}

#[test]
fn auto_detection_agrees_with_the_shipped_mappings() {
    // The mapping files only refine PIP/DIP links; the guess finds the same
    // fingers and tips on our own hands.
    for h in HANDS {
        let mapped = h.load().expect("load");
        let guessed = retarget::Hand::new(
            h.model().expect("model"),
            None,
            std::path::Path::new(h.mapping_path),
        )
        .expect("guess");
        let a: Vec<_> = mapped
            .fingers
            .iter()
            .map(|f| (f.name, f.tip_link, f.joints.clone()))
            .collect();
        let b: Vec<_> = guessed
            .fingers
            .iter()
            .map(|f| (f.name, f.tip_link, f.joints.clone()))
            .collect();
        assert_eq!(a, b, "{}", h.name);
        assert!((mapped.human_to_robot_scale - guessed.human_to_robot_scale).abs() < 0.2);
        assert!(
            (0.85..1.2).contains(&guessed.human_to_robot_scale),
            "{} {}",
            h.name,
            guessed.human_to_robot_scale
        );
        // Our hands are built in the keypoint convention.
        assert!(
            (guessed.wrist_from_root.rotation - nalgebra::Matrix3::identity()).norm() < 1e-9,
            "{}",
            h.name
        );
    }
}

#[test]
fn fingers_close_toward_the_palm_side() {
    // Positive flexion moves each non-thumb tip toward +x (out of the palm).
    let hand = bundled::find("wuji").expect("wuji").load().expect("load");
    let m = &hand.model;
    let mut poses = retarget::LinkPoses::new(m);
    let rest = m.rest_configuration();
    m.forward(&rest, &mut poses).expect("fk");
    let open: Vec<_> = hand
        .fingers
        .iter()
        .map(|f| poses.root_from_link[f.tip_link].translation)
        .collect();
    let mut q = rest.clone();
    for f in &hand.fingers {
        for &d in &f.dofs {
            if m.dofs[d].name.ends_with("joint3") {
                q[d] = 1.0;
            }
        }
    }
    m.forward(&q, &mut poses).expect("fk");
    for (f, o) in hand.fingers.iter().zip(open) {
        let c = poses.root_from_link[f.tip_link].translation;
        if f.name != Thumb {
            assert!(c.x > o.x + 0.01, "{:?} {o} {c}", f.name);
        }
    }
}
