//! `cargo run -p quadwheel-nav --release --example bench_mppi [MIN_CYCLES] [MIN_MS]`: prints the
//! MPPI bench JSON (defaults: 50 cycles and 2 s per problem).

use std::time::Duration;

use quadwheel_nav::bench::{bench_mppi, BenchOptions};

fn main() {
    let mut args = std::env::args().skip(1);
    let mut opts = BenchOptions::default();
    if let Some(n) = args.next().and_then(|a| a.parse().ok()) {
        opts.min_cycles = n;
    }
    if let Some(ms) = args.next().and_then(|a| a.parse().ok()) {
        opts.min_duration = Duration::from_millis(ms);
    }
    let r = bench_mppi(&opts);
    match serde_json::to_string(&r) {
        Ok(s) => println!("{s}"),
        Err(e) => eprintln!("json: {e}"),
    }
}
