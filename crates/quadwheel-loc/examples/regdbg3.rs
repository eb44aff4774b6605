use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use quadwheel_loc::se3::se3_exp;
use quadwheel_loc::synthetic::{render_depth, BoxWorld};
use quadwheel_loc::{extract_points, register_points, CameraMount, RegistrationConfig, RobustLoss};
use quadwheel_map::CameraIntrinsics;
fn main() {
    let world = BoxWorld::test_room();
    let intr = CameraIntrinsics::from_hfov(320, 240, 87f64.to_radians());
    let mount = CameraMount::default().body_cam();
    for cfg in [RegistrationConfig::default(), RegistrationConfig { max_residual: 1.0, loss: RobustLoss::None, ..Default::default() }, RegistrationConfig { max_points: 5000, ..Default::default() }] {
    for (x, y, yaw) in [(3.0, -1.0, 0.6), (3.3, 0.5, 0.5)] {
        let body = Isometry3::from_parts(Vector3::new(x, y, 0.3).into(), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw));
        let img = render_depth(&world, &intr, &(body * mount), 6.0, 0.0);
        let pts = extract_points(&img, &mount, &cfg);
        let nf = pts.iter().filter(|p| p.z < -0.25).count();
        let walls: Vec<_> = pts.iter().copied().filter(|p| p.z > -0.25).collect();
        let init = body * se3_exp(&Vector6::new(0.06, -0.06, 0.05, 0.02, 0.03, 0.08));
        let r1 = register_points(&pts, &world, &init, &cfg);
        let r2 = register_points(&walls, &world, &init, &cfg);
        let e = |p: &Isometry3<f64>| ((p.translation.vector - body.translation.vector).norm(), p.rotation.angle_to(&body.rotation).to_degrees());
        println!("pts {} floor {} | all: {:?} | no floor: {:?}", pts.len(), nf, e(&r1.pose), e(&r2.pose));
    }}
}
