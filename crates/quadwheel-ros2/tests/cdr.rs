//! CDR round trips of every message through the encoder and decoder ros2-client uses (RustDDS's
//! `CDRSerializerAdapter`, little endian), and byte layouts checked by hand against the CDR rules
//! rclcpp/rclpy follow (XCDR1: primitives aligned to their size from the payload start, strings
//! with a length counting the NUL, fixed arrays without a length).

use quadwheel_ros2::cdr::{from_bytes, to_bytes};
use quadwheel_ros2::msgs::*;

fn roundtrip<T: RosMessage + PartialEq + std::fmt::Debug>(v: &T) -> Vec<u8> {
    let bytes = to_bytes(v).expect("encode");
    let (back, used): (T, usize) = from_bytes(&bytes).expect("decode");
    assert_eq!(&back, v, "{} round trip", T::ros_name());
    assert_eq!(used, bytes.len(), "{} consumed all bytes", T::ros_name());
    bytes
}

fn header(frame: &str) -> Header {
    Header::new(
        Time {
            sec: 1_760_000_000,
            nanosec: 123_456_789,
        },
        frame,
    )
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

#[test]
fn time_layout() {
    let b = roundtrip(&Time { sec: 1, nanosec: 2 });
    assert_eq!(b, [1, 0, 0, 0, 2, 0, 0, 0]);
    roundtrip(&Time {
        sec: -5,
        nanosec: 999_999_999,
    });
}

#[test]
fn string_layout_counts_the_nul() {
    let b = roundtrip(&StringMsg { data: "hi".into() });
    assert_eq!(b, [3, 0, 0, 0, b'h', b'i', 0]);
    let b = roundtrip(&StringMsg::default());
    assert_eq!(b, [1, 0, 0, 0, 0]);
    roundtrip(&StringMsg {
        data: "NAVIGATE".into(),
    });
}

#[test]
fn header_and_clock() {
    let b = roundtrip(&header("ab"));
    assert_eq!(b.len(), 8 + 4 + 3);
    assert_eq!(u32_at(&b, 8), 3);
    roundtrip(&Clock {
        clock: Time {
            sec: 12,
            nanosec: 5,
        },
    });
}

#[test]
fn geometry_layouts() {
    let t = Twist {
        linear: Vector3::new(0.5, -0.1, 0.0),
        angular: Vector3::new(0.0, 0.0, 0.3),
    };
    let b = roundtrip(&t);
    assert_eq!(b.len(), 48);
    assert_eq!(f64_at(&b, 0), 0.5);
    assert_eq!(f64_at(&b, 40), 0.3);
    roundtrip(&Point {
        x: 1.0,
        y: 2.0,
        z: 3.0,
    });
    roundtrip(&Quaternion {
        x: 0.1,
        y: 0.2,
        z: 0.3,
        w: 0.9,
    });
    // A header of 15 bytes, then one byte of padding so the first double sits at 16.
    let ps = PoseStamped {
        header: header("ab"),
        pose: Pose {
            position: Point {
                x: 4.0,
                y: 5.0,
                z: 6.0,
            },
            orientation: Quaternion::IDENTITY,
        },
    };
    let b = roundtrip(&ps);
    assert_eq!(b.len(), 16 + 7 * 8);
    assert_eq!(b[15], 0);
    assert_eq!(f64_at(&b, 16), 4.0);
    assert_eq!(f64_at(&b, 16 + 6 * 8), 1.0);
    let ts = TransformStamped {
        header: header("map"),
        child_frame_id: "odom".into(),
        transform: Transform {
            translation: Vector3::new(1.0, 2.0, 3.0),
            rotation: Quaternion::IDENTITY,
        },
    };
    roundtrip(&ts);
    let tf = TfMessage {
        transforms: vec![
            ts.clone(),
            TransformStamped {
                child_frame_id: "base_link".into(),
                ..ts
            },
        ],
    };
    let b = roundtrip(&tf);
    assert_eq!(u32_at(&b, 0), 2, "sequence count first");
    roundtrip(&TfMessage::default());
}

#[test]
fn covariance_arrays_have_no_length() {
    let mut pc = PoseWithCovariance::default();
    for (i, c) in pc.covariance.iter_mut().enumerate() {
        *c = i as f64;
    }
    let b = roundtrip(&pc);
    assert_eq!(b.len(), 7 * 8 + 36 * 8);
    assert_eq!(f64_at(&b, 56 + 35 * 8), 35.0);
    let mut tc = TwistWithCovariance::default();
    tc.covariance[7] = 0.5;
    let b = roundtrip(&tc);
    assert_eq!(b.len(), 6 * 8 + 36 * 8);
}

#[test]
fn image_layout() {
    let img = Image {
        header: header("ab"),
        height: 2,
        width: 3,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 6,
        data: (0..12).collect(),
    };
    let b = roundtrip(&img);
    assert_eq!(u32_at(&b, 16), 2, "height after one byte of padding");
    assert_eq!(u32_at(&b, 20), 3);
    assert_eq!(u32_at(&b, 24), 6, "encoding length with its NUL");
    assert_eq!(&b[28..34], b"16UC1\0");
    assert_eq!(b[34], 0, "is_bigendian");
    assert_eq!(u32_at(&b, 36), 6, "step after padding to 4");
    assert_eq!(u32_at(&b, 40), 12, "data count");
    assert_eq!(&b[44..], &(0..12).collect::<Vec<u8>>()[..]);
    // A realistic frame (848 x 480 16UC1) goes through as one block.
    let big = Image {
        header: header("camera_depth_optical_frame"),
        height: 480,
        width: 848,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: 848 * 2,
        data: (0..848 * 480 * 2).map(|i| (i % 251) as u8).collect(),
    };
    roundtrip(&big);
}

#[test]
fn camera_info_layout() {
    let ci = CameraInfo {
        header: header("c"),
        height: 480,
        width: 848,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, 0.2, 0.0, 0.0, 0.3],
        k: [420.0, 0.0, 424.0, 0.0, 421.0, 240.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            420.0, 0.0, 424.0, 0.0, 0.0, 421.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 2,
            height: 3,
            width: 4,
            do_rectify: true,
        },
    };
    let b = roundtrip(&ci);
    // header 14 -> height at 16, width 20, model at 24 (10 bytes) -> d count at 40, doubles from
    // 48 (5), k at 88, r at 160, p at 232, binning 328/332, roi 336..352, do_rectify at 352.
    assert_eq!(u32_at(&b, 16), 480);
    assert_eq!(u32_at(&b, 40), 5);
    assert_eq!(f64_at(&b, 48), 0.1);
    assert_eq!(f64_at(&b, 88), 420.0);
    assert_eq!(f64_at(&b, 88 + 2 * 8), 424.0);
    assert_eq!(f64_at(&b, 160), 1.0);
    assert_eq!(f64_at(&b, 232 + 5 * 8), 421.0);
    assert_eq!(u32_at(&b, 336), 1);
    assert_eq!(b[352], 1);
    assert_eq!(b.len(), 353);
}

#[test]
fn imu_and_joint_state() {
    let imu = Imu {
        header: header("imu_link"),
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.1,
            w: 0.99,
        },
        orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        angular_velocity: Vector3::new(0.01, 0.02, 0.03),
        angular_velocity_covariance: [1e-4; 9],
        linear_acceleration: Vector3::new(0.1, 0.0, 9.81),
        linear_acceleration_covariance: [1e-2; 9],
    };
    let b = roundtrip(&imu);
    // header 8 + 4 + 9 = 21 -> doubles from 24: 4 + 9 + 3 + 9 + 3 + 9 = 37 of them.
    assert_eq!(b.len(), 24 + 37 * 8);
    assert_eq!(f64_at(&b, 24 + 3 * 8), 0.99);
    let js = JointState {
        header: header(""),
        name: vec!["FL_hip_abduction".into(), "FL_knee".into()],
        position: vec![0.1, -1.4],
        velocity: vec![0.0, 0.5],
        effort: vec![],
    };
    let b = roundtrip(&js);
    assert_eq!(u32_at(&b, 13 + 3), 2, "name count after padding to 4");
    roundtrip(&JointState::default());
}

#[test]
fn nav_msgs() {
    let odom = Odometry {
        header: header("odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: 1.0,
                    y: 2.0,
                    z: 0.3,
                },
                orientation: Quaternion::IDENTITY,
            },
            covariance: [0.01; 36],
        },
        twist: TwistWithCovariance::default(),
    };
    roundtrip(&odom);
    let grid = OccupancyGrid {
        header: header("map"),
        info: MapMetaData {
            map_load_time: Time { sec: 3, nanosec: 4 },
            resolution: 0.05,
            width: 3,
            height: 2,
            origin: Pose {
                position: Point {
                    x: -1.0,
                    y: 2.0,
                    z: 0.0,
                },
                orientation: Quaternion::IDENTITY,
            },
        },
        data: vec![0, 50, 100, -1, 99, 1],
    };
    let b = roundtrip(&grid);
    assert_eq!(&b[b.len() - 6..], &[0, 50, 100, 255, 99, 1]);
    assert_eq!(u32_at(&b, b.len() - 10), 6, "int8[] count");
    roundtrip(&MapMetaData::default());
    let path = Path {
        header: header("map"),
        poses: vec![
            PoseStamped {
                header: header("map"),
                pose: Pose::default(),
            };
            3
        ],
    };
    roundtrip(&path);
    roundtrip(&Path::default());
}
