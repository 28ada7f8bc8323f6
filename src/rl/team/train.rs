//! Multi-agent PPO over [`TeamEnv`] games: `concurrent` (one policy per agent, each learning from
//! its own agent's transitions, the paper's best scheme) or `shared` (one policy learning from
//! every agent's). Each agent's transitions form their own trajectories for GAE; the updates are
//! the single-droplet trainer's, one [`Trainer`] per policy.

use super::env::{AgentStep, TEAM_ACTIONS, TeamEnv, TeamTeacher};
use crate::profile::Profile;
use crate::rl::policy::{PolicyNet, greedy_action};
use crate::rl::ppo::{EvalPoint, PpoConfig, Rollout, TrainSpec, Trainer, tensor4, to_vec};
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

/// One agent's transitions in one environment during a rollout, in time order.
#[derive(Debug, Default)]
struct Column {
    obs: Vec<f32>,
    actions: Vec<usize>,
    logps: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    finished: Vec<bool>,
    targets: Vec<f32>,
    bootstrap: f32,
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
                let device = crate::rl::ppo::train_device();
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
        let mut targets: Vec<Vec<f32>> = vec![Vec::new(); policies];
        for (i, c) in columns.iter().enumerate() {
            let p = self.scheme.policy_of(i % self.agents);
            append_with_gae(&mut rollouts[p], c, self.cfg.gamma, self.cfg.lambda);
            targets[p].extend_from_slice(&c.targets);
        }
        for ((l, r), t) in self.learners.iter_mut().zip(&rollouts).zip(&targets) {
            if imitate {
                l.learn_imitation(r, t);
            } else {
                l.learn(r);
            }
        }
        self.steps_done += (self.cfg.n_steps * self.envs.len()) as u64;
    }

    /// Steps every environment `n_steps` times, each live agent acting with its policy (while
    /// imitating, with the teacher's move for a share of the steps, every state labelled with it).
    fn collect(&mut self, imitate: bool) -> Vec<Column> {
        let n = self.agents;
        let shape = self.envs[0].shape();
        let nets: Vec<PolicyNet> = self.learners.iter().map(|l| l.model().valid()).collect();
        let mut columns: Vec<Column> = (0..self.envs.len() * n).map(|_| Column::default()).collect();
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
                let (logits, values) = net.forward(tensor4(batch.clone(), dims, &crate::rl::ppo::infer_device()));
                let (logits, values) = (to_vec(logits), to_vec(values));
                for (m, &(k, a)) in members.iter().enumerate() {
                    let (mut act, lp) =
                        Trainer::sample(&mut self.rng, &logits[m * TEAM_ACTIONS..(m + 1) * TEAM_ACTIONS]);
                    let col = &mut columns[k * n + a];
                    if imitate {
                        let label = labels[k][a];
                        if self.rng.random_bool(self.cfg.teacher_share) {
                            act = Trainer::sample(&mut self.rng, &label.map(|p| if p > 0.0 { 0.0 } else { -1e9 })).0;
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
                    columns[k * n + a].finished.push(s.finished);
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
    fn bootstrap(&self, columns: &mut [Column]) {
        let n = self.agents;
        let shape = self.envs[0].shape();
        for (p, l) in self.learners.iter().enumerate() {
            let members: Vec<(usize, usize)> = self
                .live_members(p)
                .into_iter()
                .filter(|&(k, a)| columns[k * n + a].finished.last() == Some(&false))
                .collect();
            if members.is_empty() {
                continue;
            }
            let batch = self.observe_all(&members);
            let dims = [members.len(), shape.channels, shape.height, shape.width];
            let (_, values) = l
                .model()
                .valid()
                .forward(tensor4(batch, dims, &crate::rl::ppo::infer_device()));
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

/// GAE over one agent's column, appended to `r`: a finished transition ends its trajectory, the
/// last unfinished one bootstraps from the column's value after the rollout.
fn append_with_gae(r: &mut Rollout, c: &Column, gamma: f32, lambda: f32) {
    let len = c.rewards.len();
    let mut adv = vec![0f32; len];
    let (mut next_adv, mut next_v) = (0f32, c.bootstrap);
    for s in (0..len).rev() {
        let live = if c.finished[s] { 0.0 } else { 1.0 };
        let delta = c.rewards[s] + gamma * next_v * live - c.values[s];
        next_adv = delta + gamma * lambda * live * next_adv;
        adv[s] = next_adv;
        next_v = c.values[s];
    }
    let obs_len = if len == 0 { 0 } else { c.obs.len() / c.actions.len() };
    r.obs.extend_from_slice(&c.obs[..len * obs_len]);
    r.actions.extend_from_slice(&c.actions[..len]);
    r.logps.extend_from_slice(&c.logps[..len]);
    r.ret.extend(adv.iter().zip(&c.values).map(|(a, v)| a + v));
    r.adv.extend(adv);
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
    let shape = env.shape();
    let mut obs = vec![0f32; shape.len()];
    let mut outcome = Vec::new();
    let (mut ok, mut ratio) = (0usize, 0f64);
    for _ in 0..games {
        env.reset();
        let bound = env.lower_bound().max(1);
        let mut steps = 0u32;
        loop {
            let mut actions = vec![0usize; held.agents];
            for (a, act) in actions.iter_mut().enumerate().filter(|(a, _)| env.live(*a)) {
                env.observe(a, &mut obs);
                let dims = [1, shape.channels, shape.height, shape.width];
                let (logits, _) =
                    nets[scheme.policy_of(a)].forward(tensor4(obs.clone(), dims, &crate::rl::ppo::infer_device()));
                let l = to_vec(logits);
                *act = greedy_action(&l[..TEAM_ACTIONS]);
            }
            steps += 1;
            if env.step(&actions, &mut outcome) {
                if (0..held.agents).all(|a| !env.live(a)) {
                    ok += 1;
                    ratio += f64::from(steps) / f64::from(bound);
                }
                break;
            }
        }
    }
    (
        ok as f64 / games as f64,
        if ok > 0 { ratio / ok as f64 } else { f64::NAN },
    )
}
