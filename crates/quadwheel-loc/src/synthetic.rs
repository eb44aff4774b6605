//! Synthetic worlds, sensors and trajectories for tests, benches and evals that must not wait on the
//! mapping crate: an exact analytic signed distance field of a box world (floor + walls + boxes), an
//! analytic depth ray-caster against it, depth/IMU noise models and a shaking circular trajectory with
//! its exact IMU readings (a legged body's high-frequency roll/pitch/z oscillation on top of a circle).

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use quadwheel_map::{CameraIntrinsics, DepthImage, ImuSample, SignedDistanceField};
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Standard gravity (m/s^2), the crate's gravity magnitude.
pub const GRAVITY: f64 = 9.81;

/// A box with yaw about the world z axis: `center`, full extents `size`, yaw (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Box centre (world, m).
    pub center: Vector3<f64>,
    /// Half extents (m).
    pub half: Vector3<f64>,
    /// Yaw about world z (rad).
    pub yaw: f64,
    cos: f64,
    sin: f64,
}

impl OrientedBox {
    /// A box from its centre, full extents and yaw (the world-file convention).
    pub fn new(center: [f64; 3], size: [f64; 3], yaw: f64) -> Self {
        Self {
            center: Vector3::from(center),
            half: Vector3::from(size) * 0.5,
            yaw,
            cos: yaw.cos(),
            sin: yaw.sin(),
        }
    }

    #[inline]
    fn world_to_box(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.cos * v.x + self.sin * v.y,
            -self.sin * v.x + self.cos * v.y,
            v.z,
        )
    }

    #[inline]
    fn box_to_world(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.cos * v.x - self.sin * v.y,
            self.sin * v.x + self.cos * v.y,
            v.z,
        )
    }

    /// Exact signed distance and its gradient (unit) at a world point.
    pub fn sdf_grad(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let l = self.world_to_box(&(p.coords - self.center));
        let q = l.abs() - self.half;
        let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0));
        let on = outside.norm();
        if on > 0.0 {
            let g = Vector3::new(
                outside.x * l.x.signum(),
                outside.y * l.y.signum(),
                outside.z * l.z.signum(),
            ) / on;
            (on, self.box_to_world(&g))
        } else {
            // Inside: the nearest face is the axis with the largest (least negative) q.
            let (axis, d) = if q.x >= q.y && q.x >= q.z {
                (0, q.x)
            } else if q.y >= q.z {
                (1, q.y)
            } else {
                (2, q.z)
            };
            let mut g = Vector3::zeros();
            g[axis] = if l[axis] >= 0.0 { 1.0 } else { -1.0 };
            (d, self.box_to_world(&g))
        }
    }

    /// Ray parameter of the first hit of `o + t d` with the box (t > t_min), slab method.
    pub fn ray_hit(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64) -> Option<f64> {
        let lo = self.world_to_box(&(o - self.center));
        let ld = self.world_to_box(d);
        let mut t0 = f64::NEG_INFINITY;
        let mut t1 = f64::INFINITY;
        for i in 0..3 {
            if ld[i].abs() < 1e-12 {
                if lo[i].abs() > self.half[i] {
                    return None;
                }
            } else {
                let inv = 1.0 / ld[i];
                let a = (-self.half[i] - lo[i]) * inv;
                let b = (self.half[i] - lo[i]) * inv;
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                t0 = t0.max(a);
                t1 = t1.min(b);
                if t0 > t1 {
                    return None;
                }
            }
        }
        if t0 > t_min {
            Some(t0)
        } else if t1 > t_min {
            Some(t1)
        } else {
            None
        }
    }
}

/// A box world: an infinite floor at z = 0 (solid below) plus boxes. Its [`SignedDistanceField`] is
/// exact outside the solids; queries outside `known_bounds` (when set) return `None`, like unobserved
/// space in a real map.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxWorld {
    /// Whether the floor plane z = 0 exists.
    pub floor: bool,
    /// Walls and obstacles.
    pub boxes: Vec<OrientedBox>,
    /// Axis-aligned (min, max) region where the field is known; `None` = everywhere.
    pub known_bounds: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl BoxWorld {
    /// The default test world: an 8 x 6 m room (x 0..8, y -3..3, walls 0.1 m thick, 1.2 m high) with
    /// a floor and six asymmetric obstacles, all outside 1.6 m of the centre (4, 0), so a 1 m circle
    /// around it is free and a pose is observable from most views.
    pub fn test_room() -> Self {
        let h = 1.2;
        let t = 0.1;
        let boxes = vec![
            OrientedBox::new([4.0, -3.0, h / 2.0], [8.0 + t, t, h], 0.0),
            OrientedBox::new([4.0, 3.0, h / 2.0], [8.0 + t, t, h], 0.0),
            OrientedBox::new([0.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
            OrientedBox::new([8.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
            OrientedBox::new([2.0, 1.7, 0.4], [0.6, 0.6, 0.8], 0.785),
            OrientedBox::new([5.6, -1.7, 0.25], [0.8, 0.4, 0.5], 0.3),
            OrientedBox::new([6.6, 1.5, 0.5], [0.5, 1.0, 1.0], -0.4),
            OrientedBox::new([1.5, -1.8, 0.15], [0.5, 0.5, 0.3], 0.0),
            OrientedBox::new([4.0, 2.3, 0.3], [0.3, 0.3, 0.6], 0.2),
            OrientedBox::new([6.8, -0.5, 0.2], [0.4, 0.6, 0.4], 0.5),
        ];
        Self {
            floor: true,
            boxes,
            known_bounds: Some((Vector3::new(-0.5, -3.5, -0.5), Vector3::new(8.5, 3.5, 2.0))),
        }
    }

    /// A 14 x 6 m hall (x 0..14, y -3..3) with eight asymmetric obstacles, none within 2.3 m of the
    /// two circles' centres (3.5, 0) and (9.5, 0).
    pub fn long_hall() -> Self {
        let (h, t) = (1.2, 0.1);
        let boxes = vec![
            OrientedBox::new([7.0, -3.0, h / 2.0], [14.0 + t, t, h], 0.0),
            OrientedBox::new([7.0, 3.0, h / 2.0], [14.0 + t, t, h], 0.0),
            OrientedBox::new([0.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
            OrientedBox::new([14.0, 0.0, h / 2.0], [t, 6.0 + t, h], 0.0),
            OrientedBox::new([1.5, 1.8, 0.4], [0.6, 0.6, 0.8], 0.785),
            OrientedBox::new([5.8, -1.8, 0.25], [0.8, 0.4, 0.5], 0.3),
            OrientedBox::new([7.0, 1.9, 0.5], [0.5, 1.0, 1.0], -0.4),
            OrientedBox::new([11.8, -1.6, 0.2], [0.6, 0.6, 0.4], 0.0),
            OrientedBox::new([12.2, 1.7, 0.45], [0.4, 0.8, 0.9], 0.6),
            OrientedBox::new([9.0, 2.3, 0.3], [0.3, 0.3, 0.6], 0.2),
            OrientedBox::new([1.2, -2.0, 0.15], [0.5, 0.5, 0.3], 0.0),
            OrientedBox::new([8.3, -2.4, 0.25], [0.7, 0.3, 0.5], -0.2),
        ];
        Self {
            floor: true,
            boxes,
            known_bounds: Some((Vector3::new(-0.5, -3.5, -0.5), Vector3::new(14.5, 3.5, 2.0))),
        }
    }

    /// Exact signed distance and gradient of the union, ignoring `known_bounds`.
    pub fn sdf_grad_unbounded(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let mut best = if self.floor {
            (p.z, Vector3::z())
        } else {
            (f64::INFINITY, Vector3::z())
        };
        for b in &self.boxes {
            let (d, g) = b.sdf_grad(p);
            if d < best.0 {
                best = (d, g);
            }
        }
        best
    }

    fn known(&self, p: &Point3<f64>) -> bool {
        match &self.known_bounds {
            None => true,
            Some((lo, hi)) => {
                p.x >= lo.x
                    && p.y >= lo.y
                    && p.z >= lo.z
                    && p.x <= hi.x
                    && p.y <= hi.y
                    && p.z <= hi.z
            }
        }
    }

    /// Ray parameter of the first hit of `o + t d` (t > 1e-6), if any.
    pub fn ray_cast(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let mut best: Option<f64> = None;
        if self.floor && d.z < 0.0 && o.z > 0.0 {
            best = Some(-o.z / d.z);
        }
        for b in &self.boxes {
            if let Some(t) = b.ray_hit(o, d, 1e-6) {
                if best.is_none_or(|bt| t < bt) {
                    best = Some(t);
                }
            }
        }
        best
    }
}

impl SignedDistanceField for BoxWorld {
    fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        self.known(p).then(|| self.sdf_grad_unbounded(p).0)
    }
    fn horizontal_bounds(&self) -> Option<[f64; 4]> {
        self.known_bounds.map(|(lo, hi)| [lo.x, lo.y, hi.x, hi.y])
    }

    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        self.known(p).then(|| self.sdf_grad_unbounded(p))
    }
}

/// Render a noiseless depth frame (metres along the optical axis, `0.0` = no return beyond
/// `max_range`) of `world` from the camera pose `world_cam` (optical frame: z forward, x right, y down).
pub fn render_depth(
    world: &BoxWorld,
    intr: &CameraIntrinsics,
    world_cam: &Isometry3<f64>,
    max_range: f64,
    stamp: f64,
) -> DepthImage {
    let o = world_cam.translation.vector;
    let r = world_cam.rotation.to_rotation_matrix();
    let mut depth = vec![0.0f32; intr.width * intr.height];
    for v in 0..intr.height {
        for u in 0..intr.width {
            // Unnormalised direction with unit optical-axis component: the ray parameter is the depth.
            let dc = Vector3::new(
                (u as f64 - intr.cx) / intr.fx,
                (v as f64 - intr.cy) / intr.fy,
                1.0,
            );
            let dw = r * dc;
            if let Some(t) = world.ray_cast(&o, &dw) {
                if t <= max_range {
                    depth[v * intr.width + u] = t as f32;
                }
            }
        }
    }
    DepthImage {
        intrinsics: *intr,
        depth,
        stamp,
    }
}

/// A depth-camera noise model: per-pixel Gaussian `sigma = per_pixel_sigma_at_1m * z^2` (stereo-like),
/// a per-frame multiplicative scale error (calibration/temperature wobble, correlated over the frame,
/// which is what does not average out over pixels) and random dropouts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthNoise {
    /// Per-pixel depth standard deviation at 1 m (m); grows with z^2.
    pub per_pixel_sigma_at_1m: f64,
    /// Standard deviation of the per-frame depth scale error (fraction, e.g. 0.005 = 0.5 %).
    pub frame_scale_sigma: f64,
    /// Probability that a pixel has no return.
    pub dropout: f64,
}

impl Default for DepthNoise {
    /// 3 mm at 1 m (12 mm at 2 m, 48 mm at 4 m), no per-frame scale error, 2 % dropouts.
    fn default() -> Self {
        Self {
            per_pixel_sigma_at_1m: 0.003,
            frame_scale_sigma: 0.0,
            dropout: 0.02,
        }
    }
}

impl DepthNoise {
    /// Apply the noise in place.
    pub fn apply<R: Rng>(&self, img: &mut DepthImage, rng: &mut R) {
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        let scale = 1.0 + self.frame_scale_sigma * unit.sample(rng);
        for z in img.depth.iter_mut() {
            if *z <= 0.0 || !z.is_finite() {
                continue;
            }
            if self.dropout > 0.0 && rng.gen::<f64>() < self.dropout {
                *z = 0.0;
                continue;
            }
            let zf = *z as f64;
            let noisy = zf * scale + self.per_pixel_sigma_at_1m * zf * zf * unit.sample(rng);
            *z = noisy.max(0.0) as f32;
        }
    }
}

/// IMU noise: constant biases plus white noise per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuNoise {
    /// Accelerometer white noise per sample (m/s^2).
    pub accel_sigma: f64,
    /// Gyro white noise per sample (rad/s).
    pub gyro_sigma: f64,
    /// Constant accelerometer bias (m/s^2).
    pub accel_bias: Vector3<f64>,
    /// Constant gyro bias (rad/s).
    pub gyro_bias: Vector3<f64>,
}

impl ImuNoise {
    /// No noise, no bias.
    pub fn perfect() -> Self {
        Self {
            accel_sigma: 0.0,
            gyro_sigma: 0.0,
            accel_bias: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
        }
    }

    /// Corrupt a perfect sample.
    pub fn apply<R: Rng>(&self, s: &ImuSample, rng: &mut R) -> ImuSample {
        let unit = Normal::new(0.0, 1.0).expect("unit normal");
        let mut out = *s;
        for i in 0..3 {
            out.accel[i] += self.accel_bias[i] + self.accel_sigma * unit.sample(rng);
            out.gyro[i] += self.gyro_bias[i] + self.gyro_sigma * unit.sample(rng);
        }
        out
    }
}

/// Ground truth of a trajectory at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryState {
    /// `T_world_body`.
    pub pose: Isometry3<f64>,
    /// World-frame velocity (m/s).
    pub velocity: Vector3<f64>,
    /// World-frame acceleration (m/s^2).
    pub acceleration: Vector3<f64>,
    /// Body-frame angular velocity (rad/s).
    pub omega_body: Vector3<f64>,
}

/// A circle at constant speed with the body's x axis along the tangent, plus a legged robot's body
/// shake: sinusoidal roll, pitch and z oscillations. All derivatives are exact, so the IMU is exact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShakingCircle {
    /// Circle centre (x, y) and nominal body height z (m).
    pub center: Vector3<f64>,
    /// Radius (m); 0 = turn on the spot at `yaw_rate`.
    pub radius: f64,
    /// Yaw rate = angular speed on the circle (rad/s); 0 = stand still.
    pub yaw_rate: f64,
    /// Phase on the circle at t = 0 (rad).
    pub phase: f64,
    /// Roll amplitude (rad) and frequency (Hz).
    pub roll: (f64, f64),
    /// Pitch amplitude (rad) and frequency (Hz).
    pub pitch: (f64, f64),
    /// z amplitude (m) and frequency (Hz).
    pub heave: (f64, f64),
}

impl ShakingCircle {
    /// A circle without shake.
    pub fn smooth(center: Vector3<f64>, radius: f64, yaw_rate: f64) -> Self {
        Self {
            center,
            radius,
            yaw_rate,
            phase: 0.0,
            roll: (0.0, 0.0),
            pitch: (0.0, 0.0),
            heave: (0.0, 0.0),
        }
    }

    /// The same circle with a trotting-like shake: roll 3 deg at 4.3 Hz, pitch 2.5 deg at 6.1 Hz, z 6 mm at 8.2 Hz.
    pub fn with_legged_shake(mut self) -> Self {
        self.roll = (3.0f64.to_radians(), 4.3);
        self.pitch = (2.5f64.to_radians(), 6.1);
        self.heave = (0.006, 8.2);
        self
    }

    /// Ground truth at time `t`.
    pub fn state(&self, t: f64) -> TrajectoryState {
        use std::f64::consts::{FRAC_PI_2, TAU};
        let a = self.phase + self.yaw_rate * t;
        let w = self.yaw_rate;
        let r = self.radius;
        let (wz, wr, wp) = (TAU * self.heave.1, TAU * self.roll.1, TAU * self.pitch.1);
        let z = self.center.z + self.heave.0 * (wz * t).sin();
        let zd = self.heave.0 * wz * (wz * t).cos();
        let zdd = -self.heave.0 * wz * wz * (wz * t).sin();
        let p = Vector3::new(self.center.x + r * a.cos(), self.center.y + r * a.sin(), z);
        let v = Vector3::new(-r * w * a.sin(), r * w * a.cos(), zd);
        let acc = Vector3::new(-r * w * w * a.cos(), -r * w * w * a.sin(), zdd);
        let yaw = a + FRAC_PI_2;
        let yaw_d = w;
        let roll = self.roll.0 * (wr * t).sin();
        let roll_d = self.roll.0 * wr * (wr * t).cos();
        let pitch = self.pitch.0 * (wp * t).sin();
        let pitch_d = self.pitch.0 * wp * (wp * t).cos();
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        // Body rates from ZYX Euler rates.
        let omega = Vector3::new(
            roll_d - yaw_d * pitch.sin(),
            pitch_d * roll.cos() + yaw_d * pitch.cos() * roll.sin(),
            -pitch_d * roll.sin() + yaw_d * pitch.cos() * roll.cos(),
        );
        TrajectoryState {
            pose: Isometry3::from_parts(p.into(), q),
            velocity: v,
            acceleration: acc,
            omega_body: omega,
        }
    }

    /// The exact IMU sample (body frame) at time `t`: gyro = body rates, accel = specific force.
    pub fn imu(&self, t: f64) -> ImuSample {
        let s = self.state(t);
        let f = s.pose.rotation.inverse() * (s.acceleration + Vector3::new(0.0, 0.0, GRAVITY));
        ImuSample {
            stamp: t,
            gyro: s.omega_body.into(),
            accel: f.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sdf_matches_ray_cast_depth() {
        let world = BoxWorld::test_room();
        let intr = CameraIntrinsics::from_hfov(64, 48, 1.5);
        let body = Isometry3::from_parts(
            Vector3::new(1.0, 0.3, 0.3).into(),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2),
        );
        let cam = body * crate::CameraMount::default().body_cam();
        let img = render_depth(&world, &intr, &cam, 10.0, 0.0);
        let mut n = 0;
        let mut worst: f64 = 0.0;
        for v in 0..intr.height {
            for u in 0..intr.width {
                let z = img.depth[v * intr.width + u] as f64;
                if z > 0.0 {
                    let pc = Vector3::new(
                        (u as f64 - intr.cx) / intr.fx * z,
                        (v as f64 - intr.cy) / intr.fy * z,
                        z,
                    );
                    let pw = cam * Point3::from(pc);
                    worst = worst.max(world.sdf_grad_unbounded(&pw).0.abs());
                    n += 1;
                }
            }
        }
        assert!(n > 1000, "only {n} returns");
        assert!(
            worst < 1e-5,
            "surface points (f32 depth) off the zero level set by {worst}"
        );
    }

    #[test]
    fn imu_at_rest_reads_gravity() {
        let traj = ShakingCircle::smooth(Vector3::new(0.0, 0.0, 0.3), 0.0, 0.0);
        let s = traj.imu(1.0);
        assert!((s.accel[2] - GRAVITY).abs() < 1e-12 && s.accel[0].abs() < 1e-12);
        assert!(s.gyro.iter().all(|g| g.abs() < 1e-12));
    }
}
