//! A small pure-Rust control task for the tests: 2-D point mass pushed to a goal, with a per-episode damping
//! that only the critic sees (asymmetric observations), time limits and out-of-bounds terminals.
#![allow(dead_code, clippy::needless_range_loop)]

use quadwheel_rl::{EpisodeStats, PolicyLayout, StepResult, Term, VecEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const EPISODE_STEPS: u32 = 50;
const DT: f32 = 0.1;

#[derive(Clone)]
pub struct PointMass {
    n: usize,
    p: Vec<[f32; 2]>,
    v: Vec<[f32; 2]>,
    g: Vec<[f32; 2]>,
    damping: Vec<f32>,
    t: Vec<u32>,
    ret: Vec<f32>,
    dist_sum: Vec<f32>,
    act_sum: Vec<f32>,
    rng: ChaCha8Rng,
}

impl PointMass {
    pub fn new(n: usize, seed: u64) -> Self {
        let mut s = Self {
            n,
            p: vec![[0.0; 2]; n],
            v: vec![[0.0; 2]; n],
            g: vec![[0.0; 2]; n],
            damping: vec![1.0; n],
            t: vec![0; n],
            ret: vec![0.0; n],
            dist_sum: vec![0.0; n],
            act_sum: vec![0.0; n],
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        for e in 0..n {
            s.reset(e);
            // stagger episode phases
            s.t[e] = s.rng.gen_range(0..EPISODE_STEPS);
        }
        s
    }

    fn reset(&mut self, e: usize) {
        self.p[e] = [self.rng.gen_range(-2.0..2.0), self.rng.gen_range(-2.0..2.0)];
        self.g[e] = [self.rng.gen_range(-1.0..1.0), self.rng.gen_range(-1.0..1.0)];
        self.v[e] = [0.0; 2];
        self.damping[e] = self.rng.gen_range(0.5..2.0);
        self.t[e] = 0;
        self.ret[e] = 0.0;
        self.dist_sum[e] = 0.0;
        self.act_sum[e] = 0.0;
    }

    fn dist(&self, e: usize) -> f32 {
        let d = [self.p[e][0] - self.g[e][0], self.p[e][1] - self.g[e][1]];
        (d[0] * d[0] + d[1] * d[1]).sqrt()
    }
}

fn put_f32s(out: &mut Vec<u8>, v: impl IntoIterator<Item = f32>) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

impl VecEnv for PointMass {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn layout(&self) -> PolicyLayout {
        PolicyLayout {
            obs_terms: vec![Term::new("goal_offset", 2), Term::new("velocity", 2)],
            critic_obs_terms: vec![
                Term::new("goal_offset", 2),
                Term::new("velocity", 2),
                Term::new("damping", 1),
            ],
            action_terms: vec![Term::new("force", 2)],
        }
    }
    fn episode_extra_names(&self) -> Vec<String> {
        vec!["distance_penalty".into(), "action_penalty".into()]
    }
    fn observe(&mut self, obs: &mut [f32], critic_obs: &mut [f32]) {
        for e in 0..self.n {
            let o = [
                self.p[e][0] - self.g[e][0],
                self.p[e][1] - self.g[e][1],
                self.v[e][0],
                self.v[e][1],
            ];
            obs[e * 4..e * 4 + 4].copy_from_slice(&o);
            critic_obs[e * 5..e * 5 + 4].copy_from_slice(&o);
            critic_obs[e * 5 + 4] = self.damping[e];
        }
    }
    fn step(&mut self, actions: &[f32], out: &mut StepResult) {
        for e in 0..self.n {
            let f = [
                actions[2 * e].clamp(-1.0, 1.0),
                actions[2 * e + 1].clamp(-1.0, 1.0),
            ];
            for k in 0..2 {
                self.v[e][k] += (2.0 * f[k] - self.damping[e] * self.v[e][k]) * DT;
                self.p[e][k] += self.v[e][k] * DT;
            }
            self.t[e] += 1;
            let dist = self.dist(e);
            let act = 0.05 * (f[0] * f[0] + f[1] * f[1]);
            let out_of_bounds = self.p[e][0].abs() > 4.0 || self.p[e][1].abs() > 4.0;
            let mut r = -dist - act;
            if out_of_bounds {
                r -= 10.0;
            }
            self.ret[e] += r;
            self.dist_sum[e] -= dist;
            self.act_sum[e] -= act;
            let time_out = !out_of_bounds && self.t[e] >= EPISODE_STEPS;
            out.rewards[e] = r;
            out.dones[e] = out_of_bounds || time_out;
            out.time_outs[e] = time_out;
            if out.dones[e] {
                out.episodes.push(EpisodeStats {
                    ret: self.ret[e],
                    length: self.t[e],
                    success: Some(time_out && dist < 0.2),
                    extras: vec![self.dist_sum[e], self.act_sum[e]],
                });
                self.reset(e);
            }
        }
    }
    fn save_state(&self) -> Option<Vec<u8>> {
        let mut b = Vec::new();
        put_f32s(
            &mut b,
            self.p
                .iter()
                .chain(&self.v)
                .chain(&self.g)
                .flatten()
                .copied(),
        );
        put_f32s(
            &mut b,
            self.damping
                .iter()
                .chain(&self.ret)
                .chain(&self.dist_sum)
                .chain(&self.act_sum)
                .copied(),
        );
        for t in &self.t {
            b.extend_from_slice(&t.to_le_bytes());
        }
        b.extend_from_slice(&self.rng.get_seed());
        b.extend_from_slice(&self.rng.get_stream().to_le_bytes());
        b.extend_from_slice(&self.rng.get_word_pos().to_le_bytes());
        Some(b)
    }
    fn load_state(&mut self, s: &[u8]) -> Result<(), String> {
        let n = self.n;
        let want = n * 6 * 4 + n * 4 * 4 + n * 4 + 32 + 8 + 16;
        if s.len() != want {
            return Err(format!("env state has {} bytes, expected {want}", s.len()));
        }
        let mut off = 0;
        let mut f = || {
            let v = f32::from_le_bytes([s[off], s[off + 1], s[off + 2], s[off + 3]]);
            off += 4;
            v
        };
        for arr in [&mut self.p, &mut self.v, &mut self.g] {
            for x in arr.iter_mut() {
                *x = [f(), f()];
            }
        }
        for arr in [
            &mut self.damping,
            &mut self.ret,
            &mut self.dist_sum,
            &mut self.act_sum,
        ] {
            for x in arr.iter_mut() {
                *x = f();
            }
        }
        let mut off = n * 10 * 4;
        for t in self.t.iter_mut() {
            *t = u32::from_le_bytes([s[off], s[off + 1], s[off + 2], s[off + 3]]);
            off += 4;
        }
        let mut seed = [0u8; 32];
        seed.copy_from_slice(&s[off..off + 32]);
        let mut st = [0u8; 8];
        st.copy_from_slice(&s[off + 32..off + 40]);
        let mut wp = [0u8; 16];
        wp.copy_from_slice(&s[off + 40..off + 56]);
        self.rng = ChaCha8Rng::from_seed(seed);
        self.rng.set_stream(u64::from_le_bytes(st));
        self.rng.set_word_pos(u128::from_le_bytes(wp));
        Ok(())
    }
}

pub fn small_config(seed: u64) -> quadwheel_rl::PpoConfig {
    quadwheel_rl::PpoConfig {
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        seed,
        save_interval: 0,
        ..Default::default()
    }
}

pub fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("quadwheel-rl-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A trainer of [`PointMass`] (8 envs) run for 2 iterations, writing into `dir`; actor and critic
/// both `hidden`.
pub fn trained_point_mass(
    dir: &std::path::Path,
    hidden: Vec<usize>,
    empirical_normalization: bool,
    seed: u64,
) -> quadwheel_rl::trainer::Trainer<PointMass> {
    let cfg = quadwheel_rl::PpoConfig {
        actor_hidden: hidden.clone(),
        critic_hidden: hidden,
        empirical_normalization,
        ..small_config(seed)
    };
    let mut t = quadwheel_rl::trainer::Trainer::new(
        PointMass::new(8, 2),
        cfg,
        quadwheel_rl::trainer::TrainerOptions {
            out_dir: Some(dir.to_path_buf()),
        },
    )
    .unwrap();
    t.run(2, |_| {}).unwrap();
    t
}
