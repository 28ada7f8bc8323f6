//! The single-droplet routing environment of the paper: actions N/S/E/W, rewards +1.0 on
//! arrival, else +0.5 closer / −0.3 same / −0.8 farther (distance around blocked cells), an
//! episode cap of 2·(H+W) steps, a random task and modules per episode, healthy or degrading.

use super::encode::{ObsInput, ObsShape, encode, move_droplet};
use crate::chip::{Coord, Dir, Grid};
use crate::profile::Profile;
use crate::route::paths::bfs_distances;
use crate::sim::degradation::Wear;
use crate::sim::stream_seed;
use crate::sim::tasks::TaskGenerator;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Reward on reaching the destination.
pub const REWARD_ARRIVE: f32 = 1.0;
/// Reward for a step that shortens the distance.
pub const REWARD_CLOSER: f32 = 0.5;
/// Reward for a step that keeps it.
pub const REWARD_SAME: f32 = -0.3;
/// Reward for a step that lengthens it.
pub const REWARD_FARTHER: f32 = -0.8;

/// How electrodes wear in the environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WearMode {
    /// Every move succeeds.
    Healthy,
    /// The paper's degrading mode: the profile's wear law, accumulating over episodes.
    Degrading,
    /// A fresh random wear map each episode (some electrodes weak, a few nearly dead), shown in
    /// the health channel when the observation has one: what `rl-health` is trained on.
    Randomised,
}

/// Result of one environment step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Reward for the step.
    pub reward: f32,
    /// The droplet arrived.
    pub arrived: bool,
    /// The episode ended (arrived or hit the step cap).
    pub done: bool,
}

/// One single-droplet environment over a chip.
#[derive(Debug, Clone)]
pub struct RoutingEnv {
    grid: Grid,
    fixed: Vec<bool>,
    tasks: TaskGenerator,
    wear: Option<Wear>,
    mode: WearMode,
    /// Per-episode move success per electrode (randomised mode).
    health: Vec<f64>,
    rng: Pcg64Mcg,
    shape: ObsShape,
    blocked: Vec<bool>,
    dist: Vec<u32>,
    pos: Coord,
    dest: Coord,
    steps: usize,
    cap: usize,
    obs: Vec<f32>,
}

impl RoutingEnv {
    /// An environment on `profile`'s chip with a `channels`-channel observation (3, or 4 with
    /// the health channel) padded to `size`×`size`.
    pub fn new(profile: &Profile, size: usize, mode: WearMode, channels: usize, seed: u64) -> Self {
        let grid = profile.grid();
        let fixed = profile.fixed_blocked();
        let shape = ObsShape {
            channels,
            height: size.max(grid.rows()),
            width: size.max(grid.cols()),
        };
        let wear =
            (mode == WearMode::Degrading).then(|| Wear::draw(grid.len(), &profile.simulator, stream_seed(seed, 1)));
        let cap = 2 * (grid.rows() + grid.cols());
        let mut env = Self {
            tasks: TaskGenerator::new(grid.clone(), fixed.clone(), stream_seed(seed, 3)),
            rng: Pcg64Mcg::seed_from_u64(stream_seed(seed, 2)),
            obs: vec![0.0; shape.len()],
            blocked: fixed.clone(),
            dist: vec![0; grid.len()],
            pos: Coord::new(0, 0),
            dest: Coord::new(0, 0),
            steps: 0,
            cap,
            health: vec![1.0; grid.len()],
            fixed,
            grid,
            wear,
            mode,
            shape,
        };
        env.reset();
        env
    }

    /// The observation shape.
    pub fn shape(&self) -> ObsShape {
        self.shape
    }

    /// The current observation.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// Starts a new episode with a fresh random task and modules.
    pub fn reset(&mut self) -> &[f32] {
        let task = self.tasks.next_task();
        self.blocked.copy_from_slice(&self.fixed);
        for m in &task.modules {
            for c in m.cells() {
                self.blocked[self.grid.index(c)] = true;
            }
        }
        self.pos = task.start;
        self.dest = task.dest;
        self.steps = 0;
        self.dist = bfs_distances(&self.grid, &self.blocked, self.dest);
        if self.mode == WearMode::Randomised {
            self.randomise_health();
        }
        let health = (self.shape.channels > 3).then_some(self.health.as_slice());
        let input = ObsInput {
            grid: &self.grid,
            blocked: &self.blocked,
            droplet: self.pos,
            dest: self.dest,
            others: &[],
            health,
        };
        encode(&input, self.shape, &mut self.obs);
        &self.obs
    }

    /// Half the episodes stay healthy; the others get a random share (up to 40%) of worn
    /// electrodes with success rates between 0.05 and 0.9.
    fn randomise_health(&mut self) {
        self.health.fill(1.0);
        if self.rng.random_bool(0.5) {
            return;
        }
        let share = self.rng.random_range(0.05..0.4);
        for h in self.health.iter_mut() {
            if self.rng.random_bool(share) {
                *h = self.rng.random_range(0.05..0.9);
            }
        }
    }

    /// Current droplet position and destination.
    pub fn task(&self) -> (Coord, Coord) {
        (self.pos, self.dest)
    }

    /// Shortest-path length from the current position to the destination.
    pub fn distance(&self) -> u32 {
        self.dist[self.grid.index(self.pos)]
    }

    /// Takes action `a` (index into [`Dir::ALL`]); the observation is updated in place.
    /// A finished episode resets on the next call to [`RoutingEnv::reset`].
    pub fn step(&mut self, a: usize) -> Step {
        self.steps += 1;
        let dir = Dir::ALL[a & 3];
        let target = self
            .pos
            .step(dir)
            .filter(|t| self.grid.is_electrode(*t) && !self.blocked[self.grid.index(*t)]);
        let before = self.dist[self.grid.index(self.pos)];
        if let Some(t) = target {
            let p = match &mut self.wear {
                None => self.health[self.grid.index(self.pos)],
                Some(w) => {
                    let p = w.d(self.grid.index(self.pos));
                    w.actuate(self.grid.index(t));
                    p
                }
            };
            let moved = p >= 1.0 || self.rng.random::<f64>() < p;
            if moved {
                move_droplet(self.shape, &mut self.obs, self.pos, t);
                self.pos = t;
            }
        }
        let after = self.dist[self.grid.index(self.pos)];
        if self.pos == self.dest {
            return Step {
                reward: REWARD_ARRIVE,
                arrived: true,
                done: true,
            };
        }
        let reward = match after.cmp(&before) {
            std::cmp::Ordering::Less => REWARD_CLOSER,
            std::cmp::Ordering::Equal => REWARD_SAME,
            std::cmp::Ordering::Greater => REWARD_FARTHER,
        };
        Step {
            reward,
            arrived: false,
            done: self.steps >= self.cap,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_steps_along_the_distance_field_always_arrive() {
        let profile = Profile::minimal(10, 10);
        let mut env = RoutingEnv::new(&profile, 10, WearMode::Healthy, 3, 5);
        for _ in 0..50 {
            env.reset();
            loop {
                let here = env.dist[env.grid.index(env.pos)];
                let a = Dir::ALL
                    .iter()
                    .position(|d| {
                        env.pos
                            .step(*d)
                            .is_some_and(|n| env.grid.in_bounds(n) && env.dist[env.grid.index(n)] < here)
                    })
                    .unwrap_or(0);
                let s = env.step(a);
                if s.done {
                    assert!(s.arrived);
                    break;
                }
                assert_eq!(s.reward, REWARD_CLOSER);
            }
        }
    }
}
