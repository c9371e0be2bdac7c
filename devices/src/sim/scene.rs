//! Scenes: where one episode puts the task object and starts the hand,
//! drawn from a seed so that a dataset does not show one trajectory over
//! and over, and checked against the table and the arm's reach before the
//! episode starts.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use retarget::rng::Rng;

use super::objects::{ObjectKind, Primitive};
use super::operator::OperatorConfig;
use super::world::{ARM_BASE_IN_WORLD_M, ARM_REACH_M, TABLE_HALF_M};

/// Half size of the box the object's centre is drawn in, around the
/// nominal spot (world x, y), m.
pub const OBJECT_BOX_HALF_M: [f64; 2] = [0.06, 0.06];
/// Half range of the yaw of an object that is not round about the vertical
/// (the hand's grasp rotates with it), rad: ±30°.
pub const ELONGATED_YAW_HALF_RAD: f64 = PI / 6.0;
/// Half range of the hand's start position jitter, per axis, m.
pub const START_JITTER_HALF_M: f64 = 0.03;
/// Half range of the hand's start yaw jitter (about world z), rad: ±8°.
pub const START_YAW_JITTER_HALF_RAD: f64 = 8.0 * PI / 180.0;
/// The nominal object spot on the table (world x, y), m.
pub const NOMINAL_OBJECT_XY_M: [f64; 2] = [0.0, 0.0];

/// Why a scene cannot be run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// The object would hang over the table's edge.
    #[error(
        "scene: the {object} at ({x_m:.3}, {y_m:.3}) m reaches {reach_m:.3} m from the table's \
         centre along {axis}, past the table's edge at ±{edge_m:.3} m"
    )]
    OffTable {
        object: &'static str,
        x_m: f64,
        y_m: f64,
        axis: char,
        reach_m: f64,
        edge_m: f64,
    },
    /// The arm cannot get the hand to the object (or the hand's start).
    #[error(
        "scene: the {what} at ({x_m:.3}, {y_m:.3}, {z_m:.3}) m is {distance_m:.3} m from the \
         arm's base, beyond its {reach_m:.2} m reach"
    )]
    Unreachable {
        what: &'static str,
        x_m: f64,
        y_m: f64,
        z_m: f64,
        distance_m: f64,
        reach_m: f64,
    },
    /// A value that is NaN or infinite.
    #[error("scene: {what} is not finite")]
    NotFinite { what: &'static str },
}

/// One episode's scene: where the object rests and how it is turned, and
/// where the hand starts.
///
/// Distribution of [`SceneSpec::draw`] (every draw independent, uniform):
/// - object centre: x, y in [`NOMINAL_OBJECT_XY_M`] ± [`OBJECT_BOX_HALF_M`]
///   (±6 cm × ±6 cm);
/// - object yaw about world z: a round object (every part a ball or an
///   upright cylinder/capsule on the vertical axis: guava, soft cookie,
///   brioche bun, stacked cups) any yaw in [−π, π) — its shape does not
///   change, so the operator's grasp does not turn; any other object
///   ±[`ELONGATED_YAW_HALF_RAD`] (±30°), and the operator turns its grasp
///   (hand root, approach and place) with it;
/// - hand start: the nominal start root ([`OperatorConfig::default`]) moved
///   by ±[`START_JITTER_HALF_M`] (±3 cm) per axis and turned by
///   ±[`START_YAW_JITTER_HALF_RAD`] (±8°) about world z.
///
/// [`SceneSpec::validate`] refuses a spec whose object is off the table or
/// whose object or hand start lies beyond the arm's reach
/// ([`ARM_REACH_M`] around [`ARM_BASE_IN_WORLD_M`]); every drawn spec passes.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneSpec {
    pub object: ObjectKind,
    /// The seed it was drawn from; `None` for the nominal scene.
    pub seed: Option<u64>,
    /// The object frame's x, y on the table (world), m.
    pub object_xy_m: [f64; 2],
    /// The object's turn about world z from its rest orientation, rad.
    pub object_yaw_rad: f64,
    /// The hand root where the episode starts (world).
    pub start_root_in_world: Isometry3<f64>,
}

impl SceneSpec {
    /// The object at its nominal spot and rest orientation, the hand at the
    /// nominal start: the scene every episode had before scenes were drawn.
    pub fn nominal(object: ObjectKind) -> Self {
        Self {
            object,
            seed: None,
            object_xy_m: NOMINAL_OBJECT_XY_M,
            object_yaw_rad: 0.0,
            start_root_in_world: OperatorConfig::default().start_root_in_world,
        }
    }

    /// A scene drawn from `seed` (see the type's doc for the distribution).
    pub fn draw(object: ObjectKind, seed: u64) -> Self {
        let mut rng = Rng::new(seed ^ 0x5ce9_e000_0000_0017);
        let mut sym = |half: f64| rng.range(-half, half);
        let x = NOMINAL_OBJECT_XY_M[0] + sym(OBJECT_BOX_HALF_M[0]);
        let y = NOMINAL_OBJECT_XY_M[1] + sym(OBJECT_BOX_HALF_M[1]);
        let yaw = sym(yaw_half_range_rad(object));
        let nominal = OperatorConfig::default().start_root_in_world;
        let dp = Vector3::new(
            sym(START_JITTER_HALF_M),
            sym(START_JITTER_HALF_M),
            sym(START_JITTER_HALF_M),
        );
        let dyaw = sym(START_YAW_JITTER_HALF_RAD);
        let start = Isometry3::from_parts(
            Translation3::from(nominal.translation.vector + dp),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw) * nominal.rotation,
        );
        Self {
            object,
            seed: Some(seed),
            object_xy_m: [x, y],
            object_yaw_rad: yaw,
            start_root_in_world: start,
        }
    }

    /// The yaw the operator turns its grasp by: the object's, or 0 for a
    /// round object (any yaw shows it the same).
    pub fn grasp_yaw_rad(&self) -> f64 {
        if is_round(self.object) {
            0.0
        } else {
            self.object_yaw_rad
        }
    }

    /// The hand start's yaw about world z relative to the nominal start, rad.
    pub fn start_yaw_rad(&self) -> f64 {
        let nominal = OperatorConfig::default().start_root_in_world.rotation;
        (self.start_root_in_world.rotation * nominal.inverse())
            .euler_angles()
            .2
    }

    /// Refuses a scene the episode cannot run: the object off the table,
    /// or the object or the hand's start beyond the arm's reach.
    pub fn validate(&self) -> Result<(), SceneError> {
        let [x, y] = self.object_xy_m;
        let p = self.start_root_in_world.translation.vector;
        for (v, what) in [
            (x, "the object's x"),
            (y, "the object's y"),
            (self.object_yaw_rad, "the object's yaw"),
            (p.x, "the hand start's x"),
            (p.y, "the hand start's y"),
            (p.z, "the hand start's z"),
        ] {
            if !v.is_finite() {
                return Err(SceneError::NotFinite { what });
            }
        }
        let r = footprint_radius_m(self.object);
        for (axis, c, edge) in [('x', x, TABLE_HALF_M[0]), ('y', y, TABLE_HALF_M[1])] {
            if c.abs() + r > edge {
                return Err(SceneError::OffTable {
                    object: self.object.name(),
                    x_m: x,
                    y_m: y,
                    axis,
                    reach_m: c.abs() + r,
                    edge_m: edge,
                });
            }
        }
        let base = Vector3::from(ARM_BASE_IN_WORLD_M);
        let centre = Vector3::new(x, y, self.object.spec().rest_height_m);
        for (what, at) in [("object", centre), ("hand start", p)] {
            let d = (at - base).norm();
            if d > ARM_REACH_M {
                return Err(SceneError::Unreachable {
                    what,
                    x_m: at.x,
                    y_m: at.y,
                    z_m: at.z,
                    distance_m: d,
                    reach_m: ARM_REACH_M,
                });
            }
        }
        Ok(())
    }

    /// The operator's script for this scene: where it aims, how it turns its
    /// grasp and where it starts.
    pub fn apply_to(&self, config: &mut OperatorConfig) {
        config.object = self.object;
        config.object_xy_m = self.object_xy_m;
        config.object_yaw_rad = self.grasp_yaw_rad();
        config.start_root_in_world = self.start_root_in_world;
    }

    /// The object's rest pose (its first body's frame) in the world.
    pub fn object_in_world(&self) -> Isometry3<f64> {
        let spec = self.object.spec();
        Isometry3::from_parts(
            Translation3::new(self.object_xy_m[0], self.object_xy_m[1], spec.rest_height_m),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.object_yaw_rad)
                * spec.rest_rotation,
        )
    }
}

/// Whether every part of the object is a ball, or a cylinder / capsule
/// standing on the vertical axis through its centre: a turn about world z
/// leaves its shape as it was.
pub fn is_round(object: ObjectKind) -> bool {
    let spec = object.spec();
    spec.parts.iter().all(|part| {
        let in_world = spec.rest_rotation * part.part_in_object;
        let off = in_world.translation.vector;
        let centred = off.x.hypot(off.y) < 1e-9;
        match part.primitive {
            Primitive::Ball { .. } => centred,
            Primitive::Cylinder { .. } | Primitive::Capsule { .. } => {
                centred && (in_world.rotation * Vector3::z()).z.abs() > 1.0 - 1e-9
            }
            Primitive::Cuboid { .. } => false,
        }
    })
}

/// Half range of the object's drawn yaw, rad: π for a round object,
/// [`ELONGATED_YAW_HALF_RAD`] otherwise.
pub fn yaw_half_range_rad(object: ObjectKind) -> f64 {
    if is_round(object) {
        PI
    } else {
        ELONGATED_YAW_HALF_RAD
    }
}

/// The radius of a vertical cylinder about the object's centre holding all
/// of it (any yaw), m.
pub fn footprint_radius_m(object: ObjectKind) -> f64 {
    let spec = object.spec();
    spec.parts
        .iter()
        .map(|part| {
            let off = part.part_in_object.translation.vector.norm();
            let r = match part.primitive {
                Primitive::Ball { radius_m } => radius_m,
                Primitive::Cuboid { half_m } => Vector3::from(half_m).norm(),
                Primitive::Capsule {
                    half_length_m,
                    radius_m,
                }
                | Primitive::Cylinder {
                    half_length_m,
                    radius_m,
                } => half_length_m.hypot(radius_m) + radius_m,
            };
            off + r
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn round_objects_are_the_ones_that_look_the_same_turned() {
        let round: Vec<_> = ObjectKind::ALL
            .into_iter()
            .filter(|k| is_round(*k))
            .map(ObjectKind::name)
            .collect();
        assert_eq!(
            round,
            ["guava", "soft_cookie", "brioche_bun", "stacked_cups"]
        );
    }

    #[test]
    fn the_nominal_scene_is_the_old_one_and_passes() {
        let s = SceneSpec::nominal(ObjectKind::Guava);
        s.validate().unwrap();
        let mut c = OperatorConfig::default();
        s.apply_to(&mut c);
        assert_eq!(
            c,
            OperatorConfig {
                object: ObjectKind::Guava,
                ..OperatorConfig::default()
            }
        );
    }

    #[test]
    fn scenes_off_the_table_or_out_of_reach_are_refused_with_the_reason() {
        let mut s = SceneSpec::nominal(ObjectKind::Mango);
        s.object_xy_m = [0.0, 0.44];
        let e = s.validate().unwrap_err();
        assert!(matches!(e, SceneError::OffTable { axis: 'y', .. }), "{e}");
        assert!(e.to_string().contains("table's edge"), "{e}");
        // On the table, but the far corner is past the arm.
        s.object_xy_m = [0.5, 0.3];
        let e = s.validate().unwrap_err();
        assert!(
            matches!(e, SceneError::Unreachable { what: "object", .. }),
            "{e}"
        );
        assert!(e.to_string().contains("reach"), "{e}");
        let mut s = SceneSpec::nominal(ObjectKind::Mango);
        s.start_root_in_world.translation.vector.z = 2.0;
        let e = s.validate().unwrap_err();
        assert!(
            matches!(
                e,
                SceneError::Unreachable {
                    what: "hand start",
                    ..
                }
            ),
            "{e}"
        );
        s.start_root_in_world.translation.vector.z = f64::NAN;
        assert!(matches!(s.validate(), Err(SceneError::NotFinite { .. })));
    }

    #[test]
    fn draws_differ_by_seed_and_repeat_by_seed() {
        let a = SceneSpec::draw(ObjectKind::Guava, 1);
        assert_eq!(a, SceneSpec::draw(ObjectKind::Guava, 1));
        assert_ne!(
            a.object_xy_m,
            SceneSpec::draw(ObjectKind::Guava, 2).object_xy_m
        );
    }

    proptest! {
        #[test]
        fn scenes_from_any_seed_are_in_the_box_and_reachable(seed in any::<u64>(), k in 0usize..10) {
            let object = ObjectKind::ALL[k];
            let s = SceneSpec::draw(object, seed);
            prop_assert!(s.validate().is_ok(), "{:?}", s.validate());
            for i in 0..2 {
                prop_assert!((s.object_xy_m[i] - NOMINAL_OBJECT_XY_M[i]).abs() <= OBJECT_BOX_HALF_M[i]);
            }
            prop_assert!(s.object_yaw_rad.abs() <= yaw_half_range_rad(object));
            let d = s.start_root_in_world.translation.vector
                - OperatorConfig::default().start_root_in_world.translation.vector;
            prop_assert!(d.amax() <= START_JITTER_HALF_M);
            prop_assert!(s.start_yaw_rad().abs() <= START_YAW_JITTER_HALF_RAD + 1e-9);
            if !is_round(object) {
                prop_assert_eq!(s.grasp_yaw_rad(), s.object_yaw_rad);
            } else {
                prop_assert_eq!(s.grasp_yaw_rad(), 0.0);
            }
        }
    }

    /// The scene camera sees the whole object (its bounding sphere projected
    /// through the intrinsics, with a margin) at every corner of the box,
    /// for every object and the extremes of its yaw.
    #[test]
    fn the_scene_camera_sees_the_object_anywhere_in_the_box() {
        use crate::sim::camera::{CameraConfig, CameraMount};
        let cam = CameraConfig::scene(None);
        let CameraMount::Fixed(optical_in_world) = cam.mount else {
            panic!("the scene camera is fixed");
        };
        let k = cam.intrinsics();
        let margin_px = 4.0;
        for object in ObjectKind::ALL {
            let r = footprint_radius_m(object);
            let half = yaw_half_range_rad(object);
            for sx in [-1.0, 0.0, 1.0] {
                for sy in [-1.0, 0.0, 1.0] {
                    for yaw in [-half, 0.0, half] {
                        let mut s = SceneSpec::nominal(object);
                        s.object_xy_m = [sx * OBJECT_BOX_HALF_M[0], sy * OBJECT_BOX_HALF_M[1]];
                        s.object_yaw_rad = yaw;
                        let centre = s.object_in_world().translation.vector;
                        // Points on the bounding sphere along the camera's
                        // axes and the world's.
                        let mut pts = vec![centre];
                        for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
                            pts.push(centre + r * d);
                            pts.push(centre - r * d);
                            let dc = optical_in_world.rotation * d;
                            pts.push(centre + r * dc);
                            pts.push(centre - r * dc);
                        }
                        for p in pts {
                            let c = optical_in_world.inverse_transform_point(&p.into());
                            assert!(c.z > 0.05, "{} behind the camera", object.name());
                            let u = k.fx * c.x / c.z + k.cx;
                            let v = k.fy * c.y / c.z + k.cy;
                            assert!(
                                (margin_px..f64::from(k.width) - margin_px).contains(&u)
                                    && (margin_px..f64::from(k.height) - margin_px).contains(&v),
                                "{} at {:?} yaw {yaw:.2}: ({u:.0}, {v:.0}) outside {}×{}",
                                object.name(),
                                s.object_xy_m,
                                k.width,
                                k.height
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_box_corners_are_on_the_table_and_in_reach_for_every_object() {
        for object in ObjectKind::ALL {
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    let mut s = SceneSpec::nominal(object);
                    s.object_xy_m = [sx * OBJECT_BOX_HALF_M[0], sy * OBJECT_BOX_HALF_M[1]];
                    s.validate().unwrap();
                }
            }
        }
    }
}
