//! Errors of the retarget crate.

use std::path::PathBuf;

/// Where in a source file something was found: the file (or a label such as
/// `<string>`) and, when known, the 1-based line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Location {
    pub file: PathBuf,
    pub line: Option<u32>,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{line}", self.file.display()),
            None => write!(f, "{}", self.file.display()),
        }
    }
}

/// Everything that can go wrong while loading a hand or evaluating it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The XML itself is broken, or urdf-rs rejected its structure.
    #[error("{at}: not a valid URDF: {reason}")]
    Parse { at: Location, reason: String },
    /// The file is larger than a URDF this crate accepts (see
    /// [`crate::model::MAX_URDF_BYTES`]); refused before parsing.
    #[error("{file}: {bytes} bytes is larger than the {limit_bytes}-byte limit for a URDF")]
    TooLarge {
        file: PathBuf,
        bytes: u64,
        limit_bytes: u64,
    },
    /// The XML is fine but the model it describes is not usable.
    #[error("{at}: {element} '{name}': {reason}")]
    Invalid {
        at: Location,
        /// `link`, `joint`, `mimic`, `limit`, `robot`, ...
        element: &'static str,
        name: String,
        reason: String,
    },
    /// A finger mapping file is malformed or names something the URDF lacks.
    #[error("{at}: finger mapping: {reason}")]
    Mapping { at: Location, reason: String },
    /// No finger could be found in the kinematic tree.
    #[error("{at}: no fingers found: {reason}")]
    NoFingers { at: Location, reason: String },
    /// A caller passed a vector of the wrong size.
    #[error("{what}: expected {expected} values, got {got}")]
    Dimension {
        what: &'static str,
        expected: usize,
        got: usize,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
