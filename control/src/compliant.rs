//! The compliant one-sided controller (paper Eqs. 4–5), per joint, with q
//! increasing toward closing:
//!
//! e = |τ| − τ_des; I ← clip(I + e Δt, 0, o_max/k_i);
//! r = k_p max(e, 0) + k_i I + k_d ė; q_cmd = q_ref − clip(r, 0, o_max).
//!
//! It can only open, never closes past q_ref, stays within o_max of q_ref
//! and settles where |τ| = τ_des. The derivative term acts only while the
//! controller is engaged (e > 0 or I > 0): with it always on, a light load
//! that grows toward τ_des would make the finger retreat before any
//! overshoot, and the paper's property "a lightly loaded grasp is
//! untouched" would not hold.
//!
//! Stability: on a contact of stiffness k (N·m/rad) with a position servo
//! that reaches q_cmd each tick, the proportional loop gain is k_p k; keep it
//! below 1 (monotone) and certainly below 2, and k_i k Δt small. The defaults
//! (k_p 0.8) suit contacts up to ≈ 1.2 N·m/rad — soft objects and padded
//! fingertips; stiff objects need lower gains.

use crate::params::CompliantParams;

/// Per-joint state; sized once, no allocation per tick.
#[derive(Clone, Debug)]
pub struct CompliantController {
    params: CompliantParams,
    integrator: Vec<f64>,
    e_prev: Vec<f64>,
    primed: bool,
}

impl CompliantController {
    pub fn new(n_joints: usize, params: CompliantParams) -> Self {
        Self {
            params,
            integrator: vec![0.0; n_joints],
            e_prev: vec![0.0; n_joints],
            primed: false,
        }
    }

    pub fn params(&self) -> &CompliantParams {
        &self.params
    }

    pub fn set_params(&mut self, params: CompliantParams) {
        self.params = params;
        let cap = self.integrator_cap();
        for i in &mut self.integrator {
            *i = i.clamp(0.0, cap);
        }
    }

    /// o_max / k_i.
    pub fn integrator_cap(&self) -> f64 {
        self.params.o_max_rad / self.params.ki_rad_per_nm_s
    }

    pub fn integrator(&self) -> &[f64] {
        &self.integrator
    }

    pub fn reset(&mut self) {
        self.integrator.fill(0.0);
        self.e_prev.fill(0.0);
        self.primed = false;
    }

    /// One step. Writes q_cmd and the retreat r clipped to [0, o_max].
    pub fn step(
        &mut self,
        q_ref_rad: &[f64],
        tau_nm: &[f64],
        tau_des_nm: &[f64],
        dt_s: f64,
        q_cmd_rad: &mut [f64],
        retreat_rad: &mut [f64],
    ) {
        let p = self.params;
        let cap = self.integrator_cap();
        let n = self.integrator.len();
        for j in 0..n {
            let e = tau_nm[j].abs() - tau_des_nm[j];
            let i = (self.integrator[j] + e * dt_s).clamp(0.0, cap);
            let de = if self.primed && dt_s > 0.0 {
                (e - self.e_prev[j]) / dt_s
            } else {
                0.0
            };
            let engaged = e > 0.0 || i > 0.0;
            let r = p.kp_rad_per_nm * e.max(0.0)
                + p.ki_rad_per_nm_s * i
                + if engaged { p.kd_rad_s_per_nm * de } else { 0.0 };
            let r = if r.is_finite() {
                r.clamp(0.0, p.o_max_rad)
            } else {
                0.0
            };
            self.integrator[j] = if i.is_finite() { i } else { 0.0 };
            self.e_prev[j] = e;
            retreat_rad[j] = r;
            q_cmd_rad[j] = q_ref_rad[j] - r;
        }
        self.primed = true;
    }
}
