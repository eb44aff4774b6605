//! Robot parameters. Joint order everywhere (observations, actions, files): FL, FR, RL, RR legs, each
//! hip_abduction, hip_flexion, knee; then the four wheels in the same leg order.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Legs in the project's order.
pub const LEG_NAMES: [&str; 4] = ["FL", "FR", "RL", "RR"];
pub const NUM_LEG_JOINTS: usize = 12;
pub const NUM_WHEELS: usize = 4;
pub const NUM_JOINTS: usize = NUM_LEG_JOINTS + NUM_WHEELS;

/// The 16 joint names in the project's one order.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "FL_hip_abduction",
    "FL_hip_flexion",
    "FL_knee",
    "FR_hip_abduction",
    "FR_hip_flexion",
    "FR_knee",
    "RL_hip_abduction",
    "RL_hip_flexion",
    "RL_knee",
    "RR_hip_abduction",
    "RR_hip_flexion",
    "RR_knee",
    "FL_wheel",
    "FR_wheel",
    "RL_wheel",
    "RR_wheel",
];

/// What a joint index is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    HipAbduction,
    HipFlexion,
    Knee,
    Wheel,
}

impl JointKind {
    pub fn of(index: usize) -> JointKind {
        if index >= NUM_LEG_JOINTS {
            JointKind::Wheel
        } else {
            match index % 3 {
                0 => JointKind::HipAbduction,
                1 => JointKind::HipFlexion,
                _ => JointKind::Knee,
            }
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("cannot read robot file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("robot file {path}: {message}")]
    Parse { path: String, message: String },
    #[error("robot parameter `{field}` is invalid: {reason}")]
    Invalid { field: String, reason: String },
    #[error("robot MJCF {path} lacks {what}")]
    MjcfMissing { path: String, what: String },
}

/// Trunk (base body) parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrunkConfig {
    /// Full extents (x, y, z), m.
    pub size: [f64; 3],
    pub mass: f64,
}

/// Leg geometry and masses (all four legs alike, mirrored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegConfig {
    /// Hip (abduction axis) position of the front-left leg relative to the trunk centre (x, y, z), m.
    pub hip_offset: [f64; 3],
    /// Lateral offset from the abduction axis to the thigh (flexion joint), m.
    pub thigh_offset_y: f64,
    pub thigh_length: f64,
    pub calf_length: f64,
    pub hip_mass: f64,
    pub thigh_mass: f64,
    pub calf_mass: f64,
    /// Capsule radius of thigh and calf, m.
    pub link_radius: f64,
}

/// Wheel parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelConfig {
    pub radius: f64,
    /// Visual width of the wheel cylinder, m.
    pub width: f64,
    pub mass: f64,
}

/// Joint limits per kind, rad.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    pub hip_abduction: [f64; 2],
    pub hip_flexion: [f64; 2],
    pub knee: [f64; 2],
}

/// Default (nominal standing) pose per kind, rad.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DefaultPoseConfig {
    pub hip_abduction: f64,
    pub hip_flexion: f64,
    pub knee: f64,
}

/// Actuation: PD on legs (position targets), D on wheels (velocity targets), torque caps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    pub leg_kp: f64,
    pub leg_kd: f64,
    pub wheel_kd: f64,
    /// Leg torque cap, Nm (paper: 25).
    pub leg_torque_max: f64,
    /// Wheel torque cap, Nm (paper: 6).
    pub wheel_torque_max: f64,
    /// Reflected rotor inertia added to every joint, kg m^2.
    pub armature: f64,
    /// Passive joint damping, N m s/rad.
    pub damping: f64,
    /// Joint friction loss, N m.
    pub frictionloss: f64,
}

/// A parametric wheeled quadruped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub name: String,
    pub trunk: TrunkConfig,
    pub leg: LegConfig,
    pub wheel: WheelConfig,
    pub limits: LimitsConfig,
    pub default_pose: DefaultPoseConfig,
    pub actuators: ActuatorConfig,
    /// Ground friction coefficient (sliding) used for robot geoms.
    pub friction: f64,
}

/// The shipped default robot: a ~14 kg Go2W-class wheeled quadruped.
pub const DEFAULT_ROBOT_TOML: &str = include_str!("../../../configs/robot.toml");

impl Default for RobotConfig {
    fn default() -> Self {
        // The shipped file is parsed and validated by a test; a failure here is a build defect.
        Self::from_toml_str(DEFAULT_ROBOT_TOML, "configs/robot.toml")
            .expect("shipped configs/robot.toml is valid")
    }
}

/// The largest size (m) of any part of the robot (trunk extent, link length, wheel radius).
pub const MAX_PART_SIZE_M: f64 = 5.0;
/// The largest mass (kg) of any part of the robot.
pub const MAX_PART_MASS_KG: f64 = 1000.0;

impl RobotConfig {
    /// Parse and validate robot parameters. `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RobotError> {
        let cfg: RobotConfig = toml::from_str(text).map_err(|e| RobotError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        let value: toml::Value = toml::from_str(text).map_err(|e| RobotError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        crate::config_check::check_finite(&value).map_err(|message| RobotError::Parse {
            path: origin.to_string(),
            message,
        })?;
        // A bad value is named with its file (`Parse`, as a TOML error is).
        cfg.validate().map_err(|e| match e {
            RobotError::Invalid { .. } => RobotError::Parse {
                path: origin.to_string(),
                message: e.to_string(),
            },
            e => e,
        })?;
        Ok(cfg)
    }

    pub fn from_file(path: &Path) -> Result<Self, RobotError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Checks every physical parameter; the error names the field.
    pub fn validate(&self) -> Result<(), RobotError> {
        let positive = [
            ("trunk.size[0]", self.trunk.size[0]),
            ("trunk.size[1]", self.trunk.size[1]),
            ("trunk.size[2]", self.trunk.size[2]),
            ("trunk.mass", self.trunk.mass),
            ("leg.thigh_length", self.leg.thigh_length),
            ("leg.calf_length", self.leg.calf_length),
            ("leg.hip_mass", self.leg.hip_mass),
            ("leg.thigh_mass", self.leg.thigh_mass),
            ("leg.calf_mass", self.leg.calf_mass),
            ("leg.link_radius", self.leg.link_radius),
            ("wheel.radius", self.wheel.radius),
            ("wheel.width", self.wheel.width),
            ("wheel.mass", self.wheel.mass),
            ("actuators.leg_kp", self.actuators.leg_kp),
            ("actuators.leg_torque_max", self.actuators.leg_torque_max),
            (
                "actuators.wheel_torque_max",
                self.actuators.wheel_torque_max,
            ),
            ("friction", self.friction),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RobotError::Invalid {
                    field: field.into(),
                    reason: format!("must be > 0, got {v}"),
                });
            }
        }
        // Sizes and masses a legged robot's parts can have: more is a typo (a unit slip), and the
        // simulation of it settles nowhere.
        let bounded = [
            ("trunk.size[0]", self.trunk.size[0], MAX_PART_SIZE_M, "m"),
            ("trunk.size[1]", self.trunk.size[1], MAX_PART_SIZE_M, "m"),
            ("trunk.size[2]", self.trunk.size[2], MAX_PART_SIZE_M, "m"),
            (
                "leg.thigh_length",
                self.leg.thigh_length,
                MAX_PART_SIZE_M,
                "m",
            ),
            (
                "leg.calf_length",
                self.leg.calf_length,
                MAX_PART_SIZE_M,
                "m",
            ),
            (
                "leg.link_radius",
                self.leg.link_radius,
                MAX_PART_SIZE_M,
                "m",
            ),
            ("wheel.radius", self.wheel.radius, MAX_PART_SIZE_M, "m"),
            ("wheel.width", self.wheel.width, MAX_PART_SIZE_M, "m"),
            ("trunk.mass", self.trunk.mass, MAX_PART_MASS_KG, "kg"),
            ("leg.hip_mass", self.leg.hip_mass, MAX_PART_MASS_KG, "kg"),
            (
                "leg.thigh_mass",
                self.leg.thigh_mass,
                MAX_PART_MASS_KG,
                "kg",
            ),
            ("leg.calf_mass", self.leg.calf_mass, MAX_PART_MASS_KG, "kg"),
            ("wheel.mass", self.wheel.mass, MAX_PART_MASS_KG, "kg"),
        ];
        for (field, v, max, unit) in bounded {
            if v > max {
                return Err(RobotError::Invalid {
                    field: field.into(),
                    reason: format!("must be at most {max} {unit}, got {v}"),
                });
            }
        }
        let non_negative = [
            ("actuators.leg_kd", self.actuators.leg_kd),
            ("actuators.wheel_kd", self.actuators.wheel_kd),
            ("actuators.armature", self.actuators.armature),
            ("actuators.damping", self.actuators.damping),
            ("actuators.frictionloss", self.actuators.frictionloss),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RobotError::Invalid {
                    field: field.into(),
                    reason: format!("must be >= 0, got {v}"),
                });
            }
        }
        let limits = [
            (
                "limits.hip_abduction",
                self.limits.hip_abduction,
                self.default_pose.hip_abduction,
            ),
            (
                "limits.hip_flexion",
                self.limits.hip_flexion,
                self.default_pose.hip_flexion,
            ),
            ("limits.knee", self.limits.knee, self.default_pose.knee),
        ];
        for (field, [lo, hi], def) in limits {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(RobotError::Invalid {
                    field: field.into(),
                    reason: format!("needs lower < upper, got [{lo}, {hi}]"),
                });
            }
            if !(lo..=hi).contains(&def) {
                return Err(RobotError::Invalid {
                    field: field.replace("limits", "default_pose"),
                    reason: format!("default {def} outside limits [{lo}, {hi}]"),
                });
            }
        }
        if self.name.trim().is_empty() {
            return Err(RobotError::Invalid {
                field: "name".into(),
                reason: "must not be empty".into(),
            });
        }
        Ok(())
    }

    /// Default joint positions in the project's order (wheels 0).
    pub fn default_joint_pos(&self) -> [f64; NUM_JOINTS] {
        let mut q = [0.0; NUM_JOINTS];
        for leg in 0..4 {
            q[3 * leg] = self.default_pose.hip_abduction;
            q[3 * leg + 1] = self.default_pose.hip_flexion;
            q[3 * leg + 2] = self.default_pose.knee;
        }
        q
    }

    /// Joint limits in the project's order; wheels are continuous (infinite).
    pub fn joint_limits(&self) -> [[f64; 2]; NUM_JOINTS] {
        let mut l = [[f64::NEG_INFINITY, f64::INFINITY]; NUM_JOINTS];
        for leg in 0..4 {
            l[3 * leg] = self.limits.hip_abduction;
            l[3 * leg + 1] = self.limits.hip_flexion;
            l[3 * leg + 2] = self.limits.knee;
        }
        l
    }

    /// Torque cap per joint in the project's order.
    pub fn torque_limits(&self) -> [f64; NUM_JOINTS] {
        let mut t = [self.actuators.leg_torque_max; NUM_JOINTS];
        for v in t.iter_mut().skip(NUM_LEG_JOINTS) {
            *v = self.actuators.wheel_torque_max;
        }
        t
    }

    /// Nominal standing height h* of the trunk centre above the ground in the default pose (from
    /// the leg kinematics: hip z offset + vertical reach of thigh and calf + wheel radius).
    pub fn nominal_base_height(&self) -> f64 {
        let t = self.default_pose.hip_flexion;
        let k = self.default_pose.knee;
        let a = self.default_pose.hip_abduction;
        let reach = self.leg.thigh_length * t.cos() + self.leg.calf_length * (t + k).cos();
        -self.leg.hip_offset[2] + reach * a.cos() + self.wheel.radius
    }

    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.trunk.mass
            + 4.0 * (self.leg.hip_mass + self.leg.thigh_mass + self.leg.calf_mass + self.wheel.mass)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_robot_matches_the_brief() {
        let r = RobotConfig::default();
        let m = r.total_mass();
        assert!((12.0..=15.0).contains(&m), "mass {m}");
        assert_eq!(r.actuators.leg_torque_max, 25.0);
        assert_eq!(r.actuators.wheel_torque_max, 6.0);
        let h = r.nominal_base_height();
        assert!((0.3..0.45).contains(&h), "h* {h}");
        assert_eq!(JOINT_NAMES.len(), 16);
        assert_eq!(JointKind::of(13), JointKind::Wheel);
        assert_eq!(JointKind::of(4), JointKind::HipFlexion);
    }

    #[test]
    fn bad_robot_toml_is_refused_naming_the_field() {
        let missing = DEFAULT_ROBOT_TOML.replace("mass = 6.5\n", "");
        let e = RobotConfig::from_toml_str(&missing, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mass"), "{e}");
        let negative = DEFAULT_ROBOT_TOML.replace("mass = 6.5", "mass = -6.5");
        let e = RobotConfig::from_toml_str(&negative, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("trunk.mass"), "{e}");
        let unknown = DEFAULT_ROBOT_TOML.replace("[wheel]\n", "[wheel]\ncolour = 3\n");
        let e = RobotConfig::from_toml_str(&unknown, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour"), "{e}");
        let outside = DEFAULT_ROBOT_TOML.replace("knee = -1.5", "knee = 0.5");
        let e = RobotConfig::from_toml_str(&outside, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("default_pose.knee"), "{e}");
        let thigh = DEFAULT_ROBOT_TOML.replacen("thigh_length = ", "thigh_length = 1e6 # ", 1);
        let e = RobotConfig::from_toml_str(&thigh, "r.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("r.toml") && e.contains("leg.thigh_length") && e.contains("got 1000000"),
            "{e}"
        );
    }

    #[test]
    fn user_mjcf_missing_joints_is_refused() {
        let body = crate::mjcf::robot_body_xml(&RobotConfig::default(), 0.4);
        let full = format!(
            "{body}{}",
            crate::mjcf::robot_actuators_sensors_xml(&RobotConfig::default())
        );
        assert!(crate::mjcf::validate_user_mjcf(&full, "r.xml").is_ok());
        let broken = full.replace("name=\"RL_knee\"", "name=\"RL_kneeX\"");
        let e = crate::mjcf::validate_user_mjcf(&broken, "r.xml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("RL_knee"), "{e}");
    }
}
