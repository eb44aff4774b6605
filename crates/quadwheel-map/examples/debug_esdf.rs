use quadwheel_map::esdf::{EsdfConfig, EsdfLayer};
use quadwheel_map::synthetic::{render_depth, Scene};
use quadwheel_map::{CameraIntrinsics, MapConfig, VoxelMap};
fn stats(name: &str, scene: &Scene, map: &VoxelMap, esdf: &EsdfLayer) {
    let (mut n, mut w1, mut over, mut under) = (0, 0, 0, 0);
    let mut hist = [0usize; 10];
    for (v, d) in esdf.observed_voxels() {
        let c = map.tsdf.voxel_center(v);
        let t = scene.signed_distance(&c);
        if !(t > 0.0 && t <= 1.0) || d <= 0.0 {
            continue;
        }
        n += 1;
        let e = d - t;
        if e.abs() <= 0.05 {
            w1 += 1
        } else if e > 0.0 {
            over += 1
        } else {
            under += 1
        }
        hist[((e.abs() / 0.05) as usize).min(9)] += 1;
    }
    println!(
        "{name}: n {n} within1 {:.3} over {over} under {under} hist {:?}",
        w1 as f64 / n as f64,
        hist
    );
}
fn main() {
    let scene = Scene::indoor_room(4);
    let poses = quadwheel_map::bench::bench_trajectory(24);
    let mut map = VoxelMap::new(MapConfig::default());
    let intr = CameraIntrinsics::from_hfov(160, 120, 1.5);
    for p in &poses {
        let img = render_depth(&scene, &intr, p);
        map.integrate(&img, p);
        map.update_esdf();
    }
    let mut batch = EsdfLayer::new(EsdfConfig::default(), 0.05);
    batch.update(&map.tsdf, &map.tsdf.sorted_block_indices());
    stats("incremental", &scene, &map, &map.esdf);
    stats("batch", &scene, &map, &batch);
    let mut b26 = EsdfLayer::new(
        EsdfConfig {
            connectivity_26: true,
            ..Default::default()
        },
        0.05,
    );
    b26.update(&map.tsdf, &map.tsdf.sorted_block_indices());
    stats("batch26", &scene, &map, &b26);
    classify(&scene, &map);
}
#[allow(dead_code)]
pub fn classify(scene: &Scene, map: &VoxelMap) {
    let mut counts = vec![0usize; scene.boxes.len() + 1];
    let mut zs = [0usize; 10];
    for (v, d) in map.esdf.observed_voxels() {
        let c = map.tsdf.voxel_center(v);
        let t = scene.signed_distance(&c);
        if !(t > 0.0 && t <= 1.0) || d <= 0.0 || d - t < 0.1 {
            continue;
        }
        let mut best = (c.z, 0usize);
        for (i, b) in scene.boxes.iter().enumerate() {
            let s = b.signed_distance(&c);
            if s < best.0 {
                best = (s, i + 1);
            }
        }
        counts[best.1] += 1;
        zs[((c.z / 0.1) as usize).min(9)] += 1;
    }
    println!(
        "over>2vox by nearest primitive (0=floor): {:?} by z/0.1: {:?}",
        counts, zs
    );
}
