//! Reach-and-lift: the scripted operator's reach, approach, grasp and lift
//! toward a keypoint (its glove keypoints as hand intent, its wrist as the
//! end-effector target), or a MARC policy source (`--policy`). Done when
//! the contact channel shows a grasp held through the lift and the end
//! effector is at the lift keypoint (scripted) or has risen by
//! [`POLICY_LIFT_M`] since the grasp (policy).

use devices::sim::{
    GraspAim, ObjectKind, ObjectSpec, OperatorConfig, Phase, Primitive as Shape, ScriptedOperator,
    TaskKind,
};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::{
    Carry, Debounced, Primitive, Progress, carried_centre_in_root, distance_m, grasping, since_s,
};
use crate::session::source::{
    ArmIntent, HandIntent, InputStatus, Intent, PollContext, Source, SourceFault,
};

/// How far a policy's lift must rise past the grasp to count, m.
pub const POLICY_LIFT_M: f64 = 0.04;
/// After the script's lift, how long to wait for the gates before failing, s.
const LIFT_GRACE_S: f64 = 1.5;

/// Where the reach aims: the picked part's centre and turn, and what kind
/// of object it grasps like (for the operator's planned aims).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReachTarget {
    pub kind: ObjectKind,
    pub centre_m: Vector3<f64>,
    pub yaw_rad: f64,
    pub half_height_m: f64,
}

/// The radius of an object that is one upright cylinder (a cup), whose
/// centre [`carried_centre_in_root`] fits to the fingertips.
pub fn upright_cylinder_radius_m(spec: &ObjectSpec) -> Option<f64> {
    let vertical = |r: &UnitQuaternion<f64>| (r * Vector3::z()).z > 1.0 - 1e-6;
    match spec.parts.as_slice() {
        [part] => match part.primitive {
            Shape::Cylinder { radius_m, .. }
                if vertical(&(spec.rest_rotation * part.part_in_object.rotation)) =>
            {
                Some(radius_m)
            }
            _ => None,
        },
        _ => None,
    }
}

/// The scripted operator's reach-and-lift.
pub struct ScriptedReach {
    operator: ScriptedOperator,
    target: ReachTarget,
    /// The operator plans for its object resting on the table; the part may
    /// sit higher (a bun half, a cup on a pile): its wrist is raised by this.
    dz_m: f64,
    /// The lift begun while the grasp closes ([`EarlyLift`]).
    early: EarlyLift,
    lift_end_s: f64,
    grasp_root: Isometry3<f64>,
    lifted_root: Isometry3<f64>,
    tolerance_m: f64,
    t0_ns: Option<u64>,
    now_s: f64,
    grasp: Debounced,
    at_lift: bool,
    progress: Progress,
}

impl std::fmt::Debug for ScriptedReach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScriptedReach")
            .field("target", &self.target)
            .field("progress", &self.progress)
            .finish()
    }
}

/// A lift begun halfway through the grasp's closing, `height_m` higher by
/// the time it has closed (and kept through the script's own lift): the
/// part leaves what it rests on before the closing fingers drag it along.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EarlyLift {
    pub height_m: f64,
    start_s: f64,
    end_s: f64,
}

impl EarlyLift {
    /// How much higher the wrist is at `t_s`, m.
    fn at(&self, t_s: f64) -> f64 {
        if self.height_m <= 0.0 {
            return 0.0;
        }
        let u = (t_s - self.start_s) / (self.end_s - self.start_s).max(1e-3);
        self.height_m * u.clamp(0.0, 1.0)
    }
}

impl ScriptedReach {
    /// The operator's script for `target` with `aim` (the task file's for
    /// this hand, or the shipped one for the part's grasp kind) from
    /// `start_root` (where the hand will be when the phase starts), lifting
    /// `lift_while_closing_m` while the grasp closes.
    pub fn new(
        hand: &retarget::Hand,
        target: ReachTarget,
        aim: GraspAim,
        start_root: Isometry3<f64>,
        seed: u64,
        tolerance_m: f64,
        lift_while_closing_m: f64,
    ) -> devices::Result<Self> {
        let dz_m = target.centre_m.z - target.kind.spec().rest_height_m;
        let lowered = |p: &Isometry3<f64>| {
            let mut q = *p;
            q.translation.vector.z -= dz_m;
            q
        };
        let config = OperatorConfig {
            task: TaskKind::PickPlace,
            object: target.kind,
            object_xy_m: [target.centre_m.x, target.centre_m.y],
            object_yaw_rad: target.yaw_rad,
            clutch: false,
            watches_grip: false,
            seed,
            start_root_in_world: lowered(&start_root),
            ..OperatorConfig::default()
        };
        let operator = ScriptedOperator::with_aim(hand, config, aim)?;
        let raised = |t: f64| {
            let mut probe = operator.clone();
            let mut p = probe.sample(t).root_intent_in_world;
            p.translation.vector.z += dz_m;
            p
        };
        let grasp_s = operator.phase_start_s(Phase::Grasp).unwrap_or(0.0);
        let closed_s = operator.phase_end_s(Phase::Grasp).unwrap_or(grasp_s);
        let lift_end_s = operator.phase_end_s(Phase::Lift).unwrap_or(0.0);
        let early = EarlyLift {
            height_m: lift_while_closing_m.max(0.0),
            start_s: 0.5 * (grasp_s + closed_s),
            end_s: closed_s,
        };
        let mut lifted_root = raised(lift_end_s);
        lifted_root.translation.vector.z += early.at(lift_end_s);
        Ok(Self {
            grasp_root: raised(grasp_s),
            lifted_root,
            operator,
            target,
            dz_m,
            early,
            lift_end_s,
            tolerance_m,
            t0_ns: None,
            now_s: 0.0,
            grasp: Debounced::default(),
            at_lift: false,
            progress: Progress::Running,
        })
    }

    /// Where the hand root is when the lift ends.
    pub fn lifted_root(&self) -> Isometry3<f64> {
        self.lifted_root
    }

    /// The picked part's centre in the hand-root frame at the grasp.
    pub fn object_in_root_m(&self) -> Vector3<f64> {
        self.grasp_root
            .inverse_transform_point(&self.target.centre_m.into())
            .coords
    }

    /// The open hand's keypoints (the script's grip 0).
    pub fn open_keypoints(&self) -> retarget::keypoints::Keypoints {
        self.operator.keypoints_for_grip(0.0)
    }
}

impl Source for ScriptedReach {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        *out = Intent::default();
        let t0 = *self.t0_ns.get_or_insert(cx.now_ns);
        self.now_s = since_s(cx.now_ns, t0);
        // Past the lift the operator holds where the lift ended.
        let s = self.operator.sample(self.now_s.min(self.lift_end_s));
        let mut root = s.root_intent_in_world;
        root.translation.vector.z += self.dz_m + self.early.at(self.now_s.min(self.lift_end_s));
        out.hand = Some(HandIntent::Keypoints(s.keypoints));
        out.arm = Some(if cx.estop {
            ArmIntent::Hold
        } else {
            ArmIntent::EePose(root)
        });
        out.clutch = cx.clutch_key;
        status.glove.sample(cx.now_ns);
        status.tracker.sample(cx.now_ns);
        self.grasp.update(cx.now_ns, grasping(cx.contact));
        self.at_lift = cx
            .arm
            .is_some_and(|a| distance_m(&a.ee_in_world, &self.lifted_root) <= self.tolerance_m);
        self.progress = if self.now_s < self.lift_end_s {
            Progress::Running
        } else if self.grasp.held() && self.at_lift {
            Progress::Done("grasp established, at the lift keypoint")
        } else if self.now_s < self.lift_end_s + LIFT_GRACE_S {
            Progress::Running
        } else if !self.grasp.held() {
            Progress::Failed("no grasp after the lift")
        } else {
            Progress::Failed("not at the lift keypoint")
        };
        Ok(())
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "scripted reach-and-lift".to_owned()));
    }
}

impl Primitive for ScriptedReach {
    fn name(&self) -> &'static str {
        "reach_lift"
    }

    fn start(&mut self, _cx: &PollContext<'_>, _carry: &Carry) {
        self.t0_ns = None;
        self.grasp.reset();
        self.progress = Progress::Running;
    }

    fn progress(&self) -> Progress {
        self.progress
    }

    fn carry(&self, cx: &PollContext<'_>, carry: &mut Carry) {
        carry.object_in_root_m = carried_centre_in_root(
            cx,
            self.object_in_root_m(),
            upright_cylinder_radius_m(&self.target.kind.spec()),
        );
        carry.half_height_m = self.target.half_height_m;
        carry.q_hold = crate::session::source::JointTargets::from_slice(cx.q_ref_rad);
    }

    fn target(&self) -> Option<Isometry3<f64>> {
        Some(self.lifted_root)
    }
}

/// A policy's reach-and-lift (MARC through `policy::rollout`'s source).
pub struct PolicyReach {
    policy: Box<dyn Source>,
    half_height_m: f64,
    /// The picked part's radius if it is an upright cylinder (the in-hand
    /// fit's).
    radius_m: Option<f64>,
    grasp: Debounced,
    /// The end effector when the grasp was established, and the object's
    /// centre as the policy's grasp left it (unknown: taken a palm's depth
    /// below the end effector).
    grasp_root: Option<Isometry3<f64>>,
    progress: Progress,
    lifted: Debounced,
}

impl std::fmt::Debug for PolicyReach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyReach")
            .field("progress", &self.progress)
            .finish()
    }
}

impl PolicyReach {
    pub fn new(policy: Box<dyn Source>, half_height_m: f64, radius_m: Option<f64>) -> Self {
        Self {
            policy,
            half_height_m,
            radius_m,
            grasp: Debounced::default(),
            grasp_root: None,
            progress: Progress::Running,
            lifted: Debounced::default(),
        }
    }
}

/// Where a policy's grasp holds the object in the root frame, m: in front
/// of the palm (root +x is the palm normal of the bundled hands), between
/// the fingers.
const POLICY_OBJECT_IN_ROOT_M: [f64; 3] = [0.05, 0.0, 0.08];

impl Source for PolicyReach {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        self.policy.poll(cx, status, out)?;
        self.grasp.update(cx.now_ns, grasping(cx.contact));
        if let Some(a) = cx.arm {
            if self.grasp.held() {
                let root = *self.grasp_root.get_or_insert(a.ee_in_world);
                let risen = a.ee_in_world.translation.vector.z - root.translation.vector.z;
                self.lifted.update(cx.now_ns, risen >= POLICY_LIFT_M);
            } else {
                self.grasp_root = None;
                self.lifted.update(cx.now_ns, false);
            }
        }
        if self.lifted.held() {
            self.progress = Progress::Done("grasp established, lifted by the policy");
        }
        Ok(())
    }

    fn record(
        &self,
        cx: &crate::session::source::RecordContext<'_>,
        log: &mut dyn FnMut(recorder::record::Record),
    ) {
        self.policy.record(cx, log);
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        self.policy.device_names(out);
    }
}

impl Primitive for PolicyReach {
    fn name(&self) -> &'static str {
        "reach_lift"
    }

    fn start(&mut self, _cx: &PollContext<'_>, _carry: &Carry) {
        self.grasp.reset();
        self.lifted.reset();
        self.grasp_root = None;
        self.progress = Progress::Running;
    }

    fn progress(&self) -> Progress {
        self.progress
    }

    fn carry(&self, cx: &PollContext<'_>, carry: &mut Carry) {
        carry.object_in_root_m =
            carried_centre_in_root(cx, Vector3::from(POLICY_OBJECT_IN_ROOT_M), self.radius_m);
        carry.half_height_m = self.half_height_m;
        carry.q_hold = crate::session::source::JointTargets::from_slice(cx.q_ref_rad);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_early_lift_rises_from_halfway_through_the_closing_to_its_height() {
        let e = EarlyLift {
            height_m: 0.02,
            start_s: 2.0,
            end_s: 3.0,
        };
        assert_eq!(e.at(1.0), 0.0);
        assert_eq!(e.at(2.0), 0.0);
        assert!((e.at(2.5) - 0.01).abs() < 1e-12);
        assert_eq!(e.at(3.0), 0.02);
        assert_eq!(e.at(9.0), 0.02);
        assert_eq!(EarlyLift::default().at(9.0), 0.0);
    }
}
