//! Interop probe against real ROS 2 (rclpy), used by `scripts/ros2/test-rclpy.sh`.
//!
//! - `interop golden`: prints `golden <package/msg/Type> <hex>` for each sample message: the CDR
//!   payload ros2-client writes (no encapsulation header), for rclpy's `serialize_message` to be
//!   compared with.
//! - `interop decode <package/msg/Type> <hex>`: decodes a CDR payload (rclpy's
//!   `serialize_message` after its 4-byte header) as ros2-client would and prints `equal` if it
//!   is the sample, else `differs` (or `error: ...`).
//! - `interop exchange [--seconds S] [--domain D]`: publishes each sample on `/qw_test/<Type>`
//!   at 10 Hz and subscribes `/qw_test/from_py/<Type>` (what the rclpy side publishes); prints
//!   `got <package/msg/Type> equal|differs` the first time each arrives, then `done`.
//! - `interop node [--seconds S] [--domain D]`: the node itself ([`quadwheel_ros2::run_node`],
//!   `use_sim_time`) on a synthetic room's prior map, with a driver in this process publishing
//!   `/clock`, IMU, joint states, camera info and depth of a robot standing at (0, 0); rclpy
//!   watches its outputs and sends `/goal_pose`. Prints `ready`, then the node's report at the end.
//!
//! The samples here and in `scripts/ros2/rclpy_check.py` must stay identical.

use std::time::{Duration, Instant};

#[path = "../tests/common/mod.rs"]
mod common;

use quadwheel_ros2::cdr;
use quadwheel_ros2::msgs::*;
use quadwheel_ros2::node::{advertise, make_node, reliable_qos, subscribe};
use quadwheel_ros2::NodeParams;
use ros2_client::qos::Durability;
use ros2_client::{Node, Publisher, Subscription};

fn header(frame: &str) -> Header {
    Header::new(
        Time {
            sec: 1_700_000_000,
            nanosec: 250_000_000,
        },
        frame,
    )
}

fn pose() -> Pose {
    Pose {
        position: Point {
            x: 1.5,
            y: -2.0,
            z: 0.25,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.38268343236508984,
            w: 0.9238795325112867,
        },
    }
}

fn twist() -> Twist {
    Twist {
        linear: Vector3::new(0.5, -0.1, 0.0),
        angular: Vector3::new(0.0, 0.0, 0.3),
    }
}

fn seq36() -> [f64; 36] {
    std::array::from_fn(|i| i as f64 * 0.01)
}

struct Samples {
    string: StringMsg,
    clock: Clock,
    header: Header,
    image: Image,
    camera_info: CameraInfo,
    imu: Imu,
    joint_state: JointState,
    twist: Twist,
    pose_stamped: PoseStamped,
    transform_stamped: TransformStamped,
    tf: TfMessage,
    odometry: Odometry,
    occupancy_grid: OccupancyGrid,
    path: Path,
}

fn samples() -> Samples {
    let ts = TransformStamped {
        header: header("map"),
        child_frame_id: "odom".into(),
        transform: Transform {
            translation: Vector3::new(0.1, 0.2, 0.0),
            rotation: pose().orientation,
        },
    };
    Samples {
        string: StringMsg {
            data: "NAVIGATE".into(),
        },
        clock: Clock {
            clock: Time {
                sec: 42,
                nanosec: 5_000_000,
            },
        },
        header: header("base_link"),
        image: Image {
            header: header("camera_depth_optical_frame"),
            height: 3,
            width: 4,
            encoding: "16UC1".into(),
            is_bigendian: 0,
            step: 8,
            data: (0..24u8).map(|i| i.wrapping_mul(37)).collect(),
        },
        camera_info: CameraInfo {
            header: header("camera_depth_optical_frame"),
            height: 480,
            width: 848,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.05],
            k: [421.5, 0.0, 424.25, 0.0, 421.5, 240.75, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                421.5, 0.0, 424.25, 0.0, 0.0, 421.5, 240.75, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest {
                x_offset: 0,
                y_offset: 0,
                height: 0,
                width: 0,
                do_rectify: false,
            },
        },
        imu: Imu {
            header: header("imu_link"),
            orientation: pose().orientation,
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: Vector3::new(0.01, -0.02, 0.03),
            angular_velocity_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4],
            linear_acceleration: Vector3::new(0.1, 0.0, 9.81),
            linear_acceleration_covariance: [1e-2, 0.0, 0.0, 0.0, 1e-2, 0.0, 0.0, 0.0, 1e-2],
        },
        joint_state: JointState {
            header: header(""),
            name: quadwheel_robot::JOINT_NAMES
                .iter()
                .map(|s| s.to_string())
                .collect(),
            position: (0..16).map(|i| i as f64 * 0.1 - 0.8).collect(),
            velocity: (0..16).map(|i| i as f64 * -0.05).collect(),
            effort: vec![],
        },
        twist: twist(),
        pose_stamped: PoseStamped {
            header: header("map"),
            pose: pose(),
        },
        transform_stamped: ts.clone(),
        tf: TfMessage {
            transforms: vec![
                ts,
                TransformStamped {
                    header: header("odom"),
                    child_frame_id: "base_link".into(),
                    transform: Transform {
                        translation: Vector3::new(1.5, -2.0, 0.25),
                        rotation: Quaternion::IDENTITY,
                    },
                },
            ],
        },
        odometry: Odometry {
            header: header("odom"),
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: pose(),
                covariance: seq36(),
            },
            twist: TwistWithCovariance {
                twist: twist(),
                covariance: seq36(),
            },
        },
        occupancy_grid: OccupancyGrid {
            header: header("map"),
            info: MapMetaData {
                map_load_time: Time { sec: 3, nanosec: 4 },
                resolution: 0.05,
                width: 3,
                height: 2,
                origin: pose(),
            },
            data: vec![0, 50, 100, -1, 99, 1],
        },
        path: Path {
            header: header("map"),
            poses: (0..3)
                .map(|i| PoseStamped {
                    header: header("map"),
                    pose: Pose {
                        position: Point {
                            x: i as f64,
                            y: 0.5 * i as f64,
                            z: 0.0,
                        },
                        orientation: Quaternion::IDENTITY,
                    },
                })
                .collect(),
        },
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn golden_line<T: RosMessage>(m: &T) -> Result<(), cdr::CdrError> {
    println!("golden {} {}", T::ros_name(), hex(&cdr::to_bytes(m)?));
    Ok(())
}

fn golden() -> Result<(), cdr::CdrError> {
    let s = samples();
    golden_line(&s.string)?;
    golden_line(&s.clock)?;
    golden_line(&s.header)?;
    golden_line(&s.image)?;
    golden_line(&s.camera_info)?;
    golden_line(&s.imu)?;
    golden_line(&s.joint_state)?;
    golden_line(&s.twist)?;
    golden_line(&s.pose_stamped)?;
    golden_line(&s.transform_stamped)?;
    golden_line(&s.tf)?;
    golden_line(&s.odometry)?;
    golden_line(&s.occupancy_grid)?;
    golden_line(&s.path)?;
    Ok(())
}

fn decode_as<T: RosMessage>(sample: &T, bytes: &[u8]) -> String {
    match cdr::from_bytes::<T>(bytes) {
        Ok((m, _)) if &m == sample => "equal".into(),
        Ok((m, _)) => format!("differs: {m:?}"),
        Err(e) => format!("error: {e}"),
    }
}

fn decode(name: &str, hexstr: &str) -> Result<String, String> {
    let bytes = (0..hexstr.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(hexstr.get(i..i + 2).unwrap_or("zz"), 16))
        .collect::<Result<Vec<u8>, _>>()
        .map_err(|e| format!("bad hex: {e}"))?;
    let s = samples();
    let b = &bytes[..];
    Ok(match name {
        "std_msgs/msg/String" => decode_as(&s.string, b),
        "rosgraph_msgs/msg/Clock" => decode_as(&s.clock, b),
        "std_msgs/msg/Header" => decode_as(&s.header, b),
        "sensor_msgs/msg/Image" => decode_as(&s.image, b),
        "sensor_msgs/msg/CameraInfo" => decode_as(&s.camera_info, b),
        "sensor_msgs/msg/Imu" => decode_as(&s.imu, b),
        "sensor_msgs/msg/JointState" => decode_as(&s.joint_state, b),
        "geometry_msgs/msg/Twist" => decode_as(&s.twist, b),
        "geometry_msgs/msg/PoseStamped" => decode_as(&s.pose_stamped, b),
        "geometry_msgs/msg/TransformStamped" => decode_as(&s.transform_stamped, b),
        "tf2_msgs/msg/TFMessage" => decode_as(&s.tf, b),
        "nav_msgs/msg/Odometry" => decode_as(&s.odometry, b),
        "nav_msgs/msg/OccupancyGrid" => decode_as(&s.occupancy_grid, b),
        "nav_msgs/msg/Path" => decode_as(&s.path, b),
        other => return Err(format!("no sample of {other}")),
    })
}

/// One sample's publisher (to rclpy) and subscription (from rclpy).
struct Pair<T: RosMessage> {
    sample: T,
    tx: Publisher<T>,
    rx: Subscription<T>,
    seen: bool,
}

impl<T: RosMessage> Pair<T> {
    fn new(node: &mut Node, sample: T) -> Result<Self, quadwheel_ros2::NodeError> {
        let qos = || reliable_qos(10, Durability::Volatile);
        let tx = advertise::<T>(node, &format!("/qw_test/{}", T::NAME), qos())?;
        let rx = subscribe::<T>(node, &format!("/qw_test/from_py/{}", T::NAME), qos())?;
        Ok(Self {
            sample,
            tx,
            rx,
            seen: false,
        })
    }

    /// Publishes the sample and reads what came; true once something came.
    fn step(&mut self) -> bool {
        let _ = self.tx.publish(self.sample.clone());
        while let Ok(Some((m, _))) = self.rx.take() {
            if !self.seen {
                let verdict = if m == self.sample { "equal" } else { "differs" };
                println!("got {} {verdict}", T::ros_name());
                if m != self.sample {
                    eprintln!("{}: got {m:?}", T::ros_name());
                }
                self.seen = true;
            }
        }
        self.seen
    }
}

fn exchange(seconds: f64, domain: u16) -> Result<(), quadwheel_ros2::NodeError> {
    let params = NodeParams {
        domain_id: domain,
        node_name: "qw_interop".into(),
        ..NodeParams::default()
    };
    let (_ctx, mut node) = make_node(&params)?;
    let s = samples();
    let mut string = Pair::new(&mut node, s.string)?;
    let mut clock = Pair::new(&mut node, s.clock)?;
    let mut header = Pair::new(&mut node, s.header)?;
    let mut image = Pair::new(&mut node, s.image)?;
    let mut camera_info = Pair::new(&mut node, s.camera_info)?;
    let mut imu = Pair::new(&mut node, s.imu)?;
    let mut joint_state = Pair::new(&mut node, s.joint_state)?;
    let mut twist = Pair::new(&mut node, s.twist)?;
    let mut pose_stamped = Pair::new(&mut node, s.pose_stamped)?;
    let mut transform_stamped = Pair::new(&mut node, s.transform_stamped)?;
    let mut tf = Pair::new(&mut node, s.tf)?;
    let mut odometry = Pair::new(&mut node, s.odometry)?;
    let mut occupancy_grid = Pair::new(&mut node, s.occupancy_grid)?;
    let mut path = Pair::new(&mut node, s.path)?;
    println!("ready");
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        // `&` not `&&`: every pair publishes each round.
        let all = string.step()
            & clock.step()
            & header.step()
            & image.step()
            & camera_info.step()
            & imu.step()
            & joint_state.step()
            & twist.step()
            & pose_stamped.step()
            & transform_stamped.step()
            & tf.step()
            & odometry.step()
            & occupancy_grid.step()
            & path.step();
        let _ = all; // tf2_msgs has no rclpy wheel: keep publishing until the time is up.
        std::thread::sleep(Duration::from_millis(100));
    }
    println!("done");
    Ok(())
}

fn node(seconds: f64, domain: u16) -> Result<(), quadwheel_ros2::NodeError> {
    use quadwheel_ros2::{run_node_with, StopFlag};
    let params = NodeParams {
        domain_id: domain,
        use_sim_time: true,
        ..NodeParams::default()
    };
    let robot = quadwheel_robot::RobotConfig::default();
    let z = robot.nominal_base_height();
    let body_cam = params.stack.localizer.camera.body_cam();
    let map = common::prior_map(&body_cam, z);
    let stop = StopFlag::new();
    // The node runs the policies (the wheel tracker: no policy file needed) and publishes
    // /joint_commands.
    let policies = quadwheel_policy::Policies {
        tracker: quadwheel_policy::TrackerKind::Wheels(quadwheel_policy::WheelTracker::new(&robot)),
        recovery: None,
    };
    let report = std::thread::scope(|s| {
        let node = s.spawn(|| run_node_with(&params, &map, Some(policies), &stop));
        let drv_params = NodeParams {
            domain_id: domain,
            node_name: "qw_sim_driver".into(),
            ..NodeParams::default()
        };
        let (_ctx, mut drv) = make_node(&drv_params)?;
        let rel = || reliable_qos(10, Durability::Volatile);
        let clock = advertise::<Clock>(&mut drv, "/clock", rel())?;
        let info = advertise::<CameraInfo>(&mut drv, "/camera/depth/camera_info", rel())?;
        let imu = advertise::<Imu>(&mut drv, "/imu/data", rel())?;
        let joints = advertise::<JointState>(&mut drv, "/joint_states", rel())?;
        let depth = advertise::<Image>(&mut drv, "/camera/depth/image_rect_raw", rel())?;
        println!("ready");
        let body = common::body_pose(0.0, 0.0, 0.0, z);
        let t0 = Instant::now();
        let mut i = 0u64;
        while t0.elapsed().as_secs_f64() < seconds {
            i += 1;
            let t = i as f64 * 0.005;
            let _ = clock.publish(Clock {
                clock: common::stamp(t),
            });
            let _ = imu.publish(common::imu_msg(t));
            if i.is_multiple_of(4) {
                let _ = joints.publish(common::joints_msg(&robot, t));
            }
            if i.is_multiple_of(20) {
                let _ = info.publish(common::camera_info(&common::camera(), t));
                let _ = depth.publish(common::depth_msg(&body, &body_cam, t));
            }
            // Real time: the next 5 ms step at its wall time.
            let next = Duration::from_secs_f64(i as f64 * 0.005);
            std::thread::sleep(next.saturating_sub(t0.elapsed()));
        }
        stop.stop();
        node.join()
            .map_err(|_| quadwheel_ros2::NodeError::Ros("node thread panicked".into()))?
    })?;
    println!("report {report:?}");
    Ok(())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let result = match args.first().map(String::as_str) {
        Some("golden") => golden().map_err(|e| e.to_string()),
        Some("decode") => match (args.get(1), args.get(2)) {
            (Some(name), Some(hexstr)) => decode(name, hexstr).map(|v| println!("{v}")),
            _ => Err("usage: interop decode <package/msg/Type> <hex>".into()),
        },
        Some("exchange") => {
            let seconds = flag("--seconds")
                .and_then(|s| s.parse().ok())
                .unwrap_or(20.0);
            let domain = flag("--domain").and_then(|s| s.parse().ok()).unwrap_or(0);
            exchange(seconds, domain).map_err(|e| e.to_string())
        }
        Some("node") => {
            let seconds = flag("--seconds")
                .and_then(|s| s.parse().ok())
                .unwrap_or(20.0);
            let domain = flag("--domain").and_then(|s| s.parse().ok()).unwrap_or(0);
            node(seconds, domain).map_err(|e| e.to_string())
        }
        _ => Err(
            "usage: interop golden | decode <type> <hex> | exchange|node [--seconds S] \
                  [--domain D]"
                .into(),
        ),
    };
    if let Err(e) = result {
        eprintln!("interop: {e}");
        std::process::exit(1);
    }
}
