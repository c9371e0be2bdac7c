//! Every vendor URDF in ../shared/hands loads, and its fingers, independent
//! dofs and chain lengths are what the hand really has.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use retarget::{FingerName, Hand, HandModel};

fn shared_hands() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/hands")
}

fn load(rel: &str) -> Hand {
    let path = shared_hands().join(rel);
    let model = HandModel::from_urdf_file(&path).unwrap_or_else(|e| panic!("{e}"));
    Hand::new(model, None, &path).unwrap_or_else(|e| panic!("{e}"))
}

/// (finger, moving joints in its chain)
fn chains(hand: &Hand) -> Vec<(FingerName, usize)> {
    hand.fingers
        .iter()
        .map(|f| (f.name, f.joints.len()))
        .collect()
}

use FingerName::*;

#[test]
fn wuji_20_dof() {
    for side in ["right.urdf", "left.urdf"] {
        let hand = load(&format!("wuji_hand/{side}"));
        assert_eq!(hand.model.dof_count(), 20, "{side}");
        assert_eq!(
            chains(&hand),
            vec![(Thumb, 4), (Index, 4), (Middle, 4), (Ring, 4), (Pinky, 4)],
            "{side}"
        );
        let thumb = hand.finger(Thumb).expect("thumb");
        assert!(
            hand.model.links[thumb.tip_link].name.contains("finger1"),
            "{side}"
        );
        let index = hand.finger(Index).expect("index");
        assert!(
            hand.model.links[index.tip_link].name.contains("finger2"),
            "{side}"
        );
        let pinky = hand.finger(Pinky).expect("pinky");
        assert!(
            hand.model.links[pinky.tip_link].name.contains("finger5"),
            "{side}"
        );
        assert!(hand.fingers.iter().all(|f| !f.tip_estimated));
    }
    // The vendor says the right hand's root is in the keypoint convention.
    let hand = load("wuji_hand/right.urdf");
    assert!((hand.wrist_from_root.rotation - nalgebra::Matrix3::identity()).norm() < 1e-9);
    // Human-sized: the scale is close to one.
    assert!(
        (0.8..1.25).contains(&hand.human_to_robot_scale),
        "{}",
        hand.human_to_robot_scale
    );
}

#[test]
fn inspire_ftp_chained_mimic() {
    for side in ["FTP_right_hand.urdf", "FTP_left_hand.urdf"] {
        let hand = load(&format!("inspire_unitree/{side}"));
        assert_eq!(hand.model.dof_count(), 6, "{side}");
        let moving = hand
            .model
            .joints
            .iter()
            .filter(|j| j.kind.is_moving())
            .count();
        assert_eq!(moving, 12, "{side}");
        assert_eq!(
            chains(&hand),
            vec![(Thumb, 4), (Index, 2), (Middle, 2), (Ring, 2), (Pinky, 2)],
            "{side}"
        );
    }
    let hand = load("inspire_unitree/FTP_right_hand.urdf");
    let m = &hand.model;
    // thumb_4 mimics thumb_3, which mimics thumb_2: folded into one coupling.
    let j4 = m.joint("right_thumb_4_joint").expect("joint");
    let j2 = m.joint("right_thumb_2_joint").expect("joint");
    let c = m.joints[j4].coupling.expect("coupling");
    assert_eq!(m.dofs[c.dof].joint, j2);
    assert!((c.multiplier - 0.8024 * 0.9487).abs() < 1e-12);
    // thumb_3's own limit [0, 0.5] caps thumb_2 at 0.5 / 0.8024.
    assert!((m.dofs[c.dof].upper - (0.5_f64 / 0.8024).min(0.5864)).abs() < 1e-12);
    // The thumb's tip is the distal force-sensor frame farthest out.
    let thumb = hand.finger(Thumb).expect("thumb");
    assert!(
        m.links[thumb.tip_link]
            .name
            .starts_with("right_thumb_force_sensor")
    );
}

#[test]
fn inspire_dfq_as_shipped_for_g1() {
    for side in ["DFQ_right_hand.urdf", "DFQ_left_hand.urdf"] {
        let hand = load(&format!("inspire_unitree/{side}"));
        assert_eq!(hand.model.dof_count(), 6, "{side}");
        assert_eq!(
            chains(&hand),
            vec![(Thumb, 4), (Index, 2), (Middle, 2), (Ring, 2), (Pinky, 2)],
            "{side}"
        );
        // No tip links in these files: tips are extrapolated and say so.
        assert!(hand.fingers.iter().all(|f| f.tip_estimated), "{side}");
    }
}

#[test]
fn allegro_16_dof() {
    for side in ["allegro_hand_right.urdf", "allegro_hand_left.urdf"] {
        let hand = load(&format!("allegro_hand/{side}"));
        assert_eq!(hand.model.dof_count(), 16, "{side}");
        assert_eq!(
            chains(&hand),
            vec![(Thumb, 4), (Index, 4), (Middle, 4), (Ring, 4)],
            "{side}"
        );
        let thumb = hand.finger(Thumb).expect("thumb");
        assert_eq!(
            hand.model.links[thumb.tip_link].name, "link_15.0_tip",
            "{side}"
        );
    }
}

#[test]
fn leap_16_dof() {
    for side in ["leap_hand_right.urdf", "leap_hand_left.urdf"] {
        let hand = load(&format!("leap_hand/{side}"));
        assert_eq!(hand.model.dof_count(), 16, "{side}");
        assert_eq!(
            chains(&hand),
            vec![(Thumb, 4), (Index, 4), (Middle, 4), (Ring, 4)],
            "{side}"
        );
        let index = hand.finger(Index).expect("index");
        assert!(
            hand.model.links[index.tip_link].name.contains("index"),
            "{side}"
        );
    }
}

#[test]
fn glb_variants_load_too() {
    for rel in [
        "allegro_hand/allegro_hand_right_glb.urdf",
        "leap_hand/leap_hand_right_glb.urdf",
    ] {
        let hand = load(rel);
        assert_eq!(hand.model.dof_count(), 16, "{rel}");
        assert_eq!(hand.fingers.len(), 4, "{rel}");
    }
}
