//! quadwheel-eval: the paper's experiments on the simulated robot, glued from the sim, task,
//! mapping, localization and navigation crates: prior-map building, localization RMSE with and
//! without the IMU, A-to-B navigation trials, locomotion tracking and terrain robustness.

pub mod localization;
pub mod locomotion;
pub mod mapbuild;
pub mod nav;
pub mod nav_policy;
pub mod nav_records;
pub mod nav_tracker;
pub mod plot;
pub mod push_falls;
pub mod recording;
pub mod recovery;
pub mod report;
pub mod suite;
