//! Small exact checks: distance transform, hashing, voxel indexing.

use quadwheel_map::costmap::edt_2d;
use quadwheel_map::hash::FxHashMap;
use quadwheel_map::tsdf::{split_voxel_index, voxel_index_of, BLOCK_VOXELS};

#[test]
fn edt_matches_brute_force() {
    let (w, h) = (37usize, 23usize);
    // Deterministic pseudo-random obstacles (LCG).
    let mut s: u64 = 12345;
    let obstacle: Vec<bool> = (0..w * h)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33).is_multiple_of(17)
        })
        .collect();
    let d = edt_2d(&obstacle, w, h, 0.05);
    let obs: Vec<(usize, usize)> = (0..w * h)
        .filter(|&i| obstacle[i])
        .map(|i| (i % w, i / w))
        .collect();
    assert!(obs.len() > 20);
    let mut worst = 0.0f32;
    for y in 0..h {
        for x in 0..w {
            let b = obs
                .iter()
                .map(|&(ox, oy)| {
                    ((ox as f32 - x as f32).powi(2) + (oy as f32 - y as f32).powi(2)).sqrt()
                })
                .fold(f32::INFINITY, f32::min)
                * 0.05;
            worst = worst.max((d[y * w + x] - b).abs());
        }
    }
    assert!(worst < 1e-5, "worst EDT error {worst}");
    let empty = edt_2d(&[false; 12], 4, 3, 0.05);
    assert!(empty.iter().all(|v| v.is_infinite()));
}

#[test]
fn voxel_index_split_round_trips_negative_coordinates() {
    let mut n = 0;
    for x in [-17, -9, -8, -1, 0, 7, 8, 23] {
        for y in [-3, 5] {
            for z in [-8, 0, 15] {
                let (b, l) = split_voxel_index([x, y, z]);
                assert!(l < BLOCK_VOXELS);
                assert_eq!(voxel_index_of(b, l), [x, y, z]);
                n += 1;
            }
        }
    }
    assert_eq!(n, 48);
    assert_eq!(split_voxel_index([-1, -1, -1]).0, [-1, -1, -1]);
}

#[test]
fn fx_hash_map_works_for_block_keys() {
    let mut m: FxHashMap<[i32; 3], usize> = FxHashMap::default();
    let mut k = 0;
    for x in -20..20 {
        for y in -20..20 {
            for z in -3..3 {
                m.insert([x, y, z], k);
                k += 1;
            }
        }
    }
    assert_eq!(m.len(), 40 * 40 * 6);
    assert_eq!(m.get(&[-20, -20, -3]), Some(&0));
    assert_eq!(m.get(&[19, 19, 2]), Some(&(k - 1)));
    assert_eq!(m.get(&[20, 0, 0]), None);
}
