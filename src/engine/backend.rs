//! The one place that builds an engine for a backend, the board and the sensor chosen apart
//! ([`BackendSpec`]): the board is the simulator or the relay board (74HC595 driver on the Pi,
//! feature `pi`); the sensor is the simulator itself, the simulator seen through rendered frames
//! and the detector, recorded frames from image files, the V4L2 camera (feature `camera`), or
//! none (open loop: manual frames and voltages only, routing refused, said on screen).

use super::{Engine, EngineError};
use crate::board::{Board, DropletSensor, SimChip};
use crate::chip::Coord;
use crate::profile::{Profile, SimulatorSpec};
use crate::route::Router;
use crate::sim::Simulator;
use crate::vision::register::Registration;
use crate::vision::sensor::CameraSensor;
use crate::vision::source::{ImageFiles, SimFrames};
use crate::vision::synth::Conditions;
use crate::vision::{VisionError, camera_or_default};
use std::fmt;
use std::path::PathBuf;

/// What energises the electrodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    /// The simulator.
    Sim,
    /// The bench's relay board: 74HC595 driver on the Pi's SPI/GPIO (seen by its camera unless
    /// `--sensor` says otherwise).
    Pi,
}

/// What sees the droplets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SensorKind {
    /// The board's own: the simulator for `sim`, the camera for `pi`.
    #[default]
    Auto,
    /// The simulator's own positions (board `sim` only).
    Sim,
    /// The simulator seen through rendered frames and the detector (board `sim` only).
    Rendered,
    /// Recorded frames: the image files of `--frames` (a file or a folder, in name order).
    Frames,
    /// The V4L2 camera of the profile's `[camera]` section (feature `camera`).
    Camera,
    /// None: open loop. Manual frames and voltages work; routing is refused.
    None,
}

impl fmt::Display for SensorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SensorKind::Auto => "auto",
            SensorKind::Sim => "sim",
            SensorKind::Rendered => "rendered",
            SensorKind::Frames => "frames",
            SensorKind::Camera => "camera",
            SensorKind::None => "none",
        })
    }
}

/// A board and a sensor, chosen apart.
#[derive(Debug, Clone, PartialEq)]
pub struct BackendSpec {
    /// What energises the electrodes.
    pub board: BackendKind,
    /// What sees the droplets.
    pub sensor: SensorKind,
    /// The recorded frames, for [`SensorKind::Frames`].
    pub frames: Option<PathBuf>,
}

impl BackendSpec {
    /// `board` with its own sensor.
    pub fn of(board: BackendKind) -> Self {
        Self {
            board,
            sensor: SensorKind::Auto,
            frames: None,
        }
    }

    /// The sensor `Auto` stands for on this board.
    pub fn sensor(&self) -> SensorKind {
        match (self.sensor, self.board) {
            (SensorKind::Auto, BackendKind::Sim) => SensorKind::Sim,
            (SensorKind::Auto, BackendKind::Pi) => SensorKind::Camera,
            (s, _) => s,
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BackendKind::Sim => "sim",
            BackendKind::Pi => "pi",
        })
    }
}

/// Why a backend could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// The profile lacks what the backend needs.
    #[error("{0}")]
    Profile(String),
    /// This build lacks the feature a part needs.
    #[error("{part} needs a build with --features {feature}: cargo build --release --features {feature}")]
    NotBuilt {
        /// The board or sensor.
        part: &'static str,
        /// The cargo features, comma-separated.
        feature: &'static str,
    },
    /// A sensor that cannot see this board's chip.
    #[error("--sensor {sensor} sees only the simulator's chip; with --backend pi use --sensor camera, frames or none")]
    SimulatorSensor {
        /// The sensor asked for.
        sensor: SensorKind,
    },
    /// `--sensor frames` without `--frames`, or `--frames` with another sensor.
    #[error("--sensor frames reads the image files of --frames DIR, and --frames needs --sensor frames")]
    Frames,
    /// The hardware (SPI, GPIO, camera) could not be opened.
    #[error("{0}")]
    Hardware(String),
    /// The camera's registration or frames failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// The engine could not start.
    #[error(transparent)]
    Engine(#[from] EngineError),
}

/// An engine over a simulated `profile` chip with simulator settings `spec` and `seed`; the
/// chip handle comes back too, for placing droplets and reading the truth.
pub fn simulated(
    profile: Profile,
    spec: &SimulatorSpec,
    seed: u64,
    router: Box<dyn Router>,
) -> Result<(Engine, SimChip), EngineError> {
    let chip = SimChip::new(Simulator::with_spec(&profile, spec, seed));
    let engine = Engine::new(profile, Box::new(chip.clone()), Box::new(chip.clone()), router)?
        .with_truth(Box::new(chip.clone()));
    Ok((engine, chip))
}

/// An engine over a simulated chip that sees its droplets through the camera pipeline: frames
/// of the simulator rendered under `conditions`, registered from the profile's camera (or the
/// default view), and detected against a rendered frame of the empty chip. The simulator stays
/// the board and the source of truth.
pub fn simulated_camera(
    profile: Profile,
    spec: &SimulatorSpec,
    seed: u64,
    router: Box<dyn Router>,
    conditions: Conditions,
) -> Result<(Engine, SimChip), BackendError> {
    let chip = SimChip::new(Simulator::with_spec(&profile, spec, seed));
    let cam = camera_or_default(&profile);
    let size = (profile.grid.rows, profile.grid.cols);
    let reg = Registration::from_corners(cam.corners, size.0, size.1)?;
    let frames = SimFrames::new(chip.clone(), reg, cam.resolution, conditions);
    let reference = frames.reference();
    let sensor = CameraSensor::new(frames, cam.corners, size, Some(reference), None)?
        .with_missing(profile.grid().missing_mask());
    let engine =
        Engine::new(profile, Box::new(chip.clone()), Box::new(sensor), router)?.with_truth(Box::new(chip.clone()));
    Ok((engine, chip))
}

/// An engine for `backend` with its own sensor: the simulator with the profile's own settings,
/// or the bench's relay board and camera.
pub fn open(profile: Profile, backend: BackendKind, router: Box<dyn Router>) -> Result<Engine, BackendError> {
    Ok(build(profile, &BackendSpec::of(backend), router)?.engine)
}

/// A built backend: the engine, and the simulator's handle when the board is the simulator.
pub struct Built {
    /// The engine over the board and sensor.
    pub engine: Engine,
    /// The simulator (board `sim`).
    pub chip: Option<SimChip>,
}

impl BackendSpec {
    /// Refuses a sensor that cannot serve the board, and `--frames` without `--sensor frames`
    /// or the other way round (checked before anything is opened).
    pub fn check(&self) -> Result<(), BackendError> {
        let sensor = self.sensor();
        if (sensor == SensorKind::Frames) != self.frames.is_some() {
            return Err(BackendError::Frames);
        }
        if self.board == BackendKind::Pi && matches!(sensor, SensorKind::Sim | SensorKind::Rendered) {
            return Err(BackendError::SimulatorSensor { sensor });
        }
        Ok(())
    }
}

/// An engine over `spec`'s board and sensor, the simulator with the profile's own settings.
pub fn build(profile: Profile, spec: &BackendSpec, router: Box<dyn Router>) -> Result<Built, BackendError> {
    spec.check()?;
    let sensor = spec.sensor();
    match spec.board {
        BackendKind::Sim => simulator_board(profile, spec, sensor, router),
        BackendKind::Pi => {
            if sensor == SensorKind::Camera && !cfg!(all(feature = "pi", feature = "camera")) {
                return Err(BackendError::NotBuilt {
                    part: "the bench (--backend pi, seen by its camera)",
                    feature: "pi,camera",
                });
            }
            let board = relay_board(&profile)?;
            let seen = sensor_of(&profile, spec, sensor)?;
            let engine = engine_over(profile, board, seen, router)?;
            Ok(Built { engine, chip: None })
        }
    }
}

/// The simulator as the board, seen by `sensor`.
fn simulator_board(
    profile: Profile,
    spec: &BackendSpec,
    sensor: SensorKind,
    router: Box<dyn Router>,
) -> Result<Built, BackendError> {
    let sim = profile.simulator.clone();
    let seed = sim.seed;
    let (engine, chip) = match sensor {
        SensorKind::Sim | SensorKind::Auto => simulated(profile, &sim, seed, router)?,
        SensorKind::Rendered => simulated_camera(profile, &sim, seed, router, Conditions::default())?,
        _ => {
            let chip = SimChip::new(Simulator::with_spec(&profile, &sim, seed));
            let seen = sensor_of(&profile, spec, sensor)?;
            let engine = engine_over(profile, Box::new(chip.clone()), seen, router)?.with_truth(Box::new(chip.clone()));
            (engine, chip)
        }
    };
    Ok(Built {
        engine,
        chip: Some(chip),
    })
}

/// What a sensor other than the simulator's is: recorded frames, the V4L2 camera, or none.
enum Seen {
    Sensor(Box<dyn DropletSensor>),
    Blind,
}

/// The engine over `board` and what sees for it (open loop when nothing does).
fn engine_over(
    profile: Profile,
    board: Box<dyn Board>,
    seen: Seen,
    router: Box<dyn Router>,
) -> Result<Engine, EngineError> {
    match seen {
        Seen::Sensor(s) => Engine::new(profile, board, s, router),
        Seen::Blind => Ok(Engine::new(profile, board, Box::new(Blind), router)?.open_loop()),
    }
}

/// The sensor `sensor` for the chip of `profile`: recorded frames, the camera, or none.
fn sensor_of(profile: &Profile, spec: &BackendSpec, sensor: SensorKind) -> Result<Seen, BackendError> {
    let size = (profile.grid.rows, profile.grid.cols);
    match sensor {
        SensorKind::Frames => {
            let cam = camera_or_default(profile);
            let files = ImageFiles::open(spec.frames.as_deref().unwrap_or_else(|| std::path::Path::new(".")))?;
            let sensor = CameraSensor::new(files, cam.corners, size, None, cam.threshold)?
                .with_missing(profile.grid().missing_mask());
            Ok(Seen::Sensor(Box::new(sensor)))
        }
        SensorKind::Camera => Ok(Seen::Sensor(v4l2_camera(profile)?)),
        _ => Ok(Seen::Blind),
    }
}

/// No sensor: nothing is ever seen (open loop).
struct Blind;

impl DropletSensor for Blind {
    fn observe(&mut self) -> Result<Vec<Coord>, crate::board::SensorError> {
        Ok(Vec::new())
    }
}

/// The relay board on the Pi's SPI/GPIO.
#[cfg(feature = "pi")]
fn relay_board(profile: &Profile) -> Result<Box<dyn Board>, BackendError> {
    let board = crate::board::pi::open(profile).map_err(|e| {
        BackendError::Hardware(format!(
            "backend 'pi': cannot open the relay board ({e}); run on the Raspberry Pi wired to the chip (SPI enabled when [wiring] uses it)"
        ))
    })?;
    Ok(Box::new(board))
}

/// Without the `pi` feature, the relay board is a clear refusal.
#[cfg(not(feature = "pi"))]
fn relay_board(_profile: &Profile) -> Result<Box<dyn Board>, BackendError> {
    Err(BackendError::NotBuilt {
        part: "the relay board (--backend pi)",
        feature: "pi",
    })
}

/// The V4L2 camera of the profile's `[camera]` section.
#[cfg(feature = "camera")]
fn v4l2_camera(profile: &Profile) -> Result<Box<dyn DropletSensor>, BackendError> {
    use crate::vision::camera::V4l2Camera;
    let cam = profile.camera.clone().ok_or_else(|| {
        BackendError::Profile(format!(
            "{}: the camera needs a [camera] section (run dmfb calibrate)",
            profile.source.display()
        ))
    })?;
    let source = V4l2Camera::open(&cam.device, cam.resolution)
        .map_err(|e| BackendError::Hardware(format!("cannot open the camera {} ({e})", cam.device)))?;
    let size = (profile.grid.rows, profile.grid.cols);
    let sensor = CameraSensor::new(source, cam.corners, size, None, cam.threshold)
        .map_err(|e| BackendError::Hardware(e.to_string()))?
        .with_missing(profile.grid().missing_mask());
    Ok(Box::new(sensor))
}

/// Without the `camera` feature, the V4L2 camera is a clear refusal.
#[cfg(not(feature = "camera"))]
fn v4l2_camera(_profile: &Profile) -> Result<Box<dyn DropletSensor>, BackendError> {
    Err(BackendError::NotBuilt {
        part: "the V4L2 camera (--sensor camera)",
        feature: "camera",
    })
}
