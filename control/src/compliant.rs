//! The compliant one-sided controller (paper Eqs. 4–5), per joint, with q
//! increasing toward closing:
//!
//! e = |τ| − τ_des; I ← clip(I + e Δt, 0, o_max/k_i);
//! r = k_p max(e, 0) + k_i I + k_d ė; q_cmd = q_ref − clip(r, 0, o_max).
//!
//! It can only open, never closes past q_ref, stays within o_max of q_ref
//! (o_max + b with the reference band below) and settles where |τ| = τ_des.
//!
//! Lateral (abduction) joints have no "opening" direction: a sideways load
//! pushes them either way. A joint marked lateral ([`CompliantController::
//! set_lateral`]) retreats away from its load: the retreat takes the sign of
//! τ when the controller engages (τ > 0, the servo pushing toward +q, moves
//! it toward −q; τ < 0 toward +q) and keeps it until the retreat has wound
//! back to zero, so a load that flips sign mid-retreat cannot make the
//! joint jump across q_ref. The derivative term acts only while the
//! controller is engaged (e > 0 or I > 0): with it always on, a light load
//! that grows toward τ_des would make the finger retreat before any
//! overshoot, and the paper's property "a lightly loaded grasp is
//! untouched" would not hold.
//!
//! The reference band (ours, not the paper's). Through a stiff contact the
//! operator's jitter is the grip's: the sim glove's 0.5 mm keypoint noise
//! moves a held q_ref by 0.0035–0.005 rad SD, which on the guava is ±25 %
//! of τ_des tick to tick. The integrator cannot follow 20 Hz noise. So while
//! a flexion joint is engaged, its retreat is taken from a held reference
//! q_h that moves only when q_ref leaves ±b of it (b =
//! `reference_band_rad`, 3 SD of that jitter), and q_cmd = min(q_h − r,
//! q_ref): never past q_ref. Once the retreat exceeds b, noise within the
//! band never reaches the grip. A free or lightly loaded joint (not engaged)
//! tracks q_ref exactly. Lateral joints are left as they are.
//!
//! Stability. On a contact of joint-space stiffness k (τ = k (q − q_c)
//! beyond q_c) under a position servo that reaches q_cmd within a tick,
//! while engaged (e > 0) the error obeys
//! e_{t+1} = (1 − a − b) e_t + a e_{t−1}, a = k k_p, b = k k_i Δt
//! (k_d = 0). It converges iff a < 1 and b < 2 (1 − a); it shrinks every
//! tick without changing sign — no overshoot past τ_des, where the
//! one-sided law would disengage and limit-cycle — when a + b stays well
//! under 1. The condition we hold the gains to, with margin for the lag the
//! servo and G_h add, is k (k_p + k_i Δt) ≤ 0.75 (`CompliantParams::
//! is_stable_on`) at the design stiffness (`DESIGN_STIFFNESS_NM_PER_RAD`,
//! 30 N·m/rad: the simulated finger pad, 1500 N/m, at a finger's joint
//! levers) and the slowest tick the session runs (20 Hz). The error then
//! decays as exp(−k k_i t): settling from a 3× overshoot to ±10 % takes
//! ln 20 / (k k_i) s, within 1 s for k down to a quarter of the design
//! stiffness. The shipped defaults (`assets/control/*.toml`: k_p 0.002,
//! k_i 0.45) give 30 × (0.002 + 0.45 × 0.05) = 0.74 at 20 Hz, 0.33 at 100 Hz,
//! and settle within 1 s for k ≥ 6.7 N·m/rad. The gains shipped before (k_p
//! 0.05, k_i 1.0: a = 1.5) limit-cycled between 0 and ≈ 0.4 N·m at 20 and
//! 50 Hz (`control/tests/compliance.rs` pins both).

use crate::params::CompliantParams;

/// Per-joint state; sized once, no allocation per tick.
#[derive(Clone, Debug)]
pub struct CompliantController {
    params: CompliantParams,
    integrator: Vec<f64>,
    e_prev: Vec<f64>,
    /// Per joint: 0 one-sided (flexion), ±1 a lateral joint's retreat
    /// direction (+1 toward −q), 2 a lateral joint at rest.
    mode: Vec<i8>,
    /// Per joint: the held reference q_h while engaged (the module's docs).
    q_held: Vec<f64>,
    engaged: Vec<bool>,
    primed: bool,
}

const FLEXION: i8 = 0;
const LATERAL_IDLE: i8 = 2;

impl CompliantController {
    pub fn new(n_joints: usize, params: CompliantParams) -> Self {
        Self {
            params,
            integrator: vec![0.0; n_joints],
            e_prev: vec![0.0; n_joints],
            mode: vec![FLEXION; n_joints],
            q_held: vec![0.0; n_joints],
            engaged: vec![false; n_joints],
            primed: false,
        }
    }

    /// Marks joint `j` as lateral (retreats away from its load, either way)
    /// or one-sided (the paper's opening-only retreat).
    pub fn set_lateral(&mut self, j: usize, lateral: bool) {
        if let Some(m) = self.mode.get_mut(j) {
            *m = if lateral { LATERAL_IDLE } else { FLEXION };
        }
    }

    pub fn is_lateral(&self, j: usize) -> bool {
        self.mode.get(j).is_some_and(|&m| m != FLEXION)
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
        self.engaged.fill(false);
        for m in &mut self.mode {
            if *m != FLEXION {
                *m = LATERAL_IDLE;
            }
        }
        self.primed = false;
    }

    /// One step. Writes q_cmd and the retreat r clipped to [0, o_max]
    /// (a lateral joint's q_cmd is q_ref ∓ r, away from its load).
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
            // The reference the retreat is taken from: held within the band
            // while engaged (flexion joints), q_ref otherwise.
            let q_ref = q_ref_rad[j];
            let band = p.reference_band_rad;
            let held = self.mode[j] == FLEXION && engaged && self.engaged[j] && band > 0.0;
            let q_from = if held {
                let h = self.q_held[j];
                let h = if h.is_finite() {
                    h.clamp(q_ref - band, q_ref + band)
                } else {
                    q_ref
                };
                self.q_held[j] = h;
                h
            } else {
                self.q_held[j] = q_ref;
                q_ref
            };
            self.engaged[j] = engaged;
            let sign = match self.mode[j] {
                FLEXION => 1.0,
                m => {
                    let m = if r <= 0.0 {
                        LATERAL_IDLE
                    } else if m == LATERAL_IDLE {
                        if tau_nm[j] < 0.0 { -1 } else { 1 }
                    } else {
                        m
                    };
                    self.mode[j] = m;
                    if m == -1 { -1.0 } else { 1.0 }
                }
            };
            q_cmd_rad[j] = if held {
                (q_from - r).min(q_ref)
            } else {
                q_from - sign * r
            };
        }
        self.primed = true;
    }
}
