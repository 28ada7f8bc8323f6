//! The single-droplet routing environment of the paper: actions N/S/E/W, rewards +1.0 on
//! arrival, else +0.5 closer / −0.3 same / −0.8 farther (distance around blocked cells), an
//! episode cap of 2·(H+W) steps, a random task and modules per episode, healthy or degrading.

use super::encode::{CH_BLOCKED, CH_DEST, CH_DROPLET, CH_WEAR, ObsShape, encode_blocked, move_droplet};
use super::environment::{AgentStep, Environment};
use super::policy::ACTIONS;
use crate::chip::paths::{bfs_distances_into, cost_to_go};
use crate::chip::{Coord, Dir, Grid};
use crate::profile::Profile;
use crate::sim::degradation::Wear;
use crate::sim::stream_seed;
use crate::sim::tasks::{RoutingTask, TaskGenerator};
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

/// Lowest health the teacher assumes, so a dead electrode costs a large but finite 1/h.
const TEACHER_MIN_HEALTH: f64 = 1e-3;

/// How electrodes wear in the environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WearMode {
    /// Every move succeeds.
    Healthy,
    /// The paper's degrading mode: the profile's wear law, accumulating over episodes.
    Degrading,
    /// A fresh random wear map each episode (some electrodes weak, a few nearly dead), shown in
    /// the health channel when the observation has one: what `rl-health` is trained on.
    #[value(alias = "randomized")]
    Randomised,
    /// The digital twin: one chip's health estimate, set with [`RoutingEnv::set_health`], the
    /// same in every episode until it is set again (what `rl-twin` fine-tunes on).
    #[value(skip)]
    Twin,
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
    tasks: TaskGenerator,
    /// The episode's task (its module list reused from episode to episode).
    task: RoutingTask,
    wear: Option<Wear>,
    mode: WearMode,
    /// Per-episode move success per electrode (randomised mode).
    health: Vec<f64>,
    rng: Pcg64Mcg,
    shape: ObsShape,
    blocked: Vec<bool>,
    dist: Vec<u32>,
    queue: Vec<usize>,
    /// Expected cycles to the destination under the episode's health (Σ 1/h of the electrodes
    /// left), the teacher's cost when the health is visible (unused without the health channel:
    /// the teacher then reads `dist`).
    expected: Vec<f64>,
    pos: Coord,
    dest: Coord,
    steps: usize,
    cap: usize,
    obs: Vec<f32>,
    /// The observation of the empty chip (padding, missing and fixed blocked electrodes), which
    /// each episode starts from.
    empty_obs: Vec<f32>,
}

impl RoutingEnv {
    /// An environment on `profile`'s chip with a `channels`-channel observation (3, or 4 with
    /// the health channel) padded to `size`×`size`.
    pub fn new(profile: &Profile, size: usize, mode: WearMode, channels: usize, seed: u64) -> Self {
        let wear = (mode == WearMode::Degrading)
            .then(|| Wear::draw(profile.grid().len(), &profile.simulator, stream_seed(seed, 1)));
        Self::build(
            profile.grid(),
            profile.fixed_blocked(),
            wear,
            size,
            mode,
            channels,
            seed,
        )
    }

    /// A digital twin of one chip: its electrode array and fixed blocked cells, moves that
    /// succeed with the electrode's `health` (row-major), random tasks and modules per episode.
    pub fn twin(grid: Grid, fixed: Vec<bool>, health: &[f64], size: usize, channels: usize, seed: u64) -> Self {
        let mut env = Self::build(grid, fixed, None, size, WearMode::Twin, channels, seed);
        env.set_health(health);
        env
    }

    /// Sets the twin's health map (row-major, one per electrode; extra or missing entries are
    /// ignored or left healthy) and starts a new episode under it.
    pub fn set_health(&mut self, health: &[f64]) {
        self.health.fill(1.0);
        for (h, v) in self.health.iter_mut().zip(health) {
            *h = v.clamp(0.0, 1.0);
        }
        self.reset();
    }

    /// Sets the largest share of the chip that a task's concurrent modules may cover (0: tasks
    /// without modules) and starts a new episode.
    pub fn set_module_share(&mut self, share: f64) {
        self.tasks.module_share = share.clamp(0.0, 1.0);
        self.reset();
    }

    fn build(
        grid: Grid,
        fixed: Vec<bool>,
        wear: Option<Wear>,
        size: usize,
        mode: WearMode,
        channels: usize,
        seed: u64,
    ) -> Self {
        let shape = ObsShape {
            channels,
            height: size.max(grid.rows()),
            width: size.max(grid.cols()),
        };
        let cap = 2 * (grid.rows() + grid.cols());
        let mut empty_obs = vec![0.0; shape.len()];
        encode_blocked(&grid, &fixed, shape, &mut empty_obs);
        let mut env = Self {
            tasks: TaskGenerator::new(grid.clone(), fixed.clone(), stream_seed(seed, 3)),
            task: RoutingTask::placeholder(),
            empty_obs,
            queue: Vec::with_capacity(grid.len()),
            rng: Pcg64Mcg::seed_from_u64(stream_seed(seed, 2)),
            obs: vec![0.0; shape.len()],
            blocked: fixed,
            dist: vec![0; grid.len()],
            expected: vec![0.0; grid.len()],
            pos: Coord::new(0, 0),
            dest: Coord::new(0, 0),
            steps: 0,
            cap,
            health: vec![1.0; grid.len()],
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

    /// Starts a new episode with a fresh random task and modules. Allocates nothing without the
    /// health channel (the observation is rewritten in place from the empty chip's).
    pub fn reset(&mut self) -> &[f32] {
        self.tasks.next_task_into(&mut self.task);
        self.blocked.copy_from_slice(self.tasks.blocked());
        self.pos = self.task.start;
        self.dest = self.task.dest;
        self.steps = 0;
        bfs_distances_into(&self.grid, &self.blocked, self.dest, &mut self.dist, &mut self.queue);
        if self.mode == WearMode::Randomised {
            self.randomise_health();
        }
        if self.shape.channels > 3 {
            let health = &self.health;
            self.expected = cost_to_go(&self.grid, &self.blocked, self.dest, |from, _| {
                1.0 / health[from].max(TEACHER_MIN_HEALTH)
            });
        }
        self.write_observation();
        &self.obs
    }

    /// Starts the episode over on the same task: the same start, destination, modules and
    /// health map (no new draw), so a task the policy got wrong is seen again.
    pub fn restart(&mut self) -> &[f32] {
        self.pos = self.task.start;
        self.steps = 0;
        self.write_observation();
        &self.obs
    }

    /// The episode's observation: the empty chip's, the modules blocked, the destination, the
    /// droplet and (with the health channel) the wear — what [`super::encode::encode`] gives.
    fn write_observation(&mut self) {
        let (shape, obs) = (self.shape, &mut self.obs);
        obs.copy_from_slice(&self.empty_obs);
        for c in self.task.modules.iter().flat_map(|m| m.cells()) {
            obs[shape.at(CH_BLOCKED, c)] = 1.0;
        }
        obs[shape.at(CH_DEST, self.dest)] = 1.0;
        obs[shape.at(CH_DROPLET, self.pos)] = 1.0;
        if shape.channels > CH_WEAR {
            for (i, h) in self.health.iter().enumerate() {
                obs[shape.at(CH_WEAR, self.grid.coord(i))] = (1.0 - h).clamp(0.0, 1.0) as f32;
            }
        }
    }

    /// Half the episodes stay healthy; the others get a random share (up to 40%) of worn
    /// electrodes with success rates between 0.05 and 0.9.
    fn randomise_health(&mut self) {
        randomise_health(&mut self.rng, &mut self.health);
    }

    /// Current droplet position and destination.
    pub fn task(&self) -> (Coord, Coord) {
        (self.pos, self.dest)
    }

    /// Shortest-path length from the current position to the destination.
    pub fn distance(&self) -> u32 {
        self.dist[self.grid.index(self.pos)]
    }

    /// The teacher's action distribution for the current state: uniform over the actions that
    /// minimise the expected cycles to the destination — the shortest path when the observation
    /// has no health channel, Σ 1/h over the electrodes left when it has (the move model
    /// `source`: leaving an electrode of health h takes 1/h tries on average).
    pub fn teacher(&self) -> [f32; 4] {
        let here = self.grid.index(self.pos);
        let step = 1.0 / self.health_for_teacher(here);
        let q: Vec<Option<f64>> = Dir::ALL
            .iter()
            .map(|d| {
                let t = self.pos.step(*d)?;
                (self.grid.is_electrode(t) && !self.blocked[self.grid.index(t)])
                    .then(|| step + self.cost_left(self.grid.index(t)))
                    .filter(|q| q.is_finite())
            })
            .collect();
        let best = q.iter().flatten().copied().fold(f64::INFINITY, f64::min);
        let mut out = [0f32; 4];
        if best.is_finite() {
            for (k, v) in q.iter().enumerate() {
                if v.is_some_and(|v| v <= best + 1e-9) {
                    out[k] = 1.0;
                }
            }
        } else {
            out = [1.0; 4];
        }
        let total: f32 = out.iter().sum();
        out.map(|v| v / total)
    }

    /// The teacher's cost from electrode `i` to the destination: expected cycles with the
    /// health channel, steps without.
    fn cost_left(&self, i: usize) -> f64 {
        if self.shape.channels > 3 {
            self.expected[i]
        } else {
            f64::from(self.dist[i])
        }
    }

    fn health_for_teacher(&self, i: usize) -> f64 {
        if self.shape.channels > 3 {
            self.health[i].max(TEACHER_MIN_HEALTH)
        } else {
            1.0
        }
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

impl Environment for RoutingEnv {
    fn shape(&self) -> ObsShape {
        self.shape
    }

    fn agents(&self) -> usize {
        1
    }

    fn actions(&self) -> usize {
        ACTIONS
    }

    fn live(&self, _a: usize) -> bool {
        self.pos != self.dest
    }

    fn observe(&self, _a: usize, out: &mut [f32]) {
        out.copy_from_slice(&self.obs);
    }

    fn step(&mut self, actions: &[usize], out: &mut Vec<AgentStep>) -> bool {
        let s = RoutingEnv::step(self, actions.first().copied().unwrap_or(0));
        out.clear();
        out.push(AgentStep {
            acted: true,
            reward: s.reward,
            finished: s.done,
            refused: false,
        });
        s.done
    }

    fn reset(&mut self) {
        RoutingEnv::reset(self);
    }

    fn lower_bound(&self) -> u32 {
        self.distance()
    }
}

/// A randomised-mode episode's health map: half the episodes healthy, the others with a random
/// share (up to 40 %) of electrodes whose moves succeed with 0.05 to 0.9.
pub(crate) fn randomise_health(rng: &mut Pcg64Mcg, health: &mut [f64]) {
    health.fill(1.0);
    if rng.random_bool(0.5) {
        return;
    }
    let share = rng.random_range(0.05..0.4);
    for h in health.iter_mut() {
        if rng.random_bool(share) {
            *h = rng.random_range(0.05..0.9);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chip::paths::bfs_distances;
    use crate::rl::encode::{ObsInput, encode};

    #[test]
    fn the_observation_kept_in_place_equals_a_fresh_encoding() {
        let mut profile = Profile::minimal(7, 9);
        profile.grid.missing = vec![[0, 3], [5, 5]];
        for (mode, channels) in [
            (WearMode::Healthy, 3),
            (WearMode::Randomised, 4),
            (WearMode::Degrading, 3),
        ] {
            let mut env = RoutingEnv::new(&profile, 10, mode, channels, 4);
            for episode in 0..200 {
                env.reset();
                for a in 0..episode % 7 {
                    env.step(a);
                }
                let health = (channels > 3).then_some(env.health.as_slice());
                let input = ObsInput {
                    grid: &env.grid,
                    blocked: &env.blocked,
                    droplet: env.pos,
                    dest: env.dest,
                    others: &[],
                    health,
                };
                let mut fresh = vec![0.0; env.shape.len()];
                encode(&input, env.shape, &mut fresh);
                assert_eq!(env.observation(), fresh.as_slice(), "{mode:?}, episode {episode}");
                let want = bfs_distances(&env.grid, &env.blocked, env.dest);
                assert_eq!(env.dist, want, "{mode:?}, episode {episode}");
            }
        }
    }

    #[test]
    fn a_restarted_episode_is_the_same_task_from_its_start_and_a_reset_draws_another() {
        let mut env = RoutingEnv::new(&Profile::minimal(12, 12), 12, WearMode::Randomised, 4, 9);
        for _ in 0..20 {
            let start = env.observation().to_vec();
            let (health, blocked) = (env.health.clone(), env.blocked.clone());
            for a in [0, 2, 1, 3, 2] {
                env.step(a);
            }
            assert_eq!(env.restart(), start.as_slice());
            assert_eq!((env.health.clone(), env.blocked.clone()), (health, blocked));
            assert_eq!((env.steps, env.pos), (0, env.task.start));
            assert_ne!(env.reset(), start.as_slice());
        }
    }

    #[test]
    fn the_teacher_follows_shortest_paths_and_avoids_worn_electrodes() {
        let profile = Profile::minimal(8, 8);
        let mut env = RoutingEnv::new(&profile, 8, WearMode::Healthy, 3, 11);
        for _ in 0..50 {
            env.reset();
            let t = env.teacher();
            assert!((t.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            for (k, p) in t.iter().enumerate() {
                if *p > 0.0 {
                    let n = env.pos.step(Dir::ALL[k]).expect("a legal step");
                    assert_eq!(env.dist[env.grid.index(n)] + 1, env.distance());
                }
            }
        }
        // With the health channel, a nearly dead electrode on the only short way is avoided.
        let mut env = RoutingEnv::new(&profile, 8, WearMode::Healthy, 4, 11);
        env.reset();
        env.blocked.fill(false);
        env.pos = Coord::new(4, 1);
        env.dest = Coord::new(4, 6);
        env.health.fill(1.0);
        env.health[env.grid.index(Coord::new(4, 2))] = 0.01;
        env.dist = bfs_distances(&env.grid, &env.blocked, env.dest);
        let health = env.health.clone();
        env.expected = cost_to_go(&env.grid, &env.blocked, env.dest, |f, _| 1.0 / health[f]);
        let t = env.teacher();
        assert_eq!(t[Dir::E.index()], 0.0);
        assert!(t.iter().sum::<f32>() > 0.99);
    }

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
