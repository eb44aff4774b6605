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

/// What [`kidnap_run`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KidnapRun {
    /// `relocalization.global_after` of the run (0 = the local search only).
    pub global_after: usize,
    /// Stamp of the first relocalisation after the kidnap (s), if any.
    pub relocalized_at: Option<f64>,
    /// Translation error at the end (m).
    pub final_error_m: f64,
    /// Frames processed while lost (each one a relocalisation attempt).
    pub searching_frames: usize,
    /// Mean wall time of the first [`KIDNAP_SPLIT`] of them (ms, one thread): the local search.
    pub early_search_ms: f64,
    /// Mean wall time of the later ones (ms): with the global search on (`global_after` =
    /// [`KIDNAP_SPLIT`]), the local and the global seeds.
    pub late_search_ms: f64,
}

/// Searching frames [`KidnapRun::early_search_ms`] averages (the global search's `global_after`
/// in `bench loc` and the kidnap test).
pub const KIDNAP_SPLIT: usize = 10;

/// Stamp (s) at which [`kidnap_run`]'s robot is carried off.
pub const KIDNAP_AT: f64 = 2.0;

/// The kidnapped robot: an inertial localizer (`relocalization.global_after` = `global_after`)
/// tracking a smooth 1 m circle in [`BoxWorld::long_hall`] (IMU 200 Hz, depth 160 x 120 at
/// 25 Hz) when, at [`KIDNAP_AT`], the robot is carried 6 m down the hall (a translation the
/// IMU never sees); 7 s in all.
pub fn kidnap_run(global_after: usize, seed: u64) -> KidnapRun {
    use crate::eval::Scenario;
    use crate::synthetic::{ImuNoise, ShakingCircle};
    use crate::{FusionMode, LocalizationEvent, LocalizationStatus, Localizer};
    let world = BoxWorld::long_hall();
    let sc = Scenario {
        traj: ShakingCircle::smooth(Vector3::new(3.5, 0.0, 0.3), 1.0, 0.4),
        imu_noise: ImuNoise {
            accel_sigma: 0.02,
            gyro_sigma: 0.002,
            ..ImuNoise::perfect()
        },
        kidnap: Some((KIDNAP_AT, Isometry3::translation(6.0, 0.0, 0.0))),
        ..Scenario::shaking_circle(7.0, seed)
    };
    let log = sc.record(&world);
    let mut cfg = crate::eval::config_for_imu(FusionMode::Inertial, &sc.imu_noise, sc.imu_hz);
    cfg.relocalization.global_after = global_after;
    let mut loc = Localizer::new(cfg, sc.truth(0.0)).expect("the default config is valid");
    let mut run = KidnapRun {
        global_after,
        relocalized_at: None,
        final_error_m: f64::NAN,
        searching_frames: 0,
        early_search_ms: 0.0,
        late_search_ms: 0.0,
    };
    let mut ms = Vec::new();
    let mut k = 0;
    for (frame, truth) in log.frames.iter().zip(&log.truth) {
        while k < log.imu.len() && log.imu[k].stamp <= frame.stamp + 1e-9 {
            loc.on_imu(&log.imu[k]);
            k += 1;
        }
        let searching = loc.status() == LocalizationStatus::Lost;
        let t0 = Instant::now();
        let u = loc.on_depth(frame, &world);
        if searching {
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        if u.event == Some(LocalizationEvent::Relocalized) && run.relocalized_at.is_none() {
            run.relocalized_at = Some(frame.stamp);
        }
        run.final_error_m = (u.pose.translation.vector - truth.translation.vector).norm();
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let split = ms.len().min(KIDNAP_SPLIT);
    run.searching_frames = ms.len();
    run.early_search_ms = mean(&ms[..split]);
    run.late_search_ms = mean(&ms[split..]);
    run
}
