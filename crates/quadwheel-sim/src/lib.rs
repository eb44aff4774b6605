//! quadwheel-sim: the wheeled quadruped in MuJoCo. A [`SimWorld`] compiles robot + ground once and
//! hands out [`RobotSim`]s (one `MjData` each over the shared model) that the tasks step in
//! parallel. Terrains, sensors, actuation, domain randomisation hooks and the `bench sim` live here.

pub mod bench;
pub mod mj;
pub mod model;
pub mod robot_sim;
pub mod sensors;
pub mod terrain;
pub mod vec;

pub use model::{Ground, PhysicsConfig};
pub use robot_sim::{ActuationScale, ContactState, JointTargets, RobotIndex, RobotSim};
pub use terrain::{Terrain, TerrainConfig, TerrainKind};

use mujoco_rs::prelude::MjModel;
use quadwheel_robot::RobotConfig;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("MuJoCo could not compile the model: {0}")]
    Compile(String),
    #[error("the model has no object named `{0}` (a user MJCF must name it)")]
    MissingName(String),
    #[error("user robot MJCF: {0}")]
    UserMjcf(String),
    #[error("state size mismatch: model has nq={nq} nv={nv}, got {got_q} and {got_v}")]
    StateSize {
        nq: usize,
        nv: usize,
        got_q: usize,
        got_v: usize,
    },
}

/// A compiled world shared by many envs.
#[derive(Clone)]
pub struct SimWorld {
    pub model: Arc<MjModel>,
    pub index: Arc<RobotIndex>,
    pub robot: Arc<RobotConfig>,
    pub ground: Arc<Ground>,
    pub physics: PhysicsConfig,
    pub xml: Arc<String>,
}

impl SimWorld {
    pub fn new(
        robot: RobotConfig,
        ground: Ground,
        physics: PhysicsConfig,
    ) -> Result<Self, SimError> {
        let xml = model::build_mjcf(&robot, &ground, &physics);
        let model = model::compile(&xml)?;
        let index = Arc::new(RobotIndex::of(&model)?);
        Ok(SimWorld {
            model,
            index,
            robot: Arc::new(robot),
            ground: Arc::new(ground),
            physics,
            xml: Arc::new(xml),
        })
    }

    /// A world around a user's own robot: `mjcf_body` is a file holding the robot's
    /// `<body name="base">` element (free joint, the 16 joints of the project's order, wheel
    /// collision geoms `<LEG>_wheel`, a `trunk` geom and an `imu` site). It is refused, naming what
    /// is missing, before MuJoCo sees it. `robot` gives the actuation and the default pose.
    pub fn with_user_mjcf(
        robot: RobotConfig,
        mjcf_body: &std::path::Path,
        ground: Ground,
        physics: PhysicsConfig,
    ) -> Result<Self, SimError> {
        let p = mjcf_body.display().to_string();
        let body = std::fs::read_to_string(mjcf_body)
            .map_err(|e| SimError::UserMjcf(format!("cannot read {p}: {e}")))?;
        quadwheel_robot::mjcf::validate_user_body(&body, &p)
            .map_err(|e| SimError::UserMjcf(e.to_string()))?;
        let xml = model::build_mjcf_with(&robot, Some(&body), &ground, &physics);
        let model = model::compile(&xml)?;
        let index = Arc::new(RobotIndex::of(&model)?);
        Ok(SimWorld {
            model,
            index,
            robot: Arc::new(robot),
            ground: Arc::new(ground),
            physics,
            xml: Arc::new(xml),
        })
    }

    /// A new simulation state of this world, robot in the default pose at the origin.
    pub fn make_sim(&self) -> Result<RobotSim, SimError> {
        RobotSim::new(
            self.model.clone(),
            self.index.clone(),
            self.robot.clone(),
            self.physics.clone(),
        )
    }
}
