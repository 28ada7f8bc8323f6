//! Planned cycles: an assay's own actuation (dispensing, mixing, merging, splitting, draining)
//! joined with the router's moves in one frame, checked by the interlock with exactly the
//! exceptions the plan names, and the planned merges, splits and drains told apart from
//! accidents when the droplets are seen again.

use super::{CycleReport, Engine, EngineError, Event, Matched};
use crate::chip::{Coord, DropletId, Frame};
use crate::interlock::{Allowance, CheckedFrame, Refusal};

/// What a plan asks of one cycle beside the router's moves.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CyclePlan {
    /// Electrodes energised for the droplets the plan drives itself.
    pub electrodes: Vec<Coord>,
    /// Reservoir relays energised (with the port: dispense; without: draw the droplet in).
    pub reservoirs: Vec<usize>,
    /// The merges, splits and drains this frame makes on purpose.
    pub allow: Allowance,
    /// Electrodes routing must avoid this cycle (the droplets the plan holds, with their
    /// neighbourhoods, and the modules in use), row-major; empty for none.
    pub avoid: Vec<bool>,
}

impl CyclePlan {
    fn frame(&self) -> Frame {
        Frame {
            electrodes: self.electrodes.clone(),
            reservoirs: self.reservoirs.clone(),
        }
    }
}

impl Engine {
    /// One cycle of `plan` and the router together: the router routes the droplets with a
    /// destination around `plan.avoid`; the plan's electrodes and the router's moves go out in
    /// one frame through the interlock. When the joint frame is refused, the plan's part goes
    /// first and each router move joins only if the frame still passes (the others wait a
    /// cycle); when the plan's part itself is refused, it is logged and only the router moves.
    pub fn step_planned(&mut self, plan: &CyclePlan) -> Result<CycleReport, EngineError> {
        let mask = self.route_mask(&plan.avoid);
        let (views, moves) = self.decide(Some(&mask))?;
        let (checked, kept) = self.join(plan, &moves);
        let waiting: Vec<DropletId> = views
            .iter()
            .zip(&moves)
            .zip(&kept)
            .filter(|((v, m), k)| (m.is_none() || !**k) && v.dest.is_some_and(|g| g != v.pos))
            .map(|((v, _), _)| v.id)
            .collect();
        let report = match checked {
            Ok((checked, allow)) => self.apply_checked(checked, &allow)?,
            Err(r) => self.refuse(r),
        };
        self.supervise(&waiting);
        self.tell_outcome(&views, Some(&mask));
        self.commit(report)
    }

    /// Whether the plan's own part would pass the interlock now (the router's moves aside).
    pub fn plan_check(&self, plan: &CyclePlan) -> Result<(), Refusal> {
        let positions: Vec<Coord> = self.droplets.iter().map(|d| d.pos).collect();
        self.interlock
            .check_with(&plan.frame(), &positions, &self.blocked, &plan.allow)
            .map(|_| ())
    }

    /// The blocked electrodes with `avoid` on top.
    fn route_mask(&self, avoid: &[bool]) -> Vec<bool> {
        let mut mask = self.blocked.clone();
        for (m, a) in mask.iter_mut().zip(avoid) {
            *m |= *a;
        }
        mask
    }

    /// The frame to send: the plan's part and the router's moves, as many of them as the
    /// interlock lets through. Returns it (or the refusal of the plan's part) and, per router
    /// move, whether it was kept.
    #[allow(clippy::type_complexity)]
    fn join(
        &mut self,
        plan: &CyclePlan,
        moves: &[Option<Coord>],
    ) -> (Result<(CheckedFrame, Allowance), Refusal>, Vec<bool>) {
        let positions: Vec<Coord> = self.droplets.iter().map(|d| d.pos).collect();
        let (interlock, blocked) = (&self.interlock, &self.blocked);
        let check = |frame: &Frame, allow: &Allowance| interlock.check_with(frame, &positions, blocked, allow);
        let mut all = plan.frame();
        all.electrodes.extend(moves.iter().flatten());
        if let Ok(c) = check(&all, &plan.allow) {
            return (Ok((c, plan.allow.clone())), moves.iter().map(Option::is_some).collect());
        }
        let mut frame = plan.frame();
        let mut allow = plan.allow.clone();
        let mut base = check(&frame, &allow);
        let held = base.as_ref().err().cloned();
        if held.is_some() {
            frame = Frame::empty();
            allow = Allowance::default();
            base = check(&frame, &allow);
        }
        let mut kept = vec![false; moves.len()];
        for (k, m) in moves.iter().enumerate() {
            let Some(m) = m else { continue };
            frame.electrodes.push(*m);
            match check(&frame, &allow) {
                Ok(c) => {
                    base = Ok(c);
                    kept[k] = true;
                }
                Err(_) => {
                    frame.electrodes.pop();
                }
            }
        }
        if let Some(r) = held {
            self.stats.refusals += 1;
            self.log(Event::HeldBack(r));
        }
        (base.map(|c| (c, allow)), kept)
    }

    /// Tells the planned merges, splits and drains of `allow` apart from losses and
    /// appearances, logs each as what it was, and fills the report's lists.
    pub(super) fn classify(
        &mut self,
        m: &Matched,
        before: &[(DropletId, Coord)],
        allow: &Allowance,
        report: &mut CycleReport,
    ) {
        let at_before = |pos: Coord| before.iter().find(|(_, p)| *p == pos).map(|b| b.0);
        let alive =
            |id: DropletId, droplets: &[super::TrackedDroplet]| droplets.iter().find(|d| d.id == id).map(|d| d.pos);
        let mut events = Vec::new();
        for &(id, at) in &m.lost {
            let partner = allow
                .merges
                .iter()
                .find_map(|&(a, b)| match (at_before(a), at_before(b)) {
                    (Some(x), Some(y)) if x == id => Some(y),
                    (Some(x), Some(y)) if y == id => Some(x),
                    _ => None,
                });
            let drained = allow.drains.iter().copied().find(|&r| self.profile.port(r) == Some(at));
            match partner.and_then(|p| alive(p, &self.droplets).map(|pos| (p, pos))) {
                Some((kept, pos)) => {
                    report.merged.push((kept, id));
                    events.push(Event::Merged {
                        kept,
                        absorbed: id,
                        at: pos,
                    });
                }
                None if drained.is_some() => {
                    if let Some(taken) = drained.and_then(|r| self.took_in.get_mut(r)) {
                        *taken = true;
                    }
                    report.drained.push(id);
                    events.push(Event::Drained { id, port: at });
                }
                None => events.push(Event::Lost { id, at }),
            }
        }
        for &(id, at) in &m.appeared {
            let from = allow
                .splits
                .iter()
                .filter_map(|&s| at_before(s).map(|f| (f, s)))
                .find(|(_, s)| s.manhattan(at) == 1)
                .map(|(f, _)| f);
            match from {
                Some(from) => {
                    report.split.push((from, id));
                    events.push(Event::Split { from, into: id, at });
                }
                None => {
                    report.appeared.push((id, at));
                    events.push(Event::Appeared { id, at });
                }
            }
        }
        for e in events {
            self.log(e);
        }
    }
}
