//! Synthetic indoor scenes made of boxes (walls and obstacles), with an analytic Euclidean
//! distance field, the ESDF's 2D slice ([`DistanceMap2D`]) and a NAV2-inflated [`Costmap2D`].
//! Used by tests, the MPPI bench and the kinematic harness; also [`inflate`] turns any distance
//! map into NAV2 costs.

use quadwheel_map::{Costmap2D, DistanceMap2D};
use serde::{Deserialize, Serialize};

use crate::types::Pose2D;

/// NAV2 cost of a free cell.
pub const FREE: u8 = 0;
/// NAV2 cost of a cell within the robot's inscribed radius of an obstacle.
pub const INSCRIBED: u8 = 253;
/// NAV2 cost of an obstacle cell.
pub const LETHAL: u8 = 254;
/// NAV2 cost of an unknown cell.
pub const UNKNOWN: u8 = 255;
/// Highest inflated (non-inscribed) NAV2 cost.
pub const MAX_NON_OBSTACLE: u8 = 252;

/// A box footprint in the plane: centre, full extents (x, y in its own frame) and yaw (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxObstacle {
    pub center: [f64; 2],
    pub size: [f64; 2],
    pub yaw: f64,
}

impl BoxObstacle {
    /// A box from centre, full size and yaw.
    pub const fn new(center: [f64; 2], size: [f64; 2], yaw: f64) -> Self {
        Self { center, size, yaw }
    }

    /// Euclidean distance from (x, y) to the box, 0 inside.
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let dx = x - self.center[0];
        let dy = y - self.center[1];
        // Into the box frame.
        let lx = c * dx + s * dy;
        let ly = -s * dx + c * dy;
        let qx = (lx.abs() - 0.5 * self.size[0]).max(0.0);
        let qy = (ly.abs() - 0.5 * self.size[1]).max(0.0);
        qx.hypot(qy)
    }
}

/// An indoor scene: boxes, a start pose and a goal pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndoorScene {
    pub boxes: Vec<BoxObstacle>,
    pub start: Pose2D,
    pub goal: Pose2D,
    /// Lower-left and upper-right corners of the area to grid.
    pub bounds: [[f64; 2]; 2],
}

impl IndoorScene {
    /// The paper's scenario (as `worlds/indoor_ab.toml`): an 18 m x 6 m hall, A = (0, 0) and
    /// B = (14, 0), three 0.8 m boxes turned 45 degrees on the route.
    pub fn paper() -> Self {
        let wall = |c: [f64; 2], s: [f64; 2]| BoxObstacle::new(c, s, 0.0);
        let rhombus = |c: [f64; 2]| BoxObstacle::new(c, [0.8, 0.8], 0.785);
        Self {
            boxes: vec![
                wall([7.0, 3.1], [18.4, 0.2]),
                wall([7.0, -3.1], [18.4, 0.2]),
                wall([-2.1, 0.0], [0.2, 6.4]),
                wall([16.1, 0.0], [0.2, 6.4]),
                rhombus([3.5, 0.2]),
                rhombus([7.0, -0.6]),
                rhombus([10.5, 0.5]),
            ],
            start: Pose2D::new(0.0, 0.0, 0.0),
            goal: Pose2D::new(14.0, 0.0, 0.0),
            bounds: [[-2.5, -3.5], [16.5, 3.5]],
        }
    }

    /// Distance from (x, y) to the nearest box (0 inside one, `f64::INFINITY` with no boxes).
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        self.boxes
            .iter()
            .map(|b| b.distance(x, y))
            .fold(f64::INFINITY, f64::min)
    }

    /// The ESDF 2D slice over the scene's bounds at `resolution` (distances at cell centres).
    pub fn distance_map(&self, resolution: f64) -> DistanceMap2D {
        let [lo, hi] = self.bounds;
        let w = ((hi[0] - lo[0]) / resolution).ceil().max(1.0) as usize;
        let h = ((hi[1] - lo[1]) / resolution).ceil().max(1.0) as usize;
        self.distance_map_window(lo, resolution, w, h)
    }

    /// A local ESDF slice: `width` x `height` cells from `origin` (lower-left corner).
    pub fn distance_map_window(
        &self,
        origin: [f64; 2],
        resolution: f64,
        width: usize,
        height: usize,
    ) -> DistanceMap2D {
        let mut dm = DistanceMap2D::new(origin, resolution, width, height, f32::INFINITY);
        for cy in 0..height {
            for cx in 0..width {
                let (x, y) = dm.cell_center(cx, cy);
                dm.data[cy * width + cx] = self.distance(x, y) as f32;
            }
        }
        dm
    }

    /// A local ESDF slice of `size` metres square centred on (x, y).
    pub fn local_distance_map(&self, x: f64, y: f64, size: f64, resolution: f64) -> DistanceMap2D {
        let n = (size / resolution).round().max(1.0) as usize;
        let origin = [
            x - 0.5 * n as f64 * resolution,
            y - 0.5 * n as f64 * resolution,
        ];
        self.distance_map_window(origin, resolution, n, n)
    }
}

/// NAV2's inflation layer on a distance map: distance 0 (an obstacle cell) is lethal, within
/// `inscribed_radius` inscribed, then `252 * exp(-cost_scaling_factor * (d - inscribed))` out to
/// `inflation_radius`, free beyond. Cells whose distance is NaN are unknown.
pub fn inflate(
    dm: &DistanceMap2D,
    inscribed_radius: f64,
    inflation_radius: f64,
    cost_scaling_factor: f64,
) -> Costmap2D {
    let mut cm = Costmap2D::new(dm.origin, dm.resolution, dm.width, dm.height, FREE);
    // A cell whose centre is closer than half a diagonal to a surface contains the surface.
    let lethal_below = 0.5 * dm.resolution;
    for (c, &d) in cm.data.iter_mut().zip(dm.data.iter()) {
        let d = f64::from(d);
        *c = if d.is_nan() {
            UNKNOWN
        } else if d < lethal_below {
            LETHAL
        } else if d <= inscribed_radius {
            INSCRIBED
        } else if d <= inflation_radius {
            let v =
                f64::from(MAX_NON_OBSTACLE) * (-cost_scaling_factor * (d - inscribed_radius)).exp();
            v.floor().clamp(0.0, f64::from(MAX_NON_OBSTACLE)) as u8
        } else {
            FREE
        };
    }
    cm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_distance_is_exact_for_axis_and_rotated_boxes() {
        let b = BoxObstacle::new([0.0, 0.0], [2.0, 1.0], 0.0);
        assert!((b.distance(2.0, 0.0) - 1.0).abs() < 1e-12);
        assert!((b.distance(0.0, 1.5) - 1.0).abs() < 1e-12);
        assert_eq!(b.distance(0.2, 0.1), 0.0);
        let r = BoxObstacle::new([0.0, 0.0], [1.0, 1.0], std::f64::consts::FRAC_PI_4);
        // The corner of the rotated unit box is at x = sqrt(2)/2.
        assert!((r.distance(1.0, 0.0) - (1.0 - std::f64::consts::FRAC_1_SQRT_2)).abs() < 1e-9);
    }

    #[test]
    fn inflation_follows_nav2_bands() {
        let scene = IndoorScene::paper();
        let dm = scene.distance_map(0.05);
        let cm = inflate(&dm, 0.3, 0.8, 3.0);
        assert_eq!(cm.at_world(3.5, 0.2), LETHAL);
        // 0.2 m from the rhombus corner (corner at x = 3.5 + 0.566): inscribed.
        assert_eq!(cm.at_world(3.5 + 0.566 + 0.2, 0.2), INSCRIBED);
        let mid = cm.at_world(3.5 + 0.566 + 0.5, 0.2);
        assert!(mid > 0 && mid < INSCRIBED, "inflated cost {mid}");
        assert_eq!(cm.at_world(0.0, 0.0), FREE);
    }
}
