//! `dmfb study`: the paper's degradation studies. `droplet` shuttles a droplet over an electrode
//! of the simulated chip and fits its wear rate by maximum likelihood; `measurements` reads an
//! oscilloscope CSV and fits the relative EWOD force by least squares. Both write their points,
//! the fitted curve (CSV and PNG) and, if asked, the fitted law into a profile.

mod droplet;
mod measure;
mod output;

use super::CmdError;
use clap::Subcommand;

pub use droplet::{DropletArgs, DropletStudy};
pub use measure::{MeasureArgs, MeasurementStudy};

/// `dmfb study …`.
#[derive(Debug, Subcommand)]
pub enum StudyAction {
    /// Shuttle a droplet over an electrode N times and fit its wear rate (simulated chip).
    Droplet(DropletArgs),
    /// Fit the wear rate to oscilloscope readings (charging time or capacitance per count).
    Measurements(MeasureArgs),
}

/// Runs a study subcommand.
pub fn run(action: StudyAction) -> Result<(), CmdError> {
    match action {
        StudyAction::Droplet(a) => droplet::run(a),
        StudyAction::Measurements(a) => measure::run(a),
    }
}
