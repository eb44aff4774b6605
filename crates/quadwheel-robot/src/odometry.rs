//! Leg-wheel odometry: the base's linear velocity from joint states and the gyro, the robot-side half
//! of wheel odometry (what a real robot's driver computes from its encoders; the localizer fuses the
//! result as a body-frame velocity measurement).
//!
//! For a wheel rolling without slipping on ground of normal `n` (body frame), its contact point is at
//! rest, so its centre moves at `r * omega_wheel x n`, where `omega_wheel` is the wheel's total angular
//! velocity (the base's, plus the abduction, hip, knee and wheel joint rates about their axes). The
//! same centre also moves at `v_base + omega_base x p + J(q) dq` (`p` its position in the base frame,
//! `J dq` the legs' own motion), which gives one estimate of `v_base` per wheel:
//!
//! `v_base = r * omega_wheel x n - omega_base x p - J(q) dq`.
//!
//! The ground normal is taken as the gravity direction's opposite (`n = -projected_gravity`): exact on
//! level ground, off by the slope's tilt on a ramp. Only the wheels in contact count (a wheel in the air
//! spins at its commanded speed, not the ground's): a real robot estimates contact from the legs' load
//! (knee torque), the simulator reports it. Their estimates are combined by a per-axis median, so one
//! slipping wheel does not pull the result, and their spread is reported for the measurement's
//! uncertainty.

use crate::robot::{RobotConfig, NUM_JOINTS, NUM_LEG_JOINTS, NUM_WHEELS};

type V3 = [f64; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// Rotation about x by `a` applied to `v`.
fn rot_x(a: f64, v: V3) -> V3 {
    let (s, c) = a.sin_cos();
    [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]
}
/// Rotation about y by `a` applied to `v`.
fn rot_y(a: f64, v: V3) -> V3 {
    let (s, c) = a.sin_cos();
    [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]]
}

/// The chain of one leg as the MJCF writes it ([`crate::mjcf`]): abduction about x at the hip, hip
/// flexion and knee about y, the wheel about y at the calf's end.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LegChain {
    hip: V3,
    /// Lateral offset of the thigh plus that of the wheel from the calf (y, leg side).
    lateral: f64,
    thigh: f64,
    calf: f64,
}

impl LegChain {
    fn of(cfg: &RobotConfig, leg: usize) -> Self {
        let l = &cfg.leg;
        let sx = if leg < 2 { 1.0 } else { -1.0 };
        let sy = if leg.is_multiple_of(2) { 1.0 } else { -1.0 };
        let wy = sy * (l.link_radius + cfg.wheel.width / 2.0 + 0.005);
        Self {
            hip: [sx * l.hip_offset[0], sy * l.hip_offset[1], l.hip_offset[2]],
            lateral: sy * l.thigh_offset_y + wy,
            thigh: l.thigh_length,
            calf: l.calf_length,
        }
    }

    /// Wheel centre in the base frame for joint angles `[abduction, flexion, knee]`.
    fn wheel_centre(&self, q: [f64; 3]) -> V3 {
        let sagittal = add(
            rot_y(q[1], [0.0, 0.0, -self.thigh]),
            rot_y(q[1] + q[2], [0.0, 0.0, -self.calf]),
        );
        add(
            self.hip,
            rot_x(q[0], add([0.0, self.lateral, 0.0], sagittal)),
        )
    }
}

/// Wheel-centre positions in the base frame (m), legs in the project's order, for the 12 leg angles.
pub fn wheel_centres(cfg: &RobotConfig, q: &[f64; NUM_JOINTS]) -> [V3; NUM_WHEELS] {
    std::array::from_fn(|i| {
        LegChain::of(cfg, i).wheel_centre([q[3 * i], q[3 * i + 1], q[3 * i + 2]])
    })
}

/// One odometry estimate of the base's linear velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegWheelOdometry {
    /// The base's linear velocity in the base frame (m/s): the per-axis median of `per_wheel` over
    /// the wheels in contact.
    pub velocity: V3,
    /// Each wheel's estimate (m/s, base frame), legs in the project's order (in contact or not).
    pub per_wheel: [V3; NUM_WHEELS],
    /// Per axis, the median absolute deviation of the contact wheels' estimates from `velocity`
    /// (m/s): how much they disagree (slip, uneven ground, skidding sideways in a turn).
    pub spread: V3,
    /// Wheels that counted.
    pub wheels_used: usize,
}

impl LegWheelOdometry {
    /// A per-axis standard deviation for the measurement: `floor + spread_gain * spread` (m/s). With
    /// `floor` 0.03 m/s and `spread_gain` 1.5, 99 % of the simulated robot's errors fall within two
    /// of them while the shipped locomotion policy drives, turns and trots (test
    /// `leg_wheel_odometry_follows_the_simulated_base_velocity`).
    pub fn velocity_std(&self, floor: f64, spread_gain: f64) -> V3 {
        self.spread.map(|s| floor + spread_gain * s)
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The base's linear velocity (base frame) from the joint positions `q` and velocities `dq` (the
/// project's joint order, rad and rad/s), the base's angular velocity `gyro` (rad/s, base frame) and
/// the projected gravity (unit gravity direction in the base frame, `[0, 0, -1]` upright), assuming
/// the wheels flagged in `contact` roll on the ground without slipping (see the module docs). `None`
/// when no wheel is in contact.
pub fn leg_wheel_odometry(
    cfg: &RobotConfig,
    q: &[f64; NUM_JOINTS],
    dq: &[f64; NUM_JOINTS],
    gyro: V3,
    projected_gravity: V3,
    contact: [bool; NUM_WHEELS],
) -> Option<LegWheelOdometry> {
    leg_wheel_odometry_with_radius(
        cfg,
        cfg.wheel.radius,
        q,
        dq,
        gyro,
        projected_gravity,
        contact,
    )
}

/// As [`leg_wheel_odometry`], with the wheels' effective rolling radius (m) instead of the nominal
/// one: a loaded tyre (or the simulator's soft contact) rolls on a slightly smaller radius, which
/// reads the speed high by the same ratio unless calibrated (a straight drive against a measured
/// distance).
#[allow(clippy::too_many_arguments)]
pub fn leg_wheel_odometry_with_radius(
    cfg: &RobotConfig,
    rolling_radius: f64,
    q: &[f64; NUM_JOINTS],
    dq: &[f64; NUM_JOINTS],
    gyro: V3,
    projected_gravity: V3,
    contact: [bool; NUM_WHEELS],
) -> Option<LegWheelOdometry> {
    let r = rolling_radius;
    let n = scale(projected_gravity, -1.0);
    let per_wheel: [V3; NUM_WHEELS] = std::array::from_fn(|i| {
        let chain = LegChain::of(cfg, i);
        let qi = [q[3 * i], q[3 * i + 1], q[3 * i + 2]];
        let dqi = [dq[3 * i], dq[3 * i + 1], dq[3 * i + 2]];
        let p = chain.wheel_centre(qi);
        // J(q) dq by a central difference along dq (exact to O(h^2); the chain is smooth).
        let h = 1e-6;
        let plus = chain.wheel_centre(std::array::from_fn(|k| qi[k] + h * dqi[k]));
        let minus = chain.wheel_centre(std::array::from_fn(|k| qi[k] - h * dqi[k]));
        let leg_motion = scale(sub(plus, minus), 0.5 / h);
        // The wheel's total angular velocity: the base's, the abduction's about x, and hip flexion,
        // knee and wheel about the abducted y axis.
        let axis = rot_x(qi[0], [0.0, 1.0, 0.0]);
        let spin = dqi[1] + dqi[2] + dq[NUM_LEG_JOINTS + i];
        let omega_wheel = add(add(gyro, [dqi[0], 0.0, 0.0]), scale(axis, spin));
        let rolling = scale(cross(omega_wheel, n), r);
        sub(sub(rolling, cross(gyro, p)), leg_motion)
    });
    let used: Vec<usize> = (0..NUM_WHEELS).filter(|&i| contact[i]).collect();
    if used.is_empty() {
        return None;
    }
    let mut buf: Vec<f64> = Vec::with_capacity(NUM_WHEELS);
    let mut axis_median = |f: &dyn Fn(usize) -> f64| {
        buf.clear();
        buf.extend(used.iter().map(|&i| f(i)));
        median(&mut buf)
    };
    let velocity: V3 = std::array::from_fn(|k| axis_median(&|i| per_wheel[i][k]));
    let spread: V3 =
        std::array::from_fn(|k| axis_median(&|i| (per_wheel[i][k] - velocity[k]).abs()));
    Some(LegWheelOdometry {
        velocity,
        per_wheel,
        spread,
        wheels_used: used.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot() -> RobotConfig {
        RobotConfig::default()
    }

    fn standing(cfg: &RobotConfig) -> [f64; NUM_JOINTS] {
        cfg.default_joint_pos()
    }

    #[test]
    fn wheel_centres_sit_below_the_hips_at_the_nominal_height() {
        let cfg = robot();
        let c = wheel_centres(&cfg, &standing(&cfg));
        for (i, p) in c.iter().enumerate() {
            // The base stands at the nominal height above the ground the wheels roll on.
            let ground = p[2] - cfg.wheel.radius;
            assert!(
                (ground + cfg.nominal_base_height()).abs() < 0.02,
                "leg {i}: wheel centre {p:?}, nominal height {}",
                cfg.nominal_base_height()
            );
        }
        assert!(c[0][1] > 0.0 && c[1][1] < 0.0 && c[0][0] > c[2][0], "{c:?}");
    }

    #[test]
    fn rolling_wheels_give_the_forward_speed_and_nothing_else() {
        let cfg = robot();
        let q = standing(&cfg);
        let mut dq = [0.0; NUM_JOINTS];
        for w in 0..NUM_WHEELS {
            dq[NUM_LEG_JOINTS + w] = 10.0; // rad/s
        }
        let o = leg_wheel_odometry(&cfg, &q, &dq, [0.0; 3], [0.0, 0.0, -1.0], [true; 4]).unwrap();
        let v = o.velocity;
        assert!((v[0] - 10.0 * cfg.wheel.radius).abs() < 1e-9, "{v:?}");
        assert!(v[1].abs() < 1e-9 && v[2].abs() < 1e-9, "{v:?}");
        assert!(o.spread.iter().all(|s| *s < 1e-9));
    }

    #[test]
    fn a_turn_on_the_spot_is_not_a_forward_motion() {
        // Yawing at w with the wheels rolling each at its own speed (w x p along x): the base does
        // not move forward.
        let cfg = robot();
        let q = standing(&cfg);
        let w = 1.5;
        let c = wheel_centres(&cfg, &q);
        let mut dq = [0.0; NUM_JOINTS];
        for (i, p) in c.iter().enumerate() {
            // Ground speed of the wheel centre along x is -w * y; rolling speed r * (spin) with the
            // base's own pitch rate zero.
            dq[NUM_LEG_JOINTS + i] = -w * p[1] / cfg.wheel.radius;
        }
        let o =
            leg_wheel_odometry(&cfg, &q, &dq, [0.0, 0.0, w], [0.0, 0.0, -1.0], [true; 4]).unwrap();
        let v = o.velocity;
        assert!(v[0].abs() < 1e-9 && v[2].abs() < 1e-9, "{v:?}");
        // Sideways the wheels skid (w x p has a y part, w * x, of opposite signs front and rear):
        // their lateral estimates disagree by far more than their median, which the spread says.
        assert!(o.spread[1] > 0.2 && o.spread[1] > 5.0 * v[1].abs(), "{o:?}");
    }

    #[test]
    fn the_legs_own_motion_is_taken_out() {
        // Wheels locked to the ground (no roll), the knees extending: the wheel centres move in the
        // base frame, so the base moves the opposite way; a body pitched by the hips is accounted.
        let cfg = robot();
        let q = standing(&cfg);
        let mut dq = [0.0; NUM_JOINTS];
        for l in 0..4 {
            dq[3 * l + 1] = 0.5;
            // Counter-rotate the wheel so its total spin about y is zero (it does not roll).
            dq[NUM_LEG_JOINTS + l] = -0.5;
        }
        let o = leg_wheel_odometry(&cfg, &q, &dq, [0.0; 3], [0.0, 0.0, -1.0], [true; 4]).unwrap();
        let c0 = wheel_centres(&cfg, &q);
        let mut q1 = q;
        for l in 0..4 {
            q1[3 * l + 1] += 0.5 * 1e-4;
        }
        let c1 = wheel_centres(&cfg, &q1);
        let expect = scale(sub(c1[0], c0[0]), -1e4);
        for k in 0..3 {
            assert!(
                (o.velocity[k] - expect[k]).abs() < 1e-4,
                "{o:?} vs {expect:?}"
            );
        }
        assert!(
            o.velocity[0].abs() > 0.05,
            "the hips swing the wheels: {o:?}"
        );
    }

    #[test]
    fn one_wheel_spinning_in_the_air_does_not_pull_the_median() {
        let cfg = robot();
        let q = standing(&cfg);
        let mut dq = [0.0; NUM_JOINTS];
        for w in 0..NUM_WHEELS {
            dq[NUM_LEG_JOINTS + w] = 5.0;
        }
        dq[NUM_LEG_JOINTS + 2] = 40.0;
        let o = leg_wheel_odometry(&cfg, &q, &dq, [0.0; 3], [0.0, 0.0, -1.0], [true; 4]).unwrap();
        let v = 5.0 * cfg.wheel.radius;
        assert!((o.velocity[0] - v).abs() < 1e-9, "{o:?}");
        assert!((o.per_wheel[2][0] - 40.0 * cfg.wheel.radius).abs() < 1e-9);
        // Flagged off the ground it does not count at all; with no wheel down there is no estimate.
        let mut contact = [true; 4];
        contact[2] = false;
        let o = leg_wheel_odometry(&cfg, &q, &dq, [0.0; 3], [0.0, 0.0, -1.0], contact).unwrap();
        assert_eq!(o.wheels_used, 3);
        assert!(
            (o.velocity[0] - v).abs() < 1e-9 && o.spread[0] < 1e-9,
            "{o:?}"
        );
        assert!(
            leg_wheel_odometry(&cfg, &q, &dq, [0.0; 3], [0.0, 0.0, -1.0], [false; 4]).is_none()
        );
    }
}
