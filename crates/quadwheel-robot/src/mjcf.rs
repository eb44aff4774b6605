//! Robot parameters -> MJCF text. The sim crate wraps the robot body in a world (terrain, options).
//!
//! Names the sim relies on (a user's own MJCF must have them too): a body `base` with a free joint,
//! the 16 joints of [`JOINT_NAMES`], wheel collision geoms `<LEG>_wheel`, the trunk geom `trunk`,
//! a site `imu` on the base, and sensors `imu_gyro` / `imu_accel`.

use crate::robot::{RobotConfig, RobotError, JOINT_NAMES, LEG_NAMES};
use std::fmt::Write;

/// Collision bits: robot geoms collide with the world, never with each other.
pub const ROBOT_CONTYPE: u32 = 2;
pub const ROBOT_CONAFFINITY: u32 = 0;
/// World (terrain, boxes) geoms.
pub const WORLD_CONTYPE: u32 = 1;
pub const WORLD_CONAFFINITY: u32 = 2;

fn f(v: f64) -> String {
    format!("{v:.6}")
}

/// The `<default>` classes and `<body name="base">` of the robot, placed at height `z0`.
pub fn robot_body_xml(cfg: &RobotConfig, z0: f64) -> String {
    let mut s = String::new();
    let [tx, ty, tz] = cfg.trunk.size;
    let l = &cfg.leg;
    let w = &cfg.wheel;
    let _ = writeln!(
        s,
        r#"<body name="base" pos="0 0 {}" childclass="robot">"#,
        f(z0)
    );
    let _ = writeln!(s, r#"  <freejoint name="root"/>"#);
    let _ = writeln!(
        s,
        r#"  <geom name="trunk" type="box" size="{} {} {}" mass="{}" rgba="0.2 0.25 0.3 1"/>"#,
        f(tx / 2.0),
        f(ty / 2.0),
        f(tz / 2.0),
        f(cfg.trunk.mass)
    );
    let _ = writeln!(s, r#"  <site name="imu" pos="0 0 0" size="0.01"/>"#);
    let _ = writeln!(
        s,
        r#"  <camera name="depth" pos="{} 0 {}" xyaxes="0 -1 0 0 0 1"/>"#,
        f(tx / 2.0),
        f(0.0)
    );
    for (i, leg) in LEG_NAMES.iter().enumerate() {
        let sx = if i < 2 { 1.0 } else { -1.0 };
        let sy = if i % 2 == 0 { 1.0 } else { -1.0 };
        let [hx, hy, hz] = l.hip_offset;
        let lim = &cfg.limits;
        let _ = writeln!(
            s,
            r#"  <body name="{leg}_hip" pos="{} {} {}">"#,
            f(sx * hx),
            f(sy * hy),
            f(hz)
        );
        let _ = writeln!(
            s,
            r#"    <joint name="{}" axis="1 0 0" range="{} {}"/>"#,
            JOINT_NAMES[3 * i],
            f(lim.hip_abduction[0]),
            f(lim.hip_abduction[1])
        );
        let _ = writeln!(
            s,
            r#"    <geom class="visual" type="cylinder" size="0.045 0.02" zaxis="0 1 0" mass="{}" rgba="0.6 0.6 0.6 1"/>"#,
            f(l.hip_mass)
        );
        let _ = writeln!(
            s,
            r#"    <body name="{leg}_thigh" pos="0 {} 0">"#,
            f(sy * l.thigh_offset_y)
        );
        let _ = writeln!(
            s,
            r#"      <joint name="{}" axis="0 1 0" range="{} {}"/>"#,
            JOINT_NAMES[3 * i + 1],
            f(lim.hip_flexion[0]),
            f(lim.hip_flexion[1])
        );
        let _ = writeln!(
            s,
            r#"      <geom name="{leg}_thigh" type="capsule" fromto="0 0 0 0 0 {}" size="{}" mass="{}" rgba="0.7 0.4 0.1 1"/>"#,
            f(-l.thigh_length),
            f(l.link_radius),
            f(l.thigh_mass)
        );
        let _ = writeln!(
            s,
            r#"      <body name="{leg}_calf" pos="0 0 {}">"#,
            f(-l.thigh_length)
        );
        let _ = writeln!(
            s,
            r#"        <joint name="{}" axis="0 1 0" range="{} {}"/>"#,
            JOINT_NAMES[3 * i + 2],
            f(lim.knee[0]),
            f(lim.knee[1])
        );
        let _ = writeln!(
            s,
            r#"        <geom name="{leg}_calf" type="capsule" fromto="0 0 0 0 0 {}" size="{}" mass="{}" rgba="0.3 0.3 0.3 1"/>"#,
            f(-l.calf_length * 0.9),
            f(l.link_radius * 0.8),
            f(l.calf_mass)
        );
        let wy = sy * (l.link_radius + w.width / 2.0 + 0.005);
        let _ = writeln!(
            s,
            r#"        <body name="{leg}_wheel" pos="0 {} {}">"#,
            f(wy),
            f(-l.calf_length)
        );
        let _ = writeln!(
            s,
            r#"          <joint name="{}" axis="0 1 0" limited="false"/>"#,
            JOINT_NAMES[12 + i]
        );
        let _ = writeln!(
            s,
            r#"          <geom name="{leg}_wheel" type="sphere" size="{}" mass="{}" rgba="0.1 0.1 0.1 0"/>"#,
            f(w.radius),
            f(w.mass)
        );
        let _ = writeln!(
            s,
            r#"          <geom class="visual" type="cylinder" size="{} {}" zaxis="0 1 0" mass="0" rgba="0.1 0.1 0.1 1"/>"#,
            f(w.radius),
            f(w.width / 2.0)
        );
        let _ = writeln!(s, "        </body>\n      </body>\n    </body>\n  </body>");
    }
    let _ = writeln!(s, "</body>");
    s
}

/// `<default>` block for the robot classes.
pub fn robot_defaults_xml(cfg: &RobotConfig) -> String {
    let a = &cfg.actuators;
    format!(
        r#"<default>
  <default class="robot">
    <joint armature="{arm}" damping="{damp}" frictionloss="{fl}" limited="true"/>
    <geom contype="{ct}" conaffinity="{ca}" condim="3" friction="{fr} 0.005 0.0001"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
</default>
"#,
        arm = f(a.armature),
        damp = f(a.damping),
        fl = f(a.frictionloss),
        ct = ROBOT_CONTYPE,
        ca = ROBOT_CONAFFINITY,
        fr = f(cfg.friction),
    )
}

/// Motors (torque control: the sim's PD computes and clips torques) and the IMU sensors.
pub fn robot_actuators_sensors_xml(cfg: &RobotConfig) -> String {
    let mut s = String::from("<actuator>\n");
    for (i, name) in JOINT_NAMES.iter().enumerate() {
        let cap = if i < 12 {
            cfg.actuators.leg_torque_max
        } else {
            cfg.actuators.wheel_torque_max
        };
        let _ = writeln!(
            s,
            r#"  <motor name="{name}" joint="{name}" ctrllimited="true" ctrlrange="{} {}"/>"#,
            f(-cap),
            f(cap)
        );
    }
    s.push_str("</actuator>\n<sensor>\n  <gyro name=\"imu_gyro\" site=\"imu\"/>\n  <accelerometer name=\"imu_accel\" site=\"imu\"/>\n</sensor>\n");
    s
}

/// Checks that a user's MJCF text names everything the sim needs; the error names what is missing.
pub fn validate_user_mjcf(text: &str, path: &str) -> Result<(), RobotError> {
    let has = |attr: &str| {
        text.contains(&format!("name=\"{attr}\"")) || text.contains(&format!("name='{attr}'"))
    };
    if !has("base") {
        return Err(RobotError::MjcfMissing {
            path: path.into(),
            what: "body `base`".into(),
        });
    }
    if !text.contains("freejoint") && !text.contains("type=\"free\"") {
        return Err(RobotError::MjcfMissing {
            path: path.into(),
            what: "a free joint on `base`".into(),
        });
    }
    let missing: Vec<&str> = JOINT_NAMES.iter().copied().filter(|j| !has(j)).collect();
    if !missing.is_empty() {
        return Err(RobotError::MjcfMissing {
            path: path.into(),
            what: format!("joints {}", missing.join(", ")),
        });
    }
    for what in ["trunk", "imu", "imu_gyro", "imu_accel"] {
        if !has(what) {
            return Err(RobotError::MjcfMissing {
                path: path.into(),
                what: format!("`{what}`"),
            });
        }
    }
    Ok(())
}

/// Checks a user's robot body fragment (the `<body name="base">` element) for everything the sim
/// needs; sensors and motors are generated, so only bodies, joints, geoms and the IMU site count.
pub fn validate_user_body(text: &str, path: &str) -> Result<(), RobotError> {
    let has = |attr: &str| {
        text.contains(&format!("name=\"{attr}\"")) || text.contains(&format!("name='{attr}'"))
    };
    let mut missing: Vec<String> = Vec::new();
    if !has("base") {
        missing.push("body `base`".into());
    }
    if !text.contains("freejoint") && !text.contains("type=\"free\"") {
        missing.push("a free joint on `base`".into());
    }
    missing.extend(
        JOINT_NAMES
            .iter()
            .filter(|j| !has(j))
            .map(|j| format!("joint `{j}`")),
    );
    missing.extend(
        LEG_NAMES
            .iter()
            .map(|l| format!("{l}_wheel"))
            .filter(|g| !has(g))
            .map(|g| format!("wheel geom `{g}`")),
    );
    for what in ["trunk", "imu"] {
        if !has(what) {
            missing.push(format!("`{what}`"));
        }
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(RobotError::MjcfMissing {
            path: path.into(),
            what: missing.join(", "),
        })
    }
}
