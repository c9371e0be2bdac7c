//! What the operator (keys, pedal, buttons) or a panel asks of the session
//! between ticks — the e-stop, the keyboard clutch, live controller
//! settings (validated, and refused when unstable at the loop's rate) —
//! and the safety state shown back.

use anyhow::{Context, Result, bail};
use control::params::CompliantParams;

use super::Session;

/// What the operator (keys, pedal, buttons) or a panel asks of the session.
#[derive(Clone, Debug, PartialEq)]
pub enum SessionCommand {
    EStop,
    ReleaseEStop,
    /// The keyboard's clutch (ORed with the pedal).
    Clutch(bool),
    SetForceTarget(f64),
    SetGains {
        kp_rad_per_nm: f64,
        ki_rad_per_nm_s: f64,
        kd_rad_s_per_nm: f64,
    },
    /// Scale the operator's hand to the reference from the glove's frame of
    /// this tick (the operator holds the hand open, fingers straight).
    CalibrateOperator,
}

/// The safety state shown to the operator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafetyState {
    pub estop: bool,
    pub glove_timeout: bool,
    pub tracker_timeout: bool,
    pub clutch: bool,
    /// A hand read or send failed this tick (the last command is held).
    pub hand_fault: bool,
}

impl Session {
    /// Applies an operator command (between ticks).
    pub fn apply(&mut self, command: &SessionCommand) -> Result<()> {
        match *command {
            SessionCommand::EStop => {
                self.safety.estop = true;
                self.hold_arm();
            }
            SessionCommand::ReleaseEStop => {
                if self.safety.estop {
                    self.safety.estop = false;
                    // Continue from where the hand and arm are now, with no
                    // retreat wound up before the stop.
                    self.q_ref.copy_from_slice(&self.state.q_rad);
                    self.tick.reset();
                    self.reanchor = true;
                }
            }
            SessionCommand::Clutch(on) => self.clutch_key = on,
            SessionCommand::CalibrateOperator => {
                let open = *self.glove_keypoints().context(
                    "no glove frame this tick to calibrate from (a teleoperated input, glove \
                     streaming)",
                )?;
                self.calibrate_operator(&open)?;
            }
            SessionCommand::SetForceTarget(f) => {
                let mut p = self.tick.params().compliant;
                p.force_target_n = f;
                self.tick
                    .set_compliant(p)
                    .with_context(|| format!("force target {f} N"))?;
            }
            SessionCommand::SetGains {
                kp_rad_per_nm,
                ki_rad_per_nm_s,
                kd_rad_s_per_nm,
            } => {
                let mut p = self.tick.params().compliant;
                p.kp_rad_per_nm = kp_rad_per_nm;
                p.ki_rad_per_nm_s = ki_rad_per_nm_s;
                p.kd_rad_s_per_nm = kd_rad_s_per_nm;
                p.validate("live settings").context("controller gains")?;
                let k = CompliantParams::DESIGN_STIFFNESS_NM_PER_RAD;
                if !p.is_stable_on(k, 1.0 / self.config.rate_hz) {
                    bail!(
                        "gains k_p {kp_rad_per_nm}, k_i {ki_rad_per_nm_s} break the stability \
                         condition at {} Hz: k (k_p + k_i Δt) = {:.2} > {} on the {k} N·m/rad \
                         finger-pad contact (see control::compliant)",
                        self.config.rate_hz,
                        k * (kp_rad_per_nm + ki_rad_per_nm_s / self.config.rate_hz),
                        CompliantParams::MAX_LOOP_GAIN
                    );
                }
                self.tick.set_compliant(p).context("controller gains")?;
            }
        }
        Ok(())
    }

    pub(super) fn hold_arm(&mut self) {
        if !self.arm_holding {
            if self.io.arm.hold().is_err() {
                self.safety.hand_fault = true;
            }
            self.arm_holding = true;
        }
    }
}
