//! quadwheel-map: nvblox's role. Block-sparse TSDF, ESDF, 2D slice and costmaps, built from depth
//! frames with known camera poses. Knows nothing of MuJoCo: it takes sensor messages
//! ([`msgs::DepthImage`], [`msgs::CameraIntrinsics`], a camera pose) so the same code runs on a robot.

pub mod costmap;
pub mod msgs;

pub use costmap::{Costmap2D, DistanceMap2D};
pub use msgs::{CameraIntrinsics, DepthImage, ImuSample};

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
