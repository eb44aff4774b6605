//! PPO learns a standard control task simulated in MuJoCo: cart-pole balancing from an MJCF in the
//! repo (`configs/cartpole.xml`), on a fixed seed, in well under two minutes.
#![allow(clippy::field_reassign_with_default, clippy::needless_range_loop)]

use mujoco_rs::prelude::MjModel;
use quadwheel_rl::trainer::{Trainer, TrainerOptions};
use quadwheel_rl::{EpisodeStats, PolicyLayout, PpoConfig, StepResult, Term, VecEnv};
use quadwheel_sim::mj::Physics;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

const MAX_STEPS: u32 = 200;

struct CartPole {
    envs: Vec<(Physics, u32, f32)>,
    rng: ChaCha8Rng,
}

impl CartPole {
    fn new(n: usize, seed: u64) -> Self {
        let xml = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../configs/cartpole.xml"
        ))
        .unwrap();
        let model = Arc::new(MjModel::from_xml_string(&xml).unwrap());
        let mut s = CartPole {
            envs: (0..n)
                .map(|_| (Physics::new(model.clone()).unwrap(), 0, 0.0))
                .collect(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        for i in 0..n {
            s.reset(i);
        }
        s
    }
    fn reset(&mut self, i: usize) {
        let (p, t, r) = &mut self.envs[i];
        p.reset();
        p.qpos_mut()[0] = self.rng.gen_range(-0.1..0.1);
        p.qpos_mut()[1] = self.rng.gen_range(-0.1..0.1);
        p.forward();
        *t = 0;
        *r = 0.0;
    }
}

impl VecEnv for CartPole {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }
    fn layout(&self) -> PolicyLayout {
        let obs = vec![Term::new("cart_pole_state", 4)];
        PolicyLayout {
            obs_terms: obs.clone(),
            critic_obs_terms: obs,
            action_terms: vec![Term::new("force", 1)],
        }
    }
    fn observe(&mut self, obs: &mut [f32], critic: &mut [f32]) {
        for (i, (p, _, _)) in self.envs.iter().enumerate() {
            let (q, v) = (p.qpos(), p.qvel());
            let o = [q[0] as f32, q[1] as f32, v[0] as f32, v[1] as f32];
            obs[4 * i..4 * i + 4].copy_from_slice(&o);
            critic[4 * i..4 * i + 4].copy_from_slice(&o);
        }
    }
    fn step(&mut self, actions: &[f32], out: &mut StepResult) {
        out.episodes.clear();
        for i in 0..self.envs.len() {
            let (p, t, r) = &mut self.envs[i];
            p.ctrl_mut()[0] = actions[i].clamp(-1.0, 1.0) as f64;
            for _ in 0..2 {
                p.step();
            }
            *t += 1;
            let (x, th) = (p.qpos()[0], p.qpos()[1]);
            let fell = x.abs() > 2.0 || th.abs() > 0.4;
            let rew = if fell { 0.0 } else { 1.0 };
            *r += rew;
            let time_out = *t >= MAX_STEPS;
            out.rewards[i] = rew;
            out.dones[i] = fell || time_out;
            out.time_outs[i] = time_out && !fell;
            if fell || time_out {
                out.episodes.push(EpisodeStats {
                    ret: *r,
                    length: *t,
                    success: Some(!fell),
                    extras: vec![],
                });
                self.reset(i);
            }
        }
    }
}

#[test]
fn ppo_balances_a_mujoco_cartpole() {
    let mut cfg = PpoConfig::default();
    cfg.actor_hidden = vec![64, 64];
    cfg.critic_hidden = vec![64, 64];
    cfg.num_steps_per_env = 32;
    cfg.seed = 3;
    let t0 = std::time::Instant::now();
    let mut trainer =
        Trainer::new(CartPole::new(64, 3), cfg, TrainerOptions { out_dir: None }).unwrap();
    let mut best = 0.0f64;
    let mut first = None;
    trainer
        .run(60, |s| {
            if let Some(l) = s.mean_episode_length {
                first.get_or_insert(l);
                best = best.max(l);
            }
        })
        .unwrap();
    let first = first.unwrap_or(0.0);
    eprintln!(
        "cart-pole: mean episode length {first:.1} -> best {best:.1} in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        first < 60.0,
        "the untrained policy should drop the pole quickly ({first})"
    );
    assert!(
        best >= 150.0,
        "PPO should balance the pole for most of the 200-step episode (best {best})"
    );
}
