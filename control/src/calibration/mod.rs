//! Torque calibration (paper App. S1–S2): the excitation protocol
//! ([`excitation`]), the rig run through the device traits ([`rig`]), the
//! training sets by motor group ([`dataset`]) and, with the `train`
//! feature, the trainer and its ablation ([`train`]).
//!
//! Logging the rig's samples into MCAP and reading them back is the
//! recorder's job (`recorder::calibration`); this module works on plain
//! [`RigSample`]s.

pub mod dataset;
pub mod deadband;
pub mod excitation;
#[cfg(feature = "train")]
mod fused;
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
    /// How the string was tied in this trial.
    pub tether: devices::TetherSetup,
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

/// The shipped calibration bundle of a hand family (the simulated rig's
/// `wuji` and `inspire`; reproduce with `dexstudio calibrate --quick` and
/// `dexstudio train torque`, see `assets/calibration/README.md`): (file, bytes).
pub fn shipped_bundle(family: retarget::HandFamily) -> Option<(&'static str, &'static [u8])> {
    match family {
        retarget::HandFamily::Inspire => Some((
            "assets/calibration/inspire.safetensors",
            include_bytes!("../../../assets/calibration/inspire.safetensors"),
        )),
        retarget::HandFamily::Wuji => Some((
            "assets/calibration/wuji.safetensors",
            include_bytes!("../../../assets/calibration/wuji.safetensors"),
        )),
        retarget::HandFamily::Other => None,
    }
}

/// G_h from the shipped bundle, with what it was calibrated on (its
/// `calibration_id` versioned by the file's hash,
/// [`crate::predictor::versioned_calibration_id`]); `None` for a hand family
/// nothing is shipped for.
pub fn shipped_predictor(
    hand: &retarget::Hand,
) -> crate::Result<
    Option<(
        crate::predictor::TorquePredictor,
        crate::predictor::BundleInfo,
    )>,
> {
    shipped_bundle(hand.family)
        .map(|(file, bytes)| {
            crate::predictor::predictor_from_bundle(bytes, file, hand).map(|(p, mut info)| {
                info.calibration_id =
                    crate::predictor::versioned_calibration_id(&info.calibration_id, bytes);
                (p, info)
            })
        })
        .transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped models load for every bundled hand of their families and
    /// predict finite torques that follow the effort proxy's sign.
    #[test]
    fn shipped_bundles_load_and_predict() {
        for name in ["wuji", "wuji12", "wuji15", "inspire"] {
            let hand = retarget::bundled::find(name)
                .and_then(|b| b.load().ok())
                .expect("hand");
            let (mut p, info) = shipped_predictor(&hand).expect("load").expect("shipped");
            let (_, bytes) = shipped_bundle(hand.family).expect("bundle");
            let stored = crate::predictor::bundle_hand_and_id(bytes, "shipped")
                .expect("id")
                .1;
            assert!(
                info.calibration_id.starts_with(&format!("{stored}-"))
                    && info.calibration_id.len() == stored.len() + 17,
                "{}",
                info.calibration_id
            );
            let id = &info.calibration_id;
            assert!(id.starts_with(&name[..4]), "{id}");
            assert_eq!(info.sample_rate_hz, 20.0);
            let n = hand.model.dof_count();
            let q = vec![0.3; n];
            let qd = vec![0.0; n];
            let mut tau = vec![0.0; n];
            for proxy in [0.0, 1.0] {
                let e = if hand.family == retarget::HandFamily::Inspire {
                    12.0 + 600.0 * proxy
                } else {
                    0.5 * proxy
                };
                for _ in 0..30 {
                    p.push(&q, &qd, &vec![e; n]).expect("push");
                }
                p.predict(&mut tau);
                assert!(tau.iter().all(|t| t.is_finite()), "{name}: {tau:?}");
            }
            let mean = tau.iter().sum::<f64>() / n as f64;
            assert!(
                mean > 0.02,
                "{name}: a loaded proxy should read as closing torque, got {mean}"
            );
        }
        assert!(shipped_bundle(retarget::HandFamily::Other).is_none());
    }
}
