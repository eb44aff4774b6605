//! Wall time of one PPO update at the recovery task's size (256 envs x 24 steps, the paper's network),
//! with and without symmetry augmentation (a stand-in mirror that swaps halves). 2 threads.
use quadwheel_rl::ppo::Ppo;
use quadwheel_rl::{PpoConfig, SignedPermutation, Symmetry};
use rand::{Rng, SeedableRng};

fn swap_halves(d: usize) -> SignedPermutation {
    let h = d / 2;
    SignedPermutation {
        index: (0..d)
            .map(|i| {
                if i < h {
                    i + h
                } else if i < 2 * h {
                    i - h
                } else {
                    i
                }
            })
            .collect(),
        sign: vec![1.0; d],
    }
}

fn learner(augment: bool) -> Ppo {
    let (od, cd, ad, n) = (57, 244, 16, 256);
    let cfg = PpoConfig {
        symmetry_augmentation: augment,
        ..PpoConfig::default()
    };
    let mut ppo = Ppo::new(cfg, od, cd, ad, n).unwrap();
    if augment {
        ppo.set_symmetry(Symmetry {
            obs: swap_halves(od),
            critic_obs: swap_halves(cd),
            action: swap_halves(ad),
        })
        .unwrap();
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0f32; n * od];
    let mut cobs = vec![0.0f32; n * cd];
    let mut act = vec![0.0f32; n * ad];
    for _ in 0..ppo.cfg.num_steps_per_env {
        obs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        cobs.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        ppo.act(&obs, &cobs, &mut act);
        let rew: Vec<f32> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
        ppo.process_env_step(&rew, &vec![false; n], &vec![false; n]);
    }
    ppo.compute_returns(&cobs);
    ppo
}

fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for augment in [false, true, false, true] {
        let mut ppo = learner(augment);
        let t = pool.install(|| {
            let t0 = std::time::Instant::now();
            ppo.update();
            t0.elapsed().as_secs_f64()
        });
        println!("augment {augment}: update {t:.3} s");
    }
}
