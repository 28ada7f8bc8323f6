//! The multi-droplet routing environment (the paper's PettingZoo game): N droplets, each with its
//! own task, moved together every step on one chip. Each agent earns the paper's cooperative
//! assessment (+1.0 on arrival, −0.05 for a step closer, −0.1 otherwise, −0.8 when within
//! Manhattan distance 2 of another droplet) and −0.8 for a move that would break a fluidic rule:
//! such a move is held, and the joint frame of the others' moves goes through the chip's
//! interlock exactly as on a bench. An episode ends when every droplet has arrived or at the cap.

use crate::chip::paths::{UNREACHABLE, bfs_distances_into};
use crate::chip::{Coord, Dir, Frame, Grid, Rect, rules};
use crate::interlock::Interlock;
use crate::profile::Profile;
use crate::rl::encode::{ObsShape, TeamInput, encode_team};
use crate::rl::env::WearMode;
use crate::rl::environment::{AgentStep, Environment};
use crate::sim::degradation::Wear;
use crate::sim::stream_seed;
use crate::sim::tasks::{RoutingGame, TaskGenerator};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Assessment on reaching the destination.
pub const TEAM_ARRIVE: f32 = 1.0;
/// Assessment of a step that shortens the distance.
pub const TEAM_CLOSER: f32 = -0.05;
/// Assessment of a step that does not.
pub const TEAM_NOT_CLOSER: f32 = -0.1;
/// Adjustment when another droplet is within Manhattan distance 2 after the joint move.
pub const TEAM_TOO_CLOSE: f32 = -0.8;
/// Adjustment for a move the fluidic rules refuse (the droplet holds).
pub const TEAM_REFUSED: f32 = -0.8;
/// Actions of a team's agent: N, S, E, W (as [`Dir::ALL`]) and stay.
pub const TEAM_ACTIONS: usize = 5;
/// The stay action: the droplet holds where it is (no electrode energised for it).
pub const STAY: usize = 4;

/// A teacher for a team: each droplet's next cell (`None` or its own cell: hold), e.g. a
/// multi-droplet planner. Imitation labels every state the team visits with its moves.
pub trait TeamTeacher: Send {
    /// The moves for droplets at `droplets` heading for `dests` (`None`: arrived, an obstacle)
    /// on `grid` with `blocked` electrodes.
    fn moves(
        &mut self,
        grid: &Grid,
        blocked: &[bool],
        droplets: &[Coord],
        dests: &[Option<Coord>],
    ) -> Vec<Option<Coord>>;
    /// A new game starts: forget what the last one taught (e.g. a planner's priorities).
    fn reset(&mut self) {}
}

/// One multi-droplet environment over a chip.
#[derive(Debug, Clone)]
pub struct TeamEnv {
    grid: Grid,
    fixed: Vec<bool>,
    games: TaskGenerator,
    interlock: Interlock,
    agents: usize,
    shape: ObsShape,
    mode: WearMode,
    wear: Option<Wear>,
    health: Vec<f64>,
    rng: Pcg64Mcg,
    game: RoutingGame,
    blocked: Vec<bool>,
    pos: Vec<Coord>,
    dests: Vec<Option<Coord>>,
    dist: Vec<Vec<u32>>,
    queue: Vec<usize>,
    steps: usize,
    cap: usize,
    /// Joint frames the interlock refused although the rules had passed them (must stay 0).
    pub interlock_refusals: u64,
}

impl TeamEnv {
    /// A game of `agents` droplets on `profile`'s chip, observations of `channels` (5, or 6 with
    /// wear) padded to `size`×`size`; `None` when the chip has no room for that many droplets.
    pub fn new(
        profile: &Profile,
        size: usize,
        agents: usize,
        mode: WearMode,
        channels: usize,
        seed: u64,
    ) -> Option<Self> {
        let grid = profile.grid();
        let fixed = profile.fixed_blocked();
        let mut games = TaskGenerator::new(grid.clone(), fixed.clone(), stream_seed(seed, 3));
        let game = games.next_game(agents)?;
        let wear =
            (mode == WearMode::Degrading).then(|| Wear::draw(grid.len(), &profile.simulator, stream_seed(seed, 1)));
        let shape = ObsShape {
            channels,
            height: size.max(grid.rows()),
            width: size.max(grid.cols()),
        };
        let mut env = Self {
            cap: 2 * (grid.rows() + grid.cols()),
            interlock: Interlock::new(profile),
            health: vec![1.0; grid.len()],
            rng: Pcg64Mcg::seed_from_u64(stream_seed(seed, 2)),
            blocked: vec![false; grid.len()],
            pos: Vec::new(),
            dests: Vec::new(),
            dist: vec![vec![0; grid.len()]; agents],
            queue: Vec::with_capacity(grid.len()),
            steps: 0,
            interlock_refusals: 0,
            grid,
            fixed,
            games,
            agents,
            shape,
            mode,
            wear,
            game,
        };
        env.start();
        Some(env)
    }

    /// Sets the largest share of the chip that a game's modules may cover (0: no modules) and
    /// starts a new episode.
    pub fn set_module_share(&mut self, share: f64) {
        self.games.module_share = share.clamp(0.0, 1.0);
        self.reset();
    }

    fn start(&mut self) {
        self.blocked.copy_from_slice(&self.fixed);
        for c in self.game.modules.iter().flat_map(Rect::cells) {
            self.blocked[self.grid.index(c)] = true;
        }
        self.pos.clone_from(&self.game.starts);
        self.dests = self.game.dests.iter().copied().map(Some).collect();
        for (a, d) in self.game.dests.iter().enumerate() {
            bfs_distances_into(&self.grid, &self.blocked, *d, &mut self.dist[a], &mut self.queue);
        }
        self.steps = 0;
        if self.mode == WearMode::Randomised {
            crate::rl::env::randomise_health(&mut self.rng, &mut self.health);
        }
    }

    /// Where the droplets are, and their destinations while routed.
    pub fn droplets(&self) -> (&[Coord], &[Option<Coord>]) {
        (&self.pos, &self.dests)
    }

    /// The teacher's moves for this state as action distributions, one per agent: all on the
    /// direction of its next cell, or on [`STAY`] for a hold.
    pub fn teacher_targets(&self, teacher: &mut dyn TeamTeacher) -> Vec<[f32; TEAM_ACTIONS]> {
        let moves = teacher.moves(&self.grid, &self.blocked, &self.pos, &self.dests);
        (0..self.agents)
            .map(|a| {
                let here = self.pos[a];
                let next = moves.get(a).copied().flatten().filter(|c| *c != here);
                let k = next.and_then(|n| here.dir_to(n)).map_or(STAY, |d| d.index());
                let mut out = [0f32; TEAM_ACTIONS];
                out[k] = 1.0;
                out
            })
            .collect()
    }

    fn distance(&self, a: usize) -> u32 {
        self.dist[a][self.grid.index(self.pos[a])]
    }

    /// Each live agent's target electrode, if its action leads onto a free electrode.
    fn proposals(&self, actions: &[usize]) -> Vec<Option<Coord>> {
        (0..self.agents)
            .map(|a| {
                let act = *actions.get(a)?;
                self.live(a).then_some(())?;
                let t = self.pos[a].step(*Dir::ALL.get(act)?)?;
                (self.grid.is_electrode(t) && !self.blocked[self.grid.index(t)]).then_some(t)
            })
            .collect()
    }

    /// Holds every move that would come within one electrode of another droplet's next or
    /// current cell; returns the moves left and which were held.
    fn hold_rule_breakers(&self, targets: Vec<Option<Coord>>) -> (Vec<Option<Coord>>, Vec<bool>) {
        let next = |j: usize| targets[j].unwrap_or(self.pos[j]);
        let refused: Vec<bool> = (0..self.agents)
            .map(|i| {
                targets[i].is_some_and(|t| {
                    (0..self.agents)
                        .filter(|&j| j != i)
                        .any(|j| !rules::static_ok(t, next(j)) || !rules::dynamic_ok(t, self.pos[j]))
                })
            })
            .collect();
        let kept = targets
            .iter()
            .zip(&refused)
            .map(|(t, r)| if *r { None } else { *t })
            .collect();
        (kept, refused)
    }

    /// The frame of the moves goes through the interlock; a refused frame holds every droplet.
    fn through_interlock(&mut self, targets: Vec<Option<Coord>>) -> Vec<Option<Coord>> {
        let frame = Frame::of(targets.iter().flatten().copied());
        if self.interlock.check(&frame, &self.pos, &self.blocked).is_ok() {
            targets
        } else {
            self.interlock_refusals += 1;
            vec![None; self.agents]
        }
    }

    /// Moves each droplet with a target, succeeding with its electrode's health.
    fn apply(&mut self, targets: &[Option<Coord>]) {
        for (a, t) in targets.iter().enumerate() {
            let Some(t) = *t else { continue };
            let from = self.grid.index(self.pos[a]);
            let p = match &mut self.wear {
                None => self.health[from],
                Some(w) => {
                    let p = w.d(from);
                    w.actuate(self.grid.index(t));
                    p
                }
            };
            if p >= 1.0 || self.rng.random::<f64>() < p {
                self.pos[a] = t;
            }
        }
    }

    /// The paper's assessment of agent `a` after the joint move (`before`: its distance then).
    fn assessment(&self, a: usize, before: u32) -> f32 {
        let base = if self.pos[a] == self.game.dests[a] {
            TEAM_ARRIVE
        } else if self.distance(a) < before {
            TEAM_CLOSER
        } else {
            TEAM_NOT_CLOSER
        };
        let crowded = (0..self.agents).any(|j| j != a && self.pos[j].manhattan(self.pos[a]) <= 2);
        base + if crowded { TEAM_TOO_CLOSE } else { 0.0 }
    }
}

impl Environment for TeamEnv {
    /// The observation shape of every agent.
    fn shape(&self) -> ObsShape {
        self.shape
    }

    /// Droplets in a game.
    fn agents(&self) -> usize {
        self.agents
    }

    /// Starts a new episode with a fresh game (the last one again if the chip found no room).
    fn reset(&mut self) {
        if let Some(g) = self.games.next_game(self.agents) {
            self.game = g;
        }
        self.start();
    }

    /// Whether agent `a` is still routing in this episode.
    fn live(&self, a: usize) -> bool {
        self.dests[a].is_some()
    }

    /// The game's makespan if no droplet waited: its longest shortest path.
    fn lower_bound(&self) -> u32 {
        (0..self.agents)
            .map(|a| self.dist[a][self.grid.index(self.game.starts[a])])
            .filter(|d| *d != UNREACHABLE)
            .max()
            .unwrap_or(0)
    }

    /// Writes agent `a`'s observation into `out` (length `shape().len()`).
    fn observe(&self, a: usize, out: &mut [f32]) {
        let health = (self.shape.channels > 5).then_some(self.health.as_slice());
        let input = TeamInput {
            grid: &self.grid,
            blocked: &self.blocked,
            droplets: &self.pos,
            dests: &self.dests,
            me: a,
            health,
        };
        encode_team(&input, self.shape, out);
    }

    /// Takes one joint step (`actions[a]` an index into [`Dir::ALL`], or [`STAY`]; ignored for
    /// arrived agents), writing each agent's outcome into `out`; returns whether the episode ended.
    fn step(&mut self, actions: &[usize], out: &mut Vec<AgentStep>) -> bool {
        self.steps += 1;
        out.clear();
        out.extend((0..self.agents).map(|a| AgentStep {
            acted: self.live(a),
            ..AgentStep::default()
        }));
        let targets = self.proposals(actions);
        let (targets, refused) = self.hold_rule_breakers(targets);
        let targets = self.through_interlock(targets);
        let before: Vec<u32> = (0..self.agents).map(|a| self.distance(a)).collect();
        self.apply(&targets);
        let ended_by_cap = self.steps >= self.cap;
        for a in 0..self.agents {
            if !out[a].acted {
                continue;
            }
            let s = &mut out[a];
            s.refused = refused[a];
            s.reward = self.assessment(a, before[a]) + if refused[a] { TEAM_REFUSED } else { 0.0 };
            if self.pos[a] == self.game.dests[a] {
                self.dests[a] = None;
                s.finished = true;
            }
        }
        let done = ended_by_cap || (0..self.agents).all(|a| !self.live(a));
        if done {
            for s in out.iter_mut().filter(|s| s.acted) {
                s.finished = true;
            }
        }
        done
    }

    fn actions(&self) -> usize {
        TEAM_ACTIONS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(agents: usize, seed: u64) -> TeamEnv {
        TeamEnv::new(&Profile::minimal(10, 10), 10, agents, WearMode::Healthy, 5, seed).expect("room")
    }

    #[test]
    fn random_play_never_breaks_a_rule_and_every_episode_ends() {
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        let mut e = env(3, 4);
        let mut out = Vec::new();
        let mut episodes = 0;
        for _ in 0..20_000 {
            let before = e.pos.clone();
            let actions: Vec<usize> = (0..3).map(|_| rng.random_range(0..4)).collect();
            let done = e.step(&actions, &mut out);
            assert!(rules::check_joint(&before, &e.pos).is_ok(), "{before:?} -> {:?}", e.pos);
            assert!(e.steps <= e.cap);
            if done {
                episodes += 1;
                e.reset();
            }
        }
        assert_eq!(e.interlock_refusals, 0);
        assert!(episodes >= 20_000 / 40, "{episodes}");
    }

    #[test]
    fn a_move_into_another_droplets_neighbourhood_is_held_and_penalised() {
        let mut e = env(2, 1);
        e.blocked.fill(false);
        e.pos = vec![Coord::new(5, 2), Coord::new(5, 5)];
        e.game.dests = vec![Coord::new(5, 9), Coord::new(0, 5)];
        e.dests = e.game.dests.iter().copied().map(Some).collect();
        for a in 0..2 {
            let d = e.game.dests[a];
            bfs_distances_into(&e.grid, &e.blocked, d, &mut e.dist[a], &mut e.queue);
        }
        let (east, north) = (Dir::E.index(), Dir::N.index());
        let mut out = Vec::new();
        e.step(&[east, north], &mut out);
        // (5,3) and (4,5) are two columns apart: both moves keep the rules.
        assert_eq!(e.pos, vec![Coord::new(5, 3), Coord::new(4, 5)]);
        assert!(!out[0].refused);
        e.step(&[east, north], &mut out);
        // (5,4) would touch (4,5), where the other droplet is now (the dynamic rule): held.
        assert!(out[0].refused, "{out:?}");
        assert_eq!(e.pos[0], Coord::new(5, 3));
        assert!(out[0].reward < TEAM_NOT_CLOSER);
        assert!(!out[1].refused);
    }

    #[test]
    fn arrived_agents_stop_acting_and_the_episode_ends_when_all_arrive() {
        let mut e = env(2, 3);
        let mut out = Vec::new();
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let mut arrivals = 0;
        for _ in 0..5_000 {
            let actions: Vec<usize> = (0..2).map(|_| rng.random_range(0..4)).collect();
            let live: Vec<bool> = (0..2).map(|a| e.live(a)).collect();
            let done = e.step(&actions, &mut out);
            for a in 0..2 {
                assert_eq!(out[a].acted, live[a]);
                if out[a].acted && out[a].reward > 0.0 && !e.live(a) {
                    arrivals += 1;
                }
            }
            if done {
                assert!(out.iter().all(|s| !s.acted || s.finished));
                e.reset();
            }
        }
        assert!(arrivals > 0);
    }
}
