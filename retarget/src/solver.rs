//! R_h, paper Eq. 1: glove keypoints → joint positions of any hand.
//!
//! Per finger i: α_i L_tip,i + (1 − α_i) L_full,i, plus λ‖q − q_prev‖².
//! - L_tip: Huber error on the tip position and on the tip pointing direction
//!   (DIP → TIP unit vector, scaled by [`RetargetConfig::direction_length_m`]
//!   so it is comparable with a position error);
//! - L_full: Huber error on the PIP, DIP and TIP positions;
//! - α_i ∈ [0, α_max] rises smoothly (smoothstep) as the human thumb-tip to
//!   finger-tip distance falls from `pinch_far_m` to `pinch_near_m`; the
//!   thumb takes the α of its closest finger.
//!
//! Weighted as `tip_weight` · tip + (1 − α) `joint_weight` · (PIP, DIP) +
//! (α + (1 − α) `direction_weight`) · direction: position and direction
//! trade on a finger whose proportions are not the human's, and the weights
//! choose the point on that frontier. Real input adds three things
//! ([`robust`]): a pinch-gap term (DexPilot's) where the human's thumb–finger
//! gap is under `pinch_gap_m`, a second start for a finger left far off (a
//! local minimum, a thumb on the wrong side of the palm, a finger stuck at a
//! limit), and a bone-length outlier gate in front of the keypoint filter.
//!
//! Targets are the human keypoints times the hand's human-to-robot scale and
//! the operator's scale, in the wrist frame; robot points are expressed in
//! the same frame through [`Hand::wrist_from_root`].
//!
//! The objective separates by finger (each independent dof moves one finger),
//! so the solver runs one small projected Levenberg–Marquardt problem per
//! finger on Huber-reweighted residuals (IRLS), box-constrained by the
//! effective joint limits, warm-started from q_prev, with a hard iteration and
//! time budget. Nothing allocates per frame.

use std::time::{Duration, Instant};

use nalgebra::{Matrix3, Matrix3xX, Vector3};

use crate::error::{Error, Result};
use crate::filter::{OneEuro, OneEuroConfig, OutlierGate};
use crate::fingers::{Hand, MAX_FINGER_DOFS};
use crate::human;
use crate::keypoints::{FingerName, Keypoints, Rejection, finger_keypoints, validate};
use crate::kinematics::LinkPoses;

mod lm;
mod robust;

use lm::{huber, smoothstep};
use robust::{PinchTarget, RestartState, Stop};

/// Parameters of the objective and the solver.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RetargetConfig {
    /// Huber threshold on the tip and direction residuals' norm, metres.
    pub huber_delta_m: f64,
    /// Huber threshold on the PIP and DIP residuals, metres. Smaller than the
    /// tip's: where a robot's phalanx proportions differ from the human's,
    /// the inner joints cannot all match, and beyond this they pull linearly
    /// rather than quadratically against the tip.
    pub huber_delta_joint_m: f64,
    /// Length that turns a unit-direction error into metres.
    pub direction_length_m: f64,
    /// λ of λ‖q − q_prev‖², per rad².
    pub smoothing: f64,
    pub pinch_near_m: f64,
    pub pinch_far_m: f64,
    pub alpha_max: f64,
    pub max_iterations: usize,
    pub time_budget_us: u64,
    /// Stop a finger when its objective falls by less than this fraction.
    pub relative_tolerance: f64,
    /// One Euro filter on the incoming keypoints; `None` uses them raw.
    pub filter: Option<OneEuroConfig>,
    /// Weight of the tip-position residual.
    pub tip_weight: f64,
    /// Weight of the tip-direction residual outside pinches (inside one it
    /// rises toward 1 with α).
    pub direction_weight: f64,
    /// Weight of the PIP and DIP residuals, times (1 − α).
    pub joint_weight: f64,
    /// Pinch-gap term: the robot's thumb–finger tip vector is pulled onto
    /// the scaled human one where the human gap is under `pinch_gap_m`,
    /// fully from `pinch_gap_full_m` down. 0 turns it off.
    pub pinch_gap_weight: f64,
    pub pinch_gap_m: f64,
    pub pinch_gap_full_m: f64,
    /// A finger whose tip is further than this from its target after the
    /// solve (robot metres; half of it where a joint sits at a limit), or a
    /// thumb on the other side of the palm from the human's, is solved again
    /// from other starts and the best kept. 0 turns restarts off.
    pub restart_error_m: f64,
    /// Hold single keypoints whose bones jump in length (detector outliers)
    /// before the filter.
    pub outlier_gate: bool,
}

impl Default for RetargetConfig {
    fn default() -> Self {
        Self {
            huber_delta_m: 0.01,
            huber_delta_joint_m: 0.004,
            direction_length_m: 0.03,
            smoothing: 3e-5,
            pinch_near_m: 0.015,
            pinch_far_m: 0.045,
            alpha_max: 0.7,
            max_iterations: 30,
            time_budget_us: 400,
            relative_tolerance: 1e-7,
            filter: Some(OneEuroConfig::default()),
            // The point of the position–direction frontier nearest the
            // issue-30 targets on detector-style adult hands (tuning seeds;
            // docs/retarget_frontier.png).
            tip_weight: 1.0,
            direction_weight: 0.1,
            joint_weight: 0.0,
            pinch_gap_weight: 2.0,
            pinch_gap_m: 0.030,
            pinch_gap_full_m: 0.015,
            restart_error_m: 0.03,
            outlier_gate: true,
        }
    }
}

/// How one frame went.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SolveReport {
    /// Largest iteration count over the fingers.
    pub iterations: usize,
    /// Every finger met the tolerance before the budget ran out.
    pub converged: bool,
    pub objective: f64,
    pub solve_time_us: f64,
    /// α per finger slot (thumb … pinky), 0 for absent fingers.
    pub alpha: [f64; 5],
}

/// The result of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outcome {
    Solved(SolveReport),
    /// The frame was not used; the previous solution is held.
    Rejected(Rejection),
}

struct FingerWork {
    slot: usize,
    dofs: [usize; MAX_FINGER_DOFS],
    n: usize,
    tip_link: usize,
    tip_in_link: Vector3<f64>,
    dip_link: usize,
    pip_link: usize,
    /// Human keypoint indices: PIP, DIP, TIP (thumb: MCP, IP, TIP).
    human: [usize; 3],
    mu: f64,
    done: bool,
}

/// The retargeter for one hand. Holds q_prev and every buffer it needs.
pub struct Retargeter {
    hand: Hand,
    config: RetargetConfig,
    operator_scale: f64,
    q: Vec<f64>,
    q_prev: Vec<f64>,
    q_trial: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    poses: LinkPoses,
    jac: [Matrix3xX<f64>; 3],
    fingers: Vec<FingerWork>,
    wrist_from_root: Matrix3<f64>,
    filter: Option<OneEuro>,
    gate: Option<OutlierGate>,
    filtered: Keypoints,
    rejected: u64,
    /// Pinch-gap targets of the current sweep, by finger slot.
    pinch: [PinchTarget; 5],
    restart: RestartState,
    q_seed: Vec<f64>,
    q_seed_anchor: Vec<f64>,
}

impl std::fmt::Debug for Retargeter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Retargeter")
            .field("hand", &self.hand.model.name)
            .field("operator_scale", &self.operator_scale)
            .finish()
    }
}

/// Targets of one finger in the robot's wrist frame.
#[derive(Clone, Copy, Debug)]
struct Targets {
    pip: Vector3<f64>,
    dip: Vector3<f64>,
    tip: Vector3<f64>,
    dir: Vector3<f64>,
    alpha: f64,
    pinch: PinchTarget,
}

impl Retargeter {
    pub fn new(hand: Hand, config: RetargetConfig) -> Result<Self> {
        let n = hand.model.dof_count();
        let mut fingers = Vec::new();
        let mut owner = vec![None; n];
        for f in &hand.fingers {
            if f.dofs.len() > MAX_FINGER_DOFS {
                return Err(Error::Invalid {
                    at: hand.model.at(),
                    element: "finger",
                    name: f.name.as_str().into(),
                    reason: format!(
                        "{} dofs; at most {MAX_FINGER_DOFS} are supported",
                        f.dofs.len()
                    ),
                });
            }
            let mut dofs = [0; MAX_FINGER_DOFS];
            for (i, &d) in f.dofs.iter().enumerate() {
                if let Some(other) = owner[d] {
                    return Err(Error::Invalid {
                        at: hand.model.at(),
                        element: "finger",
                        name: f.name.as_str().into(),
                        reason: format!(
                            "shares dof '{}' with the {other} finger",
                            hand.model.dofs[d].name
                        ),
                    });
                }
                owner[d] = Some(f.name.as_str());
                dofs[i] = d;
            }
            let k = finger_keypoints(f.name);
            fingers.push(FingerWork {
                slot: f.name.index(),
                dofs,
                n: f.dofs.len(),
                tip_link: f.tip_link,
                tip_in_link: Vector3::from(f.tip_in_link),
                dip_link: f.dip_link,
                pip_link: f.pip_link,
                human: [k[1], k[2], k[3]],
                mu: 1e-3,
                done: false,
            });
        }
        let q = hand.model.rest_configuration();
        let n = q.len();
        let lower: Vec<f64> = hand.model.dof_lower().collect();
        let upper: Vec<f64> = hand.model.dof_upper().collect();
        let poses = LinkPoses::new(&hand.model);
        let jac = [
            Matrix3xX::zeros(n),
            Matrix3xX::zeros(n),
            Matrix3xX::zeros(n),
        ];
        let wrist_from_root = hand.wrist_from_root.rotation;
        Ok(Self {
            q_trial: q.clone(),
            q_prev: q.clone(),
            q,
            lower,
            upper,
            poses,
            jac,
            fingers,
            wrist_from_root,
            hand,
            filter: config.filter.map(OneEuro::new),
            gate: config.outlier_gate.then(OutlierGate::default),
            filtered: [Vector3::zeros(); crate::keypoints::N_KEYPOINTS],
            config,
            operator_scale: 1.0,
            rejected: 0,
            pinch: [PinchTarget::default(); 5],
            restart: RestartState::default(),
            q_seed: vec![0.0; n],
            q_seed_anchor: vec![0.0; n],
        })
    }

    pub fn hand(&self) -> &Hand {
        &self.hand
    }

    pub fn config(&self) -> &RetargetConfig {
        &self.config
    }

    pub fn config_mut(&mut self) -> &mut RetargetConfig {
        &mut self.config
    }

    /// The current solution (independent dofs), always inside the limits.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Sets q_prev (clamped into the limits).
    pub fn set_q(&mut self, q: &[f64]) -> Result<()> {
        self.hand.model.check_dofs(q)?;
        self.q.copy_from_slice(q);
        self.hand.model.clamp_to_limits(&mut self.q);
        Ok(())
    }

    /// Restarts tried (finger-frames found far off) and those that found a
    /// better minimum, over this retargeter's life.
    pub fn restarts_tried_improved(&self) -> (u64, u64) {
        (self.restart.tried, self.restart.improved)
    }

    pub fn rejected_frames(&self) -> u64 {
        self.rejected
    }

    pub fn operator_scale(&self) -> f64 {
        self.operator_scale
    }

    /// Sets the operator scale (a recorded calibration); refused unless it
    /// is finite and within [0.5, 2].
    pub fn set_operator_scale(&mut self, scale: f64) -> std::result::Result<(), Rejection> {
        if !(scale.is_finite() && (0.5..=2.0).contains(&scale)) {
            return Err(Rejection::BoneLength);
        }
        self.operator_scale = scale;
        Ok(())
    }

    /// Total scale applied to human keypoints.
    pub fn scale(&self) -> f64 {
        self.hand.human_to_robot_scale * self.operator_scale
    }

    /// Per-operator calibration from an open-hand pose: the operator's hand
    /// is scaled to the reference hand the robot scale was computed for.
    /// Returns the operator scale, or why the frame cannot be used.
    pub fn calibrate_open_hand(&mut self, open: &Keypoints) -> std::result::Result<f64, Rejection> {
        validate(open)?;
        let mut ratio = 0.0;
        let mut n = 0.0;
        for f in [
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ] {
            let k = finger_keypoints(f);
            let measured: f64 = (0..3).map(|i| (open[k[i + 1]] - open[k[i]]).norm()).sum();
            if measured > 1e-3 {
                ratio += human::chain_length_m(f) / measured;
                n += 1.0;
            }
        }
        if n == 0.0 {
            return Err(Rejection::BoneLength);
        }
        self.operator_scale = ratio / n;
        Ok(self.operator_scale)
    }

    fn targets(&self, k: &Keypoints, alpha: &[f64; 5], w: &FingerWork) -> Targets {
        self.targets_with(k, alpha, w, self.pinch[w.slot])
    }

    fn targets_with(
        &self,
        k: &Keypoints,
        alpha: &[f64; 5],
        w: &FingerWork,
        pinch: PinchTarget,
    ) -> Targets {
        let s = self.scale();
        let pip = k[w.human[0]] * s;
        let dip = k[w.human[1]] * s;
        let tip = k[w.human[2]] * s;
        let d = tip - dip;
        let dir = if d.norm() > 1e-9 {
            d.normalize()
        } else {
            Vector3::z()
        };
        Targets {
            pip,
            dip,
            tip,
            dir,
            alpha: alpha[w.slot],
            pinch,
        }
    }

    /// α per finger slot from the human pinch distances.
    pub fn pinch_alpha(&self, k: &Keypoints) -> [f64; 5] {
        let c = &self.config;
        let thumb_tip = k[4];
        let mut alpha = [0.0; 5];
        let mut closest = (f64::INFINITY, 0.0);
        for f in 1..5 {
            let d = (k[4 * f + 4] - thumb_tip).norm();
            let span = (c.pinch_far_m - c.pinch_near_m).max(1e-9);
            alpha[f] = c.alpha_max * smoothstep((c.pinch_far_m - d) / span);
            if d < closest.0 {
                closest = (d, alpha[f]);
            }
        }
        alpha[0] = closest.1;
        alpha
    }

    /// Objective of one finger at the poses in `self.poses` and `q`, plus
    /// optionally its gradient and Gauss–Newton Hessian (IRLS weights).
    fn evaluate(
        &mut self,
        fi: usize,
        t: &Targets,
        q: &[f64],
        q_prev: &[f64],
        mut grad_hess: Option<(
            &mut [f64; MAX_FINGER_DOFS],
            &mut [f64; MAX_FINGER_DOFS * MAX_FINGER_DOFS],
        )>,
    ) -> f64 {
        let w = &self.fingers[fi];
        let model = &self.hand.model;
        let delta_tip = self.config.huber_delta_m;
        let delta_joint = self.config.huber_delta_joint_m;
        let wr = self.wrist_from_root;
        let tip_root = self.poses.point_in_root(w.tip_link, &w.tip_in_link);
        let dip_root = self.poses.root_from_link[w.dip_link].translation;
        let pip_root = self.poses.root_from_link[w.pip_link].translation;
        let tip = wr * tip_root;
        let dip = wr * dip_root;
        let pip = wr * pip_root;
        let want_grad = grad_hess.is_some();
        if want_grad {
            model.point_jacobian_root(&self.poses, w.tip_link, &tip_root, &mut self.jac[0]);
            model.point_jacobian_root(&self.poses, w.dip_link, &dip_root, &mut self.jac[1]);
            model.point_jacobian_root(&self.poses, w.pip_link, &pip_root, &mut self.jac[2]);
        }
        let (n, dofs) = (w.n, w.dofs);
        // Finger Jacobian columns in the wrist frame.
        let col = |jac: &Matrix3xX<f64>, i: usize| -> Vector3<f64> { wr * jac.column(dofs[i]) };
        let a = t.alpha;
        let seg = tip - dip;
        let seg_len = seg.norm().max(1e-9);
        let u = seg / seg_len;
        let l_dir = self.config.direction_length_m;
        let c = &self.config;
        // (residual, weight c_b, which: 0 tip, 1 dip, 2 pip, 3 dir, 4 pinch)
        let blocks: [(Vector3<f64>, f64, usize); 5] = [
            (tip - t.tip, c.tip_weight, 0),
            (dip - t.dip, (1.0 - a) * c.joint_weight, 1),
            (pip - t.pip, (1.0 - a) * c.joint_weight, 2),
            ((u - t.dir) * l_dir, a + (1.0 - a) * c.direction_weight, 3),
            (tip - t.pinch.tip, t.pinch.weight, 4),
        ];
        let mut f = 0.0;
        let mut g = [0.0; MAX_FINGER_DOFS];
        let mut h = [0.0; MAX_FINGER_DOFS * MAX_FINGER_DOFS];
        let proj = (Matrix3::identity() - u * u.transpose()) * (l_dir / seg_len);
        for (r, c, which) in blocks {
            if c <= 0.0 {
                continue;
            }
            let delta = if which == 1 || which == 2 {
                delta_joint
            } else {
                delta_tip
            };
            let (rho, weight) = huber(r.norm(), delta);
            f += c * rho;
            if !want_grad {
                continue;
            }
            let mut jcols = [Vector3::zeros(); MAX_FINGER_DOFS];
            for i in 0..n {
                jcols[i] = match which {
                    3 => proj * (col(&self.jac[0], i) - col(&self.jac[1], i)),
                    4 => col(&self.jac[0], i),
                    k => col(&self.jac[k], i),
                };
            }
            let cw = c * weight;
            for i in 0..n {
                g[i] += cw * jcols[i].dot(&r);
                for j in 0..=i {
                    h[i * MAX_FINGER_DOFS + j] += cw * jcols[i].dot(&jcols[j]);
                }
            }
        }
        let lambda = self.config.smoothing;
        for i in 0..n {
            let d = q[dofs[i]] - q_prev[dofs[i]];
            f += lambda * d * d;
            g[i] += 2.0 * lambda * d;
            h[i * MAX_FINGER_DOFS + i] += 2.0 * lambda;
        }
        if let Some((go, ho)) = grad_hess.as_mut() {
            for i in 0..n {
                for j in 0..i {
                    h[j * MAX_FINGER_DOFS + i] = h[i * MAX_FINGER_DOFS + j];
                }
            }
            **go = g;
            **ho = h;
        }
        f
    }

    /// Objective value of the whole hand at `q` for `keypoints` with q_prev
    /// = `q_prev`, without the pinch-gap term (which couples fingers through
    /// the previous sweep's tips); for tests and metrics. Runs FK.
    pub fn objective(&mut self, keypoints: &Keypoints, q: &[f64], q_prev: &[f64]) -> f64 {
        let alpha = self.pinch_alpha(keypoints);
        self.hand.model.forward_unchecked(q, &mut self.poses);
        let mut f = 0.0;
        for fi in 0..self.fingers.len() {
            let t = self.targets_with(keypoints, &alpha, &self.fingers[fi], PinchTarget::default());
            f += self.evaluate(fi, &t, q, q_prev, None);
        }
        f
    }

    /// Gradient of [`Self::objective`] with respect to the independent dofs.
    pub fn gradient(&mut self, keypoints: &Keypoints, q: &[f64], q_prev: &[f64], out: &mut [f64]) {
        let alpha = self.pinch_alpha(keypoints);
        self.hand.model.forward_unchecked(q, &mut self.poses);
        out.fill(0.0);
        for fi in 0..self.fingers.len() {
            let t = self.targets_with(keypoints, &alpha, &self.fingers[fi], PinchTarget::default());
            let mut g = [0.0; MAX_FINGER_DOFS];
            let mut h = [0.0; MAX_FINGER_DOFS * MAX_FINGER_DOFS];
            self.evaluate(fi, &t, q, q_prev, Some((&mut g, &mut h)));
            let w = &self.fingers[fi];
            for i in 0..w.n {
                out[w.dofs[i]] += g[i];
            }
        }
    }

    /// Retargets one frame of keypoints (wrist frame, metres): validates,
    /// filters (if configured), solves. On success the new solution is in
    /// [`Self::q`]; a rejected frame holds it and leaves the filter alone.
    pub fn solve(&mut self, keypoints: &Keypoints) -> Outcome {
        if let Err(r) = validate(keypoints) {
            self.rejected += 1;
            return Outcome::Rejected(r);
        }
        self.filtered = *keypoints;
        if let Some(g) = &mut self.gate {
            g.apply(&mut self.filtered);
        }
        if let Some(f) = &mut self.filter {
            f.apply(&mut self.filtered);
        }
        let budget = Duration::from_micros(self.config.time_budget_us);
        let max_iterations = self.config.max_iterations;
        let k = self.filtered;
        self.solve_with(&k, max_iterations, budget)
    }

    /// The keypoints the last [`Self::solve`] actually used (after the filter).
    pub fn last_input(&self) -> &Keypoints {
        &self.filtered
    }

    /// Solves one frame as given (no filter) with an explicit budget; a
    /// "fully converged" reference solve uses a large one. Eq. 1 first, then
    /// the pinch-gap sweeps and the restarts of [`robust`].
    pub fn solve_with(
        &mut self,
        keypoints: &Keypoints,
        max_iterations: usize,
        budget: Duration,
    ) -> Outcome {
        let start = Instant::now();
        let stop = Stop {
            max_iterations,
            start,
            budget,
        };
        if let Err(r) = validate(keypoints) {
            self.rejected += 1;
            return Outcome::Rejected(r);
        }
        let alpha = self.pinch_alpha(keypoints);
        // Buffers are taken out of self for the solve and put back after,
        // so `evaluate` can borrow self mutably; nothing is allocated.
        let mut q = std::mem::take(&mut self.q);
        let mut q_prev = std::mem::take(&mut self.q_prev);
        let mut trial = std::mem::take(&mut self.q_trial);
        q_prev.copy_from_slice(&q);
        self.pinch = [PinchTarget::default(); 5];
        let all = [true; 5];
        let (mut iterations, mut converged) =
            self.run_lm(keypoints, &alpha, &mut q, &q_prev, &mut trial, all, stop);
        let (it, conv) = self.pinch_sweeps(keypoints, &alpha, &mut q, &q_prev, &mut trial, stop);
        iterations += it;
        converged &= conv;
        self.restarts(keypoints, &alpha, &mut q, &mut trial, stop);
        let f = self.finger_objectives(keypoints, &alpha, &q, &q_prev);
        let objective = f[..self.fingers.len()].iter().sum();
        self.q = q;
        self.q_prev = q_prev;
        self.q_trial = trial;
        Outcome::Solved(SolveReport {
            iterations,
            converged,
            objective,
            solve_time_us: start.elapsed().as_secs_f64() * 1e6,
            alpha,
        })
    }
}
