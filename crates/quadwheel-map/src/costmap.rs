//! 2D grids in the world frame (x, y), row-major with row = y index, column = x index; cell (0, 0)'s
//! lower-left corner at `origin`. Costs follow NAV2: 0 free, 1..=252 inflated, 253 inscribed,
//! 254 lethal, 255 unknown.

use serde::{Deserialize, Serialize};

pub const FREE: u8 = 0;
pub const INSCRIBED: u8 = 253;
pub const LETHAL: u8 = 254;
pub const UNKNOWN: u8 = 255;

/// An 8-bit cost grid (NAV2 conventions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Costmap2D {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

/// A metric distance grid (the ESDF's 2D slice): metres to the nearest obstacle, `f32::INFINITY` far away.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceMap2D {
    pub origin: [f64; 2],
    pub resolution: f64,
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

macro_rules! grid_common {
    ($t:ty, $v:ty, $outside:expr) => {
        impl $t {
            /// Cell indices of a world point, `None` outside the grid.
            pub fn world_to_cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
                let cx = ((x - self.origin[0]) / self.resolution).floor();
                let cy = ((y - self.origin[1]) / self.resolution).floor();
                if cx < 0.0 || cy < 0.0 || cx >= self.width as f64 || cy >= self.height as f64 {
                    return None;
                }
                Some((cx as usize, cy as usize))
            }
            /// World coordinates of a cell's centre.
            pub fn cell_center(&self, cx: usize, cy: usize) -> (f64, f64) {
                (
                    self.origin[0] + (cx as f64 + 0.5) * self.resolution,
                    self.origin[1] + (cy as f64 + 0.5) * self.resolution,
                )
            }
            pub fn get(&self, cx: usize, cy: usize) -> $v {
                self.data[cy * self.width + cx]
            }
            /// Value at a world point; outside the grid gives the type's "outside" value.
            pub fn at_world(&self, x: f64, y: f64) -> $v {
                match self.world_to_cell(x, y) {
                    Some((cx, cy)) => self.get(cx, cy),
                    None => $outside,
                }
            }
        }
    };
}
grid_common!(Costmap2D, u8, UNKNOWN);
grid_common!(DistanceMap2D, f32, 0.0);

impl Costmap2D {
    pub fn new(origin: [f64; 2], resolution: f64, width: usize, height: usize, fill: u8) -> Self {
        Self { origin, resolution, width, height, data: vec![fill; width * height] }
    }
}

impl DistanceMap2D {
    pub fn new(origin: [f64; 2], resolution: f64, width: usize, height: usize, fill: f32) -> Self {
        Self { origin, resolution, width, height, data: vec![fill; width * height] }
    }
}
