//! PPO as rsl_rl: Gaussian actor with a learnable state-independent log-std, separate (asymmetric) critic,
//! rollout storage, GAE with time-out bootstrapping, clipped surrogate, clipped value loss, entropy bonus,
//! per-minibatch advantage normalisation, Adam with global grad-norm clipping and the adaptive-KL schedule.

use crate::config::{LrSchedule, PpoConfig};
use crate::mlp::{clip_scale, sum_sq, Adam, CpuMlp, MlpBackend, MlpSpec};
use crate::normalizer::EmpiricalNormalizer;
use crate::symmetry::{SignedPermutation, Symmetry};
use crate::RlError;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

const HALF_LN_2PI: f32 = 0.918_938_5;

/// Rollout buffers, index `t * num_envs + env`. Observations are stored already normalised.
#[derive(Debug, Clone)]
pub struct RolloutStorage {
    /// Parallel envs.
    pub num_envs: usize,
    /// Steps per env per rollout.
    pub num_steps: usize,
    /// Actor observation width.
    pub obs_dim: usize,
    /// Critic observation width.
    pub critic_obs_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// `[T*N x obs_dim]`.
    pub obs: Vec<f32>,
    /// `[T*N x critic_obs_dim]`.
    pub critic_obs: Vec<f32>,
    /// Sampled actions `[T*N x action_dim]`.
    pub actions: Vec<f32>,
    /// Action means at rollout time.
    pub mu: Vec<f32>,
    /// Log-probabilities of the sampled actions.
    pub log_prob: Vec<f32>,
    /// Critic values.
    pub values: Vec<f32>,
    /// Rewards (with time-out bootstrap added).
    pub rewards: Vec<f32>,
    /// 1.0 where the episode ended after this step.
    pub dones: Vec<f32>,
    /// GAE returns.
    pub returns: Vec<f32>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Next step to fill.
    pub step: usize,
}

impl RolloutStorage {
    /// Zeroed storage.
    pub fn new(
        num_envs: usize,
        num_steps: usize,
        obs_dim: usize,
        critic_obs_dim: usize,
        action_dim: usize,
    ) -> Self {
        let n = num_envs * num_steps;
        Self {
            num_envs,
            num_steps,
            obs_dim,
            critic_obs_dim,
            action_dim,
            obs: vec![0.0; n * obs_dim],
            critic_obs: vec![0.0; n * critic_obs_dim],
            actions: vec![0.0; n * action_dim],
            mu: vec![0.0; n * action_dim],
            log_prob: vec![0.0; n],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            dones: vec![0.0; n],
            returns: vec![0.0; n],
            advantages: vec![0.0; n],
            step: 0,
        }
    }
    /// Transitions held (`num_envs * num_steps`).
    pub fn len(&self) -> usize {
        self.num_envs * self.num_steps
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// GAE as rsl_rl's `compute_returns`: for `t` from last to first,
/// `delta = r_t + (1 - done_t) * gamma * V_{t+1} - V_t`, `A_t = delta + (1 - done_t) * gamma * lam * A_{t+1}`,
/// `R_t = A_t + V_t`, with `V_T = last_values`. Time-outs are handled before, by adding `gamma * V_t` to `r_t`.
/// Arrays are `[T * num_envs]`, index `t * num_envs + env`.
#[allow(clippy::too_many_arguments)]
pub fn compute_gae(
    rewards: &[f32],
    dones: &[f32],
    values: &[f32],
    last_values: &[f32],
    gamma: f32,
    lam: f32,
    returns: &mut [f32],
    advantages: &mut [f32],
) {
    let n = last_values.len();
    let t_len = rewards.len() / n.max(1);
    for e in 0..n {
        let mut adv = 0.0f32;
        for t in (0..t_len).rev() {
            let i = t * n + e;
            let next_v = if t + 1 == t_len {
                last_values[e]
            } else {
                values[i + n]
            };
            let not_term = 1.0 - dones[i];
            let delta = rewards[i] + not_term * gamma * next_v - values[i];
            adv = delta + not_term * gamma * lam * adv;
            returns[i] = adv + values[i];
            advantages[i] = returns[i] - values[i];
        }
    }
}

/// `x = (x - mean) / (std + 1e-8)` with the unbiased std (torch's `std()`); no-op for fewer than 2 values.
pub fn normalize(x: &mut [f32]) {
    let n = x.len();
    if n < 2 {
        return;
    }
    let mean = x.iter().map(|&a| a as f64).sum::<f64>() / n as f64;
    let var = x.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let (mean, inv) = (mean as f32, 1.0 / (var.sqrt() as f32 + 1e-8));
    x.iter_mut().for_each(|a| *a = (*a - mean) * inv);
}

/// `dst[k] = src[idx[k]]` for rows of width `w` (grows `dst` only when needed).
/// Appends the mirror image (rows of `m.dim()`) of `buf[..len]` to `buf`.
fn mirror_append(buf: &mut Vec<f32>, len: usize, m: &SignedPermutation) {
    buf.resize(2 * len, 0.0);
    let (src, dst) = buf.split_at_mut(len);
    m.apply_rows(src, dst);
}

fn gather_rows(dst: &mut Vec<f32>, src: &[f32], w: usize, idx: &[usize]) {
    dst.resize(idx.len() * w, 0.0);
    if w == 1 {
        for (d, &i) in dst.iter_mut().zip(idx) {
            *d = src[i];
        }
    } else {
        for (d, &i) in dst.chunks_exact_mut(w).zip(idx) {
            d.copy_from_slice(&src[i * w..(i + 1) * w]);
        }
    }
}

/// Losses of one minibatch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MinibatchStats {
    /// Clipped surrogate loss.
    pub surrogate_loss: f64,
    /// (Clipped) value loss, before `value_loss_coef`.
    pub value_loss: f64,
    /// Mean policy entropy.
    pub entropy: f64,
    /// Mean KL(old || new).
    pub kl: f64,
    /// Total loss `surrogate + value_coef * value - entropy_coef * entropy`.
    pub loss: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
}

/// Averages over one PPO update.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean surrogate loss.
    pub surrogate_loss: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean KL over minibatches.
    pub kl: f64,
    /// Learning rate after the update.
    pub lr: f64,
    /// Mean action std after the update.
    pub mean_std: f64,
}

#[derive(Debug, Clone, Default)]
struct MinibatchBuffers {
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    actions: Vec<f32>,
    old_mu: Vec<f32>,
    old_log_prob: Vec<f32>,
    adv: Vec<f32>,
    returns: Vec<f32>,
    old_values: Vec<f32>,
    grad_mu: Vec<f32>,
    grad_v: Vec<f32>,
}

/// Inputs of the actor loss for one minibatch.
pub struct ActorLossInputs<'a> {
    /// Sampled actions `[n x A]`.
    pub actions: &'a [f32],
    /// Rollout means `[n x A]`.
    pub old_mu: &'a [f32],
    /// Rollout log-probs `[n]`.
    pub old_log_prob: &'a [f32],
    /// Rollout log-std `[A]`.
    pub old_log_std: &'a [f32],
    /// Advantages `[n]` (already normalised if configured).
    pub adv: &'a [f32],
    /// Current log-std `[A]`.
    pub log_std: &'a [f32],
    /// Ratio clip.
    pub clip: f32,
    /// Entropy coefficient.
    pub entropy_coef: f32,
    /// KL is averaged over the first this many rows (all rows when 0): with symmetry augmentation,
    /// the sampled half, as rsl_rl.
    pub kl_rows: usize,
}

/// Surrogate + entropy part of the loss given the current means `mu` `[n x A]`; writes `dL/dmu` into `grad_mu`
/// and `dL/dlog_std` into `grad_log_std`. Returns `(surrogate_loss, entropy, kl)`.
pub fn actor_loss(
    inp: &ActorLossInputs<'_>,
    mu: &[f32],
    grad_mu: &mut [f32],
    grad_log_std: &mut [f32],
) -> (f64, f64, f64) {
    let a_dim = inp.log_std.len();
    let n = inp.adv.len();
    let inv_n = 1.0 / n as f32;
    // per-action constants on the stack for the usual sizes (no allocation per minibatch)
    let mut small = [0.0f32; 3 * 64];
    let mut heap = Vec::new();
    let scratch: &mut [f32] = if a_dim <= 64 {
        &mut small[..3 * a_dim]
    } else {
        heap.resize(3 * a_dim, 0.0);
        &mut heap
    };
    let (sigma, rest) = scratch.split_at_mut(a_dim);
    let (inv_var, old_sigma) = rest.split_at_mut(a_dim);
    for j in 0..a_dim {
        sigma[j] = inp.log_std[j].exp();
        inv_var[j] = 1.0 / (sigma[j] * sigma[j]);
        old_sigma[j] = inp.old_log_std[j].exp();
    }
    let log_std_sum: f32 = inp.log_std.iter().sum();
    let kl_const: f32 = (0..a_dim)
        .map(|j| (sigma[j] / old_sigma[j] + 1e-5).ln() - 0.5)
        .sum();
    grad_log_std.fill(0.0);
    let (mut surr, mut kl) = (0.0f64, 0.0f64);
    let kl_rows = if inp.kl_rows == 0 {
        n
    } else {
        inp.kl_rows.min(n)
    };
    let (lo, hi) = (1.0 - inp.clip, 1.0 + inp.clip);
    for i in 0..n {
        let row = i * a_dim..(i + 1) * a_dim;
        let (a, m, om) = (
            &inp.actions[row.clone()],
            &mu[row.clone()],
            &inp.old_mu[row.clone()],
        );
        let mut quad = 0.0f32;
        let mut kl_i = kl_const;
        for j in 0..a_dim {
            let d = a[j] - m[j];
            quad += d * d * inv_var[j];
            let dm = om[j] - m[j];
            kl_i += (old_sigma[j] * old_sigma[j] + dm * dm) * 0.5 * inv_var[j];
        }
        if i < kl_rows {
            kl += kl_i as f64;
        }
        let logp = -0.5 * quad - log_std_sum - a_dim as f32 * HALF_LN_2PI;
        let ratio = (logp - inp.old_log_prob[i]).exp();
        let adv = inp.adv[i];
        let u = -adv * ratio;
        let c = -adv * ratio.clamp(lo, hi);
        surr += u.max(c) as f64;
        // dL/dlogp (0 when the clipped branch is active). A sample the policy now finds
        // improbable (ratio ~ 0, common for the mirrored half of symmetry augmentation) would feed
        // subnormal floats to the gemm backward, which then runs several times slower: flushed.
        let g = if u >= c { u * inv_n } else { 0.0 };
        let g = if g.abs() < 1e-30 { 0.0 } else { g };
        let gm = &mut grad_mu[row];
        for j in 0..a_dim {
            let d = a[j] - m[j];
            gm[j] = g * d * inv_var[j];
            grad_log_std[j] += g * (d * d * inv_var[j] - 1.0);
        }
    }
    for gs in grad_log_std.iter_mut() {
        *gs -= inp.entropy_coef;
    }
    let entropy = (a_dim as f32 * (0.5 + HALF_LN_2PI) + log_std_sum) as f64;
    (surr / n as f64, entropy, kl / kl_rows.max(1) as f64)
}

/// (Clipped) value loss `mean(max((v-R)^2, (v_clipped-R)^2))` with `v_clipped = v_old + clamp(v - v_old, ±clip)`;
/// writes `coef * dL/dv` into `grad`. Returns the loss (without `coef`).
pub fn value_loss(
    v: &[f32],
    old_v: &[f32],
    returns: &[f32],
    clip: f32,
    use_clip: bool,
    coef: f32,
    grad: &mut [f32],
) -> f64 {
    let n = v.len();
    let s = 2.0 * coef / n as f32;
    let mut loss = 0.0f64;
    for i in 0..n {
        let d = v[i] - returns[i];
        let l1 = d * d;
        if use_clip {
            let vc = old_v[i] + (v[i] - old_v[i]).clamp(-clip, clip);
            let dc = vc - returns[i];
            let l2 = dc * dc;
            loss += l1.max(l2) as f64;
            grad[i] = if l1 >= l2 { s * d } else { 0.0 };
        } else {
            loss += l1 as f64;
            grad[i] = s * d;
        }
    }
    loss / n as f64
}

/// The asymmetric actor-critic PPO learner.
pub struct Ppo {
    /// Hyperparameters.
    pub cfg: PpoConfig,
    /// Actor network (observation -> action mean).
    pub actor: Box<dyn MlpBackend>,
    /// Critic network (privileged observation -> value).
    pub critic: Box<dyn MlpBackend>,
    /// Learnable log-std `[action_dim]`.
    pub log_std: Vec<f32>,
    log_std_grad: Vec<f32>,
    old_log_std: Vec<f32>,
    /// Adam state over `[actor | critic | log_std]`.
    pub adam: Adam,
    /// Current learning rate.
    pub lr: f32,
    /// RNG for action noise and minibatch shuffles.
    pub rng: ChaCha8Rng,
    /// Actor observation normaliser (when enabled).
    pub obs_norm: Option<EmpiricalNormalizer>,
    /// Critic observation normaliser (when enabled).
    pub critic_obs_norm: Option<EmpiricalNormalizer>,
    /// Rollout storage.
    pub storage: RolloutStorage,
    mb: MinibatchBuffers,
    perm: Vec<usize>,
    last_obs: Vec<f32>,
    last_values: Vec<f32>,
    /// Mirror maps for `symmetry_augmentation` ([`Ppo::set_symmetry`]).
    symmetry: Option<Symmetry>,
}

impl Ppo {
    /// New learner: networks initialised from `cfg.seed` (actor first, then critic).
    pub fn new(
        cfg: PpoConfig,
        obs_dim: usize,
        critic_obs_dim: usize,
        action_dim: usize,
        num_envs: usize,
    ) -> Result<Self, RlError> {
        cfg.validate()?;
        if obs_dim == 0 || critic_obs_dim == 0 || action_dim == 0 || num_envs == 0 {
            return Err(RlError::Config(
                "obs, critic obs and action dims and num_envs must be >= 1".into(),
            ));
        }
        if num_envs * cfg.num_steps_per_env < cfg.num_mini_batches {
            return Err(RlError::Config(
                "fewer transitions per rollout than minibatches".into(),
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let actor = CpuMlp::new(
            MlpSpec::new(obs_dim, &cfg.actor_hidden, action_dim, cfg.activation),
            &mut rng,
        );
        let critic = CpuMlp::new(
            MlpSpec::new(critic_obs_dim, &cfg.critic_hidden, 1, cfg.activation),
            &mut rng,
        );
        let n_params = actor.spec().num_params() + critic.spec().num_params() + action_dim;
        let log_std = vec![cfg.init_noise_std.ln(); action_dim];
        let storage = RolloutStorage::new(
            num_envs,
            cfg.num_steps_per_env,
            obs_dim,
            critic_obs_dim,
            action_dim,
        );
        Ok(Self {
            lr: cfg.learning_rate,
            obs_norm: cfg
                .empirical_normalization
                .then(|| EmpiricalNormalizer::new(obs_dim)),
            critic_obs_norm: cfg
                .empirical_normalization
                .then(|| EmpiricalNormalizer::new(critic_obs_dim)),
            cfg,
            actor: Box::new(actor),
            critic: Box::new(critic),
            log_std_grad: vec![0.0; action_dim],
            old_log_std: log_std.clone(),
            log_std,
            adam: Adam::new(n_params),
            rng,
            storage,
            mb: MinibatchBuffers::default(),
            perm: Vec::new(),
            last_obs: vec![0.0; num_envs * critic_obs_dim],
            last_values: vec![0.0; num_envs],
            symmetry: None,
        })
    }

    /// The task's mirror maps, used by every update when `cfg.symmetry_augmentation` is on.
    pub fn set_symmetry(&mut self, symmetry: Symmetry) -> Result<(), RlError> {
        let st = &self.storage;
        symmetry.validate(st.obs_dim, st.critic_obs_dim, st.action_dim)?;
        self.symmetry = Some(symmetry);
        Ok(())
    }

    /// Action dimension.
    pub fn action_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Rollout step: normalise and store the observations, sample actions `[num_envs x action_dim]` into
    /// `actions`, store means, log-probs and values. Actor and critic run side by side (`rayon::join`).
    pub fn act(&mut self, obs: &[f32], critic_obs: &[f32], actions: &mut [f32]) {
        let st = &mut self.storage;
        let (n, od, cd, ad) = (st.num_envs, st.obs_dim, st.critic_obs_dim, st.action_dim);
        assert!(
            st.step < st.num_steps,
            "rollout storage full: call compute_returns/update"
        );
        let t = st.step;
        let o = &mut st.obs[t * n * od..(t + 1) * n * od];
        o.copy_from_slice(&obs[..n * od]);
        let c = &mut st.critic_obs[t * n * cd..(t + 1) * n * cd];
        c.copy_from_slice(&critic_obs[..n * cd]);
        if let Some(norm) = &mut self.obs_norm {
            norm.update(o);
            norm.apply(o);
        }
        if let Some(norm) = &mut self.critic_obs_norm {
            norm.update(c);
            norm.apply(c);
        }
        let (o, c) = (
            &st.obs[t * n * od..(t + 1) * n * od],
            &st.critic_obs[t * n * cd..(t + 1) * n * cd],
        );
        let mu_s = &mut st.mu[t * n * ad..(t + 1) * n * ad];
        let act_s = &mut st.actions[t * n * ad..(t + 1) * n * ad];
        let lp_s = &mut st.log_prob[t * n..(t + 1) * n];
        let val_s = &mut st.values[t * n..(t + 1) * n];
        let (actor, critic, rng, log_std) = (
            &mut self.actor,
            &mut self.critic,
            &mut self.rng,
            &self.log_std,
        );
        rayon::join(
            || {
                let mu = actor.forward(o, n);
                mu_s.copy_from_slice(&mu[..n * ad]);
                let log_std_sum: f32 = log_std.iter().sum();
                for i in 0..n {
                    let mut quad = 0.0f32;
                    for j in 0..ad {
                        let eps: f32 = rng.sample(StandardNormal);
                        act_s[i * ad + j] = mu_s[i * ad + j] + log_std[j].exp() * eps;
                        quad += eps * eps;
                    }
                    lp_s[i] = -0.5 * quad - log_std_sum - ad as f32 * HALF_LN_2PI;
                }
            },
            || {
                let v = critic.forward(c, n);
                val_s.copy_from_slice(&v[..n]);
            },
        );
        actions[..n * ad].copy_from_slice(act_s);
    }

    /// Record the env's answer to the latest [`act`](Ppo::act): rewards, done and time-out flags per env.
    /// On time-outs the value is bootstrapped as rsl_rl: `reward += gamma * V(s_t)`.
    pub fn process_env_step(&mut self, rewards: &[f32], dones: &[bool], time_outs: &[bool]) {
        let st = &mut self.storage;
        let n = st.num_envs;
        let t = st.step;
        for e in 0..n {
            let i = t * n + e;
            let mut r = rewards[e];
            if time_outs[e] {
                r += self.cfg.gamma * st.values[i];
            }
            st.rewards[i] = r;
            st.dones[i] = if dones[e] || time_outs[e] { 1.0 } else { 0.0 };
        }
        st.step += 1;
    }

    /// After the rollout: values of the last critic observations, then GAE returns and advantages.
    pub fn compute_returns(&mut self, last_critic_obs: &[f32]) {
        let st = &mut self.storage;
        let (n, cd) = (st.num_envs, st.critic_obs_dim);
        self.last_obs.copy_from_slice(&last_critic_obs[..n * cd]);
        if let Some(norm) = &self.critic_obs_norm {
            norm.apply(&mut self.last_obs);
        }
        let v = self.critic.forward(&self.last_obs, n);
        self.last_values.copy_from_slice(&v[..n]);
        compute_gae(
            &st.rewards,
            &st.dones,
            &st.values,
            &self.last_values,
            self.cfg.gamma,
            self.cfg.lam,
            &mut st.returns,
            &mut st.advantages,
        );
        if !self.cfg.normalize_advantage_per_mini_batch {
            // rsl_rl's default: normalise over the whole rollout.
            normalize(&mut st.advantages);
        }
        self.old_log_std.copy_from_slice(&self.log_std);
    }

    /// PPO update: `num_learning_epochs x num_mini_batches` minibatch steps over the rollout (one random
    /// permutation per update, as rsl_rl), then clears the storage.
    pub fn update(&mut self) -> UpdateStats {
        let total = self.storage.len();
        let nmb = self.cfg.num_mini_batches;
        let mb_size = total / nmb;
        let mut perm = std::mem::take(&mut self.perm);
        perm.clear();
        perm.extend(0..nmb * mb_size);
        perm.shuffle(&mut self.rng);
        let mut acc = UpdateStats::default();
        let mut count = 0.0;
        for _ in 0..self.cfg.num_learning_epochs {
            for b in 0..nmb {
                let s = self.train_minibatch(&perm[b * mb_size..(b + 1) * mb_size]);
                acc.value_loss += s.value_loss;
                acc.surrogate_loss += s.surrogate_loss;
                acc.entropy += s.entropy;
                acc.kl += s.kl;
                count += 1.0;
            }
        }
        self.perm = perm;
        self.storage.step = 0;
        acc.value_loss /= count;
        acc.surrogate_loss /= count;
        acc.entropy /= count;
        acc.kl /= count;
        acc.lr = self.lr as f64;
        acc.mean_std = self.mean_std();
        acc
    }

    /// Mean of `exp(log_std)`.
    pub fn mean_std(&self) -> f64 {
        self.log_std.iter().map(|s| s.exp() as f64).sum::<f64>() / self.log_std.len() as f64
    }

    /// Forward + loss + backward for the storage rows `idx` (no optimiser step): leaves gradients in the
    /// networks and log-std gradient buffers. Public for gradient tests and benchmarks.
    pub fn loss_and_grads(&mut self, idx: &[usize]) -> MinibatchStats {
        let n = idx.len();
        let cfg = &self.cfg;
        let st = &self.storage;
        let mb = &mut self.mb;
        let (actor, critic) = (&mut self.actor, &mut self.critic);
        let (log_std, old_log_std, log_std_grad) =
            (&self.log_std, &self.old_log_std, &mut self.log_std_grad);
        // With symmetry augmentation every row is followed by its mirror image: 2n rows.
        let sym = self.symmetry.as_ref().filter(|_| cfg.symmetry_augmentation);
        let rows = if sym.is_some() { 2 * n } else { n };
        let MinibatchBuffers {
            obs,
            critic_obs,
            actions,
            old_mu,
            old_log_prob,
            adv,
            returns,
            old_values,
            grad_mu,
            grad_v,
        } = mb;
        let ((surr, ent, kl), vl) = rayon::join(
            || {
                let ad = st.action_dim;
                gather_rows(obs, &st.obs, st.obs_dim, idx);
                gather_rows(actions, &st.actions, ad, idx);
                gather_rows(old_mu, &st.mu, ad, idx);
                gather_rows(old_log_prob, &st.log_prob, 1, idx);
                gather_rows(adv, &st.advantages, 1, idx);
                grad_mu.resize(rows * ad, 0.0);
                if cfg.normalize_advantage_per_mini_batch {
                    normalize(adv);
                }
                if let Some(m) = sym {
                    mirror_append(obs, n * st.obs_dim, &m.obs);
                    mirror_append(actions, n * ad, &m.action);
                    mirror_append(old_mu, n * ad, &m.action);
                    old_log_prob.extend_from_within(..n);
                    adv.extend_from_within(..n);
                }
                let inp = ActorLossInputs {
                    actions,
                    old_mu,
                    old_log_prob,
                    old_log_std,
                    adv,
                    log_std,
                    clip: cfg.clip_param,
                    entropy_coef: cfg.entropy_coef,
                    kl_rows: n,
                };
                let mu = actor.forward(obs, rows);
                let r = actor_loss(&inp, mu, grad_mu, log_std_grad);
                actor.backward(obs, grad_mu, rows);
                r
            },
            || {
                gather_rows(critic_obs, &st.critic_obs, st.critic_obs_dim, idx);
                gather_rows(returns, &st.returns, 1, idx);
                gather_rows(old_values, &st.values, 1, idx);
                if let Some(m) = sym {
                    mirror_append(critic_obs, n * st.critic_obs_dim, &m.critic_obs);
                    returns.extend_from_within(..n);
                    old_values.extend_from_within(..n);
                }
                grad_v.resize(rows, 0.0);
                let v = critic.forward(critic_obs, rows);
                let l = value_loss(
                    v,
                    old_values,
                    returns,
                    cfg.clip_param,
                    cfg.use_clipped_value_loss,
                    cfg.value_loss_coef,
                    grad_v,
                );
                critic.backward(critic_obs, grad_v, rows);
                l
            },
        );
        let gn =
            (sum_sq(self.actor.grads()) + sum_sq(self.critic.grads()) + sum_sq(&self.log_std_grad))
                .sqrt();
        MinibatchStats {
            surrogate_loss: surr,
            value_loss: vl,
            entropy: ent,
            kl,
            loss: surr + cfg.value_loss_coef as f64 * vl - cfg.entropy_coef as f64 * ent,
            grad_norm: gn as f64,
        }
    }

    /// One minibatch step: [`loss_and_grads`](Ppo::loss_and_grads), adaptive-KL learning rate, global
    /// grad-norm clipping, Adam.
    pub fn train_minibatch(&mut self, idx: &[usize]) -> MinibatchStats {
        let s = self.loss_and_grads(idx);
        tracing::trace!(kl = s.kl, lr = self.lr, "minibatch");
        if self.cfg.schedule == LrSchedule::Adaptive {
            let kl = s.kl as f32;
            let d = self.cfg.desired_kl;
            if kl > 2.0 * d {
                self.lr = (self.lr / 1.5).max(self.cfg.min_lr);
            } else if kl < d / 2.0 && kl > 0.0 {
                self.lr = (self.lr * 1.5).min(self.cfg.max_lr);
            }
        }
        let scale = clip_scale(s.grad_norm as f32, self.cfg.max_grad_norm);
        self.adam.begin_step();
        let (na, nc) = (self.actor.params().len(), self.critic.params().len());
        let (t, b1, b2, eps, lr) = (
            self.adam.t,
            self.adam.beta1,
            self.adam.beta2,
            self.adam.eps,
            self.lr,
        );
        let (ma, rest_m) = self.adam.m.split_at_mut(na);
        let (mc, ms) = rest_m.split_at_mut(nc);
        let (va, rest_v) = self.adam.v.split_at_mut(na);
        let (vc, vs) = rest_v.split_at_mut(nc);
        let (actor, critic) = (&mut self.actor, &mut self.critic);
        rayon::join(
            || {
                let (p, g) = actor.params_and_grads();
                crate::mlp::adam_update(ma, va, t, b1, b2, eps, p, g, lr, scale);
            },
            || {
                let (p, g) = critic.params_and_grads();
                crate::mlp::adam_update(mc, vc, t, b1, b2, eps, p, g, lr, scale);
            },
        );
        crate::mlp::adam_update(
            ms,
            vs,
            t,
            b1,
            b2,
            eps,
            &mut self.log_std,
            &self.log_std_grad,
            lr,
            scale,
        );
        s
    }

    /// Gradient of the log-std from the latest [`loss_and_grads`](Ppo::loss_and_grads).
    pub fn log_std_grad(&self) -> &[f32] {
        &self.log_std_grad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_cfg() -> PpoConfig {
        PpoConfig {
            actor_hidden: vec![5, 4],
            critic_hidden: vec![6],
            num_steps_per_env: 3,
            num_mini_batches: 2,
            ..PpoConfig::default()
        }
    }

    #[test]
    fn gae_matches_hand_computation_with_terminal_and_timeout() {
        let cfg = PpoConfig {
            gamma: 0.5,
            lam: 0.5,
            ..small_cfg()
        };
        let mut ppo = Ppo::new(cfg, 1, 1, 1, 2).unwrap();
        // env 0: V = [0.5, 1.0, 1.5]; step 0 ends by time-out, step 2 by a terminal. env 1: no ends, V = 0.
        ppo.storage
            .values
            .copy_from_slice(&[0.5, 0.0, 1.0, 0.0, 1.5, 0.0]);
        ppo.process_env_step(&[1.0, 1.0], &[true, false], &[true, false]);
        ppo.process_env_step(&[2.0, 1.0], &[false, false], &[false, false]);
        ppo.process_env_step(&[3.0, 1.0], &[true, false], &[false, false]);
        // time-out bootstrap: r0 = 1 + 0.5 * 0.5
        assert_eq!(ppo.storage.rewards[0], 1.25);
        let st = &mut ppo.storage;
        compute_gae(
            &st.rewards,
            &st.dones,
            &st.values,
            &[2.0, 4.0],
            0.5,
            0.5,
            &mut st.returns,
            &mut st.advantages,
        );
        // env 0 by hand: t2 terminal: A = 3 - 1.5 = 1.5; t1: delta = 2 + 0.5*1.5 - 1 = 1.75, A = 1.75 + 0.25*1.5
        // = 2.125; t0 (time-out, done): A = 1.25 - 0.5 = 0.75.
        // env 1: t2: delta = 1 + 0.5*4 = 3; t1: A = 1 + 0.25*3 = 1.75; t0: A = 1 + 0.25*1.75 = 1.4375.
        let want_adv = [0.75, 1.4375, 2.125, 1.75, 1.5, 3.0];
        let want_ret = [1.25, 1.4375, 3.125, 1.75, 3.0, 3.0];
        for i in 0..6 {
            assert!(
                (st.advantages[i] - want_adv[i]).abs() < 1e-6,
                "adv {i}: {}",
                st.advantages[i]
            );
            assert!(
                (st.returns[i] - want_ret[i]).abs() < 1e-6,
                "ret {i}: {}",
                st.returns[i]
            );
        }
    }

    fn filled_ppo(seed: u64) -> Ppo {
        filled_ppo_with(small_cfg(), seed)
    }

    fn filled_ppo_with(cfg: PpoConfig, seed: u64) -> Ppo {
        let mut ppo = Ppo::new(cfg, 3, 4, 2, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let st = &mut ppo.storage;
        let n = st.len();
        for v in st.obs.iter_mut().chain(st.critic_obs.iter_mut()) {
            *v = rng.gen_range(-1.5..1.5);
        }
        ppo.log_std = vec![-0.3, 0.2];
        ppo.old_log_std = vec![-0.2, 0.1];
        let mu = ppo.actor.forward(&st.obs, n).to_vec();
        let v = ppo.critic.forward(&st.critic_obs, n).to_vec();
        for i in 0..n * 2 {
            st.mu[i] = mu[i] + rng.gen_range(-0.2..0.2);
            st.actions[i] = mu[i] + rng.gen_range(-1.0..1.0);
        }
        for i in 0..n {
            st.log_prob[i] = -2.0 + rng.gen_range(-0.6..0.6);
            st.values[i] = v[i] + rng.gen_range(-0.5..0.5);
            st.returns[i] = rng.gen_range(-1.0..1.0);
            st.advantages[i] = rng.gen_range(-1.0..1.0);
        }
        ppo
    }

    #[test]
    fn ppo_loss_gradients_match_finite_differences() {
        let mut ppo = filled_ppo(5);
        let idx: Vec<usize> = (0..ppo.storage.len()).collect();
        ppo.loss_and_grads(&idx);
        let ga = ppo.actor.grads().to_vec();
        let gc = ppo.critic.grads().to_vec();
        let gs = ppo.log_std_grad().to_vec();
        let h = 2e-3f32;
        let mut worst: f64 = 0.0;
        let mut check = |fd: f64, g: f32| {
            let e = (fd - g as f64).abs() / fd.abs().max(g.abs() as f64).max(1e-2);
            worst = worst.max(e);
        };
        for (i, &g) in ga.iter().enumerate() {
            let p0 = ppo.actor.params()[i];
            ppo.actor.params_mut()[i] = p0 + h;
            let lp = ppo.loss_and_grads(&idx).loss;
            ppo.actor.params_mut()[i] = p0 - h;
            let lm = ppo.loss_and_grads(&idx).loss;
            ppo.actor.params_mut()[i] = p0;
            check((lp - lm) / (2.0 * h as f64), g);
        }
        for (i, &g) in gc.iter().enumerate() {
            let p0 = ppo.critic.params()[i];
            ppo.critic.params_mut()[i] = p0 + h;
            let lp = ppo.loss_and_grads(&idx).loss;
            ppo.critic.params_mut()[i] = p0 - h;
            let lm = ppo.loss_and_grads(&idx).loss;
            ppo.critic.params_mut()[i] = p0;
            check((lp - lm) / (2.0 * h as f64), g);
        }
        for (i, &g) in gs.iter().enumerate() {
            let p0 = ppo.log_std[i];
            ppo.log_std[i] = p0 + h;
            let lp = ppo.loss_and_grads(&idx).loss;
            ppo.log_std[i] = p0 - h;
            let lm = ppo.loss_and_grads(&idx).loss;
            ppo.log_std[i] = p0;
            check((lp - lm) / (2.0 * h as f64), g);
        }
        assert!(worst < 2e-2, "PPO loss gradient rel err {worst}");
        // The example exercises both clipping branches.
        let clipped = (0..ppo.storage.len())
            .filter(|&i| ppo.mb.grad_v[i] == 0.0)
            .count();
        assert!(
            clipped > 0 && clipped < ppo.storage.len(),
            "value clip branches {clipped}"
        );
    }

    #[test]
    fn advantage_normalisation_is_torch_like() {
        let mut x = [1.0f32, 2.0, 3.0, 6.0];
        normalize(&mut x);
        let mean: f32 = x.iter().sum::<f32>() / 4.0;
        let var: f32 = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 3.0;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5,
            "mean {mean} var {var}"
        );
        // whole-rollout mode (rsl_rl default) normalises in compute_returns
        let cfg = PpoConfig {
            normalize_advantage_per_mini_batch: false,
            ..small_cfg()
        };
        let mut ppo = Ppo::new(cfg, 1, 1, 1, 4).unwrap();
        for t in 0..3 {
            ppo.process_env_step(&[t as f32, 1.0, -2.0, 0.5], &[false; 4], &[false; 4]);
        }
        ppo.compute_returns(&[0.1, 0.2, 0.3, 0.4]);
        let a = &ppo.storage.advantages;
        let m = a.iter().sum::<f32>() / a.len() as f32;
        assert!(m.abs() < 1e-5, "rollout advantages mean {m}");
    }

    fn toy_symmetry() -> Symmetry {
        Symmetry {
            obs: SignedPermutation {
                index: vec![1, 0, 2],
                sign: vec![1.0, 1.0, -1.0],
            },
            critic_obs: SignedPermutation {
                index: vec![0, 1, 3, 2],
                sign: vec![1.0, -1.0, 1.0, 1.0],
            },
            action: SignedPermutation {
                index: vec![1, 0],
                sign: vec![-1.0, -1.0],
            },
        }
    }

    #[test]
    fn symmetry_augmentation_equals_training_on_the_mirrored_rows_too() {
        let cfg = PpoConfig {
            normalize_advantage_per_mini_batch: false,
            symmetry_augmentation: true,
            ..small_cfg()
        };
        let sym = toy_symmetry();
        // Augmented: the first half of the rows, each with its mirror image.
        let mut aug = filled_ppo_with(cfg.clone(), 7);
        aug.set_symmetry(sym.clone()).unwrap();
        let half = aug.storage.len() / 2;
        let idx: Vec<usize> = (0..half).collect();
        let sa = aug.loss_and_grads(&idx);
        // Explicit: the same rows and, in the second half of the storage, their mirrors.
        let mut exp = filled_ppo_with(
            PpoConfig {
                symmetry_augmentation: false,
                ..cfg
            },
            7,
        );
        let st = &mut exp.storage;
        for (buf, w, m) in [
            (&mut st.obs, 3, Some(&sym.obs)),
            (&mut st.critic_obs, 4, Some(&sym.critic_obs)),
            (&mut st.actions, 2, Some(&sym.action)),
            (&mut st.mu, 2, Some(&sym.action)),
            (&mut st.log_prob, 1, None),
            (&mut st.values, 1, None),
            (&mut st.returns, 1, None),
            (&mut st.advantages, 1, None),
        ] {
            let (a, b) = buf.split_at_mut(half * w);
            match m {
                Some(m) => m.apply_rows(a, &mut b[..half * w]),
                None => b[..half * w].copy_from_slice(a),
            }
        }
        let all: Vec<usize> = (0..2 * half).collect();
        let se = exp.loss_and_grads(&all);
        let close = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-5 * (1.0 + x.abs().max(y.abs())))
        };
        assert!(close(aug.actor.grads(), exp.actor.grads()), "actor grads");
        assert!(
            close(aug.critic.grads(), exp.critic.grads()),
            "critic grads"
        );
        assert!(
            close(aug.log_std_grad(), exp.log_std_grad()),
            "log-std grads"
        );
        assert!((sa.surrogate_loss - se.surrogate_loss).abs() < 1e-6);
        assert!((sa.value_loss - se.value_loss).abs() < 1e-6);
        // KL is over the sampled half only: the first half's KL, not the whole batch's.
        let first = exp.loss_and_grads(&idx);
        assert!((sa.kl - first.kl).abs() < 1e-9, "{} vs {}", sa.kl, first.kl);
    }

    #[test]
    fn a_symmetry_of_the_wrong_width_is_refused() {
        let mut ppo = filled_ppo(1);
        let mut sym = toy_symmetry();
        sym.action = SignedPermutation::identity(3);
        let e = ppo.set_symmetry(sym).unwrap_err().to_string();
        assert!(e.contains("actions") && e.contains("width 3"), "{e}");
    }

    #[test]
    fn adaptive_kl_schedule_moves_lr() {
        let mut ppo = filled_ppo(6);
        let idx: Vec<usize> = (0..ppo.storage.len()).collect();
        // old policy far from the current one: KL >> 0.02, lr divided by 1.5.
        let s = ppo.train_minibatch(&idx);
        assert!(s.kl > 0.02, "kl {}", s.kl);
        assert!((ppo.lr - 1e-3 / 1.5).abs() < 1e-9, "lr {}", ppo.lr);
        // identical old policy: KL ~ 0 -> lr x 1.5.
        ppo.old_log_std.copy_from_slice(&ppo.log_std);
        let n = ppo.storage.len();
        let mu = ppo.actor.forward(&ppo.storage.obs, n).to_vec();
        ppo.storage.mu.copy_from_slice(&mu);
        ppo.train_minibatch(&idx);
        assert!((ppo.lr - 1e-3).abs() < 1e-8, "lr {}", ppo.lr);
    }
}
