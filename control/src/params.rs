//! Typed controller parameters, loaded from TOML and validated once.
//! Defaults per hand family live in `assets/control/` (paper Table S4 for the
//! steady grasp and handover).

use serde::{Deserialize, Serialize};

use retarget::HandFamily;

use crate::error::{Error, Result};

/// The compliant one-sided controller (paper Eqs. 4–5).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CompliantParams {
    /// |f_d|, newtons, along each fingertip's closing direction.
    pub force_target_n: f64,
    pub kp_rad_per_nm: f64,
    pub ki_rad_per_nm_s: f64,
    pub kd_rad_s_per_nm: f64,
    pub o_max_rad: f64,
    /// A loaded joint's reference band (ours, not the paper's; see
    /// `compliant.rs`): while the controller regulates a flexion joint's
    /// load, the reference its retreat is taken from moves only when the
    /// operator's q_ref leaves ± this much of it. 0 turns it off.
    #[serde(default)]
    pub reference_band_rad: f64,
}

/// The steady-grasp regulator (paper Eq. 9 and App. "Controller parameters").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteadyGraspParams {
    pub tau_star_nm: f64,
    pub tau_max_nm: f64,
    pub k_a_nm_s2_per_m: f64,
    pub kappa_rad_per_nm: f64,
    pub delta_q_plus_rad: f64,
}

/// Handover (paper Eqs. 10–11).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandoverParams {
    /// K, (N² s)⁻¹.
    pub gain_per_n2_s: f64,
    /// F_d, N.
    pub force_deadband_n: f64,
    /// β*.
    pub beta_done: f64,
    /// T_d, s.
    pub debounce_s: f64,
    /// T_grace, s.
    pub grace_s: f64,
    /// δ: q_open = q_g − δ (q_g − q_lower).
    pub open_fraction: f64,
    pub admittance_mass_kg: f64,
    pub admittance_damping_n_s_per_m: f64,
    /// Not in the paper: the handover also ends when the hand's grasp
    /// clears (the contact channel, debounced) within a second of the wrist
    /// feeling a horizontal pull of at least this (or any above F_d) — the
    /// person took the object before β reached β* (a pull under F_d can
    /// slide it out of the grip). Horizontal, so that a dropped object's
    /// weight leaving the wrist (vertical) does not read as a pull. N.
    pub taken_pull_n: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlParams {
    pub compliant: CompliantParams,
    pub steady_grasp: SteadyGraspParams,
    pub handover: HandoverParams,
}

/// Shipped defaults by hand family.
pub const WUJI_TOML: &str = include_str!("../../assets/control/wuji.toml");
pub const INSPIRE_TOML: &str = include_str!("../../assets/control/inspire.toml");

fn check(
    file: &str,
    name: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
    range: &'static str,
) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(Error::Parameter {
            file: file.to_owned(),
            name,
            value,
            range,
        })
    }
}

impl CompliantParams {
    /// The joint-space contact stiffness the shipped gains are designed
    /// for (N·m/rad): the simulated finger pad (1500 N/m) seen at a finger's
    /// joints (Σ_j L_j² over its levers, ≈ 0.02 m² for a tip contact);
    /// see the stability condition in `compliant.rs`.
    pub const DESIGN_STIFFNESS_NM_PER_RAD: f64 = 30.0;

    /// Largest per-tick loop gain k (k_p + k_i Δt) the condition allows.
    pub const MAX_LOOP_GAIN: f64 = 0.75;

    /// The stability condition of `compliant.rs` on a contact of stiffness
    /// `k_nm_per_rad` at tick `dt_s`: k (k_p + k_i Δt) ≤ [`Self::MAX_LOOP_GAIN`]
    /// (the error shrinks every tick without changing sign).
    pub fn is_stable_on(&self, k_nm_per_rad: f64, dt_s: f64) -> bool {
        k_nm_per_rad * (self.kp_rad_per_nm + self.ki_rad_per_nm_s * dt_s) <= Self::MAX_LOOP_GAIN
    }

    pub fn validate(&self, file: &str) -> Result<()> {
        check(
            file,
            "compliant.force_target_n",
            self.force_target_n,
            0.0,
            20.0,
            "[0, 20] N",
        )?;
        check(
            file,
            "compliant.kp_rad_per_nm",
            self.kp_rad_per_nm,
            0.0,
            50.0,
            "[0, 50]",
        )?;
        check(
            file,
            "compliant.ki_rad_per_nm_s",
            self.ki_rad_per_nm_s,
            1e-6,
            500.0,
            "(0, 500]",
        )?;
        check(
            file,
            "compliant.kd_rad_s_per_nm",
            self.kd_rad_s_per_nm,
            0.0,
            5.0,
            "[0, 5]",
        )?;
        check(
            file,
            "compliant.reference_band_rad",
            self.reference_band_rad,
            0.0,
            0.1,
            "[0, 0.1] rad",
        )?;
        check(
            file,
            "compliant.o_max_rad",
            self.o_max_rad,
            1e-4,
            0.8,
            "(0, 0.8] rad",
        )
    }
}

impl SteadyGraspParams {
    pub fn validate(&self, file: &str) -> Result<()> {
        check(
            file,
            "steady_grasp.tau_star_nm",
            self.tau_star_nm,
            0.0,
            3.0,
            "[0, 3] N·m",
        )?;
        check(
            file,
            "steady_grasp.tau_max_nm",
            self.tau_max_nm,
            self.tau_star_nm.max(0.0),
            3.0,
            "[tau_star, 3] N·m",
        )?;
        check(
            file,
            "steady_grasp.k_a_nm_s2_per_m",
            self.k_a_nm_s2_per_m,
            0.0,
            1.0,
            "[0, 1]",
        )?;
        check(
            file,
            "steady_grasp.kappa_rad_per_nm",
            self.kappa_rad_per_nm,
            1e-6,
            2.0,
            "(0, 2]",
        )?;
        check(
            file,
            "steady_grasp.delta_q_plus_rad",
            self.delta_q_plus_rad,
            0.0,
            0.5,
            "[0, 0.5] rad",
        )
    }
}

impl HandoverParams {
    pub fn validate(&self, file: &str) -> Result<()> {
        check(
            file,
            "handover.gain_per_n2_s",
            self.gain_per_n2_s,
            1e-9,
            10.0,
            "(0, 10]",
        )?;
        check(
            file,
            "handover.force_deadband_n",
            self.force_deadband_n,
            0.0,
            100.0,
            "[0, 100] N",
        )?;
        check(
            file,
            "handover.beta_done",
            self.beta_done,
            1e-6,
            1.0 - 1e-9,
            "(0, 1)",
        )?;
        check(
            file,
            "handover.debounce_s",
            self.debounce_s,
            0.0,
            10.0,
            "[0, 10] s",
        )?;
        check(
            file,
            "handover.grace_s",
            self.grace_s,
            0.0,
            10.0,
            "[0, 10] s",
        )?;
        check(
            file,
            "handover.open_fraction",
            self.open_fraction,
            0.0,
            1.0,
            "[0, 1]",
        )?;
        check(
            file,
            "handover.admittance_mass_kg",
            self.admittance_mass_kg,
            1e-3,
            100.0,
            "(0, 100] kg",
        )?;
        check(
            file,
            "handover.admittance_damping_n_s_per_m",
            self.admittance_damping_n_s_per_m,
            1e-3,
            1e4,
            "(0, 1e4] N·s/m",
        )?;
        check(
            file,
            "handover.taken_pull_n",
            self.taken_pull_n,
            0.1,
            100.0,
            "[0.1, 100] N",
        )
    }
}

impl ControlParams {
    /// Parses and validates; `file` names the source in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self> {
        let p: ControlParams = toml::from_str(text).map_err(|e| Error::Parse {
            file: file.to_owned(),
            reason: e.to_string(),
        })?;
        p.compliant.validate(file)?;
        p.steady_grasp.validate(file)?;
        p.handover.validate(file)?;
        Ok(p)
    }

    /// A parameter file of the shipped files' form (`assets/control/*.toml`),
    /// every section and field present, validated.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Parse {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// The shipped defaults for a hand family (a hand of no known family
    /// gets Wuji's).
    pub fn for_family(family: HandFamily) -> Result<Self> {
        if family == HandFamily::Inspire {
            Self::from_toml_str(INSPIRE_TOML, "assets/control/inspire.toml")
        } else {
            Self::from_toml_str(WUJI_TOML, "assets/control/wuji.toml")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_parse_and_carry_table_s4() {
        for hand in ["wuji", "inspire"] {
            let p = ControlParams::for_family(retarget::HandFamily::from_hand_name(hand))
                .expect("defaults");
            assert_eq!(p.steady_grasp.tau_star_nm, 0.10);
            assert_eq!(p.steady_grasp.tau_max_nm, 0.15);
            assert_eq!(p.steady_grasp.k_a_nm_s2_per_m, 0.05);
            assert_eq!(p.steady_grasp.kappa_rad_per_nm, 0.05);
            assert_eq!(p.steady_grasp.delta_q_plus_rad, 0.05);
            assert_eq!(p.handover.gain_per_n2_s, 0.02);
            assert_eq!(p.handover.force_deadband_n, 8.0);
            assert_eq!(p.handover.beta_done, 0.98);
            assert_eq!(p.handover.debounce_s, 0.25);
            assert_eq!(p.handover.grace_s, 0.5);
            assert_eq!(p.handover.open_fraction, 0.6);
        }
    }

    #[test]
    fn out_of_range_and_unknown_parameters_are_named() {
        let bad = WUJI_TOML.replace("o_max_rad = 0.40", "o_max_rad = 2.0");
        let e = ControlParams::from_toml_str(&bad, "x.toml").expect_err("range");
        assert!(e.to_string().contains("compliant.o_max_rad = 2"), "{e}");
        let bad = WUJI_TOML.replace("tau_max_nm = 0.15", "tau_max_nm = 0.05");
        let e = ControlParams::from_toml_str(&bad, "x.toml").expect_err("range");
        assert!(e.to_string().contains("steady_grasp.tau_max_nm"), "{e}");
        let bad = WUJI_TOML.replace("taken_pull_n = 1.0", "taken_pull_n = 0.0");
        let e = ControlParams::from_toml_str(&bad, "x.toml").expect_err("range");
        assert!(e.to_string().contains("handover.taken_pull_n"), "{e}");
        let bad = WUJI_TOML.replace("grace_s = 0.50", "grace_s = 0.50\nsurprise = 1");
        let e = ControlParams::from_toml_str(&bad, "x.toml").expect_err("unknown");
        assert!(e.to_string().contains("surprise"), "{e}");
    }

    #[test]
    fn a_parameter_file_loads_whole_or_names_itself_in_the_error() {
        let dir = std::env::temp_dir().join(format!("dexstudio-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("wuji-damped.toml");
        let text = WUJI_TOML.replace(
            "admittance_damping_n_s_per_m = 40.0",
            "admittance_damping_n_s_per_m = 120.0",
        );
        std::fs::write(&path, text).expect("write");
        let p = ControlParams::load(&path).expect("loads");
        assert_eq!(p.handover.admittance_damping_n_s_per_m, 120.0);
        assert_eq!(
            p.compliant,
            ControlParams::for_family(HandFamily::Wuji)
                .expect("defaults")
                .compliant
        );
        let missing = dir.join("nope.toml");
        let e = ControlParams::load(&missing).expect_err("missing");
        assert!(e.to_string().contains("nope.toml"), "{e}");
        std::fs::write(&path, "[compliant]\nforce_target_n = 1.0\n").expect("write");
        let e = ControlParams::load(&path).expect_err("incomplete");
        assert!(e.to_string().contains("wuji-damped.toml"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
