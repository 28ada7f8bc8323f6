//! Clearing jams: droplets moved out of a waiting step's way, the priority a stuck step takes,
//! and the way it wants to go.

use super::*;

impl Executor {
    /// Clears finished evictions, and when a step has waited long for room, sends the idle
    /// droplet no running step owns that lies nearest its site to a parking spot.
    pub(super) fn evict(&mut self, engine: &mut Engine) {
        self.evictions.retain(|&(id, spot)| {
            engine
                .droplets()
                .iter()
                .any(|d| d.id == id && d.pos != spot && d.dest == Some(spot))
        });
        let Some(s) = self.pending_eviction.take() else {
            return;
        };
        let near = self.wanted_area(s, engine);
        let seen = seen(engine);
        let path = self.way_through(s, engine);
        // Idle droplets no step is working with, and those of later steps that are waiting for
        // a way themselves (priority goes to the earlier step).
        let idle: Vec<&crate::engine::TrackedDroplet> = engine
            .droplets()
            .iter()
            .filter(|d| d.dest.is_none() && self.ids.contains(&Some(d.id)) && self.yields_to(d.id, s))
            .collect();
        // Those in the way of the waiting droplet's way there first, then the nearest: the
        // first that has somewhere to go goes (one that is walled in itself waits for the next).
        let on_path = |d: &crate::engine::TrackedDroplet| path.iter().position(|c| c.chebyshev(d.pos) <= 1);
        let distance = |d: &crate::engine::TrackedDroplet| near.iter().map(|c| c.chebyshev(d.pos)).min().unwrap_or(0);
        let mut order: Vec<&crate::engine::TrackedDroplet> = idle;
        order.sort_by_key(|d| (on_path(d).unwrap_or(usize::MAX), distance(d), d.id));
        let mut clear: Vec<Coord> = near.iter().chain(&path).flat_map(|&c| around(c)).collect();
        for d in order {
            if let Some(spot) = self.spot_for(d, &clear, &path, &seen, engine) {
                let d = d.clone();
                self.send_away(s, &d, spot, engine);
                return;
            }
            clear.push(d.pos);
        }
    }

    /// A parking spot for idle droplet `d` clear of `clear` (else at least off `path`), other
    /// than where it is.
    fn spot_for(
        &self,
        d: &crate::engine::TrackedDroplet,
        clear: &[Coord],
        path: &[Coord],
        seen: &[Seen],
        engine: &Engine,
    ) -> Option<Coord> {
        let held = self.held_by_others(usize::MAX);
        let reach = self.steps_from(d.id, d.pos, engine);
        let rank = |c: Coord| self.steps_to(&reach, c);
        let mut strict = clear.to_vec();
        strict.push(d.pos);
        let mut loose = path.to_vec();
        loose.push(d.pos);
        self.sites
            .park_away(d.id, &rank, seen, &held, &strict)
            .or_else(|| self.sites.park_away(d.id, &rank, seen, &held, &loose))
            .filter(|&p| p != d.pos)
    }

    /// Routes idle droplet `d` to `spot` for step `s`, holding its own step back meanwhile.
    fn send_away(&mut self, s: usize, d: &crate::engine::TrackedDroplet, spot: Coord, engine: &mut Engine) {
        if engine.route(d.id, spot).is_err() {
            return;
        }
        if let Some(t) = self.owner(d.id)
            && let Some(Stage::Goto { backoff, .. }) = self.runs[t].stages.front_mut()
        {
            *backoff = 4 * self.stall_cycles;
        }
        self.evicted_routes += 1;
        self.evictions.push((d.id, spot));
        let name = self.droplet_of(d.id).map(|x| x.name.clone()).unwrap_or_default();
        let step = self.plan.steps[s].number;
        self.log.push(format!(
            "cycle {}: moving idle droplet {name} from {} to {spot} to make room for step {step}",
            self.cycle, d.pos
        ));
    }

    /// Whether droplet `id` may be moved out of step `s`'s way: no step works with it, or a later
    /// step owns it and is itself waiting for a route.
    pub(super) fn yields_to(&self, id: DropletId, s: usize) -> bool {
        match self.owner(id) {
            None => true,
            Some(t) if self.priority == Some(s) => t != s,
            Some(t) => t > s && matches!(self.runs[t].stages.front(), Some(Stage::Goto { dest: None, .. })),
        }
    }

    /// The shortest way, around the fixed obstacles only, from step `s`'s moving droplet to
    /// where it wants to go (a port or its module), if it has one.
    pub(super) fn way_through(&self, s: usize, engine: &Engine) -> Vec<Coord> {
        let Some(Stage::Goto { who, target, .. }) = self.runs[s].stages.front() else {
            return Vec::new();
        };
        let Some(from) = self.pos_of(s, *who, engine) else {
            return Vec::new();
        };
        let goal = match target {
            Target::Port => self.runs[s].reservoir.and_then(|r| engine.profile().port(r)),
            Target::Module => self.runs[s].module.map(|m| self.sites.modules()[m].origin),
            Target::Approach => [Who::In(0), Who::In(1)]
                .into_iter()
                .filter(|w| w != who)
                .find_map(|w| self.pos_of(s, w, engine)),
            _ => None,
        };
        let Some(goal) = goal else {
            return Vec::new();
        };
        let grid = self.sites.grid();
        let mask: Vec<bool> = grid.coords().map(|c| !self.sites.usable(c)).collect();
        crate::chip::paths::shortest_path(grid, &mask, from, goal).unwrap_or_default()
    }

    /// The cells step `s` is waiting to use or get out of: where its moving droplet is, its
    /// module, or its reservoirs' ports.
    pub(super) fn wanted_area(&self, s: usize, engine: &Engine) -> Vec<Coord> {
        let mut area: Vec<Coord> = match self.runs[s].stages.front() {
            Some(Stage::Goto { who, .. }) => self.pos_of(s, *who, engine).into_iter().collect(),
            _ => {
                let port = self.runs[s].reservoir.and_then(|r| engine.profile().port(r));
                let own = [Who::In(0), Who::In(1), Who::Supernatant]
                    .into_iter()
                    .filter_map(|w| self.pos_of(s, w, engine));
                port.into_iter().chain(own).collect()
            }
        };
        if let Some(m) = self.runs[s].module {
            area.extend(self.sites.modules()[m].cells());
        }
        area
    }
}
