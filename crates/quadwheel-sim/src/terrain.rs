//! Terrain generator in the style of Isaac Lab's: sub-terrains are functions of a difficulty in
//! [0, 1], laid out as a grid of square tiles (rows = difficulty levels, columns = sub-terrain
//! kinds) that a curriculum walks. Geometry is chosen for speed: everything but `Rough` is exact
//! boxes (analytic contacts); `Rough` is a small heightfield per tile. Every tile also knows its
//! own height function, which the height scan reads instead of casting rays.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Write;

/// Sub-terrain kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainKind {
    Flat,
    /// A planar ramp rising along the tile's +x, up to `max_slope_deg`.
    Slope,
    /// Pyramid stairs rising towards the centre.
    StairsUp,
    /// Pyramid stairs falling towards the centre (a pit).
    StairsDown,
    /// Random blocks up to `max_block_height`.
    Discrete,
    /// Random uniform heightfield noise.
    Rough,
    /// A pyramid (heightfield) rising from the tile edge to a central platform, up to
    /// `max_slope_deg`: continuous with its neighbours, for locomotion curricula (Isaac Lab's
    /// `hf_pyramid_slope`).
    SlopePyramid,
    /// The inverted pyramid: faces falling from the tile's rim to a central platform (Isaac Lab's
    /// `hf_pyramid_slope_inv`). The platform is at 0 and the rim at the pyramid's top height, as
    /// `StairsDown`'s (the world's ground plane at 0 leaves no room below it).
    SlopePit,
}

impl TerrainKind {
    pub fn name(self) -> &'static str {
        match self {
            TerrainKind::Flat => "flat",
            TerrainKind::Slope => "slopes",
            TerrainKind::StairsUp => "stairs_up",
            TerrainKind::StairsDown => "stairs_down",
            TerrainKind::Discrete => "discrete",
            TerrainKind::Rough => "rough",
            TerrainKind::SlopePyramid => "slope_pyramid",
            TerrainKind::SlopePit => "slope_pit",
        }
    }
}

/// Parameters of the tile grid and of each sub-terrain's difficulty scaling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainConfig {
    /// Tile edge, m.
    pub tile_size: f64,
    /// Difficulty levels (rows); row r has difficulty r / (rows - 1).
    pub rows: usize,
    /// Sub-terrain kind of each column.
    pub columns: Vec<TerrainKind>,
    pub max_slope_deg: f64,
    pub min_step_height: f64,
    pub max_step_height: f64,
    pub step_width: f64,
    /// Flat platform at the centre of stairs, m.
    pub platform: f64,
    /// Flat ground around a stairs tile's flight, m (Isaac Lab's `border_width`): at the foot of a
    /// pyramid, at the rim of a pit. 0 (the default) runs the steps to the tile's edge.
    pub border: f64,
    /// Platform of the slope pyramids (`slope_pyramid`, `slope_pit`), m; `platform` when unset.
    /// Isaac Lab's sloped sub-terrains use 2 m where its stairs use 3 m.
    pub slope_platform: Option<f64>,
    /// Flat ground around a slope pyramid's faces, m (at the foot of a pyramid, the rim of a pit);
    /// none when unset (Isaac Lab's: 0.25 m).
    pub slope_border: Option<f64>,
    pub min_block_height: f64,
    pub max_block_height: f64,
    pub blocks_per_tile: usize,
    pub block_size: [f64; 2],
    pub rough_min_amplitude: f64,
    pub rough_max_amplitude: f64,
    /// Heightfield cell size for rough tiles, m.
    pub rough_resolution: f64,
    pub friction: f64,
    pub seed: u64,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        TerrainConfig {
            tile_size: 4.0,
            rows: 10,
            columns: vec![
                TerrainKind::Flat,
                TerrainKind::Slope,
                TerrainKind::StairsUp,
                TerrainKind::StairsDown,
                TerrainKind::Discrete,
            ],
            max_slope_deg: 45.0,
            min_step_height: 0.05,
            max_step_height: 0.4,
            step_width: 0.3,
            platform: 1.0,
            border: 0.0,
            slope_platform: None,
            slope_border: None,
            min_block_height: 0.02,
            max_block_height: 0.2,
            blocks_per_tile: 30,
            block_size: [0.3, 0.9],
            rough_min_amplitude: 0.02,
            rough_max_amplitude: 0.10,
            rough_resolution: 0.1,
            friction: 1.0,
            seed: 0,
        }
    }
}

/// An axis-aligned box in world coordinates (centre, half extents).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AaBox {
    pub center: [f64; 3],
    pub half: [f64; 3],
}

/// The geometry of one tile.
#[derive(Debug, Clone, PartialEq)]
pub enum TileShape {
    Flat,
    /// Ramp: height = tan(angle) * (x - x0), x0 the tile's low edge.
    Slope {
        angle: f64,
    },
    Stairs {
        boxes: Vec<AaBox>,
        step_height: f64,
        up: bool,
    },
    Discrete {
        boxes: Vec<AaBox>,
    },
    /// Row-major heights (m above 0) on an n x n grid spanning the tile.
    Rough {
        n: usize,
        heights: Vec<f64>,
        amplitude: f64,
    },
}

/// One generated tile.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    pub row: usize,
    pub col: usize,
    pub kind: TerrainKind,
    pub difficulty: f64,
    /// World coordinates of the tile's centre (x, y).
    pub center: [f64; 2],
    pub shape: TileShape,
}

/// The whole grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    pub config: TerrainConfig,
    pub tiles: Vec<Tile>,
}

impl Terrain {
    /// Generates the grid. Row r is difficulty r / (rows - 1); tiles are laid out with column
    /// c along +x and row r along +y, the grid's lower-left corner at the origin.
    pub fn generate(config: &TerrainConfig) -> Terrain {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let t = config.tile_size;
        let mut tiles = Vec::new();
        for row in 0..config.rows {
            let difficulty = if config.rows > 1 {
                row as f64 / (config.rows - 1) as f64
            } else {
                1.0
            };
            for (col, &kind) in config.columns.iter().enumerate() {
                let center = [(col as f64 + 0.5) * t, (row as f64 + 0.5) * t];
                let shape = Self::shape(config, kind, difficulty, center, &mut rng);
                tiles.push(Tile {
                    row,
                    col,
                    kind,
                    difficulty,
                    center,
                    shape,
                });
            }
        }
        Terrain {
            config: config.clone(),
            tiles,
        }
    }

    /// One tile of `kind` at `difficulty` centred at the origin (for evaluations).
    pub fn single(config: &TerrainConfig, kind: TerrainKind, difficulty: f64) -> Terrain {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let shape = Self::shape(config, kind, difficulty, [0.0, 0.0], &mut rng);
        let mut cfg = config.clone();
        cfg.rows = 1;
        cfg.columns = vec![kind];
        Terrain {
            config: cfg,
            tiles: vec![Tile {
                row: 0,
                col: 0,
                kind,
                difficulty,
                center: [0.0, 0.0],
                shape,
            }],
        }
    }

    fn shape(
        c: &TerrainConfig,
        kind: TerrainKind,
        d: f64,
        center: [f64; 2],
        rng: &mut ChaCha8Rng,
    ) -> TileShape {
        let t = c.tile_size;
        match kind {
            TerrainKind::Flat => TileShape::Flat,
            TerrainKind::Slope => TileShape::Slope {
                angle: (d * c.max_slope_deg).to_radians(),
            },
            TerrainKind::StairsUp | TerrainKind::StairsDown => {
                let h = c.min_step_height + d * (c.max_step_height - c.min_step_height);
                let up = kind == TerrainKind::StairsUp;
                // the flight fills the tile inside its border
                let inner = (t - 2.0 * c.border).max(c.platform);
                let n = (((inner - c.platform) / 2.0) / c.step_width).floor() as usize;
                let mut boxes = Vec::new();
                // A square frame around the centre: half extents [a, b], top at `top`.
                let mut frame = |a: f64, b: f64, top: f64| {
                    let w = (b - a) / 2.0;
                    let m = a + w;
                    let hz = top / 2.0;
                    boxes.push(AaBox {
                        center: [center[0] + m, center[1], hz],
                        half: [w, b, hz],
                    });
                    boxes.push(AaBox {
                        center: [center[0] - m, center[1], hz],
                        half: [w, b, hz],
                    });
                    boxes.push(AaBox {
                        center: [center[0], center[1] + m, hz],
                        half: [a, w, hz],
                    });
                    boxes.push(AaBox {
                        center: [center[0], center[1] - m, hz],
                        half: [a, w, hz],
                    });
                };
                if up {
                    // Concentric boxes, each one step higher and one step width smaller (the border
                    // is the tile's ground, 0).
                    for k in 1..=n {
                        let half = inner / 2.0 - (k - 1) as f64 * c.step_width;
                        let top = k as f64 * h;
                        boxes.push(AaBox {
                            center: [center[0], center[1], top / 2.0],
                            half: [half, half, top / 2.0],
                        });
                    }
                } else {
                    // Frames around the pit: ring k spans half extents [a_k, inner / 2], top k*h; the
                    // border is the rim, at the top step's height.
                    for k in 1..=n {
                        let a = c.platform / 2.0 + (k - 1) as f64 * c.step_width;
                        frame(a, inner / 2.0, k as f64 * h);
                    }
                    if inner < t && n > 0 {
                        frame(inner / 2.0, t / 2.0, n as f64 * h);
                    }
                }
                TileShape::Stairs {
                    boxes,
                    step_height: h,
                    up,
                }
            }
            TerrainKind::Discrete => {
                let hmax = c.min_block_height + d * (c.max_block_height - c.min_block_height);
                let mut boxes = Vec::new();
                for _ in 0..c.blocks_per_tile {
                    let sx = rng.gen_range(c.block_size[0]..=c.block_size[1]) / 2.0;
                    let sy = rng.gen_range(c.block_size[0]..=c.block_size[1]) / 2.0;
                    let x = center[0] + rng.gen_range(-(t / 2.0 - sx)..=(t / 2.0 - sx));
                    let y = center[1] + rng.gen_range(-(t / 2.0 - sy)..=(t / 2.0 - sy));
                    let h = rng.gen_range((0.25 * hmax)..=hmax);
                    boxes.push(AaBox {
                        center: [x, y, h / 2.0],
                        half: [sx, sy, h / 2.0],
                    });
                }
                TileShape::Discrete { boxes }
            }
            TerrainKind::Rough => {
                let amplitude =
                    c.rough_min_amplitude + d * (c.rough_max_amplitude - c.rough_min_amplitude);
                let n = (t / c.rough_resolution).round() as usize + 1;
                let heights = (0..n * n).map(|_| rng.gen_range(0.0..=amplitude)).collect();
                TileShape::Rough {
                    n,
                    heights,
                    amplitude,
                }
            }
            TerrainKind::SlopePyramid | TerrainKind::SlopePit => {
                let angle = (d * c.max_slope_deg).to_radians();
                let n = (t / c.rough_resolution).round() as usize + 1;
                let platform = c.slope_platform.unwrap_or(c.platform);
                let border = c.slope_border.unwrap_or(0.0).clamp(0.0, t / 2.0);
                let run = ((t - platform) / 2.0 - border).max(0.0);
                let top = run * angle.tan();
                let up = kind == TerrainKind::SlopePyramid;
                let mut heights = Vec::with_capacity(n * n);
                for j in 0..n {
                    for i in 0..n {
                        let x = i as f64 / (n - 1) as f64 * t - t / 2.0;
                        let y = j as f64 / (n - 1) as f64 * t - t / 2.0;
                        // distance in from the flat border towards the platform, 0..run
                        let inward = (t / 2.0 - border - x.abs().max(y.abs())).clamp(0.0, run);
                        let h = inward * angle.tan();
                        heights.push(if up { h } else { top - h });
                    }
                }
                TileShape::Rough {
                    n,
                    heights,
                    amplitude: top.max(1e-3),
                }
            }
        }
    }

    /// The tile containing (x, y), if any.
    pub fn tile_at(&self, x: f64, y: f64) -> Option<&Tile> {
        let t = self.config.tile_size;
        if self.tiles.len() == 1 {
            let tile = &self.tiles[0];
            let inside =
                (x - tile.center[0]).abs() <= t / 2.0 && (y - tile.center[1]).abs() <= t / 2.0;
            return inside.then_some(tile);
        }
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let col = (x / t) as usize;
        let row = (y / t) as usize;
        if col >= self.config.columns.len() || row >= self.config.rows {
            return None;
        }
        self.tiles.get(row * self.config.columns.len() + col)
    }

    /// Terrain height (m) at a world point: the exact surface of the tile's geometry (the ground
    /// plane at 0 outside the grid).
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let Some(tile) = self.tile_at(x, y) else {
            return 0.0;
        };
        let t = self.config.tile_size;
        match &tile.shape {
            TileShape::Flat => 0.0,
            TileShape::Slope { angle } => {
                angle.tan() * (x - (tile.center[0] - t / 2.0)).clamp(0.0, t)
            }
            TileShape::Stairs { boxes, .. } | TileShape::Discrete { boxes } => {
                let mut h = 0.0f64;
                for b in boxes {
                    if (x - b.center[0]).abs() <= b.half[0] && (y - b.center[1]).abs() <= b.half[1]
                    {
                        h = h.max(b.center[2] + b.half[2]);
                    }
                }
                h
            }
            TileShape::Rough { n, heights, .. } => {
                let u = ((x - (tile.center[0] - t / 2.0)) / t * (*n - 1) as f64)
                    .clamp(0.0, (*n - 1) as f64);
                let v = ((y - (tile.center[1] - t / 2.0)) / t * (*n - 1) as f64)
                    .clamp(0.0, (*n - 1) as f64);
                let (i, j) = ((u as usize).min(n - 2), (v as usize).min(n - 2));
                let (fu, fv) = (u - i as f64, v - j as f64);
                let h = |a: usize, b: usize| heights[b * n + a];
                (1.0 - fv) * ((1.0 - fu) * h(i, j) + fu * h(i + 1, j))
                    + fv * ((1.0 - fu) * h(i, j + 1) + fu * h(i + 1, j + 1))
            }
        }
    }

    /// The highest point of the terrain's surface, m (0 for a grid of flat tiles: the ground plane).
    pub fn max_height(&self) -> f64 {
        let t = self.config.tile_size;
        self.tiles
            .iter()
            .map(|tile| match &tile.shape {
                TileShape::Flat => 0.0,
                TileShape::Slope { angle } => angle.tan().abs() * t,
                TileShape::Stairs { boxes, .. } | TileShape::Discrete { boxes } => boxes
                    .iter()
                    .map(|b| b.center[2] + b.half[2])
                    .fold(0.0, f64::max),
                TileShape::Rough { heights, .. } => heights.iter().copied().fold(0.0, f64::max),
            })
            .fold(0.0, f64::max)
    }

    /// MJCF `<asset>` entries (heightfields) of the terrain.
    pub fn assets_xml(&self) -> String {
        let mut s = String::new();
        for (i, tile) in self.tiles.iter().enumerate() {
            if let TileShape::Rough {
                n,
                amplitude,
                heights,
            } = &tile.shape
            {
                let half = self.config.tile_size / 2.0;
                let amp = amplitude.max(1e-3);
                let mut elevation = String::with_capacity(heights.len() * 7);
                for h in heights {
                    let _ = write!(elevation, "{:.4} ", h / amp);
                }
                let _ = writeln!(
                    s,
                    r#"<hfield name="rough{i}" nrow="{n}" ncol="{n}" size="{half} {half} {amp} 0.05" elevation="{}"/>"#,
                    elevation.trim_end()
                );
            }
        }
        s
    }

    /// MJCF `<worldbody>` entries: one static body per tile so the broad phase culls far tiles.
    pub fn bodies_xml(&self, contype: u32, conaffinity: u32) -> String {
        let mut s = String::new();
        let fr = self.config.friction;
        let t = self.config.tile_size;
        let geom = format!(
            r#"contype="{contype}" conaffinity="{conaffinity}" friction="{fr} 0.005 0.0001" group="0""#
        );
        for (i, tile) in self.tiles.iter().enumerate() {
            let [cx, cy] = tile.center;
            match &tile.shape {
                TileShape::Flat => {}
                TileShape::Slope { angle } => {
                    if *angle <= 1e-6 {
                        continue;
                    }
                    // A thick box whose top face is the ramp: rotate about y by -angle, placing the top face
                    // through (x0, 0) and (x0 + t, t tan a). The box extends past the tile edges (clipped by nothing:
                    // neighbours see a wall; the robot stays on its tile).
                    let thick = 0.5;
                    let len = t / angle.cos();
                    let (mx, mz) = (cx, 0.5 * t * angle.tan());
                    // Centre is below the top face's midpoint by thick/2 along the face normal.
                    let (nx, nz) = (-angle.sin(), angle.cos());
                    let _ = writeln!(
                        s,
                        r#"<body name="tile{i}" pos="0 0 0"><geom type="box" size="{} {} {}" pos="{} {} {}" euler="0 {} 0" {geom} rgba="0.45 0.5 0.4 1"/></body>"#,
                        len / 2.0,
                        t / 2.0,
                        thick / 2.0,
                        mx - nx * thick / 2.0,
                        cy,
                        mz - nz * thick / 2.0,
                        -angle
                    );
                }
                TileShape::Stairs { boxes, .. } | TileShape::Discrete { boxes } => {
                    let _ = writeln!(s, r#"<body name="tile{i}" pos="0 0 0">"#);
                    for b in boxes {
                        let _ = writeln!(
                            s,
                            r#"  <geom type="box" pos="{} {} {}" size="{} {} {}" {geom} rgba="0.5 0.45 0.4 1"/>"#,
                            b.center[0], b.center[1], b.center[2], b.half[0], b.half[1], b.half[2]
                        );
                    }
                    let _ = writeln!(s, "</body>");
                }
                TileShape::Rough { .. } => {
                    // Heightfield with its base at z = -0.05 (its thickness) so the surface spans [0, amplitude].
                    let _ = writeln!(
                        s,
                        r#"<body name="tile{i}" pos="{cx} {cy} 0"><geom type="hfield" hfield="rough{i}" {geom} rgba="0.4 0.45 0.4 1"/></body>"#
                    );
                }
            }
        }
        s
    }

    /// Centre (x, y) and surface height of the tile at (row, col).
    pub fn tile(&self, row: usize, col: usize) -> Option<&Tile> {
        self.tiles.get(row * self.config.columns.len() + col)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stairs_border_is_flat_ground_at_the_foot_of_a_pyramid_and_the_rim_of_a_pit() {
        // Isaac Lab's layout: 8 m tile, 3 m platform, 1 m border, 0.3 m treads: 5 steps.
        let c = TerrainConfig {
            tile_size: 8.0,
            platform: 3.0,
            border: 1.0,
            ..TerrainConfig::default()
        };
        let h = c.min_step_height + 0.5 * (c.max_step_height - c.min_step_height);
        let up = Terrain::single(&c, TerrainKind::StairsUp, 0.5);
        assert_eq!(up.height_at(3.5, 0.0), 0.0, "border");
        assert!((up.height_at(2.85, 0.0) - h).abs() < 1e-12, "first step");
        assert!(
            (up.height_at(2.55, 0.3) - 2.0 * h).abs() < 1e-12,
            "second step"
        );
        assert!((up.height_at(0.0, 0.0) - 5.0 * h).abs() < 1e-12, "platform");
        let down = Terrain::single(&c, TerrainKind::StairsDown, 0.5);
        assert_eq!(down.height_at(0.0, 0.0), 0.0, "pit floor");
        assert!((down.height_at(1.65, 0.0) - h).abs() < 1e-12, "first step");
        assert!(
            (down.height_at(0.2, 2.85) - 5.0 * h).abs() < 1e-12,
            "top step"
        );
        assert!((down.height_at(-3.5, 3.5) - 5.0 * h).abs() < 1e-12, "rim");
        // No border: the flight runs to the tile's edge, as before.
        let d = TerrainConfig::default();
        let up0 = Terrain::single(&d, TerrainKind::StairsUp, 0.5);
        assert!((up0.height_at(1.95, 0.0) - h).abs() < 1e-12);
    }

    #[test]
    fn slope_pyramids_and_pits_rise_from_their_border_to_their_platform() {
        // Isaac Lab's sloped sub-terrains: 8 m tile, 2 m platform, 0.25 m border; 45 deg at
        // difficulty 1, so 22.5 deg at 0.5 and faces 2.75 m long.
        let c = TerrainConfig {
            tile_size: 8.0,
            platform: 3.0,
            slope_platform: Some(2.0),
            slope_border: Some(0.25),
            ..TerrainConfig::default()
        };
        let tan = 22.5f64.to_radians().tan();
        let top = 2.75 * tan;
        let up = Terrain::single(&c, TerrainKind::SlopePyramid, 0.5);
        let down = Terrain::single(&c, TerrainKind::SlopePit, 0.5);
        // Points on the heightfield's 0.1 m grid or inside one face (where its blend is exact).
        for (x, y, h_up) in [
            (3.9, 0.0, 0.0),         // the border, flat at 0
            (3.8, 1.0, 0.0),         // on the border, next to its inner edge
            (2.75, -0.5, tan),       // 1 m up the face
            (0.5, 0.9, top),         // the platform
            (-1.0, -1.0, top),       // the platform's corner
            (-2.0, 3.0, 0.75 * tan), // the +y face, 0.75 m in
        ] {
            assert!(
                (up.height_at(x, y) - h_up).abs() < 1e-9,
                "pyramid at ({x}, {y})"
            );
            assert!(
                (down.height_at(x, y) - (top - h_up)).abs() < 1e-9,
                "pit at ({x}, {y})"
            );
        }
        // Unset, the pyramid is the locomotion curriculum's as before: `platform`, no border.
        let d = TerrainConfig::default();
        let old = Terrain::single(&d, TerrainKind::SlopePyramid, 0.5);
        let tan = (0.5 * d.max_slope_deg).to_radians().tan();
        assert!((old.height_at(1.5, 0.0) - 0.5 * tan).abs() < 1e-9);
        assert!((old.height_at(0.0, 0.2) - 1.5 * tan).abs() < 1e-9);
    }
}
