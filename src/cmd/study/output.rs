//! What both studies write: the fitted curve as CSV, the plot as PNG, the fit's line on the
//! terminal, and the fitted law into a profile.

use crate::cmd::CmdError;
use crate::study::DecayFit;
use crate::study::plot::{Drawn, Plot, write_png};
use std::io::Write;
use std::path::Path;

/// Size of the study plots, pixels.
const PLOT_SIZE: (u32, u32) = (900, 600);

/// fit.csv in `dir`: the fitted relative force (times `force`) and its band from count 0 to `top`.
pub fn write_fit_csv(dir: &Path, fit: &DecayFit, force: f64, top: u64) -> Result<(), CmdError> {
    let path = dir.join("fit.csv");
    let write = || -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&path)?);
        writeln!(out, "count,fitted,low,high")?;
        for n in curve_counts(top) {
            let [p, lo, hi] = fit.curve(n as f64, force);
            writeln!(out, "{n},{p:.6},{lo:.6},{hi:.6}")?;
        }
        out.flush()
    };
    write().map_err(CmdError::write(&path))
}

/// The counts a fitted curve is drawn at: about 100 steps up to `top`.
fn curve_counts(top: u64) -> impl Iterator<Item = u64> {
    (0..=top).step_by((top as usize / 100).max(1))
}

/// The fitted curve of `fit` (times `force`) as a plot's curve.
pub fn curve(fit: &DecayFit, force: f64, top: u64) -> Vec<(f64, [f64; 3])> {
    curve_counts(top)
        .map(|n| (n as f64, fit.curve(n as f64, force)))
        .collect()
}

/// fit.png in `dir`; says on stderr when no font was found for its text.
pub fn write_plot(dir: &Path, plot: &Plot) -> Result<(), CmdError> {
    let path = dir.join("fit.png");
    let drawn = write_png(plot, &path, PLOT_SIZE).map_err(|e| CmdError::Write {
        path: e.path.clone(),
        reason: e.reason,
    })?;
    if drawn == Drawn::WithoutText {
        eprintln!(
            "note: no TrueType font found (set DMFB_FONT to a .ttf file, or install fonts-dejavu-core): {} is drawn without text",
            path.display()
        );
    }
    Ok(())
}

/// The fit's line for the terminal.
pub fn fit_line(f: &DecayFit) -> String {
    format!(
        "wear rate k = {:.6} per actuation (95% {:.6} .. {:.6}); at c = {}: tau = {:.3} ({:.3} .. {:.3})",
        f.k, f.k_ci[0], f.k_ci[1], f.c, f.tau, f.tau_ci[0], f.tau_ci[1]
    )
}

/// Writes `tau_range` at `c` into the profile at `path` and says so on stderr.
pub fn write_profile(path: &Path, tau_range: [f64; 2], c: f64) -> Result<(), CmdError> {
    let p = crate::profile::write_wear_law(path, tau_range, [c, c])?;
    let s = &p.simulator;
    eprintln!(
        "wrote [simulator] tau_range = [{}, {}], c_range = [{}, {}], degradation = \"continuous\" into {}",
        s.tau_range[0],
        s.tau_range[1],
        s.c_range[0],
        s.c_range[1],
        path.display()
    );
    Ok(())
}
