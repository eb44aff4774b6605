//! The robot-agnostic vectorised-environment interface PPO trains on.
//!
//! Contract, per control step:
//! 1. the trainer calls [`VecEnv::observe`] once at the start (and after a resume),
//! 2. then repeatedly [`VecEnv::step`] with actions `[num_envs x action_dim]`; the env applies them, advances one
//!    control step, fills [`StepResult`] (reward, `done`, `time_out` per env and the episodes that just ended),
//!    and **resets finished envs itself**;
//! 3. then [`VecEnv::observe`] again, which must describe the post-reset state of the envs that finished.
//!
//! `done` is true for every episode end (terminal or time limit); `time_out` is additionally true when the end is
//! a time limit (truncation): PPO then bootstraps the value as rsl_rl does (`reward += gamma * V(s_t)`).
//!
//! For bit-identical `--resume`, implement [`VecEnv::save_state`] / [`VecEnv::load_state`] to serialise the whole
//! env state (sim state, episode counters and sums, the env's own RNGs). Without them a resume still works but
//! continues from a fresh env (the trainer logs a warning).

use serde::{Deserialize, Serialize};

/// One named block of an observation or action vector.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Term {
    /// Name, e.g. `"base_ang_vel"`.
    pub name: String,
    /// Number of floats.
    pub size: usize,
}

impl Term {
    /// Convenience constructor.
    pub fn new(name: &str, size: usize) -> Self {
        Self {
            name: name.to_string(),
            size,
        }
    }
}

/// Observation / action layout of a task, written into policy files and checked when loading them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyLayout {
    /// Actor observation terms, in order.
    pub obs_terms: Vec<Term>,
    /// Critic (privileged) observation terms, in order.
    pub critic_obs_terms: Vec<Term>,
    /// Action terms, in order (e.g. `leg_pos` 12, `wheel_vel` 4).
    pub action_terms: Vec<Term>,
}

impl PolicyLayout {
    /// Actor observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_terms.iter().map(|t| t.size).sum()
    }
    /// Critic observation width.
    pub fn critic_obs_dim(&self) -> usize {
        self.critic_obs_terms.iter().map(|t| t.size).sum()
    }
    /// Action width.
    pub fn action_dim(&self) -> usize {
        self.action_terms.iter().map(|t| t.size).sum()
    }

    /// `None` when the actor-side layout (observation and action terms) equals `other`'s; otherwise a message
    /// naming the first difference. Critic terms are not compared (`include_critic = false`) for inference.
    pub fn diff(&self, other: &PolicyLayout, include_critic: bool) -> Option<String> {
        let mut groups = vec![
            ("observation", &self.obs_terms, &other.obs_terms),
            ("action", &self.action_terms, &other.action_terms),
        ];
        if include_critic {
            groups.push((
                "critic observation",
                &self.critic_obs_terms,
                &other.critic_obs_terms,
            ));
        }
        for (what, a, b) in groups {
            for i in 0..a.len().max(b.len()) {
                match (a.get(i), b.get(i)) {
                    (Some(x), Some(y)) if x == y => {}
                    (Some(x), Some(y)) => {
                        return Some(format!(
                            "{what} term {i}: expected '{}' ({}), file has '{}' ({})",
                            x.name, x.size, y.name, y.size
                        ))
                    }
                    (Some(x), None) => {
                        return Some(format!(
                            "{what} term {i}: expected '{}' ({}), file has no such term",
                            x.name, x.size
                        ))
                    }
                    (None, Some(y)) => {
                        return Some(format!(
                            "{what} term {i}: file has extra term '{}' ({})",
                            y.name, y.size
                        ))
                    }
                    (None, None) => {}
                }
            }
        }
        None
    }
}

/// Statistics of one finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EpisodeStats {
    /// Undiscounted sum of rewards.
    pub ret: f32,
    /// Length in control steps.
    pub length: u32,
    /// Task success, where the task defines one.
    pub success: Option<bool>,
    /// Named extra scalars (e.g. per-reward-term sums), aligned with [`VecEnv::episode_extra_names`].
    #[serde(deserialize_with = "nan_tolerant")]
    pub extras: Vec<f32>,
}

/// JSON has no NaN: serde_json writes a NaN extra as `null`; read it back as NaN so a checkpoint
/// that holds one still resumes.
fn nan_tolerant<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
    let v: Vec<Option<f32>> = Deserialize::deserialize(d)?;
    Ok(v.into_iter().map(|x| x.unwrap_or(f32::NAN)).collect())
}

/// What one [`VecEnv::step`] reports. Buffers are sized by the trainer (`StepResult::new`) and reused.
#[derive(Debug, Clone, Default)]
pub struct StepResult {
    /// Reward per env `[num_envs]`.
    pub rewards: Vec<f32>,
    /// Episode ended (terminal or time limit) per env.
    pub dones: Vec<bool>,
    /// Episode ended by the time limit per env (implies `dones`).
    pub time_outs: Vec<bool>,
    /// Episodes that ended during this step (the env `push`es; the trainer clears it before each step).
    pub episodes: Vec<EpisodeStats>,
}

impl StepResult {
    /// Buffers for `num_envs` envs.
    pub fn new(num_envs: usize) -> Self {
        Self {
            rewards: vec![0.0; num_envs],
            dones: vec![false; num_envs],
            time_outs: vec![false; num_envs],
            episodes: Vec::new(),
        }
    }
}

/// A batch of `num_envs` environments stepped together. See the module docs for the call contract.
pub trait VecEnv {
    /// Number of parallel environments.
    fn num_envs(&self) -> usize;
    /// Observation / action layout (the dims derive from it).
    fn layout(&self) -> PolicyLayout;
    /// Names of [`EpisodeStats::extras`] (default none).
    fn episode_extra_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// Fill `obs` `[num_envs x obs_dim]` and `critic_obs` `[num_envs x critic_obs_dim]` for the current state.
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]);
    /// Apply `actions` `[num_envs x action_dim]`, advance one control step, auto-reset finished envs, fill `out`.
    fn step(&mut self, actions: &[f32], out: &mut StepResult);
    /// Serialise the full env state for checkpoints (default: not supported).
    fn save_state(&self) -> Option<Vec<u8>> {
        None
    }
    /// Restore a state from [`save_state`](VecEnv::save_state).
    fn load_state(&mut self, _state: &[u8]) -> Result<(), String> {
        Err("this environment does not support load_state".to_string())
    }
    /// The left-right mirror of observations and actions, for `symmetry_augmentation` (default:
    /// none: the task is not symmetric or does not say how).
    fn symmetry(&self) -> Option<crate::symmetry::Symmetry> {
        None
    }
}
