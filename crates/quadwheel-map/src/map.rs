//! [`VoxelMap`]: the TSDF and its ESDF together, with the configuration of every layer.

use crate::costmap::{self, Costmap2D, InflationConfig, Slice2D, SliceConfig};
use crate::esdf::{EsdfConfig, EsdfLayer, EsdfUpdateStats};
use crate::mapfile::{self, MapFileError};
use crate::msgs::DepthImage;
use crate::tsdf::{IntegrationStats, TsdfConfig, TsdfLayer};
use crate::SignedDistanceField;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Configuration of every mapping layer (serde, every field defaulted).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct MapConfig {
    /// TSDF integration.
    pub tsdf: TsdfConfig,
    /// ESDF.
    pub esdf: EsdfConfig,
    /// 2D slice height band.
    pub slice: SliceConfig,
    /// Costmap inflation.
    pub inflation: InflationConfig,
}

/// TSDF + incremental ESDF.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    config: MapConfig,
    /// The TSDF layer.
    pub tsdf: TsdfLayer,
    /// The ESDF layer (bring it up to date with [`VoxelMap::update_esdf`]).
    pub esdf: EsdfLayer,
    frames: usize,
}

/// Why writing a map's outputs failed.
#[derive(Debug, thiserror::Error)]
pub enum MapOutputError {
    /// The map file.
    #[error(transparent)]
    File(#[from] MapFileError),
    /// A PNG or PLY.
    #[error(transparent)]
    Viz(#[from] crate::viz::VizError),
}

/// What [`VoxelMap::write_outputs`] wrote (for `map build --json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapBuildReport {
    /// World name stored in the map file.
    pub world: String,
    /// Depth frames integrated.
    pub frames: usize,
    /// TSDF blocks.
    pub blocks: usize,
    /// Voxel size (m).
    pub voxel_size: f64,
    /// The map file.
    pub map_file: String,
    /// 2D slice distance image.
    pub slice_png: String,
    /// Global costmap image.
    pub costmap_png: String,
    /// TSDF surface point cloud.
    pub surface_ply: String,
    /// Points in the PLY.
    pub surface_points: usize,
    /// Slice grid size (cells, x then y).
    pub slice_cells: [usize; 2],
    /// Fraction of slice cells observed.
    pub known_fraction: f64,
}

impl VoxelMap {
    /// An empty map.
    pub fn new(config: MapConfig) -> Self {
        Self {
            tsdf: TsdfLayer::new(config.tsdf),
            esdf: EsdfLayer::new(config.esdf, config.tsdf.voxel_size),
            config,
            frames: 0,
        }
    }

    /// A map around an existing TSDF (e.g. loaded); the ESDF is computed from scratch. The TSDF's
    /// own configuration replaces `config.tsdf`.
    pub fn from_tsdf(mut config: MapConfig, tsdf: TsdfLayer) -> Self {
        config.tsdf = *tsdf.config();
        let mut m = Self {
            esdf: EsdfLayer::new(config.esdf, config.tsdf.voxel_size),
            tsdf,
            config,
            frames: 0,
        };
        m.update_esdf();
        m
    }

    /// The configuration.
    pub fn config(&self) -> &MapConfig {
        &self.config
    }

    /// Integrate a depth frame (camera pose `T_world_camera`, optical frame) into the TSDF.
    pub fn integrate(
        &mut self,
        depth: &DepthImage,
        t_world_cam: &Isometry3<f64>,
    ) -> IntegrationStats {
        self.frames += 1;
        self.tsdf.integrate(depth, t_world_cam)
    }

    /// Depth frames integrated since creation (0 for a loaded map).
    pub fn frames_integrated(&self) -> usize {
        self.frames
    }

    /// Save the map file at `map_path` and, next to it, `<stem>.slice.png` (2D slice distance),
    /// `<stem>.costmap.png` (global costmap) and `<stem>.surface.ply` (TSDF surface points).
    pub fn write_outputs(
        &self,
        map_path: &Path,
        world_name: &str,
    ) -> Result<MapBuildReport, MapOutputError> {
        self.save(map_path, world_name)?;
        let stem = map_path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".into());
        let sib = |suffix: &str| map_path.with_file_name(format!("{stem}.{suffix}"));
        let (slice_png, costmap_png, surface_ply) =
            (sib("slice.png"), sib("costmap.png"), sib("surface.ply"));
        let slice = self.slice();
        crate::viz::write_distance_png(
            &slice.distance,
            Some(&slice.known),
            self.config.esdf.max_distance as f32,
            &slice_png,
        )?;
        crate::viz::write_costmap_png(&slice.costmap(&self.config.inflation), &costmap_png)?;
        let surface_points = crate::viz::write_surface_ply(&self.tsdf, &surface_ply)?;
        let known = slice.known.iter().filter(|&&k| k).count();
        Ok(MapBuildReport {
            world: world_name.to_string(),
            frames: self.frames,
            blocks: self.tsdf.num_blocks(),
            voxel_size: self.config.tsdf.voxel_size,
            map_file: map_path.display().to_string(),
            slice_png: slice_png.display().to_string(),
            costmap_png: costmap_png.display().to_string(),
            surface_ply: surface_ply.display().to_string(),
            surface_points,
            slice_cells: [slice.distance.width, slice.distance.height],
            known_fraction: known as f64 / slice.known.len().max(1) as f64,
        })
    }

    /// Update the ESDF for every TSDF block changed since the last call.
    pub fn update_esdf(&mut self) -> EsdfUpdateStats {
        let changed = self.tsdf.take_updated_blocks();
        self.esdf.update(&self.tsdf, &changed)
    }

    /// Update the ESDF only for changed blocks whose centre lies within `radius` (m) of `center`
    /// (the robot): the 3D ESDF around the robot. Farther changed blocks stay pending for a
    /// later call.
    pub fn update_esdf_around(&mut self, center: &Point3<f64>, radius: f64) -> EsdfUpdateStats {
        let bs = self.config.tsdf.block_size();
        let (near, far): (Vec<_>, Vec<_>) =
            self.tsdf.take_updated_blocks().into_iter().partition(|b| {
                let c = Vector3::new(
                    (b[0] as f64 + 0.5) * bs,
                    (b[1] as f64 + 0.5) * bs,
                    (b[2] as f64 + 0.5) * bs,
                );
                (c - center.coords).norm() <= radius
            });
        self.tsdf.mark_updated(&far);
        self.esdf.update(&self.tsdf, &near)
    }

    /// The 2D slice over the configured height band, over the whole map.
    pub fn slice(&self) -> Slice2D {
        costmap::slice_2d(&self.tsdf, &self.config.slice, None)
    }

    /// The global costmap (whole map, inflated).
    pub fn global_costmap(&self) -> Costmap2D {
        costmap::global_costmap(&self.tsdf, &self.config.slice, &self.config.inflation)
    }

    /// A local costmap of `size` (m) centred on the robot at `center` (x, y).
    pub fn local_costmap(&self, center: [f64; 2], size: [f64; 2]) -> Costmap2D {
        costmap::local_costmap(
            &self.tsdf,
            center,
            size,
            &self.config.slice,
            &self.config.inflation,
        )
    }

    /// Inflation parameters in use.
    pub fn inflation(&self) -> &InflationConfig {
        &self.config.inflation
    }

    /// Save the TSDF to a versioned map file (atomic).
    pub fn save(&self, path: &Path, world_name: &str) -> Result<(), MapFileError> {
        mapfile::save(path, &self.tsdf, world_name)
    }

    /// Load a map file (refusing a voxel size other than `config.tsdf.voxel_size`), recompute the
    /// ESDF; returns the map and the world name in the file.
    pub fn load(path: &Path, config: MapConfig) -> Result<(Self, String), MapFileError> {
        let f = mapfile::load(path, Some(config.tsdf.voxel_size))?;
        Ok((Self::from_tsdf(config, f.tsdf), f.world_name))
    }
}

impl SignedDistanceField for VoxelMap {
    /// TSDF (trilinear) within 3/4 of the truncation distance of a surface, where it is the most
    /// precise; the ESDF (trilinear) elsewhere.
    fn distance(&self, p: &Point3<f64>) -> Option<f64> {
        self.distance_and_gradient(p).map(|(d, _)| d)
    }
    fn distance_and_gradient(&self, p: &Point3<f64>) -> Option<(f64, Vector3<f64>)> {
        let near = 0.75 * self.config.tsdf.truncation();
        if let Some((d, g)) = self.tsdf.interpolate(p) {
            if d.abs() < near && g.norm_squared() > 1e-12 {
                return Some((d, g));
            }
        }
        self.esdf.distance_and_gradient(p)
    }
    /// The allocated TSDF blocks' extent.
    fn horizontal_bounds(&self) -> Option<[f64; 4]> {
        let b = self.tsdf.voxel_size() * crate::tsdf::BLOCK_SIDE as f64;
        self.tsdf.blocks().fold(None, |acc, (ix, _)| {
            let (x0, y0) = (ix[0] as f64 * b, ix[1] as f64 * b);
            let (x1, y1) = (x0 + b, y0 + b);
            Some(match acc {
                None => [x0, y0, x1, y1],
                Some([a, c, d, e]) => [a.min(x0), c.min(y0), d.max(x1), e.max(y1)],
            })
        })
    }
}
