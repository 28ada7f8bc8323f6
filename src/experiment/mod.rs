//! Headless experiments on the simulated chip, for every front end (`dmfb sim`, `dmfb eval`, the
//! tests and the benches): a [`RunSpec`] says what to run (tasks, seed, wear, models, a lowered
//! electrode, a store, a progress callback; no command-line or terminal type), [`run_routing`]
//! runs one router over seeded single-droplet tasks into a [`TaskRun`], [`run_games`] over
//! multi-droplet games into a [`GameRun`], both sharing one [`RunTotals`]; [`evaluate`] compares
//! routers over seeds into an [`EvalReport`].

mod error;
pub mod eval;
pub mod games;
mod spec;
pub mod tasks;
mod totals;

pub use error::{MAX_TASKS, RunError, check_count};
pub use eval::{EvalReport, EvalSpec, RouterSummary, evaluate};
pub use games::{GameRun, IncompleteGame, MAX_AGENTS, Verdict, run_games};
pub use spec::{Lowered, LoweredParseError, ModelPaths, Progress, RunSpec};
pub use tasks::{LoweredReport, TaskRun, run_routing};
pub use totals::{Learning, RunTotals};
