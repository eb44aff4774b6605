//! quadwheel-robot: the wheeled quadruped's description (parameters in TOML -> MJCF), the one joint
//! order used everywhere, and the world-file format. No MuJoCo in here: it only writes XML text.

pub mod config_check;
pub mod fsutil;
pub mod mjcf;
pub mod odometry;
pub mod robot;
pub mod targets;
pub mod world;
pub mod worldgen;

pub use robot::{
    JointKind, RobotConfig, RobotError, JOINT_NAMES, LEG_NAMES, NUM_JOINTS, NUM_LEG_JOINTS,
    NUM_WHEELS,
};
pub use targets::JointTargets;
pub use world::{World, WorldBox, WorldError};
pub use worldgen::{
    generate, route_length, shortest_route, to_toml, GenConfig, GenError, GeneratedWorld, Route,
    WorldKind,
};
