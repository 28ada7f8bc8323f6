//! The operator console.

use crate::cli::Failure;

/// Opens the console.
pub fn run_console(_profile: Option<std::path::PathBuf>, _backend: &str, _router: &str) -> Result<(), Failure> {
    Err(Failure {
        code: 1,
        message: "the console is not built yet".into(),
    })
}
