//! The calibrated contact channel's geometry (paper Eqs. 2–3): fingertip
//! force from joint torque, and the load descriptors c, ρ, ℓ.

use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};

/// Most sweeps of the 3 × 3 eigen-solver (it converges in a handful; the cap
/// keeps a pathological matrix from holding the tick).
const EIGEN_MAX_SWEEPS: usize = 64;

/// ε of s = Σ|τ_j| + ε and ρ = s² / (Σ τ_j² + ε), N·m (and N²·m²): small
/// against any real load (calibrated torques resolve ~1e-3 N·m), large
/// enough that an unloaded finger gives finite descriptors.
pub const DESCRIPTOR_EPSILON_NM: f64 = 1e-9;

/// A direction whose singular value of J is below this fraction of the
/// largest is left out of the tip force: the joints barely sense a force
/// along it (a nearly straight finger's own axis), so a torque error comes
/// out there amplified — 5 mN·m of G_h error on a singular direction of
/// ≈ 3 mm reads ≈ 1.5 N, the Wuji ring finger's phantom in free air. A real
/// push along that axis reads as its part in the sensed directions.
pub const SINGULAR_CUTOFF: f64 = 0.1;

/// Most joints one finger may have.
pub const MAX_FINGER_JOINTS: usize = 8;

/// A finger's translational Jacobian at its tip (root frame, 3 × n_j, n_j
/// columns used), on the stack.
pub type FingerJacobian = SMatrix<f64, 3, MAX_FINGER_JOINTS>;

/// Net fingertip force, N, root frame: the least-squares inverse of τ = Jᵀ F.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TipForce {
    pub force_n: Vector3<f64>,
    /// J lost row rank, or has a direction under [`SINGULAR_CUTOFF`]: the
    /// force is the least-squares one within the directions it senses.
    pub rank_deficient: bool,
}

/// f = (J Jᵀ)⁻¹ J τ (paper Eq. 2), restricted to the directions J senses:
/// with J Jᵀ = Σ λ_k v_k v_kᵀ, f = Σ v_k (v_kᵀ J τ) / λ_k over the λ_k ≥
/// [`SINGULAR_CUTOFF`]² λ_max, flagged when any is left out (a finger with
/// fewer than three joints, or a nearly singular pose). Never NaN for
/// finite input.
pub fn fingertip_force(jac: &FingerJacobian, n_joints: usize, tau_nm: &[f64]) -> TipForce {
    let mut jjt = Matrix3::zeros();
    let mut jt = Vector3::zeros();
    for i in 0..n_joints.min(MAX_FINGER_JOINTS).min(tau_nm.len()) {
        let c = jac.fixed_view::<3, 1>(0, i).into_owned();
        jjt += c * c.transpose();
        jt += c * tau_nm[i];
    }
    let none = TipForce {
        force_n: Vector3::zeros(),
        rank_deficient: true,
    };
    if !(jjt.iter().all(|v| v.is_finite()) && jt.iter().all(|v| v.is_finite())) {
        return none;
    }
    let Some(eig) = SymmetricEigen::try_new(jjt, f64::EPSILON, EIGEN_MAX_SWEEPS) else {
        return none;
    };
    let hi = eig.eigenvalues.max();
    if !(hi > 0.0 && hi.is_finite()) {
        return none;
    }
    let floor = SINGULAR_CUTOFF * SINGULAR_CUTOFF * hi;
    let mut force_n = Vector3::zeros();
    let mut rank_deficient = false;
    for k in 0..3 {
        let lambda = eig.eigenvalues[k];
        if lambda > 0.0 && lambda >= floor {
            let v = eig.eigenvectors.column(k).into_owned();
            force_n += v * (v.dot(&jt) / lambda);
        } else {
            rank_deficient = true;
        }
    }
    if !force_n.iter().all(|v| v.is_finite()) {
        return none;
    }
    TipForce {
        force_n,
        rank_deficient,
    }
}

/// Load descriptors of one finger (paper Eq. 3).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Descriptors {
    /// Distal centroid: Σ j |τ_j| / s, joints numbered 1..n_j proximal → distal.
    pub c: f64,
    /// Participation ratio s² / (Σ τ_j² + ε) ∈ [1, n_j].
    pub rho: f64,
    /// Lateral share |τ_lat| / s (0 for a finger without an abduction joint).
    pub lateral: f64,
}

/// Descriptors from a finger's joint torques in chain order; `lateral` is
/// the index of its abduction joint, if it has one.
pub fn descriptors(tau_nm: &[f64], lateral: Option<usize>) -> Descriptors {
    let s: f64 = tau_nm.iter().map(|t| t.abs()).sum::<f64>() + DESCRIPTOR_EPSILON_NM;
    let weighted: f64 = tau_nm
        .iter()
        .enumerate()
        .map(|(j, t)| (j + 1) as f64 * t.abs())
        .sum();
    let squares: f64 = tau_nm.iter().map(|t| t * t).sum();
    Descriptors {
        c: weighted / s,
        rho: s * s / (squares + DESCRIPTOR_EPSILON_NM),
        lateral: lateral
            .and_then(|i| tau_nm.get(i))
            .map_or(0.0, |t| t.abs() / s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_tip_force_through_tau_equals_jt_f() {
        let mut j = FingerJacobian::zeros();
        j.set_column(0, &Vector3::new(0.05, 0.0, 0.01));
        j.set_column(1, &Vector3::new(0.0, 0.04, 0.0));
        j.set_column(2, &Vector3::new(0.03, 0.0, -0.02));
        j.set_column(3, &Vector3::new(0.01, 0.005, -0.01));
        let f = Vector3::new(1.0, -2.0, 0.5);
        let tau: Vec<f64> = (0..4).map(|i| j.column(i).dot(&f)).collect();
        let got = fingertip_force(&j, 4, &tau);
        assert!(!got.rank_deficient);
        assert!((got.force_n - f).norm() < 1e-9, "{}", got.force_n);
    }

    #[test]
    fn rank_loss_is_flagged_and_never_nan() {
        // One column: rank 1.
        let mut j = FingerJacobian::zeros();
        j.set_column(0, &Vector3::new(0.0, 0.0, 0.05));
        let got = fingertip_force(&j, 1, &[0.1]);
        assert!(got.rank_deficient);
        assert!(got.force_n.iter().all(|v| v.is_finite()));
        // Minimum-norm solution: along the column, magnitude τ/|J|.
        assert!((got.force_n.z - 2.0).abs() < 1e-3, "{}", got.force_n);
        // All zero.
        let got = fingertip_force(&FingerJacobian::zeros(), 4, &[0.0; 4]);
        assert!(got.rank_deficient && got.force_n == Vector3::zeros());
    }

    /// A nearly straight finger (flexion columns along x, their axial parts
    /// 1 mm): a torque error on one joint reads as a force of τ/|J| across
    /// the finger, not as a push along its axis hundreds of times larger.
    #[test]
    fn a_direction_the_joints_barely_sense_is_left_out() {
        let mut j = FingerJacobian::zeros();
        j.set_column(0, &Vector3::new(0.09, 0.0, 0.001));
        j.set_column(1, &Vector3::new(0.0, 0.09, 0.0));
        j.set_column(2, &Vector3::new(0.05, 0.0, -0.001));
        j.set_column(3, &Vector3::new(0.025, 0.0, 0.0));
        let got = fingertip_force(&j, 4, &[0.005, 0.0, 0.0, 0.0]);
        assert!(got.rank_deficient);
        assert!(got.force_n.norm() < 0.1, "{}", got.force_n);
        assert!(got.force_n.z.abs() < 0.01, "{}", got.force_n);
        // A real force across the finger is still recovered (to the small
        // part of it along the weak direction, which is left out).
        let f = Vector3::new(1.5, -0.5, 0.0);
        let tau: Vec<f64> = (0..4).map(|i| j.column(i).dot(&f)).collect();
        let got = fingertip_force(&j, 4, &tau);
        assert!((got.force_n - f).norm() < 0.01, "{}", got.force_n);
    }

    #[test]
    fn descriptor_ranges() {
        let d = descriptors(&[0.0, 0.0, 0.0, 0.0], Some(1));
        assert!(d.c.is_finite() && d.rho.is_finite());
        let d = descriptors(&[0.2, 0.0, 0.0, 0.0], Some(1));
        assert!((d.c - 1.0).abs() < 1e-4 && (d.rho - 1.0).abs() < 1e-4 && d.lateral == 0.0);
        let d = descriptors(&[0.1, -0.1, 0.1, 0.1], Some(1));
        assert!((d.rho - 4.0).abs() < 1e-3 && (d.lateral - 0.25).abs() < 1e-4);
    }
}
