//! Observation terms (proprioception) in the project's joint order.

use quadwheel_robot::{NUM_JOINTS, NUM_LEG_JOINTS};
use quadwheel_sim::RobotSim;
use serde::{Deserialize, Serialize};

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

/// Proprioceptive readings of one env, before noise.
pub struct Proprio {
    pub base_lin_vel: [f64; 3],
    pub base_ang_vel: [f64; 3],
    pub projected_gravity: [f64; 3],
    /// Joint positions relative to the default pose, wheel entries zeroed (wheel angles are unbounded).
    pub joint_pos_rel: [f64; NUM_JOINTS],
    pub joint_vel: [f64; NUM_JOINTS],
}

impl Proprio {
    pub fn read(sim: &RobotSim, default_q: &[f64; NUM_JOINTS]) -> Self {
        let q = sim.joint_pos();
        let mut rel = [0.0; NUM_JOINTS];
        for i in 0..NUM_LEG_JOINTS {
            rel[i] = q[i] - default_q[i];
        }
        Proprio {
            base_lin_vel: sim.base_lin_vel(),
            base_ang_vel: sim.base_ang_vel(),
            projected_gravity: sim.projected_gravity(),
            joint_pos_rel: rel,
            joint_vel: sim.joint_vel(),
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
