//! Assays: a protocol of droplet operations ([`protocol`]), checked against a chip into a plan
//! whose volumes and resources are known before anything moves ([`plan`]), and run on the
//! engine by a list-scheduling executor ([`exec`]) that routes each transport through the
//! run's router and every frame through the interlock.

pub mod exec;
pub mod mfsim;
pub mod plan;
pub mod protocol;
mod sites;

pub use exec::{AssayReport, Executor, StepReport, StepState};
pub use plan::{Plan, PlannedStep};
pub use protocol::{Op, Protocol, Step};

/// Errors in a protocol or in fitting it to a chip; each names the file, the step and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssayError {
    /// The file could not be read.
    #[error("{file}: cannot read protocol: {reason}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        reason: String,
    },
    /// Something about the whole file.
    #[error("{file}: {reason}")]
    File {
        /// The file.
        file: String,
        /// What is wrong.
        reason: String,
    },
    /// Something about one step.
    #[error("{file}: step {step} ({op}): {key}: {reason}")]
    Step {
        /// The file.
        file: String,
        /// The step, counting from 1.
        step: usize,
        /// Its operation.
        op: String,
        /// The key at fault.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The chip lacks a resource the protocol needs.
    #[error("{file}: step {step} ({op}) needs {resource}, and chip '{chip}' has none")]
    Missing {
        /// The file.
        file: String,
        /// The step.
        step: usize,
        /// Its operation.
        op: String,
        /// What is missing (e.g. "a mixer module").
        resource: String,
        /// The chip.
        chip: String,
    },
}

impl AssayError {
    /// An error about the whole file.
    pub fn file(file: &str, reason: impl Into<String>) -> Self {
        AssayError::File {
            file: file.to_string(),
            reason: reason.into(),
        }
    }
}
