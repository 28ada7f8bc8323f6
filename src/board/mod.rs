//! Boards (what energises electrodes) and droplet sensors (what sees droplets): the traits the
//! engine drives, and their simulator implementation.

pub mod chain;
#[cfg(feature = "pi")]
pub mod pi;
pub mod shift_register;
pub mod virtual_chain;

use crate::chip::Coord;
use crate::interlock::CheckedFrame;
use crate::sim::Simulator;
use std::sync::{Arc, Mutex, MutexGuard};

/// Errors from a board backend.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardError {
    /// A write on the SPI bus failed, with the bus's own kind of error.
    #[error("board I/O failed: {what}: {kind:?}")]
    Spi {
        /// What was being done.
        what: &'static str,
        /// The bus's error kind.
        kind: embedded_hal::spi::ErrorKind,
    },
    /// A GPIO pin could not be set, with the pin's own kind of error.
    #[error("board I/O failed: {what}: {kind:?}")]
    Pin {
        /// What was being done.
        what: &'static str,
        /// The pin's error kind.
        kind: embedded_hal::digital::ErrorKind,
    },
    /// The Pi's GPIO or SPI device could not be opened.
    #[error("board I/O failed: {link}: {detail}")]
    Open {
        /// "GPIO" or "SPI".
        link: &'static str,
        /// The driver's message.
        detail: String,
    },
    /// The wiring names a bus or chip select the Pi does not have.
    #[error("board wiring: {0}")]
    Wiring(String),
    /// The backend cannot do this (e.g. lower a voltage without a mechanism).
    #[error("{0}")]
    Unsupported(String),
}

/// Errors from a droplet sensor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// No image could be taken.
    #[error("camera lost: {0}")]
    Lost(String),
    /// Detection could not decide where droplets are.
    #[error("detection ambiguous: {0}")]
    Ambiguous(String),
    /// The frame shows nothing a droplet could be seen in (dark or overexposed).
    #[error("camera sees nothing usable: {0}")]
    Blind(String),
    /// The sensor has no camera to register (the simulator seen directly).
    #[error("this sensor has no camera (start the console with --camera, or on the bench with --backend pi)")]
    NoCamera,
    /// New registration corners were refused; the old ones stay.
    #[error("corners refused: {0}")]
    Corners(String),
}

/// What the console shows of a camera: where the array's corners are and, when asked, a small
/// picture of the last frame with the registered grid drawn over it.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraView {
    /// Image points `[x, y]` of the array's top-left, top-right, bottom-right, bottom-left corners.
    pub corners: [[f64; 2]; 4],
    /// The camera's frame size `[width, height]`, pixels.
    pub resolution: [u32; 2],
    /// The last frame scaled down, with the grid drawn over it (none before the first frame or
    /// when not asked for).
    pub thumbnail: Option<Thumbnail>,
}

/// A small RGB picture, row-major, three bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Thumbnail {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Thumbnail {
    /// The colour at (`x`, `y`); black outside the picture.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        if x >= self.width || y >= self.height {
            return [0; 3];
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// Something that energises electrodes: the simulator or the relay driver on the Pi.
pub trait Board: Send {
    /// Energises a checked frame for one cycle, then de-energises it.
    fn apply(&mut self, frame: &CheckedFrame) -> Result<(), BoardError>;
    /// De-energises every electrode and reservoir relay.
    fn all_off(&mut self) -> Result<(), BoardError>;
    /// Sets electrode `c`'s drive to `ratio` = V/Va (1.0 = nominal). Callers check the limits.
    fn set_voltage_ratio(&mut self, c: Coord, ratio: f64) -> Result<(), BoardError>;
    /// A short description for the console ("simulator", "pi: spi0.0, 6 registers").
    fn describe(&self) -> String;
    /// Tells the board the actuation counts its chip had when last used (from the store). A
    /// real chip keeps its wear itself; the simulator takes the counts as its own.
    fn restore_counts(&mut self, _counts: &[u64]) {}
}

/// Something that reports where droplets are: the simulator or the camera pipeline.
pub trait DropletSensor: Send {
    /// Positions of every droplet on the array (unordered; ids are the engine's business).
    fn observe(&mut self) -> Result<Vec<Coord>, SensorError>;

    /// The camera this sensor sees through, if it is one.
    fn camera(&mut self) -> Option<&mut dyn Camera> {
        None
    }
}

/// What the console does with a camera: shows its view and moves its registration's corners.
pub trait Camera {
    /// The registration and, when `thumbnail` gives a box `(width, height)`, the last frame
    /// fitted into it with the grid drawn over it.
    fn view(&mut self, thumbnail: Option<(u32, u32)>) -> CameraView;

    /// Moves registration corner `corner` (0 top-left, 1 top-right, 2 bottom-right, 3
    /// bottom-left) by (`dx`, `dy`) camera pixels; returns the corners now in use. Refused, with
    /// the old corners kept, when the corners make no array.
    fn nudge_corner(&mut self, corner: usize, dx: f64, dy: f64) -> Result<[[f64; 2]; 4], SensorError>;
}

/// The simulator's true health, for the oracle router and the console's true-health view: only
/// a simulated backend has one.
pub trait HealthTruth: Send {
    /// Writes the true health of every electrode, row-major, into `out`.
    fn truth_into(&self, out: &mut Vec<f64>);
}

/// A shared handle on one simulator, used as the board and as the sensor.
#[derive(Debug, Clone)]
pub struct SimChip(Arc<Mutex<Simulator>>);

impl SimChip {
    /// Wraps a simulator.
    pub fn new(sim: Simulator) -> Self {
        Self(Arc::new(Mutex::new(sim)))
    }

    /// Locks the simulator (a poisoned lock is recovered: the simulator holds no invariants a
    /// panic elsewhere could break half-way).
    pub fn lock(&self) -> MutexGuard<'_, Simulator> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The file named by `DMFB_SIM_TRACE`, if any: the simulated board appends one line per frame
/// it is sent, as a bench's logic analyser would see it (the crash tests compare it with the
/// store's log).
fn sim_trace() -> Option<&'static Mutex<std::fs::File>> {
    static TRACE: std::sync::OnceLock<Option<Mutex<std::fs::File>>> = std::sync::OnceLock::new();
    TRACE
        .get_or_init(|| {
            let path = std::env::var_os("DMFB_SIM_TRACE")?;
            let file = std::fs::OpenOptions::new().create(true).append(true).open(path).ok()?;
            Some(Mutex::new(file))
        })
        .as_ref()
}

impl Board for SimChip {
    fn apply(&mut self, frame: &CheckedFrame) -> Result<(), BoardError> {
        self.lock().apply(frame.frame());
        if let Some(trace) = sim_trace() {
            use std::io::Write;
            let on: Vec<String> = frame
                .frame()
                .electrodes
                .iter()
                .map(|e| format!("{}:{}", e.row, e.col))
                .collect();
            let mut f = trace.lock().unwrap_or_else(|e| e.into_inner());
            let _ = writeln!(f, "{}", on.join(" "));
        }
        Ok(())
    }

    fn all_off(&mut self) -> Result<(), BoardError> {
        Ok(())
    }

    fn set_voltage_ratio(&mut self, c: Coord, ratio: f64) -> Result<(), BoardError> {
        self.lock().set_voltage_ratio(c, ratio);
        Ok(())
    }

    fn describe(&self) -> String {
        "simulator".into()
    }

    fn restore_counts(&mut self, counts: &[u64]) {
        self.lock().restore_counts(counts);
    }
}

impl DropletSensor for SimChip {
    fn observe(&mut self) -> Result<Vec<Coord>, SensorError> {
        Ok(self.lock().droplets().iter().map(|d| d.pos).collect())
    }
}

impl HealthTruth for SimChip {
    fn truth_into(&self, out: &mut Vec<f64>) {
        self.lock().true_health_into(out);
    }
}
