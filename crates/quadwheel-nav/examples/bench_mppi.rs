//! `cargo run -p quadwheel-nav --release --example bench_mppi`: prints the MPPI bench JSON.

use quadwheel_nav::bench::{bench_mppi, BenchOptions};

fn main() {
    let r = bench_mppi(&BenchOptions::default());
    match serde_json::to_string(&r) {
        Ok(s) => println!("{s}"),
        Err(e) => eprintln!("json: {e}"),
    }
}
