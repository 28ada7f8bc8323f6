//! dmfb: a bench console for digital microfluidic biochips — chip model, profiles, simulator,
//! health estimate, interlock, boards and camera, learned policies, routers, the control-loop
//! engine, and the console and commands on top. ARCHITECTURE.md gives the layers.

pub mod assay;
pub mod board;
pub mod chip;
pub mod cmd;
pub mod engine;
pub mod experiment;
pub mod files;
pub mod fuzzing;
pub mod health;
pub mod interlock;
pub mod profile;
pub mod rl;
pub mod route;
pub mod sim;
pub mod store;
pub mod study;
pub mod tui;
pub mod vision;
