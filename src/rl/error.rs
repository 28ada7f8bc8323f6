//! What can go wrong while training, checkpointing or exporting a policy.

use std::path::PathBuf;

/// A training, checkpoint or export failure, naming the file it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file could not be read, written or created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// A checkpoint could not be loaded into the network.
    #[error("{}: cannot load checkpoint: {reason}", path.display())]
    LoadCheckpoint {
        /// The checkpoint.
        path: PathBuf,
        /// burn-store's reason.
        reason: String,
    },
    /// The record of a run's resumes holds a line that is not a step count.
    #[error("{}: line {line:?} is not a step count (one per resume)", path.display())]
    BadLegs {
        /// The record (NAME.ckpt.legs).
        path: PathBuf,
        /// The offending line.
        line: String,
    },
    /// A checkpoint could not be written.
    #[error("{}: cannot save checkpoint: {reason}", path.display())]
    SaveCheckpoint {
        /// The checkpoint.
        path: PathBuf,
        /// burn-store's reason.
        reason: String,
    },
    /// burn-onnx could not trace the network.
    #[error("ONNX export failed: {0}")]
    Export(String),
    /// The exported model could not be written.
    #[error("{}: cannot write model: {reason}", path.display())]
    WriteModel {
        /// The model file.
        path: PathBuf,
        /// burn-onnx's reason.
        reason: String,
    },
    /// The chip has no room for a team's droplets kept apart.
    #[error("a {size}x{size} chip has no room for {agents} droplets kept apart")]
    NoRoom {
        /// Chip side.
        size: usize,
        /// Droplets asked for.
        agents: usize,
    },
    /// A team manifest could not be read or is not one.
    #[error("{}: {reason}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The sidecar could not be encoded.
    #[error("cannot encode the sidecar: {0}")]
    Encode(#[from] serde_json::Error),
}

impl TrainError {
    /// An I/O failure on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| TrainError::Io { path, source }
    }
}
