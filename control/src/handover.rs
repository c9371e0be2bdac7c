//! Handover (paper Eqs. 10–11 and App. "Handover progress ODE").
//!
//! β̇ = K [‖F_Δ‖² − F_d²]₊ (1 − β), β(0) = 0, held at 0 for T_grace after the
//! phase starts; done when β > β* has held for T_d. β drives the finger
//! release q_f = (1 − β) q_g + β q_open and gates a Cartesian admittance
//! M ẍ_e + D ẋ_e = β F_Δ, x_cmd = x_0 + x_e.
//!
//! **q_open** (the open pose the fingers release toward) is defined per joint
//! from the grasp pose and the joint's open limit (q increases toward
//! closing, so the open limit is the lower bound):
//! q_open = q_g − δ (q_g − q_lower), δ = the open-offset fraction (0.6): the
//! fingers open 60 % of the way from the grasp to fully open.
//!
//! β is integrated exactly for an input held constant over each step,
//! β⁺ = 1 − (1 − β) exp(−K [‖F‖² − F_d²]₊ Δt), so it stays in [0, 1] for any
//! step size and matches the paper's closed form under a constant pull.

use nalgebra::Vector3;

use crate::params::HandoverParams;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandoverStep {
    pub beta: f64,
    pub done: bool,
    /// x_e, end-effector offset from the nominal pose, m.
    pub ee_offset_m: Vector3<f64>,
    /// The input was not finite and was treated as no pull.
    pub input_fault: bool,
}

#[derive(Clone, Debug)]
pub struct Handover {
    params: HandoverParams,
    beta: f64,
    elapsed_s: f64,
    above_s: f64,
    done: bool,
    x_e: Vector3<f64>,
    v_e: Vector3<f64>,
}

impl Handover {
    pub fn new(params: HandoverParams) -> Self {
        Self {
            params,
            beta: 0.0,
            elapsed_s: 0.0,
            above_s: 0.0,
            done: false,
            x_e: Vector3::zeros(),
            v_e: Vector3::zeros(),
        }
    }

    /// Starts the phase again (β = 0, grace period restarts).
    pub fn reset(&mut self) {
        *self = Self::new(self.params);
    }

    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// One step with the baseline-corrected wrist force F_Δ (N).
    pub fn step(&mut self, f_delta_n: Vector3<f64>, dt_s: f64) -> HandoverStep {
        let p = self.params;
        let input_fault = !f_delta_n.iter().all(|v| v.is_finite());
        let f = if input_fault {
            Vector3::zeros()
        } else {
            f_delta_n
        };
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let before = self.elapsed_s;
        self.elapsed_s += dt;
        // Only the part of this step after the grace period integrates.
        // (Sub-nanosecond remainders are float error in the summed clock.)
        let active = (self.elapsed_s - before.max(p.grace_s)).clamp(0.0, dt);
        let active = if active < 1e-9 { 0.0 } else { active };
        if !self.done && active > 0.0 {
            let drive = (f.norm_squared() - p.force_deadband_n * p.force_deadband_n).max(0.0);
            self.beta = 1.0 - (1.0 - self.beta) * (-p.gain_per_n2_s * drive * active).exp();
            self.beta = self.beta.clamp(0.0, 1.0);
        }
        if self.beta > p.beta_done {
            self.above_s += dt;
        } else {
            self.above_s = 0.0;
        }
        if self.above_s >= p.debounce_s && self.beta > p.beta_done {
            self.done = true;
        }
        // Admittance, semi-implicit Euler.
        let force = f * self.beta;
        let accel = (force - self.v_e * p.admittance_damping_n_s_per_m) / p.admittance_mass_kg;
        self.v_e += accel * dt;
        self.x_e += self.v_e * dt;
        HandoverStep {
            beta: self.beta,
            done: self.done,
            ee_offset_m: self.x_e,
            input_fault,
        }
    }
}

/// q_open = q_g − δ (q_g − q_lower), per joint.
pub fn open_pose(
    q_grasp_rad: &[f64],
    q_lower_rad: &[f64],
    open_fraction: f64,
    q_open_rad: &mut [f64],
) {
    for j in 0..q_open_rad.len() {
        q_open_rad[j] = q_grasp_rad[j] - open_fraction * (q_grasp_rad[j] - q_lower_rad[j]);
    }
}

/// q_f = (1 − β) q_g + β q_open, per joint.
pub fn release(q_grasp_rad: &[f64], q_open_rad: &[f64], beta: f64, q_rad: &mut [f64]) {
    let b = beta.clamp(0.0, 1.0);
    for j in 0..q_rad.len() {
        q_rad[j] = (1.0 - b) * q_grasp_rad[j] + b * q_open_rad[j];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ControlParams;

    fn params() -> HandoverParams {
        ControlParams::for_family(retarget::HandFamily::Wuji)
            .expect("defaults")
            .handover
    }

    #[test]
    fn constant_pull_matches_the_closed_form() {
        let p = params();
        let mut h = Handover::new(p);
        let f = Vector3::new(0.0, 12.0, 0.0);
        let dt = 0.01;
        let rate = p.gain_per_n2_s * (144.0 - 64.0);
        for k in 1..=300 {
            let s = h.step(f, dt);
            let t = k as f64 * dt;
            let after_grace = (t - p.grace_s).max(0.0);
            let oracle = 1.0 - (-rate * after_grace).exp();
            assert!(
                (s.beta - oracle).abs() < 1e-9,
                "t {t}: {} vs {oracle}",
                s.beta
            );
            if t <= p.grace_s + 1e-12 {
                assert_eq!(s.beta, 0.0);
            }
        }
    }

    #[test]
    fn deadband_debounce_and_termination() {
        let p = params();
        let mut h = Handover::new(p);
        // Below the deadband: nothing, ever.
        for _ in 0..500 {
            assert_eq!(h.step(Vector3::new(7.9, 0.0, 0.0), 0.01).beta, 0.0);
        }
        // A strong pull: β passes β*, and done only after T_d more.
        let mut crossed_at = None;
        for k in 0..2000 {
            let s = h.step(Vector3::new(30.0, 0.0, 0.0), 0.01);
            if s.beta > p.beta_done && crossed_at.is_none() {
                crossed_at = Some(k);
            }
            if s.done {
                let c = crossed_at.expect("crossed first");
                let waited = (k - c) as f64 * 0.01;
                assert!(
                    waited + 1e-9 >= p.debounce_s - 0.01 && waited <= p.debounce_s + 0.02,
                    "{waited}"
                );
                return;
            }
        }
        panic!("never terminated");
    }

    #[test]
    fn release_and_open_pose() {
        let q_g = [1.0, 0.5];
        let lower = [0.0, -0.5];
        let mut q_open = [0.0; 2];
        open_pose(&q_g, &lower, 0.6, &mut q_open);
        assert!((q_open[0] - 0.4).abs() < 1e-12 && (q_open[1] - (-0.1)).abs() < 1e-12);
        let mut q = [0.0; 2];
        release(&q_g, &q_open, 0.0, &mut q);
        assert_eq!(q, q_g);
        release(&q_g, &q_open, 1.0, &mut q);
        assert_eq!(q, q_open);
    }

    #[test]
    fn admittance_follows_the_pull_only_as_beta_rises() {
        let mut h = Handover::new(params());
        let f = Vector3::new(0.0, 0.0, 20.0);
        let mut last = h.step(f, 0.01);
        assert_eq!(last.ee_offset_m, Vector3::zeros());
        for _ in 0..300 {
            last = h.step(f, 0.01);
        }
        assert!(last.ee_offset_m.z > 0.01 && last.ee_offset_m.x == 0.0);
        let nan = h.step(Vector3::new(f64::NAN, 0.0, 0.0), 0.01);
        assert!(nan.input_fault && nan.beta.is_finite());
    }
}
