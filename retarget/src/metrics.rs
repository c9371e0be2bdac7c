//! Quality and speed of retargeting over a stream of frames: what
//! `dexstudio retarget --metrics` reports and the quality tests assert.

use std::collections::BTreeMap;
use std::time::Duration;

use nalgebra::Vector3;
use serde::Serialize;

use crate::keypoints::{FingerName, Keypoints, finger_keypoints};
use crate::kinematics::LinkPoses;
use crate::solver::{Outcome, Retargeter};

/// A human thumb–finger gap under this counts as a pinch.
pub const PINCH_GAP_M: f64 = 0.030;

/// Median, 99th percentile, maximum and mean of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Stats {
    pub count: usize,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
    pub mean: f64,
}

impl Stats {
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        Self {
            count: v.len(),
            median: at(0.5),
            p99: at(0.99),
            max: v[v.len() - 1],
            mean: v.iter().sum::<f64>() / v.len() as f64,
        }
    }
}

/// The summary of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    pub frames: usize,
    pub rejected_frames: usize,
    pub rejected_reasons: BTreeMap<String, usize>,
    pub solve_time_us: Stats,
    pub iterations: Stats,
    /// Robot wrist→tip vs scaled human wrist→tip, every finger of every frame.
    pub tip_error_mm: Stats,
    /// DIP→TIP direction, robot vs human.
    pub tip_direction_error_deg: Stats,
    /// |robot gap − scaled human gap| where the human gap < 30 mm.
    pub pinch_gap_error_mm: Stats,
    /// Mean ‖q_t − 2 q_{t−1} + q_{t−2}‖ (rad) over solved frames.
    pub smoothness_rad: f64,
    pub joint_limit_violations: usize,
    pub converged_fraction: f64,
    /// Fraction of frames whose objective is within 1 % of a fully converged
    /// solve from the same warm start (`None` unless checked).
    pub within_1pct_of_converged: Option<f64>,
}

/// Collects per-frame measurements.
#[derive(Debug, Default)]
pub struct Accumulator {
    check_convergence: bool,
    frames: usize,
    rejected: BTreeMap<String, usize>,
    solve_us: Vec<f64>,
    iterations: Vec<f64>,
    tip_mm: Vec<f64>,
    dir_deg: Vec<f64>,
    pinch_mm: Vec<f64>,
    jerk: Vec<f64>,
    history: Vec<Vec<f64>>,
    violations: usize,
    converged: usize,
    within: usize,
    checked: usize,
}

impl Accumulator {
    /// With `check_convergence`, every frame is solved a second time to
    /// convergence (from the same warm start) to compare objectives.
    pub fn new(check_convergence: bool) -> Self {
        Self {
            check_convergence,
            ..Self::default()
        }
    }

    /// Solves one frame with `r` and records everything about it.
    pub fn solve(&mut self, r: &mut Retargeter, k: &Keypoints) -> Outcome {
        self.frames += 1;
        let warm = r.q().to_vec();
        let outcome = r.solve(k);
        match outcome {
            Outcome::Rejected(why) => {
                *self.rejected.entry(why.to_string()).or_default() += 1;
            }
            Outcome::Solved(report) => {
                self.solve_us.push(report.solve_time_us);
                self.iterations.push(report.iterations as f64);
                if report.converged {
                    self.converged += 1;
                }
                self.measure(r, k);
                if self.check_convergence {
                    let k = *r.last_input();
                    let k = &k;
                    let solved = r.q().to_vec();
                    let f_budget = r.objective(k, &solved, &warm);
                    // A converged reference from the same warm start.
                    let _ = r.set_q(&warm);
                    let _ = r.solve_with(k, 1000, Duration::from_secs(1));
                    let converged = r.q().to_vec();
                    let f_ref = r.objective(k, &converged, &warm);
                    let _ = r.set_q(&solved);
                    self.checked += 1;
                    if f_budget <= 1.01 * f_ref + 1e-15 {
                        self.within += 1;
                    }
                }
                let q = r.q().to_vec();
                let model = &r.hand().model;
                for (v, d) in q.iter().zip(&model.dofs) {
                    if !(v.is_finite() && *v >= d.lower && *v <= d.upper) {
                        self.violations += 1;
                    }
                }
                if self.history.len() >= 2 {
                    let a = &self.history[self.history.len() - 2];
                    let b = &self.history[self.history.len() - 1];
                    let j: f64 = q
                        .iter()
                        .zip(a.iter().zip(b))
                        .map(|(q2, (q0, q1))| (q2 - 2.0 * q1 + q0).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    self.jerk.push(j);
                }
                self.history.push(q);
                if self.history.len() > 2 {
                    self.history.remove(0);
                }
            }
        }
        outcome
    }

    fn measure(&mut self, r: &Retargeter, k: &Keypoints) {
        let hand = r.hand();
        let m = &hand.model;
        let mut poses = LinkPoses::new(m);
        m.forward_unchecked(r.q(), &mut poses);
        let s = r.scale();
        let w = hand.wrist_from_root.rotation;
        let mut robot_tips = [None; 5];
        for f in &hand.fingers {
            let idx = finger_keypoints(f.name);
            let tip = w * poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
            let dip = w * poses.root_from_link[f.dip_link].translation;
            self.tip_mm.push((tip - k[idx[3]] * s).norm() * 1000.0);
            let d_h = k[idx[3]] - k[idx[2]];
            let d_r = tip - dip;
            if d_h.norm() > 1e-9 && d_r.norm() > 1e-9 {
                let c = d_h.normalize().dot(&d_r.normalize()).clamp(-1.0, 1.0);
                self.dir_deg.push(c.acos().to_degrees());
            }
            robot_tips[f.name.index()] = Some(tip);
        }
        let Some(thumb) = robot_tips[FingerName::Thumb.index()] else {
            return;
        };
        for f in [
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ] {
            let Some(tip) = robot_tips[f.index()] else {
                continue;
            };
            let human_gap = (k[finger_keypoints(f)[3]] - k[4]).norm();
            if human_gap < PINCH_GAP_M {
                let robot_gap = (tip - thumb).norm();
                self.pinch_mm
                    .push((robot_gap - human_gap * s).abs() * 1000.0);
            }
        }
    }

    pub fn finish(&self) -> Summary {
        let solved = self.solve_us.len();
        Summary {
            frames: self.frames,
            rejected_frames: self.rejected.values().sum(),
            rejected_reasons: self.rejected.clone(),
            solve_time_us: Stats::of(&self.solve_us),
            iterations: Stats::of(&self.iterations),
            tip_error_mm: Stats::of(&self.tip_mm),
            tip_direction_error_deg: Stats::of(&self.dir_deg),
            pinch_gap_error_mm: Stats::of(&self.pinch_mm),
            smoothness_rad: if self.jerk.is_empty() {
                0.0
            } else {
                self.jerk.iter().sum::<f64>() / self.jerk.len() as f64
            },
            joint_limit_violations: self.violations,
            converged_fraction: if solved == 0 {
                0.0
            } else {
                self.converged as f64 / solved as f64
            },
            within_1pct_of_converged: (self.checked > 0)
                .then(|| self.within as f64 / self.checked as f64),
        }
    }
}
