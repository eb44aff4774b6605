//! The node over DDS: `run_node` in a thread on a synthetic room's prior map, a driver in the
//! same process publishing `/clock`, the camera info, IMU, joint states, depth and a goal the way
//! a robot (or the simulator bridge) would, and subscribers checking every output topic: its type
//! (the subscription matches by DDS type name), its content, and `/map`'s transient-local
//! durability for a subscriber that joins late.
//!
//! Needs loopback UDP (see `common::dds`); `scripts/ros2/test-dds.sh` runs it inside `unshare -n`.

mod common;

use std::time::{Duration, Instant};

use common::*;
use quadwheel_robot::RobotConfig;
use quadwheel_ros2::msgs::{
    CameraInfo, Clock, Image, Imu, JointState, OccupancyGrid, Odometry, Path, PoseStamped,
    StringMsg, TfMessage, Twist,
};
use quadwheel_ros2::node::{advertise, make_node, reliable_qos, subscribe};
use quadwheel_ros2::{run_node, NodeParams, StopFlag};
use ros2_client::qos::Durability;

#[test]
fn node_publishes_every_output_topic_over_dds() {
    require_dds!();
    let domain = common::dds::test_domain(1);
    let params = NodeParams {
        domain_id: domain,
        dds_interfaces: vec!["127.0.0.1".into()],
        use_sim_time: true,
        ..NodeParams::default()
    };
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let stop = StopFlag::new();

    let report = std::thread::scope(|s| {
        let node_thread = s.spawn(|| run_node(&params, &map, &stop));

        let drv_params = NodeParams {
            domain_id: domain,
            dds_interfaces: vec!["127.0.0.1".into()],
            node_name: "test_driver".into(),
            ..NodeParams::default()
        };
        let (_ctx, mut drv) = make_node(&drv_params).expect("driver node");
        let rel = || reliable_qos(10, Durability::Volatile);
        let latched = || reliable_qos(1, Durability::TransientLocal);
        let clock_pub = advertise::<Clock>(&mut drv, "/clock", rel()).expect("pub");
        let info_pub =
            advertise::<CameraInfo>(&mut drv, "/camera/depth/camera_info", rel()).expect("pub");
        let imu_pub = advertise::<Imu>(&mut drv, "/imu/data", rel()).expect("pub");
        let js_pub = advertise::<JointState>(&mut drv, "/joint_states", rel()).expect("pub");
        let depth_pub =
            advertise::<Image>(&mut drv, "/camera/depth/image_rect_raw", rel()).expect("pub");
        let goal_pub = advertise::<PoseStamped>(&mut drv, "/goal_pose", rel()).expect("pub");
        let cmd_sub = subscribe::<Twist>(&mut drv, "/cmd_vel", rel()).expect("sub");
        let odom_sub = subscribe::<Odometry>(&mut drv, "/odom", rel()).expect("sub");
        let tf_sub = subscribe::<TfMessage>(&mut drv, "/tf", rel()).expect("sub");
        let map_sub = subscribe::<OccupancyGrid>(&mut drv, "/map", latched()).expect("sub");
        let plan_sub = subscribe::<Path>(&mut drv, "/plan", latched()).expect("sub");
        let mode_sub = subscribe::<StringMsg>(&mut drv, "/quadwheel/mode", latched()).expect("sub");
        let mut late_map_sub = None;

        let (mut cmd, mut odom, mut tf, mut maps, mut plans, mut modes) = (0, 0, 0, 0, 0, 0);
        let (mut forward, mut late_map) = (false, false);
        let (mut last_odom, mut last_tf, mut last_mode) = (None, None, None);
        let body = body_pose(0.0, 0.0, 0.0, z);
        let start = Instant::now();
        let mut i = 0u64;
        while start.elapsed() < Duration::from_secs(40) {
            i += 1;
            let t = i as f64 * 0.005;
            let _ = clock_pub.publish(Clock { clock: stamp(t) });
            let _ = imu_pub.publish(imu_msg(t));
            if i.is_multiple_of(4) {
                let _ = js_pub.publish(joints_msg(&robot, t));
            }
            if i.is_multiple_of(20) {
                let _ = info_pub.publish(camera_info(&camera(), t));
                let _ = depth_pub.publish(depth_msg(&body, &body_cam, t));
            }
            if plans == 0 && i.is_multiple_of(100) {
                let _ = goal_pub.publish(goal_msg(4.2, 0.0, 0.0, "map"));
            }
            std::thread::sleep(Duration::from_millis(5));
            while let Ok(Some((m, _))) = cmd_sub.take() {
                cmd += 1;
                forward |= m.linear.x > 0.05;
            }
            while let Ok(Some((m, _))) = odom_sub.take() {
                odom += 1;
                last_odom = Some(m);
            }
            while let Ok(Some((m, _))) = tf_sub.take() {
                tf += 1;
                last_tf = Some(m);
            }
            while let Ok(Some((_m, _))) = map_sub.take() {
                maps += 1;
            }
            while let Ok(Some((_m, _))) = plan_sub.take() {
                plans += 1;
            }
            while let Ok(Some((m, _))) = mode_sub.take() {
                modes += 1;
                last_mode = Some(m.data);
            }
            // A subscriber that joins after /map went out still gets it (transient local).
            if late_map_sub.is_none() && maps > 0 && plans > 0 {
                late_map_sub = Some(
                    subscribe::<OccupancyGrid>(&mut drv, "/map", latched()).expect("late sub"),
                );
            }
            if let Some(sub) = &late_map_sub {
                if let Ok(Some((m, _))) = sub.take() {
                    late_map = !m.data.is_empty();
                }
            }
            if cmd >= 50
                && odom >= 50
                && tf >= 50
                && maps > 0
                && plans > 0
                && modes > 0
                && forward
                && late_map
            {
                break;
            }
        }
        eprintln!(
            "after {:.1} s: cmd_vel {cmd}, odom {odom}, tf {tf}, map {maps}, plan {plans}, mode {modes} ({last_mode:?}), forward {forward}, late /map {late_map}",
            start.elapsed().as_secs_f64()
        );
        stop.stop();
        let report = node_thread.join().expect("node thread").expect("node ran");
        assert!(cmd >= 50, "cmd_vel: {cmd}");
        assert!(odom >= 50, "odom: {odom}");
        assert!(tf >= 50, "tf: {tf}");
        assert!(maps > 0, "no /map");
        assert!(plans > 0, "no /plan");
        assert!(modes > 0, "no /quadwheel/mode");
        assert!(forward, "no forward /cmd_vel towards the goal");
        assert!(
            late_map,
            "a late /map subscriber got nothing (transient local)"
        );
        let o = last_odom.expect("odom");
        assert_eq!(
            (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "base_link")
        );
        let tfm = last_tf.expect("tf");
        assert_eq!(tfm.transforms.len(), 2);
        assert_eq!(last_mode.as_deref(), Some("NAVIGATE"));
        report
    });
    eprintln!("node report: {report:?}");
    assert!(report.ticks >= 50);
    assert!(
        report.depth.received > 0 && report.imu.received > 0 && report.joint_states.received > 0
    );
    assert_eq!(
        report.depth.refused + report.imu.refused + report.joint_states.refused,
        0
    );
    assert!(report.published_on("cmd_vel") >= 50);
}
