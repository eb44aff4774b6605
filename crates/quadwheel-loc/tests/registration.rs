//! Registration against the analytic box world.

use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use quadwheel_loc::registration::{extract_points, register, FitnessVerdict, RegistrationConfig};
use quadwheel_loc::se3::se3_exp;
use quadwheel_loc::synthetic::{render_depth, BoxWorld, DepthNoise};
use quadwheel_loc::{registration_bench, CameraMount};
use quadwheel_map::{CameraIntrinsics, DepthImage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn body_pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Vector3::new(x, y, 0.3).into(),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

#[test]
fn recovers_10cm_5deg_offset() {
    let world = BoxWorld::test_room();
    let intr = CameraIntrinsics::from_hfov(320, 240, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    let cfg = RegistrationConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // (depth noise at 1 m, translation bound, rotation bound in deg)
    for (sigma, max_t, max_r) in [
        (0.0, 0.001, 0.02f64),
        (0.001, 0.006, 0.2),
        (0.003, 0.03, 0.5),
    ] {
        let noise = DepthNoise {
            per_pixel_sigma_at_1m: sigma,
            frame_scale_sigma: 0.0,
            dropout: 0.02,
        };
        for (i, truth) in [
            body_pose(1.0, 0.2, 0.1),
            body_pose(3.0, -1.0, 0.6),
            body_pose(5.0, 1.0, -0.5),
        ]
        .iter()
        .enumerate()
        {
            let mut img = render_depth(&world, &intr, &(truth * mount), 6.0, 0.0);
            noise.apply(&mut img, &mut rng);
            // 10 cm along a diagonal, 5 deg about a tilted axis.
            let off = Vector3::new(0.06, -0.06, 0.05).normalize() * 0.10;
            let rot = Vector3::new(0.2, 0.3, 1.0).normalize() * 5f64.to_radians();
            let init = truth * se3_exp(&Vector6::new(off.x, off.y, off.z, rot.x, rot.y, rot.z));
            let (e0t, e0r) = errors(&init, truth);
            assert!((e0t - 0.10).abs() < 0.02 && (e0r.to_degrees() - 5.0).abs() < 0.1);
            let res = register(&img, &world, &init, &mount, &cfg);
            let (et, er) = errors(&res.pose, truth);
            eprintln!(
                "noise {sigma} view {i}: err {:.2} mm {:.3} deg, {} iterations, inliers {:.3}",
                et * 1e3,
                er.to_degrees(),
                res.fitness.iterations,
                res.fitness.inlier_ratio
            );
            assert!(
                res.fitness.trusted,
                "noise {sigma} view {i}: {:?}",
                res.fitness
            );
            assert!(et < max_t, "noise {sigma} view {i}: translation error {et}");
            assert!(
                er < max_r.to_radians(),
                "noise {sigma} view {i}: rotation error {er}"
            );
        }
    }
}

#[test]
fn empty_frames_are_untrusted_and_do_not_move() {
    let world = BoxWorld::test_room();
    let intr = CameraIntrinsics::from_hfov(320, 240, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    let cfg = RegistrationConfig::default();
    let init = body_pose(2.0, 0.0, 0.0);
    // No returns at all.
    let empty = DepthImage {
        intrinsics: intr,
        depth: vec![0.0; 320 * 240],
        stamp: 0.0,
    };
    let res = register(&empty, &world, &init, &mount, &cfg);
    assert_eq!(res.fitness.verdict, FitnessVerdict::TooFewPoints);
    assert!(!res.fitness.trusted);
    assert_eq!(res.pose, init);
    // Returns, but all in unknown space (outside the map's known region).
    let far = body_pose(20.0, 20.0, 0.0);
    let img = render_depth(
        &BoxWorld {
            floor: true,
            boxes: vec![],
            known_bounds: None,
        },
        &intr,
        &(far * mount),
        6.0,
        0.0,
    );
    assert!(!extract_points(&img, &mount, &cfg).is_empty());
    let res = register(&img, &world, &far, &mount, &cfg);
    assert!(!res.fitness.trusted, "{:?}", res.fitness);
    assert_eq!(res.fitness.valid_points, 0);
    assert_eq!(res.pose, far);
}

#[test]
fn floor_only_view_is_degenerate() {
    // A bare floor constrains z, roll and pitch only: x, y and yaw are free.
    let world = BoxWorld {
        floor: true,
        boxes: vec![],
        known_bounds: None,
    };
    let intr = CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians());
    let mount = CameraMount {
        translation: [0.3, 0.0, 0.1],
        rpy: [0.0, 0.6, 0.0],
    }
    .body_cam();
    let truth = body_pose(0.0, 0.0, 0.0);
    let img = render_depth(&world, &intr, &(truth * mount), 6.0, 0.0);
    let init = truth * se3_exp(&Vector6::new(0.05, 0.05, 0.02, 0.0, 0.01, 0.02));
    let res = register(
        &img,
        &world,
        &init,
        &mount,
        &RegistrationConfig {
            max_points: 800,
            ..Default::default()
        },
    );
    assert_eq!(
        res.fitness.verdict,
        FitnessVerdict::Degenerate,
        "{:?}",
        res.fitness
    );
}

#[test]
fn registration_320x240_is_accurate_and_never_falsely_trusted() {
    let b = registration_bench(20, 320, 240, &RegistrationConfig::default(), 3);
    eprintln!("{b:?}");
    assert!(b.trusted_ratio >= 0.8, "{b:?}");
    assert_eq!(b.false_trusts, 0, "{b:?}");
    // Depth noise 3 mm at 1 m (~5 cm at 4 m) on 0.1 m thin walls: ~1-2 cm per frame from 10 cm / 5 deg.
    assert!(b.mean_translation_error_m < 0.025, "{b:?}");
    // Its speed (target 15 ms) is `quadwheel bench loc`'s, not a test's: wall time on a shared
    // machine is noise (a loaded run here took 36 ms where `bench loc` measures 3-8 ms).
}

/// A floor and one long wall (along x): nothing fixes x. With degeneracy-aware solving the solver
/// leaves x at the initial guess and reports no information along it, while y (towards the wall)
/// is corrected (as it is without it).
#[test]
fn single_wall_leaves_the_along_wall_direction_unobserved() {
    use quadwheel_loc::synthetic::OrientedBox;
    let world = BoxWorld {
        floor: true,
        boxes: vec![OrientedBox::new([0.0, 1.5, 0.6], [100.0, 0.1, 1.2], 0.0)],
        known_bounds: None,
    };
    let intr = CameraIntrinsics::from_hfov(160, 120, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    let truth = body_pose(0.0, 0.0, 0.6);
    let img = render_depth(&world, &intr, &(truth * mount), 6.0, 0.0);
    let init = Isometry3::from_parts(Vector3::new(0.05, -0.03, 0.3).into(), truth.rotation);
    let base = RegistrationConfig {
        max_points: 800,
        max_condition: f64::INFINITY,
        ..Default::default()
    };
    let plain = register(&img, &world, &init, &mount, &base);
    let aware = register(
        &img,
        &world,
        &init,
        &mount,
        &RegistrationConfig {
            degenerate_condition: 1e3,
            ..base
        },
    );
    eprintln!("plain {:?}\naware {:?}", plain.fitness, aware.fitness);
    assert_eq!(plain.fitness.unobserved_directions, 0);
    assert!(
        aware.fitness.unobserved_directions >= 1,
        "{:?}",
        aware.fitness
    );
    assert!(aware.fitness.trusted, "{:?}", aware.fitness);
    let p = aware.pose.translation.vector;
    assert!(
        (p.y - 0.0).abs() < 0.005,
        "towards the wall corrected: {p:?}"
    );
    assert!((p.x - 0.05).abs() < 0.005, "along the wall kept: {p:?}");
    assert!(
        aware.covariance[(0, 0)] > 1.0,
        "{}",
        aware.covariance[(0, 0)]
    );
    assert!(
        aware.covariance[(1, 1)] < 1e-3,
        "{}",
        aware.covariance[(1, 1)]
    );
    assert!(
        (plain.pose.translation.vector.y).abs() < 0.005,
        "{:?}",
        plain.pose
    );
}
