//! The one rollout buffer of the learning side: a [`Trajectory`] holds one agent's transitions in
//! time order as they were collected, its [`Trajectory::advantages`] are the one GAE, and a
//! [`Rollout`] is the batch of transitions with advantages and returns that a PPO or imitation
//! update takes (from `dmfb train`, the team trainer and `rl-online` alike).

use rand::Rng;
use rand_pcg::Pcg64Mcg;

/// One agent's transitions in one environment, in time order, and the value it bootstraps from
/// when its last transition did not end an episode.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// Observations, flat, one after another.
    pub obs: Vec<f32>,
    /// Action taken at each step.
    pub actions: Vec<usize>,
    /// Log-probability of each action under the policy that acted.
    pub logps: Vec<f32>,
    /// The critic's value of each state.
    pub values: Vec<f32>,
    /// Reward of each step.
    pub rewards: Vec<f32>,
    /// Whether each step ended the agent's episode.
    pub dones: Vec<bool>,
    /// The teacher's distribution over actions at each state (imitation only), flat.
    pub targets: Vec<f32>,
    /// The value of the state after the last step (0 when it ended an episode).
    pub bootstrap: f32,
}

impl Trajectory {
    /// Transitions whose reward is known.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Generalised advantage estimates (γ `gamma`, λ `lambda`): a finished step ends its
    /// trajectory, the last unfinished one bootstraps from [`Trajectory::bootstrap`].
    pub fn advantages(&self, gamma: f32, lambda: f32) -> Vec<f32> {
        let len = self.len();
        let mut adv = vec![0f32; len];
        let (mut next_adv, mut next_v) = (0f32, self.bootstrap);
        for s in (0..len).rev() {
            let live = if self.dones[s] { 0.0 } else { 1.0 };
            let delta = self.rewards[s] + gamma * next_v * live - self.values[s];
            next_adv = delta + gamma * lambda * live * next_adv;
            adv[s] = next_adv;
            next_v = self.values[s];
        }
        adv
    }
}

/// Transitions with their advantages and returns, ready for updates.
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    /// Observations, flat, `len` × the observation length.
    pub obs: Vec<f32>,
    /// Action taken (index into the network's actions).
    pub actions: Vec<usize>,
    /// Log-probability of the action under the policy that acted.
    pub logps: Vec<f32>,
    /// Advantages (GAE).
    pub adv: Vec<f32>,
    /// Value targets.
    pub ret: Vec<f32>,
    /// The teacher's distribution over the network's actions per transition, flat (imitation
    /// only; empty otherwise).
    pub targets: Vec<f32>,
}

impl Rollout {
    /// Transitions held.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Appends `t`'s transitions with their advantages and returns.
    pub fn append(&mut self, t: &Trajectory, gamma: f32, lambda: f32) {
        let adv = t.advantages(gamma, lambda);
        let len = t.len();
        let obs_len = t.obs.len().checked_div(t.actions.len()).unwrap_or(0);
        self.obs.extend_from_slice(&t.obs[..len * obs_len]);
        self.actions.extend_from_slice(&t.actions[..len]);
        self.logps.extend_from_slice(&t.logps[..len]);
        self.ret.extend(adv.iter().zip(&t.values).map(|(a, v)| a + v));
        self.adv.extend(adv);
        let per = t.targets.len().checked_div(t.actions.len()).unwrap_or(0);
        self.targets.extend_from_slice(&t.targets[..len * per]);
    }

    /// The transitions of environments stepped in lockstep (every trajectory as long as the
    /// first), step by step: transition `s` of trajectory `k` lands at `s * trajectories + k`.
    pub fn lockstep(trajectories: &[Trajectory], gamma: f32, lambda: f32) -> Self {
        let columns: Vec<Rollout> = trajectories
            .iter()
            .map(|t| {
                let mut r = Rollout::default();
                r.append(t, gamma, lambda);
                r
            })
            .collect();
        let steps = columns.first().map_or(0, Rollout::len);
        let mut out = Rollout::default();
        for s in 0..steps {
            for c in &columns {
                out.push_row(c, s);
            }
        }
        out
    }

    /// Appends transition `s` of `from`.
    fn push_row(&mut self, from: &Rollout, s: usize) {
        let obs_len = from.obs.len() / from.len().max(1);
        let per = from.targets.len() / from.len().max(1);
        self.obs.extend_from_slice(&from.obs[s * obs_len..(s + 1) * obs_len]);
        self.actions.push(from.actions[s]);
        self.logps.push(from.logps[s]);
        self.adv.push(from.adv[s]);
        self.ret.push(from.ret[s]);
        self.targets.extend_from_slice(&from.targets[s * per..(s + 1) * per]);
    }
}

/// Samples an action from `logits`; returns (action, log-probability).
pub fn sample(rng: &mut Pcg64Mcg, logits: &[f32]) -> (usize, f32) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exps: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
    let total: f32 = exps.iter().sum();
    let mut u = rng.random::<f32>() * total;
    let mut a = logits.len().saturating_sub(1);
    for (k, e) in exps.iter().enumerate() {
        if u < *e {
            a = k;
            break;
        }
        u -= e;
    }
    (a, (exps[a] / total).max(1e-12).ln())
}

/// Samples one of the actions a teacher's distribution allows, uniformly.
pub fn sample_teacher(rng: &mut Pcg64Mcg, teacher: &[f32]) -> usize {
    let mask: Vec<f32> = teacher.iter().map(|&p| if p > 0.0 { 0.0 } else { -1e9 }).collect();
    sample(rng, &mask).0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(rewards: &[f32], values: &[f32], dones: &[bool], bootstrap: f32) -> Trajectory {
        Trajectory {
            obs: vec![0.0; rewards.len() * 2],
            actions: vec![1; rewards.len()],
            logps: vec![-1.0; rewards.len()],
            values: values.to_vec(),
            rewards: rewards.to_vec(),
            dones: dones.to_vec(),
            targets: Vec::new(),
            bootstrap,
        }
    }

    #[test]
    fn gae_with_lambda_one_is_the_discounted_return_minus_the_value_and_stops_at_an_episode_end() {
        let t = trajectory(&[1.0, 2.0, 3.0], &[0.5, 0.25, 0.0], &[false, true, false], 10.0);
        let adv = t.advantages(0.5, 1.0);
        // Step 1 ends its episode: 2 − 0.25. Step 0: 1 + 0.5·2 − 0.5. Step 2 bootstraps: 3 + 0.5·10.
        assert_eq!(adv, vec![1.5, 1.75, 8.0]);
    }

    #[test]
    fn gae_with_lambda_zero_is_the_one_step_temporal_difference() {
        let t = trajectory(&[1.0, 1.0], &[2.0, 4.0], &[false, false], 8.0);
        assert_eq!(
            t.advantages(0.5, 0.0),
            vec![1.0 + 0.5 * 4.0 - 2.0, 1.0 + 0.5 * 8.0 - 4.0]
        );
    }

    #[test]
    fn lockstep_interleaves_trajectories_step_by_step_with_returns_of_advantage_plus_value() {
        let a = trajectory(&[1.0, 0.0], &[0.0, 0.0], &[false, true], 0.0);
        let mut b = trajectory(&[0.0, 5.0], &[1.0, 1.0], &[false, true], 0.0);
        b.actions = vec![3, 3];
        let r = Rollout::lockstep(&[a.clone(), b.clone()], 1.0, 1.0);
        assert_eq!(r.actions, vec![1, 3, 1, 3]);
        let (adv_a, adv_b) = (a.advantages(1.0, 1.0), b.advantages(1.0, 1.0));
        assert_eq!(r.adv, vec![adv_a[0], adv_b[0], adv_a[1], adv_b[1]]);
        assert_eq!(r.ret[1], adv_b[0] + 1.0);
        assert_eq!(r.obs.len(), 4 * 2);
    }
}
