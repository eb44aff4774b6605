//! Pure conversions between the ROS 2 messages ([`crate::msgs`]) and the onboard stack's types:
//! no DDS, no clock, every refusal naming the message and the field.
//!
//! In: depth images (`16UC1` in mm as a RealSense gives, `32FC1` in m) with their `CameraInfo`,
//! IMU samples, joint states by the project's joint names (any order), a goal pose.
//! Out: the velocity command, odometry, the `/tf` transforms (REP-105), the plan and the costmap as
//! an occupancy grid (NAV2's cost translation).
//!
//! ## Frames (REP-105) and the choice made here
//! The stack has one pose estimate, `T_map_base` (the localizer fuses depth against the prior map
//! with IMU and leg-wheel odometry); it keeps no separate, continuous odometry frame. The node
//! therefore publishes `map -> odom` as the identity and `odom -> base_link` as the estimate, and
//! `/odom` (`nav_msgs/Odometry`, pose in `odom`, twist in `base_link`) with that same estimate.
//! Consequence: `odom` is not continuous in the REP-105 sense, it jumps with each localization
//! correction (a few cm in tracking, more at a relocalisation). A consumer that needs a smooth
//! `odom` (a local controller of its own, robot_localization) should wait for the follow-up: the
//! leg-wheel odometry integrated into a continuous `odom -> base_link` and `map -> odom` published
//! as the correction `T_map_base * T_odom_base^-1`. [`tf_message`] takes `T_map_odom` as an
//! argument so that change does not touch this module's callers' shape.

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3 as NVector3};
use quadwheel_map::costmap::{INSCRIBED, LETHAL, UNKNOWN};
use quadwheel_map::{CameraIntrinsics, Costmap2D, DepthImage, ImuSample};
use quadwheel_nav::{JointStates, Mode, Pose2D, Twist as NavTwist};
use quadwheel_robot::{NUM_JOINTS, NUM_LEG_JOINTS};

use crate::msgs::{
    CameraInfo, Header, Image, Imu, JointState, MapMetaData, OccupancyGrid, Odometry, Path, Point,
    Pose, PoseStamped, PoseWithCovariance, Quaternion, StringMsg, TfMessage, Time, Transform,
    TransformStamped, Twist, TwistWithCovariance, Vector3,
};

/// A message the node cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// A field's value is out of what the conversion takes.
    #[error("{message}: field `{field}`: {reason}")]
    Field {
        /// The ROS type (`sensor_msgs/Image`).
        message: &'static str,
        /// The field (`encoding`, `k[0]`, `position[FL_knee]`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A joint state lacks some of the project's joints.
    #[error("sensor_msgs/JointState: field `name`: missing the joints {}", .missing.join(", "))]
    MissingJoints {
        /// The project's joint names that were not in the message.
        missing: Vec<String>,
    },
}

fn field(
    message: &'static str,
    field: impl Into<String>,
    reason: impl Into<String>,
) -> ConvertError {
    ConvertError::Field {
        message,
        field: field.into(),
        reason: reason.into(),
    }
}

/// A header's stamp in seconds.
pub fn stamp_secs(h: &Header) -> f64 {
    h.stamp.as_secs_f64()
}

// ---------------------------------------------------------------------------------------------
// In: camera

const CAMERA_INFO: &str = "sensor_msgs/CameraInfo";
const IMAGE: &str = "sensor_msgs/Image";

/// The intrinsics of a `CameraInfo` (the `k` matrix; pixel centres at integer coordinates, as in
/// ROS's camera model). The image is taken as rectified (`image_rect_raw`): `d` is not applied.
/// Refused: a zero size, a non-finite or non-positive focal length, a skewed `k`, binning or a
/// region of interest smaller than the image.
pub fn camera_intrinsics(ci: &CameraInfo) -> Result<CameraIntrinsics, ConvertError> {
    if ci.width == 0 {
        return Err(field(CAMERA_INFO, "width", "is 0"));
    }
    if ci.height == 0 {
        return Err(field(CAMERA_INFO, "height", "is 0"));
    }
    for (i, v) in ci.k.iter().enumerate() {
        if !v.is_finite() {
            return Err(field(
                CAMERA_INFO,
                format!("k[{i}]"),
                format!("{v} is not finite"),
            ));
        }
    }
    let (fx, fy, cx, cy) = (ci.k[0], ci.k[4], ci.k[2], ci.k[5]);
    if fx <= 0.0 {
        return Err(field(
            CAMERA_INFO,
            "k[0]",
            format!("fx = {fx} is not positive"),
        ));
    }
    if fy <= 0.0 {
        return Err(field(
            CAMERA_INFO,
            "k[4]",
            format!("fy = {fy} is not positive"),
        ));
    }
    if ci.k[1].abs() > 1e-9 * fx {
        return Err(field(
            CAMERA_INFO,
            "k[1]",
            format!("skew {} is not supported", ci.k[1]),
        ));
    }
    if ci.binning_x > 1 {
        return Err(field(
            CAMERA_INFO,
            "binning_x",
            format!(
                "{} is not supported (send full-resolution intrinsics)",
                ci.binning_x
            ),
        ));
    }
    if ci.binning_y > 1 {
        return Err(field(
            CAMERA_INFO,
            "binning_y",
            format!(
                "{} is not supported (send full-resolution intrinsics)",
                ci.binning_y
            ),
        ));
    }
    let roi = &ci.roi;
    let full_roi = (roi.width == 0 && roi.height == 0)
        || (roi.x_offset == 0
            && roi.y_offset == 0
            && roi.width == ci.width
            && roi.height == ci.height);
    if !full_roi {
        return Err(field(
            CAMERA_INFO,
            "roi",
            format!(
                "a region of interest ({}x{} at {}, {}) is not supported",
                roi.width, roi.height, roi.x_offset, roi.y_offset
            ),
        ));
    }
    Ok(CameraIntrinsics {
        width: ci.width as usize,
        height: ci.height as usize,
        fx,
        fy,
        cx,
        cy,
    })
}

/// A depth frame: `16UC1` (mm; 0 = no return) or `32FC1` (m; 0 or non-finite = no return), either
/// byte order, rows of `step` bytes (padding allowed). `intrinsics` (from the camera info) must
/// have the image's size. `stamp` is the frame's time on the stack's clock (s).
pub fn depth_image(
    img: &Image,
    intrinsics: &CameraIntrinsics,
    stamp: f64,
) -> Result<DepthImage, ConvertError> {
    let bpp = match img.encoding.as_str() {
        "16UC1" => 2usize,
        "32FC1" => 4usize,
        other => {
            return Err(field(
                IMAGE,
                "encoding",
                format!("`{other}` is not a depth encoding (16UC1 in mm, 32FC1 in m)"),
            ))
        }
    };
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 {
        return Err(field(
            IMAGE,
            if w == 0 { "width" } else { "height" },
            "is 0",
        ));
    }
    if w != intrinsics.width {
        return Err(field(
            IMAGE,
            "width",
            format!("{w} is not the camera info's width {}", intrinsics.width),
        ));
    }
    if h != intrinsics.height {
        return Err(field(
            IMAGE,
            "height",
            format!("{h} is not the camera info's height {}", intrinsics.height),
        ));
    }
    if img.is_bigendian > 1 {
        return Err(field(
            IMAGE,
            "is_bigendian",
            format!("{} is neither 0 nor 1", img.is_bigendian),
        ));
    }
    let step = img.step as usize;
    let row = w * bpp;
    if step < row {
        return Err(field(
            IMAGE,
            "step",
            format!("{step} bytes is less than width x {bpp} bytes = {row}"),
        ));
    }
    let need = step
        .checked_mul(h)
        .ok_or_else(|| field(IMAGE, "step", "step x height overflows"))?;
    if img.data.len() != need {
        return Err(field(
            IMAGE,
            "data",
            format!("{} bytes, not step x height = {need}", img.data.len()),
        ));
    }
    let big = img.is_bigendian == 1;
    let mut depth = Vec::with_capacity(w * h);
    for r in 0..h {
        let line = &img.data[r * step..r * step + row];
        if bpp == 2 {
            depth.extend(line.chunks_exact(2).map(|b| {
                let mm = if big {
                    u16::from_be_bytes([b[0], b[1]])
                } else {
                    u16::from_le_bytes([b[0], b[1]])
                };
                f32::from(mm) * 1e-3
            }));
        } else {
            depth.extend(line.chunks_exact(4).map(|b| {
                let a = [b[0], b[1], b[2], b[3]];
                if big {
                    f32::from_be_bytes(a)
                } else {
                    f32::from_le_bytes(a)
                }
            }));
        }
    }
    Ok(DepthImage {
        intrinsics: *intrinsics,
        depth,
        stamp,
    })
}

// ---------------------------------------------------------------------------------------------
// In: IMU, joints, goal

const IMU: &str = "sensor_msgs/Imu";

fn finite3(message: &'static str, name: &str, v: &Vector3) -> Result<[f64; 3], ConvertError> {
    for (axis, x) in [("x", v.x), ("y", v.y), ("z", v.z)] {
        if !x.is_finite() {
            return Err(field(
                message,
                format!("{name}.{axis}"),
                format!("{x} is not finite"),
            ));
        }
    }
    Ok([v.x, v.y, v.z])
}

/// An IMU sample (gyro and specific force; `+g` on z at rest upright, as `sensor_msgs/Imu`
/// reports it) in the body frame: `body_imu` rotates the IMU's axes into the body's (`None`: the
/// IMU is mounted along the body's axes). The orientation is not used (the stack has its own tilt
/// filter). Refused: non-finite values, or a covariance saying the field is not given (-1).
pub fn imu_sample(
    imu: &Imu,
    body_imu: Option<&UnitQuaternion<f64>>,
    stamp: f64,
) -> Result<ImuSample, ConvertError> {
    if imu.angular_velocity_covariance[0] == -1.0 {
        return Err(field(
            IMU,
            "angular_velocity_covariance[0]",
            "-1: the IMU gives no angular velocity",
        ));
    }
    if imu.linear_acceleration_covariance[0] == -1.0 {
        return Err(field(
            IMU,
            "linear_acceleration_covariance[0]",
            "-1: the IMU gives no linear acceleration",
        ));
    }
    let mut gyro = finite3(IMU, "angular_velocity", &imu.angular_velocity)?;
    let mut accel = finite3(IMU, "linear_acceleration", &imu.linear_acceleration)?;
    if let Some(r) = body_imu {
        let g = r * NVector3::from(gyro);
        let a = r * NVector3::from(accel);
        gyro = [g.x, g.y, g.z];
        accel = [a.x, a.y, a.z];
    }
    Ok(ImuSample { stamp, gyro, accel })
}

const JOINT_STATE: &str = "sensor_msgs/JointState";

/// The joint states in the project's order, looked up by `names` (the project's
/// [`quadwheel_robot::JOINT_NAMES`]) in any order; other joints in the message are ignored.
/// `position` and `velocity` must be as long as `name` (`effort` is not used). Refused: a missing
/// joint (all of them named), a joint named twice, a non-finite value.
pub fn joint_states(
    js: &JointState,
    names: &[&str; NUM_JOINTS],
    stamp: f64,
) -> Result<JointStates, ConvertError> {
    let n = js.name.len();
    if js.position.len() != n {
        return Err(field(
            JOINT_STATE,
            "position",
            format!("{} values for {n} names", js.position.len()),
        ));
    }
    if js.velocity.len() != n {
        return Err(field(
            JOINT_STATE,
            "velocity",
            format!(
                "{} values for {n} names (the stack needs joint velocities)",
                js.velocity.len()
            ),
        ));
    }
    let mut position = [0.0; NUM_JOINTS];
    let mut velocity = [0.0; NUM_JOINTS];
    let mut missing = Vec::new();
    for (j, want) in names.iter().enumerate() {
        let mut found = js
            .name
            .iter()
            .enumerate()
            .filter(|(_, s)| s.as_str() == *want);
        let Some((i, _)) = found.next() else {
            missing.push((*want).to_string());
            continue;
        };
        if found.next().is_some() {
            return Err(field(
                JOINT_STATE,
                "name",
                format!("`{want}` is named twice"),
            ));
        }
        let (p, v) = (js.position[i], js.velocity[i]);
        if !p.is_finite() {
            return Err(field(
                JOINT_STATE,
                format!("position[{want}]"),
                format!("{p} is not finite"),
            ));
        }
        if !v.is_finite() {
            return Err(field(
                JOINT_STATE,
                format!("velocity[{want}]"),
                format!("{v} is not finite"),
            ));
        }
        position[j] = p;
        velocity[j] = v;
    }
    if !missing.is_empty() {
        return Err(ConvertError::MissingJoints { missing });
    }
    Ok(JointStates {
        stamp,
        position,
        velocity,
        wheel_contact: None,
    })
}

const POSE_STAMPED: &str = "geometry_msgs/PoseStamped";

/// The yaw of a quaternion (normalised first); `None` for a zero or non-finite one.
pub fn quaternion_yaw(q: &Quaternion) -> Option<f64> {
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !n.is_finite() || n < 1e-9 {
        return None;
    }
    let (x, y, z, w) = (q.x / n, q.y / n, q.z / n, q.w / n);
    Some((2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)))
}

/// A goal (`/goal_pose`, as RViz's "2D Goal Pose" sends it) in the map frame: its x, y and yaw.
/// Refused: a frame other than `map_frame` (the node does no tf lookups), a non-finite position,
/// a zero quaternion.
pub fn goal_pose(ps: &PoseStamped, map_frame: &str) -> Result<Pose2D, ConvertError> {
    if ps.header.frame_id != map_frame {
        return Err(field(
            POSE_STAMPED,
            "header.frame_id",
            format!(
                "`{}` is not the map frame `{map_frame}`",
                ps.header.frame_id
            ),
        ));
    }
    let p = &ps.pose.position;
    for (axis, v) in [("x", p.x), ("y", p.y), ("z", p.z)] {
        if !v.is_finite() {
            return Err(field(
                POSE_STAMPED,
                format!("pose.position.{axis}"),
                format!("{v} is not finite"),
            ));
        }
    }
    let yaw = quaternion_yaw(&ps.pose.orientation)
        .ok_or_else(|| field(POSE_STAMPED, "pose.orientation", "is zero or not finite"))?;
    Ok(Pose2D::new(p.x, p.y, yaw))
}

// ---------------------------------------------------------------------------------------------
// Out

/// `geometry_msgs/Twist` of the stack's body-frame command (vx, vy, wz).
/// `/joint_commands`: the 16 joints by the project's names; legs carry their position target
/// (rad) with velocity NaN, wheels their velocity target (rad/s) with position NaN (NaN: not
/// commanded, as `sensor_msgs/JointState` leaves a field it does not fill). A wheel hold (the
/// parking brake) is a wheel position target with velocity NaN.
pub fn joint_command_msg(
    stamp: Time,
    targets: &quadwheel_policy::JointTargets,
    names: &[&str; NUM_JOINTS],
) -> JointState {
    let mut position = vec![f64::NAN; NUM_JOINTS];
    let mut velocity = vec![f64::NAN; NUM_JOINTS];
    position[..NUM_LEG_JOINTS].copy_from_slice(&targets.leg_pos);
    match targets.wheel_hold {
        Some(hold) => position[NUM_LEG_JOINTS..].copy_from_slice(&hold),
        None => velocity[NUM_LEG_JOINTS..].copy_from_slice(&targets.wheel_vel),
    }
    JointState {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        name: names.iter().map(|n| n.to_string()).collect(),
        position,
        velocity,
        effort: Vec::new(),
    }
}

pub fn twist_msg(t: &NavTwist) -> Twist {
    Twist {
        linear: Vector3::new(t.vx, t.vy, 0.0),
        angular: Vector3::new(0.0, 0.0, t.wz),
    }
}

/// A quaternion message of a rotation.
pub fn quaternion_msg(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// A pose message of an isometry.
pub fn pose_msg(iso: &Isometry3<f64>) -> Pose {
    let t = &iso.translation.vector;
    Pose {
        position: Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: quaternion_msg(&iso.rotation),
    }
}

/// A transform message of an isometry.
pub fn transform_msg(iso: &Isometry3<f64>) -> Transform {
    let t = &iso.translation.vector;
    Transform {
        translation: Vector3::new(t.x, t.y, t.z),
        rotation: quaternion_msg(&iso.rotation),
    }
}

/// The ROS pose covariance (x, y, z, then rotations about the parent frame's axes) of the
/// localizer's covariance over `[dp world, dtheta body]` at `rotation` (the body's attitude).
pub fn pose_covariance(cov: &Matrix6<f64>, rotation: &UnitQuaternion<f64>) -> [f64; 36] {
    let r: Matrix3<f64> = *rotation.to_rotation_matrix().matrix();
    let mut j = Matrix6::<f64>::identity();
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    let c = j * cov * j.transpose();
    let mut out = [0.0; 36];
    for (i, o) in out.iter_mut().enumerate() {
        *o = c[(i / 6, i % 6)];
    }
    out
}

/// Frame ids the outputs use.
#[derive(Debug, Clone, Copy)]
pub struct Frames<'a> {
    /// The map (the prior map's frame; goals come in it).
    pub map: &'a str,
    /// The odometry frame.
    pub odom: &'a str,
    /// The body.
    pub base_link: &'a str,
}

/// `/odom`: the estimate `T_odom_base` (with `map -> odom` the identity, the map pose; see the
/// module documentation) and the body-frame velocity, with the pose covariance when known
/// ([`pose_covariance`]; zeros otherwise) and a zero twist covariance (not estimated).
pub fn odometry_msg(
    stamp: Time,
    odom_base: &Isometry3<f64>,
    velocity: &NavTwist,
    pose_covariance: Option<[f64; 36]>,
    frames: &Frames,
) -> Odometry {
    Odometry {
        header: Header::new(stamp, frames.odom),
        child_frame_id: frames.base_link.to_string(),
        pose: PoseWithCovariance {
            pose: pose_msg(odom_base),
            covariance: pose_covariance.unwrap_or([0.0; 36]),
        },
        twist: TwistWithCovariance {
            twist: twist_msg(velocity),
            covariance: [0.0; 36],
        },
    }
}

/// `/tf`: `map -> odom` (`map_odom`; the identity today) and `odom -> base_link` such that their
/// product is the estimate `map_base`.
pub fn tf_message(
    stamp: Time,
    map_base: &Isometry3<f64>,
    map_odom: &Isometry3<f64>,
    frames: &Frames,
) -> TfMessage {
    let odom_base = map_odom.inverse() * map_base;
    TfMessage {
        transforms: vec![
            TransformStamped {
                header: Header::new(stamp, frames.map),
                child_frame_id: frames.odom.to_string(),
                transform: transform_msg(map_odom),
            },
            TransformStamped {
                header: Header::new(stamp, frames.odom),
                child_frame_id: frames.base_link.to_string(),
                transform: transform_msg(&odom_base),
            },
        ],
    }
}

/// The identity isometry (`map -> odom` today).
pub fn identity() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::identity())
}

/// `/plan`: the planner's waypoints (x, y) at height 0 in `frame`, each facing the next one (the
/// last one facing as the one before it).
pub fn path_msg(stamp: Time, plan: &[(f64, f64)], frame: &str) -> Path {
    let n = plan.len();
    let mut yaw = 0.0;
    let poses = (0..n)
        .map(|i| {
            if i + 1 < n {
                let (dx, dy) = (plan[i + 1].0 - plan[i].0, plan[i + 1].1 - plan[i].1);
                if dx != 0.0 || dy != 0.0 {
                    yaw = dy.atan2(dx);
                }
            }
            PoseStamped {
                header: Header::new(stamp, frame),
                pose: Pose {
                    position: Point {
                        x: plan[i].0,
                        y: plan[i].1,
                        z: 0.0,
                    },
                    orientation: quaternion_msg(&UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
                },
            }
        })
        .collect();
    Path {
        header: Header::new(stamp, frame),
        poses,
    }
}

/// NAV2's cost to occupancy translation (`Costmap2DPublisher`): free 0 -> 0, inflated 1..=252
/// scaled into 1..=98, inscribed 253 -> 99, lethal 254 -> 100, unknown 255 -> -1.
pub fn cost_to_occupancy(cost: u8) -> i8 {
    match cost {
        0 => 0,
        INSCRIBED => 99,
        LETHAL => 100,
        UNKNOWN => -1,
        c => (1 + (97 * (i32::from(c) - 1)) / 251) as i8,
    }
}

/// `/map`: a costmap as an occupancy grid in `frame` (same layout: row-major, row = y, cell
/// (0, 0)'s corner at the origin), costs through [`cost_to_occupancy`].
pub fn occupancy_grid(costmap: &Costmap2D, stamp: Time, frame: &str) -> OccupancyGrid {
    OccupancyGrid {
        header: Header::new(stamp, frame),
        info: MapMetaData {
            map_load_time: stamp,
            resolution: costmap.resolution as f32,
            width: costmap.width as u32,
            height: costmap.height as u32,
            origin: Pose {
                position: Point {
                    x: costmap.origin[0],
                    y: costmap.origin[1],
                    z: 0.0,
                },
                orientation: Quaternion::IDENTITY,
            },
        },
        data: costmap.data.iter().map(|&c| cost_to_occupancy(c)).collect(),
    }
}

/// `/quadwheel/mode`: the supervisor's mode (`NAVIGATE`, `RECOVER`, ...).
pub fn mode_msg(mode: Mode) -> StringMsg {
    StringMsg {
        data: mode.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::RegionOfInterest;
    use quadwheel_robot::JOINT_NAMES;

    fn info(w: u32, h: u32) -> CameraInfo {
        CameraInfo {
            width: w,
            height: h,
            k: [100.0, 0.0, 1.5, 0.0, 110.0, 1.0, 0.0, 0.0, 1.0],
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            ..CameraInfo::default()
        }
    }

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            header: Header::new(Time { sec: 3, nanosec: 0 }, "camera_depth_optical_frame"),
            width: w,
            height: h,
            encoding: encoding.into(),
            is_bigendian: 0,
            step,
            data,
        }
    }

    fn field_of(e: &ConvertError) -> &str {
        match e {
            ConvertError::Field { field, .. } => field,
            ConvertError::MissingJoints { .. } => "name",
        }
    }

    #[test]
    fn camera_info_gives_intrinsics() {
        let k = camera_intrinsics(&info(4, 2)).expect("valid");
        assert_eq!((k.width, k.height), (4, 2));
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (100.0, 110.0, 1.5, 1.0));
    }

    #[test]
    fn camera_info_full_roi_is_accepted() {
        let mut ci = info(4, 2);
        ci.roi = RegionOfInterest {
            x_offset: 0,
            y_offset: 0,
            width: 4,
            height: 2,
            do_rectify: false,
        };
        ci.binning_x = 1;
        assert!(camera_intrinsics(&ci).is_ok());
    }

    #[test]
    fn camera_info_non_finite_k_is_refused_naming_the_element() {
        let mut ci = info(4, 2);
        ci.k[5] = f64::NAN;
        let e = camera_intrinsics(&ci).expect_err("NaN cy");
        assert_eq!(field_of(&e), "k[5]");
        assert!(e.to_string().contains("sensor_msgs/CameraInfo"), "{e}");
    }

    #[test]
    fn camera_info_bad_focal_zero_size_skew_binning_roi_are_refused() {
        let mut ci = info(4, 2);
        ci.k[0] = 0.0;
        assert_eq!(field_of(&camera_intrinsics(&ci).expect_err("fx")), "k[0]");
        let mut ci = info(4, 2);
        ci.k[4] = -1.0;
        assert_eq!(field_of(&camera_intrinsics(&ci).expect_err("fy")), "k[4]");
        assert_eq!(
            field_of(&camera_intrinsics(&info(0, 2)).expect_err("w")),
            "width"
        );
        assert_eq!(
            field_of(&camera_intrinsics(&info(4, 0)).expect_err("h")),
            "height"
        );
        let mut ci = info(4, 2);
        ci.k[1] = 0.5;
        assert_eq!(field_of(&camera_intrinsics(&ci).expect_err("skew")), "k[1]");
        let mut ci = info(4, 2);
        ci.binning_y = 2;
        assert_eq!(
            field_of(&camera_intrinsics(&ci).expect_err("bin")),
            "binning_y"
        );
        let mut ci = info(4, 2);
        ci.roi.width = 2;
        ci.roi.height = 2;
        assert_eq!(field_of(&camera_intrinsics(&ci).expect_err("roi")), "roi");
    }

    #[test]
    fn depth_16uc1_is_millimetres_and_zero_is_no_return() {
        let k = camera_intrinsics(&info(2, 2)).expect("valid");
        let mm: [u16; 4] = [0, 1000, 1500, 65535];
        let data: Vec<u8> = mm.iter().flat_map(|v| v.to_le_bytes()).collect();
        let d = depth_image(&image("16UC1", 2, 2, 4, data), &k, 3.0).expect("valid");
        assert_eq!(d.depth.len(), 4);
        assert_eq!(d.depth[0], 0.0);
        assert!((d.depth[1] - 1.0).abs() < 1e-6);
        assert!((d.depth[2] - 1.5).abs() < 1e-6);
        assert!((d.depth[3] - 65.535).abs() < 1e-4);
        assert_eq!(d.stamp, 3.0);
        assert_eq!(d.intrinsics, k);
    }

    #[test]
    fn depth_16uc1_big_endian_and_row_padding() {
        let k = camera_intrinsics(&info(2, 2)).expect("valid");
        // step 6: 4 bytes of pixels + 2 of padding per row.
        let mut data = Vec::new();
        for row in [[250u16, 500], [750, 1000]] {
            for v in row {
                data.extend_from_slice(&v.to_be_bytes());
            }
            data.extend_from_slice(&[0xAB, 0xCD]);
        }
        let mut img = image("16UC1", 2, 2, 6, data);
        img.is_bigendian = 1;
        let d = depth_image(&img, &k, 0.0).expect("valid");
        let want = [0.25f32, 0.5, 0.75, 1.0];
        for (a, b) in d.depth.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn depth_32fc1_is_metres_and_keeps_nan() {
        let k = camera_intrinsics(&info(2, 1)).expect("valid");
        let data: Vec<u8> = [2.5f32, f32::NAN]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let d = depth_image(&image("32FC1", 2, 1, 8, data), &k, 0.0).expect("valid");
        assert_eq!(d.depth[0], 2.5);
        assert!(d.depth[1].is_nan());
    }

    #[test]
    fn depth_other_encoding_is_refused() {
        let k = camera_intrinsics(&info(2, 1)).expect("valid");
        let e = depth_image(&image("rgb8", 2, 1, 6, vec![0; 6]), &k, 0.0).expect_err("rgb8");
        assert_eq!(field_of(&e), "encoding");
        assert!(e.to_string().contains("rgb8"), "{e}");
    }

    #[test]
    fn depth_size_mismatch_with_camera_info_is_refused() {
        let k = camera_intrinsics(&info(4, 2)).expect("valid");
        let e = depth_image(&image("16UC1", 2, 2, 4, vec![0; 8]), &k, 0.0).expect_err("w");
        assert_eq!(field_of(&e), "width");
        let k = camera_intrinsics(&info(2, 3)).expect("valid");
        let e = depth_image(&image("16UC1", 2, 2, 4, vec![0; 8]), &k, 0.0).expect_err("h");
        assert_eq!(field_of(&e), "height");
    }

    #[test]
    fn depth_short_step_and_wrong_data_length_are_refused() {
        let k = camera_intrinsics(&info(2, 2)).expect("valid");
        let e = depth_image(&image("16UC1", 2, 2, 3, vec![0; 6]), &k, 0.0).expect_err("step");
        assert_eq!(field_of(&e), "step");
        let e = depth_image(&image("16UC1", 2, 2, 4, vec![0; 7]), &k, 0.0).expect_err("data");
        assert_eq!(field_of(&e), "data");
        let e = depth_image(&image("32FC1", 2, 2, 8, vec![0; 8]), &k, 0.0).expect_err("data");
        assert_eq!(field_of(&e), "data");
        let mut img = image("16UC1", 2, 2, 4, vec![0; 8]);
        img.is_bigendian = 2;
        assert_eq!(
            field_of(&depth_image(&img, &k, 0.0).expect_err("endian")),
            "is_bigendian"
        );
        let e = depth_image(&image("16UC1", 0, 2, 0, vec![]), &k, 0.0).expect_err("zero");
        assert_eq!(field_of(&e), "width");
    }

    fn imu() -> Imu {
        Imu {
            angular_velocity: Vector3::new(0.1, -0.2, 0.3),
            linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Imu::default()
        }
    }

    #[test]
    fn imu_gives_gyro_and_specific_force() {
        let s = imu_sample(&imu(), None, 1.5).expect("valid");
        assert_eq!(s.gyro, [0.1, -0.2, 0.3]);
        assert_eq!(s.accel, [0.0, 0.0, 9.81]);
        assert_eq!(s.stamp, 1.5);
    }

    #[test]
    fn imu_mount_rotation_is_applied() {
        // An IMU turned 90 degrees about z: its x is the body's y.
        let r = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let mut m = imu();
        m.linear_acceleration = Vector3::new(1.0, 0.0, 9.81);
        let s = imu_sample(&m, Some(&r), 0.0).expect("valid");
        assert!((s.accel[0]).abs() < 1e-12 && (s.accel[1] - 1.0).abs() < 1e-12);
        assert!((s.accel[2] - 9.81).abs() < 1e-12);
    }

    #[test]
    fn imu_non_finite_and_missing_fields_are_refused() {
        let mut m = imu();
        m.angular_velocity.y = f64::INFINITY;
        assert_eq!(
            field_of(&imu_sample(&m, None, 0.0).expect_err("inf")),
            "angular_velocity.y"
        );
        let mut m = imu();
        m.linear_acceleration.z = f64::NAN;
        assert_eq!(
            field_of(&imu_sample(&m, None, 0.0).expect_err("nan")),
            "linear_acceleration.z"
        );
        let mut m = imu();
        m.angular_velocity_covariance[0] = -1.0;
        assert_eq!(
            field_of(&imu_sample(&m, None, 0.0).expect_err("no gyro")),
            "angular_velocity_covariance[0]"
        );
        let mut m = imu();
        m.linear_acceleration_covariance[0] = -1.0;
        assert_eq!(
            field_of(&imu_sample(&m, None, 0.0).expect_err("no accel")),
            "linear_acceleration_covariance[0]"
        );
    }

    fn joints_in(order: &[usize]) -> JointState {
        JointState {
            name: order.iter().map(|&i| JOINT_NAMES[i].to_string()).collect(),
            position: order.iter().map(|&i| i as f64 * 0.1).collect(),
            velocity: order.iter().map(|&i| -(i as f64)).collect(),
            effort: vec![],
            ..JointState::default()
        }
    }

    #[test]
    fn joint_states_in_any_order_map_to_the_project_order() {
        let order: Vec<usize> = (0..NUM_JOINTS).rev().collect();
        let mut js = joints_in(&order);
        js.name.push("head_pan".into());
        js.position.push(7.0);
        js.velocity.push(7.0);
        let s = joint_states(&js, &JOINT_NAMES, 2.0).expect("valid");
        for j in 0..NUM_JOINTS {
            assert!((s.position[j] - j as f64 * 0.1).abs() < 1e-12);
            assert_eq!(s.velocity[j], -(j as f64));
        }
        assert_eq!(s.stamp, 2.0);
        assert_eq!(s.wheel_contact, None);
    }

    #[test]
    fn joint_states_missing_joints_are_all_named() {
        let order: Vec<usize> = (0..NUM_JOINTS).filter(|&i| i != 2 && i != 15).collect();
        let e = joint_states(&joints_in(&order), &JOINT_NAMES, 0.0).expect_err("missing");
        assert_eq!(
            e,
            ConvertError::MissingJoints {
                missing: vec!["FL_knee".into(), "RR_wheel".into()]
            }
        );
        assert!(e.to_string().contains("FL_knee, RR_wheel"), "{e}");
    }

    #[test]
    fn joint_states_length_duplicates_and_non_finite_are_refused() {
        let all: Vec<usize> = (0..NUM_JOINTS).collect();
        let mut js = joints_in(&all);
        js.velocity.clear();
        assert_eq!(
            field_of(&joint_states(&js, &JOINT_NAMES, 0.0).expect_err("vel")),
            "velocity"
        );
        let mut js = joints_in(&all);
        js.position.pop();
        assert_eq!(
            field_of(&joint_states(&js, &JOINT_NAMES, 0.0).expect_err("pos")),
            "position"
        );
        let mut js = joints_in(&all);
        js.name[1] = JOINT_NAMES[0].into();
        let e = joint_states(&js, &JOINT_NAMES, 0.0).expect_err("dup");
        assert!(
            e.to_string().contains("FL_hip_abduction` is named twice"),
            "{e}"
        );
        let mut js = joints_in(&all);
        js.velocity[5] = f64::NAN;
        assert_eq!(
            field_of(&joint_states(&js, &JOINT_NAMES, 0.0).expect_err("nan")),
            "velocity[FR_knee]"
        );
        let mut js = joints_in(&all);
        js.position[12] = f64::INFINITY;
        assert_eq!(
            field_of(&joint_states(&js, &JOINT_NAMES, 0.0).expect_err("inf")),
            "position[FL_wheel]"
        );
    }

    fn goal(frame: &str, yaw: f64) -> PoseStamped {
        PoseStamped {
            header: Header::new(Time::default(), frame),
            pose: Pose {
                position: Point {
                    x: 14.0,
                    y: -1.0,
                    z: 0.0,
                },
                orientation: quaternion_msg(&UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)),
            },
        }
    }

    #[test]
    fn goal_pose_gives_x_y_yaw() {
        let g = goal_pose(&goal("map", 2.0), "map").expect("valid");
        assert_eq!((g.x, g.y), (14.0, -1.0));
        assert!((g.yaw - 2.0).abs() < 1e-12);
        // An unnormalised quaternion still gives its yaw.
        let mut ps = goal("map", -1.0);
        let o = &mut ps.pose.orientation;
        (o.x, o.y, o.z, o.w) = (o.x * 3.0, o.y * 3.0, o.z * 3.0, o.w * 3.0);
        assert!((goal_pose(&ps, "map").expect("valid").yaw + 1.0).abs() < 1e-12);
    }

    #[test]
    fn goal_pose_other_frame_zero_quaternion_nan_are_refused() {
        let e = goal_pose(&goal("odom", 0.0), "map").expect_err("frame");
        assert_eq!(field_of(&e), "header.frame_id");
        assert_eq!(
            field_of(&goal_pose(&goal("", 0.0), "map").expect_err("empty")),
            "header.frame_id"
        );
        let mut ps = goal("map", 0.0);
        ps.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert_eq!(
            field_of(&goal_pose(&ps, "map").expect_err("zero q")),
            "pose.orientation"
        );
        let mut ps = goal("map", 0.0);
        ps.pose.position.x = f64::NAN;
        assert_eq!(
            field_of(&goal_pose(&ps, "map").expect_err("nan")),
            "pose.position.x"
        );
    }

    #[test]
    fn twist_is_body_frame_planar() {
        let t = twist_msg(&NavTwist::new(0.5, -0.1, 0.3));
        assert_eq!(t.linear, Vector3::new(0.5, -0.1, 0.0));
        assert_eq!(t.angular, Vector3::new(0.0, 0.0, 0.3));
    }

    const FRAMES: Frames<'static> = Frames {
        map: "map",
        odom: "odom",
        base_link: "base_link",
    };

    fn estimate() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 0.3),
            UnitQuaternion::from_euler_angles(0.01, -0.02, 0.7),
        )
    }

    #[test]
    fn odometry_is_the_estimate_in_odom_with_body_twist() {
        let o = odometry_msg(
            Time { sec: 5, nanosec: 1 },
            &estimate(),
            &NavTwist::new(0.4, 0.0, 0.1),
            None,
            &FRAMES,
        );
        assert_eq!(o.header.frame_id, "odom");
        assert_eq!(o.child_frame_id, "base_link");
        assert_eq!(o.header.stamp, Time { sec: 5, nanosec: 1 });
        assert_eq!(
            o.pose.pose.position,
            Point {
                x: 1.0,
                y: 2.0,
                z: 0.3
            }
        );
        assert!((quaternion_yaw(&o.pose.pose.orientation).expect("q") - 0.7).abs() < 1e-12);
        assert_eq!(o.twist.twist.linear.x, 0.4);
        assert_eq!(o.twist.twist.angular.z, 0.1);
        assert_eq!(o.pose.covariance, [0.0; 36]);
    }

    #[test]
    fn tf_chains_map_odom_base_link_to_the_estimate() {
        let est = estimate();
        let map_odom = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05),
        );
        for mo in [identity(), map_odom] {
            let tf = tf_message(Time::default(), &est, &mo, &FRAMES);
            assert_eq!(tf.transforms.len(), 2);
            let (a, b) = (&tf.transforms[0], &tf.transforms[1]);
            assert_eq!(
                (a.header.frame_id.as_str(), a.child_frame_id.as_str()),
                ("map", "odom")
            );
            assert_eq!(
                (b.header.frame_id.as_str(), b.child_frame_id.as_str()),
                ("odom", "base_link")
            );
            let iso = |t: &Transform| {
                Isometry3::from_parts(
                    Translation3::new(t.translation.x, t.translation.y, t.translation.z),
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        t.rotation.w,
                        t.rotation.x,
                        t.rotation.y,
                        t.rotation.z,
                    )),
                )
            };
            let chained = iso(&a.transform) * iso(&b.transform);
            assert!((chained.translation.vector - est.translation.vector).norm() < 1e-12);
            assert!(chained.rotation.angle_to(&est.rotation) < 1e-12);
        }
        let tf = tf_message(Time::default(), &est, &identity(), &FRAMES);
        assert_eq!(tf.transforms[0].transform, transform_msg(&identity()));
    }

    #[test]
    fn pose_covariance_rotates_the_body_rotation_block() {
        let mut cov = Matrix6::<f64>::zeros();
        cov[(0, 0)] = 0.01;
        cov[(3, 3)] = 0.04; // about the body's x
        let yaw90 = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let c = pose_covariance(&cov, &yaw90);
        assert!((c[0] - 0.01).abs() < 1e-12);
        // The body's x is the map's y after a quarter turn: rot-y variance.
        assert!((c[4 * 6 + 4] - 0.04).abs() < 1e-12, "{:?}", &c[18..30]);
        assert!(c[3 * 6 + 3].abs() < 1e-12);
    }

    #[test]
    fn path_faces_along_the_plan() {
        let p = path_msg(
            Time::default(),
            &[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)],
            "map",
        );
        assert_eq!(p.header.frame_id, "map");
        assert_eq!(p.poses.len(), 3);
        let yaws: Vec<f64> = p
            .poses
            .iter()
            .map(|s| quaternion_yaw(&s.pose.orientation).expect("q"))
            .collect();
        assert!(yaws[0].abs() < 1e-12);
        assert!((yaws[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((yaws[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(p.poses[2].pose.position.y, 1.0);
        assert!(path_msg(Time::default(), &[], "map").poses.is_empty());
    }

    #[test]
    fn cost_translation_is_nav2s() {
        assert_eq!(cost_to_occupancy(0), 0);
        assert_eq!(cost_to_occupancy(1), 1);
        assert_eq!(cost_to_occupancy(252), 98);
        assert_eq!(cost_to_occupancy(253), 99);
        assert_eq!(cost_to_occupancy(254), 100);
        assert_eq!(cost_to_occupancy(255), -1);
        // Monotone over the inflated range.
        for c in 1..252u8 {
            assert!(cost_to_occupancy(c) <= cost_to_occupancy(c + 1));
        }
    }

    #[test]
    fn occupancy_grid_keeps_the_layout() {
        let mut cm = Costmap2D::new([-1.0, 2.0], 0.05, 3, 2, 0);
        cm.data = vec![0, 128, 254, 255, 253, 1];
        let g = occupancy_grid(&cm, Time { sec: 1, nanosec: 0 }, "map");
        assert_eq!(g.header.frame_id, "map");
        assert_eq!((g.info.width, g.info.height), (3, 2));
        assert!((f64::from(g.info.resolution) - 0.05).abs() < 1e-7);
        assert_eq!(
            (g.info.origin.position.x, g.info.origin.position.y),
            (-1.0, 2.0)
        );
        assert_eq!(g.data, vec![0, 50, 100, -1, 99, 1]);
    }

    #[test]
    fn mode_is_its_name() {
        assert_eq!(mode_msg(Mode::Navigate).data, "NAVIGATE");
        assert_eq!(mode_msg(Mode::Recover).data, "RECOVER");
    }
}
