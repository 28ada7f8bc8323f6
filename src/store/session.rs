//! A command's session in the store: the chip opened, its wear given to the engine, a run begun
//! with the engine's journal on it; and what the operator is told of the chip.

use super::{ChipAge, ChipSpec, OpenedChip, ProfileChange, RunInfo, Store, StoreError};
use crate::engine::Engine;
use crate::profile::Profile;
use std::path::PathBuf;

/// Which store and chip a command asked for.
#[derive(Debug, Clone)]
pub struct StoreChoice {
    /// The store file.
    pub path: PathBuf,
    /// The chip's id, when given (`--chip`).
    pub chip: Option<String>,
    /// What to do when the chip's profile changed.
    pub on_change: ProfileChange,
}

/// What a session in the store is, for the operator.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StoreSession {
    /// The store file.
    pub path: PathBuf,
    /// The chip's id.
    pub chip: String,
    /// The run's id.
    pub run: i64,
    /// The chip's age when the session opened.
    pub age: ChipAge,
    /// A warning (the profile changed and the wear was kept).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
    /// Cycles each task took on this chip in the earlier runs, oldest first.
    #[serde(skip)]
    pub task_history: Vec<u64>,
}

impl StoreSession {
    /// One line on the chip: its age and its worst electrodes.
    pub fn describe(&self) -> String {
        let worst: Vec<String> = self
            .age
            .worst
            .iter()
            .take(3)
            .map(|w| format!("{} {:.2} ({} failed, n={})", w.at, w.health, w.failed, w.count))
            .collect();
        let worst = if worst.is_empty() {
            "unworn".to_string()
        } else {
            format!("worst {}", worst.join(", "))
        };
        format!(
            "chip '{}': {} cycles over {} earlier runs, {worst} (store {}, run {})",
            self.chip,
            self.age.cycles,
            self.age.runs,
            self.path.display(),
            self.run
        )
    }
}

/// Opens `engine`'s chip in the store `choice` names: gives it the chip's wear and voltages
/// and the run's journal. Nothing was energised yet, so an error here leaves the board all-off.
pub fn attach(
    choice: &StoreChoice,
    backend: &str,
    info: &RunInfo,
    engine: Engine,
) -> Result<(Engine, StoreSession), StoreError> {
    let path = choice.path.clone();
    let mut store = Store::open(&path)?;
    let profile: Profile = engine.profile().clone();
    let chip: OpenedChip = store.open_chip(
        &ChipSpec::new(choice.chip.as_deref(), backend, &profile),
        choice.on_change,
    )?;
    let task_history = store.task_history(&chip)?;
    let (mut engine, run) = store.attach(&chip, info, engine)?;
    let mut warning = chip.warning;
    for &(i, vpp) in &chip.voltages {
        let at = engine.grid().coord(i);
        if let Err(e) = engine.set_voltage(at, vpp) {
            warning = Some(format!("the stored drive of {at} ({vpp} Vpp) was not restored: {e}"));
        }
    }
    Ok((
        engine,
        StoreSession {
            path,
            chip: chip.id,
            run,
            age: chip.age,
            warning,
            task_history,
        },
    ))
}
