//! Survey the synthetic indoor room and write its map file, slice/costmap PNGs and surface PLY:
//! `cargo run -p quadwheel-map --release --example map_outputs -- OUT_DIR`.
use quadwheel_map::synthetic::{render_depth, survey_poses, Scene};
use quadwheel_map::{CameraIntrinsics, MapConfig, VoxelMap};

fn main() {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: map_outputs OUT_DIR");
        std::process::exit(2);
    };
    let scene = Scene::indoor_room(4);
    let intr = CameraIntrinsics::from_hfov(160, 120, 1.5);
    let mut map = VoxelMap::new(MapConfig::default());
    for p in survey_poses([-3.0, -2.0, 3.0, 2.0], 1.5, 0.35, 8, 0.2) {
        map.integrate(&render_depth(&scene, &intr, &p), &p);
    }
    map.update_esdf();
    match map.write_outputs(
        &std::path::Path::new(&dir).join("room.qwmap"),
        "indoor_room",
    ) {
        Ok(r) => println!("{}", serde_json::to_string(&r).unwrap_or_default()),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
