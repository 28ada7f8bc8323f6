//! Progress of long headless work on stderr: an indicatif bar with rate and time left when
//! stderr is a terminal, nothing otherwise (so `--json` on stdout and logs stay clean).

use crate::experiment::Progress;
use indicatif::{ProgressBar, ProgressState, ProgressStyle};
use std::io::IsTerminal;

/// A bar of `len` units of `what`, shown only on a terminal.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    let template = format!("{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what} {{rate}} eta {{eta}} {{msg}}");
    let style = ProgressStyle::with_template(&template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .with_key("rate", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
            let _ = write!(w, "{}/s", rate(s.per_sec()));
        });
    bar.set_style(style);
    bar
}

/// A rate in as many digits as it needs: `12.3` below 100, whole numbers above.
pub fn rate(per_sec: f64) -> String {
    if per_sec < 100.0 {
        format!("{per_sec:.1}")
    } else {
        format!("{per_sec:.0}")
    }
}

/// An experiment's progress told to `bar`.
pub fn told(bar: &ProgressBar) -> Progress {
    let bar = bar.clone();
    Progress::new(move |n| bar.inc(n))
}
