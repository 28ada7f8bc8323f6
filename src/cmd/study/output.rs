//! What both studies write: the fitted curve as CSV, the plot as PNG, the fit's line on the
//! terminal, and the fitted law into a profile.

use crate::cmd::CmdError;
use crate::files::Output;
use crate::study::DecayFit;
use crate::study::plot::{Drawn, Plot, draw_picture};
use std::path::{Path, PathBuf};

/// Size of the study plots, pixels.
const PLOT_SIZE: (u32, u32) = (900, 600);

/// The files a study writes into its `--out` folder (points.csv, fit.csv, fit.png), each checked
/// against the study's inputs before anything runs.
#[derive(Debug, Clone)]
pub struct OutDir {
    dir: PathBuf,
    inputs: Vec<(&'static str, PathBuf)>,
}

/// The files of a study's `--out` folder.
const OUT_FILES: [&str; 3] = ["points.csv", "fit.csv", "fit.png"];

impl OutDir {
    /// Refuses a `--out` that is a file, or whose files would replace one of `inputs`.
    pub fn new(dir: &Path, inputs: &[(&'static str, &Path)]) -> Result<Self, CmdError> {
        let out = Self {
            dir: dir.to_path_buf(),
            inputs: inputs.iter().map(|(f, p)| (*f, p.to_path_buf())).collect(),
        };
        if dir.exists() {
            if !dir.is_dir() {
                return Err(CmdError::BadArg {
                    flag: "--out",
                    value: dir.display().to_string(),
                    reason: "is a file; --out names the folder the study writes into".into(),
                });
            }
            for name in OUT_FILES {
                out.file(name)?;
            }
        }
        Ok(out)
    }

    /// The folder, created if missing, and one of its files checked against the inputs.
    pub fn file(&self, name: &str) -> Result<Output, CmdError> {
        std::fs::create_dir_all(&self.dir).map_err(CmdError::write(&self.dir))?;
        let inputs: Vec<(&str, &Path)> = self.inputs.iter().map(|(f, p)| (*f, p.as_path())).collect();
        Ok(Output::new("--out", &self.dir.join(name), &inputs)?)
    }
}

/// fit.csv: the fitted relative force (times `force`) and its band from count 0 to `top`.
pub fn write_fit_csv(dir: &OutDir, fit: &DecayFit, force: f64, top: u64) -> Result<(), CmdError> {
    dir.file("fit.csv")?.write(|out| {
        writeln!(out, "count,fitted,low,high")?;
        for n in curve_counts(top) {
            let [p, lo, hi] = fit.curve(n as f64, force);
            writeln!(out, "{n},{p:.6},{lo:.6},{hi:.6}")?;
        }
        Ok(())
    })?;
    Ok(())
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

/// fit.png; says on stderr when no font was found for its text.
pub fn write_plot(dir: &OutDir, plot: &Plot) -> Result<(), CmdError> {
    let out = dir.file("fit.png")?;
    let path = out.path().to_path_buf();
    let (img, drawn) = draw_picture(plot, &path, PLOT_SIZE).map_err(|e| CmdError::Write {
        path: e.path.clone(),
        reason: e.reason,
    })?;
    crate::cmd::args::save_image(&out, &img)?;
    if drawn == Drawn::WithoutText {
        eprintln!(
            "note: no TrueType font found (set DMFB_FONT to a .ttf file, or install fonts-dejavu-core): {} is drawn without text",
            path.display()
        );
    }
    Ok(())
}

/// The fit as written on the figure: the rate with its interval, and τ at c.
pub fn fit_note(f: &DecayFit) -> String {
    format!(
        "fit: k = {} per actuation (95% {} … {}); τ = {:.3} at c = {}",
        sci(f.k),
        sci(f.k_ci[0]),
        sci(f.k_ci[1]),
        f.tau,
        f.c
    )
}

/// `v` as `a.bc×10ⁿ`, with the exponent in superscript digits.
fn sci(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let e = v.abs().log10().floor() as i32;
    let m = v / 10f64.powi(e);
    let sup: String = e
        .to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            d => ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'][d.to_digit(10).unwrap_or(0) as usize],
        })
        .collect();
    format!("{m:.2}×10{sup}")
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
