//! quadwheel-tasks: the paper's tasks on the MuJoCo robot. Each task is a small type with
//! observation terms, reward terms (named, weighted, each a short function), terminations and
//! resets, exposed to PPO through [`quadwheel_rl::VecEnv`].
//!
//! - [`poses`]: the fallen-pose dataset (drops from 1-2 m) that recovery episodes reset from;
//! - [`recovery`]: the fall-recovery task of the paper's Sec. II-A and Table I;
//! - [`obs`]: observation terms shared by the tasks;
//! - [`config`]: layered TOML configs (`base = "other.toml"`);
//! - [`robot_record`]: the robot a policy was trained for, in its files;
//! - [`shard`]: `--shard I/N` runs and `quadwheel merge`'s checks that shards form one run.

pub mod config;
pub mod locomotion;
pub mod obs;
pub mod poses;
pub mod recovery;
pub mod robot_record;
pub mod shard;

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
    /// Shard files that do not merge (another run's, a shard missing or given twice).
    #[error("merge: {0}")]
    Merge(String),
}

/// Writes `bytes` to `path` atomically ([`quadwheel_robot::fsutil::write_atomic`]), making its
/// folder first.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), TaskError> {
    let io = |source| TaskError::Io {
        path: path.display().to_string(),
        source,
    };
    quadwheel_robot::fsutil::create_parent_dir(path).map_err(io)?;
    quadwheel_robot::fsutil::write_atomic(path, bytes).map_err(io)
}

/// A little-endian byte writer/reader for env snapshots (bit-exact: floats are stored as bits).
#[derive(Default)]
pub struct StateBytes {
    pub bytes: Vec<u8>,
    pos: usize,
}

impl StateBytes {
    pub fn from_bytes(bytes: &[u8]) -> Self {
        StateBytes {
            bytes: bytes.to_vec(),
            pos: 0,
        }
    }
    /// True when everything written has been read back.
    pub fn at_end(&self) -> bool {
        self.pos >= self.bytes.len()
    }
    pub fn put_u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn put_f64s(&mut self, v: &[f64]) {
        self.put_u64(v.len() as u64);
        for x in v {
            self.put_u64(x.to_bits());
        }
    }
    pub fn put_f32s(&mut self, v: &[f32]) {
        self.put_f64s(&v.iter().map(|&x| x as f64).collect::<Vec<_>>());
    }
    pub fn put_rng(&mut self, r: &rand_chacha::ChaCha8Rng) {
        for c in r.get_seed().chunks(8) {
            let mut b = [0u8; 8];
            b.copy_from_slice(c);
            self.put_u64(u64::from_le_bytes(b));
        }
        self.put_u64(r.get_stream());
        let wp = r.get_word_pos();
        self.put_u64(wp as u64);
        self.put_u64((wp >> 64) as u64);
    }
    pub fn u64(&mut self) -> Result<u64, String> {
        let b = self
            .bytes
            .get(self.pos..self.pos + 8)
            .ok_or("env state truncated")?;
        self.pos += 8;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    pub fn f64s(&mut self) -> Result<Vec<f64>, String> {
        let n = self.u64()? as usize;
        if n > self.bytes.len() {
            return Err("env state corrupt".into());
        }
        (0..n).map(|_| self.u64().map(f64::from_bits)).collect()
    }
    pub fn f32s_into(&mut self, out: &mut [f32]) -> Result<(), String> {
        let v = self.f64s()?;
        if v.len() != out.len() {
            return Err(format!(
                "env state: expected {} values, found {}",
                out.len(),
                v.len()
            ));
        }
        for (o, x) in out.iter_mut().zip(v) {
            *o = x as f32;
        }
        Ok(())
    }
    pub fn rng(&mut self) -> Result<rand_chacha::ChaCha8Rng, String> {
        use rand::SeedableRng;
        let mut seed = [0u8; 32];
        for k in 0..4 {
            seed[8 * k..8 * k + 8].copy_from_slice(&self.u64()?.to_le_bytes());
        }
        let mut r = rand_chacha::ChaCha8Rng::from_seed(seed);
        r.set_stream(self.u64()?);
        let lo = self.u64()? as u128;
        let hi = self.u64()? as u128;
        r.set_word_pos(lo | (hi << 64));
        Ok(r)
    }
}
