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

impl World {
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, WorldError> {
        let w: World = toml::from_str(text).map_err(|e| WorldError::Parse {
            path: origin.into(),
            message: e.to_string(),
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
        for (name, p) in [("start", self.start), ("goal", self.goal)] {
            if !(p.x.is_finite() && p.y.is_finite() && p.yaw.is_finite()) {
                return Err(bad(name.into(), "must be finite".into()));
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
}
