//! Multi-droplet games (`dmfb eval --agents N`): N droplets placed at once on a simulated
//! chip, each routed to its own destination, stepped until every one has arrived, been given up
//! by the engine's stall handling, or the cycle cap. A game's figure is its makespan (cycles
//! until the last droplet arrived); it completes when every droplet arrived.

use super::error::{MAX_TASKS, RunError, check_count};
use super::spec::RunSpec;
use super::tasks::simulated_engine;
use super::totals::{Learning, RunTotals};
use crate::board::SimChip;
use crate::chip::joint::{DEFAULT_STATE_LIMIT, Solvability, solvability};
use crate::chip::{Coord, DropletId, rules};
use crate::engine::Engine;
use crate::profile::Profile;
use crate::route::RouterKind;
use crate::sim::stream_seed;
use crate::sim::tasks::{RoutingGame, TaskGenerator};
use serde::Serialize;

/// Most droplets in one game.
pub const MAX_AGENTS: usize = 8;

/// A game in which not every droplet arrived, and what an exhaustive search says of it.
#[derive(Debug, Clone, Serialize)]
pub struct IncompleteGame {
    /// The game's index (0-based) in its seed's sequence.
    pub game: usize,
    /// Whether the game had a solution on a healthy chip (`chip::joint`).
    pub verdict: Verdict,
}

/// What the exhaustive search said of a game a router did not complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase", tag = "kind", content = "makespan")]
pub enum Verdict {
    /// It had a solution, with this fewest cycles on a healthy chip.
    Solvable(u32),
    /// No legal joint moves bring every droplet home.
    Unsolvable,
    /// The search gave up at its bound on states.
    Undecided,
}

impl From<Solvability> for Verdict {
    fn from(s: Solvability) -> Self {
        match s {
            Solvability::Solvable(c) => Verdict::Solvable(c),
            Solvability::Unsolvable => Verdict::Unsolvable,
            Solvability::Unknown => Verdict::Undecided,
        }
    }
}

/// Outcome of one run of one router over multi-droplet games: the totals (`per_task` holds each
/// game's makespan, `per_task_completed` whether every droplet arrived, the shortest path is the
/// game's lower bound) and the verdict on each game that did not complete.
#[derive(Debug, Clone, Serialize)]
pub struct GameRun {
    /// The run's figures.
    #[serde(flatten)]
    pub totals: RunTotals,
    /// What a learning router did.
    #[serde(flatten)]
    pub learning: Learning,
    /// Each game that did not complete, with whether it had a solution at all.
    pub incomplete_games: Vec<IncompleteGame>,
}

/// Runs `router` over `spec.tasks` seeded games of `agents` droplets.
pub fn run_games(profile: &Profile, router: RouterKind, spec: &RunSpec, agents: usize) -> Result<GameRun, RunError> {
    check_count("--tasks", spec.tasks, MAX_TASKS)?;
    check_count("--agents", agents, MAX_AGENTS)?;
    let (mut engine, chip, _) = simulated_engine(profile, router, spec)?;
    let fixed = engine.blocked().to_vec();
    let mut games = TaskGenerator::new(profile.grid(), fixed, stream_seed(spec.seed, 5));
    let mut out = RunTotals::empty(router, spec.tasks);
    let mut incomplete = Vec::new();
    let mut shortest_total = 0u64;
    for index in 0..spec.tasks {
        let game = games
            .next_game(agents)
            .ok_or_else(|| RunError::NoGame(profile.label(), agents))?;
        let ids = start_game(&mut engine, &chip, &game)?;
        shortest_total += game_lower_bound(&engine, &game);
        let (cycles, all) = play(&mut engine, &chip, &ids, spec.cycle_cap * agents as u64, &mut out)?;
        out.record(cycles, all);
        if !all {
            let verdict = solvability(
                engine.grid(),
                engine.blocked(),
                &game.starts,
                &game.dests,
                DEFAULT_STATE_LIMIT,
            );
            incomplete.push(IncompleteGame {
                game: index,
                verdict: verdict.into(),
            });
        }
        spec.progress.tick();
    }
    let learning = out.finish(&engine, shortest_total);
    Ok(GameRun {
        totals: out,
        learning,
        incomplete_games: incomplete,
    })
}

/// Places the game's droplets, blocks its modules and routes each; their ids in game order.
fn start_game(engine: &mut Engine, chip: &SimChip, game: &RoutingGame) -> Result<Vec<DropletId>, RunError> {
    chip.lock().clear_droplets();
    for &s in &game.starts {
        chip.lock().place(s)?;
    }
    engine.set_task_modules(game.modules.clone());
    engine.resync()?;
    let mut ids = Vec::with_capacity(game.starts.len());
    for (&s, &d) in game.starts.iter().zip(&game.dests) {
        let id = droplet_at(engine, s).ok_or(RunError::NotSeen(s))?;
        engine.route(id, d)?;
        ids.push(id);
    }
    Ok(ids)
}

fn droplet_at(engine: &Engine, c: Coord) -> Option<DropletId> {
    engine.droplets().iter().find(|d| d.pos == c).map(|d| d.id)
}

/// The game's makespan if no droplet had to wait for another: its longest shortest path.
fn game_lower_bound(engine: &Engine, game: &RoutingGame) -> u64 {
    let grid = engine.grid();
    game.starts
        .iter()
        .zip(&game.dests)
        .map(|(&s, &d)| u64::from(crate::chip::paths::bfs_distances(grid, engine.blocked(), d)[grid.index(s)]))
        .max()
        .unwrap_or(0)
}

/// Steps until every droplet of `ids` has arrived or lost its task, or `cap` cycles; returns
/// (cycles until the last arrival or the end, whether all arrived).
fn play(
    engine: &mut Engine,
    chip: &SimChip,
    ids: &[DropletId],
    cap: u64,
    out: &mut RunTotals,
) -> Result<(u64, bool), RunError> {
    let mut before: Vec<Coord> = chip.lock().droplets().iter().map(|d| d.pos).collect();
    let mut arrived = vec![false; ids.len()];
    let mut cycles = 0;
    while cycles < cap {
        let routed = engine
            .droplets()
            .iter()
            .any(|d| d.dest.is_some() && ids.contains(&d.id));
        if !routed {
            break;
        }
        let report = engine.step()?;
        cycles += 1;
        let now: Vec<Coord> = chip.lock().droplets().iter().map(|d| d.pos).collect();
        if now.len() == before.len() && rules::check_joint(&before, &now).is_err() {
            out.violations += 1;
        }
        before = now;
        for (k, id) in ids.iter().enumerate() {
            arrived[k] |= report.arrived.contains(id);
        }
        if arrived.iter().all(|a| *a) {
            return Ok((cycles, true));
        }
    }
    Ok((cycles, false))
}
