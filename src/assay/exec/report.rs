//! What an assay run reports: per step, the totals, the readings, the droplets left and the
//! watched electrode.

use super::*;

pub use crate::engine::driver::StepState;

/// A detector reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reading {
    /// The step that took it.
    pub step: usize,
    /// The droplet measured.
    pub droplet: String,
    /// The electrode it sat on.
    pub at: Coord,
    /// Each reagent's share of the droplet.
    pub shares: BTreeMap<String, f64>,
    /// The simulated signal: the measured reagent's share with ±1% noise (simulation only).
    pub signal: Option<f64>,
}

/// What one step did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepReport {
    /// Its number in the file.
    pub number: usize,
    /// Its operation.
    pub op: String,
    /// Its label.
    pub label: String,
    /// Where it stands.
    pub state: StepState,
    /// The cycle it started.
    pub start_cycle: Option<u64>,
    /// The cycle it finished.
    pub end_cycle: Option<u64>,
    /// Cycles from start to end.
    pub cycles: u64,
    /// Failed moves of its droplets while it ran.
    pub failed_moves: u64,
    /// Routing tasks it gave the router.
    pub routing_tasks: u64,
    /// Routes given up (stalled) and tried again.
    pub retries: u64,
    /// Stall reports of its droplets.
    pub stalls: u64,
    /// Why it failed.
    pub failure: Option<String>,
}

/// A droplet left on the chip at the end (or where it was when the run stopped).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropletLeft {
    /// Its name.
    pub name: String,
    /// Where it is.
    pub at: Coord,
    /// Volume in units.
    pub volume: u32,
    /// Its reagents' shares.
    pub mix: String,
}

/// What happened on one watched electrode (e.g. the one driven at a lowered voltage).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Watch {
    /// The electrode.
    pub at: Coord,
    /// Failed moves off it.
    pub failures: u64,
    /// The cycle of the first failure there.
    pub first_failure_cycle: Option<u64>,
    /// Times a droplet moved onto it.
    pub visits: u64,
    /// Times a droplet moved onto it after the first failure there.
    pub visits_after_failure: u64,
}

/// The whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AssayReport {
    /// The protocol's name.
    pub protocol: String,
    /// The chip's name.
    pub chip: String,
    /// The router.
    pub router: String,
    /// Whether every step is done.
    pub completed: bool,
    /// Why the run stopped short, if it did.
    pub failure: Option<String>,
    /// Cycles run.
    pub total_cycles: u64,
    /// Routing tasks over all steps.
    pub routing_tasks: u64,
    /// Failed moves over all steps.
    pub failed_moves: u64,
    /// Routes tried again.
    pub retries: u64,
    /// Stall reports.
    pub stalls: u64,
    /// Frames (or plan parts) the interlock refused.
    pub refusals: u64,
    /// Per step.
    pub steps: Vec<StepReport>,
    /// The detector readings.
    pub readings: Vec<Reading>,
    /// The droplets on the chip at the end.
    pub droplets: Vec<DropletLeft>,
    /// The watched electrode, if one was watched.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watch: Option<Watch>,
}

impl Executor {
    /// The report of the run so far.
    pub fn report(&self, engine: &Engine) -> AssayReport {
        let steps: Vec<StepReport> = self
            .plan
            .steps
            .iter()
            .zip(&self.runs)
            .map(|(p, r)| step_report(p, r, self.cycle))
            .collect();
        let droplets = self
            .ids
            .iter()
            .enumerate()
            .filter_map(|(k, id)| {
                let id = (*id)?;
                let d = engine.droplets().iter().find(|d| d.id == id)?;
                let spec = &self.plan.droplets[k];
                Some(DropletLeft {
                    name: spec.name.clone(),
                    at: d.pos,
                    volume: spec.volume,
                    mix: spec.mix_label(),
                })
            })
            .collect();
        AssayReport {
            protocol: self.plan.name.clone(),
            chip: self.plan.chip.clone(),
            router: engine.router_kind().to_string(),
            completed: self.runs.iter().all(|r| r.state == StepState::Done),
            failure: self.failure.clone(),
            total_cycles: self.cycle,
            routing_tasks: steps.iter().map(|s| s.routing_tasks).sum::<u64>() + self.evicted_routes,
            failed_moves: steps.iter().map(|s| s.failed_moves).sum(),
            retries: steps.iter().map(|s| s.retries).sum(),
            stalls: steps.iter().map(|s| s.stalls).sum(),
            refusals: engine.stats().refusals - self.refusals_at_start,
            steps,
            readings: self.readings.clone(),
            droplets,
            watch: self.watch.clone(),
        }
    }
}

pub(super) fn step_report(p: &PlannedStep, r: &Run, now: u64) -> StepReport {
    let cycles = match (r.start, r.end) {
        (Some(a), Some(b)) => b - a,
        (Some(a), None) => now - a,
        _ => 0,
    };
    StepReport {
        number: p.number,
        op: p.op.name().to_string(),
        label: p.label.clone(),
        state: r.state,
        start_cycle: r.start,
        end_cycle: r.end,
        cycles,
        failed_moves: r.failed_moves,
        routing_tasks: r.routing_tasks,
        retries: r.retries,
        stalls: r.stalls,
        failure: r.failure.clone(),
    }
}
