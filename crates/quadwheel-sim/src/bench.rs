//! `quadwheel bench sim`: control steps per second of the vectorised environment (PD actuation,
//! proprioception, contacts and the 187-point height scan per step) beside a bare `mj_step` loop
//! over the same model and the same number of physics steps, on flat and rough ground.

use crate::robot_sim::JointTargets;
use crate::sensors::{height_scan, HeightScanConfig};
use crate::terrain::{Terrain, TerrainConfig, TerrainKind};
use crate::{Ground, PhysicsConfig, RobotSim, SimError, SimWorld};
use quadwheel_robot::{RobotConfig, NUM_JOINTS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, Clone, Serialize)]
pub struct SimBenchCase {
    pub env_steps_per_s: f64,
    /// Physics steps per second of the bare loop (`mj_step` only).
    pub bare_mj_steps_per_s: f64,
    /// (env physics steps/s) / (bare physics steps/s).
    pub ratio: f64,
    pub threads: usize,
    pub envs: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct SimBench {
    pub flat: SimBenchCase,
    pub rough: SimBenchCase,
    /// The same cases on one thread.
    pub flat_1thread: SimBenchCase,
    pub rough_1thread: SimBenchCase,
}

fn world(kind: TerrainKind) -> Result<SimWorld, SimError> {
    let tc = TerrainConfig {
        columns: vec![kind; 4],
        rows: 4,
        ..TerrainConfig::default()
    };
    SimWorld::new(
        RobotConfig::default(),
        Ground::Terrain(Terrain::generate(&tc)),
        PhysicsConfig::default(),
    )
}

struct BenchEnv {
    sim: RobotSim,
    rng: ChaCha8Rng,
    scan: Vec<f32>,
    obs: [f32; 57],
    /// Per control step: the state before it and the torques of each physics step, replayed by the bare loop.
    tape: Vec<f64>,
    /// The actions of the run, drawn before timing (in training they come from the policy, not the wrapper).
    targets: Vec<JointTargets>,
    /// Resets draw from their own stream so the probe and the timed run see the same tiles.
    reset_rng: ChaCha8Rng,
}

fn reset(e: &mut BenchEnv, terrain: &Terrain) {
    let t = &terrain.tiles[e.reset_rng.gen_range(0..terrain.tiles.len())];
    let q = e.sim.robot.default_joint_pos();
    let z = terrain.height_at(t.center[0], t.center[1]) + e.sim.robot.nominal_base_height() + 0.02;
    e.sim
        .set_pose([t.center[0], t.center[1], z], [1.0, 0.0, 0.0, 0.0], &q);
}

fn case(
    kind: TerrainKind,
    threads: usize,
    envs: usize,
    steps: usize,
) -> Result<SimBenchCase, SimError> {
    let w = world(kind)?;
    let Ground::Terrain(terrain) = w.ground.as_ref() else {
        unreachable!("bench worlds are terrains")
    };
    let pool = crate::vec::thread_pool(threads);
    let scan_cfg = HeightScanConfig::default();
    let mut bench: Vec<BenchEnv> = (0..envs)
        .map(|i| {
            let mut e = BenchEnv {
                sim: w.make_sim()?,
                rng: ChaCha8Rng::seed_from_u64(i as u64),
                scan: vec![0.0; scan_cfg.len()],
                obs: [0.0; 57],
                tape: Vec::new(),
                targets: Vec::new(),
                reset_rng: ChaCha8Rng::seed_from_u64(1000 + i as u64),
            };
            reset(&mut e, terrain);
            Ok(e)
        })
        .collect::<Result<_, SimError>>()?;
    let dq = w.robot.default_joint_pos();
    let mut sink = vec![0.0f32; envs];
    let decimation = w.physics.decimation;
    let (nq, nv) = (w.index.nq, w.index.nv);
    let rec = nq + nv + decimation * NUM_JOINTS;
    // Record the states the env visits and the torques it applies (untimed), so the bare loop below
    // replays exactly the same physics work.
    for e in bench.iter_mut() {
        let mut probe = BenchEnv {
            sim: w.make_sim()?,
            rng: e.rng.clone(),
            scan: Vec::new(),
            obs: [0.0; 57],
            tape: Vec::with_capacity(steps * rec),
            targets: Vec::with_capacity(steps),
            reset_rng: e.reset_rng.clone(),
        };
        let (q, v) = e.sim.state();
        probe.sim.set_state(&q, &v)?;
        for s in 0..steps {
            let t = JointTargets {
                leg_pos: std::array::from_fn(|i| dq[i] + probe.rng.gen_range(-0.3..0.3)),
                wheel_vel: std::array::from_fn(|_| probe.rng.gen_range(-3.0..3.0)),
                wheel_hold: None,
            };
            probe.targets.push(t);
            let (q, v) = probe.sim.state();
            probe.tape.extend_from_slice(&q);
            probe.tape.extend_from_slice(&v);
            // Torques per physics step: run the substeps one at a time with decimation 1.
            let mut one = t;
            one.wheel_hold = None;
            let saved = probe.sim.physics_cfg.decimation;
            probe.sim.physics_cfg.decimation = 1;
            for _ in 0..decimation {
                probe.sim.control_step(&one);
                let ix = probe.sim.index.clone();
                let ctrl = probe.sim.physics.ctrl();
                probe
                    .tape
                    .extend((0..NUM_JOINTS).map(|i| ctrl[ix.actuator[i]]));
            }
            probe.sim.physics_cfg.decimation = saved;
            if s % 250 == 249 {
                reset(&mut probe, terrain);
            }
        }
        e.tape = std::mem::take(&mut probe.tape);
        e.targets = std::mem::take(&mut probe.targets);
    }
    // Env: PD actuation, proprioception, contacts, height scan, episode resets every 250 steps.
    let t0 = Instant::now();
    for s in 0..steps {
        crate::vec::par_for_each(&pool, &mut bench, &mut sink, 1, |_, e, o| {
            let t = e.targets[s];
            if !e.sim.control_step(&t) || s % 250 == 249 {
                reset(e, terrain);
            }
            let (v, wv, g, q, qd) = (
                e.sim.base_lin_vel(),
                e.sim.base_ang_vel(),
                e.sim.projected_gravity(),
                e.sim.joint_pos(),
                e.sim.joint_vel(),
            );
            for k in 0..3 {
                e.obs[k] = v[k] as f32;
                e.obs[3 + k] = wv[k] as f32;
                e.obs[6 + k] = g[k] as f32;
            }
            for k in 0..NUM_JOINTS {
                e.obs[9 + k] = q[k] as f32;
                e.obs[25 + k] = qd[k] as f32;
            }
            height_scan(
                &scan_cfg,
                &w.ground,
                e.sim.base_pos(),
                e.sim.yaw(),
                &mut e.scan,
            );
            o[0] = e.scan[0] + e.obs[0] + e.sim.contacts.feet_in_contact() as f32;
        });
    }
    let env_s = t0.elapsed().as_secs_f64();
    // Bare: the same model and the same physics steps from the same states with the same torques
    // (replayed from the tape): only `mj_step`, no wrapper, sensors or buffers.
    let t0 = Instant::now();
    for s in 0..steps {
        crate::vec::par_for_each(&pool, &mut bench, &mut sink, 1, |_, e, o| {
            let ix = e.sim.index.clone();
            let r = &e.tape[s * rec..(s + 1) * rec];
            e.sim.physics.qpos_mut().copy_from_slice(&r[..nq]);
            e.sim.physics.qvel_mut().copy_from_slice(&r[nq..nq + nv]);
            for k in 0..decimation {
                let u = &r[nq + nv + k * NUM_JOINTS..nq + nv + (k + 1) * NUM_JOINTS];
                let ctrl = e.sim.physics.ctrl_mut();
                for i in 0..NUM_JOINTS {
                    ctrl[ix.actuator[i]] = u[i];
                }
                e.sim.physics.step();
            }
            o[0] = e.sim.physics.qpos()[2] as f32;
        });
    }
    let bare_s = t0.elapsed().as_secs_f64();
    let total_control = (steps * envs) as f64;
    let env_steps_per_s = total_control / env_s;
    let bare_mj_steps_per_s = total_control * decimation as f64 / bare_s;
    Ok(SimBenchCase {
        env_steps_per_s,
        bare_mj_steps_per_s,
        ratio: env_steps_per_s * decimation as f64 / bare_mj_steps_per_s,
        threads,
        envs,
    })
}

/// Runs all cases; `steps` control steps per env per case.
pub fn run(envs: usize, steps: usize, threads: usize) -> Result<SimBench, SimError> {
    Ok(SimBench {
        flat: case(TerrainKind::Flat, threads, envs, steps)?,
        rough: case(TerrainKind::Rough, threads, envs, steps)?,
        flat_1thread: case(TerrainKind::Flat, 1, envs, steps)?,
        rough_1thread: case(TerrainKind::Rough, 1, envs, steps)?,
    })
}
