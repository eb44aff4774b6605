//! quadwheel-rl: robot-agnostic PPO (asymmetric actor-critic, as rsl_rl) on a hand-written CPU MLP.
//!
//! - [`mlp`]: the network math (gemm-based MLP, Adam, grad clipping) behind [`mlp::MlpBackend`];
//! - [`ppo`]: the PPO learner; [`config::PpoConfig`]: every hyperparameter;
//! - [`env::VecEnv`]: what a task implements; [`trainer::Trainer`]: rollouts, updates, logs, checkpoints;
//! - [`symmetry`]: left-right mirror maps for data augmentation (`symmetry_augmentation`);
//! - [`policy::Policy`]: loading a trained policy and deterministic inference; [`bench`](mod@bench): `quadwheel bench ppo`.
//!
//! Training a task (the env implements [`VecEnv`]; see its module docs for the step contract):
//! ```no_run
//! use quadwheel_rl::trainer::{Trainer, TrainerOptions};
//! use quadwheel_rl::{PolicyLayout, PpoConfig, StepResult, Term, VecEnv};
//! # struct MyEnv;
//! # impl VecEnv for MyEnv {
//! #     fn num_envs(&self) -> usize { 1 }
//! #     fn layout(&self) -> PolicyLayout {
//! #         PolicyLayout { obs_terms: vec![Term::new("x", 1)], critic_obs_terms: vec![Term::new("x", 1)],
//! #                        action_terms: vec![Term::new("u", 1)] }
//! #     }
//! #     fn observe(&mut self, _o: &mut [f32], _c: &mut [f32]) {}
//! #     fn step(&mut self, _a: &[f32], _out: &mut StepResult) {}
//! # }
//! # fn main() -> Result<(), quadwheel_rl::RlError> {
//! let cfg = PpoConfig::from_toml_file("configs/ppo.toml".as_ref())?;
//! let opts = TrainerOptions { out_dir: Some("runs/walk".into()) };
//! let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("pool");
//! let mut trainer = Trainer::new(MyEnv, cfg.clone(), opts)?;
//! // or: Trainer::resume(MyEnv, "runs/walk/model_100.safetensors".as_ref(), Some(cfg.clone()), opts)?
//! pool.install(|| trainer.run(cfg.max_iterations, |s| println!("{} {:?}", s.iteration, s.mean_reward)))?;
//! # Ok(()) }
//! ```
#![deny(unsafe_code)]
// Index loops over several parallel arrays read better in numeric code.
#![allow(clippy::needless_range_loop)]

pub mod bench;
pub mod config;
pub mod env;
mod files;
pub mod mlp;
pub mod normalizer;
pub mod onnx;
pub mod policy;
pub mod ppo;
pub mod symmetry;
pub mod trainer;

pub use config::{LrSchedule, PpoConfig};
pub use env::{EpisodeStats, PolicyLayout, StepResult, Term, VecEnv};
pub use files::write_atomic;
pub use symmetry::{SignedPermutation, Symmetry};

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
