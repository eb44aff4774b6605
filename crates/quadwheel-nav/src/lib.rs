//! quadwheel-nav: NAV2's role, in pure Rust (no MuJoCo inside).
//!
//! - [`planner`]: cost-aware A* on the inflated 2D costmap, with cost-aware shortcutting and a
//!   gradient smoother; typed errors for a goal in an obstacle or unreachable.
//! - [`mppi`]: NAV2's MPPI controller (omnidirectional model, named weighted critics), f32 SoA
//!   buffers, no allocation per control cycle.
//! - [`bench`](mod@bench): the `quadwheel bench mppi` numbers (`hz`, `hz_simple`).
//! - [`rotation_shim`]: NAV2's rotation shim: turn on the spot towards the path (or the near goal)
//!   before MPPI drives, for a robot that cannot side-step.
//! - [`supervisor`]: the recovery-aware state machine (NAVIGATE / RECOVER / RELOCALIZE and NAV2's
//!   behaviours), pure logic.
//! - [`scene`]: synthetic indoor scenes (boxes) with analytic distance maps and NAV2 inflation, for
//!   tests, benches and the kinematic harness.
//! - [`stack`]: the onboard stack ([`NavStack`]): sensor messages in (depth, IMU, joint states, a
//!   goal), what the robot does next out (policy, velocity command, mode, plan, estimate); owns the
//!   localizer, the live map, the planner, MPPI and the supervisor; no simulator, no truth.
//! - [`kinematic`]: a point robot with the omni model that integrates commands, and a closed-loop
//!   planner + MPPI episode runner, with or without the supervisor and a scripted fall.
//!
//! The control loop (as [`kinematic::run_supervised_episode`] does it): every 20 ms tick feed
//! [`Supervisor::tick`]; while it is in NAVIGATE call [`Mppi::compute`] every `model_dt` (50 ms:
//! the warm start shifts one step per call) with the pose, measured body velocity, the latest
//! [`plan`] path, the goal and a local ESDF slice, and hold its command in between; replan when
//! the output's `replan` is set (1 Hz), `Mppi::reset` on `reset_controller`, and run the recovery
//! policy on [`supervisor::PolicyCommand::Recovery`].

pub mod bench;
pub mod kinematic;
pub mod mppi;
pub mod planner;
pub mod rotation_shim;
pub mod scene;
pub mod stack;
pub mod supervisor;
mod types;

pub use bench::{bench_mppi, BenchOptions, MppiBench};
pub use mppi::{CriticKind, Mppi, MppiConfig, MppiInputs, MppiStatus};
pub use planner::{nearest_point_index, path_length, plan, PlanError, PlannerConfig};
pub use rotation_shim::{RotationShim, RotationShimConfig};
pub use stack::{
    DepthOutcome, JointStates, NavStack, OdometryConfig, PoseSource, PriorMap, RecoveryCheckConfig,
    StackConfig, StackError, StackOutput,
};
pub use supervisor::{
    AbortCause, LocalizationStatus, Mode, PolicyCommand, Supervisor, SupervisorConfig,
    SupervisorInput, SupervisorOutput, Transition,
};
pub use types::{angle_diff, Pose2D, Twist};
