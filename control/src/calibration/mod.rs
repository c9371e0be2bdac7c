//! Torque calibration (paper App. S1–S2): the excitation protocol
//! ([`excitation`]), the rig run through the device traits ([`rig`]), the
//! training sets by motor group ([`dataset`]) and, with the `train`
//! feature, the trainer and its ablation ([`train`]).
//!
//! Logging the rig's samples into MCAP and reading them back is the
//! recorder's job (`recorder::calibration`); this module works on plain
//! [`RigSample`]s.

pub mod dataset;
pub mod excitation;
pub mod rig;
#[cfg(feature = "train")]
pub mod train;

use nalgebra::Vector3;
use retarget::FingerName;

pub use excitation::{PlanConfig, Primitive, PrimitiveKind, Trial, plan};
pub use rig::{RigConfig, RigDevices, RigProgress, run_rig};

/// One logged rig sample (all per independent dof of the hand).
#[derive(Clone, Debug, PartialEq)]
pub struct RigSample {
    pub t_ns: u64,
    pub trial: u32,
    /// The tethered (or, in a no-load trial, the excited) finger.
    pub finger: FingerName,
    pub excited: Vec<usize>,
    pub primitive: PrimitiveKind,
    pub loaded: bool,
    pub q_rad: Vec<f64>,
    pub q_dot_rad_s: Vec<f64>,
    pub effort_proxy: Vec<f64>,
    pub q_cmd_rad: Vec<f64>,
    /// The string's pull on the fingertip (load-cell reading), root frame, N.
    pub force_in_root_n: Vector3<f64>,
    /// τ = J_linᵀ F for the tethered finger's dofs (0 elsewhere), N·m.
    pub tau_nm: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error(transparent)]
    Device(#[from] devices::DeviceError),
    #[error(transparent)]
    Hand(#[from] retarget::Error),
    #[error(transparent)]
    Control(#[from] crate::Error),
    /// The data and the hand do not fit together.
    #[error("{0}")]
    Mismatch(String),
    /// Not enough (or not the right) data to train.
    #[error("{0}")]
    Data(String),
    #[error("{0}")]
    Config(String),
    /// The sink (e.g. the recorder) failed.
    #[error("logging: {0}")]
    Sink(String),
    #[cfg(feature = "train")]
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}
