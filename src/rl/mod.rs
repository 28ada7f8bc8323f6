//! Reinforcement-learning side of routing: the observation encoder shared by the environment,
//! the trainer and the ONNX router, and the single-droplet routing environment.

pub mod encode;
pub mod env;
pub mod export;
pub mod policy;
pub mod ppo;
pub mod train;
