//! Shared test fixtures: a synthetic room, its prior map, and ROS messages of the robot in it.
#![allow(dead_code)]

#[macro_use]
pub mod dds;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use quadwheel_map::synthetic::{render_depth, Scene, SceneBox};
use quadwheel_map::{CameraIntrinsics, MapConfig, TsdfConfig, VoxelMap};
use quadwheel_robot::{RobotConfig, JOINT_NAMES};
use quadwheel_ros2::convert::quaternion_msg;
use quadwheel_ros2::msgs::{
    CameraInfo, Header, Image, Imu, JointState, Point, Pose, PoseStamped, Time, Vector3,
};

/// Room interior x in [-1, 5], y in [-2, 2], walls 1.5 m, a box at (2, 0) and a pillar.
pub const ROOM: [f64; 4] = [-1.0, -2.0, 5.0, 2.0];

pub fn scene() -> Scene {
    let (h, t) = (1.5, 0.1);
    let [x0, y0, x1, y1] = ROOM;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (lx, ly) = (x1 - x0, y1 - y0);
    Scene {
        floor_z: Some(0.0),
        boxes: vec![
            SceneBox::new([x0 - t / 2.0, cy, h / 2.0], [t, ly + 2.0 * t, h]),
            SceneBox::new([x1 + t / 2.0, cy, h / 2.0], [t, ly + 2.0 * t, h]),
            SceneBox::new([cx, y0 - t / 2.0, h / 2.0], [lx, t, h]),
            SceneBox::new([cx, y1 + t / 2.0, h / 2.0], [lx, t, h]),
            SceneBox::new([2.0, 0.0, 0.4], [0.6, 0.6, 0.8]),
            SceneBox::new([0.5, 1.5, 0.75], [0.3, 0.3, 1.5]),
            SceneBox::yawed([3.5, -1.4, 0.3], [0.6, 0.4, 0.6], 0.4),
        ],
    }
}

pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(96, 72, 87f64.to_radians())
}

pub fn body_pose(x: f64, y: f64, yaw: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// A prior map surveyed from a coarse grid, 8 headings each.
pub fn prior_map(body_cam: &Isometry3<f64>, z: f64) -> VoxelMap {
    let scene = scene();
    let mut map = VoxelMap::new(MapConfig {
        tsdf: TsdfConfig {
            free_space_carving: 5.0,
            ..TsdfConfig::default()
        },
        ..MapConfig::default()
    });
    for &(x, y) in &[
        (0.0, 0.0),
        (0.0, -1.2),
        (1.0, 1.0),
        (3.0, 0.8),
        (3.0, -0.6),
        (4.3, 0.0),
        (1.0, -1.2),
    ] {
        for k in 0..8 {
            let yaw = std::f64::consts::TAU * k as f64 / 8.0;
            let cam = body_pose(x, y, yaw, z) * body_cam;
            let mut img = render_depth(&scene, &camera(), &cam);
            for d in img.depth.iter_mut() {
                if *d > 6.0 {
                    *d = 0.0;
                }
            }
            map.integrate(&img, &cam);
        }
    }
    map.update_esdf();
    map
}

pub fn stamp(t: f64) -> Time {
    Time::from_secs_f64(t).expect("finite")
}

pub fn camera_info(k: &CameraIntrinsics, t: f64) -> CameraInfo {
    CameraInfo {
        header: Header::new(stamp(t), "camera_depth_optical_frame"),
        width: k.width as u32,
        height: k.height as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..CameraInfo::default()
    }
}

/// A 16UC1 depth image (mm) of the scene from the body at `body` with the camera at `body_cam`.
pub fn depth_msg(body: &Isometry3<f64>, body_cam: &Isometry3<f64>, t: f64) -> Image {
    let k = camera();
    let img = render_depth(&scene(), &k, &(body * body_cam));
    let data: Vec<u8> = img
        .depth
        .iter()
        .map(|&d| {
            if d.is_finite() && d < 6.0 {
                (d * 1000.0).round() as u16
            } else {
                0
            }
        })
        .flat_map(u16::to_le_bytes)
        .collect();
    Image {
        header: Header::new(stamp(t), "camera_depth_optical_frame"),
        height: k.height as u32,
        width: k.width as u32,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: (k.width * 2) as u32,
        data,
    }
}

/// An IMU sample of a robot standing still, level.
pub fn imu_msg(t: f64) -> Imu {
    Imu {
        header: Header::new(stamp(t), "imu_link"),
        angular_velocity: Vector3::new(0.0, 0.0, 0.0),
        linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
        orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..Imu::default()
    }
}

/// Joint states at the robot's default posture, wheels still, in reverse order.
pub fn joints_msg(robot: &RobotConfig, t: f64) -> JointState {
    let q = robot.default_joint_pos();
    let idx: Vec<usize> = (0..JOINT_NAMES.len()).rev().collect();
    JointState {
        header: Header::new(stamp(t), ""),
        name: idx.iter().map(|&i| JOINT_NAMES[i].to_string()).collect(),
        position: idx.iter().map(|&i| q[i]).collect(),
        velocity: vec![0.0; idx.len()],
        effort: vec![],
    }
}

pub fn goal_msg(x: f64, y: f64, yaw: f64, frame: &str) -> PoseStamped {
    PoseStamped {
        header: Header::new(Time::default(), frame),
        pose: Pose {
            position: Point { x, y, z: 0.0 },
            orientation: quaternion_msg(&UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
        },
    }
}
