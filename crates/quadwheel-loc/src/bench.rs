//! Registration timing against the analytic box world (what `quadwheel bench` can print).

use crate::registration::{register, RegistrationConfig};
use crate::se3::se3_exp;
use crate::synthetic::{render_depth, BoxWorld, DepthNoise};
use crate::CameraMount;
use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use quadwheel_map::CameraIntrinsics;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// Timings of [`registration_bench`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationBench {
    /// Frames registered.
    pub frames: usize,
    /// Frame size.
    pub width: usize,
    /// Frame size.
    pub height: usize,
    /// Mean wall time per registration, point extraction included (ms, one thread).
    pub mean_ms: f64,
    /// Slowest registration (ms).
    pub max_ms: f64,
    /// Mean points used per frame.
    pub mean_points: f64,
    /// Mean LM iterations.
    pub mean_iterations: f64,
    /// Fraction of frames trusted.
    pub trusted_ratio: f64,
    /// Mean translation error of the trusted registrations (m).
    pub mean_translation_error_m: f64,
    /// Trusted registrations more than 5 cm / 2 deg off the truth (should be 0).
    pub false_trusts: usize,
}

/// Register `frames` noisy `width x height` frames of the [`BoxWorld::test_room`] from random poses
/// in the room (depth noise 3 mm at 1 m growing with z^2, 2 % dropouts), each started from a
/// 10 cm / 5 deg perturbation, and time them on the calling thread.
pub fn registration_bench(
    frames: usize,
    width: usize,
    height: usize,
    cfg: &RegistrationConfig,
    seed: u64,
) -> RegistrationBench {
    registration_bench_in(
        &BoxWorld::test_room(),
        &DepthNoise::default(),
        (0.10, 5f64.to_radians()),
        frames,
        width,
        height,
        cfg,
        seed,
    )
}

/// [`registration_bench`] in another world (poses drawn in x 1..3.5, y -1.5..1.5 m) with another
/// depth noise and initial offset `(translation m, rotation rad)` (random directions).
#[allow(clippy::too_many_arguments)]
pub fn registration_bench_in(
    world: &BoxWorld,
    noise: &DepthNoise,
    offset: (f64, f64),
    frames: usize,
    width: usize,
    height: usize,
    cfg: &RegistrationConfig,
    seed: u64,
) -> RegistrationBench {
    use rand::Rng;
    let intr = CameraIntrinsics::from_hfov(width, height, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut total, mut worst, mut pts, mut its, mut trusted, mut err, mut false_trusts) =
        (0.0, 0.0f64, 0.0, 0.0, 0usize, 0.0, 0usize);
    let free_of_boxes = BoxWorld {
        floor: false,
        ..world.clone()
    };
    for i in 0..frames {
        // A body pose at least 0.5 m from every wall and obstacle.
        let body = loop {
            let b = Isometry3::from_parts(
                Vector3::new(rng.gen_range(1.0..3.5), rng.gen_range(-1.5..1.5), 0.3).into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, rng.gen_range(-0.8..0.8)),
            );
            if free_of_boxes
                .sdf_grad_unbounded(&b.translation.vector.into())
                .0
                > 0.5
            {
                break b;
            }
        };
        let mut img = render_depth(world, &intr, &(body * mount), 6.0, i as f64 / 30.0);
        noise.apply(&mut img, &mut rng);
        let dir = Vector3::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5, 0.0).normalize();
        let axis = Vector3::new(
            rng.gen::<f64>() - 0.5,
            rng.gen::<f64>() - 0.5,
            rng.gen::<f64>() - 0.5,
        )
        .normalize();
        let off = offset.0 * dir;
        let rot = offset.1 * axis;
        let init = body * se3_exp(&Vector6::new(off.x, off.y, off.z, rot.x, rot.y, rot.z));
        let t0 = Instant::now();
        let res = register(&img, world, &init, &mount, cfg);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        total += ms;
        worst = worst.max(ms);
        pts += res.fitness.points as f64;
        its += res.fitness.iterations as f64;
        if res.fitness.trusted {
            trusted += 1;
            let e = (res.pose.translation.vector - body.translation.vector).norm();
            err += e;
            if e > 0.05 || res.pose.rotation.angle_to(&body.rotation) > 2f64.to_radians() {
                false_trusts += 1;
                tracing::warn!(?body, err = e, fitness = ?res.fitness, "false trust");
                if std::env::var_os("QW_LOC_DEBUG").is_some() {
                    eprintln!(
                        "false trust at {:?} yaw {:.3}: err {e:.4} {:?}",
                        body.translation.vector.as_slice(),
                        body.rotation.euler_angles().2,
                        res.fitness
                    );
                }
            }
        }
    }
    let n = frames.max(1) as f64;
    RegistrationBench {
        frames,
        width,
        height,
        mean_ms: total / n,
        max_ms: worst,
        mean_points: pts / n,
        mean_iterations: its / n,
        trusted_ratio: trusted as f64 / n,
        mean_translation_error_m: err / trusted.max(1) as f64,
        false_trusts,
    }
}
