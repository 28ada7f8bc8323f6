//! The stages of a step: what each wants energised or routed this cycle, how a routing stage
//! picks its site, and what the cycle's report says each achieved.

use super::*;

impl Executor {
    /// What stage `stage` of step `s` wants this cycle.
    pub(super) fn want(&mut self, s: usize, stage: Stage, engine: &mut Engine) -> Want {
        match stage {
            Stage::Goto {
                who,
                target,
                dest,
                backoff,
                age,
            } => self.goto(
                s,
                Goto {
                    who,
                    target,
                    dest,
                    backoff,
                    age,
                },
                engine,
            ),
            Stage::Dispense => self.want_dispense(s, engine),
            Stage::Merge => self.want_merge(s, engine),
            Stage::Shuttle { left, cursor } => self.want_shuttle(s, left, cursor, engine),
            Stage::Hold { left, energised } => {
                let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
                    return Want::Fail(self.lost(s, Who::In(0)));
                };
                if left == 0 {
                    return Want::Next;
                }
                self.set_front(
                    s,
                    Stage::Hold {
                        left: left - 1,
                        energised,
                    },
                );
                match energised {
                    true => Want::Actuate(part(vec![pos], Vec::new(), Allowance::default())),
                    false => Want::Nothing,
                }
            }
            Stage::Dwell { left } => self.want_dwell(s, left, engine),
            Stage::Split => self.want_split(s, engine),
            Stage::Drain { who } => self.want_drain(s, who, engine),
        }
    }

    pub(super) fn set_front(&mut self, s: usize, stage: Stage) {
        if let Some(f) = self.runs[s].stages.front_mut() {
            *f = stage;
        }
    }

    pub(super) fn pos_of(&self, s: usize, who: Who, engine: &Engine) -> Option<Coord> {
        let id = self.id_of(s, who)?;
        engine.droplets().iter().find(|d| d.id == id).map(|d| d.pos)
    }

    pub(super) fn lost(&self, s: usize, who: Who) -> String {
        let step = &self.plan.steps[s];
        let name = match who {
            Who::In(k) => step.inputs.get(k).map(|&d| self.plan.droplets[d].name.clone()),
            Who::Out(k) => step.outputs.get(k).map(|&d| self.plan.droplets[d].name.clone()),
            Who::Supernatant => Some("the supernatant".to_string()),
        };
        format!("droplet {} is no longer seen on the chip", name.unwrap_or_default())
    }

    /// Puts a routing stage in front of the current one (and says to look again at once).
    pub(super) fn detour(&mut self, s: usize, who: Who, target: Target) -> Want {
        self.runs[s].stages.push_front(Stage::Goto {
            who,
            target,
            dest: None,
            backoff: 0,
            age: 0,
        });
        Want::Again
    }

    /// A routing stage: picks a free site, routes there, waits for the arrival; a route the
    /// engine gave up, or one that has not arrived in a generous time (a droplet going back and
    /// forth), is cancelled, backed off for a few cycles and tried again.
    pub(super) fn goto(&mut self, s: usize, g: Goto, engine: &mut Engine) -> Want {
        let Some(id) = self.id_of(s, g.who) else {
            return Want::Fail(self.lost(s, g.who));
        };
        let Some(d) = engine.droplets().iter().find(|d| d.id == id).cloned() else {
            return Want::Fail(self.lost(s, g.who));
        };
        if let Some(dest) = g.dest {
            if d.pos == dest {
                return Want::Next;
            }
            let budget = 6 * self.stall_cycles + 4 * self.sites.grid().rows().max(self.sites.grid().cols()) as u64;
            if d.dest == Some(dest) && g.age < budget {
                self.set_front(s, g.stage(Some(dest), 0, g.age + 1));
                return Want::Nothing;
            }
            engine.cancel(id);
            let run = &mut self.runs[s];
            run.retries += 1;
            if run.retries > MAX_RETRIES {
                return Want::Fail(format!("could not reach {dest} after {MAX_RETRIES} tries"));
            }
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}): no way to {dest} yet, backing off",
                self.cycle,
                step.number,
                step.op.name()
            ));
            self.pending_eviction = Some(s);
            if self.runs[s].retries >= 3 && self.priority.is_none() {
                self.log.push(format!(
                    "cycle {}: step {} stuck: it goes first, the others wait",
                    self.cycle, self.plan.steps[s].number
                ));
                self.priority = Some(s);
            }
            self.set_front(s, g.stage(None, self.stall_cycles + (s as u64 % 3), 0));
            return Want::Nothing;
        }
        if g.backoff > 0 {
            self.set_front(s, g.stage(None, g.backoff - 1, 0));
            return Want::Nothing;
        }
        let (who, site) = self.choose(s, g.who, g.target, &d, engine);
        let Some(site) = site else {
            return self.no_site(s, g.target);
        };
        if site == d.pos && who_is(self, s, who, id) {
            return Want::Next;
        }
        let Some(mover) = self.id_of(s, who) else {
            return Want::Fail(self.lost(s, who));
        };
        if engine.route(mover, site).is_err() {
            return self.no_site(s, g.target);
        }
        self.runs[s].routing_tasks += 1;
        self.set_front(s, Goto { who, ..g }.stage(Some(site), 0, 0));
        Want::Nothing
    }

    /// No site this cycle: wait, say so every few stall periods, and give up after long.
    pub(super) fn no_site(&mut self, s: usize, target: Target) -> Want {
        let k = self.stall_cycles;
        self.escalate(s);
        let run = &mut self.runs[s];
        run.waited += 1;
        if run.waited.is_multiple_of(2 * k) {
            self.pending_eviction = Some(s);
        }
        let run = &mut self.runs[s];
        if run.waited.is_multiple_of(4 * k) {
            let step = &self.plan.steps[s];
            self.log.push(format!(
                "cycle {}: step {} ({}) waiting {} cycles for room ({target:?})",
                self.cycle,
                step.number,
                step.op.name(),
                run.waited
            ));
        }
        if run.waited > 60 * k {
            return Want::Fail(format!("no free site ({target:?}) for {} cycles", run.waited));
        }
        Want::Nothing
    }

    /// The site for `target`, and which droplet goes there (a merge may send the other input
    /// when the first has no way in).
    pub(super) fn choose(
        &self,
        s: usize,
        who: Who,
        target: Target,
        d: &crate::engine::TrackedDroplet,
        engine: &Engine,
    ) -> (Who, Option<Coord>) {
        let seen = seen(engine);
        let held = self.held_by_others(s);
        let me = Seen {
            id: d.id,
            pos: d.pos,
            dest: None,
        };
        let reach = self.steps_from(d.id, d.pos, engine);
        let grid = self.sites.grid();
        let health = engine.health();
        // Sites on electrodes the estimate doubts come last (a droplet leaves its site later).
        let doubt = |c: Coord| if health.mean(grid.index(c)) < 0.9 { 1000 } else { 0 };
        let rank = |c: Coord| self.steps_to(&reach, c).map(|r| r + doubt(c));
        let site = match target {
            Target::Park => self.sites.park(d.id, &rank, &seen, &held),
            Target::Module => self.module_site(s, me, &rank, &seen, &held),
            Target::Port => {
                let port = self.runs[s].reservoir.and_then(|r| engine.profile().port(r));
                port.filter(|&p| self.sites.free_for(p, &[d.id], &seen, &held) && rank(p).is_some())
            }
            Target::SplitSite => self.split_site(s, me, &rank, &seen, &held),
            Target::Approach => {
                let other = if who == Who::In(0) { Who::In(1) } else { Who::In(0) };
                let anchor = self
                    .id_of(s, other)
                    .and_then(|id| seen.iter().find(|x| x.id == id).copied());
                let Some(anchor) = anchor else { return (who, None) };
                if let Some((wait, _)) = self.sites.approach(me, anchor, &rank, &doubt, &seen, &held) {
                    return (who, Some(wait));
                }
                let back = self.steps_from(anchor.id, anchor.pos, engine);
                let rank_back = |c: Coord| self.steps_to(&back, c);
                let swapped = self
                    .sites
                    .approach(anchor, me, &rank_back, &doubt, &seen, &held)
                    .map(|(w, _)| w);
                return (other, swapped);
            }
        };
        (who, site)
    }

    pub(super) fn module_site(&self, s: usize, me: Seen, rank: Rank, seen: &[Seen], held: &[Rect]) -> Option<Coord> {
        let m = self.runs[s].module?;
        let rect = self.sites.modules()[m];
        let lp = if self.module_kinds[m] == ModuleKind::Mixer {
            mixer_loop(rect)
        } else {
            rect.cells().collect()
        };
        self.sites.in_module(rect, me.id, rank, seen, held, |c| lp.contains(&c))
    }

    pub(super) fn split_site(&self, s: usize, me: Seen, rank: Rank, seen: &[Seen], held: &[Rect]) -> Option<Coord> {
        match self.runs[s].module {
            Some(m) => {
                let rect = self.sites.modules()[m];
                self.sites.split_site(me.id, rank, rect.cells(), seen, held)
            }
            None => {
                let cells = self.sites.all_cells().filter(|&c| self.sites.off_modules(c));
                self.sites.split_site(me.id, rank, cells, seen, held)
            }
        }
    }
}

/// Whether `who` of step `s` is the droplet `id`.
pub(super) fn who_is(ex: &Executor, s: usize, who: Who, id: DropletId) -> bool {
    ex.id_of(s, who) == Some(id)
}

impl Executor {
    pub(super) fn want_dispense(&mut self, s: usize, engine: &Engine) -> Want {
        let seen = seen(engine);
        let held = self.held_by_others(s);
        let profile = engine.profile();
        let free = self.runs[s].reservoir.filter(|&r| {
            profile
                .port(r)
                .is_some_and(|p| self.sites.free_for(p, &[], &seen, &held))
        });
        match free.and_then(|r| profile.port(r).map(|p| (r, p))) {
            Some((r, port)) => Want::Actuate(part(vec![port], vec![r], Allowance::default())),
            None => self.no_site(s, Target::Port),
        }
    }

    pub(super) fn want_merge(&mut self, s: usize, engine: &Engine) -> Want {
        let (Some(a), Some(b)) = (self.pos_of(s, Who::In(0), engine), self.pos_of(s, Who::In(1), engine)) else {
            return Want::Fail(self.lost(s, Who::In(1)));
        };
        let straight = (a.row == b.row || a.col == b.col) && a.manhattan(b) == 2;
        if !straight {
            return self.detour(s, Who::In(0), Target::Approach);
        }
        let mid = Coord::new((a.row + b.row) / 2, (a.col + b.col) / 2);
        let allow = Allowance {
            merges: vec![(a, b)],
            ..Allowance::default()
        };
        Want::Actuate(part(vec![mid], Vec::new(), allow))
    }

    pub(super) fn want_shuttle(&mut self, s: usize, left: u64, cursor: Option<usize>, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        if left == 0 {
            return Want::Next;
        }
        let Some(m) = self.runs[s].module else {
            return Want::Fail("no mixer held".into());
        };
        let lp = mixer_loop(self.sites.modules()[m]);
        let n = lp.len();
        let cur = match cursor {
            Some(c) if lp[(c + 1) % n] == pos => (c + 1) % n,
            Some(c) if lp[c] == pos => c,
            _ => match lp.iter().position(|&c| c == pos) {
                Some(c) => c,
                None => return self.detour(s, Who::In(0), Target::Module),
            },
        };
        self.set_front(
            s,
            Stage::Shuttle {
                left,
                cursor: Some(cur),
            },
        );
        Want::Actuate(part(vec![lp[(cur + 1) % n]], Vec::new(), Allowance::default()))
    }

    pub(super) fn want_dwell(&mut self, s: usize, left: u64, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let on_module = self.runs[s]
            .module
            .is_none_or(|m| self.sites.modules()[m].contains(pos));
        if !on_module {
            return self.detour(s, Who::In(0), Target::Module);
        }
        if left > 0 {
            self.set_front(s, Stage::Dwell { left: left - 1 });
            return Want::Nothing;
        }
        self.read(s, pos);
        Want::Next
    }

    /// The detector's reading of step `s`'s droplet at `at`.
    pub(super) fn read(&mut self, s: usize, at: Coord) {
        let step = &self.plan.steps[s];
        let spec = &self.plan.droplets[step.inputs[0]];
        let total: f64 = spec.reagents.values().sum();
        let shares: BTreeMap<String, f64> = spec.reagents.iter().map(|(k, v)| (k.clone(), v / total)).collect();
        let measure = match &step.op {
            Op::Detect { measure, .. } => measure.clone(),
            _ => None,
        };
        let signal = self.noise.as_mut().map(|rng| {
            let share = measure.as_ref().map_or(1.0, |m| {
                shares
                    .iter()
                    .filter(|(k, _)| k.eq_ignore_ascii_case(m))
                    .map(|(_, v)| *v)
                    .sum()
            });
            (share + (rng.random::<f64>() - 0.5) * 0.02).clamp(0.0, 1.0)
        });
        self.log.push(format!(
            "cycle {}: step {} read {}: {}",
            self.cycle,
            step.number,
            spec.name,
            spec.mix_label()
        ));
        self.readings.push(Reading {
            step: step.number,
            droplet: spec.name.clone(),
            at,
            shares,
            signal,
        });
    }

    pub(super) fn want_split(&mut self, s: usize, engine: &Engine) -> Want {
        let Some(id) = self.id_of(s, Who::In(0)) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let Some(pos) = self.pos_of(s, Who::In(0), engine) else {
            return Want::Fail(self.lost(s, Who::In(0)));
        };
        let in_magnet = self.runs[s]
            .module
            .is_none_or(|m| self.sites.modules()[m].contains(pos));
        let axis = self.sites.split_axis(id, pos, &seen(engine), &self.held_by_others(s));
        match axis.filter(|_| in_magnet) {
            Some((x, y)) => {
                let allow = Allowance {
                    splits: vec![pos],
                    ..Allowance::default()
                };
                Want::Actuate(part(vec![x, y], Vec::new(), allow))
            }
            None => self.detour(s, Who::In(0), Target::SplitSite),
        }
    }

    pub(super) fn want_drain(&mut self, s: usize, who: Who, engine: &Engine) -> Want {
        let Some(pos) = self.pos_of(s, who, engine) else {
            return Want::Fail(self.lost(s, who));
        };
        let Some(r) = self.runs[s].reservoir else {
            return Want::Fail("no reservoir held".into());
        };
        if engine.profile().port(r) != Some(pos) {
            return self.detour(s, who, Target::Port);
        }
        let allow = Allowance {
            drains: vec![r],
            ..Allowance::default()
        };
        Want::Actuate(part(Vec::new(), vec![r], allow))
    }
}

impl Executor {
    /// After the cycle: whether step `s`'s actuation did what it was for.
    pub(super) fn after(&mut self, s: usize, report: &CycleReport, engine: &Engine) {
        let Some(stage) = self.runs[s].stages.front().cloned() else {
            return;
        };
        let step = &self.plan.steps[s];
        let done = match stage {
            Stage::Dispense => {
                let ports: Vec<Coord> = self.runs[s]
                    .reservoir
                    .and_then(|r| engine.profile().port(r))
                    .into_iter()
                    .collect();
                let new = report
                    .appeared
                    .iter()
                    .find(|(id, at)| ports.contains(at) && !self.ids.contains(&Some(*id)));
                new.map(|&(id, _)| self.ids[step.outputs[0]] = Some(id)).is_some()
            }
            Stage::Merge => {
                let (a, b) = (self.id_of(s, Who::In(0)), self.id_of(s, Who::In(1)));
                let hit = report
                    .merged
                    .iter()
                    .find(|(k, g)| (Some(*k), Some(*g)) == (a, b) || (Some(*k), Some(*g)) == (b, a));
                if let Some(&(kept, _)) = hit {
                    self.ids[step.inputs[0]] = None;
                    self.ids[step.inputs[1]] = None;
                    self.ids[step.outputs[0]] = Some(kept);
                }
                hit.is_some()
            }
            Stage::Shuttle { left, cursor } => {
                let target = self.runs[s].module.zip(cursor).map(|(m, c)| {
                    let lp = mixer_loop(self.sites.modules()[m]);
                    lp[(c + 1) % lp.len()]
                });
                let sent = target.is_some_and(|t| report.frame.electrodes.contains(&t));
                if sent {
                    self.set_front(s, Stage::Shuttle { left: left - 1, cursor });
                }
                false
            }
            Stage::Split => self.after_split(s, report, engine),
            Stage::Drain { who } => {
                let id = self.id_of(s, who);
                let gone = id.is_some_and(|id| report.drained.contains(&id));
                if gone {
                    match who {
                        Who::Supernatant => self.runs[s].supernatant = None,
                        _ => self.ids[step.inputs[0]] = None,
                    }
                }
                gone
            }
            _ => false,
        };
        if done {
            self.runs[s].stages.pop_front();
            self.runs[s].waited = 0;
            if self.priority == Some(s) {
                self.priority = None;
            }
        }
    }

    /// A planned split happened: names the halves (the wash's beads are the half in the magnet).
    pub(super) fn after_split(&mut self, s: usize, report: &CycleReport, engine: &Engine) -> bool {
        let Some(id) = self.id_of(s, Who::In(0)) else {
            return false;
        };
        let Some(&(_, other)) = report.split.iter().find(|(from, _)| *from == id) else {
            return false;
        };
        let pos = |x: DropletId| engine.droplets().iter().find(|d| d.id == x).map(|d| d.pos);
        let (Some(pa), Some(pb)) = (pos(id), pos(other)) else {
            return false;
        };
        let step = &self.plan.steps[s];
        let mut halves = [(pa, id), (pb, other)];
        halves.sort();
        if let Some(m) = self.runs[s].module {
            let magnet = self.sites.modules()[m];
            if magnet.contains(halves[1].0) && !magnet.contains(halves[0].0) {
                halves.swap(0, 1);
            }
        }
        self.ids[step.inputs[0]] = None;
        self.ids[step.outputs[0]] = Some(halves[0].1);
        match step.outputs.get(1) {
            Some(&o) => self.ids[o] = Some(halves[1].1),
            None => self.runs[s].supernatant = Some(halves[1].1),
        }
        true
    }
}
