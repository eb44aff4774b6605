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
//! - [`mod@bench`]: `quadwheel bench mapping`.
//!
//! ```
//! use quadwheel_map::synthetic::{camera_pose, render_depth, Scene};
//! use quadwheel_map::{CameraIntrinsics, MapConfig, SignedDistanceField, VoxelMap};
//! use nalgebra::Point3;
//!
//! let scene = Scene::indoor_room(2);
//! let intr = CameraIntrinsics::from_hfov(160, 120, 1.5);
//! let mut map = VoxelMap::new(MapConfig::default());
//! let pose = camera_pose([0.0, 0.0, 0.35], 0.0, 0.15); // T_world_camera, optical frame
//! map.integrate(&render_depth(&scene, &intr, &pose), &pose);
//! map.update_esdf();
//! let costmap = map.global_costmap(); // NAV2 costs, 255 = unknown
//! assert!(costmap.width > 0);
//! // 0.1 m in front of the +x wall's inner face (x = 4), straight ahead of the camera.
//! let d = map.distance(&Point3::new(3.9, 0.0, 0.4)).expect("observed");
//! assert!((d - 0.1).abs() < 0.05, "{d}");
//! ```
//!
//! Gotchas: the TSDF is projective (distance along the optical axis, larger than the Euclidean
//! distance at grazing angles; use its zero crossing, or the ESDF, for metric distance); by
//! default only the truncation band is allocated, so a live map only clears obstacles that moved
//! away if [`TsdfConfig::free_space_carving`] is set (e.g. 1-3 m).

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
pub use msgs::{CameraIntrinsics, DepthImage, ImuSample, OdometrySample};
pub use synthetic::{render_depth, Scene, SceneBox};
pub use tsdf::{TsdfConfig, TsdfLayer};

use nalgebra::{Point3, Vector3};

/// Shortest signed angular difference `a - b`, wrapped to [-pi, pi] (rad). Here, below both
/// localization and navigation, so the two share one wrap.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = a - b;
    d - (d / std::f64::consts::TAU).round() * std::f64::consts::TAU
}

/// A signed distance field queried in the world frame: what localization registers against and
/// what local obstacle critics read. Implemented by the ESDF (and TSDF near surfaces).
pub trait SignedDistanceField {
    /// Signed distance (m) to the nearest surface at `p`, `None` where unknown/unobserved.
    fn distance(&self, p: &Point3<f64>) -> Option<f64>;
    /// Distance and its spatial gradient (unit-ish normal pointing away from the surface), `None`
    /// where unknown or the gradient cannot be formed.
    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)>;
    /// Horizontal extent `[x0, y0, x1, y1]` (m) of where the field is known; `None` when unbounded
    /// or not known (a global relocalisation search then has nowhere to look).
    fn horizontal_bounds(&self) -> Option<[f64; 4]> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::angle_diff;
    use std::f64::consts::PI;

    #[test]
    fn angle_diff_wraps_to_the_short_way_round() {
        assert!((angle_diff(0.1, -0.1) - 0.2).abs() < 1e-12);
        // Across the +-pi seam: 3.0 and -3.0 are 0.28 rad apart, not 6.
        assert!((angle_diff(3.0, -3.0) - (6.0 - 2.0 * PI)).abs() < 1e-12);
        assert!((angle_diff(-3.0, 3.0) + (6.0 - 2.0 * PI)).abs() < 1e-12);
        // Whole turns vanish.
        assert!(angle_diff(0.5 + 4.0 * PI, 0.5).abs() < 1e-9);
        assert!(angle_diff(7.0, 0.0).abs() <= PI);
    }
}
