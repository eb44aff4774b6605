//! `quadwheel bench ppo`: timings of the paper's network (actor 57->512->256->128->16, critic
//! 244->512->256->128->1) on this machine.

use crate::config::PpoConfig;
use crate::mlp::MlpBackend;
use crate::ppo::Ppo;
use crate::RlError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// Paper's actor observation width.
pub const BENCH_OBS: usize = 57;
/// Paper's critic observation width.
pub const BENCH_CRITIC_OBS: usize = 244;
/// Paper's action width.
pub const BENCH_ACTIONS: usize = 16;
/// Envs of the benchmark rollout: 1,024 x 24 steps = 24,576 samples = 4 minibatches of 6,144.
pub const BENCH_ENVS: usize = 1024;

/// Result (step and forward times are the best of the repetitions, robust on a shared machine), serialised as
/// `{"step_ms":{"1":x,"2":x},"actor_fwd_ms":{"1":x,"2":x},"update_s":x,"chunking":[..],"step_gflops":{..},
/// "gemm_gflops":{..},"step_share_of_gemm":{..}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PpoBench {
    /// Milliseconds per 6,144-sample minibatch training step (gather, actor+critic forward, losses, backward,
    /// grad-norm clipping, Adam), by thread count.
    pub step_ms: BTreeMap<String, f64>,
    /// Milliseconds per 1,024-row actor forward (deterministic inference), by thread count (2 threads: two
    /// halves of the batch on two network copies).
    pub actor_fwd_ms: BTreeMap<String, f64>,
    /// Seconds of a full PPO update (5 epochs x 4 minibatches over 24,576 samples) on the largest thread count.
    pub update_s: f64,
    /// On the largest thread count, the minibatch step with each network's batch cut into parallel chunks
    /// (the default) against one chunk per network (actor and critic each on one thread),
    /// interleaved in the same run; by minibatch rows (12,288 is a 6,144-sample minibatch
    /// with symmetry augmentation).
    pub chunking: Vec<ChunkingBench>,
    /// The minibatch step's arithmetic rate, by thread count: GFLOP/s counted from the layer sizes
    /// (per row and weight: 2 FLOP forward, 2 for the weight gradient, 2 for the input gradient of
    /// every layer but the first), over `step_ms`. Losses, activations and Adam are not counted.
    pub step_gflops: BTreeMap<String, f64>,
    /// The reference, in the same run: the GFLOP/s of `matmul`s of one row block through the
    /// 512 -> 256 layer (256 x 512 times 512 x 256), one stream per thread at once: the GEMM kernel
    /// the networks run on, on their own shape, by thread count. (Square 512 or 1,024 matrices ran
    /// slower than this on an AVX2 machine here.) Its rounds alternate with the step's repetitions.
    pub gemm_gflops: BTreeMap<String, f64>,
    /// `step_gflops / gemm_gflops`, by thread count: the share of the GEMM kernel's rate the whole
    /// step reaches (1 would leave nothing for a faster network code to win without fewer FLOPs).
    pub step_share_of_gemm: BTreeMap<String, f64>,
}

/// FLOPs of one row through `net` in a training step, forward and backward (see
/// [`PpoBench::step_gflops`]).
pub fn train_flops_per_row(net: &dyn MlpBackend) -> f64 {
    let sizes = &net.spec().sizes;
    sizes
        .windows(2)
        .enumerate()
        .map(|(l, w)| {
            let per_weight = if l == 0 { 4.0 } else { 6.0 };
            per_weight * (w[0] * w[1]) as f64
        })
        .sum()
}

/// The GEMM reference of [`PpoBench::gemm_gflops`]: simultaneous streams of `matmul`s of the
/// network's own shape, one per thread of the pool it runs on, timed a round (8 products a stream)
/// at a time so that its rounds can be interleaved with what it is the reference for.
pub struct GemmReference {
    a: Vec<f32>,
    b: Vec<f32>,
    outs: Vec<Vec<f32>>,
    best_s: f64,
}

impl GemmReference {
    const M: usize = crate::mlp::DEFAULT_ROW_BLOCK;
    const K: usize = 512;
    const N: usize = 256;
    const PER_ROUND: usize = 8;
    /// A shared machine steals whole rounds now and then: the best of at least this many.
    pub const MIN_ROUNDS: usize = 30;

    /// One stream per thread of `pool`.
    pub fn new(pool: &rayon::ThreadPool) -> Self {
        GemmReference {
            a: vec![0.5f32; Self::M * Self::K],
            b: vec![0.25f32; Self::K * Self::N],
            outs: vec![vec![0.0f32; Self::M * Self::N]; pool.current_num_threads().max(1)],
            best_s: f64::INFINITY,
        }
    }

    /// Runs one round on `pool` untimed (the first touches the buffers and wakes the threads).
    pub fn warm_up(&mut self, pool: &rayon::ThreadPool) {
        self.round(pool);
        self.best_s = f64::INFINITY;
    }

    /// Times one round on `pool` and keeps the best.
    pub fn round(&mut self, pool: &rayon::ThreadPool) {
        use rayon::prelude::*;
        let (a, b) = (&self.a, &self.b);
        let t0 = Instant::now();
        pool.install(|| {
            self.outs.par_iter_mut().for_each(|c| {
                for _ in 0..Self::PER_ROUND {
                    crate::mlp::matmul(c, a, b, Self::M, Self::N, Self::K, false, false);
                }
            })
        });
        self.best_s = self.best_s.min(t0.elapsed().as_secs_f64());
    }

    /// GFLOP/s of the best round so far (0 before any).
    pub fn gflops(&self) -> f64 {
        let flops =
            2.0 * (Self::M * Self::N * Self::K * Self::PER_ROUND) as f64 * self.outs.len() as f64;
        if self.best_s.is_finite() {
            flops / self.best_s / 1e9
        } else {
            0.0
        }
    }
}

/// One row of [`PpoBench::chunking`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkingBench {
    /// Minibatch rows.
    pub rows: usize,
    /// Best step time with the default chunks (ms).
    pub chunked_ms: f64,
    /// Best step time with one chunk per network (ms).
    pub one_chunk_ms: f64,
    /// `one_chunk_ms / chunked_ms` (above 1: chunking is faster).
    pub speedup: f64,
}

/// Benchmark knobs.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Thread counts to time (each in its own rayon pool).
    pub threads: Vec<usize>,
    /// Timed minibatch steps per thread count (after one warm-up); the best is reported.
    pub step_reps: usize,
    /// Timed actor forwards per thread count (after warm-up); the best is reported.
    pub fwd_reps: usize,
    /// Time a full update.
    pub full_update: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            threads: vec![1, 2],
            step_reps: 8,
            fwd_reps: 50,
            full_update: true,
        }
    }
}

/// This thread's on-CPU time in ns (Linux `/proc/thread-self/schedstat`), `None` elsewhere: timings that a busy
/// machine does not inflate (the examples use it).
pub fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn pool(threads: usize) -> Result<rayon::ThreadPool, RlError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RlError::Config(format!("thread pool: {e}")))
}

/// A PPO learner with the paper's network and a filled rollout (24 steps of 1,024 envs, random data).
pub fn bench_learner() -> Result<Ppo, RlError> {
    let mut ppo = Ppo::new(
        PpoConfig::default(),
        BENCH_OBS,
        BENCH_CRITIC_OBS,
        BENCH_ACTIONS,
        BENCH_ENVS,
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let n = BENCH_ENVS;
    let mut obs = vec![0.0f32; n * BENCH_OBS];
    let mut cobs = vec![0.0f32; n * BENCH_CRITIC_OBS];
    let mut act = vec![0.0f32; n * BENCH_ACTIONS];
    let mut rew = vec![0.0f32; n];
    let mut dones = vec![false; n];
    let timeouts = vec![false; n];
    for _ in 0..ppo.cfg.num_steps_per_env {
        obs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        cobs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        ppo.act(&obs, &cobs, &mut act);
        rew.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        dones.iter_mut().for_each(|d| *d = rng.gen_bool(0.02));
        ppo.process_env_step(&rew, &dones, &timeouts);
    }
    ppo.compute_returns(&cobs);
    Ok(ppo)
}

/// Run the benchmark (about 5-10 s with the defaults).
pub fn bench_ppo(opts: &BenchOptions) -> Result<PpoBench, RlError> {
    let mut ppo = bench_learner()?;
    let total = ppo.storage.len();
    let mb = total / ppo.cfg.num_mini_batches;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut idx: Vec<usize> = (0..total).collect();
    rand::seq::SliceRandom::shuffle(idx.as_mut_slice(), &mut rng);
    let idx = &idx[..mb];
    let mut obs = vec![0.0f32; BENCH_ENVS * BENCH_OBS];
    obs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
    let mut out = vec![0.0f32; BENCH_ENVS * BENCH_ACTIONS];
    let mut res = PpoBench {
        step_ms: BTreeMap::new(),
        actor_fwd_ms: BTreeMap::new(),
        update_s: 0.0,
        chunking: Vec::new(),
        step_gflops: BTreeMap::new(),
        gemm_gflops: BTreeMap::new(),
        step_share_of_gemm: BTreeMap::new(),
    };
    let step_flops =
        mb as f64 * (train_flops_per_row(&*ppo.actor) + train_flops_per_row(&*ppo.critic));
    for &t in &opts.threads {
        let p = pool(t)?;
        // The step's repetitions and the GEMM reference's rounds alternate, so that both are
        // timed over the same stretch of a shared machine's weather.
        let mut gemm_ref = GemmReference::new(&p);
        gemm_ref.warm_up(&p);
        p.install(|| ppo.train_minibatch(idx));
        let mut step_ms = f64::INFINITY;
        for r in 0..opts.step_reps.max(1).max(GemmReference::MIN_ROUNDS) {
            if r < opts.step_reps.max(1) {
                let t0 = Instant::now();
                p.install(|| ppo.train_minibatch(idx));
                step_ms = step_ms.min(t0.elapsed().as_secs_f64() * 1e3);
            }
            gemm_ref.round(&p);
        }
        res.step_ms.insert(t.to_string(), step_ms);
        let step_gflops = step_flops / (step_ms * 1e-3) / 1e9;
        let gemm = gemm_ref.gflops();
        res.step_gflops.insert(t.to_string(), step_gflops);
        res.gemm_gflops.insert(t.to_string(), gemm);
        res.step_share_of_gemm
            .insert(t.to_string(), step_gflops / gemm);
        // Actor forward: `t` network copies, each on its share of the rows.
        let mut nets: Vec<Box<dyn MlpBackend>> =
            (0..t.max(1)).map(|_| ppo.actor.clone_box()).collect();
        let fwd_ms = p.install(|| {
            let once = |nets: &mut [Box<dyn MlpBackend>], out: &mut [f32]| {
                let parts = nets.len();
                let rows = BENCH_ENVS.div_ceil(parts);
                rayon::scope(|s| {
                    for ((net, o), x) in nets
                        .iter_mut()
                        .zip(out.chunks_mut(rows * BENCH_ACTIONS))
                        .zip(obs.chunks(rows * BENCH_OBS))
                    {
                        s.spawn(move |_| {
                            let r = x.len() / BENCH_OBS;
                            o.copy_from_slice(&net.forward(x, r)[..r * BENCH_ACTIONS]);
                        });
                    }
                });
            };
            for _ in 0..3 {
                once(&mut nets, &mut out);
            }
            let mut best = f64::INFINITY;
            for _ in 0..opts.fwd_reps.max(1) {
                let t0 = Instant::now();
                once(&mut nets, &mut out);
                best = best.min(t0.elapsed().as_secs_f64() * 1e3);
            }
            best
        });
        res.actor_fwd_ms.insert(t.to_string(), fwd_ms);
    }
    let t = opts.threads.iter().copied().max().unwrap_or(1);
    let p = pool(t)?;
    let mut all: Vec<usize> = (0..total).collect();
    rand::seq::SliceRandom::shuffle(all.as_mut_slice(), &mut rng);
    for rows in [mb, 2 * mb] {
        let idx = &all[..rows.min(total)];
        let set = |ppo: &mut Ppo, chunk: usize| {
            ppo.actor.set_chunk_rows(chunk);
            ppo.critic.set_chunk_rows(chunk);
            ppo.train_minibatch(idx); // warm-up: buffers sized
        };
        let (mut chunked, mut one) = (f64::INFINITY, f64::INFINITY);
        p.install(|| {
            for _ in 0..opts.step_reps.max(1) {
                for (chunk, best) in [
                    (crate::mlp::DEFAULT_CHUNK_ROWS, &mut chunked),
                    (usize::MAX, &mut one),
                ] {
                    set(&mut ppo, chunk);
                    let t0 = Instant::now();
                    ppo.train_minibatch(idx);
                    *best = best.min(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
        });
        res.chunking.push(ChunkingBench {
            rows: idx.len(),
            chunked_ms: chunked,
            one_chunk_ms: one,
            speedup: one / chunked,
        });
    }
    for net in [&mut ppo.actor, &mut ppo.critic] {
        net.set_chunk_rows(crate::mlp::DEFAULT_CHUNK_ROWS);
    }
    if opts.full_update {
        res.update_s = p.install(|| {
            let t0 = Instant::now();
            ppo.update();
            t0.elapsed().as_secs_f64()
        });
    }
    Ok(res)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_json_shape() {
        let opts = BenchOptions {
            threads: vec![1, 2],
            step_reps: 1,
            fwd_reps: 1,
            full_update: false,
        };
        let r = bench_ppo(&opts).unwrap();
        let j = serde_json::to_value(&r).unwrap();
        for k in ["step_ms", "actor_fwd_ms", "step_gflops", "gemm_gflops"] {
            for t in ["1", "2"] {
                let v = j[k][t].as_f64().unwrap();
                assert!(v > 0.0 && v < 10_000.0, "{k}.{t} = {v}");
            }
        }
        assert!(j["update_s"].is_number());
        for t in ["1", "2"] {
            let share = r.step_share_of_gemm[t];
            assert!(
                (share - r.step_gflops[t] / r.gemm_gflops[t]).abs() < 1e-12 && share > 0.0,
                "{share}"
            );
        }
        assert_eq!(r.chunking.len(), 2);
        for c in &r.chunking {
            assert!(c.chunked_ms > 0.0 && c.one_chunk_ms > 0.0, "{c:?}");
        }
    }
}
