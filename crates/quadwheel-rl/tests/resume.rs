mod common;
use common::*;
use quadwheel_rl::trainer::{IterationStats, Trainer, TrainerOptions};

fn params(t: &Trainer<PointMass>) -> Vec<u32> {
    let p = &t.ppo;
    p.actor
        .params()
        .iter()
        .chain(p.critic.params())
        .chain(&p.log_std)
        .chain(&p.adam.m)
        .chain(&p.adam.v)
        .map(|x| x.to_bits())
        .collect()
}

fn run_resume(empirical_normalization: bool, name: &str) {
    let dir = tmp_dir(name);
    let cfg = quadwheel_rl::PpoConfig {
        save_interval: 10,
        empirical_normalization,
        ..small_config(11)
    };
    // Uninterrupted 20 iterations.
    let mut full = Trainer::new(
        PointMass::new(16, 5),
        cfg.clone(),
        TrainerOptions::default(),
    )
    .unwrap();
    let mut full_stats: Vec<IterationStats> = Vec::new();
    full.run(20, |s| full_stats.push(s.deterministic_part()))
        .unwrap();

    // 10 iterations with checkpoints, "killed", then resumed to 20 from a fresh env object.
    let opts = TrainerOptions {
        out_dir: Some(dir.clone()),
    };
    let mut a = Trainer::new(PointMass::new(16, 5), cfg.clone(), opts.clone()).unwrap();
    a.run(13, |_| {}).unwrap(); // "killed" after iteration 13, last checkpoint at 10
    drop(a);
    let ckpt = dir.join("model_10.safetensors");
    assert!(ckpt.exists());
    let mut b = Trainer::resume(PointMass::new(16, 999), &ckpt, None, opts).unwrap();
    assert_eq!(b.iteration(), 10);
    let mut resumed_stats = Vec::new();
    b.run(20, |s| resumed_stats.push(s.deterministic_part()))
        .unwrap();
    assert_eq!(resumed_stats, full_stats[10..].to_vec());
    assert_eq!(
        params(&b),
        params(&full),
        "weights / Adam state differ after resume"
    );
    assert_eq!(b.ppo.lr.to_bits(), full.ppo.lr.to_bits());
    // CSV has 20 rows + header; the final policy file exists.
    let csv = std::fs::read_to_string(dir.join("train_log.csv")).unwrap();
    assert_eq!(csv.lines().count(), 21);
    assert!(csv
        .lines()
        .next()
        .unwrap()
        .ends_with("distance_penalty,action_penalty"));
    assert!(dir.join("policy.safetensors").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_is_bit_identical() {
    run_resume(false, "resume");
}

#[test]
fn resume_is_bit_identical_with_empirical_normalization() {
    run_resume(true, "resume-norm");
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let cfg = small_config(2);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut t = Trainer::new(
                PointMass::new(16, 1),
                cfg.clone(),
                TrainerOptions::default(),
            )
            .unwrap();
            t.run(3, |_| {}).unwrap();
            params(&t)
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn resume_with_another_env_count_keeps_the_networks_and_trains_on() {
    // A bigger batch from a checkpoint: networks, optimiser and learning rate carry over, the envs
    // start afresh.
    let dir = tmp_dir("resume-envs");
    let cfg = quadwheel_rl::PpoConfig {
        save_interval: 5,
        ..small_config(3)
    };
    let opts = TrainerOptions {
        out_dir: Some(dir.clone()),
    };
    let mut a = Trainer::new(PointMass::new(16, 5), cfg.clone(), opts.clone()).unwrap();
    a.run(5, |_| {}).unwrap();
    let before = params(&a);
    let ckpt = dir.join("model_5.safetensors");
    let mut b = Trainer::resume(PointMass::new(64, 5), &ckpt, None, opts).unwrap();
    assert_eq!(b.iteration(), 5);
    assert_eq!(params(&b), before);
    let mut steps = Vec::new();
    b.run(7, |s| steps.push(s.iteration)).unwrap();
    assert_eq!(steps, [6, 7]);
    assert_ne!(params(&b), before, "no update after the resume");
    let _ = std::fs::remove_dir_all(&dir);
}
