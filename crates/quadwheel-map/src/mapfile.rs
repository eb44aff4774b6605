//! Versioned binary map files: the TSDF blocks (the ESDF is recomputed on load).
//!
//! Layout (little-endian):
//! ```text
//! magic           8  b"QWMAP\x00\r\n"
//! format_version  u32
//! voxel_size      f64 (m)
//! block_side      u32 (8)
//! world_name_len  u32, world_name (UTF-8)
//! payload_len     u64
//! checksum        u64 FNV-1a 64 of the payload
//! payload:        TsdfConfig fields, n_blocks u64, then per block:
//!                 index 3 x i32, distance 512 x f32, weight 512 x f32
//! ```
//! Written to a temp file in the same folder, synced, then renamed over the target.

use crate::tsdf::{
    BlockIndex, TsdfBlock, TsdfConfig, TsdfLayer, TsdfWeighting, BLOCK_SIDE, BLOCK_VOXELS,
};
use std::path::{Path, PathBuf};

/// File magic.
pub const MAGIC: [u8; 8] = *b"QWMAP\x00\r\n";
/// Current format version.
pub const FORMAT_VERSION: u32 = 1;

/// Why a map file was refused.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// Reading or writing failed.
    #[error("map file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Not a quadwheel map file.
    #[error("{path} is not a quadwheel map file (bad magic)")]
    BadMagic {
        /// The file.
        path: PathBuf,
    },
    /// Written by a format version this build cannot read.
    #[error("{path}: map format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// Shorter than its header says.
    #[error("{path} is truncated: {what} needs {needed} bytes, {available} available")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// What was being read.
        what: &'static str,
        /// Bytes needed.
        needed: u64,
        /// Bytes present.
        available: u64,
    },
    /// Payload checksum mismatch.
    #[error("{path}: checksum mismatch (file says {expected:#018x}, payload hashes to {actual:#018x}); the file is corrupt")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// Stored checksum.
        expected: u64,
        /// Computed checksum.
        actual: u64,
    },
    /// Voxel size differs from what the caller needs.
    #[error("{path}: map voxel size {found} m differs from the expected {expected} m")]
    VoxelSizeMismatch {
        /// The file.
        path: PathBuf,
        /// Voxel size in the file.
        found: f64,
        /// Voxel size expected.
        expected: f64,
    },
    /// Structurally invalid content.
    #[error("{path}: corrupt map file: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// The header of a map file (what `map build --json` and error messages report).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapHeader {
    /// Format version.
    pub format_version: u32,
    /// Voxel size (m).
    pub voxel_size: f64,
    /// World the map was surveyed in.
    pub world_name: String,
    /// Payload bytes.
    pub payload_len: u64,
    /// FNV-1a 64 checksum of the payload.
    pub checksum: u64,
}

/// A loaded map file.
#[derive(Debug, Clone)]
pub struct MapFile {
    /// Name of the world the map was surveyed in.
    pub world_name: String,
    /// The TSDF.
    pub tsdf: TsdfLayer,
}

/// FNV-1a 64-bit hash.
pub fn fnv1a64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn encode_payload(tsdf: &TsdfLayer) -> Vec<u8> {
    let c = tsdf.config();
    let idx = tsdf.sorted_block_indices();
    let mut p = Vec::with_capacity(64 + idx.len() * (12 + 8 * BLOCK_VOXELS));
    p.extend_from_slice(&c.truncation_voxels.to_le_bytes());
    p.extend_from_slice(&c.max_weight.to_le_bytes());
    p.extend_from_slice(&c.max_integration_distance.to_le_bytes());
    p.extend_from_slice(&c.min_integration_distance.to_le_bytes());
    p.push(match c.weighting {
        TsdfWeighting::Constant => 0,
        TsdfWeighting::InverseSquare => 1,
    });
    p.extend_from_slice(&c.free_space_carving.to_le_bytes());
    p.push(c.silhouette_check as u8);
    p.extend_from_slice(&c.allocation_ray_spacing.to_le_bytes());
    p.extend_from_slice(&(idx.len() as u64).to_le_bytes());
    for bi in &idx {
        let Some(b) = tsdf.block(bi) else { continue };
        for k in bi {
            p.extend_from_slice(&k.to_le_bytes());
        }
        for d in &b.distance {
            p.extend_from_slice(&d.to_le_bytes());
        }
        for w in &b.weight {
            p.extend_from_slice(&w.to_le_bytes());
        }
    }
    p
}

/// Encode a map to bytes (header + payload).
pub fn encode(tsdf: &TsdfLayer, world_name: &str) -> Vec<u8> {
    let payload = encode_payload(tsdf);
    let mut out = Vec::with_capacity(payload.len() + 64 + world_name.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&tsdf.voxel_size().to_le_bytes());
    out.extend_from_slice(&(BLOCK_SIDE as u32).to_le_bytes());
    out.extend_from_slice(&(world_name.len() as u32).to_le_bytes());
    out.extend_from_slice(world_name.as_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a64(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Save atomically: temp file in the same folder, fsync, rename.
pub fn save(path: &Path, tsdf: &TsdfLayer, world_name: &str) -> Result<(), MapFileError> {
    let io = |source| MapFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = encode(tsdf, world_name);
    quadwheel_robot::fsutil::write_atomic(path, &bytes).map_err(io)?;
    tracing::info!(path = %path.display(), blocks = tsdf.num_blocks(), bytes = bytes.len(), "map saved");
    Ok(())
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], MapFileError> {
        let avail = self.data.len() - self.pos;
        if n > avail {
            return Err(MapFileError::Truncated {
                path: self.path.to_path_buf(),
                what,
                needed: n as u64,
                available: avail as u64,
            });
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], MapFileError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, MapFileError> {
        Ok(u32::from_le_bytes(self.arr(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, MapFileError> {
        Ok(u64::from_le_bytes(self.arr(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, MapFileError> {
        Ok(f64::from_le_bytes(self.arr(what)?))
    }
    fn f32(&mut self, what: &'static str) -> Result<f32, MapFileError> {
        Ok(f32::from_le_bytes(self.arr(what)?))
    }
    fn i32(&mut self, what: &'static str) -> Result<i32, MapFileError> {
        Ok(i32::from_le_bytes(self.arr(what)?))
    }
}

/// Parse and check a map file's header (magic, version, voxel size); returns it and the payload
/// offset. Does not verify the payload.
pub fn decode_header(
    bytes: &[u8],
    path: &Path,
    expected_voxel_size: Option<f64>,
) -> Result<(MapHeader, usize), MapFileError> {
    let pb = || path.to_path_buf();
    let mut r = Reader {
        data: bytes,
        pos: 0,
        path,
    };
    let magic: [u8; 8] = match r.arr("magic") {
        Ok(m) => m,
        Err(_) => return Err(MapFileError::BadMagic { path: pb() }),
    };
    if magic != MAGIC {
        return Err(MapFileError::BadMagic { path: pb() });
    }
    let version = r.u32("format version")?;
    if version != FORMAT_VERSION {
        return Err(MapFileError::UnsupportedVersion {
            path: pb(),
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let voxel_size = r.f64("voxel size")?;
    if !(voxel_size.is_finite() && voxel_size > 0.0) {
        return Err(MapFileError::Corrupt {
            path: pb(),
            reason: format!("voxel size {voxel_size}"),
        });
    }
    if let Some(e) = expected_voxel_size {
        if (e - voxel_size).abs() > 1e-9 * e.abs().max(1.0) {
            return Err(MapFileError::VoxelSizeMismatch {
                path: pb(),
                found: voxel_size,
                expected: e,
            });
        }
    }
    let side = r.u32("block side")?;
    if side as usize != BLOCK_SIDE {
        return Err(MapFileError::Corrupt {
            path: pb(),
            reason: format!("block side {side}, expected {BLOCK_SIDE}"),
        });
    }
    let name_len = r.u32("world name length")? as usize;
    let name = r.take(name_len, "world name")?;
    let world_name = String::from_utf8(name.to_vec()).map_err(|_| MapFileError::Corrupt {
        path: pb(),
        reason: "world name is not UTF-8".into(),
    })?;
    let payload_len = r.u64("payload length")?;
    let checksum = r.u64("checksum")?;
    Ok((
        MapHeader {
            format_version: version,
            voxel_size,
            world_name,
            payload_len,
            checksum,
        },
        r.pos,
    ))
}

/// Read only the header of a map file (checks magic, version and voxel size).
pub fn read_header(
    path: &Path,
    expected_voxel_size: Option<f64>,
) -> Result<MapHeader, MapFileError> {
    let bytes = std::fs::read(path).map_err(|source| MapFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode_header(&bytes, path, expected_voxel_size).map(|(h, _)| h)
}

/// Decode a map from bytes; `path` names the source in errors. `expected_voxel_size` (m), if
/// given, must match the file's.
pub fn decode(
    bytes: &[u8],
    path: &Path,
    expected_voxel_size: Option<f64>,
) -> Result<MapFile, MapFileError> {
    let pb = || path.to_path_buf();
    let (header, pos) = decode_header(bytes, path, expected_voxel_size)?;
    let MapHeader {
        voxel_size,
        world_name,
        payload_len,
        checksum,
        ..
    } = header;
    let r = Reader {
        data: bytes,
        pos,
        path,
    };
    let avail = (bytes.len() - r.pos) as u64;
    if payload_len > avail {
        return Err(MapFileError::Truncated {
            path: pb(),
            what: "payload",
            needed: payload_len,
            available: avail,
        });
    }
    if payload_len < avail {
        return Err(MapFileError::Corrupt {
            path: pb(),
            reason: format!("{} bytes after the payload", avail - payload_len),
        });
    }
    let payload = &bytes[r.pos..];
    let actual = fnv1a64(payload);
    if actual != checksum {
        return Err(MapFileError::Checksum {
            path: pb(),
            expected: checksum,
            actual,
        });
    }
    let mut p = Reader {
        data: payload,
        pos: 0,
        path,
    };
    let truncation_voxels = p.f64("truncation")?;
    let max_weight = p.f32("max weight")?;
    let max_integration_distance = p.f64("max integration distance")?;
    let min_integration_distance = p.f64("min integration distance")?;
    let weighting = match p.arr::<1>("weighting")?[0] {
        0 => TsdfWeighting::Constant,
        1 => TsdfWeighting::InverseSquare,
        x => {
            return Err(MapFileError::Corrupt {
                path: pb(),
                reason: format!("weighting code {x}"),
            })
        }
    };
    let free_space_carving = p.f64("free space carving")?;
    let silhouette_check = p.arr::<1>("silhouette check")?[0] != 0;
    let allocation_ray_spacing = p.f64("allocation ray spacing")?;
    let config = TsdfConfig {
        voxel_size,
        truncation_voxels,
        max_weight,
        max_integration_distance,
        min_integration_distance,
        weighting,
        free_space_carving,
        silhouette_check,
        allocation_ray_spacing,
    };
    let n = p.u64("block count")?;
    let per_block = (12 + 8 * BLOCK_VOXELS) as u64;
    let rest = (payload.len() - p.pos) as u64;
    if n.checked_mul(per_block) != Some(rest) {
        return Err(MapFileError::Corrupt {
            path: pb(),
            reason: format!(
                "{n} blocks need {} bytes, payload has {rest}",
                n.saturating_mul(per_block)
            ),
        });
    }
    let mut tsdf = TsdfLayer::new(config);
    for _ in 0..n {
        let bi: BlockIndex = [
            p.i32("block index")?,
            p.i32("block index")?,
            p.i32("block index")?,
        ];
        let mut blk = TsdfBlock::default();
        for d in blk.distance.iter_mut() {
            *d = p.f32("distance")?;
        }
        for w in blk.weight.iter_mut() {
            *w = p.f32("weight")?;
        }
        tsdf.insert_block(bi, blk);
    }
    Ok(MapFile { world_name, tsdf })
}

/// Load and validate a map file.
pub fn load(path: &Path, expected_voxel_size: Option<f64>) -> Result<MapFile, MapFileError> {
    let bytes = std::fs::read(path).map_err(|source| MapFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let m = decode(&bytes, path, expected_voxel_size)?;
    tracing::info!(path = %path.display(), world = %m.world_name, blocks = m.tsdf.num_blocks(), "map loaded");
    Ok(m)
}
