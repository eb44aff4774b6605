//! One robot in one world: actuation (PD with torque caps), state read-out in the project's joint
//! order, contacts, and the instability guard.

use crate::mj::{name_to_id, ModelIndex, Physics};
use crate::model::PhysicsConfig;
use crate::SimError;
use mujoco_rs::mujoco_c::mjtObj;
use mujoco_rs::prelude::MjModel;
use quadwheel_robot::{RobotConfig, JOINT_NAMES, LEG_NAMES, NUM_JOINTS, NUM_LEG_JOINTS};
use std::sync::Arc;

/// Name -> index maps, computed once per model and shared by every env.
#[derive(Debug, Clone)]
pub struct RobotIndex {
    pub base_body: usize,
    pub root_qpos: usize,
    pub root_dof: usize,
    pub joint_qpos: [usize; NUM_JOINTS],
    pub joint_dof: [usize; NUM_JOINTS],
    pub actuator: [usize; NUM_JOINTS],
    pub wheel_geom: [usize; 4],
    pub trunk_geom: usize,
    /// geom id -> is a robot geom other than wheels and trunk (thighs, calves)?
    pub is_leg_link_geom: Vec<bool>,
    /// geom id -> belongs to the robot.
    pub is_robot_geom: Vec<bool>,
    pub gyro_adr: usize,
    pub accel_adr: usize,
    pub nq: usize,
    pub nv: usize,
}

impl RobotIndex {
    pub fn of(model: &MjModel) -> Result<Self, SimError> {
        let mi = ModelIndex::of(model);
        let need = |kind: mjtObj, name: &str| {
            name_to_id(model, kind, name).ok_or_else(|| SimError::MissingName(name.to_string()))
        };
        let base_body = need(mjtObj::mjOBJ_BODY, "base")?;
        let root = need(mjtObj::mjOBJ_JOINT, "root")?;
        let mut joint_qpos = [0; NUM_JOINTS];
        let mut joint_dof = [0; NUM_JOINTS];
        let mut actuator = [0; NUM_JOINTS];
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let j = need(mjtObj::mjOBJ_JOINT, name)?;
            joint_qpos[i] = mi.jnt_qposadr[j];
            joint_dof[i] = mi.jnt_dofadr[j];
            actuator[i] = need(mjtObj::mjOBJ_ACTUATOR, name)?;
        }
        let mut wheel_geom = [0; 4];
        for (i, leg) in LEG_NAMES.iter().enumerate() {
            wheel_geom[i] = need(mjtObj::mjOBJ_GEOM, &format!("{leg}_wheel"))?;
        }
        let trunk_geom = need(mjtObj::mjOBJ_GEOM, "trunk")?;
        // Robot bodies are the base and its descendants: ids from base_body on (MuJoCo orders bodies depth-first).
        let is_robot_geom: Vec<bool> = mi.geom_bodyid.iter().map(|&b| b >= base_body).collect();
        let is_leg_link_geom = (0..mi.ngeom)
            .map(|g| is_robot_geom[g] && g != trunk_geom && !wheel_geom.contains(&g))
            .collect();
        let gyro = need(mjtObj::mjOBJ_SENSOR, "imu_gyro")?;
        let accel = need(mjtObj::mjOBJ_SENSOR, "imu_accel")?;
        Ok(RobotIndex {
            base_body,
            root_qpos: mi.jnt_qposadr[root],
            root_dof: mi.jnt_dofadr[root],
            joint_qpos,
            joint_dof,
            actuator,
            wheel_geom,
            trunk_geom,
            is_leg_link_geom,
            is_robot_geom,
            gyro_adr: mi.sensor_adr[gyro],
            accel_adr: mi.sensor_adr[accel],
            nq: mi.nq,
            nv: mi.nv,
        })
    }
}

pub use quadwheel_robot::JointTargets;

/// Per-env actuation randomisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuationScale {
    pub kp: f64,
    pub kd: f64,
}

impl Default for ActuationScale {
    fn default() -> Self {
        ActuationScale { kp: 1.0, kd: 1.0 }
    }
}

/// Contact summary of the robot after a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactState {
    /// Which wheels (feet) touch the world.
    pub foot_contact: [bool; 4],
    /// World z of each foot's contact point (valid where in contact).
    pub foot_z: [f64; 4],
    pub trunk_contact: bool,
    /// Thigh/calf contacts with the world.
    pub leg_link_contacts: usize,
}

/// [`ContactState`] gathered over several physics substeps (see `RobotSim::accumulate_contacts`).
#[derive(Debug, Clone, Copy, Default)]
struct ContactAccumulator {
    state: ContactState,
    zsum: [f64; 4],
    zn: [usize; 4],
}

impl ContactAccumulator {
    fn finish(mut self) -> ContactState {
        for w in 0..4 {
            if self.zn[w] > 0 {
                self.state.foot_z[w] = self.zsum[w] / self.zn[w] as f64;
            }
        }
        self.state
    }
}

impl ContactState {
    pub fn feet_in_contact(&self) -> usize {
        self.foot_contact.iter().filter(|&&c| c).count()
    }
    /// Mean world z of the feet in contact, `None` if none touch.
    pub fn mean_contact_foot_z(&self) -> Option<f64> {
        let n = self.feet_in_contact();
        (n > 0).then(|| {
            (0..4)
                .filter(|&i| self.foot_contact[i])
                .map(|i| self.foot_z[i])
                .sum::<f64>()
                / n as f64
        })
    }
}

/// One robot simulation.
pub struct RobotSim {
    pub physics: Physics,
    pub index: Arc<RobotIndex>,
    pub robot: Arc<RobotConfig>,
    pub physics_cfg: PhysicsConfig,
    pub scale: ActuationScale,
    /// Torques applied in the last physics step, project order.
    pub torques: [f64; NUM_JOINTS],
    /// Contacts after the last control step.
    pub contacts: ContactState,
    pub unstable_resets: u64,
}

fn clampf(v: f64, cap: f64) -> f64 {
    v.clamp(-cap, cap)
}

impl RobotSim {
    pub fn new(
        model: Arc<MjModel>,
        index: Arc<RobotIndex>,
        robot: Arc<RobotConfig>,
        physics_cfg: PhysicsConfig,
    ) -> Result<Self, SimError> {
        let physics = Physics::new(model)?;
        Ok(RobotSim {
            physics,
            index,
            robot,
            physics_cfg,
            scale: ActuationScale::default(),
            torques: [0.0; NUM_JOINTS],
            contacts: ContactState::default(),
            unstable_resets: 0,
        })
    }

    /// Places the base at `pos` with orientation `quat` (w, x, y, z) and the joints at `q` (project order), zero velocity.
    pub fn set_pose(&mut self, pos: [f64; 3], quat: [f64; 4], q: &[f64; NUM_JOINTS]) {
        self.physics.reset();
        let ix = self.index.clone();
        let qpos = self.physics.qpos_mut();
        qpos[ix.root_qpos..ix.root_qpos + 3].copy_from_slice(&pos);
        qpos[ix.root_qpos + 3..ix.root_qpos + 7].copy_from_slice(&quat);
        for i in 0..NUM_JOINTS {
            qpos[ix.joint_qpos[i]] = q[i];
        }
        self.physics.forward();
        self.update_contacts();
    }

    /// Full state (qpos, qvel) for datasets and resets.
    pub fn state(&self) -> (Vec<f64>, Vec<f64>) {
        (self.physics.qpos().to_vec(), self.physics.qvel().to_vec())
    }

    /// Everything a bit-identical continuation needs, as a flat f64 vector: time, qpos, qvel, qacc,
    /// qacc_warmstart (the solver's initial guess), ctrl, xfrc_applied, applied torques, gain scales,
    /// the contact summary and the unstable-reset count.
    pub fn snapshot(&self) -> Vec<f64> {
        let p = &self.physics;
        let mut v = vec![p.time()];
        for s in [
            p.qpos(),
            p.qvel(),
            p.qacc(),
            p.qacc_warmstart(),
            p.ctrl(),
            p.xfrc_applied(),
        ] {
            v.extend_from_slice(s);
        }
        v.extend_from_slice(&self.torques);
        v.extend_from_slice(&[self.scale.kp, self.scale.kd, self.unstable_resets as f64]);
        let c = &self.contacts;
        v.extend(c.foot_contact.iter().map(|&b| b as u8 as f64));
        v.extend_from_slice(&c.foot_z);
        v.extend_from_slice(&[c.trunk_contact as u8 as f64, c.leg_link_contacts as f64]);
        v
    }

    /// Restores a [`snapshot`](RobotSim::snapshot) without recomputing anything (the next step does).
    pub fn restore(&mut self, v: &[f64]) -> Result<(), SimError> {
        let (nq, nv, nu) = (
            self.physics.qpos().len(),
            self.physics.qvel().len(),
            self.physics.ctrl().len(),
        );
        let nx = self.physics.xfrc_applied().len();
        let want = 1 + nq + 3 * nv + nu + nx + NUM_JOINTS + 3 + 4 + 4 + 2;
        if v.len() != want {
            return Err(SimError::StateSize {
                nq,
                nv,
                got_q: v.len(),
                got_v: want,
            });
        }
        let mut k = 1;
        let mut take = |n: usize| {
            let s = &v[k..k + n];
            k += n;
            s
        };
        let (q, qd, qa, qw, u, x) = (take(nq), take(nv), take(nv), take(nv), take(nu), take(nx));
        let (tq, sc, fc, fz, rest) = (take(NUM_JOINTS), take(3), take(4), take(4), take(2));
        self.physics.set_time(v[0]);
        self.physics.qpos_mut().copy_from_slice(q);
        self.physics.qvel_mut().copy_from_slice(qd);
        self.physics.qacc_mut().copy_from_slice(qa);
        self.physics.qacc_warmstart_mut().copy_from_slice(qw);
        self.physics.ctrl_mut().copy_from_slice(u);
        self.physics.xfrc_applied_mut().copy_from_slice(x);
        self.torques.copy_from_slice(tq);
        self.scale = ActuationScale {
            kp: sc[0],
            kd: sc[1],
        };
        self.unstable_resets = sc[2] as u64;
        self.contacts = ContactState {
            foot_contact: std::array::from_fn(|i| fc[i] != 0.0),
            foot_z: std::array::from_fn(|i| fz[i]),
            trunk_contact: rest[0] != 0.0,
            leg_link_contacts: rest[1] as usize,
        };
        Ok(())
    }

    /// Restores a full state; refuses a state of the wrong size.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), SimError> {
        if qpos.len() != self.index.nq || qvel.len() != self.index.nv {
            return Err(SimError::StateSize {
                nq: self.index.nq,
                nv: self.index.nv,
                got_q: qpos.len(),
                got_v: qvel.len(),
            });
        }
        self.physics.reset();
        self.physics.qpos_mut().copy_from_slice(qpos);
        self.physics.qvel_mut().copy_from_slice(qvel);
        self.physics.forward();
        self.update_contacts();
        Ok(())
    }

    /// Advances one control step (decimation physics steps) towards `targets`: legs PD with torque
    /// clipped at the leg cap, wheels velocity-D with torque clipped at the wheel cap. Returns
    /// `false` if the state is unstable ([`is_stable`](RobotSim::is_stable): NaN, huge
    /// velocities, or a reset MuJoCo made on a bad state); the caller resets.
    pub fn control_step(&mut self, targets: &JointTargets) -> bool {
        let a = &self.robot.actuators;
        let (kp, kd, kdw) = (
            a.leg_kp * self.scale.kp,
            a.leg_kd * self.scale.kd,
            a.wheel_kd * self.scale.kd,
        );
        let (leg_cap, wheel_cap) = (a.leg_torque_max, a.wheel_torque_max);
        let ix = self.index.clone();
        let mut contacts = ContactAccumulator::default();
        for _ in 0..self.physics_cfg.decimation {
            {
                let (qpos, qvel) = (self.physics.qpos(), self.physics.qvel());
                for i in 0..NUM_LEG_JOINTS {
                    let q = qpos[ix.joint_qpos[i]];
                    let qd = qvel[ix.joint_dof[i]];
                    self.torques[i] = clampf(kp * (targets.leg_pos[i] - q) - kd * qd, leg_cap);
                }
                for w in 0..4 {
                    let i = NUM_LEG_JOINTS + w;
                    let qd = qvel[ix.joint_dof[i]];
                    self.torques[i] = match targets.wheel_hold {
                        None => clampf(kdw * (targets.wheel_vel[w] - qd), wheel_cap),
                        Some(hold) => {
                            clampf(kp * (hold[w] - qpos[ix.joint_qpos[i]]) - kd * qd, wheel_cap)
                        }
                    };
                }
            }
            let ctrl = self.physics.ctrl_mut();
            for i in 0..NUM_JOINTS {
                ctrl[ix.actuator[i]] = self.torques[i];
            }
            self.physics.step();
            self.accumulate_contacts(&mut contacts);
        }
        self.contacts = contacts.finish();
        self.is_stable()
    }

    /// Is the simulation sound: qpos and qvel finite, no velocity beyond 1e3, and no MuJoCo
    /// instability warning (bad qpos, qvel, qacc or ctrl, on which MuJoCo resets the state or
    /// zeroes the controls itself) since the last [`set_pose`](RobotSim::set_pose) or
    /// [`set_state`](RobotSim::set_state)? Once unsound it stays so until one of those.
    pub fn is_stable(&self) -> bool {
        self.physics.qpos().iter().all(|v| v.is_finite())
            && self
                .physics
                .qvel()
                .iter()
                .all(|v| v.is_finite() && v.abs() < 1e3)
            && self.physics.instability_warnings() == 0
    }

    /// The contacts of the current physics state only.
    fn update_contacts(&mut self) {
        let mut acc = ContactAccumulator::default();
        self.accumulate_contacts(&mut acc);
        self.contacts = acc.finish();
    }

    /// Merges the contacts of the current physics state into `acc`: over a control step's
    /// substeps a foot (or the trunk) counts as touching if it touched on any of them, as Isaac
    /// Lab's contact sensor reads its force history over the decimation. A single substep's sample
    /// flickers for a wheel that is resting on the ground (soft contacts at the 5 ms step).
    fn accumulate_contacts(&self, acc: &mut ContactAccumulator) {
        let ix = &self.index;
        let mut leg_links = 0;
        for k in self.physics.contacts() {
            let (g1, g2) = (k.geom1, k.geom2);
            let robot_g = if ix.is_robot_geom[g1] && !ix.is_robot_geom[g2] {
                g1
            } else if ix.is_robot_geom[g2] && !ix.is_robot_geom[g1] {
                g2
            } else {
                continue;
            };
            if k.dist > 0.0 {
                continue;
            }
            if let Some(w) = ix.wheel_geom.iter().position(|&g| g == robot_g) {
                acc.state.foot_contact[w] = true;
                acc.zsum[w] += k.pos[2];
                acc.zn[w] += 1;
            } else if robot_g == ix.trunk_geom {
                acc.state.trunk_contact = true;
            } else if ix.is_leg_link_geom[robot_g] {
                leg_links += 1;
            }
        }
        acc.state.leg_link_contacts = acc.state.leg_link_contacts.max(leg_links);
    }

    /// Base position (world).
    pub fn base_pos(&self) -> [f64; 3] {
        let q = self.physics.qpos();
        let a = self.index.root_qpos;
        [q[a], q[a + 1], q[a + 2]]
    }

    /// Base orientation quaternion (w, x, y, z), world from base.
    pub fn base_quat(&self) -> [f64; 4] {
        let q = self.physics.qpos();
        let a = self.index.root_qpos + 3;
        [q[a], q[a + 1], q[a + 2], q[a + 3]]
    }

    /// Base linear velocity in the world frame.
    pub fn base_lin_vel_world(&self) -> [f64; 3] {
        let v = self.physics.qvel();
        let a = self.index.root_dof;
        [v[a], v[a + 1], v[a + 2]]
    }

    /// Base linear velocity in the base frame.
    pub fn base_lin_vel(&self) -> [f64; 3] {
        rotate_inv(self.base_quat(), self.base_lin_vel_world())
    }

    /// Base angular velocity in the base frame (MuJoCo's free-joint angular dofs are local).
    pub fn base_ang_vel(&self) -> [f64; 3] {
        let v = self.physics.qvel();
        let a = self.index.root_dof + 3;
        [v[a], v[a + 1], v[a + 2]]
    }

    /// Projected gravity g_b: the unit gravity vector in the base frame (upright: (0, 0, -1)).
    pub fn projected_gravity(&self) -> [f64; 3] {
        rotate_inv(self.base_quat(), [0.0, 0.0, -1.0])
    }

    /// Heading (yaw) of the base, rad.
    pub fn yaw(&self) -> f64 {
        let [w, x, y, z] = self.base_quat();
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// Joint positions, project order.
    pub fn joint_pos(&self) -> [f64; NUM_JOINTS] {
        let q = self.physics.qpos();
        std::array::from_fn(|i| q[self.index.joint_qpos[i]])
    }

    /// Joint velocities, project order.
    pub fn joint_vel(&self) -> [f64; NUM_JOINTS] {
        let v = self.physics.qvel();
        std::array::from_fn(|i| v[self.index.joint_dof[i]])
    }

    /// Joint accelerations of the last physics step, project order.
    pub fn joint_acc(&self) -> [f64; NUM_JOINTS] {
        let a = self.physics.qacc();
        std::array::from_fn(|i| a[self.index.joint_dof[i]])
    }

    /// IMU: gyro (rad/s, base frame) and accelerometer (specific force, m/s^2, base frame).
    pub fn imu(&self) -> ([f64; 3], [f64; 3]) {
        let s = self.physics.sensordata();
        let (g, a) = (self.index.gyro_adr, self.index.accel_adr);
        ([s[g], s[g + 1], s[g + 2]], [s[a], s[a + 1], s[a + 2]])
    }

    /// Applies a velocity kick to the base (world frame, m/s): a push.
    pub fn push(&mut self, dv: [f64; 3]) {
        let a = self.index.root_dof;
        let v = self.physics.qvel_mut();
        for k in 0..3 {
            v[a + k] += dv[k];
        }
    }

    /// A constant downward force on the base standing for an added payload of `mass` kg.
    pub fn set_added_mass(&mut self, mass: f64) {
        let b = self.index.base_body;
        self.physics
            .set_xfrc_applied(b, [0.0, 0.0, -9.81 * mass, 0.0, 0.0, 0.0]);
    }
}

/// Rotates v by the inverse of unit quaternion q = (w, x, y, z): R(q)^T v.
pub fn rotate_inv(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    rotate([q[0], -q[1], -q[2], -q[3]], v)
}

/// Rotates v by unit quaternion q = (w, x, y, z).
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    // t = 2 * cross(q.xyz, v); v' = v + w t + cross(q.xyz, t)
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}
