//! Progress of long headless work on stderr: an indicatif bar with rate and time left when
//! stderr is a terminal, nothing otherwise (so `--json` on stdout and logs stay clean).

use crate::experiment::Progress;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// A bar of `len` units of `what`, shown only on a terminal.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let template = format!("{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what} {{per_sec}} eta {{eta}} {{msg}}");
    bar.set_style(ProgressStyle::with_template(&template).unwrap_or_else(|_| ProgressStyle::default_bar()));
    bar
}

/// An experiment's progress told to `bar`.
pub fn told(bar: &ProgressBar) -> Progress {
    let bar = bar.clone();
    Progress::new(move |n| bar.inc(n))
}
