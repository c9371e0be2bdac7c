//! Handover by the β-admittance (paper Eqs. 10–11, `control::handover`):
//! β integrated from the baseline-corrected wrist force F_Δ (deadband,
//! grace period), the fingers released by β from the grasp pose toward
//! q_open, the arm yielding along the pull (x_cmd = x₀ + x_e). Done when β
//! has stayed above β* for T_d, or when the person took the object first:
//! the grasp cleared within [`TAKEN_WINDOW_S`] of a pull — a horizontal
//! one of `taken_pull_n` (a pull under F_d can slide an object out of a
//! light grip) or any above F_d (the fingers β opened let it go). The hand
//! then opens the rest of the way to q_open as the arm retreats, and the
//! phase ends there. A grasp that clears without such a pull is a drop:
//! the phase fails.

use control::handover::{Handover as Progression, open_pose, release};
use control::params::HandoverParams;
use nalgebra::{Isometry3, Translation3, Vector3};

use super::place::{RETREAT_S, retreat_from};
use super::{
    Carry, Debounced, Primitive, Progress, distance_m, grasping, interp, min_jerk, since_s,
};
use crate::session::source::{
    ArmIntent, HandIntent, InputStatus, Intent, JointTargets, PollContext, Source, SourceFault,
};

const MAX: usize = recorder::record::MAX_DOF;

/// See the module docs.
#[derive(Debug)]
pub struct Handover {
    progression: Progression,
    params: HandoverParams,
    q_lower: [f64; MAX],
    q_g: [f64; MAX],
    q_open: [f64; MAX],
    q: [f64; MAX],
    n: usize,
    x0: Isometry3<f64>,
    x_cmd: Isometry3<f64>,
    baseline_n: Option<Vector3<f64>>,
    last_ns: Option<u64>,
    done_at: Option<(u64, Isometry3<f64>)>,
    away: Isometry3<f64>,
    tolerance_m: f64,
    force_n: Vector3<f64>,
    /// The grasp gone from the contact channel (debounced).
    lost: Debounced,
    /// When the wrist last felt a pull (see the module docs; the grace
    /// period included: a person may pull at once), ns.
    last_pull_ns: Option<u64>,
    done_cause: &'static str,
    progress: Progress,
}

/// A grasp that clears this long after the last pull was taken, s (the
/// grasp's debounce and the object's way out of the fingers).
pub const TAKEN_WINDOW_S: f64 = 1.0;

/// The phase's end when β passed β*.
pub const RELEASED: &str = "β above β* for T_d, released, retreated";
/// The phase's end when the person took the object before β did.
pub const TAKEN: &str = "taken: the grasp cleared under a pull, released, retreated";
/// The grasp cleared with no pull: the object fell.
pub const DROPPED: &str = "dropped: the grasp cleared without a pull";

impl Handover {
    /// `q_lower`: the open limit of each independent dof.
    pub fn new(params: HandoverParams, q_lower: &[f64], tolerance_m: f64) -> Self {
        let mut lower = [0.0; MAX];
        let n = q_lower.len().min(MAX);
        lower[..n].copy_from_slice(&q_lower[..n]);
        Self {
            progression: Progression::new(params),
            params,
            q_lower: lower,
            q_g: [0.0; MAX],
            q_open: [0.0; MAX],
            q: [0.0; MAX],
            n,
            x0: Isometry3::identity(),
            x_cmd: Isometry3::identity(),
            baseline_n: None,
            last_ns: None,
            done_at: None,
            away: Isometry3::identity(),
            tolerance_m,
            force_n: Vector3::zeros(),
            lost: Debounced::default(),
            last_pull_ns: None,
            done_cause: RELEASED,
            progress: Progress::Running,
        }
    }

    /// The baseline-corrected wrist force of the last poll, world, N.
    pub fn force_n(&self) -> Vector3<f64> {
        self.force_n
    }
}

impl Source for Handover {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        *out = Intent::default();
        let dt = self.last_ns.map_or(0.0, |t| since_s(cx.now_ns, t));
        self.last_ns = Some(cx.now_ns);
        // F_Δ in the world: the wrist reading turned by the hand's pose,
        // less the reading when the phase began.
        let rot = cx.arm.map(|a| a.ee_in_world.rotation);
        let f_world = match (cx.wrist, rot) {
            (Some(w), Some(r)) => Some(r * w.wrench.force_n),
            _ => None,
        };
        if let Some(f) = f_world {
            let base = *self.baseline_n.get_or_insert(f);
            self.force_n = f - base;
        }
        let n = self.n;
        if let Some((t_done, end)) = self.done_at {
            let t = since_s(cx.now_ns, t_done);
            let u = min_jerk(t / RETREAT_S);
            self.x_cmd = interp(&end, &self.away, u);
            // β stands where the phase ended; the fingers open on from
            // there to q_open over the retreat.
            let beta = self.progression.beta();
            release(
                &self.q_g[..n],
                &self.q_open[..n],
                beta + u * (1.0 - beta),
                &mut self.q[..n],
            );
            if t >= RETREAT_S
                && cx
                    .arm
                    .is_some_and(|a| distance_m(&a.ee_in_world, &self.away) <= self.tolerance_m)
            {
                self.progress = Progress::Done(self.done_cause);
            }
        } else if self.progress == Progress::Running {
            let step = self.progression.step(self.force_n, dt);
            release(
                &self.q_g[..n],
                &self.q_open[..n],
                step.beta,
                &mut self.q[..n],
            );
            self.x_cmd = Isometry3::from_parts(
                Translation3::from(self.x0.translation.vector + step.ee_offset_m),
                self.x0.rotation,
            );
            let held = grasping(cx.contact);
            self.lost.update(cx.now_ns, !held);
            let pulled = self.force_n.xy().norm() >= self.params.taken_pull_n
                || self.force_n.norm() > self.params.force_deadband_n;
            if pulled && !self.lost.held() {
                self.last_pull_ns = Some(cx.now_ns);
            }
            let taken = self.lost.held()
                && self
                    .last_pull_ns
                    .is_some_and(|t| since_s(cx.now_ns, t) <= TAKEN_WINDOW_S);
            if step.done || taken {
                self.done_cause = if step.done { RELEASED } else { TAKEN };
                self.done_at = Some((cx.now_ns, self.x_cmd));
                self.away = retreat_from(&self.x_cmd);
            } else if self.lost.held() {
                self.progress = Progress::Failed(DROPPED);
            }
        }
        if n > 0 {
            out.hand = JointTargets::from_slice(&self.q[..n]).map(HandIntent::Joints);
        }
        out.arm = Some(if cx.estop {
            ArmIntent::Hold
        } else {
            ArmIntent::EePose(self.x_cmd)
        });
        out.clutch = cx.clutch_key;
        status.glove.sample(cx.now_ns);
        status.tracker.sample(cx.now_ns);
        Ok(())
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "β-admittance handover".to_owned()));
    }
}

impl Primitive for Handover {
    fn name(&self) -> &'static str {
        "handover"
    }

    fn start(&mut self, cx: &PollContext<'_>, carry: &Carry) {
        self.progression.reset();
        self.baseline_n = None;
        self.last_ns = None;
        self.done_at = None;
        self.force_n = Vector3::zeros();
        self.lost.reset();
        self.last_pull_ns = None;
        self.done_cause = RELEASED;
        self.progress = Progress::Running;
        self.x0 = cx.arm.map_or(Isometry3::identity(), |a| a.ee_in_world);
        self.x_cmd = self.x0;
        let held = carry.q_hold;
        let q = match &held {
            Some(q) if !q.as_slice().is_empty() => q.as_slice(),
            _ => cx.q_ref_rad,
        };
        let n = q.len().min(self.n);
        self.n = n;
        self.q_g[..n].copy_from_slice(&q[..n]);
        self.q[..n].copy_from_slice(&q[..n]);
        open_pose(
            &self.q_g[..n],
            &self.q_lower[..n],
            self.params.open_fraction,
            &mut self.q_open[..n],
        );
    }

    fn progress(&self) -> Progress {
        self.progress
    }

    fn beta(&self) -> f64 {
        self.progression.beta()
    }

    fn target(&self) -> Option<Isometry3<f64>> {
        Some(self.x_cmd)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::session::stats::DeviceStatus;
    use control::params::ControlParams;
    use control::tick::FingerState;
    use devices::{ArmState, HandState, Wrench, WrenchSample};
    use nalgebra::UnitQuaternion;

    fn params() -> HandoverParams {
        ControlParams::for_family(retarget::HandFamily::Wuji)
            .unwrap()
            .handover
    }

    /// A thumb and an index finger pressing (`true`) or nothing touching.
    fn grasp(held: bool) -> Vec<FingerState> {
        let f = if held { 1.0 } else { 0.0 };
        super::super::tests::contact(&[Vector3::zeros(); 2], f)
    }

    /// `f_world` from 0.6 s on, nothing before.
    fn pull_from_0_6_s(f_world: Vector3<f64>) -> impl Fn(f64) -> Vector3<f64> {
        move |t| if t >= 0.6 { f_world } else { Vector3::zeros() }
    }

    /// Polls the primitive once at `t_ns` with the hand at `ee`, the wrist
    /// reading `force_in_root_n`, the object held.
    fn poll(
        h: &mut Handover,
        t_ns: u64,
        ee: &Isometry3<f64>,
        force_in_root_n: Vector3<f64>,
        q_ref: &[f64],
        start: bool,
    ) -> Intent {
        poll_with(h, t_ns, ee, force_in_root_n, q_ref, start, &grasp(true))
    }

    fn poll_with(
        h: &mut Handover,
        t_ns: u64,
        ee: &Isometry3<f64>,
        force_in_root_n: Vector3<f64>,
        q_ref: &[f64],
        start: bool,
        contact: &[FingerState],
    ) -> Intent {
        let hand = HandState::zeros(q_ref.len());
        let arm = ArmState {
            t_ns,
            ee_in_world: *ee,
            linear_velocity_m_s: Vector3::zeros(),
            angular_velocity_rad_s: Vector3::zeros(),
            target_in_world: *ee,
        };
        let wrist = WrenchSample {
            t_ns,
            wrench: Wrench {
                force_n: force_in_root_n,
                torque_nm: Vector3::zeros(),
            },
        };
        let cx = PollContext {
            arm: Some(&arm),
            q_ref_rad: q_ref,
            q_cmd_rad: q_ref,
            wrist: Some(&wrist),
            contact,
            ..PollContext::idle(t_ns, &hand)
        };
        if start {
            h.start(&cx, &Carry::default());
        }
        let mut st = [
            DeviceStatus::default(),
            DeviceStatus::default(),
            DeviceStatus::default(),
        ];
        let [g, t, p] = &mut st;
        let mut status = InputStatus {
            glove: g,
            tracker: t,
            pedal: p,
        };
        let mut out = Intent::default();
        h.poll(&cx, &mut status, &mut out).unwrap();
        out
    }

    /// Under a constant pull β follows the paper's closed form
    /// β(t) = 1 − exp(−K (‖F_Δ‖² − F_d²)(t − T_grace)) through the primitive:
    /// the wrist reading (hand frame, with the weight it carried as its
    /// baseline) turned into the world, the baseline taken off, the grace
    /// period held; the fingers open by β and the arm yields along the pull.
    #[test]
    fn beta_follows_the_closed_form_under_a_constant_pull() {
        let p = params();
        let q_lower = [0.0, 0.1, -0.2];
        let q_g = [0.9, 1.1, 0.4];
        let mut h = Handover::new(p, &q_lower, 0.03);
        // The hand palm down, fingers forward, turned about z.
        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4)
            * devices::sim::operator::grasp_rotation(0.2);
        let ee = Isometry3::from_parts(Translation3::new(0.05, 0.2, 0.3), rot);
        // What the wrist read as the phase began (the carried object's
        // weight and the hand's), in the hand frame.
        let baseline_world = Vector3::new(0.3, -0.2, -4.0);
        let pull_world = Vector3::new(2.0, 11.0, 3.0);
        let in_root = |f: Vector3<f64>| rot.inverse() * f;
        let dt_ns = 10_000_000_u64;
        let rate =
            p.gain_per_n2_s * (pull_world.norm_squared() - p.force_deadband_n * p.force_deadband_n);
        poll(&mut h, 0, &ee, in_root(baseline_world), &q_g, true);
        let mut done_at = None;
        for k in 1..=600_u64 {
            let t = k as f64 * 1e-2;
            let out = poll(
                &mut h,
                k * dt_ns,
                &ee,
                in_root(baseline_world + pull_world),
                &q_g,
                false,
            );
            let beta = h.beta();
            let oracle = 1.0 - (-rate * (t - p.grace_s).max(0.0)).exp();
            if done_at.is_none() {
                assert!((beta - oracle).abs() < 1e-9, "t {t}: β {beta} vs {oracle}");
            }
            if t <= p.grace_s {
                assert_eq!(beta, 0.0, "integrated in the grace period");
            }
            // The fingers: q_f = (1 − β) q_g + β q_open; on to q_open once
            // done.
            let Some(HandIntent::Joints(q)) = out.hand else {
                panic!("no joint targets")
            };
            let retreating = done_at.is_some_and(|d| t > d + p.debounce_s);
            for ((&got, &g), &lo) in q.as_slice().iter().zip(&q_g).zip(&q_lower) {
                let q_open = g - p.open_fraction * (g - lo);
                if done_at.is_none() {
                    let want = (1.0 - beta) * g + beta * q_open;
                    assert!((got - want).abs() < 1e-12, "t {t}: {got} vs {want}");
                } else if retreating {
                    let left = (1.0 - p.beta_done) * (g - q_open).abs() + 1e-9;
                    assert!((got - q_open).abs() <= left, "t {t}: {got} vs {q_open}");
                }
            }
            // The arm yields along the pull (before the retreat).
            if done_at.is_none()
                && let Some(ArmIntent::EePose(x)) = out.arm
            {
                let moved = x.translation.vector - ee.translation.vector;
                if beta > 0.05 {
                    assert!(moved.normalize().dot(&pull_world.normalize()) > 0.999);
                }
            }
            if h.beta() > p.beta_done && done_at.is_none() {
                done_at = Some(t);
            }
        }
        let crossed = done_at.expect("β passed β*");
        let closed_form = p.grace_s + (1.0 / (1.0 - p.beta_done)).ln() / rate;
        assert!(
            (crossed - closed_form).abs() <= 0.011,
            "{crossed} vs {closed_form}"
        );
    }

    /// Runs a handover in which the wrist feels `pull_world(t)` (on top of
    /// its baseline) and the grasp clears at `clear_s`; returns how it
    /// stands 0.35 s after that and after the retreat, the last finger
    /// targets and β.
    fn clears_under(
        pull_world: impl Fn(f64) -> Vector3<f64>,
        clear_s: f64,
    ) -> (Progress, Progress, Vec<f64>, f64) {
        let p = params();
        let q_lower = [0.0, 0.1];
        let q_g = [0.9, 1.1];
        let mut h = Handover::new(p, &q_lower, 0.03);
        let ee = Isometry3::from_parts(
            Translation3::new(0.0, 0.1, 0.3),
            devices::sim::operator::grasp_rotation(0.0),
        );
        let in_root = |f: Vector3<f64>| ee.rotation.inverse() * f;
        let baseline = Vector3::new(0.0, 0.0, -3.0);
        let dt_ns = 50_000_000_u64;
        poll(&mut h, 0, &ee, in_root(baseline), &q_g, true);
        let mut after_clear = Progress::Running;
        let mut q_last = Vec::new();
        let check_k = ((clear_s + 0.35) / 0.05).round() as u64;
        for k in 1..=200_u64 {
            let t = k as f64 * 0.05;
            let held = t < clear_s;
            // The arm follows its target.
            let at = h.target().expect("a target");
            let f = baseline
                + if held {
                    pull_world(t)
                } else {
                    Vector3::zeros()
                };
            let out = poll_with(
                &mut h,
                k * dt_ns,
                &at,
                in_root(f),
                &q_g,
                false,
                &grasp(held),
            );
            if let Some(HandIntent::Joints(q)) = out.hand {
                q_last = q.as_slice().to_vec();
            }
            if k == check_k {
                after_clear = h.progress();
            }
            if h.progress() != Progress::Running && k >= check_k {
                break;
            }
        }
        (after_clear, h.progress(), q_last, h.beta())
    }

    fn q_open() -> Vec<f64> {
        let p = params();
        [(0.9, 0.0), (1.1, 0.1)]
            .iter()
            .map(|(g, lo)| g - p.open_fraction * (g - lo))
            .collect()
    }

    /// A pull under F_d that slides the object out of the grip: β stays 0,
    /// yet the person has it: the hand opens to q_open as it retreats, the
    /// phase done as taken.
    #[test]
    fn a_grasp_that_clears_under_a_pull_was_taken() {
        let p = params();
        let pull = pull_from_0_6_s(Vector3::new(0.5, 4.0, 0.3));
        let (after_clear, end, q, beta) = clears_under(pull, 1.2);
        assert_eq!(beta, 0.0, "4 N is under F_d = {} N", p.force_deadband_n);
        assert_eq!(after_clear, Progress::Running, "retreating");
        assert_eq!(end, Progress::Done(TAKEN));
        for (got, want) in q.iter().zip(q_open()) {
            assert!((got - want).abs() < 1e-9, "the fingers at q_open: {q:?}");
        }
    }

    /// A pull above F_d straight up: β opens the fingers and the grasp
    /// clears before β reaches β*: taken, not dropped.
    #[test]
    fn a_grasp_that_beta_opened_under_a_vertical_pull_was_taken() {
        let p = params();
        let pull = pull_from_0_6_s(Vector3::new(0.0, 0.0, 12.0));
        let (_, end, _, beta) = clears_under(pull, 1.6);
        assert!(beta > 0.0 && beta < p.beta_done, "β {beta}");
        assert_eq!(end, Progress::Done(TAKEN));
    }

    /// The grasp clears with only the weight leaving the wrist (vertical):
    /// a drop, not a handover; and so does one that clears long after a
    /// passing bump.
    #[test]
    fn a_grasp_that_clears_without_a_pull_is_a_drop() {
        let (after_clear, end, _, _) = clears_under(|_| Vector3::zeros(), 1.2);
        assert_eq!(after_clear, Progress::Failed(DROPPED));
        assert_eq!(end, Progress::Failed(DROPPED));
        let bump = |t: f64| {
            if (0.6..0.7).contains(&t) {
                Vector3::new(3.0, 0.0, 0.0)
            } else {
                Vector3::zeros()
            }
        };
        let (_, end, _, _) = clears_under(bump, 0.7 + TAKEN_WINDOW_S + 0.5);
        assert_eq!(end, Progress::Failed(DROPPED));
    }
}
