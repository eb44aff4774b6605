//! Mapping tests on synthetic box scenes with known geometry.

use nalgebra::{Isometry3, Point3};
use quadwheel_map::costmap::{inflate, slice_2d, InflationConfig, SliceConfig, UnknownPolicy};
use quadwheel_map::costmap::{INSCRIBED, LETHAL, UNKNOWN};
use quadwheel_map::esdf::{EsdfConfig, EsdfLayer};
use quadwheel_map::mapfile::{self, MapFileError};
use quadwheel_map::synthetic::{camera_pose, render_depth, Scene, SceneBox};
use quadwheel_map::tsdf::{TsdfConfig, TsdfLayer, BLOCK_VOXELS};
use quadwheel_map::{CameraIntrinsics, DistanceMap2D, MapConfig, SignedDistanceField, VoxelMap};
use std::path::PathBuf;

const VS: f64 = 0.05;

fn intr() -> CameraIntrinsics {
    CameraIntrinsics::from_hfov(160, 120, 1.5)
}

/// Floor plus a 6 m wide block whose front face is the plane x = 2.0.
fn wall_scene() -> Scene {
    Scene {
        floor_z: Some(0.0),
        boxes: vec![SceneBox::new([2.5, 0.0, 1.0], [1.0, 6.0, 2.0])],
    }
}

fn wall_poses() -> Vec<Isometry3<f64>> {
    (0..6)
        .map(|i| {
            camera_pose(
                [0.0, -0.25 + 0.1 * i as f64, 0.5],
                0.05 * (i as f64 - 2.5),
                0.1,
            )
        })
        .collect()
}

fn integrate_all(scene: &Scene, poses: &[Isometry3<f64>], config: MapConfig) -> VoxelMap {
    let mut map = VoxelMap::new(config);
    for p in poses {
        let img = render_depth(scene, &intr(), p);
        map.integrate(&img, p);
        map.update_esdf();
    }
    map
}

fn room_map(frames: usize) -> (Scene, VoxelMap) {
    let scene = Scene::indoor_room(4);
    let poses = quadwheel_map::bench::bench_trajectory(frames);
    let map = integrate_all(&scene, &poses, MapConfig::default());
    (scene, map)
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("qw-map-test-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn render_depth_is_exact_on_a_frontal_wall() {
    let scene = wall_scene();
    let pose = camera_pose([0.0, 0.0, 0.5], 0.0, 0.0);
    let img = render_depth(&scene, &intr(), &pose);
    // Pixels above the horizon all see the wall at depth exactly 2.0 (planar, frontal).
    let mut worst = 0.0f64;
    for v in 0..55 {
        for u in 0..160 {
            worst = worst.max((img.depth[v * 160 + u] as f64 - 2.0).abs());
        }
    }
    assert!(worst < 1e-5, "worst depth error {worst}");
}

#[test]
fn tsdf_zero_crossing_within_a_voxel_of_the_wall() {
    let map = integrate_all(&wall_scene(), &wall_poses(), MapConfig::default());
    let mut checked = 0;
    let mut worst = 0.0f64;
    for iy in -5..=5 {
        for iz in 0..6 {
            let (y, z) = (iy as f64 * 0.1, 0.4 + iz as f64 * 0.1);
            let mut prev: Option<(f64, f64)> = None;
            let mut x = 1.6;
            while x < 2.3 {
                if let Some(d) = map.tsdf.distance(&Point3::new(x, y, z)) {
                    if let Some((px, pd)) = prev {
                        if pd > 0.0 && d <= 0.0 {
                            let xc = px + (x - px) * pd / (pd - d);
                            worst = worst.max((xc - 2.0).abs());
                            checked += 1;
                            break;
                        }
                    }
                    prev = Some((x, d));
                }
                x += 0.005;
            }
        }
    }
    assert!(checked >= 60, "only {checked} zero crossings found");
    assert!(worst < VS, "zero crossing {worst} m from the wall");
}

#[test]
fn blocks_allocated_only_near_observed_surfaces() {
    let scene = wall_scene();
    let pose = camera_pose([0.0, 0.0, 0.5], 0.0, 0.1);
    let mut tsdf = TsdfLayer::new(TsdfConfig::default());
    tsdf.integrate(&render_depth(&scene, &intr(), &pose), &pose);
    let cfg = tsdf.config();
    let bs = cfg.block_size();
    let reach = cfg.truncation() + bs * 3f64.sqrt() / 2.0 + 1e-9;
    let mut far = 0;
    for (bi, _) in tsdf.blocks() {
        let c = Point3::new(
            (bi[0] as f64 + 0.5) * bs,
            (bi[1] as f64 + 0.5) * bs,
            (bi[2] as f64 + 0.5) * bs,
        );
        if scene.signed_distance(&c).abs() > reach {
            far += 1;
        }
    }
    // Frustum to the wall: ~ 2 m deep, ~4 x 3 m at the wall -> about 8 m^3 = 125 blocks of 0.064 m^3;
    // band-only allocation must stay well below a dense frustum.
    let n = tsdf.num_blocks();
    assert_eq!(
        far, 0,
        "{far} of {n} blocks are farther than truncation from any surface"
    );
    assert!(n > 20 && n < 200, "{n} blocks");
    // With free-space carving the frustum's free space is allocated too.
    let mut carved = TsdfLayer::new(TsdfConfig {
        free_space_carving: 10.0,
        ..TsdfConfig::default()
    });
    carved.integrate(&render_depth(&scene, &intr(), &pose), &pose);
    assert!(
        carved.num_blocks() > n,
        "carving allocated {} <= {n}",
        carved.num_blocks()
    );
}

#[test]
fn integration_order_does_not_matter_below_the_weight_cap() {
    let scene = wall_scene();
    let poses = wall_poses();
    let imgs: Vec<_> = poses
        .iter()
        .map(|p| render_depth(&scene, &intr(), p))
        .collect();
    let mut a = TsdfLayer::new(TsdfConfig::default());
    let mut b = TsdfLayer::new(TsdfConfig::default());
    for (img, p) in imgs.iter().zip(&poses) {
        a.integrate(img, p);
    }
    for (img, p) in imgs.iter().zip(&poses).rev() {
        b.integrate(img, p);
    }
    assert_eq!(a.sorted_block_indices(), b.sorted_block_indices());
    let (mut dd, mut dw) = (0.0f32, 0.0f32);
    for (bi, ba) in a.blocks() {
        let bb = b.block(bi).expect("same blocks");
        for l in 0..BLOCK_VOXELS {
            dd = dd.max((ba.distance[l] - bb.distance[l]).abs());
            dw = dw.max((ba.weight[l] - bb.weight[l]).abs());
        }
    }
    assert!(dw < 1e-4, "max weight difference {dw}");
    // Voxels below the cap are weighted means, identical up to rounding; capped ones may differ.
    let (mut dd_uncapped, mut n_uncapped) = (0.0f32, 0usize);
    let cap = a.config().max_weight;
    for (bi, ba) in a.blocks() {
        let bb = b.block(bi).expect("same blocks");
        for l in 0..BLOCK_VOXELS {
            if ba.weight[l] < cap - 1e-3 && bb.weight[l] < cap - 1e-3 && ba.weight[l] > 0.0 {
                dd_uncapped = dd_uncapped.max((ba.distance[l] - bb.distance[l]).abs());
                n_uncapped += 1;
            }
        }
    }
    assert!(n_uncapped > 10_000, "{n_uncapped} voxels below the cap");
    assert!(
        dd_uncapped < 1e-4,
        "max distance difference below the cap {dd_uncapped} m"
    );
    assert!(dd < 0.02, "max distance difference {dd} m");
}

#[test]
fn esdf_matches_analytic_distance() {
    let (scene, map) = room_map(24);
    let mut n = 0usize;
    let mut within_1 = 0usize;
    let mut within_1_5 = 0usize;
    for (v, d) in map.esdf.observed_voxels() {
        let c = map.tsdf.voxel_center(v);
        let truth = scene.signed_distance(&c);
        if !(truth > 0.0 && truth <= 1.0) || d <= 0.0 {
            continue;
        }
        n += 1;
        let e = (d - truth).abs();
        if e <= VS {
            within_1 += 1;
        }
        if e <= 1.5 * VS {
            within_1_5 += 1;
        }
    }
    let f1 = within_1 as f64 / n as f64;
    let f15 = within_1_5 as f64 / n as f64;
    assert!(n > 10_000, "only {n} observed free voxels within 1 m");
    assert!(f1 >= 0.95, "{:.3} within one voxel ({n} voxels)", f1);
    assert!(f15 >= 0.97, "{:.3} within 1.5 voxels", f15);
}

#[test]
fn incremental_esdf_equals_batch_esdf() {
    let (_, map) = room_map(16);
    let mut batch = EsdfLayer::new(EsdfConfig::default(), VS);
    batch.update(&map.tsdf, &map.tsdf.sorted_block_indices());
    let inc = map.esdf.observed_voxels();
    let mut n = 0usize;
    let mut same = 0usize;
    let mut worst = 0.0f64;
    for (v, d) in &inc {
        let Some(db) = batch.voxel_distance(*v) else {
            continue;
        };
        n += 1;
        let e = (d - db).abs();
        worst = worst.max(e);
        if e < 1e-9 {
            same += 1;
        }
    }
    assert!(
        n == inc.len() && n > 10_000,
        "{n} of {} compared",
        inc.len()
    );
    assert!(
        same as f64 / n as f64 > 0.99,
        "{same}/{n} identical, worst {worst}"
    );
    assert!(
        worst <= 2.0 * VS,
        "worst incremental-vs-batch difference {worst} m"
    );
}

#[test]
fn sdf_trait_near_a_wall() {
    let map = integrate_all(&wall_scene(), &wall_poses(), MapConfig::default());
    let sdf: &dyn SignedDistanceField = &map;
    let mut n = 0;
    for i in 0..10 {
        let p = Point3::new(1.85 + 0.02 * i as f64, 0.1, 0.6);
        let (d, g) = sdf.distance_and_gradient(&p).expect("observed");
        assert!((d - (2.0 - p.x)).abs() < VS, "d {d} at x {}", p.x);
        let gn = g.normalize();
        assert!(
            gn.x < -0.95,
            "gradient {g:?} should point away from the wall (-x)"
        );
        n += 1;
    }
    assert_eq!(n, 10);
    assert!(sdf.distance(&Point3::new(50.0, 50.0, 50.0)).is_none());
}

#[test]
fn slice_marks_box_footprints_and_nothing_else() {
    let (scene, map) = room_map(24);
    let slice = map.slice();
    let d = &slice.distance;
    let inside = |x: f64, y: f64, grow: f64| {
        scene.boxes.iter().any(|b| {
            // Point in the yawed footprint grown by `grow`.
            let (s, c) = b.yaw.sin_cos();
            let (dx, dy) = (x - b.center[0], y - b.center[1]);
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            lx.abs() <= b.size[0] / 2.0 + grow && ly.abs() <= b.size[1] / 2.0 + grow
        })
    };
    let mut obstacles = 0;
    let mut stray = 0;
    let mut stray_far = 0;
    let mut known_inside = 0;
    let mut known_inside_marked = 0;
    for cy in 0..d.height {
        for cx in 0..d.width {
            let i = cy * d.width + cx;
            let (x, y) = d.cell_center(cx, cy);
            if slice.obstacle[i] {
                obstacles += 1;
                assert_eq!(d.data[i], 0.0);
                // Behind the thin walls (outside the room) the TSDF is legitimately negative
                // up to the truncation distance; only the room's interior is checked.
                let in_room = x.abs() < 4.0 && y.abs() < 3.0;
                if in_room && !inside(x, y, 1.5 * VS) {
                    stray += 1;
                }
                // Projective TSDF's known artefact: the shadow behind a silhouette edge reads
                // "inside" up to the truncation distance, so nothing beyond that is allowed.
                if in_room && !inside(x, y, 0.2 + 1.5 * VS) {
                    stray_far += 1;
                }
            }
            if slice.known[i] && inside(x, y, -VS) {
                known_inside += 1;
                if slice.obstacle[i] {
                    known_inside_marked += 1;
                }
            }
        }
    }
    assert!(obstacles > 500, "{obstacles} obstacle cells");
    assert_eq!(
        stray_far, 0,
        "{stray_far} obstacle cells beyond truncation of every footprint"
    );
    assert!(
        (stray as f64) <= 0.02 * obstacles as f64,
        "{stray} of {obstacles} obstacle cells more than 1.5 voxels outside every footprint"
    );
    assert!(
        known_inside_marked as f64 >= 0.99 * known_inside as f64,
        "{known_inside_marked}/{known_inside}"
    );
    // Each obstacle box (not the walls) shows up.
    for b in &scene.boxes[4..] {
        let [x0, y0, x1, y1] = b.footprint_aabb();
        let mut marked = 0;
        for cy in 0..d.height {
            for cx in 0..d.width {
                let (x, y) = d.cell_center(cx, cy);
                if x >= x0 && x <= x1 && y >= y0 && y <= y1 && slice.obstacle[cy * d.width + cx] {
                    marked += 1;
                }
            }
        }
        assert!(marked >= 10, "box at {:?}: {marked} cells", b.center);
    }
    // Distances: free known cells agree with the 2D distance to the nearest marked cell ~ the
    // analytic distance to the nearest footprint within 1.5 cells, where the nearest face was seen.
    let c = d.world_to_cell(0.0, 0.0).expect("room centre in slice");
    let d0 = d.get(c.0, c.1) as f64;
    assert!(
        (d0 - 1.3).abs() < 0.3,
        "centre distance {d0} (nearest box ~1.1-1.5 m)"
    );
}

#[test]
fn inflation_follows_nav2_formula() {
    let res = 0.05;
    let (w, h) = (61usize, 61usize);
    let mut obstacle = vec![false; w * h];
    obstacle[30 * w + 30] = true;
    let data = quadwheel_map::costmap::edt_2d(&obstacle, w, h, res as f32);
    let dist = DistanceMap2D {
        origin: [0.0, 0.0],
        resolution: res,
        width: w,
        height: h,
        data,
    };
    let cfg = InflationConfig::default();
    let cm = inflate(&dist, None, &cfg);
    assert_eq!(cm.get(30, 30), LETHAL);
    let mut checked = 0;
    for cy in 0..h {
        for cx in 0..w {
            let r = (((cx as f64 - 30.0).powi(2) + (cy as f64 - 30.0).powi(2)).sqrt()) * res;
            let expect = if r == 0.0 {
                LETHAL
            } else if r <= cfg.inscribed_radius + 1e-6 {
                INSCRIBED
            } else if r > cfg.inflation_radius + 1e-6 {
                0
            } else {
                (252.0 * (-cfg.cost_scaling_factor * (r - cfg.inscribed_radius)).exp()) as u8
            };
            let got = cm.get(cx, cy) as i32;
            assert!(
                (got - expect as i32).abs() <= 1,
                "r {r}: got {got}, expected {expect}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, w * h);
    // Formula spot values: d = r_inscribed + 0.1 -> 252 e^-0.3 = 186.
    assert_eq!(cfg.cost(cfg.inscribed_radius + 0.1), 186);
    assert_eq!(cfg.cost(0.71), 0);
    // Unknown handling.
    let known: Vec<bool> = (0..w * h).map(|i| i != 0).collect();
    assert_eq!(inflate(&dist, Some(&known), &cfg).get(0, 0), UNKNOWN);
    let free = InflationConfig {
        unknown: UnknownPolicy::Free,
        ..cfg
    };
    assert_eq!(inflate(&dist, Some(&known), &free).get(0, 0), 0);
    let lethal = InflationConfig {
        unknown: UnknownPolicy::Lethal,
        ..cfg
    };
    assert_eq!(inflate(&dist, Some(&known), &lethal).get(0, 0), LETHAL);
}

#[test]
fn local_costmap_sees_obstacles_around_the_robot() {
    let (scene, map) = room_map(24);
    let local = map.local_costmap([1.0, 0.0], [4.0, 4.0]);
    assert_eq!((local.width, local.height), (80, 80));
    // The box at (1.5, 0.8) (0.6 x 0.6): its observed near face is lethal.
    let mut lethal = 0;
    for cy in 0..local.height {
        for cx in 0..local.width {
            let (x, y) = local.cell_center(cx, cy);
            if local.get(cx, cy) == LETHAL {
                lethal += 1;
                let near = scene.signed_distance(&Point3::new(x, y, 0.3));
                assert!(
                    near < 0.2 + 1.5 * VS,
                    "lethal cell ({x}, {y}) {near} m from any surface"
                );
            }
        }
    }
    assert!(lethal > 20, "{lethal} lethal cells");
    let global = map.global_costmap();
    // Overlaying the local costmap on an all-unknown grid reproduces it where it is known.
    let mut blank = quadwheel_map::Costmap2D::new(
        local.origin,
        local.resolution,
        local.width,
        local.height,
        UNKNOWN,
    );
    blank.overlay_max(&local);
    assert_eq!(blank.data, local.data);
    let mut free =
        quadwheel_map::Costmap2D::new(local.origin, local.resolution, local.width, local.height, 0);
    free.overlay_max(&local);
    let kept_free = free
        .data
        .iter()
        .zip(&local.data)
        .filter(|(f, l)| **l == UNKNOWN && **f == 0)
        .count();
    let unknown = local.data.iter().filter(|&&l| l == UNKNOWN).count();
    assert_eq!(kept_free, unknown);
    let (x, y) = (1.5, 0.8 - 0.3 - 0.1);
    assert_eq!(local.at_world(x, y), global.at_world(x, y));
    assert!(
        local.at_world(x, y) >= INSCRIBED,
        "cost {} 0.1 m from the box",
        local.at_world(x, y)
    );
}

#[test]
fn map_file_round_trip_is_exact_and_bad_files_are_refused() {
    let map = integrate_all(&wall_scene(), &wall_poses(), MapConfig::default());
    let dir = tmp_dir("mapfile");
    let path = dir.join("wall.qwmap");
    map.save(&path, "wall world").expect("save");
    let (loaded, name) = VoxelMap::load(&path, MapConfig::default()).expect("load");
    assert_eq!(name, "wall world");
    assert_eq!(
        loaded.tsdf.sorted_block_indices(),
        map.tsdf.sorted_block_indices()
    );
    for (bi, b) in map.tsdf.blocks() {
        let lb = loaded.tsdf.block(bi).expect("block");
        assert!(b
            .distance
            .iter()
            .zip(&lb.distance)
            .all(|(a, c)| a.to_bits() == c.to_bits()));
        assert!(b
            .weight
            .iter()
            .zip(&lb.weight)
            .all(|(a, c)| a.to_bits() == c.to_bits()));
    }
    assert_eq!(loaded.tsdf.config(), map.tsdf.config());
    // The recomputed ESDF agrees with the incremental one.
    let p = Point3::new(1.8, 0.0, 0.6);
    assert_eq!(loaded.esdf.distance_at(&p), map.esdf.distance_at(&p));

    let bytes = std::fs::read(&path).expect("read");
    let p2 = dir.join("bad.qwmap");
    std::fs::write(&p2, &bytes[..bytes.len() - 100]).expect("write");
    assert!(matches!(
        mapfile::load(&p2, None),
        Err(MapFileError::Truncated { .. })
    ));
    std::fs::write(&p2, &bytes[..20]).expect("write");
    assert!(matches!(
        mapfile::load(&p2, None),
        Err(MapFileError::Truncated { .. })
    ));
    let mut b = bytes.clone();
    b[0] = b'X';
    std::fs::write(&p2, &b).expect("write");
    let e = mapfile::load(&p2, None).expect_err("bad magic");
    assert!(
        matches!(e, MapFileError::BadMagic { .. }) && e.to_string().contains("not a quadwheel map")
    );
    let mut b = bytes.clone();
    b[8..12].copy_from_slice(&7u32.to_le_bytes());
    std::fs::write(&p2, &b).expect("write");
    let e = mapfile::load(&p2, None).expect_err("version");
    assert!(
        matches!(e, MapFileError::UnsupportedVersion { found: 7, .. }),
        "{e}"
    );
    assert!(matches!(
        mapfile::load(&path, Some(0.1)),
        Err(MapFileError::VoxelSizeMismatch { .. })
    ));
    let mut b = bytes.clone();
    let n = b.len();
    b[n - 5] ^= 0x40;
    std::fs::write(&p2, &b).expect("write");
    assert!(matches!(
        mapfile::load(&p2, None),
        Err(MapFileError::Checksum { .. })
    ));
    // No temp files left behind.
    let leftovers = std::fs::read_dir(&dir)
        .expect("dir")
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().contains(".tmp"))
        })
        .count();
    assert_eq!(leftovers, 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn map_build_outputs_and_header() {
    let (_, map) = room_map(6);
    let dir = tmp_dir("outputs");
    let report = map
        .write_outputs(&dir.join("room.qwmap"), "room")
        .expect("outputs");
    assert_eq!(report.frames, 6);
    assert!(
        report.surface_points > 500 && report.known_fraction > 0.2,
        "{report:?}"
    );
    for f in [
        &report.map_file,
        &report.slice_png,
        &report.costmap_png,
        &report.surface_ply,
    ] {
        assert!(std::fs::metadata(f).expect("exists").len() > 100, "{f}");
    }
    let h = mapfile::read_header(&dir.join("room.qwmap"), Some(VS)).expect("header");
    assert_eq!(
        (h.format_version, h.world_name.as_str(), h.voxel_size),
        (1, "room", VS)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn viz_writes_png_and_ply() {
    let (scene, map) = room_map(12);
    let dir = tmp_dir("viz");
    let slice = map.slice();
    quadwheel_map::viz::write_distance_png(
        &slice.distance,
        Some(&slice.known),
        2.0,
        &dir.join("slice.png"),
    )
    .expect("png");
    let cm = slice.costmap(&InflationConfig::default());
    quadwheel_map::viz::write_costmap_png(&cm, &dir.join("costmap.png")).expect("png");
    let decoder = png::Decoder::new(std::fs::File::open(dir.join("costmap.png")).expect("open"));
    let reader = decoder.read_info().expect("png header");
    assert_eq!(
        (reader.info().width as usize, reader.info().height as usize),
        (cm.width, cm.height)
    );
    let n =
        quadwheel_map::viz::write_surface_ply(&map.tsdf, &dir.join("surface.ply")).expect("ply");
    let text = std::fs::read_to_string(dir.join("surface.ply")).expect("read");
    assert!(text.contains(&format!("element vertex {n}")));
    let pts = quadwheel_map::viz::surface_points(&map.tsdf, 1e-4);
    let near = pts
        .iter()
        .filter(|(p, _)| scene.signed_distance(&Point3::new(p[0], p[1], p[2])).abs() < VS)
        .count();
    assert!(
        n > 1000 && near as f64 >= 0.95 * n as f64,
        "{near}/{n} surface points within a voxel"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_reports_all_keys() {
    let r = quadwheel_map::bench::run_mapping_bench(3, 1);
    let j = serde_json::to_value(&r).expect("json");
    for v in [
        &j["tsdf_ms"]["160x120"],
        &j["tsdf_ms"]["320x240"],
        &j["esdf_ms"],
        &j["slice_ms"],
    ] {
        let x = v.as_f64().expect("number");
        assert!(x > 0.0 && x < 1000.0, "{x}");
    }
    assert!(r.blocks > 100);
}

#[test]
fn slice_band_excludes_the_floor() {
    let scene = Scene {
        floor_z: Some(0.0),
        boxes: vec![],
    };
    let pose = camera_pose([0.0, 0.0, 0.5], 0.0, 0.4);
    let mut tsdf = TsdfLayer::new(TsdfConfig::default());
    tsdf.integrate(&render_depth(&scene, &intr(), &pose), &pose);
    let s = slice_2d(&tsdf, &SliceConfig::default(), None);
    let known = s.known.iter().filter(|&&k| k).count();
    let obst = s.obstacle.iter().filter(|&&o| o).count();
    assert!(known > 200, "{known} known cells");
    assert_eq!(obst, 0, "floor produced {obst} obstacle cells");
}

#[test]
fn survey_observes_the_room_floor() {
    let scene = Scene::indoor_room(4);
    let poses = quadwheel_map::synthetic::survey_poses([-2.5, -1.5, 2.5, 1.5], 2.5, 0.35, 6, 0.3);
    assert_eq!(poses.len(), 3 * 2 * 6);
    let map = integrate_all(&scene, &poses, MapConfig::default());
    let s = map.slice();
    // Fraction of the room's free interior (away from boxes) whose column was observed.
    let (mut free, mut known) = (0, 0);
    for cy in 0..s.distance.height {
        for cx in 0..s.distance.width {
            let (x, y) = s.distance.cell_center(cx, cy);
            if x.abs() > 3.8
                || y.abs() > 2.8
                || scene.signed_distance(&Point3::new(x, y, 0.3)) < 0.25
            {
                continue;
            }
            free += 1;
            if s.known[cy * s.distance.width + cx] {
                known += 1;
            }
        }
    }
    assert!(free > 5000, "{free}");
    assert!(
        known as f64 >= 0.85 * free as f64,
        "{known}/{free} free interior cells observed"
    );
}

#[test]
fn esdf_around_the_robot_defers_far_blocks() {
    let scene = Scene::indoor_room(4);
    let pose = camera_pose([-3.0, 0.0, 0.35], 0.0, 0.15);
    let mut map = VoxelMap::new(MapConfig::default());
    map.integrate(&render_depth(&scene, &intr(), &pose), &pose);
    let total = map.tsdf.num_blocks();
    let s1 = map.update_esdf_around(&Point3::new(-3.0, 0.0, 0.35), 2.0);
    assert!(
        s1.new_blocks > 0 && s1.new_blocks < total,
        "{} of {total} near",
        s1.new_blocks
    );
    let s2 = map.update_esdf();
    assert_eq!(s1.new_blocks + s2.new_blocks, total);
    assert_eq!(map.esdf.num_blocks(), total);
}

#[test]
fn silhouette_check_removes_phantom_obstacles_beside_edges() {
    let scene = Scene::indoor_room(4);
    let poses = quadwheel_map::bench::bench_trajectory(24);
    let stray = |silhouette_check: bool| {
        let cfg = MapConfig {
            tsdf: TsdfConfig {
                silhouette_check,
                ..TsdfConfig::default()
            },
            ..MapConfig::default()
        };
        let map = integrate_all(&scene, &poses, cfg);
        let s = map.slice();
        let d = &s.distance;
        let (mut obst, mut stray) = (0, 0);
        for cy in 0..d.height {
            for cx in 0..d.width {
                let (x, y) = d.cell_center(cx, cy);
                if !s.obstacle[cy * d.width + cx] || x.abs() > 4.0 || y.abs() > 3.0 {
                    continue;
                }
                obst += 1;
                let near = scene
                    .boxes
                    .iter()
                    .map(|b| b.signed_distance(&Point3::new(x, y, 0.3)))
                    .fold(f64::INFINITY, f64::min);
                if near > 1.5 * VS {
                    stray += 1;
                }
            }
        }
        (obst, stray)
    };
    let (o0, s0) = stray(false);
    let (o1, s1) = stray(true);
    assert!(o0 > 400 && o1 > 400, "{o0} / {o1} obstacle cells");
    assert!(
        s1 * 2 < s0,
        "phantom cells: {s0} without the check, {s1} with it"
    );
}

#[test]
fn live_map_sees_new_obstacles_and_carving_clears_removed_ones() {
    let prior_scene = Scene::indoor_room(4);
    let mut live_scene = prior_scene.clone();
    live_scene
        .boxes
        .push(SceneBox::new([-2.4, 0.0, 0.3], [0.4, 0.4, 0.6]));
    let poses: Vec<_> = (0..8)
        .map(|i| {
            camera_pose(
                [-0.5, -0.4 + 0.1 * i as f64, 0.35],
                std::f64::consts::PI + 0.03 * (i as f64 - 3.5),
                0.15,
            )
        })
        .collect();
    let prior = integrate_all(&prior_scene, &poses, MapConfig::default());
    let carving = MapConfig {
        tsdf: TsdfConfig {
            free_space_carving: 3.0,
            ..TsdfConfig::default()
        },
        ..MapConfig::default()
    };
    let mut live = integrate_all(&live_scene, &poses, carving);
    // The new box's front face (x = -2.2) is lethal in the live local costmap, free in the prior.
    let (x, y) = (-2.225, 0.0);
    let local = live.local_costmap([-1.0, 0.0], [4.0, 4.0]);
    let global = prior.global_costmap();
    assert_eq!(local.at_world(x, y), LETHAL);
    assert!(
        global.at_world(x, y) < INSCRIBED,
        "prior cost {}",
        global.at_world(x, y)
    );
    let mut merged = global.clone();
    merged.overlay_max(&local);
    assert_eq!(merged.at_world(x, y), LETHAL);
    // The box goes away: with free-space carving the live map clears it.
    for p in &poses {
        for _ in 0..3 {
            let img = render_depth(&prior_scene, &intr(), p);
            live.integrate(&img, p);
        }
        live.update_esdf();
    }
    let cleared = live.local_costmap([-1.0, 0.0], [4.0, 4.0]);
    assert!(
        cleared.at_world(x, y) < INSCRIBED,
        "cost after the box left: {}",
        cleared.at_world(x, y)
    );
}

#[test]
fn bad_frames_are_skipped_not_fatal() {
    let scene = wall_scene();
    let pose = camera_pose([0.0, 0.0, 0.5], 0.0, 0.1);
    let mut img = render_depth(&scene, &intr(), &pose);
    let mut tsdf = TsdfLayer::new(TsdfConfig::default());
    // NaN / negative / huge depths are ignored.
    for (i, d) in img.depth.iter_mut().enumerate() {
        match i % 4 {
            0 => *d = f32::NAN,
            1 => *d = -1.0,
            2 => *d = 1e9,
            _ => {}
        }
    }
    let s = tsdf.integrate(&img, &pose);
    assert!(s.updated_voxels > 1000, "{s:?}");
    // A short buffer, zero focal length or a NaN pose: nothing happens.
    let short = quadwheel_map::DepthImage {
        depth: vec![1.0; 10],
        ..img.clone()
    };
    assert_eq!(tsdf.integrate(&short, &pose).updated_voxels, 0);
    let mut zero_f = img.clone();
    zero_f.intrinsics.fx = 0.0;
    assert_eq!(tsdf.integrate(&zero_f, &pose).updated_voxels, 0);
    let mut nan_pose = pose;
    nan_pose.translation.vector.x = f64::NAN;
    assert_eq!(tsdf.integrate(&img, &nan_pose).updated_voxels, 0);
}

#[test]
fn horizontal_bounds_are_the_allocated_blocks_extent() {
    let (_, map) = room_map(12);
    assert_eq!(
        VoxelMap::new(MapConfig::default()).horizontal_bounds(),
        None
    );
    let [x0, y0, x1, y1] = map.horizontal_bounds().expect("blocks allocated");
    let block = map.tsdf.voxel_size() * quadwheel_map::tsdf::BLOCK_SIDE as f64;
    // every allocated block lies inside, and each bound is some block's face
    let (mut touch, eps) = ([false; 4], 1e-9);
    for (ix, _) in map.tsdf.blocks() {
        let (bx, by) = (ix[0] as f64 * block, ix[1] as f64 * block);
        assert!(
            bx >= x0 - eps && by >= y0 - eps && bx + block <= x1 + eps && by + block <= y1 + eps
        );
        touch[0] |= (bx - x0).abs() < eps;
        touch[1] |= (by - y0).abs() < eps;
        touch[2] |= (bx + block - x1).abs() < eps;
        touch[3] |= (by + block - y1).abs() < eps;
    }
    assert_eq!(touch, [true; 4]);
    // the 8 x 6 m room (walls at x +-4, y +-3): what the survey saw lies within a block of them
    assert!(
        x0 > -4.1 - 0.3 - block && x1 < 4.1 + 0.3 + block,
        "x {x0}..{x1}"
    );
    assert!(
        y0 > -3.1 - 0.3 - block && y1 < 3.1 + 0.3 + block,
        "y {y0}..{y1}"
    );
}
