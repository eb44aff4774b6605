//! `cargo run -p quadwheel-rl --release --example bench_ppo`: prints the `quadwheel bench ppo --json` result.
fn main() {
    match quadwheel_rl::bench::bench_ppo(&quadwheel_rl::bench::BenchOptions::default()) {
        Ok(r) => println!("{}", serde_json::to_string(&r).unwrap_or_default()),
        Err(e) => eprintln!("bench failed: {e}"),
    }
}
