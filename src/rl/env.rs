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
    /// An environment on `profile`'s chip with a `channels`-channel observation padded to
    /// `size`×`size`; `degrading` selects the degrading mode (wear from the profile).
    pub fn new(profile: &Profile, size: usize, degrading: bool, seed: u64) -> Self {
        let grid = profile.grid();
        let mut fixed = grid.missing_mask().to_vec();
        for m in profile.module_rects() {
            for c in m.cells() {
                fixed[grid.index(c)] = true;
            }
        }
        let shape = ObsShape {
            channels: 3,
            height: size.max(grid.rows()),
            width: size.max(grid.cols()),
        };
        let wear = degrading.then(|| Wear::draw(grid.len(), &profile.simulator, stream_seed(seed, 1)));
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
            fixed,
            grid,
            wear,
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
        let input = ObsInput {
            grid: &self.grid,
            blocked: &self.blocked,
            droplet: self.pos,
            dest: self.dest,
            others: &[],
            health: None,
        };
        encode(&input, self.shape, &mut self.obs);
        &self.obs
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
            let moved = match &mut self.wear {
                None => true,
                Some(w) => {
                    let p = w.d(self.grid.index(self.pos));
                    w.actuate(self.grid.index(t));
                    p >= 1.0 || self.rng.random::<f64>() < p
                }
            };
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
        let mut env = RoutingEnv::new(&profile, 10, false, 5);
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
