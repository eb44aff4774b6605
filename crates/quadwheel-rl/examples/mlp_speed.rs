use quadwheel_rl::mlp::*;
use rand::SeedableRng;
use std::time::Instant;
fn main() {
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
    for rb in [8192usize, 8192] {
        a.set_row_block(rb);
        c.set_row_block(rb);
        for _ in 0..2 {
            a.forward(&xa, b);
            a.backward(&xa, &ga, b);
            c.forward(&xc, b);
            c.backward(&xc, &gc, b);
        }
        let n = 6;
        let t = Instant::now();
        for _ in 0..n {
            a.forward(&xa, b);
        }
        let fa = t.elapsed().as_secs_f64() / n as f64 * 1e3;
        let t = Instant::now();
        for _ in 0..n {
            a.forward(&xa, b);
            a.backward(&xa, &ga, b);
        }
        let ab = t.elapsed().as_secs_f64() / n as f64 * 1e3;
        let t = Instant::now();
        for _ in 0..n {
            c.forward(&xc, b);
            c.backward(&xc, &gc, b);
        }
        let cb = t.elapsed().as_secs_f64() / n as f64 * 1e3;
        let t = Instant::now();
        for _ in 0..30 {
            a.forward(&xa[..1024 * 57], 1024);
        }
        let f1 = t.elapsed().as_secs_f64() / 30.0 * 1e3;
        println!("rb {rb}: actor fwd {fa:.1} fwd+bwd {ab:.1}; critic fwd+bwd {cb:.1}; total {:.1} ms; actor fwd 1024 {f1:.2} ms", ab + cb);
    }
}
