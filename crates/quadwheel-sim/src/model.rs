//! Assembles a MuJoCo model: the robot (from its parameters) in a world (a terrain grid or a
//! world file's boxes), physics options from [`PhysicsConfig`].

use crate::terrain::Terrain;
use crate::SimError;
use mujoco_rs::prelude::MjModel;
use quadwheel_robot::mjcf::{self, WORLD_CONAFFINITY, WORLD_CONTYPE};
use quadwheel_robot::{RobotConfig, World};
use serde::{Deserialize, Serialize};
use std::fmt::Write;
use std::sync::Arc;

/// Physics timing and solver settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsConfig {
    /// Physics step, s.
    pub dt: f64,
    /// Physics steps per control step (50 Hz control at dt 0.005 and decimation 4).
    pub decimation: usize,
    pub solver_iterations: usize,
    pub ls_iterations: usize,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 0.005,
            decimation: 4,
            solver_iterations: 8,
            ls_iterations: 8,
        }
    }
}

impl PhysicsConfig {
    /// Control period, s.
    pub fn control_dt(&self) -> f64 {
        self.dt * self.decimation as f64
    }
}

/// What the robot stands in.
#[derive(Debug, Clone)]
pub enum Ground {
    Terrain(Terrain),
    World(World),
}

impl Ground {
    /// Surface height under (x, y) (boxes of a world count as obstacles, not ground: 0).
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        match self {
            Ground::Terrain(t) => t.height_at(x, y),
            Ground::World(_) => 0.0,
        }
    }
}

/// Full MJCF text of robot + ground.
pub fn build_mjcf(robot: &RobotConfig, ground: &Ground, physics: &PhysicsConfig) -> String {
    build_mjcf_with(robot, None, ground, physics)
}

/// As [`build_mjcf`], with the robot's `<body name="base">` element taken from a user's MJCF
/// fragment instead of generated from the parameters (which still give the actuation: gains, torque
/// caps, default pose). The motors and IMU sensors are generated for the named joints and site.
pub fn build_mjcf_with(
    robot: &RobotConfig,
    user_body: Option<&str>,
    ground: &Ground,
    physics: &PhysicsConfig,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, r#"<mujoco model="quadwheel">"#);
    let _ = writeln!(s, r#"<compiler angle="radian" autolimits="true"/>"#);
    let _ = writeln!(
        s,
        r#"<option timestep="{}" integrator="implicitfast" cone="pyramidal" iterations="{}" ls_iterations="{}"><flag energy="disable"/></option>"#,
        physics.dt, physics.solver_iterations, physics.ls_iterations
    );
    let _ = writeln!(s, r#"<size memory="4M"/>"#);
    s.push_str(&mjcf::robot_defaults_xml(robot));
    let _ = writeln!(s, "<asset>");
    if let Ground::Terrain(t) = ground {
        s.push_str(&t.assets_xml());
    }
    let _ = writeln!(s, "</asset>");
    let _ = writeln!(s, "<worldbody>");
    let fr = match ground {
        Ground::Terrain(t) => t.config.friction,
        Ground::World(w) => w.ground.friction,
    };
    let _ = writeln!(
        s,
        r#"<geom name="floor" type="plane" size="0 0 1" contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}" friction="{fr} 0.005 0.0001" group="0"/>"#
    );
    match ground {
        Ground::Terrain(t) => s.push_str(&t.bodies_xml(WORLD_CONTYPE, WORLD_CONAFFINITY)),
        Ground::World(w) => {
            for (i, b) in w.boxes.iter().enumerate() {
                let _ = writeln!(
                    s,
                    r#"<body name="box{i}" pos="{} {} {}" euler="0 0 {}"><geom type="box" size="{} {} {}" contype="{WORLD_CONTYPE}" conaffinity="{WORLD_CONAFFINITY}" group="0" rgba="0.3 0.4 0.8 1"/></body>"#,
                    b.center[0],
                    b.center[1],
                    b.center[2],
                    b.yaw,
                    b.size[0] / 2.0,
                    b.size[1] / 2.0,
                    b.size[2] / 2.0
                );
            }
        }
    }
    match user_body {
        Some(body) => s.push_str(body),
        None => s.push_str(&mjcf::robot_body_xml(
            robot,
            robot.nominal_base_height() + 0.05,
        )),
    }
    let _ = writeln!(s, "</worldbody>");
    s.push_str(&mjcf::robot_actuators_sensors_xml(robot));
    let _ = writeln!(s, "</mujoco>");
    s
}

/// Compiles the model; MuJoCo's message on failure.
pub fn compile(xml: &str) -> Result<Arc<MjModel>, SimError> {
    MjModel::from_xml_string(xml)
        .map(Arc::new)
        .map_err(|e| SimError::Compile(e.to_string()))
}
