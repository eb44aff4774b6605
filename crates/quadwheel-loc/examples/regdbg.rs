use quadwheel_loc::{registration_bench, RegistrationConfig};
fn main() {
    for (mr, k, acc) in [
        (3.5, 0.0, true),
        (5.0, 0.001, true),
        (5.0, 0.003, true),
        (5.0, 0.003, false),
        (3.5, 0.003, true),
        (5.0, 0.01, true),
    ] {
        let cfg = RegistrationConfig {
            max_range: mr,
            depth_sigma_at_1m: k,
            lm_accept_test: acc,
            ..Default::default()
        };
        let b = registration_bench(60, 320, 240, &cfg, 5);
        println!(
            "{mr} {k} {acc} {:.2}ms max {:.2} it {:.1} err {:.4} trusted {:.2} false {}",
            b.mean_ms,
            b.max_ms,
            b.mean_iterations,
            b.mean_translation_error_m,
            b.trusted_ratio,
            b.false_trusts
        );
    }
}
