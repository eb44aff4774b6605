//! Loading a trained policy file and deterministic (mean-action) inference.

use crate::env::PolicyLayout;
use crate::files::Reader;
use crate::mlp::{Activation, CpuMlp, MlpBackend, MlpSpec};
use crate::trainer::{
    read_checkpoint_actor, read_task_meta, TaskMeta, CHECKPOINT_FORMAT, FORMAT_VERSION,
    POLICY_FORMAT,
};
use crate::RlError;
use std::path::Path;

/// A loaded actor network with its layout; `act` is allocation-free once sized for a batch.
#[derive(Debug, Clone)]
pub struct Policy {
    layout: PolicyLayout,
    net: CpuMlp,
    norm: Option<(Vec<f32>, Vec<f32>)>,
    norm_buf: Vec<f32>,
    iteration: usize,
    task_meta: TaskMeta,
}

impl Policy {
    /// Load `path` (a policy file or a training checkpoint), refusing a truncated file, a file that is not a policy, another format version, or an
    /// observation/action layout different from `expected` (critic terms are not compared); the error names
    /// the first difference.
    pub fn load(path: &Path, expected: &PolicyLayout) -> Result<Self, RlError> {
        Self::load_inner(path, expected, None)
    }

    /// As [`load`](Policy::load), also refusing an actor whose hidden sizes differ from `hidden`.
    pub fn load_expecting(
        path: &Path,
        expected: &PolicyLayout,
        hidden: &[usize],
    ) -> Result<Self, RlError> {
        Self::load_inner(path, expected, Some(hidden))
    }

    fn load_inner(
        path: &Path,
        expected: &PolicyLayout,
        hidden: Option<&[usize]>,
    ) -> Result<Self, RlError> {
        let bytes = std::fs::read(path).map_err(|e| RlError::Io(path.display().to_string(), e))?;
        let r = Reader::new(path, &bytes)?;
        let fmt = r.meta("format")?;
        if fmt == CHECKPOINT_FORMAT {
            return Self::from_checkpoint(&r, expected, hidden);
        }
        if fmt != POLICY_FORMAT {
            return Err(r.err(format!(
                "not a policy file (format '{fmt}', expected '{POLICY_FORMAT}')"
            )));
        }
        let ver = r.meta("format_version")?;
        if ver != FORMAT_VERSION {
            return Err(r.err(format!(
                "policy format version {ver}, this build reads {FORMAT_VERSION}"
            )));
        }
        let layout: PolicyLayout = r.meta_json("layout")?;
        if let Some(d) = expected.diff(&layout, false) {
            return Err(r.err(format!(
                "observation/action layout differs from the task: {d}"
            )));
        }
        let sizes: Vec<usize> = r.meta_json("actor_sizes")?;
        let activation: Activation = r.meta_json("activation")?;
        if sizes.len() < 2
            || sizes[0] != layout.obs_dim()
            || sizes[sizes.len() - 1] != layout.action_dim()
        {
            return Err(r.err(format!(
                "network shape {sizes:?} does not fit the layout (obs {}, action {})",
                layout.obs_dim(),
                layout.action_dim()
            )));
        }
        if let Some(h) = hidden {
            if &sizes[1..sizes.len() - 1] != h {
                return Err(r.err(format!(
                    "network shape differs: file has hidden {:?}, expected {h:?}",
                    &sizes[1..sizes.len() - 1]
                )));
            }
        }
        let spec = MlpSpec {
            sizes: sizes.clone(),
            activation,
        };
        let mut params = vec![0.0f32; spec.num_params()];
        for l in 0..spec.num_layers() {
            let (wo, bo) = spec.layer_offsets(l);
            let (fi, fo) = (sizes[l], sizes[l + 1]);
            params[wo..bo].copy_from_slice(&r.f32(&format!("actor.{l}.weight"), &[fi, fo])?);
            params[bo..bo + fo].copy_from_slice(&r.f32(&format!("actor.{l}.bias"), &[fo])?);
        }
        let extra = format!("actor.{}.weight", spec.num_layers());
        if r.has(&extra) {
            return Err(r.err(format!(
                "network shape differs: file has tensor '{extra}' beyond actor_sizes {sizes:?}"
            )));
        }
        let norm = if r.has("obs_norm.mean") {
            let d = layout.obs_dim();
            Some((
                r.f32("obs_norm.mean", &[d])?,
                r.f32("obs_norm.inv_std", &[d])?,
            ))
        } else {
            None
        };
        let iteration = r
            .meta("iteration")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        Ok(Self {
            layout,
            net: CpuMlp::from_params(spec, params),
            norm,
            norm_buf: Vec::new(),
            iteration,
            task_meta: read_task_meta(&r)?,
        })
    }

    /// The actor of a training checkpoint (`model_<iter>.safetensors`), with the same checks as a
    /// policy file: evaluate a run's checkpoints without exporting them first.
    fn from_checkpoint(
        r: &Reader<'_>,
        expected: &PolicyLayout,
        hidden: Option<&[usize]>,
    ) -> Result<Self, RlError> {
        let a = read_checkpoint_actor(r)?;
        if let Some(d) = expected.diff(&a.layout, false) {
            return Err(r.err(format!(
                "observation/action layout differs from the task: {d}"
            )));
        }
        if let Some(h) = hidden {
            if a.cfg.actor_hidden != h {
                return Err(r.err(format!(
                    "network shape differs: file has hidden {:?}, expected {h:?}",
                    a.cfg.actor_hidden
                )));
            }
        }
        Ok(Self {
            layout: a.layout,
            net: CpuMlp::from_params(a.spec, a.params),
            norm: a.obs_norm,
            norm_buf: Vec::new(),
            iteration: a.iteration,
            task_meta: a.task_meta,
        })
    }

    /// What the task recorded in the file (e.g. `robot`, `robot_hash`); empty for files written
    /// before the record existed.
    pub fn task_meta(&self) -> &TaskMeta {
        &self.task_meta
    }

    /// The ONNX model of this policy's actor ([`crate::onnx`]): input `obs`, output `actions` (the
    /// mean action, normaliser folded in), with metadata `layout` (JSON), `iteration`, `task` (JSON,
    /// when recorded) and then `extra`.
    pub fn onnx_model(
        &self,
        extra: &[(String, String)],
    ) -> Result<crate::onnx::ModelProto, RlError> {
        let json = |v: &dyn crate::trainer::erased::Json| v.to_json();
        let mut meta = vec![
            ("layout".to_string(), json(&self.layout)),
            ("iteration".to_string(), self.iteration.to_string()),
        ];
        if !self.task_meta.is_empty() {
            meta.push((
                crate::trainer::TASK_META_KEY.to_string(),
                json(&self.task_meta),
            ));
        }
        meta.extend(extra.iter().cloned());
        crate::onnx::actor_model(
            self.net.spec(),
            self.net.params(),
            self.norm
                .as_ref()
                .map(|(m, i)| (m.as_slice(), i.as_slice())),
            &meta,
        )
    }

    /// The file's layout.
    pub fn layout(&self) -> &PolicyLayout {
        &self.layout
    }
    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.layout.obs_dim()
    }
    /// Action width.
    pub fn action_dim(&self) -> usize {
        self.layout.action_dim()
    }
    /// Actor layer sizes `[in, hidden..., out]`.
    pub fn sizes(&self) -> &[usize] {
        &self.net.spec().sizes
    }
    /// Training iteration the file was written at.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// Pre-size the buffers for `batch` rows (then `act` never allocates for batches up to it).
    pub fn reserve(&mut self, batch: usize) {
        self.net.reserve(batch);
        if self.norm.is_some() && self.norm_buf.len() < batch * self.obs_dim() {
            self.norm_buf.resize(batch * self.obs_dim(), 0.0);
        }
    }

    /// Deterministic mean action(s): `obs` `[batch x obs_dim]` -> `action` `[batch x action_dim]`.
    ///
    /// # Panics
    /// If `obs.len()` is not a multiple of `obs_dim` or `action` has the wrong length.
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let od = self.obs_dim();
        assert!(
            od > 0 && obs.len().is_multiple_of(od),
            "obs length {} is not a multiple of {od}",
            obs.len()
        );
        let batch = obs.len() / od;
        assert_eq!(
            action.len(),
            batch * self.action_dim(),
            "action buffer length"
        );
        self.reserve(batch);
        let out = match &self.norm {
            Some((mean, inv)) => {
                let buf = &mut self.norm_buf[..batch * od];
                for (row_o, row_b) in obs.chunks_exact(od).zip(buf.chunks_exact_mut(od)) {
                    for j in 0..od {
                        row_b[j] = (row_o[j] - mean[j]) * inv[j];
                    }
                }
                self.net.forward(&self.norm_buf[..batch * od], batch)
            }
            None => self.net.forward(obs, batch),
        };
        action.copy_from_slice(&out[..action.len()]);
    }
}
