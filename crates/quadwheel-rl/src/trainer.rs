//! Training loop: rollouts on a [`VecEnv`], PPO updates, per-iteration callback and CSV log, atomic
//! checkpoints, bit-identical resume and the final policy file.
//!
//! Threads: the trainer runs actor and critic side by side (`rayon::join`), each network's batch cut into fixed
//! chunks that run as rayon tasks ([`crate::mlp::CpuMlp`]), in whatever rayon pool it is called from
//! (`pool.install(|| trainer.run(..))`). Results do not depend on the thread count.

use crate::config::PpoConfig;
use crate::env::{EpisodeStats, PolicyLayout, StepResult, VecEnv};
use crate::files::{write_safetensors, OwnedTensor, Reader};
use crate::mlp::MlpSpec;
use crate::normalizer::EmpiricalNormalizer;
use crate::ppo::Ppo;
use crate::RlError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Checkpoint `format` metadata value.
pub const CHECKPOINT_FORMAT: &str = "quadwheel-rl-checkpoint";
/// Policy file `format` metadata value.
pub const POLICY_FORMAT: &str = "quadwheel-policy";
/// Version of both file formats.
pub const FORMAT_VERSION: &str = "1";
/// Finished episodes averaged for the logged means (rsl_rl uses 100).
pub const EPISODE_WINDOW: usize = 100;

/// Where and how often the trainer writes files.
#[derive(Debug, Clone, Default)]
pub struct TrainerOptions {
    /// Output folder: `train_log.csv`, `model_<iter>.safetensors` checkpoints, `policy.safetensors`.
    /// `None`: write nothing.
    pub out_dir: Option<PathBuf>,
}

/// Statistics of one training iteration, given to the callback and written to the CSV log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IterationStats {
    /// Iterations completed (1-based).
    pub iteration: usize,
    /// Env steps so far (all envs).
    pub total_steps: u64,
    /// Env steps per second over this iteration (collection + update).
    pub steps_per_s: f64,
    /// Rollout seconds.
    pub collection_s: f64,
    /// Update seconds.
    pub update_s: f64,
    /// Mean return of the last [`EPISODE_WINDOW`] finished episodes.
    pub mean_reward: Option<f64>,
    /// Mean length of those episodes.
    pub mean_episode_length: Option<f64>,
    /// Success rate among those that report success.
    pub success_rate: Option<f64>,
    /// Episodes finished during this iteration.
    pub episodes_finished: usize,
    /// Means of the named episode extras over the window.
    pub extras: Vec<(String, f64)>,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean surrogate loss.
    pub surrogate_loss: f64,
    /// Mean entropy.
    pub entropy: f64,
    /// Mean KL.
    pub kl: f64,
    /// Learning rate.
    pub lr: f64,
    /// Mean action std.
    pub mean_std: f64,
}

impl IterationStats {
    /// The fields that are deterministic for a seed (everything but timings), for comparisons.
    pub fn deterministic_part(&self) -> IterationStats {
        IterationStats {
            steps_per_s: 0.0,
            collection_s: 0.0,
            update_s: 0.0,
            ..self.clone()
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RngState {
    seed_hex: String,
    stream: u64,
    word_pos: String,
}

impl RngState {
    fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed_hex: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }
    fn restore(&self) -> Option<ChaCha8Rng> {
        let mut seed = [0u8; 32];
        if self.seed_hex.len() != 64 {
            return None;
        }
        for (i, s) in seed.iter_mut().enumerate() {
            *s = u8::from_str_radix(self.seed_hex.get(2 * i..2 * i + 2)?, 16).ok()?;
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos.parse().ok()?);
        Some(rng)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct CheckpointState {
    pub(crate) iteration: usize,
    total_steps: u64,
    lr_bits: u32,
    adam_t: u64,
    rng: RngState,
    num_envs: usize,
    pub(crate) layout: PolicyLayout,
    recent_episodes: Vec<EpisodeStats>,
    pub(crate) obs_norm_count: u64,
    critic_obs_norm_count: u64,
    env_state: bool,
}

/// PPO training on one [`VecEnv`].
pub struct Trainer<E: VecEnv> {
    /// The environment.
    pub env: E,
    /// The learner.
    pub ppo: Ppo,
    layout: PolicyLayout,
    extra_names: Vec<String>,
    iteration: usize,
    total_steps: u64,
    recent: VecDeque<EpisodeStats>,
    obs: Vec<f32>,
    critic_obs: Vec<f32>,
    actions: Vec<f32>,
    step: StepResult,
    opts: TrainerOptions,
    task_meta: TaskMeta,
}

/// What the task records about itself in every checkpoint and policy file (e.g. the robot a policy was
/// trained for: `robot`, `robot_hash`), stored as one JSON metadata entry, `task`. The trainer only
/// carries it; the task's loader decides what a mismatch means.
pub type TaskMeta = std::collections::BTreeMap<String, String>;

/// Metadata key of [`TaskMeta`].
pub const TASK_META_KEY: &str = "task";

/// Adds `task` to a file's metadata (nothing when empty: such files read as before it existed).
fn insert_task_meta(meta: &mut HashMap<String, String>, task: &TaskMeta) {
    if !task.is_empty() {
        meta.insert(TASK_META_KEY.to_string(), erased::Json::to_json(task));
    }
}

/// The [`TaskMeta`] of an opened file; empty when it has none (files written before it existed).
pub(crate) fn read_task_meta(r: &Reader<'_>) -> Result<TaskMeta, RlError> {
    if r.meta(TASK_META_KEY).is_err() {
        return Ok(TaskMeta::new());
    }
    r.meta_json(TASK_META_KEY)
}

impl<E: VecEnv> Trainer<E> {
    /// Fresh training run (networks from `cfg.seed`); an existing `train_log.csv` in `out_dir` is replaced.
    pub fn new(env: E, cfg: PpoConfig, opts: TrainerOptions) -> Result<Self, RlError> {
        if let Some(dir) = &opts.out_dir {
            let csv = dir.join("train_log.csv");
            if csv.exists() {
                std::fs::remove_file(&csv)
                    .map_err(|e| RlError::Io(csv.display().to_string(), e))?;
            }
        }
        Self::new_inner(env, cfg, opts)
    }

    /// The record written into checkpoints and policies: a resumed run's is its checkpoint's
    /// until [`set_task_meta`](Trainer::set_task_meta).
    pub fn task_meta(&self) -> &TaskMeta {
        &self.task_meta
    }

    /// Records `meta` in every checkpoint and policy file written from now on (see [`TaskMeta`]).
    pub fn set_task_meta(&mut self, meta: TaskMeta) {
        self.task_meta = meta;
    }

    fn new_inner(env: E, cfg: PpoConfig, opts: TrainerOptions) -> Result<Self, RlError> {
        let layout = env.layout();
        let n = env.num_envs();
        let augment = cfg.symmetry_augmentation;
        let mut ppo = Ppo::new(
            cfg,
            layout.obs_dim(),
            layout.critic_obs_dim(),
            layout.action_dim(),
            n,
        )?;
        if augment {
            let sym = env.symmetry().ok_or_else(|| {
                RlError::Config(
                    "symmetry_augmentation is on but this task gives no symmetry".into(),
                )
            })?;
            ppo.set_symmetry(sym)?;
        }
        let mut t = Self {
            extra_names: env.episode_extra_names(),
            obs: vec![0.0; n * layout.obs_dim()],
            critic_obs: vec![0.0; n * layout.critic_obs_dim()],
            actions: vec![0.0; n * layout.action_dim()],
            step: StepResult::new(n),
            layout,
            iteration: 0,
            total_steps: 0,
            recent: VecDeque::with_capacity(EPISODE_WINDOW),
            ppo,
            env,
            opts,
            task_meta: TaskMeta::new(),
        };
        t.env.observe(&mut t.obs, &mut t.critic_obs);
        Ok(t)
    }

    /// Iterations completed.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// The env's layout.
    pub fn layout(&self) -> &PolicyLayout {
        &self.layout
    }

    /// Run one iteration (rollout of `num_steps_per_env` steps, then the PPO update).
    pub fn run_iteration(&mut self) -> Result<IterationStats, RlError> {
        let t0 = Instant::now();
        let n = self.env.num_envs();
        let mut finished = 0;
        for _ in 0..self.ppo.cfg.num_steps_per_env {
            self.ppo.act(&self.obs, &self.critic_obs, &mut self.actions);
            self.step.episodes.clear();
            self.env.step(&self.actions, &mut self.step);
            if self.step.rewards.len() != n
                || self.step.dones.len() != n
                || self.step.time_outs.len() != n
            {
                return Err(RlError::Env(
                    "step() changed the StepResult buffer sizes".into(),
                ));
            }
            self.ppo
                .process_env_step(&self.step.rewards, &self.step.dones, &self.step.time_outs);
            for ep in self.step.episodes.drain(..) {
                if self.recent.len() == EPISODE_WINDOW {
                    self.recent.pop_front();
                }
                self.recent.push_back(ep);
                finished += 1;
            }
            self.env.observe(&mut self.obs, &mut self.critic_obs);
        }
        self.ppo.compute_returns(&self.critic_obs);
        let collection_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let u = self.ppo.update();
        let update_s = t1.elapsed().as_secs_f64();
        let steps = (n * self.ppo.cfg.num_steps_per_env) as u64;
        self.total_steps += steps;
        self.iteration += 1;
        let k = self.recent.len();
        let mean = |f: &dyn Fn(&EpisodeStats) -> f64| {
            (k > 0).then(|| self.recent.iter().map(f).sum::<f64>() / k as f64)
        };
        let succ: Vec<bool> = self.recent.iter().filter_map(|e| e.success).collect();
        let extras = self
            .extra_names
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let v = self
                    .recent
                    .iter()
                    .map(|e| e.extras.get(i).copied().unwrap_or(0.0) as f64)
                    .sum::<f64>()
                    / k.max(1) as f64;
                (name.clone(), v)
            })
            .collect();
        let stats = IterationStats {
            iteration: self.iteration,
            total_steps: self.total_steps,
            steps_per_s: steps as f64 / (collection_s + update_s).max(1e-9),
            collection_s,
            update_s,
            mean_reward: mean(&|e| e.ret as f64),
            mean_episode_length: mean(&|e| e.length as f64),
            success_rate: (!succ.is_empty())
                .then(|| succ.iter().filter(|&&s| s).count() as f64 / succ.len() as f64),
            episodes_finished: finished,
            extras,
            value_loss: u.value_loss,
            surrogate_loss: u.surrogate_loss,
            entropy: u.entropy,
            kl: u.kl,
            lr: u.lr,
            mean_std: u.mean_std,
        };
        if let Some(dir) = &self.opts.out_dir {
            self.append_csv(&dir.join("train_log.csv"), &stats)?;
        }
        Ok(stats)
    }

    /// Run until `self.iteration() == until` (e.g. `cfg.max_iterations`), calling `on_iter` after each
    /// iteration. With an `out_dir`: checkpoint `model_<iter>.safetensors` every `save_interval` iterations and
    /// at the end, and write `policy.safetensors` at the end.
    pub fn run(
        &mut self,
        until: usize,
        mut on_iter: impl FnMut(&IterationStats),
    ) -> Result<(), RlError> {
        while self.iteration < until {
            let s = self.run_iteration()?;
            on_iter(&s);
            let si = self.ppo.cfg.save_interval;
            if let Some(dir) = self.opts.out_dir.clone() {
                if (si > 0 && self.iteration.is_multiple_of(si)) || self.iteration == until {
                    self.save_checkpoint(
                        &dir.join(format!("model_{}.safetensors", self.iteration)),
                    )?;
                }
                if self.iteration == until {
                    self.save_policy(&dir.join("policy.safetensors"))?;
                }
            }
        }
        Ok(())
    }

    fn append_csv(&self, path: &Path, s: &IterationStats) -> Result<(), RlError> {
        let io = |e| RlError::Io(path.display().to_string(), e);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let new = std::fs::metadata(path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(io)?;
        let opt = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_default();
        let mut line = String::new();
        if new {
            line.push_str("iteration,total_steps,steps_per_s,collection_s,update_s,mean_reward,mean_episode_length,success_rate,value_loss,surrogate_loss,entropy,kl,lr,mean_std");
            for name in &self.extra_names {
                line.push(',');
                line.push_str(name);
            }
            line.push('\n');
        }
        line.push_str(&format!(
            "{},{},{:.1},{:.4},{:.4},{},{},{},{},{},{},{},{},{}",
            s.iteration,
            s.total_steps,
            s.steps_per_s,
            s.collection_s,
            s.update_s,
            opt(s.mean_reward),
            opt(s.mean_episode_length),
            opt(s.success_rate),
            s.value_loss,
            s.surrogate_loss,
            s.entropy,
            s.kl,
            s.lr,
            s.mean_std
        ));
        for (_, v) in &s.extras {
            line.push_str(&format!(",{v}"));
        }
        line.push('\n');
        f.write_all(line.as_bytes()).map_err(io)
    }

    /// Write a checkpoint atomically: weights, log-std, Adam state, normalisers, env state (when the env
    /// supports it) as tensors; iteration, RNG state, learning rate, layout, recent episodes and the config JSON
    /// in the metadata.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), RlError> {
        let p = &self.ppo;
        let mut tensors = vec![
            OwnedTensor::f32("actor", vec![p.actor.params().len()], p.actor.params()),
            OwnedTensor::f32("critic", vec![p.critic.params().len()], p.critic.params()),
            OwnedTensor::f32("log_std", vec![p.log_std.len()], &p.log_std),
            OwnedTensor::f32("adam.m", vec![p.adam.m.len()], &p.adam.m),
            OwnedTensor::f32("adam.v", vec![p.adam.v.len()], &p.adam.v),
        ];
        for (name, norm) in [
            ("obs_norm", &p.obs_norm),
            ("critic_obs_norm", &p.critic_obs_norm),
        ] {
            if let Some(nm) = norm {
                tensors.push(OwnedTensor::f64(&format!("{name}.mean"), &nm.mean));
                tensors.push(OwnedTensor::f64(&format!("{name}.var"), &nm.var));
            }
        }
        let env_state = self.env.save_state();
        if let Some(bytes) = &env_state {
            tensors.push(OwnedTensor::u8("env_state", bytes));
        }
        let state = CheckpointState {
            iteration: self.iteration,
            total_steps: self.total_steps,
            lr_bits: p.lr.to_bits(),
            adam_t: p.adam.t,
            rng: RngState::of(&p.rng),
            num_envs: self.env.num_envs(),
            layout: self.layout.clone(),
            recent_episodes: self.recent.iter().cloned().collect(),
            obs_norm_count: p.obs_norm.as_ref().map_or(0, |n| n.count),
            critic_obs_norm_count: p.critic_obs_norm.as_ref().map_or(0, |n| n.count),
            env_state: env_state.is_some(),
        };
        let json = |v: &dyn erased::Json| v.to_json();
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), CHECKPOINT_FORMAT.to_string());
        meta.insert("format_version".to_string(), FORMAT_VERSION.to_string());
        meta.insert("config".to_string(), json(&p.cfg));
        meta.insert("state".to_string(), json(&state));
        meta.insert("iteration".to_string(), self.iteration.to_string());
        insert_task_meta(&mut meta, &self.task_meta);
        write_safetensors(path, &tensors, meta)?;
        tracing::info!(path = %path.display(), iteration = self.iteration, "checkpoint written");
        Ok(())
    }

    /// Resume from a checkpoint written by [`save_checkpoint`](Trainer::save_checkpoint) (rows of later
    /// iterations in `out_dir/train_log.csv` are dropped, then new rows are appended). The config is the
    /// checkpoint's unless `cfg` is given, in which case its network shape must equal the checkpoint's (other
    /// fields, e.g. `max_iterations`, may differ). The env must have the checkpoint's layout; with the
    /// checkpoint's env count its state is restored when the checkpoint has one (bit-identical continuation),
    /// with another count the envs start afresh.
    pub fn resume(
        mut env: E,
        checkpoint: &Path,
        cfg: Option<PpoConfig>,
        opts: TrainerOptions,
    ) -> Result<Self, RlError> {
        let bytes = std::fs::read(checkpoint)
            .map_err(|e| RlError::Io(checkpoint.display().to_string(), e))?;
        let r = Reader::new(checkpoint, &bytes)?;
        check_checkpoint_header(&r)?;
        let saved_cfg: PpoConfig = r.meta_json("config")?;
        let state: CheckpointState = r.meta_json("state")?;
        let cfg = match cfg {
            None => saved_cfg,
            Some(c) => {
                if c.actor_hidden != saved_cfg.actor_hidden
                    || c.critic_hidden != saved_cfg.critic_hidden
                    || c.activation != saved_cfg.activation
                {
                    return Err(r.err(format!(
                        "network shape differs: checkpoint actor {:?} critic {:?} {:?}, config actor {:?} critic {:?} {:?}",
                        saved_cfg.actor_hidden,
                        saved_cfg.critic_hidden,
                        saved_cfg.activation,
                        c.actor_hidden,
                        c.critic_hidden,
                        c.activation
                    )));
                }
                if c.empirical_normalization != saved_cfg.empirical_normalization {
                    return Err(
                        r.err("empirical_normalization differs from the checkpoint's".into())
                    );
                }
                c
            }
        };
        let layout = env.layout();
        if let Some(d) = layout.diff(&state.layout, true) {
            return Err(r.err(format!(
                "observation/action layout differs from the task: {d}"
            )));
        }
        if state.num_envs != env.num_envs() {
            // A bigger (or smaller) batch from here on: the networks, the optimiser and the learning
            // rate carry over; the envs start afresh (their saved state is per env).
            tracing::warn!(
                "checkpoint was trained with {} envs, this run has {}: the envs start afresh, the resume is not bit-identical",
                state.num_envs,
                env.num_envs()
            );
        } else if state.env_state {
            let s = r.u8("env_state")?;
            env.load_state(&s).map_err(RlError::Env)?;
        } else {
            tracing::warn!("checkpoint has no env state: resume will not be bit-identical");
        }
        if let Some(dir) = &opts.out_dir {
            truncate_csv(&dir.join("train_log.csv"), state.iteration)?;
        }
        let mut t = Self::new_inner(env, cfg, opts)?;
        {
            let p = &mut t.ppo;
            let na = p.actor.params().len();
            let nc = p.critic.params().len();
            let a = r.f32("actor", &[na])?;
            p.actor.params_mut().copy_from_slice(&a);
            let c = r.f32("critic", &[nc])?;
            p.critic.params_mut().copy_from_slice(&c);
            p.log_std = r.f32("log_std", &[p.log_std.len()])?;
            let nadam = p.adam.m.len();
            p.adam.m = r.f32("adam.m", &[nadam])?;
            p.adam.v = r.f32("adam.v", &[nadam])?;
            p.adam.t = state.adam_t;
            p.lr = f32::from_bits(state.lr_bits);
            p.rng = state
                .rng
                .restore()
                .ok_or_else(|| r.err("metadata 'state': bad RNG state".into()))?;
            for (name, norm, count) in [
                ("obs_norm", &mut p.obs_norm, state.obs_norm_count),
                (
                    "critic_obs_norm",
                    &mut p.critic_obs_norm,
                    state.critic_obs_norm_count,
                ),
            ] {
                if let Some(nm) = norm {
                    let d = nm.mean.len();
                    *nm = EmpiricalNormalizer::from_stats(
                        r.f64(&format!("{name}.mean"), d)?,
                        r.f64(&format!("{name}.var"), d)?,
                        count,
                        nm.eps,
                    );
                }
            }
        }
        t.iteration = state.iteration;
        t.total_steps = state.total_steps;
        tracing::info!(path = %checkpoint.display(), iteration = t.iteration, "resumed");
        t.recent = state.recent_episodes.into_iter().collect();
        t.task_meta = read_task_meta(&r)?;
        Ok(t)
    }

    /// Write the deployable policy file atomically: actor weights per layer (`actor.<l>.weight` `[in, out]`,
    /// `actor.<l>.bias` `[out]`), the observation normaliser when enabled, and in the metadata the format,
    /// version, layout, network sizes, config and iteration.
    pub fn save_policy(&self, path: &Path) -> Result<(), RlError> {
        let p = &self.ppo;
        write_policy(
            path,
            &PolicyParts {
                layout: &self.layout,
                spec: p.actor.spec(),
                params: p.actor.params(),
                obs_norm: p.obs_norm.as_ref().map(|nm| nm.scale_offset()),
                cfg: &p.cfg,
                iteration: self.iteration,
                task_meta: &self.task_meta,
            },
        )
    }
}

/// What a policy file holds.
struct PolicyParts<'a> {
    layout: &'a PolicyLayout,
    spec: &'a MlpSpec,
    params: &'a [f32],
    obs_norm: Option<(Vec<f32>, Vec<f32>)>,
    cfg: &'a PpoConfig,
    iteration: usize,
    task_meta: &'a TaskMeta,
}

/// Writes a policy file atomically (see [`Trainer::save_policy`] for the format).
fn write_policy(path: &Path, parts: &PolicyParts<'_>) -> Result<(), RlError> {
    let spec = parts.spec;
    let mut tensors = Vec::new();
    for l in 0..spec.num_layers() {
        let (wo, bo) = spec.layer_offsets(l);
        let (fi, fo) = (spec.sizes[l], spec.sizes[l + 1]);
        tensors.push(OwnedTensor::f32(
            &format!("actor.{l}.weight"),
            vec![fi, fo],
            &parts.params[wo..bo],
        ));
        tensors.push(OwnedTensor::f32(
            &format!("actor.{l}.bias"),
            vec![fo],
            &parts.params[bo..bo + fo],
        ));
    }
    if let Some((mean, inv)) = &parts.obs_norm {
        tensors.push(OwnedTensor::f32("obs_norm.mean", vec![mean.len()], mean));
        tensors.push(OwnedTensor::f32("obs_norm.inv_std", vec![inv.len()], inv));
    }
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), POLICY_FORMAT.to_string());
    meta.insert("format_version".to_string(), FORMAT_VERSION.to_string());
    meta.insert("layout".to_string(), erased::Json::to_json(parts.layout));
    meta.insert(
        "actor_sizes".to_string(),
        erased::Json::to_json(&spec.sizes),
    );
    meta.insert(
        "activation".to_string(),
        erased::Json::to_json(&spec.activation),
    );
    meta.insert("config".to_string(), erased::Json::to_json(parts.cfg));
    meta.insert("iteration".to_string(), parts.iteration.to_string());
    insert_task_meta(&mut meta, parts.task_meta);
    write_safetensors(path, &tensors, meta)?;
    tracing::info!(path = %path.display(), iteration = parts.iteration, "policy written");
    Ok(())
}

/// The actor of a training checkpoint, as a policy file would hold it.
pub(crate) struct CheckpointActor {
    pub(crate) layout: PolicyLayout,
    pub(crate) spec: MlpSpec,
    pub(crate) params: Vec<f32>,
    pub(crate) obs_norm: Option<(Vec<f32>, Vec<f32>)>,
    pub(crate) cfg: PpoConfig,
    pub(crate) iteration: usize,
    pub(crate) task_meta: TaskMeta,
}

/// Refuses a file that is not a training checkpoint of this build's format version.
fn check_checkpoint_header(r: &Reader<'_>) -> Result<(), RlError> {
    let fmt = r.meta("format")?;
    if fmt != CHECKPOINT_FORMAT {
        return Err(r.err(format!("not a training checkpoint (format '{fmt}')")));
    }
    let ver = r.meta("format_version")?;
    if ver != FORMAT_VERSION {
        return Err(r.err(format!(
            "checkpoint format version {ver}, this build reads {FORMAT_VERSION}"
        )));
    }
    Ok(())
}

/// Reads the actor out of an opened checkpoint (format and version checked).
pub(crate) fn read_checkpoint_actor(r: &Reader<'_>) -> Result<CheckpointActor, RlError> {
    check_checkpoint_header(r)?;
    let cfg: PpoConfig = r.meta_json("config")?;
    let state: CheckpointState = r.meta_json("state")?;
    let layout = state.layout;
    let spec = MlpSpec::new(
        layout.obs_dim(),
        &cfg.actor_hidden,
        layout.action_dim(),
        cfg.activation,
    );
    let params = r.f32("actor", &[spec.num_params()])?;
    let obs_norm = if cfg.empirical_normalization {
        let d = layout.obs_dim();
        let nm = EmpiricalNormalizer::from_stats(
            r.f64("obs_norm.mean", d)?,
            r.f64("obs_norm.var", d)?,
            state.obs_norm_count,
            EmpiricalNormalizer::new(d).eps,
        );
        Some(nm.scale_offset())
    } else {
        None
    };
    Ok(CheckpointActor {
        layout,
        spec,
        params,
        obs_norm,
        cfg,
        iteration: state.iteration,
        task_meta: read_task_meta(r)?,
    })
}

/// Writes the policy file of a training checkpoint (its actor, as [`Trainer::save_policy`] would
/// have at that iteration) to `out`; returns the checkpoint's iteration.
pub fn export_policy(checkpoint: &Path, out: &Path) -> Result<usize, RlError> {
    export_policy_averaged(&[checkpoint.to_path_buf()], out)
}

/// Writes the policy whose actor weights are the mean of these checkpoints' actors (weight
/// averaging of nearby iterations of one run, as stochastic weight averaging does); one checkpoint is
/// [`export_policy`]. The checkpoints must share the network and observation layout and must not use
/// empirical normalisation (their normalisers would differ). Returns the latest iteration among them.
pub fn export_policy_averaged(
    checkpoints: &[std::path::PathBuf],
    out: &Path,
) -> Result<usize, RlError> {
    let Some(first) = checkpoints.first() else {
        return Err(RlError::Config("export-policy: no checkpoint given".into()));
    };
    let read = |p: &Path| -> Result<CheckpointActor, RlError> {
        let bytes = std::fs::read(p).map_err(|e| RlError::Io(p.display().to_string(), e))?;
        read_checkpoint_actor(&Reader::new(p, &bytes)?)
    };
    let mut a = read(first)?;
    if checkpoints.len() > 1 {
        if a.obs_norm.is_some() {
            return Err(RlError::BadFile {
                path: first.display().to_string(),
                msg: "uses empirical normalisation: its actor cannot be averaged with another's"
                    .into(),
            });
        }
        for p in &checkpoints[1..] {
            let b = read(p)?;
            if b.layout != a.layout
                || b.spec.sizes != a.spec.sizes
                || b.obs_norm.is_some()
                || b.task_meta != a.task_meta
            {
                return Err(RlError::BadFile {
                    path: p.display().to_string(),
                    msg: format!(
                        "another network, observation layout or task record (robot) than {} (or empirical normalisation): cannot average",
                        first.display()
                    ),
                });
            }
            for (x, y) in a.params.iter_mut().zip(&b.params) {
                *x += y;
            }
            a.iteration = a.iteration.max(b.iteration);
        }
        let n = checkpoints.len() as f32;
        for x in a.params.iter_mut() {
            *x /= n;
        }
    }
    write_policy(
        out,
        &PolicyParts {
            layout: &a.layout,
            spec: &a.spec,
            params: &a.params,
            obs_norm: a.obs_norm,
            cfg: &a.cfg,
            iteration: a.iteration,
            task_meta: &a.task_meta,
        },
    )?;
    Ok(a.iteration)
}

/// Rewrites a training checkpoint for an actor with more observation terms: `layout` must keep the
/// checkpoint's actor terms as its first terms, add terms after them, and keep its critic and action
/// terms. The new inputs' first-layer weights start at zero, so the widened actor acts exactly as the
/// checkpoint's until training moves them; their Adam first moments start at zero and their second
/// moments repeat the old inputs' in order (input `i` takes input `i mod d_old`'s), so their first
/// steps are as large as the old weights' (with zero second moments and the run's bias correction near
/// 1, Adam's first steps on them would be ~30x larger: a 8950 widened so had a KL of 0.15 against the
/// 0.01 target and lost a third of its training success in three iterations). Everything else
/// (critic, log-std, optimiser, learning rate, RNG, env state) carries over, so `--resume` from `out`
/// goes on from the same iteration. Refused with empirical normalisation (its statistics are per
/// input). Returns the old and new actor input widths.
pub fn widen_checkpoint_obs(
    checkpoint: &Path,
    layout: &PolicyLayout,
    out: &Path,
) -> Result<(usize, usize), RlError> {
    let bytes =
        std::fs::read(checkpoint).map_err(|e| RlError::Io(checkpoint.display().to_string(), e))?;
    let r = Reader::new(checkpoint, &bytes)?;
    let CheckpointActor {
        layout: old,
        spec: old_spec,
        params: old_actor,
        obs_norm,
        cfg,
        ..
    } = read_checkpoint_actor(&r)?;
    if obs_norm.is_some() {
        return Err(r.err("uses empirical normalisation: its actor input cannot be widened".into()));
    }
    let keeps_prefix = layout.obs_terms.len() > old.obs_terms.len()
        && layout.obs_terms[..old.obs_terms.len()] == old.obs_terms[..];
    if !keeps_prefix
        || layout.critic_obs_terms != old.critic_obs_terms
        || layout.action_terms != old.action_terms
    {
        let what = layout
            .diff(&old, true)
            .unwrap_or_else(|| "the same layout".into());
        return Err(r.err(format!(
            "cannot widen: the new layout must add actor observation terms after the checkpoint's and keep its critic and action terms ({what})"
        )));
    }
    let (d_old, d_new) = (old.obs_dim(), layout.obs_dim());
    let new_spec = MlpSpec::new(d_new, &cfg.actor_hidden, old.action_dim(), cfg.activation);
    let (na_old, na_new) = (old_spec.num_params(), new_spec.num_params());
    // W_0 is stored [in x out]: the new inputs are rows appended after the old ones.
    let h0 = old_spec.sizes[1];
    let widen = |v: &[f32], repeat_rows: bool| -> Vec<f32> {
        let mut w = Vec::with_capacity(na_new + v.len() - na_old);
        w.extend_from_slice(&v[..d_old * h0]);
        for i in d_old..d_new {
            if repeat_rows {
                let j = i % d_old;
                w.extend_from_slice(&v[j * h0..(j + 1) * h0]);
            } else {
                w.resize(w.len() + h0, 0.0);
            }
        }
        w.extend_from_slice(&v[d_old * h0..]);
        w
    };
    let actor = widen(&old_actor, false);
    let critic = r.f32(
        "critic",
        &[MlpSpec::new(old.critic_obs_dim(), &cfg.critic_hidden, 1, cfg.activation).num_params()],
    )?;
    let log_std = r.f32("log_std", &[old.action_dim()])?;
    let n_adam = na_old + critic.len() + log_std.len();
    let adam_m = widen(&r.f32("adam.m", &[n_adam])?, false);
    let adam_v = widen(&r.f32("adam.v", &[n_adam])?, true);
    let mut tensors = vec![
        OwnedTensor::f32("actor", vec![actor.len()], &actor),
        OwnedTensor::f32("critic", vec![critic.len()], &critic),
        OwnedTensor::f32("log_std", vec![log_std.len()], &log_std),
        OwnedTensor::f32("adam.m", vec![adam_m.len()], &adam_m),
        OwnedTensor::f32("adam.v", vec![adam_v.len()], &adam_v),
    ];
    let mut state: CheckpointState = r.meta_json("state")?;
    if state.env_state {
        tensors.push(OwnedTensor::u8("env_state", &r.u8("env_state")?));
    }
    state.layout = layout.clone();
    let mut meta = r.meta.clone();
    meta.insert("state".to_string(), erased::Json::to_json(&state));
    write_safetensors(out, &tensors, meta)?;
    tracing::info!(
        from = %checkpoint.display(),
        to = %out.display(),
        d_old,
        d_new,
        "actor input widened (new inputs start at weight 0)"
    );
    Ok((d_old, d_new))
}

/// Keep the header and the rows of iterations `<= iteration` (a resumed run re-logs the later ones).
fn truncate_csv(path: &Path, iteration: usize) -> Result<(), RlError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let it: Option<usize> = line.split(',').next().and_then(|v| v.parse().ok());
        if i == 0 || it.is_some_and(|v| v <= iteration) {
            out.push_str(line);
            out.push('\n');
        }
    }
    crate::files::write_atomic(path, out.as_bytes())
}

pub(crate) mod erased {
    /// JSON of a serialisable value (these types always serialise).
    pub trait Json {
        fn to_json(&self) -> String;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_json(&self) -> String {
            serde_json::to_string(self).unwrap_or_default()
        }
    }
}
