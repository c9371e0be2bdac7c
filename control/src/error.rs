//! Errors of the control crate.

/// Everything that can go wrong loading parameters or models, or building a
/// tick for a hand.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{file}: {reason}")]
    Parse { file: String, reason: String },
    /// A parameter outside its validated range.
    #[error("{file}: parameter {name} = {value} is outside its valid range {range}")]
    Parameter {
        file: String,
        name: &'static str,
        value: f64,
        range: &'static str,
    },
    /// A weights file that does not fit what loads it.
    #[error("{file}: model: {reason}")]
    Model { file: String, reason: String },
    #[error("{what}: expected {expected} values, got {got}")]
    Dimension {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A G_h calibrated at one rate run in a loop that cannot feed it.
    #[error(
        "G_h was calibrated at {model_hz} Hz; a {control_hz} Hz control loop cannot supply its history (run at {model_hz} Hz or faster)"
    )]
    SampleRate { control_hz: f64, model_hz: f64 },
    /// A calibration bundle made for another hand.
    #[error("{file}: calibrated for {bundle}, not for {hand}: {reason}")]
    WrongHand {
        file: String,
        bundle: String,
        hand: String,
        reason: String,
    },
    #[error(transparent)]
    Hand(#[from] retarget::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
