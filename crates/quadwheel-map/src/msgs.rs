//! Sensor messages, as a robot driver would publish them (ROS REP-103 frames: x forward, y left,
//! z up for bodies; the camera optical frame is z forward, x right, y down).

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics of a depth camera (optical frame: z forward, x right, y down).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels; pixel centres at integers).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Intrinsics for a horizontal field of view (radians) with square pixels, principal point at the centre.
    pub fn from_hfov(width: usize, height: usize, hfov: f64) -> Self {
        let fx = (width as f64 / 2.0) / (hfov / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        }
    }
}

/// A depth frame: metres along the optical axis (z), row-major, `0.0` or non-finite = no return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthImage {
    /// The camera's intrinsics (and the image size).
    pub intrinsics: CameraIntrinsics,
    /// Depth (m) per pixel, row-major.
    pub depth: Vec<f32>,
    /// Capture time (s).
    pub stamp: f64,
}

/// One IMU sample in the body (`base`) frame: gyro (rad/s) and specific force (m/s^2, reads +9.81 z at rest upright).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Sample time (s).
    pub stamp: f64,
    /// Angular velocity (rad/s), body frame.
    pub gyro: [f64; 3],
    /// Specific force (m/s^2), body frame.
    pub accel: [f64; 3],
}

/// One odometry sample: the body's (`base`) linear velocity measured by the robot's own joints, e.g.
/// leg-wheel odometry from the wheel encoders and leg joint states
/// (`quadwheel_robot::odometry::leg_wheel_odometry`), with its per-axis uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometrySample {
    /// Sample time (s), on the IMU's clock.
    pub stamp: f64,
    /// Linear velocity (m/s), body frame.
    pub velocity: [f64; 3],
    /// Standard deviation per axis (m/s), body frame.
    pub std: [f64; 3],
}
