//! Analytic scenes (a floor plane plus axis-aligned or yawed boxes) and an exact ray-casting depth
//! renderer, for tests, benchmarks and other crates (localization) that need depth frames without
//! a simulator.

use crate::msgs::{CameraIntrinsics, DepthImage};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A box: centre (m), full extents (m), yaw about world z (rad). Same convention as world files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneBox {
    /// Centre in the world frame (m).
    pub center: [f64; 3],
    /// Full extents along the box's own x, y, z (m).
    pub size: [f64; 3],
    /// Rotation about world z (rad).
    #[serde(default)]
    pub yaw: f64,
}

impl SceneBox {
    /// An axis-aligned box.
    pub fn new(center: [f64; 3], size: [f64; 3]) -> Self {
        Self {
            center,
            size,
            yaw: 0.0,
        }
    }
    /// A box yawed about z.
    pub fn yawed(center: [f64; 3], size: [f64; 3], yaw: f64) -> Self {
        Self { center, size, yaw }
    }

    /// World point into the box frame (centred, unrotated).
    #[inline]
    fn world_to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let d = p - Vector3::from(self.center);
        let (s, c) = self.yaw.sin_cos();
        Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z)
    }
    #[inline]
    fn dir_to_local(&self, v: &Vector3<f64>) -> Vector3<f64> {
        let (s, c) = self.yaw.sin_cos();
        Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z)
    }

    /// Exact signed distance (m) from `p` to the box surface (negative inside).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let q = self.world_to_local(&p.coords);
        let h = Vector3::new(self.size[0] / 2.0, self.size[1] / 2.0, self.size[2] / 2.0);
        let d = q.abs() - h;
        let outside = Vector3::new(d.x.max(0.0), d.y.max(0.0), d.z.max(0.0)).norm();
        let inside = d.x.max(d.y).max(d.z).min(0.0);
        outside + inside
    }

    /// Entry parameter `t >= t_min` of the ray `o + t v`, if it hits (slab method).
    pub fn ray_hit(&self, o: &Vector3<f64>, v: &Vector3<f64>, t_min: f64) -> Option<f64> {
        let lo = self.world_to_local(o);
        let lv = self.dir_to_local(v);
        let mut t0 = t_min;
        let mut t1 = f64::INFINITY;
        for ax in 0..3 {
            let h = self.size[ax] / 2.0;
            if lv[ax].abs() < 1e-15 {
                if lo[ax] < -h || lo[ax] > h {
                    return None;
                }
            } else {
                let inv = 1.0 / lv[ax];
                let mut ta = (-h - lo[ax]) * inv;
                let mut tb = (h - lo[ax]) * inv;
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return None;
                }
            }
        }
        Some(t0)
    }

    /// Axis-aligned footprint bounds in x, y (min x, min y, max x, max y).
    pub fn footprint_aabb(&self) -> [f64; 4] {
        let (s, c) = self.yaw.sin_cos();
        let hx = (c * self.size[0]).abs() / 2.0 + (s * self.size[1]).abs() / 2.0;
        let hy = (s * self.size[0]).abs() / 2.0 + (c * self.size[1]).abs() / 2.0;
        [
            self.center[0] - hx,
            self.center[1] - hy,
            self.center[0] + hx,
            self.center[1] + hy,
        ]
    }
}

/// A floor plane `z = floor_z` (if any) plus boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Scene {
    /// Height of the floor plane (m); `None` for no floor.
    pub floor_z: Option<f64>,
    /// Boxes (walls, obstacles).
    pub boxes: Vec<SceneBox>,
}

impl Scene {
    /// Signed distance (m) to the nearest surface (union of floor half-space and boxes; exact
    /// outside all solids).
    pub fn signed_distance(&self, p: &Point3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        if let Some(fz) = self.floor_z {
            d = p.z - fz;
        }
        for b in &self.boxes {
            d = d.min(b.signed_distance(p));
        }
        d
    }

    /// Ray parameter of the first hit of `o + t v` for `t > t_min`.
    pub fn ray_cast(&self, o: &Vector3<f64>, v: &Vector3<f64>, t_min: f64) -> Option<f64> {
        let mut best = f64::INFINITY;
        if let Some(fz) = self.floor_z {
            if v.z.abs() > 1e-15 {
                let t = (fz - o.z) / v.z;
                if t > t_min {
                    best = t;
                }
            }
        }
        for b in &self.boxes {
            if let Some(t) = b.ray_hit(o, v, t_min) {
                if t < best {
                    best = t;
                }
            }
        }
        best.is_finite().then_some(best)
    }

    /// An indoor room (8 x 6 m, 2.5 m walls 0.1 m thick, floor at 0) with `n_obstacles` boxes from
    /// a fixed list (at most 4), some of them yawed; the benchmark's and tests' scene.
    pub fn indoor_room(n_obstacles: usize) -> Self {
        let (lx, ly, hz, t) = (8.0, 6.0, 2.5, 0.1);
        let mut boxes = vec![
            SceneBox::new([lx / 2.0 + t / 2.0, 0.0, hz / 2.0], [t, ly + 2.0 * t, hz]),
            SceneBox::new([-lx / 2.0 - t / 2.0, 0.0, hz / 2.0], [t, ly + 2.0 * t, hz]),
            SceneBox::new([0.0, ly / 2.0 + t / 2.0, hz / 2.0], [lx, t, hz]),
            SceneBox::new([0.0, -ly / 2.0 - t / 2.0, hz / 2.0], [lx, t, hz]),
        ];
        let obstacles = [
            SceneBox::new([1.5, 0.8, 0.4], [0.6, 0.6, 0.8]),
            SceneBox::yawed([2.5, -1.2, 0.5], [0.8, 0.5, 1.0], 0.6),
            SceneBox::new([-1.0, -1.5, 0.3], [1.0, 0.4, 0.6]),
            SceneBox::yawed([-2.0, 1.5, 0.6], [0.5, 0.5, 1.2], 0.785),
        ];
        boxes.extend(obstacles.iter().take(n_obstacles.min(obstacles.len())));
        Self {
            floor_z: Some(0.0),
            boxes,
        }
    }
}

/// Camera pose `T_world_camera` (optical frame: z forward, x right, y down) for a camera at
/// `position` looking along heading `yaw` (about world z, 0 = +x) pitched down by `pitch` (rad).
pub fn camera_pose(position: [f64; 3], yaw: f64, pitch: f64) -> Isometry3<f64> {
    // Body-style look frame: x forward, y left, z up; optical = body * R_body_optical.
    let r_world_look = Rotation3::from_euler_angles(0.0, pitch, yaw);
    #[rustfmt::skip]
    let r_look_optical = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0,
        -1.0, 0.0, 0.0,
        0.0, -1.0, 0.0,
    ));
    let r = r_world_look * r_look_optical;
    Isometry3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Render an exact depth image (metres along the optical axis; 0 = no hit) of `scene`.
#[allow(non_snake_case)]
pub fn render_depth(
    scene: &Scene,
    intr: &CameraIntrinsics,
    T_world_cam: &Isometry3<f64>,
) -> DepthImage {
    let (w, h) = (intr.width, intr.height);
    let mut depth = vec![0.0f32; w * h];
    let o = T_world_cam.translation.vector;
    let r = T_world_cam.rotation.to_rotation_matrix();
    for v in 0..h {
        for u in 0..w {
            // Unnormalised ray with unit optical-z component: parameter t == depth.
            let ray_c = Vector3::new(
                (u as f64 - intr.cx) / intr.fx,
                (v as f64 - intr.cy) / intr.fy,
                1.0,
            );
            let ray_w = r * ray_c;
            if let Some(t) = scene.ray_cast(&o, &ray_w, 1e-6) {
                depth[v * w + u] = t as f32;
            }
        }
    }
    DepthImage {
        intrinsics: *intr,
        depth,
        stamp: 0.0,
    }
}

/// A scripted survey: camera poses on a grid over `[min_x, min_y, max_x, max_y]` (m) at
/// `spacing` (m), camera height `height` (m), each position looking in `headings` directions
/// evenly spread over 360 degrees, pitched down by `pitch` (rad). For `map build`: feed each
/// pose's depth frame (simulated or [`render_depth`]) to [`crate::VoxelMap::integrate`].
pub fn survey_poses(
    bounds: [f64; 4],
    spacing: f64,
    height: f64,
    headings: usize,
    pitch: f64,
) -> Vec<Isometry3<f64>> {
    let spacing = spacing.max(1e-3);
    let nx = (((bounds[2] - bounds[0]) / spacing).floor().max(0.0) as usize) + 1;
    let ny = (((bounds[3] - bounds[1]) / spacing).floor().max(0.0) as usize) + 1;
    let headings = headings.max(1);
    let mut out = Vec::with_capacity(nx * ny * headings);
    for j in 0..ny {
        for i in 0..nx {
            // Serpentine order keeps consecutive frames close (like a robot would drive).
            let ii = if j % 2 == 0 { i } else { nx - 1 - i };
            let x = bounds[0] + ii as f64 * spacing;
            let y = bounds[1] + j as f64 * spacing;
            for h in 0..headings {
                let yaw = 2.0 * std::f64::consts::PI * h as f64 / headings as f64;
                out.push(camera_pose([x, y, height], yaw, pitch));
            }
        }
    }
    out
}
