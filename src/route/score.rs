//! Scoring an ONNX policy as its trainer scored it: the bare network (as the routers run it), greedy, on
//! seeded held-out healthy tasks (no revisit guard), with where the failed tasks ended.

use super::RouteError;
use super::rl::Policy;
use super::symmetry::symmetric_logits;
use crate::rl::env::RoutingEnv;
use crate::rl::held_out::Held;
use crate::rl::policy::greedy_action;
use serde::Serialize;
use std::collections::HashMap;

/// The tasks a policy is scored on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScoreSpec {
    /// How many tasks.
    pub tasks: usize,
    /// The training seed whose held-out tasks these are (the sidecar's final score used its
    /// first 1 000).
    pub seed: u64,
    /// Whether the tasks draw concurrent modules, as training does unless `--no-modules`.
    pub modules: bool,
    /// Whether each move is the network's logits averaged over the chip's eight symmetries
    /// ([`symmetric_logits`]) rather than one pass.
    pub symmetric: bool,
}

/// A policy's greedy score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    /// Chip side (the model's input side).
    pub size: usize,
    /// Tasks run.
    pub tasks: usize,
    /// Tasks in which the droplet arrived within the episode cap, 2·(H+W) steps.
    pub arrived: usize,
    /// Mean steps / shortest path over the arrivals (NaN without one).
    pub path_ratio: f64,
    /// Failures that ended bouncing among a few electrodes (one stood on more than 3 times).
    pub looped: usize,
    /// Failures in which most moves pushed into a wall, a hole or a module.
    pub stuck: usize,
    /// The other failures: moving on, never arriving.
    pub wandered: usize,
}

impl Score {
    /// Share of tasks arrived.
    pub fn success(&self) -> f64 {
        self.arrived as f64 / self.tasks.max(1) as f64
    }

    /// The Wilson 95% interval of the success share: where the policy's true rate lies, given
    /// this many tasks.
    pub fn interval95(&self) -> (f64, f64) {
        let (n, p, z) = (self.tasks.max(1) as f64, self.success(), 1.96f64);
        let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
        let half = z / (1.0 + z * z / n) * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
        ((centre - half).max(0.0), (centre + half).min(1.0))
    }
}

/// How one task ended.
enum Outcome {
    Arrived { steps: u32, shortest: u32 },
    Looped,
    Stuck,
    Wandered,
}

/// Scores a single-droplet policy (3 or 4 channels, square input) on `spec`'s tasks; `tick`
/// is called after each task.
pub fn score_policy(policy: &Policy, spec: ScoreSpec, mut tick: impl FnMut()) -> Result<Score, RouteError> {
    let s = policy.shape;
    if !(3..=4).contains(&s.channels) || s.height != s.width {
        return Err(RouteError::Model {
            path: policy.path.display().to_string(),
            reason: format!(
                "takes {} channels of {}x{}: scoring is for single-droplet policies (3 or 4 channels, square)",
                s.channels, s.height, s.width
            ),
        });
    }
    let size = s.height;
    let held = Held {
        size,
        channels: s.channels,
        modules: spec.modules,
    };
    let mut env = held.env(spec.seed);
    let mut score = Score {
        size,
        tasks: spec.tasks,
        arrived: 0,
        path_ratio: 0.0,
        looped: 0,
        stuck: 0,
        wandered: 0,
    };
    for _ in 0..spec.tasks {
        env.reset();
        match run_task(policy, &mut env, spec.symmetric)? {
            Outcome::Arrived { steps, shortest } => {
                score.arrived += 1;
                score.path_ratio += f64::from(steps) / f64::from(shortest.max(1));
            }
            Outcome::Looped => score.looped += 1,
            Outcome::Stuck => score.stuck += 1,
            Outcome::Wandered => score.wandered += 1,
        }
        tick();
    }
    score.path_ratio = if score.arrived > 0 {
        score.path_ratio / score.arrived as f64
    } else {
        f64::NAN
    };
    Ok(score)
}

/// Runs the policy's greedy moves on the task `env` has just drawn until the episode ends.
fn run_task(policy: &Policy, env: &mut RoutingEnv, symmetric: bool) -> Result<Outcome, RouteError> {
    let shortest = env.distance();
    let (mut steps, mut refused) = (0u32, 0u32);
    let mut visits: HashMap<crate::chip::Coord, u32> = HashMap::new();
    loop {
        let logits = if symmetric {
            symmetric_logits(policy, env.observation())?
        } else {
            policy.logits(env.observation())?
        };
        let action = greedy_action(&logits[..logits.len().min(4)]);
        let before = env.task().0;
        let step = env.step(action);
        steps += 1;
        if step.arrived {
            return Ok(Outcome::Arrived { steps, shortest });
        }
        let after = env.task().0;
        refused += u32::from(after == before);
        *visits.entry(after).or_insert(0) += 1;
        if step.done {
            let most = visits.values().copied().max().unwrap_or(0);
            return Ok(if 2 * refused > steps {
                Outcome::Stuck
            } else if most > 3 {
                Outcome::Looped
            } else {
                Outcome::Wandered
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(tasks: usize, arrived: usize) -> Score {
        Score {
            size: 5,
            tasks,
            arrived,
            path_ratio: 1.0,
            looped: tasks - arrived,
            stuck: 0,
            wandered: 0,
        }
    }

    #[test]
    fn the_wilson_interval_has_its_textbook_bounds() {
        // 0 of 100 and 100 of 100: the far bound is 3.7% from the edge (z = 1.96).
        let (lo, hi) = score(100, 0).interval95();
        assert!(lo.abs() < 1e-12, "{lo}");
        assert!((hi - 0.0370).abs() < 5e-4, "{hi}");
        let (lo, hi) = score(100, 100).interval95();
        assert!((lo - 0.9630).abs() < 5e-4 && (hi - 1.0).abs() < 1e-12, "{lo} {hi}");
        // 981 of 1 000: 97.05% to 98.78%, around the share, not centred on it.
        let (lo, hi) = score(1000, 981).interval95();
        assert!((lo - 0.9705).abs() < 5e-4 && (hi - 0.9878).abs() < 5e-4, "{lo} {hi}");
    }
}
