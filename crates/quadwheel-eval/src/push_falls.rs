//! Start states for recovery from falls while walking: the locomotion policy walks the robot with a
//! random velocity command, a push (a sudden horizontal velocity, as `eval nav --push` gives) throws it
//! over, and the state at the instant the navigation supervisor would call a fall (`g_b.z` above
//! `fall_gravity_z`, or trunk contact) is kept. The paper's dataset holds settled drops only; a
//! recovery policy trained on those alone meets these moving, half-fallen states only in navigation.
//! They go into the same pose file format (header `source = "push-falls"`), made for the recovery
//! task's terrain, and `train recovery --poses A --poses B` mixes them in.

use crate::nav_policy::PolicyTracker;
use crate::nav_tracker::VelocityTracker;
use quadwheel_sim::{Ground, RobotSim, SimWorld, TerrainKind};
use quadwheel_tasks::poses::{random_tile_point, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How the pushes are made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushFallConfig {
    /// Tile kinds walked on, at difficulties up to `max_difficulty` (what the locomotion policy walks).
    pub kinds: Vec<TerrainKind>,
    pub max_difficulty: f64,
    /// Start within this distance of the tile centre (each axis), m.
    pub spread: f64,
    /// Walk this long before the push, s (uniform).
    pub walk_s: [f64; 2],
    /// Command ranges (vx, vy m/s; wz rad/s), uniform.
    pub vx: [f64; 2],
    pub vy: [f64; 2],
    pub wz: [f64; 2],
    /// Push speed, m/s (uniform; horizontal direction uniform), plus `push_up` m/s upward.
    pub push_speed: [f64; 2],
    pub push_up: f64,
    /// Push square to the robot's heading, to its left or right (as `eval nav --push` does)
    /// instead of in a uniformly random direction.
    pub lateral: bool,
    /// The supervisor's fall test: `g_b.z > fall_gravity_z` or trunk contact.
    pub fall_gravity_z: f64,
    /// A push that has not toppled the robot within this long gives no state, s.
    pub detect_s: f64,
}

impl Default for PushFallConfig {
    fn default() -> Self {
        PushFallConfig {
            kinds: vec![TerrainKind::Flat, TerrainKind::Slope, TerrainKind::Discrete],
            max_difficulty: 0.5,
            spread: 1.0,
            walk_s: [0.5, 2.0],
            vx: [-1.0, 2.0],
            vy: [-0.5, 0.5],
            wz: [-1.0, 1.0],
            push_speed: [2.0, 4.0],
            push_up: 0.5,
            lateral: false,
            fall_gravity_z: -0.5,
            detect_s: 2.0,
        }
    }
}

/// One attempt: stream `index` of `seed` picks the tile, start, command and push. `None` when the
/// robot fell before the push (the walk failed), the push did not topple it, or the sim failed.
pub fn push_fall_once(
    sim: &mut RobotSim,
    world: &SimWorld,
    walker: &mut PolicyTracker,
    cfg: &PushFallConfig,
    seed: u64,
    index: u64,
) -> Option<Pose> {
    let Ground::Terrain(terrain) = world.ground.as_ref() else {
        return None;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let (tile_ix, x, y) = random_tile_point(terrain, &mut rng, cfg.spread, |t| {
        cfg.kinds.contains(&t.kind) && t.difficulty <= cfg.max_difficulty
    })?;
    let yaw: f64 = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    let z = terrain.height_at(x, y) + world.robot.nominal_base_height() + 0.03;
    sim.set_pose(
        [x, y, z],
        [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
        &world.robot.default_joint_pos(),
    );
    walker.reset();
    walker.reseed(seed ^ index.rotate_left(17));
    let cmd = [
        rng.gen_range(cfg.vx[0]..=cfg.vx[1]),
        rng.gen_range(cfg.vy[0]..=cfg.vy[1]),
        rng.gen_range(cfg.wz[0]..=cfg.wz[1]),
    ];
    let dt = world.physics.control_dt();
    let fallen = |sim: &RobotSim| {
        sim.projected_gravity()[2] > cfg.fall_gravity_z || sim.contacts.trunk_contact
    };
    let walk_steps = (rng.gen_range(cfg.walk_s[0]..=cfg.walk_s[1]) / dt).round() as usize;
    for _ in 0..walk_steps {
        let t = walker.targets(sim, cmd);
        if !sim.control_step(&t) || fallen(sim) {
            return None;
        }
    }
    let mut dir: f64 = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    if cfg.lateral {
        dir = sim.yaw() + dir.signum() * std::f64::consts::FRAC_PI_2;
    }
    let speed = rng.gen_range(cfg.push_speed[0]..=cfg.push_speed[1]);
    sim.push([speed * dir.cos(), speed * dir.sin(), cfg.push_up]);
    for _ in 0..(cfg.detect_s / dt).round() as usize {
        let t = walker.targets(sim, cmd);
        if !sim.control_step(&t) {
            return None;
        }
        if fallen(sim) {
            let (qpos, qvel) = sim.state();
            return Some(Pose {
                tile: tile_ix as u32,
                qpos,
                qvel,
            });
        }
    }
    None
}
