//! The one integration-test binary (it links burn, tract and ratatui once): one module per area.

mod architecture;
mod assay;
mod bench;
mod common;
mod first_failure;
mod games;
mod golden;
mod headless;
mod hostile;
mod import;
mod interlock;
mod interop;
mod marl;
mod models;
mod online;
mod profiles;
mod real_look;
mod rl;
mod shift_register;
mod stall;
mod store;
mod study;
mod tmux_e2e;
mod tui;
mod twin;
mod vision;
