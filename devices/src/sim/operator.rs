//! A scripted operator: the glove keypoints and wrist-tracker poses of a
//! person performing a task — reach, grasp, lift, transport, place or hand
//! over — with human-like variation, and presses of the clutch pedal to
//! reposition mid-transport. Demonstrations can therefore be collected
//! headless.
//!
//! The operator aims the robot hand, as a person watching it would: it knows
//! where the object is and where the robot's grasp sits on its hand
//! ([`grasp_site_in_root`]). The tracker is calibrated so that, clutch
//! released and never pressed, `wrist_in_tracker` is the hand-root target in
//! the world; each clutch repositioning adds an offset the session must
//! re-anchor (see [`crate::clutch::ClutchRelay`]).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use retarget::human::{FINGER_RANGE, Gesture, HandPose, HumanHand, THUMB_RANGE};
use retarget::keypoints::Keypoints;
use retarget::rng::Rng;
use retarget::solver::{RetargetConfig, Retargeter};
use retarget::{FingerName, Hand};

use super::aims::{GraspAim, candidate_aims, shipped_aim};
use super::objects::ObjectKind;
use crate::error::{DeviceError, Result};

/// What the operator is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Phase {
    Reach,
    Approach,
    Grasp,
    Lift,
    Transport,
    /// Clutch pressed: the operator repositions; the arm should hold.
    Reposition,
    Place,
    Handover,
    Release,
    Retreat,
    Done,
}

impl Phase {
    pub fn name(self) -> &'static str {
        match self {
            Self::Reach => "reach",
            Self::Approach => "approach",
            Self::Grasp => "grasp",
            Self::Lift => "lift",
            Self::Transport => "transport",
            Self::Reposition => "reposition",
            Self::Place => "place",
            Self::Handover => "handover",
            Self::Release => "release",
            Self::Retreat => "retreat",
            Self::Done => "done",
        }
    }
}

/// The task the operator performs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TaskKind {
    /// Pick the object up and put it down at the place location.
    PickPlace,
    /// Pick it up and hand it to a person.
    Handover,
}

impl TaskKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::PickPlace => "pick_place",
            Self::Handover => "handover",
        }
    }
}

/// One episode's script parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorConfig {
    pub task: TaskKind,
    pub object: ObjectKind,
    /// Where the object rests (its frame's x, y on the table).
    pub object_xy_m: [f64; 2],
    /// How far the operator turns its grasp about world z to follow the
    /// object's yaw (approach, grasp and place), rad; 0 for the rest
    /// orientation (see `scene::SceneSpec::grasp_yaw_rad`).
    pub object_yaw_rad: f64,
    /// Where to put it down (pick-and-place).
    pub place_xy_m: [f64; 2],
    /// Where the person's hand waits (handover), world.
    pub handover_point_m: [f64; 3],
    /// Grip depth: 1 closes to the grasp pose, above 1 squeezes toward a fist.
    pub squeeze: f64,
    /// Share of the grip kept while transporting (1 = as grasped; below 1
    /// the operator relaxes — a weak grip that lets the object slip).
    pub transport_grip: f64,
    /// Press the clutch once mid-transport to reposition.
    pub clutch: bool,
    /// The operator watches the robot's grip while it holds the object and
    /// closes further (toward a fist) while the grip is too weak to carry
    /// it, as a person at the glove does ([`ScriptedOperator::observe`]).
    /// Off: the script's grip, open loop.
    pub watches_grip: bool,
    pub seed: u64,
    pub glove_noise_mm: f64,
    /// The hand root where the episode starts.
    pub start_root_in_world: Isometry3<f64>,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            task: TaskKind::PickPlace,
            object: ObjectKind::Mango,
            object_xy_m: [0.0, 0.0],
            object_yaw_rad: 0.0,
            place_xy_m: [0.0, 0.18],
            handover_point_m: [0.05, 0.25, 0.25],
            squeeze: 1.0,
            transport_grip: 1.0,
            clutch: true,
            watches_grip: true,
            seed: 0,
            glove_noise_mm: 0.5,
            start_root_in_world: Isometry3::from_parts(
                Translation3::new(-0.25, 0.0, 0.25),
                UnitQuaternion::identity(),
            ),
        }
    }
}

/// What the operator emits at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorSample {
    pub phase: Phase,
    /// Where the operator wants the robot hand root (no clutch offset).
    pub root_intent_in_world: Isometry3<f64>,
    /// The tracker reading (intent + accumulated clutch offset).
    pub wrist_in_tracker: Isometry3<f64>,
    pub clutch: bool,
    pub keypoints: Keypoints,
    /// 0 open, 1 grasp pose, 2 fist.
    pub grip: f64,
}

#[derive(Clone, Copy, Debug)]
struct Segment {
    phase: Phase,
    start_s: f64,
    duration_s: f64,
    from: Isometry3<f64>,
    to: Isometry3<f64>,
    grip_from: f64,
    grip_to: f64,
    /// Tracker offset (translation) at the start and end.
    offset_from: Vector3<f64>,
    offset_to: Vector3<f64>,
    clutch: bool,
}

/// The scripted operator of one episode.
#[derive(Clone, Debug)]
pub struct ScriptedOperator {
    config: OperatorConfig,
    human: HumanHand,
    open: HandPose,
    grasp: HandPose,
    fist: HandPose,
    segments: Vec<Segment>,
    rng: Rng,
    tremor_hz: f64,
    tremor_phase: [f64; 3],
    /// From this time on the operator holds still where the script was then
    /// (the glove noise goes on); `None`: the script runs to its end.
    freeze_at_s: Option<f64>,
    /// The script's full grip (the grasp's squeeze).
    squeeze: f64,
    /// How much further than the script the operator has closed, in grip
    /// units, after watching a weak grip ([`Self::observe`]).
    tighten: f64,
    /// When the operator last looked, s.
    observed_s: Option<f64>,
    /// The grip below which it counts as too weak to carry the object, N.
    weak_grip_n: f64,
}

/// How fast a watching operator closes further on a weak grip, grip units/s.
const TIGHTEN_PER_S: f64 = 0.8;
/// A grip counts as weak below this multiple of the total normal force
/// friction needs to carry the object's weight.
const GRIP_MARGIN: f64 = 2.5;

fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
}

fn lerp_pose(a: &HandPose, b: &HandPose, u: f64) -> HandPose {
    let mut p = *a;
    for f in 0..5 {
        let range = if f == 0 { THUMB_RANGE } else { FINGER_RANGE };
        for j in 0..4 {
            p[f][j] = (a[f][j] + u * (b[f][j] - a[f][j])).clamp(range[j].0, range[j].1);
        }
    }
    p
}

fn interp_iso(a: &Isometry3<f64>, b: &Isometry3<f64>, u: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, u);
    let r = a.rotation.slerp(&b.rotation, u);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// The retargeter settings of simulated episodes: the iteration cap alone
/// bounds a solve (no wall-clock budget), so the same seed gives the same
/// episode however loaded the machine is.
pub fn deterministic_retarget_config() -> RetargetConfig {
    RetargetConfig {
        time_budget_us: 10_000_000,
        ..RetargetConfig::default()
    }
}

/// The hand-root orientation for an aim: palm down (root x = −z world),
/// fingers forward (root z = +x world), rolled about the fingers.
pub fn grasp_rotation(roll_rad: f64) -> UnitQuaternion<f64> {
    let (x, z) = (-Vector3::z(), Vector3::x());
    let y = z.cross(&x);
    let m = Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll_rad)
}

fn gesture_pose(human: &HumanHand, gesture: Gesture) -> HandPose {
    let mut rng = Rng::new(1);
    human
        .pose_library(&mut rng)
        .into_iter()
        .find(|(g, _)| *g == gesture)
        .map_or_else(|| human.open_pose(), |(_, p)| p)
}

/// The robot's pinch point for a gesture (hand-root frame): the midpoint of
/// the thumb tip and the mean of the other tips taking part (index and
/// middle for a tripod, all four for a power grasp), in the pose the
/// retargeter gives for the reference human's gesture.
pub fn pinch_point_in_root(hand: &Hand, gesture: Gesture) -> Result<Vector3<f64>> {
    let human = HumanHand::reference();
    let pose = gesture_pose(&human, gesture);
    let mut r = Retargeter::new(hand.clone(), deterministic_retarget_config())?;
    let k = human.keypoints(&pose);
    for _ in 0..8 {
        let _ = r.solve(&k);
    }
    let mut poses = retarget::LinkPoses::new(&hand.model);
    hand.model.forward_unchecked(r.q(), &mut poses);
    let tip = |name: FingerName| -> Option<Vector3<f64>> {
        let f = hand.finger(name)?;
        Some(poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link)))
    };
    let thumb = tip(FingerName::Thumb).ok_or_else(|| DeviceError::Config {
        what: "scripted operator".into(),
        reason: "a grasp needs a thumb".into(),
    })?;
    let names: &[FingerName] = match gesture {
        Gesture::PowerGrasp => &[
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ],
        Gesture::Pinch(f) => std::slice::from_ref(match f {
            FingerName::Index => &FingerName::Index,
            FingerName::Middle => &FingerName::Middle,
            FingerName::Ring => &FingerName::Ring,
            _ => &FingerName::Pinky,
        }),
        _ => &[FingerName::Index, FingerName::Middle],
    };
    let others: Vec<Vector3<f64>> = names.iter().copied().filter_map(tip).collect();
    if others.is_empty() {
        return Err(DeviceError::Config {
            what: "scripted operator".into(),
            reason: "a grasp needs a finger besides the thumb".into(),
        });
    }
    let fingers = others.iter().sum::<Vector3<f64>>() / others.len() as f64;
    Ok(0.5 * (thumb + fingers))
}

/// The hand root that puts an object resting with its centre at
/// `centre_in_world` at the aim's grasp site.
fn root_for(
    site_in_root: &Vector3<f64>,
    rot: &UnitQuaternion<f64>,
    centre_in_world: &Vector3<f64>,
) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(centre_in_world - rot * site_in_root),
        *rot,
    )
}

/// The aim an operator who has practised with this hand uses for this
/// object: the shipped one, else the first candidate (unplanned: plan it
/// through the session with `dexstudio plan-grasps --hand ...`).
pub fn plan_grasp(hand: &Hand, object: ObjectKind) -> Result<GraspAim> {
    if let Some(a) = shipped_aim(&hand.name, object) {
        return Ok(a);
    }
    candidate_aims(object)
        .into_iter()
        .next()
        .ok_or_else(|| DeviceError::Config {
            what: "scripted operator".into(),
            reason: format!("no candidate grasp aims for the {}", object.name()),
        })
}

impl ScriptedOperator {
    /// Plans an episode for `hand` (the robot the operator watches).
    pub fn new(hand: &Hand, config: OperatorConfig) -> Result<Self> {
        let aim = plan_grasp(hand, config.object)?;
        Self::with_aim(hand, config, aim)
    }

    /// Plans an episode with a given aim (no planning).
    pub fn with_aim(hand: &Hand, config: OperatorConfig, aim: GraspAim) -> Result<Self> {
        let spec = config.object.spec();
        let mut rng = Rng::new(config.seed ^ 0x0be7_a70c_0000_0001);
        let human = HumanHand::sampled(&mut rng);
        let library = human.pose_library(&mut rng);
        let find = |g: Gesture| library.iter().find(|(x, _)| *x == g).map(|(_, p)| *p);
        let open = human.open_pose();
        let grasp = find(aim.gesture).unwrap_or(open);
        let fist = find(Gesture::Close).unwrap_or(grasp);
        let site = pinch_point_in_root(hand, aim.gesture)? + aim.offset_in_root_m;
        // Human variation in the roll of the wrist (±4°).
        // The grasp turns with the object (a scene's yaw).
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), config.object_yaw_rad)
            * grasp_rotation(aim.roll_rad + rng.range(-1.0, 1.0) * 4f64.to_radians());
        let vary = |rng: &mut Rng, s: f64| 1.0 + s * rng.range(-1.0, 1.0);
        let jitter = |rng: &mut Rng, mm: f64| {
            Vector3::new(rng.normal(), rng.normal(), 0.3 * rng.normal()) * mm * 1e-3
        };
        let obj = Vector3::new(
            config.object_xy_m[0],
            config.object_xy_m[1],
            spec.rest_height_m,
        );
        let root_at = |centre: Vector3<f64>| root_for(&site, &rot, &centre);
        let grasp_pose = {
            let mut p = root_at(obj);
            p.translation.vector += jitter(&mut rng, 2.0);
            p
        };
        let palm_normal = rot * Vector3::x();
        let back = |p: &Isometry3<f64>, d: f64, up: f64| {
            let mut q = *p;
            q.translation.vector += -d * palm_normal + Vector3::new(0.0, 0.0, up);
            q
        };
        let pre = back(&grasp_pose, 0.07, 0.04);
        let lift_h = 0.10 * vary(&mut rng, 0.15);
        let lifted = {
            let mut p = grasp_pose;
            p.translation.vector.z += lift_h;
            p
        };
        let squeeze = (aim.squeeze * config.squeeze * vary(&mut rng, 0.05)).clamp(0.0, 2.0);
        let full_squeeze = squeeze;
        let mut segs = Vec::new();
        let mut t = 0.0;
        let mut offset = Vector3::zeros();
        let mut push = |phase,
                        dur: f64,
                        from: Isometry3<f64>,
                        to: Isometry3<f64>,
                        g0: f64,
                        g1: f64,
                        o0: Vector3<f64>,
                        o1: Vector3<f64>,
                        clutch: bool,
                        t: &mut f64| {
            segs.push(Segment {
                phase,
                start_s: *t,
                duration_s: dur,
                from,
                to,
                grip_from: g0,
                grip_to: g1,
                offset_from: o0,
                offset_to: o1,
                clutch,
            });
            *t += dur;
        };
        let start = config.start_root_in_world;
        let o = offset;
        push(
            Phase::Reach,
            1.4 * vary(&mut rng, 0.2),
            start,
            pre,
            0.0,
            0.0,
            o,
            o,
            false,
            &mut t,
        );
        push(
            Phase::Approach,
            0.9 * vary(&mut rng, 0.2),
            pre,
            grasp_pose,
            0.0,
            0.05,
            o,
            o,
            false,
            &mut t,
        );
        // The operator waits until the hand has arrived before closing.
        push(
            Phase::Approach,
            0.5 * vary(&mut rng, 0.2),
            grasp_pose,
            grasp_pose,
            0.05,
            0.05,
            o,
            o,
            false,
            &mut t,
        );
        // Fragile objects are closed on slowly.
        let close_s = if spec.crush_force_n.is_some() {
            1.8
        } else {
            0.9
        };
        push(
            Phase::Grasp,
            close_s * vary(&mut rng, 0.2),
            grasp_pose,
            grasp_pose,
            0.05,
            squeeze,
            o,
            o,
            false,
            &mut t,
        );
        push(
            Phase::Grasp,
            0.3,
            grasp_pose,
            grasp_pose,
            squeeze,
            squeeze,
            o,
            o,
            false,
            &mut t,
        );
        push(
            Phase::Lift,
            1.0 * vary(&mut rng, 0.2),
            grasp_pose,
            lifted,
            squeeze,
            squeeze,
            o,
            o,
            false,
            &mut t,
        );
        let destination = match config.task {
            TaskKind::PickPlace => {
                let mut p = root_at(Vector3::new(
                    config.place_xy_m[0],
                    config.place_xy_m[1],
                    spec.rest_height_m,
                ));
                p.translation.vector.z += lift_h;
                p
            }
            TaskKind::Handover => root_at(Vector3::from(config.handover_point_m)),
        };
        let mid = interp_iso(&lifted, &destination, 0.5);
        let transport_s = 1.6 * vary(&mut rng, 0.2);
        let carried = squeeze * config.transport_grip.clamp(0.0, 1.0);
        if config.clutch {
            push(
                Phase::Transport,
                0.5 * transport_s,
                lifted,
                mid,
                squeeze,
                carried,
                o,
                o,
                false,
                &mut t,
            );
            // Reposition: the operator's wrist moves back toward the body
            // while the robot should hold.
            let shift = Vector3::new(
                -0.08 * vary(&mut rng, 0.3),
                0.02 * rng.range(-1.0, 1.0),
                0.03 * rng.range(-1.0, 1.0),
            );
            offset = o + shift;
            push(
                Phase::Reposition,
                0.8 * vary(&mut rng, 0.2),
                mid,
                mid,
                carried,
                carried,
                o,
                offset,
                true,
                &mut t,
            );
            push(
                Phase::Transport,
                0.5 * transport_s,
                mid,
                destination,
                carried,
                carried,
                offset,
                offset,
                false,
                &mut t,
            );
        } else {
            push(
                Phase::Transport,
                transport_s,
                lifted,
                destination,
                squeeze,
                carried,
                o,
                o,
                false,
                &mut t,
            );
        }
        let squeeze = carried;
        let o = offset;
        let end = match config.task {
            TaskKind::PickPlace => {
                let mut placed = destination;
                placed.translation.vector.z -= lift_h - 0.003;
                push(
                    Phase::Place,
                    1.0 * vary(&mut rng, 0.2),
                    destination,
                    placed,
                    squeeze,
                    squeeze,
                    o,
                    o,
                    false,
                    &mut t,
                );
                placed
            }
            TaskKind::Handover => {
                push(
                    Phase::Handover,
                    1.8 * vary(&mut rng, 0.15),
                    destination,
                    destination,
                    squeeze,
                    squeeze,
                    o,
                    o,
                    false,
                    &mut t,
                );
                destination
            }
        };
        push(
            Phase::Release,
            0.7 * vary(&mut rng, 0.2),
            end,
            end,
            squeeze,
            0.0,
            o,
            o,
            false,
            &mut t,
        );
        let away = back(&end, 0.08, 0.06);
        push(
            Phase::Retreat,
            0.9 * vary(&mut rng, 0.2),
            end,
            away,
            0.0,
            0.0,
            o,
            o,
            false,
            &mut t,
        );
        let tremor_hz = rng.range(8.0, 12.0);
        let tremor_phase = [0.0; 3].map(|_: f64| rng.range(0.0, std::f64::consts::TAU));
        Ok(Self {
            config,
            human,
            open,
            grasp,
            fist,
            segments: segs,
            rng,
            tremor_hz,
            tremor_phase,
            freeze_at_s: None,
            squeeze: full_squeeze,
            tighten: 0.0,
            observed_s: None,
            weak_grip_n: GRIP_MARGIN * spec.mass_kg * 9.81 / spec.pad_friction.max(0.1),
        })
    }

    pub fn config(&self) -> &OperatorConfig {
        &self.config
    }

    /// Length of the script, s.
    pub fn duration_s(&self) -> f64 {
        self.segments
            .last()
            .map_or(0.0, |s| s.start_s + s.duration_s)
    }

    /// The simulated person's pull at handover, once it is due at `t_s`:
    /// half a second into the handover phase the person grips `object` and
    /// draws it toward themselves (+y, 25 cm beyond the handover point).
    pub fn person_pull(&self, t_s: f64, object: usize) -> Option<super::world::PersonPull> {
        if self.config.task != TaskKind::Handover {
            return None;
        }
        let start = self.phase_start_s(Phase::Handover)?;
        if t_s < start + 0.5 {
            return None;
        }
        let h = self.config.handover_point_m;
        Some(super::world::PersonPull {
            object,
            grip_in_world: Vector3::new(h[0], h[1] + 0.25, h[2]),
            stiffness_n_per_m: 120.0,
            damping_n_s_per_m: 4.0,
            max_force_n: 14.0,
        })
    }

    /// When a phase first starts, s.
    pub fn phase_start_s(&self, phase: Phase) -> Option<f64> {
        self.segments
            .iter()
            .find(|s| s.phase == phase)
            .map(|s| s.start_s)
    }

    fn segment(&self, t_s: f64) -> Option<&Segment> {
        self.segments
            .iter()
            .find(|s| t_s < s.start_s + s.duration_s)
    }

    /// The time the script's first `phase` segment ends, s.
    pub fn phase_end_s(&self, phase: Phase) -> Option<f64> {
        self.segments
            .iter()
            .find(|s| s.phase == phase)
            .map(|s| s.start_s + s.duration_s)
    }

    /// Holds still from `t_s` on: hand and wrist stay where the script had
    /// them at `t_s` (a steady hold, e.g. to watch a grasp settle).
    pub fn freeze_at(&mut self, t_s: f64) {
        self.freeze_at_s = Some(t_s);
    }

    /// The operator's phase at `t_s`.
    pub fn phase(&self, t_s: f64) -> Phase {
        let t_s = self.freeze_at_s.map_or(t_s, |f| t_s.min(f));
        self.segment(t_s).map_or(Phase::Done, |s| s.phase)
    }

    /// What the operator sees at `t_s`: the total normal force of the hand
    /// on the object, N. While holding (the grasp closed, lifting, carrying)
    /// a grip below what carrying the object's weight needs (with a margin)
    /// makes a watching operator close further, up to a fist; the extra
    /// closure scales with the script's grip, so releasing still opens.
    pub fn observe(&mut self, t_s: f64, grip_force_n: f64) {
        let dt = self.observed_s.map_or(0.0, |t0| (t_s - t0).max(0.0));
        self.observed_s = Some(t_s);
        if !self.config.watches_grip || self.freeze_at_s.is_some_and(|f| t_s >= f) {
            return;
        }
        let Some(seg) = self.segment(t_s) else {
            return;
        };
        let holding = match seg.phase {
            // Once the hand has closed (the hold after the closing ramp).
            Phase::Grasp => seg.grip_from == seg.grip_to && seg.grip_to > 0.0,
            Phase::Lift | Phase::Transport | Phase::Reposition => true,
            _ => false,
        };
        if holding && grip_force_n < self.weak_grip_n {
            let room = (2.0 - self.squeeze).max(0.0);
            self.tighten = (self.tighten + TIGHTEN_PER_S * dt).min(room);
        }
    }

    /// Glove keypoints for a grip value (0 open, 1 grasp, 2 fist).
    pub fn keypoints_for_grip(&self, grip: f64) -> Keypoints {
        let pose = if grip <= 1.0 {
            lerp_pose(&self.open, &self.grasp, grip.max(0.0))
        } else {
            lerp_pose(&self.grasp, &self.fist, (grip - 1.0).min(1.0))
        };
        self.human.keypoints(&pose)
    }

    /// Everything the operator emits at `t_s` (noise drawn from the script's
    /// seeded stream: call in time order for a reproducible episode).
    pub fn sample(&mut self, t_s: f64) -> OperatorSample {
        let t_s = self.freeze_at_s.map_or(t_s, |f| t_s.min(f));
        let last = self.segments.last().copied();
        let (seg, u) = match self.segment(t_s) {
            Some(s) => (*s, ((t_s - s.start_s) / s.duration_s).clamp(0.0, 1.0)),
            None => match last {
                Some(s) => (
                    Segment {
                        phase: Phase::Done,
                        from: s.to,
                        grip_from: s.grip_to,
                        offset_from: s.offset_to,
                        clutch: false,
                        ..s
                    },
                    1.0,
                ),
                None => (
                    Segment {
                        phase: Phase::Done,
                        start_s: 0.0,
                        duration_s: 1.0,
                        from: self.config.start_root_in_world,
                        to: self.config.start_root_in_world,
                        grip_from: 0.0,
                        grip_to: 0.0,
                        offset_from: Vector3::zeros(),
                        offset_to: Vector3::zeros(),
                        clutch: false,
                    },
                    1.0,
                ),
            },
        };
        let s = min_jerk(u);
        let mut intent = interp_iso(&seg.from, &seg.to, s);
        let scripted = seg.grip_from + s * (seg.grip_to - seg.grip_from);
        let grip = if self.squeeze > 0.0 {
            scripted + self.tighten * (scripted / self.squeeze).clamp(0.0, 1.0)
        } else {
            scripted
        };
        let offset = seg.offset_from.lerp(&seg.offset_to, s);
        // Physiological tremor on the wrist (≈ 0.5 mm, 8–12 Hz).
        let w = std::f64::consts::TAU * self.tremor_hz * t_s;
        let tremor = Vector3::new(
            (w + self.tremor_phase[0]).sin(),
            (w + self.tremor_phase[1]).sin(),
            (w + self.tremor_phase[2]).sin(),
        ) * 0.0005;
        intent.translation.vector += tremor;
        let mut tracker = intent;
        tracker.translation.vector += offset;
        let mut keypoints = self.keypoints_for_grip(grip);
        if self.config.glove_noise_mm > 0.0 {
            let sd = self.config.glove_noise_mm * 1e-3;
            for p in keypoints.iter_mut().skip(1) {
                *p += Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * sd;
            }
        }
        OperatorSample {
            phase: seg.phase,
            root_intent_in_world: intent,
            wrist_in_tracker: tracker,
            clutch: seg.clutch && u < 1.0,
            keypoints,
            grip,
        }
    }
}
