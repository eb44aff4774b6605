//! quadwheel-rl: robot-agnostic PPO (asymmetric actor-critic, as rsl_rl) on a hand-written CPU MLP.
//!
//! - [`mlp`]: the network math (gemm-based MLP, Adam, grad clipping) behind [`mlp::MlpBackend`];
//! - [`ppo`]: the PPO learner; [`config::PpoConfig`]: every hyperparameter;
//! - [`env::VecEnv`]: what a task implements; [`trainer::Trainer`]: rollouts, updates, logs, checkpoints;
//! - [`policy::Policy`]: loading a trained policy and deterministic inference; [`bench`]: `quadwheel bench ppo`.
#![deny(unsafe_code)]
// Index loops over several parallel arrays read better in numeric code.
#![allow(clippy::needless_range_loop)]

pub mod bench;
pub mod config;
pub mod env;
mod files;
pub mod mlp;
pub mod normalizer;
pub mod policy;
pub mod ppo;
pub mod trainer;

pub use config::{LrSchedule, PpoConfig};
pub use env::{EpisodeStats, PolicyLayout, StepResult, Term, VecEnv};
pub use files::write_atomic;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// Invalid configuration.
    #[error("config: {0}")]
    Config(String),
    /// File-system error on a path.
    #[error("{0}: {1}")]
    Io(String, #[source] std::io::Error),
    /// A checkpoint or policy file that cannot be used; the message names what is wrong.
    #[error("{path}: {msg}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong.
        msg: String,
    },
    /// The environment refused an operation.
    #[error("environment: {0}")]
    Env(String),
}
