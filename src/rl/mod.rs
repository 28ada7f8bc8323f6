//! Reinforcement-learning side of routing: the observation encoder shared by the environment,
//! the trainer and the ONNX router, and the single-droplet routing environment.

mod clip;
pub mod conv;
pub mod encode;
pub mod env;
mod error;
pub mod export;
pub mod policy;
pub mod ppo;
pub mod run_files;
pub mod symmetry;
pub mod team;
pub mod train;

pub use error::TrainError;
