//! `dmfb study measurements FILE`: oscilloscope readings (a charging time or the effective
//! capacitance per electrode and count) turned into relative EWOD forces and fitted by least
//! squares, per electrode and pooled; the points, the pooled curve (CSV and PNG) and, if asked,
//! the law into a profile.

use super::output;
use crate::chip::Coord;
use crate::cmd::CmdError;
use crate::cmd::args::{JsonArg, to_json};
use crate::study::measure::{Charging, Reading, base_counts, read};
use crate::study::plot::Plot;
use crate::study::{DecayFit, fit_forces};
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

/// What the file's reading column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReadingKind {
    /// `charge_time_s`: seconds to charge to --threshold of Vpp.
    ChargeTime,
    /// `capacitance_f`: the effective capacitance in farads, charged through --resistance.
    Capacitance,
}

/// `dmfb study measurements`.
#[derive(Debug, Clone, Args)]
pub struct MeasureArgs {
    /// CSV with a header: row,col,count and charge_time_s or capacitance_f ('#' starts a comment).
    file: PathBuf,
    /// How long an electrode is held energised when it moves a droplet, seconds: the voltage it
    /// reaches in that time sets its force.
    #[arg(long, allow_negative_numbers = true)]
    hold: f64,
    /// What the reading column holds.
    #[arg(long, value_enum, default_value_t = ReadingKind::ChargeTime)]
    reading: ReadingKind,
    /// The fraction of Vpp a charging time was read at (default 1 - 1/e: the time is RC).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0 - (-1f64).exp())]
    threshold: f64,
    /// The series resistor, ohms (with --reading capacitance).
    #[arg(long, allow_negative_numbers = true)]
    resistance: Option<f64>,
    /// The c to give tau at (the data cannot tell tau and c apart).
    #[arg(long, allow_negative_numbers = true, default_value_t = 500.0)]
    c: f64,
    /// Folder for points.csv (row, col, count, rc_s, force), fit.csv and fit.png.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the fitted tau range at --c into this profile's [simulator] section: the spread of
    /// the electrodes' fits, or the one electrode's 95% interval.
    #[arg(long)]
    write_profile: Option<PathBuf>,
    #[command(flatten)]
    json: JsonArg,
}

/// One electrode's fit.
#[derive(Debug, Clone, Serialize)]
pub struct ElectrodeFit {
    /// The electrode.
    pub electrode: Coord,
    /// Its readings (the healthy ones included).
    pub readings: usize,
    /// The fit over its readings.
    pub fit: DecayFit,
}

/// What a measurement study found.
#[derive(Debug, Clone, Serialize)]
pub struct MeasurementStudy {
    /// The file read.
    pub file: PathBuf,
    /// Its readings.
    pub readings: usize,
    /// Each electrode's fit.
    pub electrodes: Vec<ElectrodeFit>,
    /// One fit over every electrode's readings.
    pub pooled: DecayFit,
    /// The τ range at c the study stands for.
    pub tau_range: [f64; 2],
}

/// Runs `dmfb study measurements`.
pub fn run(a: MeasureArgs) -> Result<(), CmdError> {
    if !(a.c.is_finite() && a.c > 0.0) {
        return Err(CmdError::BadArg {
            flag: "--c",
            value: a.c.to_string(),
            reason: "must be a positive number".into(),
        });
    }
    let mut inputs = vec![("FILE", a.file.as_path())];
    if let Some(path) = &a.write_profile {
        crate::files::Output::new("--write-profile", path, &inputs)?;
        crate::profile::Profile::load(path)?;
    }
    inputs.extend(a.write_profile.iter().map(|p| ("--write-profile", p.as_path())));
    let out = a.out.as_deref().map(|d| output::OutDir::new(d, &inputs)).transpose()?;
    let charging = match a.reading {
        ReadingKind::ChargeTime => Charging::Time { threshold: a.threshold },
        ReadingKind::Capacitance => Charging::Capacitance {
            resistance: a.resistance.ok_or_else(|| CmdError::BadArg {
                flag: "--resistance",
                value: "(none)".into(),
                reason: "--reading capacitance needs the series resistor in ohms".into(),
            })?,
        },
    };
    let readings = read(&a.file, charging, a.hold)?;
    let study = fit(&a, &readings)?;
    if let Some(dir) = &out {
        write_outputs(dir, &readings, &study)?;
    }
    if let Some(path) = &a.write_profile {
        output::write_profile(path, study.tau_range, a.c)?;
    }
    print(&study, a.json.json)
}

fn fit(a: &MeasureArgs, readings: &[Reading]) -> Result<MeasurementStudy, CmdError> {
    let base = base_counts(readings);
    let fit_error = |source| CmdError::Fit {
        path: a.file.clone(),
        source,
    };
    let series: Vec<Vec<(u64, f64)>> = base
        .iter()
        .map(|(&e, &b)| {
            readings
                .iter()
                .filter(|r| r.electrode == e)
                .map(|r| (r.count - b, r.force))
                .collect()
        })
        .collect();
    let mut electrodes = Vec::new();
    for (&e, points) in base.keys().zip(&series) {
        let fit = fit_forces(std::slice::from_ref(points), a.c).map_err(fit_error)?;
        electrodes.push(ElectrodeFit {
            electrode: e,
            readings: points.len(),
            fit,
        });
    }
    let pooled = fit_forces(&series, a.c).map_err(fit_error)?;
    let tau_range = match electrodes.as_slice() {
        [one] => one.fit.tau_ci,
        many => many
            .iter()
            .fold([1.0f64, 0.0f64], |r, e| [r[0].min(e.fit.tau), r[1].max(e.fit.tau)]),
    };
    Ok(MeasurementStudy {
        file: a.file.clone(),
        readings: readings.len(),
        electrodes,
        pooled,
        tau_range,
    })
}

fn print(s: &MeasurementStudy, json: bool) -> Result<(), CmdError> {
    if json {
        println!("{}", to_json(s)?);
        return Ok(());
    }
    println!(
        "{}: {} of {}",
        s.file.display(),
        counted(s.readings, "reading"),
        counted(s.electrodes.len(), "electrode")
    );
    for e in &s.electrodes {
        println!(
            "  {} ({} readings): {}",
            e.electrode,
            e.readings,
            output::fit_line(&e.fit)
        );
    }
    println!("pooled: {}", output::fit_line(&s.pooled));
    println!(
        "tau range at c = {}: [{:.4}, {:.4}]",
        s.pooled.c, s.tau_range[0], s.tau_range[1]
    );
    Ok(())
}

/// points.csv, fit.csv (the pooled fit) and fit.png in `dir`.
fn write_outputs(dir: &output::OutDir, readings: &[Reading], s: &MeasurementStudy) -> Result<(), CmdError> {
    let base = base_counts(readings);
    dir.file("points.csv")?.write(|w| write_points(w, readings, &base))?;
    let top = readings.iter().map(|r| r.count - base[&r.electrode]).max().unwrap_or(0);
    output::write_fit_csv(dir, &s.pooled, 1.0, top)?;
    let plot = Plot {
        title: format!(
            "Measurement study: {}, pooled fit",
            counted(s.electrodes.len(), "electrode")
        ),
        x_label: "actuations since the healthy reading".into(),
        y_label: "relative EWOD force (V/Vₐ)²".into(),
        series: base
            .keys()
            .map(|e| crate::study::plot::Points {
                label: format!("electrode {e}"),
                points: readings
                    .iter()
                    .filter(|r| r.electrode == *e)
                    .map(|r| ((r.count - base[&r.electrode]) as f64, r.force))
                    .collect(),
            })
            .collect(),
        curve: output::curve(&s.pooled, 1.0, top),
        fit_note: output::fit_note(&s.pooled),
    };
    output::write_plot(dir, &plot)
}

fn write_points(
    out: &mut dyn Write,
    readings: &[Reading],
    base: &std::collections::BTreeMap<Coord, u64>,
) -> std::io::Result<()> {
    writeln!(out, "row,col,count,since_healthy,rc_s,force")?;
    for r in readings {
        let since = r.count - base[&r.electrode];
        writeln!(
            out,
            "{},{},{},{since},{:e},{:.6}",
            r.electrode.row, r.electrode.col, r.count, r.rc, r.force
        )?;
    }
    Ok(())
}

/// "1 electrode", "3 electrodes".
fn counted(n: usize, noun: &str) -> String {
    format!("{n} {noun}{}", if n == 1 { "" } else { "s" })
}
