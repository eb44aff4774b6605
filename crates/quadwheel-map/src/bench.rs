//! `quadwheel bench mapping`: single-thread timings of TSDF integration, incremental ESDF update
//! and the 2D slice on synthetic indoor depth frames.

use crate::map::{MapConfig, VoxelMap};
use crate::msgs::{CameraIntrinsics, DepthImage};
use crate::synthetic::{camera_pose, render_depth, Scene};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// TSDF milliseconds per frame, keyed by resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TsdfBenchMs {
    /// 160 x 120 frames.
    #[serde(rename = "160x120")]
    pub r160x120: f64,
    /// 320 x 240 frames.
    #[serde(rename = "320x240")]
    pub r320x240: f64,
}

/// Result of [`run_mapping_bench`]; JSON `{"tsdf_ms":{"160x120":x,"320x240":x},"esdf_ms":x,"slice_ms":x,...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappingBench {
    /// Mean ms per TSDF integration.
    pub tsdf_ms: TsdfBenchMs,
    /// Mean ms per incremental ESDF update (every frame but the first, 320 x 240 sequence).
    pub esdf_ms: f64,
    /// ms per 2D slice (distance transform included) of the whole map (minimum over replays).
    pub slice_ms: f64,
    /// ms of the first ESDF update (from an empty ESDF).
    pub esdf_first_ms: f64,
    /// Frames per sequence.
    pub frames: usize,
    /// Replays per sequence (per-frame minimum taken).
    pub repeats: usize,
    /// TSDF blocks after the 320 x 240 sequence.
    pub blocks: usize,
    /// Voxel size (m).
    pub voxel_size: f64,
}

/// The benchmark's camera trajectory: a robot-height camera (0.35 m) crossing the room of
/// [`Scene::indoor_room`] while panning.
pub fn bench_trajectory(frames: usize) -> Vec<Isometry3<f64>> {
    (0..frames)
        .map(|i| {
            let s = i as f64 / frames.max(1) as f64;
            let x = -3.0 + 4.0 * s;
            let y = 0.6 * (2.0 * std::f64::consts::PI * s).sin();
            let yaw = 0.8 * (2.0 * std::f64::consts::PI * s).sin();
            camera_pose([x, y, 0.35], yaw, 0.15)
        })
        .collect()
}

fn render_sequence(
    scene: &Scene,
    intr: &CameraIntrinsics,
    poses: &[Isometry3<f64>],
) -> Vec<DepthImage> {
    poses.iter().map(|p| render_depth(scene, intr, p)).collect()
}

/// Run the mapping benchmark over `frames` frames per resolution (hfov 1.5 rad), one thread.
/// Each sequence is replayed `repeats` times from an empty map; every frame's time is the
/// minimum over the replays (robust to preemption on a shared machine), then averaged over frames.
pub fn run_mapping_bench(frames: usize, repeats: usize) -> MappingBench {
    run_mapping_bench_with(&MapConfig::default(), frames, repeats)
}

/// [`run_mapping_bench`] with a given map configuration.
pub fn run_mapping_bench_with(config: &MapConfig, frames: usize, repeats: usize) -> MappingBench {
    let config = *config;
    let frames = frames.max(2);
    let repeats = repeats.max(1);
    let scene = Scene::indoor_room(4);
    let poses = bench_trajectory(frames);
    let mut tsdf_ms = [0.0f64; 2];
    let mut esdf_ms = 0.0;
    let mut esdf_first_ms = 0.0;
    let mut slice_ms = f64::INFINITY;
    let mut blocks = 0;
    for (k, (w, h)) in [(160usize, 120usize), (320, 240)].into_iter().enumerate() {
        let intr = CameraIntrinsics::from_hfov(w, h, 1.5);
        let seq = render_sequence(&scene, &intr, &poses);
        let mut t_tsdf = vec![f64::INFINITY; frames];
        let mut t_esdf = vec![f64::INFINITY; frames];
        for _ in 0..repeats {
            let mut map = VoxelMap::new(config);
            for (i, (img, pose)) in seq.iter().zip(&poses).enumerate() {
                let t0 = Instant::now();
                map.integrate(img, pose);
                t_tsdf[i] = t_tsdf[i].min(t0.elapsed().as_secs_f64());
                if k == 1 {
                    let t1 = Instant::now();
                    map.update_esdf();
                    t_esdf[i] = t_esdf[i].min(t1.elapsed().as_secs_f64());
                }
            }
            if k == 1 {
                let t2 = Instant::now();
                let cells = std::hint::black_box(map.slice()).known.len();
                slice_ms = slice_ms.min(t2.elapsed().as_secs_f64() * 1e3);
                tracing::debug!(cells, "slice cells");
                blocks = map.tsdf.num_blocks();
            }
        }
        tsdf_ms[k] = t_tsdf.iter().sum::<f64>() * 1e3 / frames as f64;
        if k == 1 {
            esdf_first_ms = t_esdf[0] * 1e3;
            esdf_ms = t_esdf[1..].iter().sum::<f64>() * 1e3 / (frames - 1) as f64;
        }
    }
    MappingBench {
        tsdf_ms: TsdfBenchMs {
            r160x120: tsdf_ms[0],
            r320x240: tsdf_ms[1],
        },
        esdf_ms,
        slice_ms,
        esdf_first_ms,
        frames,
        repeats,
        blocks,
        voxel_size: config.tsdf.voxel_size,
    }
}
