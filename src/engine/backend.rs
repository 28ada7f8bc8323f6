//! The one place that builds an engine for a backend: the simulator (for the console, the
//! headless commands and the tests), the simulator seen through the camera pipeline (rendered
//! frames and the detector: the closed loop without a bench), or the bench (relay driver on the
//! Pi, droplets seen by the camera).

use super::{Engine, EngineError};
use crate::board::SimChip;
use crate::profile::{Profile, SimulatorSpec};
use crate::route::Router;
use crate::sim::Simulator;
use crate::vision::register::Registration;
use crate::vision::sensor::CameraSensor;
use crate::vision::source::SimFrames;
use crate::vision::synth::Conditions;
use crate::vision::{VisionError, camera_or_default};
use std::fmt;

/// What the engine drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    /// The simulator.
    Sim,
    /// The bench: 74HC595 relay driver on the Pi's SPI/GPIO and the camera.
    Pi,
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
    /// This build has no bench support.
    #[error("backend 'pi' needs a build with the bench features: cargo build --release --features pi,camera")]
    NotBuilt,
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
    let sensor = CameraSensor::new(frames, cam.corners, size, Some(reference), None)?;
    let engine =
        Engine::new(profile, Box::new(chip.clone()), Box::new(sensor), router)?.with_truth(Box::new(chip.clone()));
    Ok((engine, chip))
}

/// An engine for `backend`: the simulator with the profile's own settings, or the bench.
pub fn open(profile: Profile, backend: BackendKind, router: Box<dyn Router>) -> Result<Engine, BackendError> {
    match backend {
        BackendKind::Sim => {
            let spec = profile.simulator.clone();
            let seed = spec.seed;
            Ok(simulated(profile, &spec, seed, router)?.0)
        }
        BackendKind::Pi => bench(profile, router),
    }
}

/// The bench: relay driver on the Pi's SPI/GPIO, droplets seen by the camera.
#[cfg(all(feature = "pi", feature = "camera"))]
fn bench(profile: Profile, router: Box<dyn Router>) -> Result<Engine, BackendError> {
    use crate::vision::camera::V4l2Camera;
    use crate::vision::sensor::CameraSensor;
    let hw = |e: &dyn fmt::Display| BackendError::Hardware(e.to_string());
    let cam = profile.camera.clone().ok_or_else(|| {
        BackendError::Profile(format!(
            "{}: backend 'pi' needs a [camera] section (run dmfb calibrate)",
            profile.source.display()
        ))
    })?;
    let board = crate::board::pi::open(&profile).map_err(|e| {
        BackendError::Hardware(format!(
            "backend 'pi': cannot open the relay board ({e}); run on the Raspberry Pi wired to the chip (SPI enabled when [wiring] uses it)"
        ))
    })?;
    let source = V4l2Camera::open(&cam.device, cam.resolution)
        .map_err(|e| BackendError::Hardware(format!("backend 'pi': cannot open the camera {} ({e})", cam.device)))?;
    let size = (profile.grid.rows, profile.grid.cols);
    let sensor = CameraSensor::new(source, cam.corners, size, None, cam.threshold).map_err(|e| hw(&e))?;
    Ok(Engine::new(profile, Box::new(board), Box::new(sensor), router)?)
}

/// Without the bench features, `--backend pi` is a clear refusal.
#[cfg(not(all(feature = "pi", feature = "camera")))]
fn bench(_profile: Profile, _router: Box<dyn Router>) -> Result<Engine, BackendError> {
    Err(BackendError::NotBuilt)
}
