//! Place: lower the carried object to the goal (its bottom at the target),
//! open the hand part of the way toward its rest pose, retreat back and up
//! opening the rest of the way. Opening waits until the contact channel
//! shows the hand has let go (or a second has passed); done when the end
//! effector is at the retreat pose.

use nalgebra::{Isometry3, Vector3};

use super::{
    Carry, Primitive, Progress, distance_m, interp, min_jerk, root_for_centre, since_s, touching,
};
use crate::session::source::{
    ArmIntent, HandIntent, InputStatus, Intent, JointTargets, PollContext, Source, SourceFault,
};

pub const LOWER_S: f64 = 1.2;
pub const OPEN_S: f64 = 0.6;
/// How far the hand opens toward its rest pose before the retreat (which
/// opens the rest of the way). A power grasp opened in one go pushes the
/// cup it lets go: its thumb, under the cup's bottom, swings out (the
/// inspire pyramid's scene 600: 19 mm). Chosen on scenes 600–639 of
/// 0.3 / 0.5 / 0.7 / 1 and checked on 700–739 (docs/tasks.md).
pub const OPEN_FRACTION: f64 = 0.5;
/// The longest wait for the contact to clear after opening, s.
pub const RELEASE_WAIT_S: f64 = 1.0;
pub const RETREAT_S: f64 = 0.9;
/// The retreat: back along the palm normal and up, m.
pub const RETREAT_BACK_M: f64 = 0.08;
pub const RETREAT_UP_M: f64 = 0.08;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Lower,
    Open,
    Retreat,
}

/// See the module docs.
#[derive(Debug)]
pub struct Place {
    goal_bottom_m: Vector3<f64>,
    tolerance_m: f64,
    q_open: JointTargets,
    stage: Stage,
    stage_t0_ns: Option<u64>,
    from: Isometry3<f64>,
    placed: Isometry3<f64>,
    away: Isometry3<f64>,
    q_hold: JointTargets,
    q: [f64; recorder::record::MAX_DOF],
    progress: Progress,
}

impl Place {
    /// `q_open`: the open hand (its rest pose).
    pub fn new(goal_bottom_m: Vector3<f64>, tolerance_m: f64, q_open: JointTargets) -> Self {
        Self {
            goal_bottom_m,
            tolerance_m,
            q_open,
            stage: Stage::Lower,
            stage_t0_ns: None,
            from: Isometry3::identity(),
            placed: Isometry3::identity(),
            away: Isometry3::identity(),
            q_hold: q_open,
            q: [0.0; recorder::record::MAX_DOF],
            progress: Progress::Running,
        }
    }

    fn next(&mut self, stage: Stage, now_ns: u64) {
        self.stage = stage;
        self.stage_t0_ns = Some(now_ns);
    }
}

/// The retreat from `end`: back along the palm normal (root +x) and up.
pub fn retreat_from(end: &Isometry3<f64>) -> Isometry3<f64> {
    let mut p = *end;
    let palm_normal = end.rotation * Vector3::x();
    p.translation.vector += -RETREAT_BACK_M * palm_normal + Vector3::new(0.0, 0.0, RETREAT_UP_M);
    p
}

impl Source for Place {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        *out = Intent::default();
        let t0 = *self.stage_t0_ns.get_or_insert(cx.now_ns);
        let t = since_s(cx.now_ns, t0);
        let ee = cx.arm.map(|a| a.ee_in_world);
        let n = self
            .q_hold
            .as_slice()
            .len()
            .min(self.q_open.as_slice().len());
        let (arm, open_u) = match self.stage {
            Stage::Lower => {
                let u = min_jerk(t / LOWER_S);
                if t >= LOWER_S
                    && ee.is_some_and(|e| distance_m(&e, &self.placed) <= self.tolerance_m)
                {
                    self.next(Stage::Open, cx.now_ns);
                }
                (interp(&self.from, &self.placed, u), 0.0)
            }
            Stage::Open => {
                let u = min_jerk(t / OPEN_S);
                if t >= OPEN_S && (!touching(cx.contact) || t >= OPEN_S + RELEASE_WAIT_S) {
                    self.next(Stage::Retreat, cx.now_ns);
                }
                (self.placed, OPEN_FRACTION * u)
            }
            Stage::Retreat => {
                if t >= RETREAT_S
                    && ee.is_some_and(|e| distance_m(&e, &self.away) <= self.tolerance_m)
                {
                    self.progress = Progress::Done("placed, released, retreated");
                }
                let u = min_jerk(t / RETREAT_S);
                (
                    interp(&self.placed, &self.away, u),
                    OPEN_FRACTION + (1.0 - OPEN_FRACTION) * u,
                )
            }
        };
        let (hold, open) = (self.q_hold.as_slice(), self.q_open.as_slice());
        for j in 0..n {
            self.q[j] = hold[j] + open_u * (open[j] - hold[j]);
        }
        out.hand = JointTargets::from_slice(&self.q[..n]).map(HandIntent::Joints);
        out.arm = Some(if cx.estop {
            ArmIntent::Hold
        } else {
            ArmIntent::EePose(arm)
        });
        out.clutch = cx.clutch_key;
        status.glove.sample(cx.now_ns);
        status.tracker.sample(cx.now_ns);
        Ok(())
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "place".to_owned()));
    }
}

impl Primitive for Place {
    fn name(&self) -> &'static str {
        "place"
    }

    fn start(&mut self, cx: &PollContext<'_>, carry: &Carry) {
        self.stage = Stage::Lower;
        self.stage_t0_ns = None;
        self.progress = Progress::Running;
        self.from = cx.arm.map_or(Isometry3::identity(), |a| a.ee_in_world);
        let centre = self.goal_bottom_m + Vector3::new(0.0, 0.0, carry.half_height_m);
        self.placed = root_for_centre(&self.from, &carry.object_in_root_m, &centre);
        self.away = retreat_from(&self.placed);
        self.q_hold = carry
            .q_hold
            .or_else(|| JointTargets::from_slice(cx.q_ref_rad))
            .unwrap_or(self.q_open);
    }

    fn progress(&self) -> Progress {
        self.progress
    }

    fn carry(&self, _cx: &PollContext<'_>, carry: &mut Carry) {
        carry.q_hold = Some(self.q_open);
    }

    fn target(&self) -> Option<Isometry3<f64>> {
        Some(match self.stage {
            Stage::Lower | Stage::Open => self.placed,
            Stage::Retreat => self.away,
        })
    }
}
