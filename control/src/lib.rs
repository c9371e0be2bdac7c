//! # control — calibrated contact and the controllers
//!
//! The contact channel of the paper (Eqs. 2–3: fingertip force and load
//! descriptors from calibrated joint torque, [`contact`]), the torque
//! predictor G_h ([`predictor`]: MLP and 2-layer LSTM over an n-step history
//! of [q, q̇, τ̃], per motor group, weights in safetensors), the compliant
//! one-sided controller (Eqs. 4–5, [`compliant`]), the steady-grasp regulator
//! (Eq. 9, [`steady`]), handover (Eqs. 10–11, [`handover`]) and one tick
//! composing them ([`tick`]). Parameters are typed and validated at load
//! ([`params`]); defaults per hand family are in `assets/control/`.
//!
//! Pure and allocation-free per tick: every buffer is sized when a tick is
//! built. No I/O besides parsing bytes a caller hands in, no threads.
//!
//! Feature flags: `train` (the G_h trainer), `policy` (MARC, [`policy`]:
//! candle on the CPU; its tick-side use is the app's inference thread, never
//! the control tick).

pub mod calibration;
pub mod compliant;
pub mod contact;
pub mod error;
pub mod handover;
pub mod params;
#[cfg(feature = "policy")]
pub mod policy;
pub mod predictor;
pub mod steady;
pub mod tick;

pub use error::{Error, Result};
