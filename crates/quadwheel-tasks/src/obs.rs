//! Observation terms (proprioception) read from the simulator. The terms, their noise and scales
//! and the actors' observation writers live in the MuJoCo-free [`quadwheel_policy::obs`], shared
//! with the onboard stack; this module fills [`Proprio`] from the simulator's state.

pub use quadwheel_policy::obs::{put, ObsNoise, ObsScales, Proprio};
use quadwheel_robot::NUM_JOINTS;
use quadwheel_sim::RobotSim;

/// The proprioception of `sim`'s robot, with joint positions relative to `default_q`.
pub fn read_proprio(sim: &RobotSim, default_q: &[f64; NUM_JOINTS]) -> Proprio {
    Proprio::new(
        sim.base_lin_vel(),
        sim.base_ang_vel(),
        sim.projected_gravity(),
        &sim.joint_pos(),
        &sim.joint_vel(),
        default_q,
    )
}
