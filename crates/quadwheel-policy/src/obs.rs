//! Observation terms (proprioception) in the project's joint order, and the actors' observation
//! writers. The training environments, the evaluations and the onboard stack all write a policy's
//! observation through these functions, so a policy sees the same thing everywhere.

use quadwheel_robot::{NUM_JOINTS, NUM_LEG_JOINTS};
use serde::{Deserialize, Serialize};

/// Values in a proprioceptive actor frame (paper Table I): 3 + 3 + 3 + 16 + 16 + 16 = 57.
pub const PROPRIO_OBS: usize = 9 + 3 * NUM_JOINTS;

/// Uniform noise U[-n, n] per term (the paper's Table I) and scales applied after noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsNoise {
    pub enabled: bool,
    pub base_lin_vel: f32,
    pub base_ang_vel: f32,
    pub projected_gravity: f32,
    pub joint_pos: f32,
    pub joint_vel: f32,
    pub height_scan: f32,
}

impl Default for ObsNoise {
    fn default() -> Self {
        ObsNoise {
            enabled: true,
            base_lin_vel: 0.1,
            base_ang_vel: 0.2,
            projected_gravity: 0.05,
            joint_pos: 0.01,
            joint_vel: 1.5,
            height_scan: 0.1,
        }
    }
}

/// Scales applied to observation terms (robot_lab: ang_vel x0.25, joint_vel x0.05).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsScales {
    pub base_lin_vel: f32,
    pub base_ang_vel: f32,
    pub joint_vel: f32,
}

impl Default for ObsScales {
    fn default() -> Self {
        ObsScales {
            base_lin_vel: 1.0,
            base_ang_vel: 0.25,
            joint_vel: 0.05,
        }
    }
}

/// Proprioceptive readings of one robot, before noise. In the simulator they are read from the
/// state; on the robot they come from the IMU (gyro), the attitude estimate (projected gravity),
/// the velocity estimate (base linear velocity) and the joint encoders.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proprio {
    /// Base linear velocity in the base frame (m/s).
    pub base_lin_vel: [f64; 3],
    /// Base angular velocity in the base frame (rad/s).
    pub base_ang_vel: [f64; 3],
    /// The unit gravity direction in the base frame (0, 0, -1 upright).
    pub projected_gravity: [f64; 3],
    /// Joint positions relative to the default pose, wheel entries zeroed (wheel angles are unbounded).
    pub joint_pos_rel: [f64; NUM_JOINTS],
    /// Joint velocities (rad/s).
    pub joint_vel: [f64; NUM_JOINTS],
}

impl Proprio {
    /// From raw joint positions (`q`, project order): legs relative to `default_q`, wheels zeroed.
    pub fn new(
        base_lin_vel: [f64; 3],
        base_ang_vel: [f64; 3],
        projected_gravity: [f64; 3],
        q: &[f64; NUM_JOINTS],
        qd: &[f64; NUM_JOINTS],
        default_q: &[f64; NUM_JOINTS],
    ) -> Self {
        let mut rel = [0.0; NUM_JOINTS];
        for i in 0..NUM_LEG_JOINTS {
            rel[i] = q[i] - default_q[i];
        }
        Proprio {
            base_lin_vel,
            base_ang_vel,
            projected_gravity,
            joint_pos_rel: rel,
            joint_vel: *qd,
        }
    }
}

/// Writes values with noise U[-n, n] (when `n > 0` and a rng is given) times `scale`, advancing `k`.
pub fn put<R: rand::Rng>(
    out: &mut [f32],
    k: &mut usize,
    values: &[f64],
    n: f32,
    scale: f32,
    rng: Option<&mut R>,
) {
    match rng {
        Some(rng) if n > 0.0 => {
            for v in values {
                out[*k] = (*v as f32 + rng.gen_range(-n..=n)) * scale;
                *k += 1;
            }
        }
        _ => {
            for v in values {
                out[*k] = *v as f32 * scale;
                *k += 1;
            }
        }
    }
}

/// The recovery actor's proprioceptive frame (paper Table I, 57 values): base linear and angular
/// velocity, projected gravity, joint positions and velocities, each with its noise when `rng` is
/// given and `noise.enabled`, then the last action. Returns the number of values written.
pub fn recovery_frame<R: rand::Rng>(
    p: &Proprio,
    last_action: &[f32; NUM_JOINTS],
    noise: &ObsNoise,
    scales: &ObsScales,
    rng: Option<&mut R>,
    out: &mut [f32],
) -> usize {
    let (n, s) = (noise, scales);
    let mut rng = if n.enabled { rng } else { None };
    let mut k = 0;
    put(
        out,
        &mut k,
        &p.base_lin_vel,
        n.base_lin_vel,
        s.base_lin_vel,
        rng.as_deref_mut(),
    );
    put(
        out,
        &mut k,
        &p.base_ang_vel,
        n.base_ang_vel,
        s.base_ang_vel,
        rng.as_deref_mut(),
    );
    put(
        out,
        &mut k,
        &p.projected_gravity,
        n.projected_gravity,
        1.0,
        rng.as_deref_mut(),
    );
    put(
        out,
        &mut k,
        &p.joint_pos_rel,
        n.joint_pos,
        1.0,
        rng.as_deref_mut(),
    );
    put(out, &mut k, &p.joint_vel, n.joint_vel, s.joint_vel, rng);
    out[k..k + NUM_JOINTS].copy_from_slice(last_action);
    k + NUM_JOINTS
}

/// The locomotion actor's observation (57 values): base angular velocity, projected gravity, the
/// velocity command (never noised), joint positions and velocities, then the last action; noise
/// as in [`recovery_frame`]. Returns the number of values written.
pub fn locomotion_frame<R: rand::Rng>(
    p: &Proprio,
    command: &[f64; 3],
    last_action: &[f32],
    noise: &ObsNoise,
    scales: &ObsScales,
    rng: Option<&mut R>,
    obs: &mut [f32],
) -> usize {
    let (n, s) = (noise, scales);
    let mut k = 0;
    let mut rng = if n.enabled { rng } else { None };
    put(
        obs,
        &mut k,
        &p.base_ang_vel,
        n.base_ang_vel,
        s.base_ang_vel,
        rng.as_deref_mut(),
    );
    put(
        obs,
        &mut k,
        &p.projected_gravity,
        n.projected_gravity,
        1.0,
        rng.as_deref_mut(),
    );
    put::<R>(obs, &mut k, command, 0.0, 1.0, None);
    put(
        obs,
        &mut k,
        &p.joint_pos_rel,
        n.joint_pos,
        1.0,
        rng.as_deref_mut(),
    );
    put(obs, &mut k, &p.joint_vel, n.joint_vel, s.joint_vel, rng);
    obs[k..k + NUM_JOINTS].copy_from_slice(&last_action[..NUM_JOINTS]);
    k + NUM_JOINTS
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;

    fn state() -> Proprio {
        let q: [f64; NUM_JOINTS] = std::array::from_fn(|i| 0.1 * i as f64);
        let qd: [f64; NUM_JOINTS] = std::array::from_fn(|i| -(i as f64));
        Proprio::new(
            [1.0, 2.0, 3.0],
            [4.0, 8.0, 12.0],
            [0.0, 0.0, -1.0],
            &q,
            &qd,
            &[0.0; NUM_JOINTS],
        )
    }

    #[test]
    fn wheel_angles_are_zeroed_and_legs_relative() {
        let q = [0.5; NUM_JOINTS];
        let dq: [f64; NUM_JOINTS] = std::array::from_fn(|i| 0.1 * i as f64);
        let p = Proprio::new([0.0; 3], [0.0; 3], [0.0; 3], &q, &[0.0; NUM_JOINTS], &dq);
        for i in 0..NUM_LEG_JOINTS {
            assert!((p.joint_pos_rel[i] - (0.5 - 0.1 * i as f64)).abs() < 1e-12);
        }
        assert!(p.joint_pos_rel[NUM_LEG_JOINTS..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn recovery_frame_layout_and_scales() {
        let p = state();
        let last = [0.5f32; NUM_JOINTS];
        let mut out = [0.0f32; PROPRIO_OBS];
        let n = recovery_frame::<ChaCha8Rng>(
            &p,
            &last,
            &ObsNoise::default(),
            &ObsScales::default(),
            None,
            &mut out,
        );
        assert_eq!(n, PROPRIO_OBS);
        assert_eq!(&out[..3], &[1.0, 2.0, 3.0]);
        assert_eq!(&out[3..6], &[1.0, 2.0, 3.0], "ang_vel x 0.25");
        assert_eq!(&out[6..9], &[0.0, 0.0, -1.0]);
        assert!((out[9 + 15] - 0.0).abs() < 1e-7, "wheel angle zeroed");
        assert!((out[25 + 1] - (-0.05)).abs() < 1e-7, "joint_vel x 0.05");
        assert_eq!(&out[41..], &[0.5; NUM_JOINTS]);
    }

    #[test]
    fn locomotion_frame_puts_the_command_third_and_noise_only_where_enabled() {
        let p = state();
        let mut clean = [0.0f32; PROPRIO_OBS];
        let mut noisy = [0.0f32; PROPRIO_OBS];
        let (n, s) = (ObsNoise::default(), ObsScales::default());
        let cmd = [0.7, -0.2, 0.3];
        locomotion_frame::<ChaCha8Rng>(&p, &cmd, &[0.0; 16], &n, &s, None, &mut clean);
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        locomotion_frame(&p, &cmd, &[0.0; 16], &n, &s, Some(&mut rng), &mut noisy);
        assert_eq!(&clean[6..9], &[0.7, -0.2, 0.3]);
        assert_eq!(&noisy[6..9], &clean[6..9], "the command carries no noise");
        assert_ne!(&noisy[..6], &clean[..6]);
        assert_eq!(
            &noisy[41..],
            &clean[41..],
            "the last action carries no noise"
        );
    }
}
