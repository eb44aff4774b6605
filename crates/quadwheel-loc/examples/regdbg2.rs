use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use quadwheel_loc::se3::se3_exp;
use quadwheel_loc::synthetic::{render_depth, BoxWorld};
use quadwheel_loc::{register, CameraMount, RegistrationConfig};
use quadwheel_map::CameraIntrinsics;
fn main() {
    let world = BoxWorld::test_room();
    let intr = CameraIntrinsics::from_hfov(320, 240, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    let cfg = RegistrationConfig::default();
    for (x, y, yaw) in [(1.0, 0.2, 0.1), (3.0, -1.0, 0.6), (2.0, 1.0, -0.7), (3.3, 0.5, 0.5)] {
        let body = Isometry3::from_parts(Vector3::new(x, y, 0.3).into(), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
        let img = render_depth(&world, &intr, &(body * mount), 6.0, 0.0);
        let r0 = register(&img, &world, &body, &mount, &cfg);
        let init = body * se3_exp(&Vector6::new(0.06, -0.06, 0.05, 0.02, 0.03, 0.08));
        let r1 = register(&img, &world, &init, &mount, &cfg);
        let e = |p: &Isometry3<f64>| (p.translation.vector - body.translation.vector, p.rotation.angle_to(&body.rotation).to_degrees());
        println!("from truth: {:?} it {} | from off: {:?} it {} conv {} cond {:.0} inl {:.3}", e(&r0.pose), r0.fitness.iterations, e(&r1.pose), r1.fitness.iterations, r1.fitness.converged, r1.fitness.condition_number, r1.fitness.inlier_ratio);
    }
}
