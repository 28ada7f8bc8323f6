//! The measurement study: oscilloscope readings of an electrode's RC charging (a charging time
//! or the effective capacitance, at an actuation count) turned into the relative EWOD force
//! F = (V/Va)², where V = Vpp(1 − e^(−t/RC)) is the voltage the electrode reaches in the hold
//! time t and Va the voltage it reached at its lowest count (its healthy reading).

use crate::chip::Coord;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// How the readings give an electrode's RC time constant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Charging {
    /// `charge_time_s` is the time to reach `threshold` of Vpp (a fraction in (0, 1)).
    Time {
        /// The fraction of Vpp the charging time was read at.
        threshold: f64,
    },
    /// `capacitance_f` is the effective capacitance, charged through `resistance` ohms.
    Capacitance {
        /// The series resistor, ohms.
        resistance: f64,
    },
}

/// One reading of the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reading {
    /// The electrode measured.
    pub electrode: Coord,
    /// Its actuation count when measured.
    pub count: u64,
    /// Its RC time constant, seconds.
    pub rc: f64,
    /// The relative EWOD force (V/Va)².
    pub force: f64,
    /// The line of the file it came from.
    pub line: u64,
}

/// Why a measurement file cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasureError {
    /// The file cannot be read.
    #[error("{path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// The header lacks a column, or names both reading columns.
    #[error("{path}: header: {reason} (columns: row,col,count and one of charge_time_s, capacitance_f)")]
    Header {
        /// The file.
        path: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A row cannot be parsed.
    #[error("{path}:{line}: {reason}")]
    Row {
        /// The file.
        path: String,
        /// The line.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// A value is out of its range.
    #[error("{path}:{line}: {column} = {value}: {reason}")]
    Value {
        /// The file.
        path: String,
        /// The line.
        line: u64,
        /// The column.
        column: &'static str,
        /// The value given.
        value: String,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The charging law is given a bad parameter.
    #[error("{flag} = {value}: {reason}")]
    Parameter {
        /// The flag.
        flag: &'static str,
        /// The value.
        value: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// An electrode has one count only, so it gives no change to fit.
    #[error(
        "{path}: electrode {electrode} is read at one count only ({count}); a fit needs readings at two counts or more"
    )]
    OneCount {
        /// The file.
        path: String,
        /// The electrode.
        electrode: Coord,
        /// Its one count.
        count: u64,
    },
    /// The file holds no readings.
    #[error("{path}: no readings")]
    Empty {
        /// The file.
        path: String,
    },
}

#[derive(Debug, Deserialize)]
struct Row {
    row: usize,
    col: usize,
    count: u64,
    charge_time_s: Option<f64>,
    capacitance_f: Option<f64>,
}

/// Most readings a measurement file may hold (an oscilloscope study takes hundreds).
pub const MAX_READINGS: usize = 100_000;

/// Reads `path` (CSV with a header: `row,col,count` and `charge_time_s` or `capacitance_f`;
/// other columns are ignored) and derives each reading's relative force for a hold time of
/// `hold_s` seconds.
pub fn read(path: &Path, charging: Charging, hold_s: f64) -> Result<Vec<Reading>, MeasureError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| MeasureError::Read {
        path: name.clone(),
        reason: e.to_string(),
    })?;
    read_from(std::io::BufReader::new(file), &name, charging, hold_s)
}

/// [`read`] from any reader; `name` names it in errors.
pub fn read_from(
    input: impl std::io::Read,
    name: &str,
    charging: Charging,
    hold_s: f64,
) -> Result<Vec<Reading>, MeasureError> {
    check_parameters(charging, hold_s)?;
    let name = name.to_string();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(input);
    check_header(&mut reader, &name, charging)?;
    let mut rcs = Vec::new();
    for (i, row) in reader.deserialize::<Row>().enumerate() {
        if i >= MAX_READINGS {
            return Err(MeasureError::Row {
                path: name,
                line: i as u64 + 2,
                reason: format!("more than {MAX_READINGS} readings: larger than any study dmfb fits"),
            });
        }
        let line_of = |e: &csv::Error| e.position().map_or(i as u64 + 2, |p| p.line());
        let row = row.map_err(|e| MeasureError::Row {
            path: name.clone(),
            line: line_of(&e),
            reason: row_reason(&e),
        })?;
        let line = i as u64 + 2;
        rcs.push((
            Coord::new(row.row, row.col),
            row.count,
            rc_of(&row, charging, &name, line)?,
            line,
        ));
    }
    if rcs.is_empty() {
        return Err(MeasureError::Empty { path: name });
    }
    forces(rcs, hold_s, &name)
}

fn check_parameters(charging: Charging, hold_s: f64) -> Result<(), MeasureError> {
    let bad = |flag, value, reason| Err(MeasureError::Parameter { flag, value, reason });
    if !(hold_s.is_finite() && hold_s > 0.0) {
        return bad("--hold", hold_s, "must be a positive number of seconds");
    }
    match charging {
        Charging::Time { threshold } if !(threshold > 0.0 && threshold < 1.0) => {
            bad("--threshold", threshold, "must be a fraction of Vpp between 0 and 1")
        }
        Charging::Capacitance { resistance } if !(resistance.is_finite() && resistance > 0.0) => {
            bad("--resistance", resistance, "must be a positive number of ohms")
        }
        _ => Ok(()),
    }
}

fn check_header<R: std::io::Read>(
    reader: &mut csv::Reader<R>,
    name: &str,
    charging: Charging,
) -> Result<(), MeasureError> {
    let header = reader.headers().map_err(|e| MeasureError::Read {
        path: name.into(),
        reason: e.to_string(),
    })?;
    let has = |c: &str| header.iter().any(|h| h == c);
    let fail = |reason: String| {
        Err(MeasureError::Header {
            path: name.into(),
            reason,
        })
    };
    if let Some(missing) = ["row", "col", "count"].into_iter().find(|c| !has(c)) {
        return fail(format!("no `{missing}` column"));
    }
    let (want, other) = match charging {
        Charging::Time { .. } => ("charge_time_s", "capacitance_f"),
        Charging::Capacitance { .. } => ("capacitance_f", "charge_time_s"),
    };
    if !has(want) {
        let hint = if has(other) {
            format!(
                "no `{want}` column; the file has `{other}`: give --reading {}",
                reading_flag(other)
            )
        } else {
            format!("no `{want}` column")
        };
        return fail(hint);
    }
    Ok(())
}

fn reading_flag(column: &str) -> &'static str {
    if column == "capacitance_f" {
        "capacitance"
    } else {
        "charge-time"
    }
}

fn row_reason(e: &csv::Error) -> String {
    match e.kind() {
        csv::ErrorKind::Deserialize { err, .. } => match err.field() {
            Some(f) => format!("column {}: {}", f + 1, err.kind()),
            None => err.kind().to_string(),
        },
        _ => e.to_string(),
    }
}

fn rc_of(row: &Row, charging: Charging, name: &str, line: u64) -> Result<f64, MeasureError> {
    let value_error = |column, value: f64, reason| MeasureError::Value {
        path: name.into(),
        line,
        column,
        value: value.to_string(),
        reason,
    };
    let positive = |column, v: Option<f64>| match v {
        Some(v) if v.is_finite() && v > 0.0 => Ok(v),
        Some(v) => Err(value_error(column, v, "must be a positive number")),
        None => Err(value_error(column, f64::NAN, "is empty")),
    };
    Ok(match charging {
        Charging::Time { threshold } => positive("charge_time_s", row.charge_time_s)? / -(1.0 - threshold).ln(),
        Charging::Capacitance { resistance } => positive("capacitance_f", row.capacitance_f)? * resistance,
    })
}

/// The relative force of each reading against its electrode's lowest-count reading(s).
fn forces(rcs: Vec<(Coord, u64, f64, u64)>, hold_s: f64, name: &str) -> Result<Vec<Reading>, MeasureError> {
    let reached = |rc: f64| 1.0 - (-hold_s / rc).exp();
    let mut span: BTreeMap<Coord, (u64, u64)> = BTreeMap::new();
    for &(e, n, ..) in &rcs {
        let s = span.entry(e).or_insert((n, n));
        *s = (s.0.min(n), s.1.max(n));
    }
    if let Some((&electrode, &(count, _))) = span.iter().find(|(_, s)| s.0 == s.1) {
        return Err(MeasureError::OneCount {
            path: name.into(),
            electrode,
            count,
        });
    }
    let mut healthy: BTreeMap<Coord, (f64, f64)> = BTreeMap::new();
    for &(e, _, rc, _) in rcs.iter().filter(|r| r.1 == span[&r.0].0) {
        let h = healthy.entry(e).or_default();
        *h = (h.0 + reached(rc), h.1 + 1.0);
    }
    Ok(rcs
        .into_iter()
        .map(|(electrode, count, rc, line)| {
            let (sum, k) = healthy[&electrode];
            Reading {
                electrode,
                count,
                rc,
                force: (reached(rc) * k / sum).powi(2),
                line,
            }
        })
        .collect())
}

/// The count each electrode's readings are taken from (its lowest).
pub fn base_counts(readings: &[Reading]) -> BTreeMap<Coord, u64> {
    let mut base = BTreeMap::new();
    for r in readings {
        let b = base.entry(r.electrode).or_insert(r.count);
        *b = (*b).min(r.count);
    }
    base
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A CSV in the temp directory, removed when dropped.
    struct TempCsv(std::path::PathBuf);

    impl Drop for TempCsv {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    fn file(text: &str) -> TempCsv {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("dmfb-measure-{}-{n}.csv", std::process::id()));
        std::fs::write(&p, text).expect("write");
        TempCsv(p)
    }

    #[test]
    fn a_longer_charge_gives_a_weaker_force_relative_to_the_healthy_reading() {
        let f = file("row,col,count,charge_time_s\n0,0,0,0.001\n0,0,500,0.002\n");
        let r = read(&f.0, Charging::Time { threshold: 0.632 }, 0.001).expect("read");
        assert_eq!(r[0].force, 1.0);
        let rc = |t: f64| t / -(1.0f64 - 0.632).ln();
        let v = |t: f64| 1.0 - (-0.001 / rc(t)).exp();
        assert!((r[1].force - (v(0.002) / v(0.001)).powi(2)).abs() < 1e-12);
        assert!(r[1].force < 1.0);
    }

    #[test]
    fn bad_files_name_the_line_and_column() {
        let time = Charging::Time { threshold: 0.632 };
        let f = file("row,col,count,charge_time_s\n0,0,0,0.001\n0,0,x,0.002\n");
        let e = read(&f.0, time, 0.001).expect_err("bad count").to_string();
        assert!(e.contains(":3:") && e.contains("column 3"), "{e}");
        let f = file("row,col,count,charge_time_s\n0,0,0,-1\n0,0,4,1\n");
        let e = read(&f.0, time, 0.001).expect_err("negative").to_string();
        assert!(e.contains(":2: charge_time_s = -1"), "{e}");
        let f = file("row,col,count,capacitance_f\n0,0,0,1e-9\n");
        let e = read(&f.0, time, 0.001).expect_err("wrong column").to_string();
        assert!(e.contains("--reading capacitance"), "{e}");
        let f = file("row,col,count,charge_time_s\n0,0,5,0.001\n");
        let e = read(&f.0, time, 0.001).expect_err("one count").to_string();
        assert!(e.contains("one count only"), "{e}");
        let f = file("row,col,count,charge_time_s\n");
        assert!(matches!(read(&f.0, time, 0.001), Err(MeasureError::Empty { .. })));
        assert!(matches!(
            read(&f.0, Charging::Time { threshold: 1.5 }, 0.001),
            Err(MeasureError::Parameter {
                flag: "--threshold",
                ..
            })
        ));
    }
}
