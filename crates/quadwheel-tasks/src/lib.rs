//! quadwheel-tasks: the paper's tasks on the MuJoCo robot. Each task is a small type with
//! observation terms, reward terms (named, weighted, each a short function), terminations and
//! resets, exposed to PPO through [`quadwheel_rl::VecEnv`].
//!
//! - [`poses`]: the fallen-pose dataset (drops from 1-2 m) that recovery episodes reset from;
//! - [`recovery`]: the fall-recovery task of the paper's Sec. II-A and Table I;
//! - [`obs`]: observation terms shared by the tasks.

pub mod locomotion;
pub mod obs;
pub mod poses;
pub mod recovery;

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(transparent)]
    Sim(#[from] quadwheel_sim::SimError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {msg}")]
    BadFile { path: String, msg: String },
    #[error("config {origin}: {msg}")]
    Config { origin: String, msg: String },
}

/// Writes `bytes` to `path` atomically (temp file in the same folder, then rename).
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), TaskError> {
    let io = |source| TaskError::Io {
        path: path.display().to_string(),
        source,
    };
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
    }
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}
