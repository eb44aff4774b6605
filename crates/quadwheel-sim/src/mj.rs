//! The MuJoCo boundary: the only `unsafe` in quadwheel. A [`Physics`] owns one `MjData` over a
//! shared `MjModel` and hands out safe slices of its arrays.
//!
//! Every `unsafe` block here reads or writes MuJoCo's arrays through the raw pointers of
//! `mjModel`/`mjData`. They are sound because (1) the pointers come from a live model/data pair
//! (the `Arc<MjModel>` is held by the `MjData`, so the model outlives it), (2) the lengths used are
//! the sizes MuJoCo allocated them with (nq, nv, nu, nbody, ncon, nsensordata), and (3) the
//! borrow of `&self`/`&mut self` prevents aliasing a mutable view with any other view.

use crate::SimError;
use mujoco_rs::mujoco_c as ffi;
use mujoco_rs::prelude::MjModel;
use mujoco_rs::wrappers::mj_data::MjData;
use std::ffi::CString;
use std::sync::Arc;

/// A contact as the sim needs it.
#[derive(Debug, Clone, Copy)]
pub struct ContactInfo {
    pub geom1: usize,
    pub geom2: usize,
    pub pos: [f64; 3],
    pub dist: f64,
}

/// Looks an object up by name.
pub fn name_to_id(model: &MjModel, kind: ffi::mjtObj, name: &str) -> Option<usize> {
    let c = CString::new(name).ok()?;
    // SAFETY: `model.ffi()` is a live, compiled model; `c` is a NUL-terminated string that outlives the call.
    let id = unsafe { ffi::mj_name2id(model.ffi(), kind as i32, c.as_ptr()) };
    (id >= 0).then_some(id as usize)
}

/// Model sizes and the per-object index arrays the sim reads.
#[derive(Debug, Clone)]
pub struct ModelIndex {
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub nbody: usize,
    pub ngeom: usize,
    pub nsensordata: usize,
    pub jnt_qposadr: Vec<usize>,
    pub jnt_dofadr: Vec<usize>,
    pub geom_bodyid: Vec<usize>,
    pub sensor_adr: Vec<usize>,
}

impl ModelIndex {
    pub fn of(model: &MjModel) -> Self {
        let m = model.ffi();
        let (njnt, ngeom, nsensor) = (m.njnt as usize, m.ngeom as usize, m.nsensor as usize);
        // SAFETY: each array has exactly njnt / ngeom / nsensor entries in a compiled model.
        let (qposadr, dofadr, bodyid, sadr) = unsafe {
            (
                std::slice::from_raw_parts(m.jnt_qposadr, njnt),
                std::slice::from_raw_parts(m.jnt_dofadr, njnt),
                std::slice::from_raw_parts(m.geom_bodyid, ngeom),
                std::slice::from_raw_parts(m.sensor_adr, nsensor),
            )
        };
        ModelIndex {
            nq: m.nq as usize,
            nv: m.nv as usize,
            nu: m.nu as usize,
            nbody: m.nbody as usize,
            ngeom,
            nsensordata: m.nsensordata as usize,
            jnt_qposadr: qposadr.iter().map(|&v| v as usize).collect(),
            jnt_dofadr: dofadr.iter().map(|&v| v as usize).collect(),
            geom_bodyid: bodyid.iter().map(|&v| v as usize).collect(),
            sensor_adr: sadr.iter().map(|&v| v as usize).collect(),
        }
    }
}

/// One simulation state over a shared model.
pub struct Physics {
    data: MjData<Arc<MjModel>>,
    nq: usize,
    nv: usize,
    nu: usize,
    nbody: usize,
    nsensordata: usize,
}

macro_rules! view {
    ($name:ident, $name_mut:ident, $field:ident, $len:ident) => {
        pub fn $name(&self) -> &[f64] {
            // SAFETY: see the module note; `$field` has `$len` entries.
            unsafe { std::slice::from_raw_parts(self.data.ffi().$field, self.$len) }
        }
        pub fn $name_mut(&mut self) -> &mut [f64] {
            let len = self.$len;
            // SAFETY: see the module note; `&mut self` makes this the only view.
            unsafe { std::slice::from_raw_parts_mut(self.data.ffi_mut().$field, len) }
        }
    };
}

impl Physics {
    pub fn new(model: Arc<MjModel>) -> Result<Self, SimError> {
        let (nq, nv, nu, nbody, nsd) = {
            let m = model.ffi();
            (
                m.nq as usize,
                m.nv as usize,
                m.nu as usize,
                m.nbody as usize,
                m.nsensordata as usize,
            )
        };
        let data = MjData::new(model);
        Ok(Physics {
            data,
            nq,
            nv,
            nu,
            nbody,
            nsensordata: nsd,
        })
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    view!(qpos, qpos_mut, qpos, nq);
    view!(qvel, qvel_mut, qvel, nv);
    view!(ctrl, ctrl_mut, ctrl, nu);

    view!(qacc_warmstart, qacc_warmstart_mut, qacc_warmstart, nv);

    /// Sets the simulation time, s.
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: module note; a plain scalar field of the live mjData.
        unsafe { self.data.ffi_mut().time = t };
    }

    pub fn qacc_mut(&mut self) -> &mut [f64] {
        let nv = self.nv;
        // SAFETY: module note; qacc has nv entries and `&mut self` makes this the only view.
        unsafe { std::slice::from_raw_parts_mut(self.data.ffi_mut().qacc, nv) }
    }

    /// External forces on all bodies (6 per body).
    pub fn xfrc_applied(&self) -> &[f64] {
        // SAFETY: module note; xfrc_applied has 6 * nbody entries.
        unsafe { std::slice::from_raw_parts(self.data.ffi().xfrc_applied, 6 * self.nbody) }
    }

    pub fn xfrc_applied_mut(&mut self) -> &mut [f64] {
        let n = 6 * self.nbody;
        // SAFETY: module note; xfrc_applied has 6 * nbody entries, `&mut self` is the only view.
        unsafe { std::slice::from_raw_parts_mut(self.data.ffi_mut().xfrc_applied, n) }
    }

    pub fn qacc(&self) -> &[f64] {
        // SAFETY: module note; qacc has nv entries.
        unsafe { std::slice::from_raw_parts(self.data.ffi().qacc, self.nv) }
    }

    pub fn qfrc_actuator(&self) -> &[f64] {
        // SAFETY: module note; qfrc_actuator has nv entries.
        unsafe { std::slice::from_raw_parts(self.data.ffi().qfrc_actuator, self.nv) }
    }

    pub fn sensordata(&self) -> &[f64] {
        // SAFETY: module note; sensordata has nsensordata entries.
        unsafe { std::slice::from_raw_parts(self.data.ffi().sensordata, self.nsensordata) }
    }

    /// World position of body `id`.
    pub fn xpos(&self, id: usize) -> [f64; 3] {
        assert!(id < self.nbody, "body id {id} out of range");
        // SAFETY: module note; xpos has 3 * nbody entries and id < nbody.
        let s = unsafe { std::slice::from_raw_parts(self.data.ffi().xpos, 3 * self.nbody) };
        [s[3 * id], s[3 * id + 1], s[3 * id + 2]]
    }

    /// External Cartesian force/torque (world frame, 6 per body) applied to body `id`.
    pub fn set_xfrc_applied(&mut self, id: usize, wrench: [f64; 6]) {
        assert!(id < self.nbody, "body id {id} out of range");
        let n = self.nbody;
        // SAFETY: module note; xfrc_applied has 6 * nbody entries and id < nbody.
        let s = unsafe { std::slice::from_raw_parts_mut(self.data.ffi_mut().xfrc_applied, 6 * n) };
        s[6 * id..6 * id + 6].copy_from_slice(&wrench);
    }

    /// Active contacts after the last step.
    pub fn contacts(&self) -> impl Iterator<Item = ContactInfo> + '_ {
        let d = self.data.ffi();
        let n = d.ncon.max(0) as usize;
        // SAFETY: module note; `contact` holds ncon valid entries after a step/forward.
        let s = unsafe { std::slice::from_raw_parts(d.contact, n) };
        s.iter().map(|c| ContactInfo {
            geom1: c.geom[0] as usize,
            geom2: c.geom[1] as usize,
            pos: c.pos,
            dist: c.dist,
        })
    }

    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    /// Count of MuJoCo's instability warnings since the last reset: "Nan, Inf or huge value" in
    /// qpos, qvel, qacc or ctrl. On a bad qpos, qvel or qacc MuJoCo's step resets the state to the
    /// model's default (the robot stands at its spawn pose), on a bad ctrl it zeroes the controls,
    /// and counts the warning: a state that looks sound after a step may still be one MuJoCo reset
    /// or drove with no torque; this count tells.
    pub fn instability_warnings(&self) -> i32 {
        let w = &self.data.ffi().warning;
        [
            ffi::mjtWarning::mjWARN_BADQACC,
            ffi::mjtWarning::mjWARN_BADQPOS,
            ffi::mjtWarning::mjWARN_BADQVEL,
            ffi::mjtWarning::mjWARN_BADCTRL,
        ]
        .iter()
        .map(|&k| w[k as usize].number)
        .sum()
    }

    pub fn step(&mut self) {
        self.data.step();
    }

    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Resets to the model's default state (qpos0, zero velocity, time 0, warnings cleared).
    pub fn reset(&mut self) {
        self.data.reset();
    }

    /// Casts `dirs.len() / 3` rays from `origin` (world frame), hitting only geoms in group 0
    /// (the world: terrain, walls, obstacles), and writes distances (`-1` = no hit within `cutoff`).
    pub fn multi_ray(
        &mut self,
        origin: [f64; 3],
        dirs: &[f64],
        dist: &mut [f64],
        geomid: &mut [i32],
        cutoff: f64,
    ) {
        let nray = dirs.len() / 3;
        assert!(
            dist.len() >= nray && geomid.len() >= nray,
            "ray output buffers too small"
        );
        let groups: [u8; 6] = [1, 0, 0, 0, 0, 0];
        // The data borrow and the model pointer are both live; mj_multiRay reads `nray` directions
        // and writes `nray` distances / geom ids into buffers of at least that length (asserted).
        let m: *const ffi::mjModel = self.data.model().ffi();
        // SAFETY: see above and the module note; `normal` may be null per MuJoCo's API.
        unsafe {
            ffi::mj_multiRay(
                m,
                self.data.ffi_mut(),
                &origin,
                dirs.as_ptr(),
                groups.as_ptr(),
                true,
                -1,
                geomid.as_mut_ptr(),
                dist.as_mut_ptr(),
                std::ptr::null_mut(),
                nray as i32,
                cutoff,
            );
        }
    }
}
