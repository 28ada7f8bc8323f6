//! What every learning environment is to a trainer or an evaluation: agents (one for the
//! single-droplet [`RoutingEnv`](super::env::RoutingEnv), one per droplet for the team's
//! [`TeamEnv`](super::team::env::TeamEnv)), each observed on its own, all stepped together, an
//! episode's lower bound on steps. A new algorithm collects its experience through this trait;
//! [`greedy_play`] scores any policy on any environment.

use super::device::{infer_device, tensor4, to_vec};
use super::encode::ObsShape;
use super::policy::{PolicyNet, greedy_action};

/// What one agent got from a joint step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AgentStep {
    /// Whether the agent was still routing before the step (an arrived agent does not act).
    pub acted: bool,
    /// Its assessment.
    pub reward: f32,
    /// Whether its episode ended with this step (it arrived, or the episode hit the cap).
    pub finished: bool,
    /// Whether its move was refused by the fluidic rules.
    pub refused: bool,
}

/// A routing environment of one or more agents.
pub trait Environment {
    /// The observation shape of every agent.
    fn shape(&self) -> ObsShape;
    /// Agents in an episode.
    fn agents(&self) -> usize;
    /// Actions an agent chooses from.
    fn actions(&self) -> usize;
    /// Whether agent `a` is still routing in this episode.
    fn live(&self, a: usize) -> bool;
    /// Writes agent `a`'s observation into `out` (length `shape().len()`).
    fn observe(&self, a: usize, out: &mut [f32]);
    /// One joint step (`actions[a]` ignored for agents no longer routing), each agent's outcome
    /// written into `out`; returns whether the episode ended.
    fn step(&mut self, actions: &[usize], out: &mut Vec<AgentStep>) -> bool;
    /// Starts a new episode.
    fn reset(&mut self);
    /// The episode's least steps: its longest shortest path.
    fn lower_bound(&self) -> u32;
}

/// Plays `episodes` episodes greedily (each live agent's highest logit from `nets[policy_of(a)]`):
/// (share of episodes in which every agent arrived, mean steps / lower bound over those).
pub fn greedy_play(
    env: &mut dyn Environment,
    nets: &[PolicyNet],
    policy_of: impl Fn(usize) -> usize,
    episodes: usize,
) -> (f64, f64) {
    let shape = env.shape();
    let (agents, actions) = (env.agents(), env.actions());
    let dims = [1, shape.channels, shape.height, shape.width];
    let plain = infer_device();
    let (mut obs, mut outcome) = (vec![0f32; shape.len()], Vec::new());
    let (mut ok, mut ratio) = (0usize, 0f64);
    for _ in 0..episodes {
        env.reset();
        let bound = env.lower_bound().max(1);
        let mut steps = 0u32;
        loop {
            let mut chosen = vec![0usize; agents];
            for (a, act) in chosen.iter_mut().enumerate().filter(|(a, _)| env.live(*a)) {
                env.observe(a, &mut obs);
                let (logits, _) = nets[policy_of(a)].forward(tensor4(obs.clone(), dims, &plain));
                *act = greedy_action(&to_vec(logits)[..actions]);
            }
            steps += 1;
            if env.step(&chosen, &mut outcome) {
                if (0..agents).all(|a| !env.live(a)) {
                    ok += 1;
                    ratio += f64::from(steps) / f64::from(bound);
                }
                break;
            }
        }
    }
    (
        ok as f64 / episodes as f64,
        if ok > 0 { ratio / ok as f64 } else { f64::NAN },
    )
}
