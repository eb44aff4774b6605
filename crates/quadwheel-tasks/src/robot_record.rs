//! The robot a policy was trained for, recorded in its checkpoints and policy file
//! ([`quadwheel_rl::trainer::TaskMeta`]), and the check a loader makes against the robot it runs.

use crate::poses::robot_hash;
use quadwheel_rl::trainer::TaskMeta;
use quadwheel_robot::RobotConfig;

/// [`TaskMeta`] key: the robot's name.
pub const ROBOT_KEY: &str = "robot";
/// [`TaskMeta`] key: the robot's parameter hash ([`robot_hash`], hex), as pose files record it.
pub const ROBOT_HASH_KEY: &str = "robot_hash";

/// `robot`'s parameter hash as the record writes it.
fn hash_hex(robot: &RobotConfig) -> String {
    format!("{:016x}", robot_hash(robot))
}

/// The record a training run writes for `robot`.
pub fn robot_meta(robot: &RobotConfig) -> TaskMeta {
    let mut m = TaskMeta::new();
    m.insert(ROBOT_KEY.into(), robot.name.clone());
    m.insert(ROBOT_HASH_KEY.into(), hash_hex(robot));
    m
}

/// `None` when a policy with record `meta` was trained for `robot`; otherwise a sentence saying
/// for which robot it was (a file without a record predates it: the built-in robot is assumed, as
/// every such file was trained for it).
pub fn robot_mismatch(meta: &TaskMeta, robot: &RobotConfig) -> Option<String> {
    let want = hash_hex(robot);
    match meta.get(ROBOT_HASH_KEY) {
        Some(h) if *h == want => None,
        Some(h) => Some(format!(
            "was trained for robot `{}` (parameter hash {h}), not this `{}` ({want})",
            meta.get(ROBOT_KEY).map_or("?", |s| s.as_str()),
            robot.name
        )),
        None => {
            let builtin = RobotConfig::default();
            (hash_hex(&builtin) != want).then(|| {
                format!(
                    "has no robot record (written before policies recorded one: trained for the built-in `{}`), not this `{}`",
                    builtin.name, robot.name
                )
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_policy_matches_only_the_robot_it_records() {
        let builtin = RobotConfig::default();
        let mut other = builtin.clone();
        other.name = "heavier".into();
        other.trunk.mass += 1.0;
        let meta = robot_meta(&builtin);
        assert_eq!(robot_mismatch(&meta, &builtin), None);
        let msg = robot_mismatch(&meta, &other).expect("another robot is named");
        assert!(
            msg.contains("quadwheel-w1") && msg.contains("heavier"),
            "{msg}"
        );
        // No record: the built-in robot is assumed.
        assert_eq!(robot_mismatch(&TaskMeta::new(), &builtin), None);
        let msg = robot_mismatch(&TaskMeta::new(), &other).expect("no record, another robot");
        assert!(msg.contains("no robot record"), "{msg}");
        // The record of the other robot matches it.
        assert_eq!(robot_mismatch(&robot_meta(&other), &other), None);
    }
}
