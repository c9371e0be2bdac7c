//! Errors of the dataset layer.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// The file has no summary/footer: recording was interrupted.
    #[error(
        "{path}: the file is truncated (no summary or footer: the recording was interrupted); \
         `dexstudio repair {path}` recovers everything up to the last complete chunk"
    )]
    Truncated { path: PathBuf },
    /// One chunk fails its checks (CRC, decompression, or disagrees with its
    /// index); the other chunks are intact.
    #[error(
        "{path}: chunk {index} at byte {offset} ({:.3}-{:.3} s) is corrupt: {reason}; \
         `dexstudio repair {path}` salvages every other chunk",
        *start_ns as f64 * 1e-9,
        *end_ns as f64 * 1e-9
    )]
    CorruptChunk {
        path: PathBuf,
        /// Position among the file's chunks, in file order, from 0.
        index: usize,
        /// Byte offset of the chunk record in the file.
        offset: u64,
        /// Log-time range of the chunk's messages (from its index), ns.
        start_ns: u64,
        end_ns: u64,
        reason: String,
    },
    /// Damage outside the chunks (summary, metadata, indexes): the
    /// messages may still be recoverable with `repair`.
    #[error("{path}: {reason}; `dexstudio repair {path}` rebuilds the file from its chunks")]
    Corrupt { path: PathBuf, reason: String },
    /// A recorder (or an in-place repair) holds the file's lock.
    #[error(
        "{path}: the file is being written (a recorder or an in-place repair holds its lock); \
         try again when it has finished"
    )]
    Busy { path: PathBuf },
    /// The file is not an MCAP file or not one of ours.
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: message on {topic} at {log_time_ns} ns does not decode as {schema}: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        schema: String,
        log_time_ns: u64,
        #[source]
        source: prost::DecodeError,
    },
    /// The writer thread stopped (disk full, unwritable directory, ...).
    #[error("recording stopped: {0}")]
    Stopped(String),
    #[error("{what}: {reason}")]
    Invalid { what: String, reason: String },
    #[error("image: {0}")]
    Image(String),
    /// A path that should name an episode file or a directory of them is
    /// neither.
    #[error("{path} is neither {what} nor a directory")]
    NotFileOrDirectory { path: PathBuf, what: &'static str },
    /// Writing an export (LeRobot: Parquet, the dataset layout).
    #[error("{path}: {reason}")]
    Export { path: PathBuf, reason: String },
    /// ffmpeg is missing, lacks an encoder, or failed on a stream.
    #[error("ffmpeg ({ffmpeg}): {reason}")]
    Ffmpeg { ffmpeg: PathBuf, reason: String },
    /// An export target that exists (refused unless overwriting).
    #[error("{path} exists{hint}")]
    OutputExists { path: PathBuf, hint: String },
    /// A directory of episodes holds no `.mcap` file.
    #[error("no .mcap files in {path}")]
    NoMcapFiles { path: PathBuf },
}

pub type Result<T, E = RecorderError> = std::result::Result<T, E>;

pub(crate) trait IoContext<T> {
    fn at(self, path: &std::path::Path) -> Result<T>;
}

impl<T> IoContext<T> for std::result::Result<T, std::io::Error> {
    fn at(self, path: &std::path::Path) -> Result<T> {
        self.map_err(|source| RecorderError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}

impl<T> IoContext<T> for std::result::Result<T, mcap::McapError> {
    fn at(self, path: &std::path::Path) -> Result<T> {
        self.map_err(|source| match source {
            mcap::McapError::Io(source) => RecorderError::Io {
                path: path.to_path_buf(),
                source,
            },
            source => RecorderError::Mcap {
                path: path.to_path_buf(),
                source,
            },
        })
    }
}
