//! The steady-grasp regulator for transport (paper Eq. 9 and App.
//! "Controller parameters"):
//!
//! τ_tgt = min(τ* + k_a ‖a‖, τ_max);
//! q_cmd⁺ = q_g + clip_[0, Δq⁺]((q_cmd − q_g) + κ (τ_tgt − |τ|)).
//!
//! The lower clip never loosens past the grasp pose q_g; Δq⁺ is the crush
//! margin. On a contact of unit stiffness the torque error contracts by
//! (1 − κ) per step.

use crate::params::SteadyGraspParams;

/// The grip target for an arm acceleration ‖a‖ (m/s²), N·m.
pub fn grip_target_nm(p: &SteadyGraspParams, accel_m_s2: f64) -> f64 {
    let a = if accel_m_s2.is_finite() {
        accel_m_s2.abs()
    } else {
        0.0
    };
    (p.tau_star_nm + p.k_a_nm_s2_per_m * a).min(p.tau_max_nm)
}

/// One regulator step for every joint of the grasp.
pub fn step(
    p: &SteadyGraspParams,
    q_grasp_rad: &[f64],
    q_cmd_rad: &mut [f64],
    tau_nm: &[f64],
    accel_m_s2: f64,
) {
    let target = grip_target_nm(p, accel_m_s2);
    for j in 0..q_cmd_rad.len() {
        let offset =
            (q_cmd_rad[j] - q_grasp_rad[j]) + p.kappa_rad_per_nm * (target - tau_nm[j].abs());
        let offset = if offset.is_finite() { offset } else { 0.0 };
        q_cmd_rad[j] = q_grasp_rad[j] + offset.clamp(0.0, p.delta_q_plus_rad);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ControlParams;

    fn params() -> SteadyGraspParams {
        ControlParams::for_family(retarget::HandFamily::Wuji)
            .expect("defaults")
            .steady_grasp
    }

    #[test]
    fn target_rises_with_acceleration_and_is_capped() {
        let p = params();
        assert_eq!(grip_target_nm(&p, 0.0), 0.10);
        assert!((grip_target_nm(&p, 0.4) - 0.12).abs() < 1e-12);
        assert_eq!(grip_target_nm(&p, 50.0), 0.15);
        assert_eq!(grip_target_nm(&p, f64::NAN), 0.10);
    }

    #[test]
    fn error_contracts_by_one_minus_kappa_on_unit_stiffness() {
        // Contact at q_c = q_g with stiffness 1 N·m/rad: τ = q − q_g.
        let mut p = params();
        p.delta_q_plus_rad = 10.0; // stay inside the clip
        let q_g = [0.5];
        let mut q = [0.5];
        let mut prev_err = None;
        for _ in 0..50 {
            let tau = [q[0] - q_g[0]];
            let err = grip_target_nm(&p, 0.0) - tau[0];
            if let Some(prev) = prev_err {
                let ratio: f64 = err / prev;
                assert!((ratio - (1.0 - p.kappa_rad_per_nm)).abs() < 1e-9, "{ratio}");
            }
            prev_err = Some(err);
            step(&p, &q_g, &mut q, &tau, 0.0);
        }
    }

    #[test]
    fn both_clip_bounds_hold() {
        let p = params();
        let q_g = [0.3, 0.3];
        // Huge torque: never loosens past q_g.
        let mut q = [0.32, 0.3];
        step(&p, &q_g, &mut q, &[10.0, 10.0], 0.0);
        assert_eq!(q, q_g);
        // No torque for a long time: never closes past q_g + Δq⁺.
        let mut q = [0.3, 0.3];
        for _ in 0..1000 {
            step(&p, &q_g, &mut q, &[0.0, 0.0], 30.0);
        }
        assert!(
            q.iter()
                .all(|&v| (v - (0.3 + p.delta_q_plus_rad)).abs() < 1e-12)
        );
    }
}
