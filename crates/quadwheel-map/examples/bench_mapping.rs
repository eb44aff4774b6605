//! Print the mapping benchmark as JSON:
//! `cargo run -p quadwheel-map --release --example bench_mapping [frames] [repeats]`.
fn main() {
    let frames = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let repeats = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let r = quadwheel_map::bench::run_mapping_bench(frames, repeats);
    match serde_json::to_string(&r) {
        Ok(s) => println!("{s}"),
        Err(e) => eprintln!("serialise: {e}"),
    }
}
