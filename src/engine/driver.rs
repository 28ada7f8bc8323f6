//! What drives the engine's cycles in place of plain routing (an assay run), and what the
//! console shows of it: its steps' states and labels, a summary and the droplets' labels.

use super::Engine;
use crate::chip::Coord;

/// Something that drives the engine's cycles itself (an assay run): once started, the worker's
/// cycles are its steps instead of plain routing steps.
pub trait Driver: Send {
    /// One cycle.
    fn step(&mut self, engine: &mut Engine) -> Result<(), super::EngineError>;
    /// Whether it has finished (every step done, or one failed).
    fn finished(&self) -> bool;
    /// Log lines written since the last call.
    fn take_log(&mut self) -> Vec<String>;
    /// Stops it now: the board all-off, its running work marked failed; returns what to log.
    fn abort(&mut self, engine: &mut Engine) -> Vec<String>;
    /// What the console shows of it.
    fn status(&self, engine: &Engine) -> DriverStatus;
}

/// Where a driver's step (an assay step) stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StepState {
    /// Its inputs or its module are not ready.
    Waiting,
    /// Under way.
    Running,
    /// Finished.
    Done,
    /// Given up (the assay stops).
    Failed,
}

impl StepState {
    /// The state's name.
    pub fn name(self) -> &'static str {
        match self {
            StepState::Waiting => "waiting",
            StepState::Running => "running",
            StepState::Done => "done",
            StepState::Failed => "failed",
        }
    }
}

impl std::fmt::Display for StepState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the console shows of a driver: a title, one (state, label) line per step, a summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriverStatus {
    /// E.g. "NuIP (protocols/nuip.toml)".
    pub title: String,
    /// Per step: its state and its label.
    pub lines: Vec<(StepState, String)>,
    /// One line: steps done, cycles, readings.
    pub summary: String,
    /// Droplet labels to show on the grid: (position, short reagent mix).
    pub labels: Vec<(Coord, String)>,
}
