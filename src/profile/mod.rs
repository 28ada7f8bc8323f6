//! Chip profiles: one TOML file per chip describing its grid, reservoirs, modules, drive,
//! wiring, camera and simulator settings; loaded with serde and validated with clear errors.

mod edit;
pub mod import;
mod pins;
mod validate;

use crate::chip::{Coord, Grid, Rect};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use edit::{write_camera_corners, write_wear_law};
pub use validate::{MAX_SIDE, MAX_VPP, convex_clockwise, validate};

/// The default profile, embedded so `dmfb` works from any directory.
pub const DEFAULT_PROFILE_TOML: &str = include_str!("../../profiles/sim-10x10.toml");
/// The name shown for the embedded default profile.
pub const DEFAULT_PROFILE_NAME: &str = "profiles/sim-10x10.toml (embedded)";

/// Errors from loading or validating a profile; each names the file, the key and the value.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The file could not be read.
    #[error("{file}: cannot read profile: {source}")]
    Io {
        /// The profile path.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown key, wrong type).
    #[error("{file}: {message}")]
    Parse {
        /// The profile path.
        file: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A value is out of range or inconsistent with the rest of the profile.
    #[error("{file}: {key} = '{value}': {reason}")]
    Invalid {
        /// The profile path.
        file: String,
        /// The dotted key path, e.g. `grid.rows` or `reservoirs[2].port`.
        key: String,
        /// The offending value as written.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// A complete, validated chip profile.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Short name of the chip.
    pub name: String,
    /// Free text shown in the console.
    #[serde(default)]
    pub description: String,
    /// The chip's serial, the id the store keeps its wear under (default: backend and name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub serial: Option<String>,
    /// The electrode array.
    pub grid: GridSpec,
    /// Reservoirs on the edges that dispense droplets.
    #[serde(default)]
    pub reservoirs: Vec<Reservoir>,
    /// Fixed modules (detectors, heaters): electrode regions routing must avoid.
    #[serde(default)]
    pub modules: Vec<ModuleSpec>,
    /// Drive voltage, frequency and cycle timing.
    pub drive: Drive,
    /// The 74HC595 chain wiring; a row-major default is derived when absent.
    #[serde(default)]
    pub wiring: Option<Wiring>,
    /// The camera above the chip.
    #[serde(default)]
    pub camera: Option<Camera>,
    /// Simulator settings (degradation model, seed).
    #[serde(default)]
    pub simulator: SimulatorSpec,
    /// How the engine supervises routing (stalls).
    #[serde(default)]
    pub routing: RoutingSpec,
    /// Where the profile was loaded from (not part of the file).
    #[serde(skip)]
    pub source: PathBuf,
}

/// The largest profile file read (a profile is a few kilobytes; this stops `/dev/zero`).
pub const MAX_PROFILE_BYTES: u64 = 1 << 20;

/// `text` cut to at most `max` characters, with an ellipsis when cut (a parser message can quote
/// a whole huge line).
/// Input text as an error may echo it: at most 80 characters, control characters (NUL, escape
/// sequences, bidirectional overrides) shown escaped, so a message never carries megabytes or
/// terminal controls of a file.
pub fn shown(text: &str) -> String {
    let safe: String = text
        .chars()
        .flat_map(|c| {
            let hidden = c.is_control() || is_bidi_control(c);
            let escaped: Vec<char> = if hidden { c.escape_unicode().collect() } else { vec![c] };
            escaped
        })
        .collect();
    shortened(&safe, 80)
}

/// The Unicode bidirectional controls (embeddings, overrides, isolates, marks), which reorder
/// what a terminal shows.
pub fn is_bidi_control(c: char) -> bool {
    matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200E}' | '\u{200F}' | '\u{061C}')
}

fn shortened(text: &str, max: usize) -> String {
    if text.chars().count() <= max {
        return text.to_string();
    }
    let mut s: String = text.chars().take(max).collect();
    s.push_str(" …");
    s
}

/// `[routing]`: how the engine supervises routed droplets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoutingSpec {
    /// Cycles a routed droplet may wait without a move (no safe move, a blocked destination)
    /// before the engine reports it stalled; at three times this it gives up the task and says why.
    #[serde(default = "default_stall_cycles")]
    pub stall_cycles: u64,
}

fn default_stall_cycles() -> u64 {
    8
}

impl Default for RoutingSpec {
    fn default() -> Self {
        Self {
            stall_cycles: default_stall_cycles(),
        }
    }
}

/// `[grid]`: the array size and its missing electrodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Electrodes absent from the layout, as `[row, col]`.
    #[serde(default)]
    pub missing: Vec<[usize; 2]>,
}

/// `[[reservoirs]]`: a reservoir on the chip edge.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reservoir {
    /// Identifier used on the command line and in the console (e.g. `R1`).
    pub id: String,
    /// What it holds.
    #[serde(default)]
    pub reagent: String,
    /// The edge electrode it dispenses onto, `[row, col]`.
    pub port: [usize; 2],
    /// Number of relays the reservoir uses (the fabricated chip has two per reservoir).
    #[serde(default = "one")]
    pub relays: usize,
    /// Whether it dispenses (`source`, the default) or only takes droplets in (`sink`: waste or
    /// output). Any reservoir can take a droplet back in; a sink holds nothing to dispense.
    #[serde(default)]
    pub kind: ReservoirKind,
}

/// What a reservoir is for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReservoirKind {
    /// Holds a reagent and dispenses it.
    #[default]
    Source,
    /// Takes droplets in (waste, collected output); cannot dispense.
    Sink,
}

fn one() -> usize {
    1
}

/// `[[modules]]`: a fixed module, a named rectangle of electrodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleSpec {
    /// Module name (e.g. `detector`).
    pub name: String,
    /// Top-left electrode `[row, col]`.
    pub origin: [usize; 2],
    /// Size `[rows, cols]`.
    pub size: [usize; 2],
    /// What the module does. `obstacle` (the default) is an area routing always avoids; the
    /// other kinds are areas an assay uses (routing avoids them only while they are in use).
    #[serde(default)]
    pub kind: ModuleKind,
}

/// What a module is for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModuleKind {
    /// Electrodes routing never uses (a fixed module of another kind of operation).
    #[default]
    Obstacle,
    /// A mixing area: a droplet is shuttled round a loop of its electrodes.
    Mixer,
    /// A detection site (optical detector, camera region): a droplet dwells there.
    Detector,
    /// A magnet zone: beads are held there while the supernatant is split off.
    Magnet,
    /// A heater zone for incubation.
    Heater,
    /// A storage area where droplets wait between operations.
    Storage,
}

impl ModuleKind {
    /// The kind as written in a profile.
    pub fn name(self) -> &'static str {
        match self {
            ModuleKind::Obstacle => "obstacle",
            ModuleKind::Mixer => "mixer",
            ModuleKind::Detector => "detector",
            ModuleKind::Magnet => "magnet",
            ModuleKind::Heater => "heater",
            ModuleKind::Storage => "storage",
        }
    }
}

/// `[drive]`: the actuation source and cycle timing.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    /// Nominal drive voltage Va, volts peak-to-peak.
    pub vpp: f64,
    /// AC drive frequency, Hz.
    pub frequency_hz: f64,
    /// Actuation cycle time, milliseconds.
    pub cycle_ms: u64,
    /// Lowest voltage an electrode may be set to, Vpp.
    pub vpp_min: f64,
    /// Highest voltage an electrode may be set to, Vpp (≥ `vpp`).
    pub vpp_max: f64,
    /// How an electrode's voltage can be lowered.
    #[serde(default)]
    pub lowering: Lowering,
    /// Most electrodes energised at once (0 = no limit beyond the array).
    #[serde(default)]
    pub max_energised: usize,
    /// Energise a grounding vector between cycles to bleed residual charge.
    #[serde(default)]
    pub ground_between_cycles: bool,
}

/// How per-electrode voltage is lowered on this bench.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Lowering {
    /// The bench cannot lower an electrode's voltage.
    #[default]
    None,
    /// A second relay bank moves chosen electrodes onto a lower-voltage rail.
    Rail {
        /// The rail's voltage, Vpp.
        rail_vpp: f64,
    },
    /// The electrode is driven with a reduced duty cycle (effective force ∝ duty).
    DutyCycle,
}

/// Bit order in which frames are shifted into the chain.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BitOrder {
    /// The bit for the last output of the last register is shifted first (datasheet default).
    #[default]
    MsbFirst,
    /// The bit for output QA of the first register is shifted first.
    LsbFirst,
}

/// `[wiring]`: the 74HC595 chain that drives the relays.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wiring {
    /// Number of 8-bit registers in the chain.
    pub registers: usize,
    /// Shift order.
    #[serde(default)]
    pub bit_order: BitOrder,
    /// Explicit electrode → chain bit map, `[row, col, bit]`; empty means row-major from bit 0.
    #[serde(default)]
    pub electrode_bits: Vec<[usize; 3]>,
    /// Explicit reservoir → chain bits map; missing reservoirs follow the electrodes in order.
    #[serde(default)]
    pub reservoir_bits: std::collections::BTreeMap<String, Vec<usize>>,
    /// Bits of the low-voltage rail relay bank, `[row, col, bit]` (rail lowering only).
    #[serde(default)]
    pub rail_bits: Vec<[usize; 3]>,
    /// How the Pi talks to the chain.
    #[serde(default)]
    pub interface: Interface,
}

/// The Pi's connection to the shift-register chain.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Interface {
    /// Hardware SPI: MOSI → SER, SCLK → SRCLK; a GPIO latch (RCLK) and optional OE.
    Spi {
        /// SPI bus number.
        bus: u8,
        /// Chip-select line.
        chip_select: u8,
        /// Clock rate in Hz.
        clock_hz: u32,
        /// BCM pin wired to RCLK (latch).
        latch_pin: u8,
        /// BCM pin wired to OE (active low), if any.
        #[serde(default)]
        oe_pin: Option<u8>,
    },
    /// Bit-banged GPIO.
    Gpio {
        /// BCM pin wired to SER.
        data_pin: u8,
        /// BCM pin wired to SRCLK.
        clock_pin: u8,
        /// BCM pin wired to RCLK.
        latch_pin: u8,
        /// BCM pin wired to OE (active low), if any.
        #[serde(default)]
        oe_pin: Option<u8>,
    },
}

impl Default for Interface {
    fn default() -> Self {
        Interface::Spi {
            bus: 0,
            chip_select: 0,
            clock_hz: 1_000_000,
            latch_pin: 25,
            oe_pin: Some(24),
        }
    }
}

/// `[camera]`: the camera above the chip and the array's corners in its image.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Device path or index, e.g. `/dev/video0`.
    pub device: String,
    /// Capture resolution `[width, height]`.
    pub resolution: [u32; 2],
    /// Image points `[x, y]` of the array's top-left, top-right, bottom-right, bottom-left corners.
    pub corners: [[f64; 2]; 4],
    /// The occupancy score from which detection against a reference frame calls an electrode
    /// occupied on this board, learnt by `dmfb calibrate --droplet` against one (default 1.0,
    /// tuned for dyed droplets); single-frame detection keeps the default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold: Option<f32>,
}

impl Camera {
    /// The scores `threshold` may take.
    pub const THRESHOLD_RANGE: std::ops::RangeInclusive<f32> = 0.05..=20.0;
}

/// Degradation curve used by the simulator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DegradationModel {
    /// The paper's simulator: d = τ^⌊n/step⌋.
    #[default]
    Discrete,
    /// The fitted form: d = τ^(2n/c).
    Continuous,
}

/// Which electrode's health decides whether a move succeeds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MoveModel {
    /// The electrode the droplet is on (the paper's model).
    #[default]
    Source,
    /// The energised electrode the droplet moves onto.
    Target,
}

/// `[simulator]`: the simulated chip's degradation and seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorSpec {
    /// Range τ is drawn from, per electrode.
    #[serde(default = "default_tau")]
    pub tau_range: [f64; 2],
    /// Range c is drawn from (continuous model), per electrode.
    #[serde(default = "default_c")]
    pub c_range: [f64; 2],
    /// Actuations per degradation step (discrete model).
    #[serde(default = "default_step")]
    pub actuations_per_step: u32,
    /// Fraction of electrodes that degrade.
    #[serde(default = "default_frac")]
    pub degrade_frac: f64,
    /// Degradation curve.
    #[serde(default)]
    pub degradation: DegradationModel,
    /// Move model.
    #[serde(default)]
    pub move_model: MoveModel,
    /// RNG seed.
    #[serde(default)]
    pub seed: u64,
    /// The drive at which the simulated chip's healthy electrodes move every droplet, Vpp
    /// (absent: [`FULL_FORCE_VPP`]); the EWOD force goes with (V / this)², so the profile's
    /// drive.vpp and any lowered drive act on the simulated chip as on a real one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub full_force_vpp: Option<f64>,
}

/// The simulated chip's full-force drive unless a profile says otherwise: the paper's bench,
/// 200 Vpp.
pub const FULL_FORCE_VPP: f64 = 200.0;

impl SimulatorSpec {
    /// The drive at which the simulated chip moves every droplet on a healthy electrode, Vpp.
    pub fn full_force(&self) -> f64 {
        self.full_force_vpp.unwrap_or(FULL_FORCE_VPP)
    }

    /// The share of full force a drive of `vpp` gives on the simulated chip: (V / full)², at
    /// most 1.
    pub fn force(&self, vpp: f64) -> f64 {
        (vpp / self.full_force()).powi(2).clamp(0.0, 1.0)
    }
}

fn default_tau() -> [f64; 2] {
    [0.5, 0.7]
}
fn default_c() -> [f64; 2] {
    [500.0, 800.0]
}
fn default_step() -> u32 {
    250
}
fn default_frac() -> f64 {
    0.5
}

impl Default for SimulatorSpec {
    fn default() -> Self {
        Self {
            tau_range: default_tau(),
            c_range: default_c(),
            actuations_per_step: default_step(),
            degrade_frac: default_frac(),
            degradation: DegradationModel::default(),
            move_model: MoveModel::default(),
            seed: 0,
            full_force_vpp: None,
        }
    }
}

impl Profile {
    /// Loads and validates a profile file.
    pub fn load(path: &Path) -> Result<Profile, ProfileError> {
        use std::io::Read;
        let file = path.display().to_string();
        let io = |source| ProfileError::Io {
            file: file.clone(),
            source,
        };
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_PROFILE_BYTES + 1).read_to_end(&mut bytes))
            .map_err(io)?;
        if bytes.len() as u64 > MAX_PROFILE_BYTES {
            return Err(ProfileError::Parse {
                file,
                message: format!("larger than {MAX_PROFILE_BYTES} bytes: not a chip profile"),
            });
        }
        let text = String::from_utf8(bytes).map_err(|e| ProfileError::Parse {
            file: file.clone(),
            message: format!("not UTF-8 text: {e}"),
        })?;
        Self::from_toml(&text, &file).map(|mut p| {
            p.source = path.to_path_buf();
            p
        })
    }

    /// Parses and validates profile text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Profile, ProfileError> {
        let mut profile: Profile = toml::from_str(text).map_err(|e| ProfileError::Parse {
            file: file.to_string(),
            message: shortened(e.to_string().trim_end(), 600),
        })?;
        profile.source = PathBuf::from(file);
        validate(&profile, file)?;
        Ok(profile)
    }

    /// The embedded default profile (`profiles/sim-10x10.toml`).
    pub fn default_embedded() -> Profile {
        // The embedded file is checked by the test suite, so this cannot fail in a built binary;
        // fall back to a minimal chip rather than panic if it ever did.
        Self::from_toml(DEFAULT_PROFILE_TOML, DEFAULT_PROFILE_NAME).unwrap_or_else(|_| Profile::minimal(10, 10))
    }

    /// Loads `path`, or the embedded default when `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Profile, ProfileError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::default_embedded()),
        }
    }

    /// A bare simulator profile of the given size (used for generated chips and as a fallback).
    pub fn minimal(rows: usize, cols: usize) -> Profile {
        Profile {
            name: format!("sim-{rows}x{cols}"),
            description: String::new(),
            serial: None,
            grid: GridSpec {
                rows,
                cols,
                missing: Vec::new(),
            },
            reservoirs: Vec::new(),
            modules: Vec::new(),
            drive: Drive {
                vpp: 200.0,
                frequency_hz: 1000.0,
                cycle_ms: 1000,
                vpp_min: 100.0,
                vpp_max: 200.0,
                lowering: Lowering::DutyCycle,
                max_energised: 0,
                ground_between_cycles: false,
            },
            wiring: None,
            camera: None,
            simulator: SimulatorSpec::default(),
            routing: RoutingSpec::default(),
            source: PathBuf::from("<generated>"),
        }
    }

    /// The electrode grid this profile describes.
    pub fn grid(&self) -> Grid {
        let missing: Vec<Coord> = self.grid.missing.iter().map(|m| Coord::new(m[0], m[1])).collect();
        Grid::with_missing(self.grid.rows, self.grid.cols, &missing)
    }

    /// The fixed modules as rectangles.
    pub fn module_rects(&self) -> Vec<Rect> {
        self.modules
            .iter()
            .map(|m| Rect {
                origin: Coord::new(m.origin[0], m.origin[1]),
                rows: m.size[0],
                cols: m.size[1],
            })
            .collect()
    }

    /// The modules of `kind` with their rectangles, in profile order.
    pub fn modules_of(&self, kind: ModuleKind) -> Vec<(&ModuleSpec, Rect)> {
        self.modules
            .iter()
            .zip(self.module_rects())
            .filter(|(m, _)| m.kind == kind)
            .collect()
    }

    /// Electrodes that are never routable, row-major: missing ones and the obstacle modules.
    pub fn fixed_blocked(&self) -> Vec<bool> {
        let grid = self.grid();
        let mut blocked = grid.missing_mask().to_vec();
        let obstacles = self.modules_of(ModuleKind::Obstacle);
        for c in obstacles.iter().flat_map(|(_, m)| m.cells().collect::<Vec<_>>()) {
            if grid.in_bounds(c) {
                blocked[grid.index(c)] = true;
            }
        }
        blocked
    }

    /// Port electrode of reservoir `i`.
    pub fn port(&self, i: usize) -> Option<Coord> {
        self.reservoirs.get(i).map(|r| Coord::new(r.port[0], r.port[1]))
    }

    /// Whether reservoir `i` can dispense (it exists and is not a sink).
    pub fn dispenses(&self, i: usize) -> bool {
        self.reservoirs.get(i).is_some_and(|r| r.kind == ReservoirKind::Source)
    }

    /// Index of the reservoir with identifier `id` (case-insensitive).
    pub fn reservoir_index(&self, id: &str) -> Option<usize> {
        self.reservoirs.iter().position(|r| r.id.eq_ignore_ascii_case(id))
    }

    /// The wiring to use: the profile's, or the row-major default.
    pub fn wiring_or_default(&self) -> Wiring {
        self.wiring.clone().unwrap_or_else(|| {
            let bits = self.grid.rows * self.grid.cols + self.reservoirs.iter().map(|r| r.relays).sum::<usize>();
            Wiring {
                registers: bits.div_ceil(8),
                bit_order: BitOrder::MsbFirst,
                electrode_bits: Vec::new(),
                reservoir_bits: Default::default(),
                rail_bits: Vec::new(),
                interface: Interface::default(),
            }
        })
    }

    /// Display name with the source path.
    pub fn label(&self) -> String {
        format!("{} ({})", self.name, self.source.display())
    }
}
