use nalgebra::Point3;
use quadwheel_map::synthetic::{render_depth, Scene};
use quadwheel_map::{CameraIntrinsics, MapConfig, VoxelMap};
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
    let s = map.slice();
    let d = &s.distance;
    let mut n = 0;
    for cy in 0..d.height {
        for cx in 0..d.width {
            let i = cy * d.width + cx;
            if !s.obstacle[i] {
                continue;
            }
            let (x, y) = d.cell_center(cx, cy);
            // min over boxes of 2D footprint distance, at z=0.3
            let sd = scene
                .boxes
                .iter()
                .map(|b| b.signed_distance(&Point3::new(x, y, 0.3)))
                .fold(f64::INFINITY, f64::min);
            if sd > 0.075 && x.abs() < 4.0 && y.abs() < 3.0 {
                n += 1;
                if n < 40 {
                    // find the voxels in the column
                    let mut zs = vec![];
                    for kz in 2..12 {
                        let z = (kz as f64 + 0.5) * 0.05;
                        if let Some(v) = map.tsdf.voxel_at(&Point3::new(x, y, z)) {
                            if v.weight > 0.0 && v.distance < 0.025 {
                                zs.push((z, v.distance, v.weight));
                            }
                        }
                    }
                    println!("stray ({x:.3},{y:.3}) box dist {sd:.3} voxels {:?}", zs);
                }
            }
        }
    }
    println!("stray {n}");
}
