//! Held-out scoring of a single-droplet policy: the healthy tasks a training seed keeps out of
//! training (the same for the trainer's evaluations and for `dmfb score`), played greedily.

use super::env::{RoutingEnv, WearMode};
use super::environment::greedy_play;
use super::policy::PolicyNet;
use crate::profile::Profile;
use crate::sim::stream_seed;

/// One greedy evaluation during training.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalPoint {
    /// Environment steps trained so far.
    pub steps: u64,
    /// Share of held-out healthy tasks completed.
    pub success: f64,
    /// Mean (policy steps / shortest path) over completed tasks.
    pub path_ratio: f64,
    /// Mean episode reward over the last rollouts.
    pub mean_reward: f64,
    /// Wall seconds since this process started the run (a resumed run counts afresh).
    pub wall_s: f64,
}

/// The held-out tasks a network is evaluated on: its input side and channels, and whether the
/// tasks draw modules.
#[derive(Debug, Clone, Copy)]
pub struct Held {
    /// Chip and input side.
    pub size: usize,
    /// Observation channels.
    pub channels: usize,
    /// Whether tasks draw concurrent modules.
    pub modules: bool,
}

impl Held {
    /// The environment that draws training seed `seed`'s held-out tasks, the same for the
    /// trainer's evaluations and for `dmfb score`.
    pub fn env(self, seed: u64) -> RoutingEnv {
        let profile = Profile::minimal(self.size, self.size);
        let stream = stream_seed(seed, 99);
        let mut env = RoutingEnv::new(&profile, self.size, WearMode::Healthy, self.channels, stream);
        if !self.modules {
            env.set_module_share(0.0);
        }
        env
    }
}

/// Runs a network greedily on `tasks` of training seed `seed`'s healthy held-out tasks: (success
/// share, mean policy-steps / shortest-path over the successes).
pub fn evaluate_greedy(model: &PolicyNet, held: Held, tasks: usize, seed: u64) -> (f64, f64) {
    greedy_play(&mut held.env(seed), std::slice::from_ref(model), |_| 0, tasks)
}
