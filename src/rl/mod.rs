//! Reinforcement-learning side of routing: the observation encoder shared by the environments,
//! the trainers and the ONNX router; the environments behind one trait (`environment`); one
//! rollout buffer with one GAE (`rollout`), one PPO update (`update`) with imitation beside it,
//! the single-droplet trainer (`ppo`) and the team's (`team`), checkpoints and held-out scoring.

pub mod checkpoint;
mod clip;
pub mod config;
pub mod conv;
pub mod device;
pub mod encode;
pub mod env;
pub mod environment;
mod error;
pub mod export;
pub mod held_out;
mod imitation;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod run_files;
pub mod symmetry;
pub mod team;
pub mod train;
mod update;

pub use error::TrainError;
