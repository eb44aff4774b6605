//! The node's logic without DDS ([`NodeCore`]): start-up, the clock, ticking, what it publishes,
//! refusals, on a synthetic room with a prior map built from rendered depth.

mod common;

use std::time::{Duration, Instant};

use common::*;
use quadwheel_robot::RobotConfig;
use quadwheel_ros2::msgs::Clock;
use quadwheel_ros2::node::{NodeCore, Outgoing, PriorParts};
use quadwheel_ros2::NodeParams;

fn drain(core: &mut NodeCore) -> Vec<Outgoing> {
    std::iter::from_fn(|| core.pop_outgoing()).collect()
}

fn count(out: &[Outgoing], topic: &str) -> usize {
    out.iter().filter(|o| o.topic() == topic).count()
}

fn sim_params() -> NodeParams {
    NodeParams {
        use_sim_time: true,
        ..NodeParams::default()
    }
}

#[test]
fn sim_time_start_up_ticks_and_outputs() {
    let params = sim_params();
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let parts = PriorParts::of(&map);
    let mut core = NodeCore::new(&params, &map, &parts).expect("core");

    // No time yet: nothing happens.
    assert!(!core.maybe_tick());
    assert_eq!(core.ns_until_tick(), None);
    core.on_imu(&imu_msg(100.0)).expect("imu");
    assert_eq!(core.report().imu.dropped, 1);
    assert!(core.stack().is_none());

    // The first clock is the stack's zero; the prior costmap goes out at once.
    let t0 = 100.0;
    core.on_clock(&Clock { clock: stamp(t0) });
    let out = drain(&mut core);
    assert_eq!(out.len(), 1);
    let Outgoing::Map(grid) = &out[0] else {
        panic!("expected /map first, got {:?}", out[0].topic());
    };
    assert_eq!(grid.header.frame_id, "map");
    assert_eq!(grid.info.width as usize, parts_width(&map));
    assert!(grid.data.contains(&100) && grid.data.contains(&0));

    // A goal before the stack is held; depth before camera info and stack is dropped.
    core.on_goal(&goal_msg(4.2, 0.0, 0.0, "map"));
    core.on_depth(
        &depth_msg(&body_pose(0.0, 0.0, 0.0, z), &body_cam, t0),
        Instant::now(),
    );
    assert_eq!(core.report().depth.dropped, 1);
    assert!(drain(&mut core).is_empty());

    core.on_camera_info(&camera_info(&camera(), t0));
    core.on_imu(&imu_msg(t0)).expect("imu");
    assert!(
        core.stack().is_some(),
        "the first IMU sample starts the stack"
    );
    let out = drain(&mut core);
    assert_eq!(
        count(&out, "plan"),
        1,
        "the held goal is planned once the stack runs"
    );
    let Some(Outgoing::Plan(plan)) = out.iter().find(|o| o.topic() == "plan") else {
        unreachable!()
    };
    assert!(plan.poses.len() >= 2);
    let last = &plan.poses[plan.poses.len() - 1].pose.position;
    assert!((last.x - 4.2).abs() < 0.2 && last.y.abs() < 0.2, "{last:?}");

    // Two seconds of a robot standing at A: IMU at 200 Hz, joints at 50, depth at 10.
    let mut outs = Vec::new();
    let mut ticks = 0;
    let body = body_pose(0.0, 0.0, 0.0, z);
    for i in 1..=400 {
        let t = t0 + i as f64 * 0.005;
        core.on_clock(&Clock { clock: stamp(t) });
        core.on_imu(&imu_msg(t)).expect("imu");
        if i % 4 == 0 {
            core.on_joint_states(&joints_msg(&robot, t));
        }
        if i % 20 == 0 {
            core.on_depth(&depth_msg(&body, &body_cam, t), Instant::now());
        }
        if core.maybe_tick() {
            ticks += 1;
        }
        outs.extend(drain(&mut core));
    }
    let r = core.report();
    assert!((99..=101).contains(&ticks), "{ticks} ticks in 2 s");
    assert_eq!(r.ticks as usize, ticks);
    assert_eq!(count(&outs, "cmd_vel"), ticks);
    assert_eq!(count(&outs, "odom"), ticks);
    assert_eq!(count(&outs, "tf"), ticks);
    // The mode: at the first tick and once a second after (plus any change).
    let modes = count(&outs, "mode");
    assert!((2..=6).contains(&modes), "{modes} mode messages");
    assert_eq!(r.depth.refused, 0, "{r:?}");
    assert_eq!(r.joint_states.refused, 0, "{r:?}");
    assert_eq!(r.depth.received, 21);
    let Some(Outgoing::Odom(odom)) = outs.iter().rev().find(|o| o.topic() == "odom") else {
        unreachable!()
    };
    assert_eq!(odom.header.frame_id, "odom");
    assert_eq!(odom.child_frame_id, "base_link");
    let p = &odom.pose.pose.position;
    assert!(
        p.x.abs() < 0.1 && p.y.abs() < 0.1,
        "the estimate stays at A: {p:?}"
    );
    assert!(
        odom.pose.covariance[0] > 0.0,
        "the localizer's covariance is filled in"
    );
    // The odometry stamp is the clock's.
    assert!((odom.header.stamp.as_secs_f64() - (t0 + 2.0)).abs() < 0.03);
    let Some(Outgoing::Tf(tf)) = outs.iter().rev().find(|o| o.topic() == "tf") else {
        unreachable!()
    };
    assert_eq!(tf.transforms[0].header.frame_id, "map");
    assert_eq!(tf.transforms[0].child_frame_id, "odom");
    assert_eq!(tf.transforms[1].child_frame_id, "base_link");
    // The stack drives towards the goal (standing still, so it keeps asking to go).
    let forward = outs
        .iter()
        .any(|o| matches!(o, Outgoing::CmdVel(t) if t.linear.x > 0.05));
    assert!(forward, "no forward command in 2 s");
    let mode = r.final_mode.expect("a mode");
    assert_eq!(mode, "NAVIGATE");
    assert!(r.mean_depth_ms.is_some());
}

fn parts_width(map: &quadwheel_map::VoxelMap) -> usize {
    map.slice().distance.width
}

#[test]
fn refusals_are_counted_and_do_not_stop_the_node() {
    let params = sim_params();
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let parts = PriorParts::of(&map);
    let mut core = NodeCore::new(&params, &map, &parts).expect("core");
    core.on_clock(&Clock { clock: stamp(5.0) });
    core.on_camera_info(&camera_info(&camera(), 5.0));
    core.on_imu(&imu_msg(5.0)).expect("imu");
    drain(&mut core);

    let mut bad = depth_msg(&body_pose(0.0, 0.0, 0.0, z), &body_cam, 5.0);
    bad.encoding = "rgb8".into();
    core.on_depth(&bad, Instant::now());
    let mut bad_js = joints_msg(&robot, 5.0);
    bad_js.name.retain(|n| n != "RL_knee");
    bad_js.position.truncate(bad_js.name.len());
    bad_js.velocity.truncate(bad_js.name.len());
    core.on_joint_states(&bad_js);
    let mut bad_imu = imu_msg(5.0);
    bad_imu.angular_velocity.x = f64::NAN;
    core.on_imu(&bad_imu)
        .expect("a bad sample is refused, not an error");
    let mut bad_info = camera_info(&camera(), 5.0);
    bad_info.k[0] = f64::NAN;
    core.on_camera_info(&bad_info);
    core.on_goal(&goal_msg(4.0, 0.0, 0.0, "odom"));
    // A goal inside the box: no plan.
    core.on_goal(&goal_msg(2.0, 0.0, 0.0, "map"));
    let r = core.report();
    assert_eq!(r.depth.refused, 1);
    assert_eq!(r.joint_states.refused, 1);
    assert_eq!(r.imu.refused, 1);
    assert_eq!(r.camera_info.refused, 1);
    assert_eq!(r.goals.received, 2);
    assert_eq!(r.goals.refused, 2);
    assert_eq!(count(&drain(&mut core), "plan"), 0);
    // Still ticking, still standing by without a goal (zero command).
    core.on_clock(&Clock { clock: stamp(5.02) });
    assert!(core.maybe_tick());
    let out = drain(&mut core);
    assert!(out
        .iter()
        .any(|o| matches!(o, Outgoing::CmdVel(t) if t.linear.x == 0.0 && t.angular.z == 0.0)));
}

#[test]
fn wall_clock_epoch_time_starts_the_stack_at_zero_and_paces_ticks() {
    let params = NodeParams::default();
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let parts = PriorParts::of(&map);
    let mut core = NodeCore::new(&params, &map, &parts).expect("core");
    let epoch_ns: i64 = 1_760_000_000_123_000_000;
    core.set_now(epoch_ns);
    // A zero stamp is "now".
    let mut m = imu_msg(0.0);
    m.header.stamp = Default::default();
    core.on_imu(&m).expect("imu");
    assert!(core.stack().is_some());
    assert!(core.maybe_tick());
    assert_eq!(core.ns_until_tick(), Some(20_000_000));
    assert!(!core.maybe_tick(), "not due yet");
    core.set_now(epoch_ns + 10_000_000);
    assert!(!core.maybe_tick());
    assert_eq!(core.ns_until_tick(), Some(10_000_000));
    core.set_now(epoch_ns + 20_000_000);
    assert!(core.maybe_tick());
    // Time going backwards is ignored.
    core.set_now(epoch_ns);
    assert_eq!(core.now_ns(), Some(epoch_ns + 20_000_000));
    // Far behind: one tick, the missed ones skipped.
    core.set_now(epoch_ns + 1_000_000_000);
    assert!(core.maybe_tick());
    assert!(!core.maybe_tick());
    let out = drain(&mut core);
    let Some(Outgoing::Odom(o)) = out.iter().rev().find(|o| o.topic() == "odom") else {
        panic!("no odom")
    };
    assert_eq!(o.header.stamp.as_nanos(), epoch_ns + 1_000_000_000);
}

#[test]
fn latency_runs_from_depth_arrival_to_the_next_cmd_vel() {
    let params = sim_params();
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let parts = PriorParts::of(&map);
    let mut core = NodeCore::new(&params, &map, &parts).expect("core");
    core.on_clock(&Clock { clock: stamp(1.0) });
    core.on_camera_info(&camera_info(&camera(), 1.0));
    core.on_imu(&imu_msg(1.0)).expect("imu");
    let arrival = Instant::now();
    core.on_depth(
        &depth_msg(&body_pose(0.0, 0.0, 0.0, z), &body_cam, 1.0),
        arrival,
    );
    core.cmd_vel_sent(arrival + Duration::from_millis(7));
    let r = core.report();
    let l = r.latency_ms_median.expect("one latency");
    assert!((l - 7.0).abs() < 1e-6, "{l}");
}

/// With policies the node publishes `/joint_commands` each tick: the wheel tracker's targets
/// (legs at the default pose, wheels turning forward while the stack drives to the goal), leg
/// velocities and wheel positions NaN (not commanded).
#[test]
fn with_policies_joint_commands_are_published_each_tick() {
    let params = sim_params();
    let robot = RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = prior_map(&body_cam, z);
    let parts = PriorParts::of(&map);
    let policies = quadwheel_policy::Policies {
        tracker: quadwheel_policy::TrackerKind::Wheels(quadwheel_policy::WheelTracker::new(&robot)),
        recovery: None,
    };
    let mut core = NodeCore::new(&params, &map, &parts)
        .expect("core")
        .with_policies(policies);
    let t0 = 50.0;
    core.on_clock(&Clock { clock: stamp(t0) });
    core.on_camera_info(&camera_info(&camera(), t0));
    core.on_imu(&imu_msg(t0)).expect("imu");
    core.on_goal(&goal_msg(4.2, 0.0, 0.0, "map"));
    let body = body_pose(0.0, 0.0, 0.0, z);
    let (mut ticks, mut outs) = (0, Vec::new());
    for i in 1..=200 {
        let t = t0 + i as f64 * 0.005;
        core.on_clock(&Clock { clock: stamp(t) });
        core.on_imu(&imu_msg(t)).expect("imu");
        if i % 4 == 0 {
            core.on_joint_states(&joints_msg(&robot, t));
        }
        if i % 20 == 0 {
            core.on_depth(&depth_msg(&body, &body_cam, t), Instant::now());
        }
        if core.maybe_tick() {
            ticks += 1;
        }
        outs.extend(drain(&mut core));
    }
    let n = count(&outs, "joint_commands");
    // Every tick after the first joint states.
    assert!(
        n + 2 >= ticks && n <= ticks && n > 0,
        "{n} of {ticks} ticks"
    );
    let Some(Outgoing::JointCommands(js)) =
        outs.iter().rev().find(|o| o.topic() == "joint_commands")
    else {
        unreachable!()
    };
    assert_eq!(js.name.len(), 16);
    assert_eq!(js.name[0], quadwheel_robot::JOINT_NAMES[0]);
    let q = robot.default_joint_pos();
    for (i, qi) in q.iter().enumerate().take(12) {
        assert!(
            (js.position[i] - qi).abs() < 1e-9,
            "leg {i}: {}",
            js.position[i]
        );
        assert!(js.velocity[i].is_nan());
    }
    for w in 12..16 {
        assert!(js.position[w].is_nan());
        assert!(
            js.velocity[w] > 0.0,
            "wheel {w} turns forward: {}",
            js.velocity[w]
        );
    }
}
