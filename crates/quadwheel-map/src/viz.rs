//! Visual output: 2D grids as PNG (row 0 of the image = the grid's top, +y up), the TSDF surface
//! as an ASCII PLY point cloud with normals (opens in MeshLab / CloudCompare).

use crate::costmap::{Costmap2D, DistanceMap2D, INSCRIBED, LETHAL, UNKNOWN};
use crate::tsdf::{voxel_index_of, TsdfLayer, BLOCK_VOXELS};
use std::path::{Path, PathBuf};

/// Why a visual output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// File system error.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// PNG encoder error.
    #[error("encoding PNG {path}: {source}")]
    Png {
        /// The file.
        path: PathBuf,
        /// The encoder error.
        #[source]
        source: png::EncodingError,
    },
}

/// [`quadwheel_robot::fsutil::write_atomic`] with the error naming `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), VizError> {
    quadwheel_robot::fsutil::write_atomic(path, bytes).map_err(|source| VizError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Encode an RGB8 image (row-major, top row first) as PNG bytes.
pub fn encode_rgb_png(
    width: usize,
    height: usize,
    rgb: &[u8],
    path: &Path,
) -> Result<Vec<u8>, VizError> {
    let mut out = Vec::new();
    {
        let pe = |source| VizError::Png {
            path: path.to_path_buf(),
            source,
        };
        let mut enc = png::Encoder::new(&mut out, width.max(1) as u32, height.max(1) as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(pe)?;
        w.write_image_data(rgb).map_err(pe)?;
    }
    Ok(out)
}

/// Colour of a NAV2 cost: free white, inflated blue -> red, inscribed magenta, lethal black,
/// unknown grey.
pub fn cost_color(c: u8) -> [u8; 3] {
    match c {
        0 => [255, 255, 255],
        UNKNOWN => [128, 128, 128],
        LETHAL => [0, 0, 0],
        INSCRIBED => [200, 0, 200],
        c => {
            let t = c as f32 / 252.0;
            [
                (255.0 * t) as u8,
                (80.0 * (1.0 - t)) as u8,
                (255.0 * (1.0 - t)) as u8,
            ]
        }
    }
}

/// Write a costmap as a colour PNG (see [`cost_color`]).
pub fn write_costmap_png(map: &Costmap2D, path: &Path) -> Result<(), VizError> {
    let (w, h) = (map.width, map.height);
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let c = cost_color(map.get(x, y));
            let o = ((h - 1 - y) * w + x) * 3;
            rgb[o..o + 3].copy_from_slice(&c);
        }
    }
    let bytes = encode_rgb_png(w, h, &rgb, path)?;
    write_atomic(path, &bytes)
}

/// Write a distance map as a PNG: grey level = distance / `max_distance` (black on obstacles,
/// white at or beyond `max_distance`); cells with `known == false` (if given) drawn dark red.
pub fn write_distance_png(
    map: &DistanceMap2D,
    known: Option<&[bool]>,
    max_distance: f32,
    path: &Path,
) -> Result<(), VizError> {
    let (w, h) = (map.width, map.height);
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let d = map.data[i];
            let c = if known.is_some_and(|k| !k.get(i).copied().unwrap_or(false)) && d > 0.0 {
                [90, 20, 20]
            } else {
                let g = ((d / max_distance.max(1e-6)).clamp(0.0, 1.0) * 255.0) as u8;
                [g, g, g]
            };
            let o = ((h - 1 - y) * w + x) * 3;
            rgb[o..o + 3].copy_from_slice(&c);
        }
    }
    let bytes = encode_rgb_png(w, h, &rgb, path)?;
    write_atomic(path, &bytes)
}

/// Surface points of the TSDF: every observed voxel within half a voxel of the zero crossing,
/// moved onto the surface along the TSDF gradient; with the unit normal (pointing to free space).
pub fn surface_points(tsdf: &TsdfLayer, min_weight: f32) -> Vec<([f64; 3], [f64; 3])> {
    let vs = tsdf.voxel_size();
    let mut pts = Vec::new();
    for bi in tsdf.sorted_block_indices() {
        let Some(blk) = tsdf.block(&bi) else { continue };
        for l in 0..BLOCK_VOXELS {
            let d = blk.distance[l];
            if blk.weight[l] < min_weight || d.abs() > 0.5 * vs as f32 {
                continue;
            }
            let v = voxel_index_of(bi, l);
            // Central differences over neighbouring voxels.
            let mut g = [0.0f64; 3];
            let mut ok = true;
            for (ax, ga) in g.iter_mut().enumerate() {
                let mut a = v;
                let mut b = v;
                a[ax] += 1;
                b[ax] -= 1;
                let va = tsdf.voxel(a).filter(|x| x.weight >= min_weight);
                let vb = tsdf.voxel(b).filter(|x| x.weight >= min_weight);
                match (va, vb) {
                    (Some(a), Some(b)) => *ga = (a.distance - b.distance) as f64 / (2.0 * vs),
                    (Some(a), None) => *ga = (a.distance - d) as f64 / vs,
                    (None, Some(b)) => *ga = (d - b.distance) as f64 / vs,
                    (None, None) => ok = false,
                }
            }
            let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if !ok || n < 1e-6 {
                continue;
            }
            let nrm = [g[0] / n, g[1] / n, g[2] / n];
            let c = tsdf.voxel_center(v);
            let dd = d as f64;
            pts.push((
                [c.x - nrm[0] * dd, c.y - nrm[1] * dd, c.z - nrm[2] * dd],
                nrm,
            ));
        }
    }
    pts
}

/// Write the TSDF surface as an ASCII PLY point cloud with normals.
pub fn write_surface_ply(tsdf: &TsdfLayer, path: &Path) -> Result<usize, VizError> {
    let pts = surface_points(tsdf, 1e-4);
    let mut s = String::with_capacity(pts.len() * 60 + 256);
    s.push_str("ply\nformat ascii 1.0\ncomment quadwheel-map TSDF surface\n");
    s.push_str(&format!("element vertex {}\n", pts.len()));
    s.push_str("property float x\nproperty float y\nproperty float z\n");
    s.push_str("property float nx\nproperty float ny\nproperty float nz\nend_header\n");
    for (p, n) in &pts {
        s.push_str(&format!(
            "{:.4} {:.4} {:.4} {:.4} {:.4} {:.4}\n",
            p[0], p[1], p[2], n[0], n[1], n[2]
        ));
    }
    write_atomic(path, s.as_bytes())?;
    Ok(pts.len())
}
