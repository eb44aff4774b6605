//! quadwheel-map: nvblox's role. Block-sparse TSDF, ESDF, 2D slice and costmaps, built from depth
//! frames with known camera poses. Knows nothing of MuJoCo: it takes sensor messages
//! ([`msgs::DepthImage`], [`msgs::CameraIntrinsics`], a camera pose) so the same code runs on a robot.
//!
//! - [`tsdf`]: block-sparse projective TSDF ([`TsdfLayer`]).
//! - [`esdf`]: incremental ESDF from the TSDF ([`EsdfLayer`]).
//! - [`costmap`]: [`Costmap2D`], [`DistanceMap2D`], the 2D slice, NAV2 inflation, global/local costmaps.
//! - [`map`]: [`VoxelMap`] = TSDF + ESDF + configuration ([`MapConfig`]).
//! - [`mapfile`]: versioned binary map files.
//! - [`viz`]: PNG and PLY output.
//! - [`synthetic`]: analytic box scenes and an exact depth renderer.
//! - [`bench`]: `quadwheel bench mapping`.

pub mod bench;
pub mod costmap;
pub mod esdf;
pub mod hash;
pub mod map;
pub mod mapfile;
pub mod msgs;
pub mod synthetic;
pub mod tsdf;
pub mod viz;

pub use costmap::{Costmap2D, DistanceMap2D, InflationConfig, Slice2D, SliceConfig, UnknownPolicy};
pub use esdf::{EsdfConfig, EsdfLayer};
pub use map::{MapBuildReport, MapConfig, MapOutputError, VoxelMap};
pub use mapfile::MapFileError;
pub use msgs::{CameraIntrinsics, DepthImage, ImuSample};
pub use synthetic::{render_depth, Scene, SceneBox};
pub use tsdf::{TsdfConfig, TsdfLayer};

use nalgebra::{Point3, Vector3};

/// A signed distance field queried in the world frame: what localization registers against and
/// what local obstacle critics read. Implemented by the ESDF (and TSDF near surfaces).
pub trait SignedDistanceField {
    /// Signed distance (m) to the nearest surface at `p`, `None` where unknown/unobserved.
    fn distance(&self, p: &Point3<f64>) -> Option<f64>;
    /// Distance and its spatial gradient (unit-ish normal pointing away from the surface), `None`
    /// where unknown or the gradient cannot be formed.
    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)>;
}
