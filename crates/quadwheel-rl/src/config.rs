//! All PPO / training hyperparameters in one TOML-loadable struct.

use crate::mlp::Activation;
use crate::RlError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Learning-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// rsl_rl's adaptive-KL schedule: `lr / 1.5` if KL > 2 desired, `lr * 1.5` if 0 < KL < desired / 2,
    /// clamped to `[min_lr, max_lr]`, applied every minibatch before the optimiser step.
    Adaptive,
    /// Constant learning rate.
    Fixed,
}

/// PPO hyperparameters (rsl_rl names). Defaults are the paper's (see `shared/design.md`).
/// Unknown TOML keys are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Actor hidden layer widths.
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layer widths.
    pub critic_hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Initial action standard deviation (the learnable parameter is log-std, state independent).
    pub init_noise_std: f32,
    /// Initial learning rate (Adam).
    pub learning_rate: f32,
    /// Learning-rate schedule.
    pub schedule: LrSchedule,
    /// Target KL for the adaptive schedule.
    pub desired_kl: f32,
    /// Lower bound of the adaptive learning rate.
    pub min_lr: f32,
    /// Upper bound of the adaptive learning rate.
    pub max_lr: f32,
    /// Discount factor.
    pub gamma: f32,
    /// GAE lambda.
    pub lam: f32,
    /// PPO ratio clip (also the value clip).
    pub clip_param: f32,
    /// Entropy bonus coefficient.
    pub entropy_coef: f32,
    /// Value loss coefficient.
    pub value_loss_coef: f32,
    /// Clip the value loss as rsl_rl.
    pub use_clipped_value_loss: bool,
    /// Epochs per update.
    pub num_learning_epochs: usize,
    /// Minibatches per epoch.
    pub num_mini_batches: usize,
    /// Global gradient-norm clip (torch `clip_grad_norm_`).
    pub max_grad_norm: f32,
    /// Rollout length per env per iteration.
    pub num_steps_per_env: usize,
    /// Normalise advantages per minibatch (mean 0, unbiased std 1); `false`: over the whole rollout once
    /// (rsl_rl's default).
    pub normalize_advantage_per_mini_batch: bool,
    /// Empirical (running mean/std) observation normalisation for actor and critic inputs.
    pub empirical_normalization: bool,
    /// Train every minibatch also on its left-right mirror image ([`crate::symmetry`]; the task must
    /// provide [`crate::VecEnv::symmetry`]). Not with `empirical_normalization` (the stored
    /// observations are normalised, and a mirrored normalised row is not the normalised mirror).
    pub symmetry_augmentation: bool,
    /// Random seed (network init, action noise, minibatch shuffles).
    pub seed: u64,
    /// Iterations to train.
    pub max_iterations: usize,
    /// Checkpoint every this many iterations (0: only at the end).
    pub save_interval: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![512, 256, 128],
            critic_hidden: vec![512, 256, 128],
            activation: Activation::Elu,
            init_noise_std: 1.0,
            learning_rate: 1e-3,
            schedule: LrSchedule::Adaptive,
            desired_kl: 0.01,
            min_lr: 1e-5,
            max_lr: 1e-2,
            gamma: 0.99,
            lam: 0.95,
            clip_param: 0.2,
            entropy_coef: 0.005,
            value_loss_coef: 1.0,
            use_clipped_value_loss: true,
            num_learning_epochs: 5,
            num_mini_batches: 4,
            max_grad_norm: 1.0,
            num_steps_per_env: 24,
            normalize_advantage_per_mini_batch: true,
            empirical_normalization: false,
            symmetry_augmentation: false,
            seed: 1,
            max_iterations: 1500,
            save_interval: 50,
        }
    }
}

impl PpoConfig {
    /// Parse from TOML text (missing keys take defaults; unknown keys are an error naming the key).
    pub fn from_toml_str(text: &str) -> Result<Self, RlError> {
        let cfg: Self = toml::from_str(text).map_err(|e| RlError::Config(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Load from a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self, RlError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| RlError::Io(path.display().to_string(), e))?;
        Self::from_toml_str(&text).map_err(|e| match e {
            RlError::Config(m) => RlError::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Check value ranges.
    pub fn validate(&self) -> Result<(), RlError> {
        let bad = |m: &str| Err(RlError::Config(m.to_string()));
        if self.num_mini_batches == 0
            || self.num_learning_epochs == 0
            || self.num_steps_per_env == 0
        {
            return bad("num_mini_batches, num_learning_epochs and num_steps_per_env must be >= 1");
        }
        if self.init_noise_std.is_nan() || self.init_noise_std <= 0.0 {
            return bad("init_noise_std must be > 0");
        }
        let pos = |x: f32| x > 0.0 && x.is_finite();
        if !pos(self.learning_rate) || !pos(self.min_lr) || self.min_lr > self.max_lr {
            return bad("learning rates must be > 0 and min_lr <= max_lr");
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.lam) {
            return bad("gamma and lam must be in [0, 1]");
        }
        if !pos(self.clip_param) || !pos(self.max_grad_norm) {
            return bad("clip_param and max_grad_norm must be > 0");
        }
        if self.actor_hidden.contains(&0) || self.critic_hidden.contains(&0) {
            return bad("hidden sizes must be >= 1");
        }
        if self.symmetry_augmentation && self.empirical_normalization {
            return bad("symmetry_augmentation needs empirical_normalization = false");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_defaults_and_unknown_keys() {
        let c = PpoConfig::from_toml_str("gamma = 0.98\nactor_hidden = [64, 64]\n").unwrap();
        assert_eq!(c.gamma, 0.98);
        assert_eq!(c.actor_hidden, vec![64, 64]);
        assert_eq!(c.critic_hidden, vec![512, 256, 128]);
        assert_eq!(c.entropy_coef, 0.005);
        let e = PpoConfig::from_toml_str("gama = 0.98\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gama"), "{e}");
        let e = PpoConfig::from_toml_str("gamma = 2.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gamma"), "{e}");
        let back: PpoConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }
}
