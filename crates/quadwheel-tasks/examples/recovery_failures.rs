//! Why do recovery trials fail? Runs the shipped policy from held-out drops on one terrain kind and,
//! for the failed trials, says which part of the paper's success test was missing most of the time:
//! four feet in contact, uprightness (g_bz), or clearance. Also prints the per-trial step height.
//! `cargo run --release -p quadwheel-tasks --example recovery_failures -- [stairs_up|stairs_down|slope|discrete] [N] [POLICY]`
use quadwheel_robot::{RobotConfig, NUM_LEG_JOINTS};
use quadwheel_sim::{Ground, TerrainKind};
use quadwheel_tasks::poses::drop_on;
use quadwheel_tasks::recovery::{
    action_to_targets, clearance, recovery_layout, write_obs, RecoveryEnvState, RecoveryTrainConfig,
};
use rand::SeedableRng;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let kind = match args.get(1).map(String::as_str).unwrap_or("stairs_up") {
        "stairs_down" => TerrainKind::StairsDown,
        "slope" => TerrainKind::Slope,
        "discrete" => TerrainKind::Discrete,
        "flat" => TerrainKind::Flat,
        _ => TerrainKind::StairsUp,
    };
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60);
    let cfg = RecoveryTrainConfig::from_file(std::path::Path::new("configs/recovery.toml"))?;
    let world = cfg.world(RobotConfig::default())?;
    let Ground::Terrain(terrain) = world.ground.as_ref() else {
        return Ok(());
    };
    let layout = recovery_layout(&cfg.task);
    let mut pol = quadwheel_rl::policy::Policy::load(
        std::path::Path::new(
            args.get(3)
                .map(String::as_str)
                .unwrap_or("policies/recovery.safetensors"),
        ),
        &layout,
    )?;
    let (h, dq, lim) = (
        world.robot.nominal_base_height(),
        world.robot.default_joint_pos(),
        world.robot.joint_limits(),
    );
    let mut st = RecoveryEnvState::new(
        world.make_sim()?,
        7,
        rand_chacha::ChaCha8Rng::seed_from_u64(7),
    );
    let mut obs = vec![0.0f32; layout.obs_dim()];
    let mut critic = vec![0.0f32; layout.critic_obs_dim()];
    let mut act = vec![0.0f32; layout.action_dim()];
    let steps = (cfg.task.episode_s / world.physics.control_dt()).round() as usize;
    let (mut ok_n, mut tot) = (0, 0);
    let mut times: Vec<(f64, f64)> = Vec::new();
    // successes slower than 2 s: how far the base came down (a tumble down the flight) and the share
    // of their upright steps spent on three wheels
    let mut slow: Vec<(f64, f64)> = Vec::new();
    // TRACE=i prints trial i every 5 control steps: base position, yaw, g_bz, feet in contact, clearance
    let trace: Option<u64> = std::env::var("TRACE").ok().and_then(|s| s.parse().ok());
    let (mut wheel_steps, mut wheel_at_clip, mut wheel_abs) = (0usize, 0usize, 0.0f64);
    let (mut wheel_beyond, mut leg_steps, mut leg_at_clip) = (0usize, 0usize, 0usize);
    for i in 0..n {
        let Some(pose) = drop_on(&mut st.sim, terrain, &cfg.drop, 1234, i, Some(&[kind])) else {
            continue;
        };
        tot += 1;
        let diff = terrain.tiles[pose.tile as usize].difficulty;
        st.clear_memory();
        let z0 = st.sim.base_pos()[2];
        let (mut up3, mut up_steps) = (0usize, 0usize);
        let (mut feet4, mut upright, mut clear, mut ok) = (0, 0, 0, false);
        // steps that miss exactly one of the three conditions: only feet, only uprightness, only clearance
        let (mut only_feet, mut only_up, mut only_clear) = (0, 0, 0);
        let mut last = (0.0, 0.0, 0usize);
        // first control step at which the robot was upright (g_bz <= -0.95), and the success step
        let (mut t_upright, mut t_success) = (None, None);
        // after the first upright step: steps missing four feet, clearance, uprightness
        let (mut miss_feet, mut miss_clear, mut miss_up, mut after) = (0, 0, 0, 0);
        for k in 0..steps {
            st.noise_step += 1;
            write_obs(&mut st, &cfg.task, &world, &dq, &mut obs, &mut critic);
            pol.act(&obs, &mut act);
            st.record_history(&cfg.task, &dq);
            // Wheel velocity targets at the action clip (the policy asks for more wheel speed
            // than the action space gives).
            let clip = 0.95 * cfg.task.action_clip as f32;
            for (j, a) in act.iter().enumerate() {
                if j >= NUM_LEG_JOINTS {
                    wheel_steps += 1;
                    wheel_at_clip += (a.abs() >= clip) as usize;
                    wheel_abs += a.abs() as f64;
                    wheel_beyond += (a.abs() >= 1.5 * cfg.task.action_clip as f32) as usize;
                } else {
                    leg_steps += 1;
                    leg_at_clip += (a.abs() >= clip) as usize;
                }
            }
            let t = action_to_targets(&act, cfg.task.action_clip, 0.5, 1.0, &dq, &lim);
            if !st.sim.control_step(&t) {
                break;
            }
            st.last_action.copy_from_slice(&act);
            let (c, pass) = clearance(&st.sim, h, 0.1);
            let gz = st.sim.projected_gravity()[2];
            let f = st.sim.contacts.feet_in_contact();
            if gz <= -0.95 {
                up_steps += 1;
                up3 += (f == 3) as usize;
            }
            let (f4, up, cl) = (f == 4, gz <= -0.95, c.is_some_and(|c| c.abs() < 0.1));
            feet4 += f4 as usize;
            upright += up as usize;
            clear += cl as usize;
            only_feet += (!f4 && up && cl) as usize;
            only_up += (f4 && !up && cl) as usize;
            only_clear += (f4 && up && !cl) as usize;
            last = (c.unwrap_or(f64::NAN), gz, f);
            if trace == Some(i) && k % 5 == 0 {
                let p = st.sim.base_pos();
                let cs = &st.sim.contacts;
                println!(
                    "  t {:.2} base ({:+.2} {:+.2} {:.2}) yaw {:+.2} gz {:+.2} feet {:?} z {:?} trunk {} c {:+.3}",
                    (k + 1) as f64 * world.physics.control_dt(),
                    p[0], p[1], p[2], st.sim.yaw(), gz,
                    cs.foot_contact.map(|b| b as u8),
                    cs.foot_z.map(|z| (z * 100.0).round() / 100.0),
                    cs.trunk_contact as u8,
                    c.unwrap_or(f64::NAN)
                );
            }
            if gz <= -0.95 && t_upright.is_none() {
                t_upright = Some(k + 1);
            }
            if t_upright.is_some() && !pass {
                after += 1;
                miss_feet += (f != 4) as usize;
                miss_clear += !c.is_some_and(|c| c.abs() < 0.1) as usize;
                miss_up += (gz > -0.95) as usize;
            }
            if pass {
                t_success = Some(k + 1);
                ok = true;
                break;
            }
        }
        if ok {
            ok_n += 1;
            let dt = world.physics.control_dt();
            let (tu, ts) = (
                t_upright.unwrap_or(0) as f64 * dt,
                t_success.unwrap_or(0) as f64 * dt,
            );
            times.push((tu, ts));
            if ts > 2.0 {
                slow.push((
                    z0 - st.sim.base_pos()[2],
                    up3 as f64 / up_steps.max(1) as f64,
                ));
            }
            println!(
                "ok   i={i} d={diff:.2} upright at {tu:.2} s, success at {ts:.2} s; after upright, steps missing feet {miss_feet} clearance {miss_clear} upright {miss_up} of {after}"
            );
        } else {
            println!(
                "fail d={diff:.2} feet4 {:.2} upright {:.2} clear {:.2} | missing only feet {only_feet} upright {only_up} clearance {only_clear} | end c {:+.3} gz {:+.3} feet {}",
                feet4 as f64 / steps as f64,
                upright as f64 / steps as f64,
                clear as f64 / steps as f64,
                last.0,
                last.1,
                last.2
            );
        }
    }
    println!("{} / {} succeeded", ok_n, tot);
    let ws = wheel_steps.max(1) as f64;
    println!(
        "wheel actions: mean |a| {:.2} (x wheel_action_scale rad/s), {:.1} % of wheel-steps at the clip ({}), \
         {:.1} % past 1.5x it; leg actions: {:.1} % at the clip",
        wheel_abs / ws,
        100.0 * wheel_at_clip as f64 / ws,
        cfg.task.action_clip,
        100.0 * wheel_beyond as f64 / ws,
        100.0 * leg_at_clip as f64 / leg_steps.max(1) as f64
    );
    if !slow.is_empty() {
        let tumbled = slow.iter().filter(|s| s.0 > 0.5).count();
        let three = slow.iter().filter(|s| s.0 <= 0.5 && s.1 > 0.3).count();
        println!(
            "{} successes slower than 2 s: {tumbled} came down more than 0.5 m (tumbled down the flight), {three} others spent > 30 % of their upright steps on three wheels",
            slow.len()
        );
    }
    if !times.is_empty() {
        let n = times.len() as f64;
        println!(
            "successes: mean time to upright {:.2} s, to success {:.2} s",
            times.iter().map(|t| t.0).sum::<f64>() / n,
            times.iter().map(|t| t.1).sum::<f64>() / n
        );
    }
    Ok(())
}
