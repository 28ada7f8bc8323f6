//! What a command can fail with. The binary maps each to its exit code (2 bad input, 1 runtime
//! failure, 128 + N for signal N).

use crate::chip::Coord;
use crate::engine::EngineError;
use crate::interlock::Refusal;
use crate::profile::ProfileError;
use crate::rl::TrainError;
use crate::route::RouteError;
use crate::tui::ConsoleError;
use crate::vision::VisionError;
use std::path::{Path, PathBuf};

/// A failed command.
#[derive(Debug, thiserror::Error)]
pub enum CmdError {
    /// The profile is bad.
    #[error(transparent)]
    Profile(#[from] ProfileError),
    /// A router could not be built.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// A headless run failed.
    #[error(transparent)]
    Run(#[from] crate::experiment::RunError),
    /// The engine failed.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// An image or the camera pipeline failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// Training failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The console stopped on an error or a signal.
    #[error(transparent)]
    Console(#[from] ConsoleError),
    /// A protocol is bad or does not fit the chip.
    #[error(transparent)]
    Assay(#[from] crate::assay::AssayError),
    /// The bench store cannot be used.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// A degradation study could not run or be fitted.
    #[error(transparent)]
    Study(#[from] crate::study::droplet::ShuttleError),
    /// A chip file cannot be imported.
    #[error(transparent)]
    Import(#[from] crate::profile::import::ImportError),
    /// A measurement file cannot be used.
    #[error(transparent)]
    Measure(#[from] crate::study::measure::MeasureError),
    /// A measurement file's readings cannot be fitted.
    #[error("{}: {source}", path.display())]
    Fit {
        /// The file.
        path: PathBuf,
        /// Why.
        source: crate::study::StudyError,
    },
    /// An assay run stopped before every step was done.
    #[error("assay did not complete: {0}")]
    AssayIncomplete(String),
    /// The interlock refused the operator's frame.
    #[error("interlock refused the frame: {0}")]
    Refused(Refusal),
    /// A flag value out of range.
    #[error("{flag} '{value}': {reason}")]
    BadArg {
        /// The flag.
        flag: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: String,
    },
    /// A coordinate that is not an electrode of the chip.
    #[error("{flag} {at} is not an electrode of {chip}")]
    NotAnElectrode {
        /// The flag.
        flag: &'static str,
        /// The coordinate.
        at: Coord,
        /// The chip's name.
        chip: String,
    },
    /// A model flag that none of the chosen routers uses.
    #[error(
        "{flag} is not used by router {routers} (--model: rl, rl-raw, rl-online; --health-model: rl-health, rl-twin)"
    )]
    UnusedFlag {
        /// The flag.
        flag: &'static str,
        /// The routers chosen.
        routers: String,
    },
    /// An input file whose content is unusable.
    #[error("{}: {reason}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// An output could not be written.
    #[error("{}: {reason}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// An output file was refused or could not be written.
    #[error(transparent)]
    Output(#[from] crate::files::FileError),
    /// JSON could not be encoded.
    #[error("cannot encode JSON: {0}")]
    Json(#[from] serde_json::Error),
}

impl CmdError {
    /// A failure to read `path`.
    pub fn read(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| CmdError::Read {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A failure to write `path`.
    pub fn write(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |e| CmdError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }

    /// A failure to save an image at `path`.
    pub fn image(path: &Path) -> impl FnOnce(image::ImageError) -> Self + '_ {
        move |e| CmdError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        }
    }
}
