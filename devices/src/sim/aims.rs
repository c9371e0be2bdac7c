//! Grasp aims: how the scripted operator aims the robot hand at an object
//! ([`GraspAim`]), the candidates a planner tries (`dexstudio plan-grasps`
//! runs them through the session), and the shipped table of planned aims
//! (`assets/sim/grasp_aims.toml`) with its TOML reading and writing.

use nalgebra::Vector3;
use retarget::FingerName;
use retarget::human::Gesture;

use super::objects::ObjectKind;
use crate::error::{DeviceError, Result};

/// How the operator aims the robot hand at an object: which human gesture it
/// closes with, the roll of the hand about its finger axis (0 = palm down,
/// fingers forward), and where the object's centre sits relative to the
/// robot's pinch point (hand-root frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspAim {
    pub gesture: Gesture,
    pub roll_rad: f64,
    pub offset_in_root_m: Vector3<f64>,
    /// How far the operator closes (1 = the gesture's pose; fragile
    /// objects get a lighter touch). Multiplies [`OperatorConfig::squeeze`].
    pub squeeze: f64,
    /// The fingertip force target f_d the operator sets for this object, N
    /// (`None`: the hand family's default).
    pub force_target_n: Option<f64>,
    /// The share of the planner's trial episodes this aim succeeded in
    /// (0 for an unplanned default).
    pub planned_success: f64,
}

/// The candidate aims a grasp planner tries, most promising first (the
/// planner runs them through the session: `dexstudio plan-grasps`).
pub fn candidate_aims(object: ObjectKind) -> Vec<GraspAim> {
    let squeezes: &[f64] = if object.spec().crush_force_n.is_some() {
        &[0.6, 0.8, 0.45]
    } else {
        &[1.0, 1.3]
    };
    let mut out = Vec::new();
    for &squeeze in squeezes {
        for gesture in [
            Gesture::Tripod,
            Gesture::Pinch(FingerName::Index),
            Gesture::PowerGrasp,
        ] {
            for roll_deg in [-15.0_f64, 0.0, -30.0, 15.0] {
                for dx in [-0.02, -0.03, -0.01, 0.0] {
                    for dz in [0.015, 0.03, 0.0] {
                        for dy in [0.0, 0.015] {
                            out.push(GraspAim {
                                gesture,
                                roll_rad: roll_deg.to_radians(),
                                offset_in_root_m: Vector3::new(dx, dy, dz),
                                squeeze,
                                force_target_n: None,
                                planned_success: 0.0,
                            });
                        }
                    }
                }
            }
        }
    }
    out
}

/// The search space: gestures × rolls × the part's centre around the
/// pinch point (along the palm normal from 4 cm behind to 2 cm past it) ×
/// squeezes × force targets, in a seeded order.
pub fn search_space(seed: u64) -> Vec<GraspAim> {
    let mut out = Vec::new();
    for gesture in [
        Gesture::Tripod,
        Gesture::Pinch(FingerName::Index),
        Gesture::PowerGrasp,
    ] {
        for roll_deg in [-30.0_f64, -15.0, 0.0, 15.0, 30.0] {
            for x in [-0.04, -0.03, -0.02, -0.01, 0.0, 0.01, 0.02] {
                for y in [0.0, 0.015, 0.03] {
                    for z in [0.015, 0.03, 0.045] {
                        for squeeze in [0.8, 1.0, 1.3] {
                            for force in [2.0, 3.5, 6.0] {
                                out.push(GraspAim {
                                    gesture,
                                    roll_rad: roll_deg.to_radians(),
                                    offset_in_root_m: Vector3::new(x, y, z),
                                    squeeze,
                                    force_target_n: Some(force),
                                    planned_success: 0.0,
                                });
                            }
                        }
                    }
                }
            }
        }
    }
    // Fisher-Yates on the project's seeded generator.
    let mut rng = retarget::rng::Rng::new(seed);
    for i in (1..out.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        out.swap(i, j);
    }
    out
}

/// The aims shipped in `assets/sim/grasp_aims.toml` (planned through the
/// session with `dexstudio plan-grasps`), so that an operator for a bundled
/// hand starts at once.
const SHIPPED_AIMS: &str = include_str!("../../../assets/sim/grasp_aims.toml");

#[derive(serde::Deserialize, serde::Serialize)]
struct AimFile {
    aim: Vec<AimRecord>,
}

#[derive(serde::Deserialize, serde::Serialize)]
struct AimRecord {
    hand: String,
    object: String,
    gesture: String,
    roll_deg: f64,
    offset_m: [f64; 3],
    squeeze: f64,
    /// f_d, N (absent: the hand family's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    force_n: Option<f64>,
    /// Share of the planner's trial episodes that succeeded.
    #[serde(default)]
    planned_success: f64,
}

/// A gesture's name in the aims and task files.
pub fn gesture_name(g: Gesture) -> &'static str {
    match g {
        Gesture::Tripod => "tripod",
        Gesture::PowerGrasp => "power",
        Gesture::Pinch(FingerName::Index) => "pinch_index",
        Gesture::Pinch(FingerName::Middle) => "pinch_middle",
        Gesture::Pinch(FingerName::Ring) => "pinch_ring",
        Gesture::Pinch(_) => "pinch_pinky",
        Gesture::Open => "open",
        Gesture::Close => "close",
        Gesture::Point => "point",
        Gesture::Idle => "idle",
    }
}

/// The gesture a name in the aims and task files stands for (the grasping
/// gestures only).
pub fn gesture_from_name(name: &str) -> Option<Gesture> {
    Some(match name {
        "tripod" => Gesture::Tripod,
        "power" => Gesture::PowerGrasp,
        "pinch_index" => Gesture::Pinch(FingerName::Index),
        "pinch_middle" => Gesture::Pinch(FingerName::Middle),
        "pinch_ring" => Gesture::Pinch(FingerName::Ring),
        "pinch_pinky" => Gesture::Pinch(FingerName::Pinky),
        _ => return None,
    })
}

/// The shipped aim of a bundled hand for an object, if one was planned.
pub fn shipped_aim(hand_name: &str, object: ObjectKind) -> Option<GraspAim> {
    aim_in(SHIPPED_AIMS, hand_name, object)
}

/// The aim of `hand_name` for `object` in an aims TOML, if it has one.
pub fn aim_in(aims_toml: &str, hand_name: &str, object: ObjectKind) -> Option<GraspAim> {
    let file: AimFile = toml::from_str(aims_toml).ok()?;
    let r = file
        .aim
        .into_iter()
        .find(|r| r.hand == hand_name && r.object == object.name())?;
    Some(GraspAim {
        gesture: gesture_from_name(&r.gesture)?,
        roll_rad: r.roll_deg.to_radians(),
        offset_in_root_m: Vector3::from(r.offset_m),
        squeeze: r.squeeze,
        force_target_n: r.force_n,
        planned_success: r.planned_success,
    })
}

fn aim_record(hand: &str, object: ObjectKind, a: &GraspAim) -> AimRecord {
    AimRecord {
        hand: hand.to_owned(),
        object: object.name().to_string(),
        gesture: gesture_name(a.gesture).to_string(),
        roll_deg: (a.roll_rad.to_degrees() * 1e6).round() / 1e6,
        offset_m: [
            a.offset_in_root_m.x,
            a.offset_in_root_m.y,
            a.offset_in_root_m.z,
        ],
        squeeze: a.squeeze,
        force_n: a.force_target_n,
        planned_success: (a.planned_success * 1e3).round() / 1e3,
    }
}

const AIMS_HEADER: &str = "# Grasp aims of the scripted operator, per bundled hand and object.\n\
     # Planned through the session (shipped G_h, compliant controller) on randomised\n\
     # training scenes by `dexstudio plan-grasps --hand H --out assets/sim/grasp_aims.toml`.\n";

/// The TOML record of planned aims (what `dexstudio plan-grasps` prints).
pub fn aims_to_toml(aims: &[(String, ObjectKind, GraspAim)]) -> String {
    let file = AimFile {
        aim: aims.iter().map(|(h, o, a)| aim_record(h, *o, a)).collect(),
    };
    format!(
        "{AIMS_HEADER}{}",
        toml::to_string(&file).unwrap_or_default()
    )
}

/// `old` (an aims TOML, or empty) with `aims` replacing the entries of the
/// same hand and object (unless `keep_better` and the old entry's planned
/// success is higher) and the rest kept in order.
pub fn merge_aims_toml(
    old: &str,
    aims: &[(String, ObjectKind, GraspAim)],
    keep_better: bool,
) -> Result<String> {
    let mut file: AimFile = if old.trim().is_empty() {
        AimFile { aim: Vec::new() }
    } else {
        toml::from_str(old).map_err(|e| DeviceError::Config {
            what: "grasp aims".into(),
            reason: e.to_string(),
        })?
    };
    for (h, o, a) in aims {
        let record = aim_record(h, *o, a);
        match file
            .aim
            .iter_mut()
            .find(|r| r.hand == record.hand && r.object == record.object)
        {
            Some(r) if keep_better && r.planned_success > record.planned_success => {}
            Some(r) => *r = record,
            None => file.aim.push(record),
        }
    }
    Ok(format!(
        "{AIMS_HEADER}{}",
        toml::to_string(&file).unwrap_or_default()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_search_space_is_a_seeded_order_of_valid_aims() {
        let a = search_space(7);
        assert_eq!(a.len(), 3 * 5 * 7 * 3 * 3 * 3 * 3);
        assert_eq!(a, search_space(7));
        assert_ne!(a[..10], search_space(8)[..10]);
        assert!(
            a.iter()
                .all(|g| g.offset_in_root_m.iter().all(|v| v.abs() <= 0.1))
        );
    }
}
