//! Single-thread timing of one minibatch step in wall and on-CPU time (robust to a busy machine).
use std::time::Instant;
fn cpu_ns() -> u64 {
    quadwheel_rl::bench::thread_cpu_ns().unwrap_or(0)
}
fn main() {
    let mut ppo = quadwheel_rl::bench::bench_learner().unwrap();
    let idx: Vec<usize> = (0..6144).map(|i| (i * 7919) % 24576).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| {
        let rbs: Vec<usize> = std::env::var("RB")
            .ok()
            .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
            .unwrap_or_else(|| vec![8192]);
        for rb in rbs {
            ppo.actor.set_row_block(rb);
            ppo.critic.set_row_block(rb);
            ppo.train_minibatch(&idx);
            let (c0, t0) = (cpu_ns(), Instant::now());
            let n = 5;
            for _ in 0..n {
                ppo.train_minibatch(&idx);
            }
            println!(
                "rb {rb}: step: wall {:.1} ms, cpu {:.1} ms",
                t0.elapsed().as_secs_f64() * 1e3 / n as f64,
                (cpu_ns() - c0) as f64 / 1e6 / n as f64
            );
        }
    });
}
