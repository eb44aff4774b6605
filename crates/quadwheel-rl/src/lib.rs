//! quadwheel-rl: robot-agnostic PPO (asymmetric actor-critic, as rsl_rl) on a hand-written CPU MLP.
#![deny(unsafe_code)]

pub mod mlp;
