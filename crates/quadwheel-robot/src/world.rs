//! World files (TOML): a ground, boxes (walls, obstacles), a start pose and a goal.
//!
//! ```toml
//! name = "corridor"
//! start = { x = 0.0, y = 0.0, yaw = 0.0 }
//! goal = { x = 14.0, y = 0.0 }
//! [[box]]                      # size is full extents, yaw in radians
//! center = [5.0, 0.3, 0.4]
//! size = [0.6, 0.6, 0.8]
//! yaw = 0.785
//! ```

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("cannot read world file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// toml's message names the field and the line.
    #[error("world file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("world file {path}: `{field}` is invalid: {reason}")]
    Invalid {
        path: String,
        field: String,
        reason: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub yaw: f64,
}

/// One wall or obstacle: an upright box, full extents, rotated by `yaw` about z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldBox {
    pub center: [f64; 3],
    pub size: [f64; 3],
    #[serde(default)]
    pub yaw: f64,
    /// Present in the prior map? `false` marks an obstacle only the live map sees.
    #[serde(default = "yes")]
    pub in_prior_map: bool,
}

fn yes() -> bool {
    true
}

/// Ground of a world: a flat floor with a friction coefficient.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    #[serde(default = "one")]
    pub friction: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for Ground {
    fn default() -> Self {
        Ground { friction: 1.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    pub name: String,
    pub start: Pose2,
    pub goal: Pose2,
    #[serde(default)]
    pub ground: Ground,
    #[serde(default, rename = "box")]
    pub boxes: Vec<WorldBox>,
}

/// The paper's navigation scenario: A and B 14 m apart indoors, three static obstacles on the route.
pub const DEFAULT_WORLD_TOML: &str = include_str!("../../../worlds/indoor_ab.toml");

/// How far from the origin (m, each axis) a world may reach: every box corner, the start and the
/// goal. A navigation world is tens of metres across; a box kilometres away is a typo, and the map
/// build would survey the space between.
pub const MAX_WORLD_EXTENT_M: f64 = 1000.0;

/// A box stands in the robot's way if its top is above this height (m; lower is a bump the wheels
/// roll over) ...
const OBSTACLE_MIN_TOP_M: f64 = 0.1;
/// ... and its bottom below this one (m; higher is an overhang the trunk passes under).
const OBSTACLE_MAX_BOTTOM_M: f64 = 0.5;

impl WorldBox {
    /// Signed distance (m) from `(x, y)` to the box's footprint (the rotated rectangle): negative
    /// inside.
    pub fn footprint_signed_distance(&self, x: f64, y: f64) -> f64 {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (x - self.center[0], y - self.center[1]);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        let (qx, qy) = (u.abs() - self.size[0] / 2.0, v.abs() - self.size[1] / 2.0);
        qx.max(0.0).hypot(qy.max(0.0)) + qx.max(qy).min(0.0)
    }

    /// Does the box stand in the robot's way (not a bump under the wheels, not an overhang)?
    pub fn is_obstacle(&self) -> bool {
        let (bottom, top) = (
            self.center[2] - self.size[2] / 2.0,
            self.center[2] + self.size[2] / 2.0,
        );
        top > OBSTACLE_MIN_TOP_M && bottom < OBSTACLE_MAX_BOTTOM_M
    }
}

impl World {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, WorldError> {
        let w: World = toml::from_str(text).map_err(|e| WorldError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        let value: toml::Value = toml::from_str(text).map_err(|e| WorldError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        crate::config_check::check_finite(&value).map_err(|message| WorldError::Parse {
            path: origin.into(),
            message,
        })?;
        w.validate(origin)?;
        Ok(w)
    }

    pub fn from_file(path: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The shipped default world.
    pub fn default_world() -> Self {
        // Parsed and validated by a test; a failure is a build defect.
        Self::from_toml_str(DEFAULT_WORLD_TOML, "worlds/indoor_ab.toml")
            .expect("shipped world is valid")
    }

    fn validate(&self, origin: &str) -> Result<(), WorldError> {
        let bad = |field: String, reason: String| WorldError::Invalid {
            path: origin.into(),
            field,
            reason,
        };
        for (i, b) in self.boxes.iter().enumerate() {
            for k in 0..3 {
                if !(b.size[k].is_finite() && b.size[k] > 0.0) {
                    return Err(bad(
                        format!("box[{i}].size[{k}]"),
                        format!("must be > 0, got {}", b.size[k]),
                    ));
                }
                if !b.center[k].is_finite() {
                    return Err(bad(
                        format!("box[{i}].center[{k}]"),
                        "must be finite".into(),
                    ));
                }
            }
        }
        let far = |v: f64| v.abs() > MAX_WORLD_EXTENT_M;
        for (i, b) in self.boxes.iter().enumerate() {
            // Half extents (a rotated box's footprint reaches at most its half diagonal).
            let half_diagonal = b.size[0].hypot(b.size[1]) / 2.0;
            let reach = [half_diagonal, half_diagonal, b.size[2] / 2.0];
            for (k, r) in reach.into_iter().enumerate() {
                if far(b.center[k].abs() + r) {
                    return Err(bad(
                        format!("box[{i}].center[{k}]"),
                        format!(
                            "{} m with size {} m reaches beyond the {MAX_WORLD_EXTENT_M} m from the \
                             origin a world may extend",
                            b.center[k], b.size[k]
                        ),
                    ));
                }
            }
        }
        for (name, p) in [("start", self.start), ("goal", self.goal)] {
            if !(p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite()) {
                return Err(bad(name.into(), "must be finite".into()));
            }
            if far(p.x) || far(p.y) {
                return Err(bad(
                    name.into(),
                    format!(
                        "({}, {}) is beyond the {MAX_WORLD_EXTENT_M} m from the origin a world may \
                         extend",
                        p.x, p.y
                    ),
                ));
            }
            if let Some((i, b)) = self
                .boxes
                .iter()
                .enumerate()
                .find(|(_, b)| b.is_obstacle() && b.footprint_signed_distance(p.x, p.y) < 0.0)
            {
                return Err(bad(
                    name.into(),
                    format!(
                        "({}, {}) is inside box[{i}] (centre {:?}, size {:?}, yaw {})",
                        p.x, p.y, b.center, b.size, b.yaw
                    ),
                ));
            }
        }
        if !self.ground.friction.is_finite() || self.ground.friction <= 0.0 {
            return Err(bad("ground.friction".into(), "must be > 0".into()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_world_is_the_papers_scenario() {
        let w = World::default_world();
        let d = ((w.goal.x - w.start.x).powi(2) + (w.goal.y - w.start.y).powi(2)).sqrt();
        assert!((d - 14.0).abs() < 1e-9, "A to B is {d} m");
        assert!(
            w.boxes.iter().filter(|b| b.size[2] < 1.5).count() >= 3,
            "three obstacles on the route"
        );
    }

    #[test]
    fn bad_world_names_field_and_line() {
        let text = "name = \"x\"\nstart = { x = 0.0, y = 0.0 }\ngoal = { x = 1.0, y = 0.0 }\n[[box]]\ncenter = [0.0, 0.0, 0.0]\nsize = [1.0, 1.0]\n";
        let e = World::from_toml_str(text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 6") && e.contains("size"), "{e}");
        let text = "name = \"x\"\nstart = { x = 0.0, y = 0.0 }\ngoal = { x = 1.0, y = 0.0 }\n[[box]]\ncenter = [0.0, 0.0, 0.0]\nsize = [1.0, -1.0, 1.0]\n";
        let e = World::from_toml_str(text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("box[0].size[1]"), "{e}");
        let e = World::from_toml_str("name = \"x\"\nstart = { x = 0.0, y = 0.0 }\n", "w.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("goal"), "{e}");
    }

    const HEAD: &str = "name = \"x\"\nstart = { x = 0.0, y = 0.0 }\ngoal = { x = 5.0, y = 0.0 }\n";

    #[test]
    fn a_box_kilometres_away_is_refused_naming_it_and_its_value() {
        let text = format!("{HEAD}[[box]]\ncenter = [2.0, 3.0, 0.4]\nsize = [1.0, 1.0, 0.8]\n[[box]]\ncenter = [1e12, 0.0, 0.4]\nsize = [1.0, 1.0, 0.8]\n");
        let e = World::from_toml_str(&text, "far.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("far.toml")
                && e.contains("box[1].center[0]")
                && e.contains("1000000000000 m"),
            "{e}"
        );
        let e = World::from_toml_str(
            "name = \"x\"\nstart = { x = 0.0, y = 0.0 }\ngoal = { x = 5e3, y = 0.0 }\n",
            "g.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`goal`") && e.contains("(5000, 0)"), "{e}");
    }

    #[test]
    fn a_start_or_goal_inside_an_obstacle_is_refused_naming_the_box() {
        // The goal inside an upright box; the start inside a rotated one.
        let text = format!("{HEAD}[[box]]\ncenter = [5.3, 0.2, 0.4]\nsize = [1.0, 1.0, 0.8]\n");
        let e = World::from_toml_str(&text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`goal`") && e.contains("(5, 0) is inside box[0]"),
            "{e}"
        );
        let text = format!(
            "{HEAD}[[box]]\ncenter = [0.0, 0.0, 0.4]\nsize = [0.4, 0.4, 0.8]\nyaw = 0.785\n"
        );
        let e = World::from_toml_str(&text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`start`") && e.contains("inside box[0]"), "{e}");
        // A bump under the wheels and an overhang above the trunk are not in the way.
        let text = format!("{HEAD}[[box]]\ncenter = [0.0, 0.0, 0.02]\nsize = [1.0, 1.0, 0.04]\n[[box]]\ncenter = [5.0, 0.0, 2.0]\nsize = [1.0, 1.0, 0.4]\n");
        World::from_toml_str(&text, "w.toml").unwrap();
        // Beside a rotated box (outside its footprint, inside its axis-aligned bounds).
        let text = format!(
            "{HEAD}[[box]]\ncenter = [0.65, 0.65, 0.4]\nsize = [1.0, 1.0, 0.8]\nyaw = 0.785\n"
        );
        World::from_toml_str(&text, "w.toml").unwrap();
    }
}
