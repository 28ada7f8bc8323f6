//! The executor as the console worker's driver: its steps, log, abort and status.

use super::*;

impl crate::engine::driver::Driver for Executor {
    fn step(&mut self, engine: &mut Engine) -> Result<(), EngineError> {
        Executor::step(self, engine)
    }

    fn finished(&self) -> bool {
        Executor::finished(self)
    }

    fn take_log(&mut self) -> Vec<String> {
        let mut lines = Executor::take_log(self);
        if self.finished() && !self.announced {
            self.announced = true;
            lines.push(match &self.failure {
                None => format!(
                    "assay {} complete in {} cycles: board all-off",
                    self.plan.name, self.cycle
                ),
                Some(why) => format!("assay {} stopped: {why}; board all-off", self.plan.name),
            });
        }
        lines
    }

    fn abort(&mut self, engine: &mut Engine) -> Vec<String> {
        let report = Executor::abort(self, engine, "aborted by the operator");
        self.announced = true;
        let mut lines = vec![format!("assay aborted at cycle {}: board all-off", self.cycle)];
        lines.extend(
            report
                .droplets
                .iter()
                .map(|d| format!("  {} ({}) left at {}", d.name, d.mix, d.at)),
        );
        lines
    }

    fn status(&self, engine: &Engine) -> crate::engine::driver::DriverStatus {
        let done = self.runs.iter().filter(|r| r.state == StepState::Done).count();
        let mut summary = format!("{done}/{} steps done, cycle {}", self.runs.len(), self.cycle);
        for r in &self.readings {
            summary += &format!("; reading {}: {:.3}", r.droplet, r.signal.unwrap_or(f64::NAN));
        }
        let labels = self
            .ids
            .iter()
            .enumerate()
            .filter_map(|(k, id)| {
                let d = engine.droplets().iter().find(|d| Some(d.id) == *id)?;
                Some((d.pos, short_mix(&self.plan.droplets[k])))
            })
            .collect();
        crate::engine::driver::DriverStatus {
            title: format!("{} ({})", self.plan.name, self.plan.file),
            lines: self
                .plan
                .steps
                .iter()
                .zip(&self.runs)
                .map(|(p, r)| (r.state, step_line(p)))
                .collect(),
            summary,
            labels,
        }
    }
}

/// A droplet's reagents as initials, largest share first (e.g. "SW" for sample + wash buffer).
fn short_mix(d: &DropletSpec) -> String {
    let mut parts: Vec<(&String, f64)> = d.reagents.iter().map(|(k, v)| (k, *v)).collect();
    parts.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
    parts
        .iter()
        .filter_map(|(k, _)| k.chars().next())
        .map(|c| c.to_ascii_uppercase())
        .take(3)
        .collect()
}

/// A step's line in the console: its number and label, with the operation before a label of
/// the file's own that does not already begin with it ("3 mix m1_1", "1 dispense: capture
/// complex").
fn step_line(step: &crate::assay::plan::PlannedStep) -> String {
    let op = step.op.name();
    let names_op = step
        .label
        .get(..op.len())
        .is_some_and(|head| head.eq_ignore_ascii_case(op))
        && step.label[op.len()..]
            .chars()
            .next()
            .is_none_or(|c| c == ' ' || c == ':');
    if names_op {
        format!("{:>2} {}", step.number, step.label)
    } else {
        format!("{:>2} {op}: {}", step.number, step.label)
    }
}
