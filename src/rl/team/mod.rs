//! Multi-droplet routing as multi-agent RL: the team environment, concurrent and shared PPO,
//! the team manifest and the training run that writes it.

pub mod env;
pub mod manifest;
pub mod run;
pub mod train;
