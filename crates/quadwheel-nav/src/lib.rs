//! quadwheel-nav: NAV2's role, in pure Rust (no MuJoCo inside).
//!
//! - [`planner`]: cost-aware A* on the inflated 2D costmap, with cost-aware shortcutting and a
//!   gradient smoother; typed errors for a goal in an obstacle or unreachable.
//! - [`mppi`]: NAV2's MPPI controller (omnidirectional model, named weighted critics), f32 SoA
//!   buffers, no allocation per control cycle.
//! - [`bench`]: the `quadwheel bench mppi` numbers (`hz`, `hz_simple`).
//! - [`supervisor`]: the recovery-aware state machine (NAVIGATE / RECOVER / RELOCALIZE and NAV2's
//!   behaviours), pure logic.
//! - [`scene`]: synthetic indoor scenes (boxes) with analytic distance maps and NAV2 inflation, for
//!   tests, benches and the kinematic harness.
//! - [`kinematic`]: a point robot with the omni model that integrates commands, and a closed-loop
//!   planner + MPPI episode runner.

pub mod bench;
pub mod kinematic;
pub mod mppi;
pub mod planner;
pub mod scene;
pub mod supervisor;
mod types;

pub use mppi::{CriticKind, Mppi, MppiConfig, MppiStatus};
pub use planner::{plan, PlanError, PlannerConfig};
pub use supervisor::{Supervisor, SupervisorConfig, SupervisorInput, SupervisorOutput};
pub use types::{angle_diff, Pose2D, Twist};
