//! Chip files from other tools turned into profiles (`dmfb profile import`): PurpleDrop board
//! definitions (JSON), Puddle architecture files (JSON or YAML), OpenDrop `hardware_def.h` fluxel
//! tables, MicroDrop device SVGs and BioViz `.bio` grids, each read as the format's public
//! documentation and sources describe it. What a format says that a profile cannot hold is reported, never guessed.

mod bioviz;
mod microdrop;
mod opendrop;
mod puddle;
mod purpledrop;

use super::{Profile, ProfileError, Wiring};
use crate::chip::Coord;
use std::path::Path;

/// The formats `dmfb profile import` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// A PurpleDrop board definition (JSON: `layout.grid` or `layout.grids`, peripherals,
    /// registration control points).
    Purpledrop,
    /// A Puddle architecture file (JSON or YAML: `board` rows of pin numbers with holes,
    /// `peripherals` keyed by "y, x").
    Puddle,
    /// An OpenDrop firmware `hardware_def.h` (the `FluxelID[width][height]` table of driver
    /// outputs).
    Opendrop,
    /// A MicroDrop device SVG (the `Device` layer's electrode shapes with `data-channels`).
    Microdrop,
    /// A BioViz/BioGram `.bio` file (grid, blockages, dispensers, sinks, detectors, pin
    /// assignments).
    Bioviz,
}

impl Format {
    /// The format's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Format::Purpledrop => "purpledrop",
            Format::Puddle => "puddle",
            Format::Opendrop => "opendrop",
            Format::Microdrop => "microdrop",
            Format::Bioviz => "bioviz",
        }
    }
}

/// An imported profile with what could not be carried over.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The profile (validated).
    pub profile: Profile,
    /// One line per thing of the file not mapped, or mapped by a stated convention.
    pub notes: Vec<String>,
}

/// Why a file cannot be imported.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImportError {
    /// The file cannot be read.
    #[error("{path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The file is not of the format, or is malformed at a place.
    #[error("{path}: {at}: {reason}")]
    Malformed {
        /// The file.
        path: String,
        /// Where: a line, or a JSON key path.
        at: String,
        /// What is wrong.
        reason: String,
    },
    /// The file describes a chip a profile cannot hold (non-square electrodes, several pitches).
    #[error("{path}: {reason} (not mapped: a profile describes one square grid)")]
    NotMapped {
        /// The file.
        path: String,
        /// What cannot be mapped.
        reason: String,
    },
    /// The profile made from the file is not valid.
    #[error("{0}")]
    Invalid(String),
}

/// The largest chip file read.
pub const MAX_BYTES: u64 = 4 << 20;

/// Reads `path` as `format` and builds a profile named `name`; camera corners from a PurpleDrop
/// registration need the camera's `resolution`.
pub fn import(path: &Path, format: Format, name: &str, resolution: Option<[u32; 2]>) -> Result<Imported, ImportError> {
    let file = path.display().to_string();
    let text = read_text(path, &file)?;
    import_text(&text, &file, format, name, resolution)
}

/// [`import`] of a chip file's text already read (`file` names it in errors).
pub fn import_text(
    text: &str,
    file: &str,
    format: Format,
    name: &str,
    resolution: Option<[u32; 2]>,
) -> Result<Imported, ImportError> {
    if text.len() as u64 > MAX_BYTES {
        return Err(ImportError::Read {
            path: file.into(),
            reason: format!("larger than {MAX_BYTES} bytes: not a chip file"),
        });
    }
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let draft = match format {
        Format::Purpledrop => purpledrop::parse(text, file, resolution)?,
        Format::Puddle => puddle::parse(text, file)?,
        Format::Opendrop => opendrop::parse(text, file)?,
        Format::Microdrop => microdrop::parse(text, file)?,
        Format::Bioviz => bioviz::parse(text, file)?,
    };
    draft.finish(name, file)
}

fn read_text(path: &Path, file: &str) -> Result<String, ImportError> {
    use std::io::Read;
    let fail = |reason: String| ImportError::Read {
        path: file.into(),
        reason,
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| fail(e.to_string()))?;
    if bytes.len() as u64 > MAX_BYTES {
        return Err(fail(format!("larger than {MAX_BYTES} bytes: not a chip file")));
    }
    String::from_utf8(bytes).map_err(|e| fail(format!("not UTF-8 text: {e}")))
}

/// What a parser found, before it becomes a profile.
#[derive(Debug, Default)]
struct Draft {
    rows: usize,
    cols: usize,
    missing: Vec<Coord>,
    /// Electrode → driver pin.
    pins: Vec<(Coord, usize)>,
    /// (id, reagent, port, pins, sink).
    reservoirs: Vec<(String, String, Coord, Vec<usize>, bool)>,
    /// (name, kind, origin, size).
    modules: Vec<(String, super::ModuleKind, Coord, [usize; 2])>,
    camera: Option<super::Camera>,
    notes: Vec<String>,
}

impl Draft {
    /// The profile, checked by the same validation a profile file gets.
    fn finish(mut self, name: &str, file: &str) -> Result<Imported, ImportError> {
        let mut p = Profile::minimal(self.rows.max(1), self.cols.max(1));
        p.name = name.to_string();
        p.description = format!("imported from {file}");
        p.grid.rows = self.rows;
        p.grid.cols = self.cols;
        p.grid.missing = self.missing.iter().map(|c| [c.row, c.col]).collect();
        p.reservoirs = self
            .reservoirs
            .iter()
            .map(|(id, reagent, port, pins, sink)| super::Reservoir {
                id: id.clone(),
                reagent: reagent.clone(),
                port: [port.row, port.col],
                relays: pins.len().max(1),
                kind: if *sink {
                    super::ReservoirKind::Sink
                } else {
                    super::ReservoirKind::Source
                },
            })
            .collect();
        p.modules = self
            .modules
            .iter()
            .map(|(name, kind, at, size)| super::ModuleSpec {
                name: name.clone(),
                origin: [at.row, at.col],
                size: *size,
                kind: *kind,
            })
            .collect();
        p.wiring = self.wiring();
        p.camera = self.camera.take();
        self.notes.push(format!(
            "[drive] is dmfb's default ({} Vpp, {} Hz, {} ms cycles, duty-cycle lowering): set it for the bench",
            p.drive.vpp, p.drive.frequency_hz, p.drive.cycle_ms
        ));
        let text = toml::to_string(&p).map_err(|e| ImportError::Invalid(e.to_string()))?;
        let profile = Profile::from_toml(&text, &format!("{file} (imported)")).map_err(|e| match e {
            ProfileError::Invalid { .. } | ProfileError::Parse { .. } | ProfileError::Io { .. } => {
                ImportError::Invalid(e.to_string())
            }
        })?;
        Ok(Imported {
            profile,
            notes: self.notes,
        })
    }

    /// The chain wiring from the pins, when every electrode has one; else a note.
    fn wiring(&mut self) -> Option<Wiring> {
        let electrodes = self.rows * self.cols - self.missing.len();
        if self.pins.is_empty() {
            self.notes
                .push("no pin numbers: [wiring] left out (row-major default)".into());
            return None;
        }
        if self.pins.len() < electrodes {
            self.notes.push(format!(
                "{} of {electrodes} electrodes have a pin: [wiring] left out (row-major default)",
                self.pins.len()
            ));
            return None;
        }
        let top = self
            .pins
            .iter()
            .map(|p| p.1)
            .chain(self.reservoirs.iter().flat_map(|r| r.3.iter().copied()))
            .max()
            .unwrap_or(0);
        // Reservoirs the file gives no pins take the chain's next bits, after the highest pin.
        let pinless: usize = self.reservoirs.iter().filter(|r| r.3.is_empty()).map(|_| 1).sum();
        let registers = (top + 1 + pinless).div_ceil(8);
        self.notes.push(format!(
            "driver pins are written as 74HC595 chain bits one to one ({registers} registers); check them against the bench's wiring"
        ));
        if pinless > 0 {
            self.notes.push(format!(
                "{pinless} reservoir(s) have no pin in the file: each is given the chain's next bit after pin {top}"
            ));
        }
        Some(Wiring {
            registers,
            bit_order: super::BitOrder::default(),
            electrode_bits: self.pins.iter().map(|(c, b)| [c.row, c.col, *b]).collect(),
            reservoir_bits: self
                .reservoirs
                .iter()
                .filter(|r| !r.3.is_empty())
                .map(|r| (r.0.clone(), r.3.clone()))
                .collect(),
            rail_bits: Vec::new(),
            interface: super::Interface::default(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("dmfb-import-{}-{name}", std::process::id()));
        std::fs::write(&p, text).expect("write");
        p
    }

    #[test]
    fn a_file_too_large_or_not_text_is_refused() {
        let p = write("bin.json", "\u{0}\u{ff}");
        std::fs::write(&p, [0xffu8, 0xfe, 0x00]).expect("write");
        let e = import(&p, Format::Purpledrop, "x", None).expect_err("binary");
        let _ = std::fs::remove_file(&p);
        assert!(e.to_string().contains("not UTF-8"), "{e}");
    }
}
