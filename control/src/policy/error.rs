//! Errors of the policy: configs, datasets, checkpoints and candle.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("policy config: {0}")]
    Config(String),
    #[error("dataset: {0}")]
    Dataset(String),
    #[error("{path}: checkpoint: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
    /// A checkpoint made for another observation layout, hand or config.
    #[error("{path}: {what} differs: the checkpoint has {checkpoint}, this run has {here}")]
    Mismatch {
        path: PathBuf,
        what: &'static str,
        checkpoint: String,
        here: String,
    },
    #[error("observation: {0}")]
    Observation(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

pub type Result<T> = std::result::Result<T, PolicyError>;
