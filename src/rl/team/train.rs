//! Multi-agent PPO over [`TeamEnv`] games: `concurrent` (one policy per agent, each learning from
//! its own agent's transitions, the paper's best scheme) or `shared` (one policy learning from
//! every agent's). Each agent's transitions form their own [`Trajectory`] for the one GAE; the
//! updates are the one PPO update's, one [`Trainer`] per policy.

use super::env::{TEAM_ACTIONS, TeamEnv, TeamTeacher};
use crate::profile::Profile;
use crate::rl::config::{PpoConfig, TrainSpec};
use crate::rl::device::{infer_device, tensor4, to_vec, train_device};
use crate::rl::environment::{AgentStep, Environment, greedy_play};
use crate::rl::held_out::EvalPoint;
use crate::rl::policy::PolicyNet;
use crate::rl::ppo::Trainer;
use crate::rl::rollout::{Rollout, Trajectory, sample, sample_teacher};
use crate::sim::stream_seed;
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// How a team's agents share policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// One policy per agent (the paper's concurrent learning).
    Concurrent,
    /// One policy for every agent (parameter sharing).
    Shared,
}

impl Scheme {
    /// Policies a team of `agents` has under this scheme.
    pub fn policies(self, agents: usize) -> usize {
        match self {
            Scheme::Concurrent => agents,
            Scheme::Shared => 1,
        }
    }

    /// The policy agent `a` acts with.
    pub fn policy_of(self, a: usize) -> usize {
        match self {
            Scheme::Concurrent => a,
            Scheme::Shared => 0,
        }
    }
}

/// A team's training run.
pub struct TeamTrainer {
    /// What each policy is (size, channels, seed, steps counted in joint steps).
    pub spec: TrainSpec,
    /// Agents per game.
    pub agents: usize,
    /// The policy-sharing scheme.
    pub scheme: Scheme,
    cfg: PpoConfig,
    learners: Vec<Trainer>,
    envs: Vec<TeamEnv>,
    rng: Pcg64Mcg,
    /// Joint environment steps done.
    pub steps_done: u64,
    running: Vec<f64>,
    scores: Vec<f64>,
    /// Moves the fluidic rules held during training.
    pub refused_moves: u64,
    teachers: Vec<Box<dyn TeamTeacher>>,
}

impl TeamTrainer {
    /// A fresh run: `cfg.envs` games of `agents` droplets on `spec.size` chips; `None` when the
    /// chip has no room for that many droplets.
    pub fn new(spec: TrainSpec, cfg: PpoConfig, agents: usize, scheme: Scheme) -> Option<Self> {
        let profile = Profile::minimal(spec.size, spec.size);
        let mut envs = Vec::with_capacity(cfg.envs);
        for k in 0..cfg.envs {
            let seed = stream_seed(spec.seed, 1000 + k as u64);
            let mut env = TeamEnv::new(&profile, spec.size, agents, spec.wear, spec.channels, seed)?;
            if !spec.modules {
                env.set_module_share(0.0);
            }
            envs.push(env);
        }
        let learners = (0..scheme.policies(agents))
            .map(|p| {
                let seed = stream_seed(spec.seed, 50 + p as u64);
                let mut l = Trainer::learner(TrainSpec { seed, ..spec.clone() }, cfg.clone());
                let device = train_device();
                l.set_model(PolicyNet::with_action_count(
                    spec.channels,
                    spec.size,
                    TEAM_ACTIONS,
                    seed,
                    &device,
                ));
                l
            })
            .collect();
        Some(Self {
            rng: Pcg64Mcg::seed_from_u64(stream_seed(spec.seed, 7)),
            running: vec![0.0; envs.len()],
            scores: Vec::new(),
            refused_moves: 0,
            teachers: Vec::new(),
            steps_done: 0,
            learners,
            envs,
            cfg,
            spec,
            agents,
            scheme,
        })
    }

    /// Gives every environment a teacher (`make(k)` for environment k) for the imitation phase,
    /// the first `spec.imitate_steps` joint steps.
    pub fn set_teachers(&mut self, mut make: impl FnMut(usize) -> Box<dyn TeamTeacher>) {
        self.teachers = (0..self.envs.len()).map(&mut make).collect();
    }

    /// Whether the run is still imitating its teachers.
    pub fn imitating(&self) -> bool {
        !self.teachers.is_empty() && self.steps_done < self.spec.imitate_steps
    }

    /// The policies' learners, one per policy.
    pub fn learners(&self) -> &[Trainer] {
        &self.learners
    }

    /// Mutable access to the learners (to warm-start or resume them).
    pub fn learners_mut(&mut self) -> &mut [Trainer] {
        &mut self.learners
    }

    /// One rollout of `n_steps` joint steps in every environment, then `epochs` of PPO updates
    /// for each policy on its agents' transitions.
    pub fn iterate(&mut self) {
        let imitate = self.imitating();
        let mut columns = self.collect(imitate);
        self.bootstrap(&mut columns);
        let policies = self.learners.len();
        let mut rollouts: Vec<Rollout> = (0..policies).map(|_| Rollout::default()).collect();
        for (i, c) in columns.iter().enumerate() {
            let p = self.scheme.policy_of(i % self.agents);
            rollouts[p].append(c, self.cfg.gamma, self.cfg.lambda);
        }
        for (l, r) in self.learners.iter_mut().zip(&rollouts) {
            if imitate {
                l.learn_imitation(r);
            } else {
                l.learn(r);
            }
        }
        self.steps_done += (self.cfg.n_steps * self.envs.len()) as u64;
    }

    /// Steps every environment `n_steps` times, each live agent acting with its policy (while
    /// imitating, with the teacher's move for a share of the steps, every state labelled with it).
    fn collect(&mut self, imitate: bool) -> Vec<Trajectory> {
        let n = self.agents;
        let shape = self.envs[0].shape();
        let nets: Vec<PolicyNet> = self.learners.iter().map(|l| l.model().valid()).collect();
        let mut columns: Vec<Trajectory> = (0..self.envs.len() * n).map(|_| Trajectory::default()).collect();
        let mut outcome: Vec<AgentStep> = Vec::with_capacity(n);
        for _ in 0..self.cfg.n_steps {
            let labels: Vec<Vec<[f32; TEAM_ACTIONS]>> = if imitate {
                let (envs, teachers) = (&self.envs, &mut self.teachers);
                envs.iter()
                    .zip(teachers.iter_mut())
                    .map(|(e, t)| e.teacher_targets(t.as_mut()))
                    .collect()
            } else {
                Vec::new()
            };
            let mut actions = vec![0usize; self.envs.len() * n];
            for (p, net) in nets.iter().enumerate() {
                let members = self.live_members(p);
                if members.is_empty() {
                    continue;
                }
                let batch = self.observe_all(&members);
                let dims = [members.len(), shape.channels, shape.height, shape.width];
                let (logits, values) = net.forward(tensor4(batch.clone(), dims, &infer_device()));
                let (logits, values) = (to_vec(logits), to_vec(values));
                for (m, &(k, a)) in members.iter().enumerate() {
                    let (mut act, lp) = sample(&mut self.rng, &logits[m * TEAM_ACTIONS..(m + 1) * TEAM_ACTIONS]);
                    let col = &mut columns[k * n + a];
                    if imitate {
                        let label = labels[k][a];
                        if self.rng.random_bool(self.cfg.teacher_share) {
                            act = sample_teacher(&mut self.rng, &label);
                        }
                        col.targets.extend_from_slice(&label);
                    }
                    col.obs
                        .extend_from_slice(&batch[m * shape.len()..(m + 1) * shape.len()]);
                    col.actions.push(act);
                    col.logps.push(lp);
                    col.values.push(values[m]);
                    actions[k * n + a] = act;
                }
            }
            for k in 0..self.envs.len() {
                let done = self.envs[k].step(&actions[k * n..(k + 1) * n], &mut outcome);
                for (a, s) in outcome.iter().enumerate().filter(|(_, s)| s.acted) {
                    columns[k * n + a].rewards.push(s.reward);
                    columns[k * n + a].dones.push(s.finished);
                    self.running[k] += f64::from(s.reward);
                    self.refused_moves += u64::from(s.refused);
                }
                if done {
                    self.scores.push(std::mem::take(&mut self.running[k]));
                    self.envs[k].reset();
                    if let Some(t) = self.teachers.get_mut(k) {
                        t.reset();
                    }
                }
            }
        }
        columns
    }

    /// (environment, agent) pairs acting with policy `p` that are still routing.
    fn live_members(&self, p: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (k, env) in self.envs.iter().enumerate() {
            for a in (0..self.agents).filter(|&a| self.scheme.policy_of(a) == p && env.live(a)) {
                out.push((k, a));
            }
        }
        out
    }

    /// The observations of `members` ((environment, agent) pairs), one after another.
    fn observe_all(&self, members: &[(usize, usize)]) -> Vec<f32> {
        let len = self.envs[0].shape().len();
        let mut batch = vec![0f32; members.len() * len];
        for (chunk, &(k, a)) in batch.chunks_mut(len).zip(members) {
            self.envs[k].observe(a, chunk);
        }
        batch
    }

    /// The value of each agent still routing at the rollout's end, to bootstrap its column.
    fn bootstrap(&self, columns: &mut [Trajectory]) {
        let n = self.agents;
        let shape = self.envs[0].shape();
        for (p, l) in self.learners.iter().enumerate() {
            let members: Vec<(usize, usize)> = self
                .live_members(p)
                .into_iter()
                .filter(|&(k, a)| columns[k * n + a].dones.last() == Some(&false))
                .collect();
            if members.is_empty() {
                continue;
            }
            let batch = self.observe_all(&members);
            let dims = [members.len(), shape.channels, shape.height, shape.width];
            let (_, values) = l.model().valid().forward(tensor4(batch, dims, &infer_device()));
            for (m, v) in to_vec(values).into_iter().enumerate() {
                let (k, a) = members[m];
                columns[k * n + a].bootstrap = v;
            }
        }
    }

    /// Episodes finished since the last call and their mean team score (the sum of every
    /// agent's assessments in the game; NaN for none).
    pub fn take_scores(&mut self) -> (u64, f64) {
        let s = std::mem::take(&mut self.scores);
        let mean = if s.is_empty() {
            f64::NAN
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        };
        (s.len() as u64, mean)
    }

    /// Greedy play of the current policies on `games` held-out healthy games.
    pub fn evaluate(&self, games: usize) -> EvalPoint {
        let nets: Vec<PolicyNet> = self.learners.iter().map(|l| l.model().valid()).collect();
        let held = HeldGames {
            size: self.spec.size,
            agents: self.agents,
            channels: self.spec.channels,
            modules: self.spec.modules,
            seed: stream_seed(self.spec.seed, 99),
        };
        let (success, ratio) = evaluate_team(&nets, self.scheme, &held, games);
        EvalPoint {
            steps: self.steps_done,
            success,
            path_ratio: ratio,
            mean_reward: f64::NAN,
            wall_s: 0.0,
        }
    }
}

/// The held-out games a team is scored on.
#[derive(Debug, Clone, Copy)]
pub struct HeldGames {
    /// Chip and input side.
    pub size: usize,
    /// Droplets per game.
    pub agents: usize,
    /// Observation channels.
    pub channels: usize,
    /// Whether games draw modules.
    pub modules: bool,
    /// Seed of the games.
    pub seed: u64,
}

/// Plays `games` healthy games greedily (each agent's highest logit; a move onto a blocked or
/// missing electrode or one the rules hold wastes the step): (share of games where every droplet
/// arrived, mean makespan / lower bound over those).
pub fn evaluate_team(nets: &[PolicyNet], scheme: Scheme, held: &HeldGames, games: usize) -> (f64, f64) {
    let profile = Profile::minimal(held.size, held.size);
    let Some(mut env) = TeamEnv::new(
        &profile,
        held.size,
        held.agents,
        crate::rl::env::WearMode::Healthy,
        held.channels,
        held.seed,
    ) else {
        return (0.0, f64::NAN);
    };
    if !held.modules {
        env.set_module_share(0.0);
    }
    greedy_play(&mut env, nets, |a| scheme.policy_of(a), games)
}
