//! quadwheel-ros2: the onboard stack ([`quadwheel_nav::NavStack`]) as a ROS 2 node, in pure Rust
//! over `ros2-client` / RustDDS (no ROS install to build, no MuJoCo).
//!
//! - [`msgs`]: the standard messages as CDR-compatible serde structs (`sensor_msgs`,
//!   `geometry_msgs`, `nav_msgs`, `tf2_msgs`, `std_msgs`, `rosgraph_msgs`, `builtin_interfaces`).
//! - [`convert`]: pure conversions between those and the stack's types, with refusals naming the
//!   field.
//! - [`params`]: the node's parameters (TOML).
//! - [`node`]: [`run_node`], the node: subscribes depth, camera info, IMU, joint states, goal
//!   (and `/clock`), ticks the stack at 50 Hz, publishes `/cmd_vel`, `/odom`, `/tf`, `/map`,
//!   `/plan`, `/quadwheel/mode`.
//! - [`cdr`]: the CDR encoder ros2-client writes with, for tests and tools.
//!
//! Not here yet: `/joint_commands` (the policies inside the node need a MuJoCo-free observation
//! builder), the simulator bridge (`quadwheel ros2 sim`).

pub mod cdr;
pub mod convert;
pub mod msgs;
pub mod node;
pub mod params;

pub use convert::ConvertError;
pub use node::{load_prior_map, run_node, run_node_with, NodeError, NodeReport, StopFlag};
pub use params::{NodeParams, ParamsError};
