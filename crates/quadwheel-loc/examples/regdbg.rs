use quadwheel_loc::{registration_bench, RegistrationConfig, RobustLoss};
fn main() {
    for (its, loss) in [(15, RobustLoss::Huber{delta:0.02}), (50, RobustLoss::Huber{delta:0.02}), (15, RobustLoss::None), (50, RobustLoss::None), (15, RobustLoss::Cauchy{c:0.05})] {
        let cfg = RegistrationConfig { max_iterations: its, loss, ..Default::default() };
        let b = registration_bench(40, 320, 240, &cfg, 3);
        println!("{its} {loss:?} {:.2}ms max {:.2} it {:.1} err {:.4} trusted {:.2}", b.mean_ms, b.max_ms, b.mean_iterations, b.mean_translation_error_m, b.trusted_ratio);
    }
}
