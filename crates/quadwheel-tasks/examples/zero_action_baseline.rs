//! Baseline for the recovery task: how often does holding the default pose (action 0) pass the
//! paper's success test from held-out drops, per terrain kind? `cargo run --release --example zero_action_baseline`
use quadwheel_robot::RobotConfig;
use quadwheel_sim::{Ground, TerrainKind};
use quadwheel_tasks::poses::drop_on;
use quadwheel_tasks::recovery::{action_to_targets, clearance, RecoveryTrainConfig};

fn main() {
    let cfg = RecoveryTrainConfig::default();
    let world = cfg.world(RobotConfig::default()).expect("world");
    let Ground::Terrain(terrain) = world.ground.as_ref() else {
        return;
    };
    let mut sim = world.make_sim().expect("sim");
    let (h, dq, lim) = (
        world.robot.nominal_base_height(),
        world.robot.default_joint_pos(),
        world.robot.joint_limits(),
    );
    for kind in [
        TerrainKind::Flat,
        TerrainKind::Slope,
        TerrainKind::StairsUp,
        TerrainKind::Discrete,
    ] {
        let (mut ok, mut n, mut upright0) = (0, 0, 0);
        for i in 0..200u64 {
            if drop_on(&mut sim, terrain, &cfg.drop, 99, i, Some(&[kind])).is_none() {
                continue;
            }
            n += 1;
            if sim.projected_gravity()[2] < -0.75 {
                upright0 += 1;
            }
            let t = action_to_targets(&[0.0; 16], 5.0, 0.5, 1.0, &dq, &lim);
            for _ in 0..200 {
                sim.control_step(&t);
                if clearance(&sim, h, 0.1).1 {
                    ok += 1;
                    break;
                }
            }
        }
        println!(
            "{:<10} drops {n}  upright-ish at rest {upright0}  zero-action success {ok} ({:.1}%)",
            kind.name(),
            100.0 * ok as f64 / n as f64
        );
    }
}
