//! dmfb: a bench console for digital microfluidic biochips — chip model, profiles, simulator,
//! routers, the control-loop engine, and the console on top.

pub mod bench;
pub mod board;
pub mod chip;
pub mod cli;
pub mod engine;
pub mod eval;
pub mod health;
pub mod profile;
pub mod rl;
pub mod route;
pub mod sim;
pub mod tui;
pub mod vision;
