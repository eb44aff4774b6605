//! Per-network on-CPU time of forward+backward at the PPO minibatch size (robust on a busy machine), on one
//! thread: a network's batch chunks run on the rayon pool it is called in, so the timings run in a 1-thread pool.
use quadwheel_rl::mlp::*;
use rand::SeedableRng;
fn cpu_ns() -> u64 {
    quadwheel_rl::bench::thread_cpu_ns().unwrap_or(0)
}
fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(timings);
}

fn timings() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut a = CpuMlp::new(
        MlpSpec::new(57, &[512, 256, 128], 16, Activation::Elu),
        &mut rng,
    );
    let mut c = CpuMlp::new(
        MlpSpec::new(244, &[512, 256, 128], 1, Activation::Elu),
        &mut rng,
    );
    let b = 6144;
    let xa = vec![0.3f32; b * 57];
    let xc = vec![0.2f32; b * 244];
    let ga = vec![0.01f32; b * 16];
    let gc = vec![0.01f32; b];
    let (mut best_a, mut best_c, mut best_f) = (f64::MAX, f64::MAX, f64::MAX);
    for _ in 0..8 {
        let t = cpu_ns();
        a.forward(&xa, b);
        a.backward(&xa, &ga, b);
        best_a = best_a.min((cpu_ns() - t) as f64 / 1e6);
        let t = cpu_ns();
        c.forward(&xc, b);
        c.backward(&xc, &gc, b);
        best_c = best_c.min((cpu_ns() - t) as f64 / 1e6);
        let t = std::time::Instant::now();
        a.forward(&xa[..1024 * 57], 1024);
        best_f = best_f.min(t.elapsed().as_secs_f64() * 1e3);
    }
    for rb in [128usize, 256, 512, 1024, 128, 256, 512, 1024] {
        a.set_row_block(rb);
        let mut best = f64::MAX;
        for _ in 0..50 {
            let t = std::time::Instant::now();
            a.forward(&xa[..1024 * 57], 1024);
            best = best.min(t.elapsed().as_secs_f64() * 1e3);
        }
        println!("actor fwd 1024, row block {rb}: {best:.2} ms (best wall)");
    }
    println!("cpu ms (best of 8): actor fwd+bwd {best_a:.1}, critic fwd+bwd {best_c:.1}, actor fwd 1024 {best_f:.2}");
}
