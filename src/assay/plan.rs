//! A protocol checked against a chip: every droplet name resolved to the step that makes it and
//! the step that ends it, volumes and reagent shares known, reservoirs and modules found, and
//! the dependencies (a DAG in file order) fixed; whatever cannot work is an error here, before
//! anything moves.

use super::AssayError;
use super::protocol::{MAX_STEP_CYCLES, Op, Protocol};
use crate::profile::{ModuleKind, Profile, ReservoirKind};
use serde::Serialize;
use std::collections::BTreeMap;

/// The largest droplet volume, in dispensed units.
pub const MAX_VOLUME: u32 = 64;

/// A named droplet of the plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DropletSpec {
    /// Its name in the protocol.
    pub name: String,
    /// Volume in dispensed units.
    pub volume: u32,
    /// Units of each reagent in it.
    pub reagents: BTreeMap<String, f64>,
    /// The step (index from 0) that makes it.
    pub made_by: usize,
    /// The step that ends it (merges, splits, washes it, or takes it off the chip), if any.
    pub ended_by: Option<usize>,
}

impl DropletSpec {
    /// Its reagents as shares of its volume, largest first, e.g. "sample 50%, beads 50%".
    pub fn mix_label(&self) -> String {
        let total: f64 = self.reagents.values().sum();
        let mut parts: Vec<(&String, f64)> = self.reagents.iter().map(|(k, v)| (k, *v)).collect();
        parts.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(b.0)));
        parts
            .iter()
            .map(|(k, v)| format!("{k} {:.0}%", 100.0 * v / total.max(f64::MIN_POSITIVE)))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One step of the plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedStep {
    /// Its number in the file, from 1.
    pub number: usize,
    /// Its label (the file's, or the operation and its droplets).
    pub label: String,
    /// The operation.
    pub op: Op,
    /// Steps (indices from 0) that must be done before it starts.
    pub deps: Vec<usize>,
    /// The droplets it takes (indices into [`Plan::droplets`]).
    pub inputs: Vec<usize>,
    /// The droplets it makes.
    pub outputs: Vec<usize>,
    /// Dispense: the reservoirs it may dispense from; output, waste and wash: the one that
    /// takes the droplet.
    pub reservoirs: Vec<usize>,
    /// The kind of module it needs, if any.
    pub module: Option<ModuleKind>,
}

/// A protocol fitted to a chip.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Plan {
    /// The protocol's name.
    pub name: String,
    /// Its file.
    pub file: String,
    /// The chip's name.
    pub chip: String,
    /// The steps, in file order.
    pub steps: Vec<PlannedStep>,
    /// Every droplet the protocol names.
    pub droplets: Vec<DropletSpec>,
}

/// The state of the check as it walks the steps.
struct Checker<'a> {
    protocol: &'a Protocol,
    profile: &'a Profile,
    droplets: Vec<DropletSpec>,
    /// Per droplet, the last step that touched it.
    last: Vec<usize>,
    /// Per reservoir, the first step that drew a droplet into it.
    drained_at: BTreeMap<usize, usize>,
    /// Per reservoir, the dispense steps so far that may use it.
    dispensed_by: BTreeMap<usize, Vec<usize>>,
}

impl Plan {
    /// Checks `protocol` against `profile`'s chip.
    pub fn new(protocol: &Protocol, profile: &Profile) -> Result<Plan, AssayError> {
        let mut ck = Checker {
            protocol,
            profile,
            droplets: Vec::new(),
            last: Vec::new(),
            drained_at: BTreeMap::new(),
            dispensed_by: BTreeMap::new(),
        };
        let mut steps = Vec::with_capacity(protocol.steps.len());
        for i in 0..protocol.steps.len() {
            steps.push(ck.step(i)?);
        }
        ck.fits_at_once(&steps)?;
        Ok(Plan {
            name: protocol.name.clone(),
            file: protocol.file.clone(),
            chip: profile.name.clone(),
            steps,
            droplets: ck.droplets,
        })
    }

    /// The droplet called `name`.
    pub fn droplet(&self, name: &str) -> Option<usize> {
        self.droplets.iter().position(|d| d.name == name)
    }
}

impl Checker<'_> {
    fn fail(&self, i: usize, key: &str, reason: impl Into<String>) -> AssayError {
        AssayError::Step {
            file: self.protocol.file.clone(),
            step: i + 1,
            op: self.protocol.steps[i].op.name().to_string(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }

    fn missing(&self, i: usize, resource: &str) -> AssayError {
        AssayError::Missing {
            file: self.protocol.file.clone(),
            step: i + 1,
            op: self.protocol.steps[i].op.name().to_string(),
            resource: resource.to_string(),
            chip: self.profile.name.clone(),
        }
    }

    fn step(&mut self, i: usize) -> Result<PlannedStep, AssayError> {
        let step = &self.protocol.steps[i];
        let op = step.op.clone();
        let key = if matches!(op, Op::Merge { .. }) {
            "droplets"
        } else {
            "droplet"
        };
        let mut inputs = Vec::new();
        for name in op.inputs() {
            let d = self.live(i, key, name)?;
            if inputs.contains(&d) {
                return Err(self.fail(i, key, format!("names droplet '{name}' twice")));
            }
            inputs.push(d);
        }
        let mut deps: Vec<usize> = inputs.iter().map(|&d| self.last[d]).collect();
        let (reservoirs, module) = self.resources(i, &op, &inputs, &mut deps)?;
        let outputs = self.make_outputs(i, &op, &inputs, &reservoirs)?;
        for &d in inputs.iter().chain(&outputs) {
            self.last[d] = i;
        }
        if op.consumes() {
            for &d in &inputs {
                self.droplets[d].ended_by = Some(i);
            }
        }
        deps.sort_unstable();
        deps.dedup();
        let label = step.label.clone().unwrap_or_else(|| default_label(&op));
        if label.chars().any(char::is_control) || label.chars().count() > 80 {
            return Err(self.fail(i, "label", "must be one line of at most 80 characters"));
        }
        Ok(PlannedStep {
            number: i + 1,
            label,
            op,
            deps,
            inputs,
            outputs,
            reservoirs,
            module,
        })
    }

    /// Refuses a protocol that, taken in its file's order, would have more droplets on the chip
    /// at once than the array can hold apart (one per 2×2 block of electrodes at most).
    fn fits_at_once(&self, steps: &[PlannedStep]) -> Result<(), AssayError> {
        let (rows, cols) = (self.profile.grid.rows, self.profile.grid.cols);
        let room = rows.div_ceil(2) * cols.div_ceil(2);
        let mut live = 0usize;
        for (i, s) in steps.iter().enumerate() {
            if s.op.consumes() {
                live = live.saturating_sub(s.inputs.len());
            }
            live += s.outputs.len();
            if live > room {
                return Err(self.fail(
                    i,
                    "op",
                    format!(
                        "{live} droplets would be on the chip at once; a {rows}x{cols} array holds at most {room} apart (no two on neighbouring electrodes)"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The live droplet called `name` at step `i`.
    fn live(&self, i: usize, key: &str, name: &str) -> Result<usize, AssayError> {
        let Some(d) = self.droplets.iter().position(|d| d.name == name) else {
            return Err(self.fail(i, key, format!("no earlier step makes a droplet called '{name}'")));
        };
        if let Some(j) = self.droplets[d].ended_by {
            let by = self.protocol.steps[j].op.name();
            return Err(self.fail(i, key, format!("droplet '{name}' was used up by step {} ({by})", j + 1)));
        }
        Ok(d)
    }

    /// The reservoirs and module kind step `i` needs; adds the dependencies a drain implies.
    fn resources(
        &mut self,
        i: usize,
        op: &Op,
        inputs: &[usize],
        deps: &mut Vec<usize>,
    ) -> Result<(Vec<usize>, Option<ModuleKind>), AssayError> {
        let need = |kind: ModuleKind, what: &str| -> Result<Option<ModuleKind>, AssayError> {
            if self.profile.modules_of(kind).is_empty() {
                Err(self.missing(i, what))
            } else {
                Ok(Some(kind))
            }
        };
        match op {
            Op::Dispense { reagent, reservoir, .. } => Ok((self.sources(i, reagent, reservoir)?, None)),
            Op::Mix { cycles, .. } => {
                self.cycles(i, *cycles)?;
                Ok((Vec::new(), need(ModuleKind::Mixer, "a mixer module")?))
            }
            Op::Incubate { cycles, heater, .. } => {
                self.cycles(i, *cycles)?;
                let module = if *heater {
                    need(ModuleKind::Heater, "a heater module")?
                } else {
                    None
                };
                Ok((Vec::new(), module))
            }
            Op::Detect { cycles, measure, .. } => {
                self.cycles(i, *cycles)?;
                if measure.as_deref().is_some_and(|m| m.trim().is_empty()) {
                    return Err(self.fail(i, "measure", "must name a reagent"));
                }
                if let Some(m) = measure {
                    self.holds(i, inputs[0], m)?;
                }
                Ok((Vec::new(), need(ModuleKind::Detector, "a detector module")?))
            }
            Op::Split { .. } => {
                self.halvable(i, inputs[0])?;
                Ok((Vec::new(), None))
            }
            Op::Wash { waste, .. } => {
                self.halvable(i, inputs[0])?;
                let module = need(ModuleKind::Magnet, "a magnet module")?;
                Ok((vec![self.drain(i, "waste", waste.as_deref(), deps)?], module))
            }
            Op::Output { reservoir, .. } => Ok((vec![self.drain(i, "reservoir", Some(reservoir), deps)?], None)),
            Op::Waste { reservoir, .. } => Ok((vec![self.drain(i, "reservoir", reservoir.as_deref(), deps)?], None)),
            Op::Merge { droplets, .. } => {
                if droplets.len() != 2 {
                    return Err(self.fail(
                        i,
                        "droplets",
                        format!("a merge takes two droplets, not {}", droplets.len()),
                    ));
                }
                Ok((Vec::new(), None))
            }
        }
    }

    /// A detection's `measure` names a reagent that droplet `d` holds.
    fn holds(&self, i: usize, d: usize, reagent: &str) -> Result<(), AssayError> {
        let drop = &self.droplets[d];
        if drop.reagents.keys().any(|k| k.eq_ignore_ascii_case(reagent)) {
            return Ok(());
        }
        let held: Vec<&str> = drop.reagents.keys().map(String::as_str).collect();
        Err(self.fail(
            i,
            "measure",
            format!(
                "droplet '{}' holds no '{reagent}' (it holds {}): the reading would be zero",
                drop.name,
                held.join(", ")
            ),
        ))
    }

    fn cycles(&self, i: usize, cycles: u64) -> Result<(), AssayError> {
        if !(1..=MAX_STEP_CYCLES).contains(&cycles) {
            return Err(self.fail(
                i,
                "cycles",
                format!("{cycles}: must be between 1 and {MAX_STEP_CYCLES}"),
            ));
        }
        Ok(())
    }

    fn halvable(&self, i: usize, d: usize) -> Result<(), AssayError> {
        let v = self.droplets[d].volume;
        if v < 2 || v % 2 == 1 {
            let name = &self.droplets[d].name;
            return Err(self.fail(
                i,
                "droplet",
                format!("droplet '{name}' has {v} unit(s): only an even volume of 2 or more splits into halves"),
            ));
        }
        Ok(())
    }

    /// The source reservoirs a dispense may use: the one named, or every source holding the
    /// reagent, less those that have already taken waste.
    fn sources(
        &mut self,
        i: usize,
        reagent: &Option<String>,
        reservoir: &Option<String>,
    ) -> Result<Vec<usize>, AssayError> {
        let p = self.profile;
        let found: Vec<usize> = match (reagent, reservoir) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(self.fail(
                    i,
                    "reagent",
                    "give either reagent = \"…\" or reservoir = \"…\", not both or neither",
                ));
            }
            (None, Some(id)) => {
                let r = p.reservoir_index(id).ok_or_else(|| {
                    self.fail(
                        i,
                        "reservoir",
                        format!("'{id}': no such reservoir (this chip has: {})", reservoir_ids(p)),
                    )
                })?;
                if p.reservoirs[r].kind == ReservoirKind::Sink {
                    return Err(self.fail(i, "reservoir", format!("'{id}' is a sink: it has nothing to dispense")));
                }
                vec![r]
            }
            (Some(want), None) => {
                let all: Vec<usize> = (0..p.reservoirs.len())
                    .filter(|&r| p.dispenses(r) && p.reservoirs[r].reagent.eq_ignore_ascii_case(want))
                    .collect();
                if all.is_empty() {
                    return Err(self.fail(
                        i,
                        "reagent",
                        format!("'{want}': no reservoir holds it (this chip holds: {})", reagents(p)),
                    ));
                }
                all
            }
        };
        let usable: Vec<usize> = found
            .iter()
            .copied()
            .filter(|r| !self.drained_at.contains_key(r))
            .collect();
        if usable.is_empty() {
            let r = found[0];
            let at = self.drained_at[&r] + 1;
            let id = &p.reservoirs[r].id;
            return Err(self.fail(
                i,
                "reservoir",
                format!("reservoir {id} took droplets in at step {at}; dispensing from it afterwards would carry them"),
            ));
        }
        for &r in &usable {
            self.dispensed_by.entry(r).or_default().push(i);
        }
        Ok(usable)
    }

    /// The reservoir that takes a droplet in: the one named, else the protocol's waste, else
    /// the chip's first sink. Every earlier dispense from it must come first.
    fn drain(&mut self, i: usize, key: &str, named: Option<&str>, deps: &mut Vec<usize>) -> Result<usize, AssayError> {
        let p = self.profile;
        let id = named.map(str::to_string).or_else(|| self.protocol.waste.clone());
        let r = match id {
            Some(id) => p.reservoir_index(&id).ok_or_else(|| {
                self.fail(
                    i,
                    key,
                    format!("'{id}': no such reservoir (this chip has: {})", reservoir_ids(p)),
                )
            })?,
            None => (0..p.reservoirs.len())
                .find(|&r| p.reservoirs[r].kind == ReservoirKind::Sink)
                .ok_or_else(|| {
                    self.missing(
                        i,
                        "a reservoir to take waste (set waste = \"ID\" at the top or add a sink reservoir)",
                    )
                })?,
        };
        deps.extend(self.dispensed_by.get(&r).into_iter().flatten());
        self.drained_at.entry(r).or_insert(i);
        Ok(r)
    }

    /// Makes the droplets step `i` creates, with their volumes and reagents.
    fn make_outputs(
        &mut self,
        i: usize,
        op: &Op,
        inputs: &[usize],
        reservoirs: &[usize],
    ) -> Result<Vec<usize>, AssayError> {
        let names = op.outputs();
        let key = "as";
        if let Op::Split { names, .. } = op
            && (names.len() != 2 || names[0] == names[1])
        {
            return Err(self.fail(i, key, "a split makes two droplets with different names"));
        }
        let (volume, reagents) = match op {
            Op::Dispense { .. } => {
                let r = &self.profile.reservoirs[reservoirs[0]];
                let reagent = if r.reagent.is_empty() {
                    r.id.clone()
                } else {
                    r.reagent.clone()
                };
                (1, BTreeMap::from([(reagent, 1.0)]))
            }
            Op::Merge { .. } => {
                let (a, b) = (&self.droplets[inputs[0]], &self.droplets[inputs[1]]);
                let mut mix = a.reagents.clone();
                for (k, v) in &b.reagents {
                    *mix.entry(k.clone()).or_default() += v;
                }
                (a.volume + b.volume, mix)
            }
            Op::Split { .. } | Op::Wash { .. } => {
                let d = &self.droplets[inputs[0]];
                (
                    d.volume / 2,
                    d.reagents.iter().map(|(k, v)| (k.clone(), v / 2.0)).collect(),
                )
            }
            _ => return Ok(Vec::new()),
        };
        if volume > MAX_VOLUME {
            return Err(self.fail(
                i,
                key,
                format!("the droplet would hold {volume} units, at most {MAX_VOLUME}"),
            ));
        }
        let mut made = Vec::new();
        for name in names {
            self.check_name(i, key, name)?;
            self.droplets.push(DropletSpec {
                name: name.to_string(),
                volume,
                reagents: reagents.clone(),
                made_by: i,
                ended_by: None,
            });
            self.last.push(i);
            made.push(self.droplets.len() - 1);
        }
        Ok(made)
    }

    fn check_name(&self, i: usize, key: &str, name: &str) -> Result<(), AssayError> {
        if name.trim().is_empty() || name.chars().any(char::is_control) || name.chars().count() > 40 {
            return Err(self.fail(
                i,
                key,
                format!("{name:?}: a droplet name is 1 to 40 printable characters"),
            ));
        }
        if let Some(d) = self.droplets.iter().find(|d| d.name == name) {
            return Err(self.fail(
                i,
                key,
                format!("droplet name '{name}' is already used by step {}", d.made_by + 1),
            ));
        }
        Ok(())
    }
}

/// "dispense sample", "merge a + b", "mix c".
fn default_label(op: &Op) -> String {
    match op {
        Op::Dispense {
            reagent,
            reservoir,
            name,
        } => {
            format!(
                "dispense {} as {name}",
                reagent.clone().or(reservoir.clone()).unwrap_or_default()
            )
        }
        Op::Merge { droplets, name } => format!("merge {} into {name}", droplets.join(" + ")),
        other => format!("{} {}", other.name(), other.inputs().join(", ")),
    }
}

fn reservoir_ids(p: &Profile) -> String {
    let ids: Vec<&str> = p.reservoirs.iter().map(|r| r.id.as_str()).collect();
    if ids.is_empty() { "none".into() } else { ids.join(", ") }
}

fn reagents(p: &Profile) -> String {
    let r: Vec<String> = (0..p.reservoirs.len())
        .filter(|&i| p.dispenses(i))
        .map(|i| format!("{} in {}", p.reservoirs[i].reagent, p.reservoirs[i].id))
        .collect();
    if r.is_empty() { "nothing".into() } else { r.join(", ") }
}
