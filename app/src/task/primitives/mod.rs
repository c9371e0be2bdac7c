//! The task primitives (paper Sec. 4.4–4.5), each a session [`Source`]:
//! reach-and-lift (`reach`: the scripted operator, or a MARC policy),
//! transport by the steady-grasp regulator (`transport`), place (`place`:
//! lower, open, retreat) and handover by the β-admittance (`handover`).
//!
//! A primitive is built before the episode (everything it allocates, it
//! allocates then), started by the machine at its phase's first poll with
//! what the phase before left ([`Carry`]), and after each poll says how it
//! stands ([`Progress`]): the gates — the calibrated contact (grasp
//! established / lost), the end effector's distance to its target, the
//! handover progress — are evaluated there, without world truth.

pub mod handover;
pub mod place;
pub mod reach;
pub mod transport;

use control::tick::FingerState;
use nalgebra::{Isometry3, Matrix2, Point3, Translation3, Vector2, Vector3};
use retarget::FingerName;

use crate::session::source::{JointTargets, PollContext, Source};

/// A fingertip force above this counts as touching, N (the contact
/// channel's, not world truth).
pub const TOUCH_N: f64 = 0.3;
/// A grasp must hold (or be gone) this long to count as established (lost).
pub const GRASP_DEBOUNCE_S: f64 = 0.25;

/// How a primitive stands after a poll.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    Running,
    /// Done, and why (the transition's cause).
    Done(&'static str),
    /// Failed, and why.
    Failed(&'static str),
}

/// What a phase hands to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Carry {
    /// The carried object's centre in the hand-root frame, as grasped.
    pub object_in_root_m: Vector3<f64>,
    /// Its centre above its bottom, m.
    pub half_height_m: f64,
    /// The hand's joint targets to hold it with.
    pub q_hold: Option<JointTargets>,
}

impl Default for Carry {
    fn default() -> Self {
        Self {
            object_in_root_m: Vector3::zeros(),
            half_height_m: 0.0,
            q_hold: None,
        }
    }
}

/// A primitive: a source the machine starts, polls and asks how it stands.
pub trait Primitive: Source {
    fn name(&self) -> &'static str;
    /// At the phase's first poll (before it), with what the phase before
    /// left; must not allocate.
    fn start(&mut self, cx: &PollContext<'_>, carry: &Carry);
    /// After each poll.
    fn progress(&self) -> Progress;
    /// What it leaves the next phase (read when it is done).
    fn carry(&self, cx: &PollContext<'_>, carry: &mut Carry) {
        let _ = (cx, carry);
    }
    /// The handover progress β (0 for the others).
    fn beta(&self) -> f64 {
        0.0
    }
    /// The end-effector target it drives to now, if any (for the GUI).
    fn target(&self) -> Option<Isometry3<f64>> {
        None
    }
}

/// Whether the contact channel shows a grasp: the thumb and another finger
/// pressing.
pub fn grasping(contact: &[FingerState]) -> bool {
    let pressing = |f: &FingerState| f.tip.force_n.norm() > TOUCH_N;
    let thumb = contact
        .iter()
        .any(|f| f.name == Some(FingerName::Thumb) && pressing(f));
    let other = contact
        .iter()
        .any(|f| f.name.is_some_and(|n| n != FingerName::Thumb) && pressing(f));
    thumb && other
}

/// The most fingertips [`carried_centre_in_root`] fits to.
const MAX_TIPS: usize = 8;
/// A fit whose RMS distance from the surface exceeds this share of the
/// radius is not trusted.
const FIT_RMS_OF_RADIUS: f64 = 0.35;

/// The carried object's centre in the root frame. For an upright cylinder
/// of `radius_m` (a cup; `None`: any other shape, whose cross-section at
/// the fingertips' height is not known) it is fitted across the world's
/// vertical to the pressing fingertips (forward kinematics of the measured
/// pose, while the contact channel shows a grasp): the centre of the
/// circle of its radius through them (Gauss-Newton,
/// started a radius from the tips toward the wrist, so the fit lands on the
/// palm's side of them). Along the vertical it is the plan's: the
/// fingertips say where the object sits between them, not how far below
/// them its centre lies. The plan alone (`planned_in_root_m`: where the
/// object was before the grasp moved it) without a grasp, an arm state or
/// a fit that lies on a circle. Allocates nothing.
pub fn carried_centre_in_root(
    cx: &PollContext<'_>,
    planned_in_root_m: Vector3<f64>,
    radius_m: Option<f64>,
) -> Vector3<f64> {
    let (Some(arm), Some(radius_m)) = (cx.arm, radius_m) else {
        return planned_in_root_m;
    };
    if !grasping(cx.contact) || radius_m <= 0.0 {
        return planned_in_root_m;
    }
    let root = arm.ee_in_world;
    let mut tips = [Vector2::zeros(); MAX_TIPS];
    let mut n = 0;
    for f in cx.contact {
        if f.tip.force_n.norm() > TOUCH_N && n < MAX_TIPS {
            tips[n] = (root * Point3::from(f.tip_in_root_m)).xy().coords;
            n += 1;
        }
    }
    let tips = &tips[..n];
    let planned = root * Point3::from(planned_in_root_m);
    match fit_circle_centre(tips, radius_m, root.translation.vector.xy()) {
        Some(c) => {
            root.inverse_transform_point(&Point3::new(c.x, c.y, planned.z))
                .coords
        }
        None => planned_in_root_m,
    }
}

/// A fit of at least four points whose RMS distance from the surface
/// exceeds this share of the radius is tried again without each point in
/// turn.
const REFIT_RMS_OF_RADIUS: f64 = 0.1;
/// A point is left out only if it lies at least this share of the radius
/// off the circle the others fit.
const OUTLIER_OF_RADIUS: f64 = 0.25;

/// The centre of the circle of `radius_m` nearest to passing through
/// `points` (horizontal, m), started a radius from their mean toward
/// `wrist`; `None` for fewer than two points or a poor fit. One point off
/// the side surface — a thumb pressing under a cup's bottom in a power
/// grasp, a tip past its rim — pulls the whole fit: of four or more points
/// whose fit is poor, the one whose leaving-out puts the rest on a circle
/// (RMS under half the full fit's) that it lies well off is left out.
/// Allocates nothing.
fn fit_circle_centre(
    points: &[Vector2<f64>],
    radius_m: f64,
    wrist: Vector2<f64>,
) -> Option<Vector2<f64>> {
    let (mut centre, mut rms) = circle_through(points, radius_m, wrist)?;
    if points.len() >= 4 && points.len() <= MAX_TIPS && rms > REFIT_RMS_OF_RADIUS * radius_m {
        let full_rms = rms;
        let mut rest = [Vector2::zeros(); MAX_TIPS];
        for skip in 0..points.len() {
            let mut n = 0;
            for (i, p) in points.iter().enumerate() {
                if i != skip {
                    rest[n] = *p;
                    n += 1;
                }
            }
            if let Some((c, r)) = circle_through(&rest[..n], radius_m, wrist)
                && r < rms
                && r < 0.5 * full_rms
                && ((c - points[skip]).norm() - radius_m).abs() > OUTLIER_OF_RADIUS * radius_m
            {
                (centre, rms) = (c, r);
            }
        }
    }
    (rms <= FIT_RMS_OF_RADIUS * radius_m).then_some(centre)
}

/// Gauss-Newton for the centre of a circle of `radius_m` through `points`
/// (see [`fit_circle_centre`]) and the fit's RMS distance from it.
fn circle_through(
    points: &[Vector2<f64>],
    radius_m: f64,
    wrist: Vector2<f64>,
) -> Option<(Vector2<f64>, f64)> {
    if points.len() < 2 {
        return None;
    }
    let mean = points.iter().sum::<Vector2<f64>>() / points.len() as f64;
    let toward = wrist - mean;
    let mut c = mean + radius_m * toward.try_normalize(1e-9)?;
    for _ in 0..20 {
        // Normal equations of the residuals |c − p| − r.
        let (mut jtj, mut jtr) = (Matrix2::zeros(), Vector2::zeros());
        for p in points {
            let d = c - p;
            let norm = d.norm().max(1e-9);
            let j = d / norm;
            jtj += j * j.transpose();
            jtr += j * (norm - radius_m);
        }
        let step = (jtj + Matrix2::identity() * 1e-9).try_inverse()? * jtr;
        c -= step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    let rms = (points
        .iter()
        .map(|p| ((c - p).norm() - radius_m).powi(2))
        .sum::<f64>()
        / points.len() as f64)
        .sqrt();
    (c.iter().all(|v| v.is_finite()) && rms.is_finite()).then_some((c, rms))
}

/// Whether any finger touches anything.
pub fn touching(contact: &[FingerState]) -> bool {
    contact.iter().any(|f| f.tip.force_n.norm() > TOUCH_N)
}

/// A debounced boolean: `held` once true for [`GRASP_DEBOUNCE_S`], `gone`
/// once false as long.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Debounced {
    value: bool,
    since_ns: Option<u64>,
    stable: bool,
}

impl Debounced {
    pub fn update(&mut self, now_ns: u64, value: bool) {
        if self.since_ns.is_none() || value != self.value {
            self.value = value;
            self.since_ns = Some(now_ns);
        }
        let held = self
            .since_ns
            .is_some_and(|t| now_ns.saturating_sub(t) as f64 * 1e-9 >= GRASP_DEBOUNCE_S);
        if held {
            self.stable = self.value;
        }
    }

    /// True once it has been true for the debounce window (and not false
    /// for as long since).
    pub fn held(&self) -> bool {
        self.stable
    }

    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

pub(crate) fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
}

pub(crate) fn interp(a: &Isometry3<f64>, b: &Isometry3<f64>, u: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, u);
    Isometry3::from_parts(Translation3::from(t), a.rotation.slerp(&b.rotation, u))
}

/// The hand root that puts an object held at `object_in_root_m` with its
/// centre at `centre_m`, keeping the root's rotation of `root`.
pub(crate) fn root_for_centre(
    root: &Isometry3<f64>,
    object_in_root_m: &Vector3<f64>,
    centre_m: &Vector3<f64>,
) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(centre_m - root.rotation * object_in_root_m),
        root.rotation,
    )
}

/// Seconds since `t0_ns`.
pub(crate) fn since_s(now_ns: u64, t0_ns: u64) -> f64 {
    now_ns.saturating_sub(t0_ns) as f64 * 1e-9
}

/// The translation distance between two poses, m.
pub(crate) fn distance_m(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

#[cfg(test)]
mod tests {
    use control::contact::TipForce;
    use devices::{ArmState, HandState};
    use nalgebra::UnitQuaternion;
    use proptest::prelude::*;

    use super::*;

    /// Fingertips pressing at `tips_in_root` (the first is the thumb).
    pub(super) fn contact(tips_in_root: &[Vector3<f64>], force_n: f64) -> Vec<FingerState> {
        tips_in_root
            .iter()
            .zip(FingerName::ALL)
            .map(|(t, name)| FingerState {
                name: Some(name),
                tip: TipForce {
                    force_n: Vector3::new(force_n, 0.0, 0.0),
                    rank_deficient: false,
                },
                tip_in_root_m: *t,
                ..FingerState::default()
            })
            .collect()
    }

    fn centre_with(
        root: &Isometry3<f64>,
        contact: &[FingerState],
        planned: Vector3<f64>,
        radius_m: Option<f64>,
    ) -> Vector3<f64> {
        let hand = HandState::zeros(0);
        let arm = ArmState {
            t_ns: 0,
            ee_in_world: *root,
            linear_velocity_m_s: Vector3::zeros(),
            angular_velocity_rad_s: Vector3::zeros(),
            target_in_world: *root,
        };
        let cx = PollContext {
            arm: Some(&arm),
            contact,
            ..PollContext::idle(0, &hand)
        };
        carried_centre_in_root(&cx, planned, radius_m)
    }

    /// A hand pointing down (root +x, the palm normal, along world −z...
    /// turned about y), its wrist behind the cup: the grasp that drags a
    /// cup toward the palm.
    fn root() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(-0.09, -0.06, 0.19),
            UnitQuaternion::from_euler_angles(0.2, 1.2, -0.3),
        )
    }

    proptest! {
        /// Fingertips on the surface of an upright cup, all on the side
        /// away from the wrist: the fit finds the cup's centre across the
        /// vertical, the plan's height along it, wherever the plan put it.
        #[test]
        fn the_fit_finds_a_cup_between_the_fingertips(
            cx in -0.03..0.03_f64,
            cy in -0.03..0.03_f64,
            arc_deg in 60.0..150.0_f64,
            n in 2..5_usize,
            tip_z in 0.10..0.14_f64,
            plan_off in prop::array::uniform3(-0.04..0.04_f64),
        ) {
            let r = 0.034;
            let root = root();
            let centre = Vector3::new(0.02 + cx, -0.06 + cy, 0.12);
            // The tips span an arc on the far side from the wrist.
            let away = (centre.xy() - root.translation.vector.xy()).normalize();
            let a0 = away.y.atan2(away.x);
            let tips: Vec<Vector3<f64>> = (0..n)
                .map(|i| {
                    let a = a0 + (i as f64 / (n - 1) as f64 - 0.5) * arc_deg.to_radians();
                    let w = Vector3::new(centre.x + r * a.cos(), centre.y + r * a.sin(), tip_z);
                    root.inverse_transform_point(&w.into()).coords
                })
                .collect();
            let planned_w = centre + Vector3::from(plan_off);
            let planned = root.inverse_transform_point(&planned_w.into()).coords;
            let got = root * Point3::from(centre_with(&root, &contact(&tips, 2.0), planned, Some(r)));
            prop_assert!((got.coords.xy() - centre.xy()).norm() < 1e-6, "{got} vs {centre}");
            prop_assert!((got.z - planned_w.z).abs() < 1e-9);
        }
    }

    /// A power grasp's thumb pressing under the cup's bottom, 14 mm from
    /// its axis (as measured on the inspire pyramid, scene 500), beside four
    /// fingertips on its side: the fit leaves the thumb out and finds the
    /// centre; with it, the circle lands millimetres off.
    #[test]
    fn a_tip_off_the_side_surface_is_left_out_of_the_fit() {
        let r = 0.034;
        let root = root();
        let centre = Vector3::new(0.03, -0.07, 0.12);
        let away = (centre.xy() - root.translation.vector.xy()).normalize();
        let a0 = away.y.atan2(away.x);
        let world =
            |a: f64, d: f64| Vector3::new(centre.x + d * a.cos(), centre.y + d * a.sin(), 0.12);
        let mut tips_w = vec![world(a0 + 2.6, 0.014)];
        tips_w.extend((0..4).map(|i| world(a0 - 0.6 + 0.4 * i as f64, r)));
        let tips: Vec<Vector3<f64>> = tips_w
            .iter()
            .map(|w| root.inverse_transform_point(&(*w).into()).coords)
            .collect();
        let planned =
            root.inverse_transform_point(&centre.into()).coords + Vector3::new(0.02, 0.0, 0.0);
        let got = root * Point3::from(centre_with(&root, &contact(&tips, 2.0), planned, Some(r)));
        assert!(
            (got.coords.xy() - centre.xy()).norm() < 1e-6,
            "{got} vs {centre}"
        );
        let flat: Vec<Vector2<f64>> = tips_w.iter().map(|w| w.xy()).collect();
        let (all, _) = circle_through(&flat, r, root.translation.vector.xy()).unwrap();
        assert!(
            (all - centre.xy()).norm() > 0.003,
            "the thumb pulls a plain fit"
        );
    }

    #[test]
    fn without_a_grasp_or_a_cylinder_or_a_circle_the_plan_stands() {
        let root = root();
        let planned = Vector3::new(0.07, 0.0, 0.07);
        let on = |x: f64, y: f64| {
            root.inverse_transform_point(&Point3::new(x, y, 0.12))
                .coords
        };
        let tips = [on(0.02, -0.026), on(0.054, -0.06), on(0.02, -0.094)];
        // A grasp of a cup: the fit moves the centre.
        assert_ne!(
            centre_with(&root, &contact(&tips, 2.0), planned, Some(0.034)),
            planned
        );
        // Not pressing: no grasp.
        assert_eq!(
            centre_with(&root, &contact(&tips, 0.1), planned, Some(0.034)),
            planned
        );
        // Not an upright cylinder.
        assert_eq!(
            centre_with(&root, &contact(&tips, 2.0), planned, None),
            planned
        );
        // Tips that lie on no circle of that radius (a line 20 cm long).
        let line = [on(0.0, 0.0), on(0.0, -0.1), on(0.0, -0.2)];
        assert_eq!(
            centre_with(&root, &contact(&line, 2.0), planned, Some(0.034)),
            planned
        );
        // One fingertip (thumb only): no grasp.
        assert_eq!(
            centre_with(&root, &contact(&tips[..1], 2.0), planned, Some(0.034)),
            planned
        );
    }
}
