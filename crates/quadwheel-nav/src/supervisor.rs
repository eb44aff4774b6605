//! The recovery-aware supervisor: pure logic, one [`Supervisor::tick`] per policy step (50 Hz).
//!
//! - NAVIGATE forwards MPPI's (vx, vy, wz) to the locomotion policy and raises `replan` at
//!   `replan_hz`; it ends in SUCCEEDED within `goal_tolerance` of the goal.
//! - A fall (`g_b.z > fall_gravity_z`, upright being -1, or trunk contact) switches any mode to
//!   RECOVER, which runs the recovery policy until the caller's clearance test
//!   (`recovery_success`) passes, then RELOCALIZE: stand still until localization is ok (turning
//!   slowly after `relocalize_spin_after_s` to show the camera more), then NAVIGATE with a replan.
//! - Lost localization while navigating goes to RELOCALIZE.
//! - No progress in NAVIGATE runs NAV2's recovery behaviours round-robin: CLEAR_COSTMAPS, SPIN,
//!   WAIT, BACK_UP, then NAVIGATE again; after `max_behaviours` without progress, ABORTED.
//!   Progress is movement, as NAV2's `SimpleProgressChecker` has it: the robot has to get
//!   `required_movement_radius` away from where the check last reset within
//!   `movement_time_allowance_s`, in any direction (a route may lead away from the goal first);
//!   each time it has, the check resets there, and so does the count of behaviours. The check runs
//!   only in NAVIGATE and resets on entering it.
//! - Every switch is logged (`tracing::info!`) and kept in [`Supervisor::events`].

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::types::Twist;

/// Supervisor modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Mode {
    Navigate,
    Recover,
    Relocalize,
    ClearCostmaps,
    Spin,
    Wait,
    BackUp,
    Succeeded,
    Aborted,
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Mode::Navigate => "NAVIGATE",
            Mode::Recover => "RECOVER",
            Mode::Relocalize => "RELOCALIZE",
            Mode::ClearCostmaps => "CLEAR_COSTMAPS",
            Mode::Spin => "SPIN",
            Mode::Wait => "WAIT",
            Mode::BackUp => "BACK_UP",
            Mode::Succeeded => "SUCCEEDED",
            Mode::Aborted => "ABORTED",
        };
        f.write_str(s)
    }
}

/// Localization status reported by the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocalizationStatus {
    Ok,
    Lost,
    /// Relocalised since the last tick (treated as ok).
    Relocalized,
}

/// Which policy the caller runs this tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PolicyCommand {
    /// The locomotion policy, tracking this body velocity command.
    Locomotion(Twist),
    /// The recovery policy.
    Recovery,
}

/// Why the supervisor gave up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AbortCause {
    /// RECOVER ran past `recover_timeout_s`.
    FallUnrecovered,
    /// RELOCALIZE ran past `relocalize_timeout_s`.
    LocalizationLost,
    /// `max_behaviours` recovery behaviours without progress (movement).
    Stuck,
}

/// Supervisor parameters.
///
/// Deserializing refuses unknown fields, fills the missing ones from [`Default`], and also takes
/// the progress test's former names: `stuck_timeout_s` for `movement_time_allowance_s` and
/// `progress_min_m` for `required_movement_radius`. A former name wins over the new one when both
/// are given, as when a file with the former name is laid over serialized settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SupervisorConfigDe")]
pub struct SupervisorConfig {
    /// A fall: projected gravity z above this (upright is -1).
    pub fall_gravity_z: f64,
    pub goal_tolerance: f64,
    pub replan_hz: f64,
    /// NAV2's `movement_time_allowance` (s): NAVIGATE this long without progress is "stuck".
    /// Former name `stuck_timeout_s`, from when progress was the distance to the goal going down.
    pub movement_time_allowance_s: f64,
    /// NAV2's `required_movement_radius` (m): progress is the position (x, y) this far from
    /// where the check last reset, in any direction; turning in place is no progress. Former name
    /// `progress_min_m`, from when progress was the distance to the goal down by this much.
    pub required_movement_radius: f64,
    /// Recovery behaviours tried before aborting (NAV2's number_of_retries).
    pub max_behaviours: usize,
    pub spin_angle: f64,
    pub spin_speed: f64,
    pub wait_s: f64,
    pub backup_distance: f64,
    pub backup_speed: f64,
    /// Time limit of one behaviour (spin, back up).
    pub behaviour_timeout_s: f64,
    pub recover_timeout_s: f64,
    /// RECOVER hands over only once the recovery success test has held this long without a
    /// break (s; 0: on the first tick it passes). The recovery policy's episodes end at the test,
    /// so it may pass mid-motion; a short hold lets the robot settle before locomotion takes it.
    pub recover_settle_s: f64,
    pub relocalize_timeout_s: f64,
    /// Turn slowly after this long in RELOCALIZE (0: at once), to show the camera more when the
    /// view cannot fix the pose. Standing still first pays a little on average: with 0 instead
    /// of 2 s (recovery policy 8950, the relocalisation's uniqueness test) the demo
    /// reached B at 26.0 s instead of 28.1 s, and the slow trials of `eval nav --push` gained
    /// 2-3 s, but others that relocalise within a second when still lost 4-7 s; 150 pushed trials
    /// (seeds 0 and 1) took 23.5 and 23.6 s on average instead of 22.9 and 23.0 s.
    pub relocalize_spin_after_s: f64,
    /// The turn's yaw rate (rad/s). 1.2: after a fall the robot often
    /// stands facing a wall that leaves the pose ambiguous along it, and the faster turn brings a
    /// constraining view sooner. `eval nav --trials 50 --push` (seed 0): 0.4 / 0.8 / 1.2 / 1.6 rad/s
    /// took 22.86 / 22.56 / 22.46 / 22.41 s (no trial slower at 0.8-1.6, 9 faster by up to 3.6-5.3
    /// s; standing to relocalised 1.26 -> 0.94 s on average at 1.2, the slowest 6.4 -> 3.4 s);
    /// `--trials 100 --push --seed 1`: 23.03 / 22.65 / 22.55 s at 0.4 / 0.8 / 1.2, 100 of 100 each.
    pub relocalize_spin_speed: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            fall_gravity_z: -0.5,
            goal_tolerance: 0.3,
            replan_hz: 1.0,
            movement_time_allowance_s: 10.0,
            required_movement_radius: 0.5,
            max_behaviours: 6,
            spin_angle: std::f64::consts::FRAC_PI_2,
            spin_speed: 1.0,
            wait_s: 5.0,
            backup_distance: 0.3,
            backup_speed: 0.15,
            behaviour_timeout_s: 10.0,
            recover_timeout_s: 10.0,
            recover_settle_s: 0.0,
            relocalize_timeout_s: 15.0,
            relocalize_spin_after_s: 2.0,
            relocalize_spin_speed: 1.2,
        }
    }
}

impl SupervisorConfig {
    /// Checks the parameters; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, ok: bool, want: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(format!("supervisor.{name} must be {want}, got {v}"))
            }
        };
        let positive = |name: &str, v: f64| check(name, v, v > 0.0, "> 0");
        let non_negative = |name: &str, v: f64| check(name, v, v >= 0.0, ">= 0");
        let finite = |name: &str, v: f64| check(name, v, true, "finite");
        let g = self.fall_gravity_z;
        check("fall_gravity_z", g, (-1.0..=1.0).contains(&g), "in [-1, 1]")?;
        positive("goal_tolerance", self.goal_tolerance)?;
        positive("replan_hz", self.replan_hz)?;
        positive("movement_time_allowance_s", self.movement_time_allowance_s)?;
        positive("required_movement_radius", self.required_movement_radius)?;
        non_negative("spin_angle", self.spin_angle)?;
        finite("spin_speed", self.spin_speed)?;
        non_negative("wait_s", self.wait_s)?;
        non_negative("backup_distance", self.backup_distance)?;
        non_negative("backup_speed", self.backup_speed)?;
        positive("behaviour_timeout_s", self.behaviour_timeout_s)?;
        positive("recover_timeout_s", self.recover_timeout_s)?;
        non_negative("recover_settle_s", self.recover_settle_s)?;
        positive("relocalize_timeout_s", self.relocalize_timeout_s)?;
        non_negative("relocalize_spin_after_s", self.relocalize_spin_after_s)?;
        finite("relocalize_spin_speed", self.relocalize_spin_speed)?;
        Ok(())
    }
}

/// [`SupervisorConfig`] as deserialized: its fields, and the former names of two of them.
#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SupervisorConfigDe {
    fall_gravity_z: f64,
    goal_tolerance: f64,
    replan_hz: f64,
    movement_time_allowance_s: f64,
    required_movement_radius: f64,
    max_behaviours: usize,
    spin_angle: f64,
    spin_speed: f64,
    wait_s: f64,
    backup_distance: f64,
    backup_speed: f64,
    behaviour_timeout_s: f64,
    recover_timeout_s: f64,
    recover_settle_s: f64,
    relocalize_timeout_s: f64,
    relocalize_spin_after_s: f64,
    relocalize_spin_speed: f64,
    /// Former name of `movement_time_allowance_s`.
    stuck_timeout_s: Option<f64>,
    /// Former name of `required_movement_radius`.
    progress_min_m: Option<f64>,
}

impl Default for SupervisorConfigDe {
    fn default() -> Self {
        let SupervisorConfig {
            fall_gravity_z,
            goal_tolerance,
            replan_hz,
            movement_time_allowance_s,
            required_movement_radius,
            max_behaviours,
            spin_angle,
            spin_speed,
            wait_s,
            backup_distance,
            backup_speed,
            behaviour_timeout_s,
            recover_timeout_s,
            recover_settle_s,
            relocalize_timeout_s,
            relocalize_spin_after_s,
            relocalize_spin_speed,
        } = SupervisorConfig::default();
        Self {
            fall_gravity_z,
            goal_tolerance,
            replan_hz,
            movement_time_allowance_s,
            required_movement_radius,
            max_behaviours,
            spin_angle,
            spin_speed,
            wait_s,
            backup_distance,
            backup_speed,
            behaviour_timeout_s,
            recover_timeout_s,
            recover_settle_s,
            relocalize_timeout_s,
            relocalize_spin_after_s,
            relocalize_spin_speed,
            stuck_timeout_s: None,
            progress_min_m: None,
        }
    }
}

impl From<SupervisorConfigDe> for SupervisorConfig {
    fn from(d: SupervisorConfigDe) -> Self {
        let SupervisorConfigDe {
            fall_gravity_z,
            goal_tolerance,
            replan_hz,
            movement_time_allowance_s,
            required_movement_radius,
            max_behaviours,
            spin_angle,
            spin_speed,
            wait_s,
            backup_distance,
            backup_speed,
            behaviour_timeout_s,
            recover_timeout_s,
            recover_settle_s,
            relocalize_timeout_s,
            relocalize_spin_after_s,
            relocalize_spin_speed,
            stuck_timeout_s,
            progress_min_m,
        } = d;
        Self {
            fall_gravity_z,
            goal_tolerance,
            replan_hz,
            movement_time_allowance_s: stuck_timeout_s.unwrap_or(movement_time_allowance_s),
            required_movement_radius: progress_min_m.unwrap_or(required_movement_radius),
            max_behaviours,
            spin_angle,
            spin_speed,
            wait_s,
            backup_distance,
            backup_speed,
            behaviour_timeout_s,
            recover_timeout_s,
            recover_settle_s,
            relocalize_timeout_s,
            relocalize_spin_after_s,
            relocalize_spin_speed,
        }
    }
}

/// One tick's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SupervisorInput {
    /// Time, s (monotonic).
    pub time_s: f64,
    /// Projected gravity in the base frame (unit; upright (0, 0, -1)).
    pub gravity_b: [f64; 3],
    /// The trunk touches something.
    pub trunk_contact: bool,
    /// The recovery task's success test passed this tick (computed by the caller).
    pub recovery_success: bool,
    pub localization: LocalizationStatus,
    pub distance_to_goal: f64,
    /// Estimated position (x, y) in the map frame, m: the progress check's movement.
    pub position: [f64; 2],
    /// Measured body velocity.
    pub velocity: Twist,
    /// MPPI's command for this tick.
    pub nav_command: Twist,
}

/// One tick's outputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SupervisorOutput {
    pub mode: Mode,
    pub policy: PolicyCommand,
    /// Replan the global path now (1 Hz in NAVIGATE, and on resuming it).
    pub replan: bool,
    /// Clear the costmaps now (CLEAR_COSTMAPS behaviour).
    pub clear_costmaps: bool,
    /// Reset MPPI's control sequence (on resuming NAVIGATE).
    pub reset_controller: bool,
    /// Set once ABORTED.
    pub abort_cause: Option<AbortCause>,
}

/// A logged mode switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub time_s: f64,
    pub from: Mode,
    pub to: Mode,
    pub reason: String,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    mode: Mode,
    mode_since: f64,
    last_replan: f64,
    /// The progress check's reference position and its time; `None` until the next NAVIGATE
    /// tick takes them.
    progress_ref: Option<([f64; 2], f64)>,
    behaviours_without_progress: usize,
    next_behaviour: usize,
    backed_up: f64,
    last_time: Option<f64>,
    abort_cause: Option<AbortCause>,
    pending_replan: bool,
    /// Since when the recovery success test has held without a break (RECOVER only).
    success_since: Option<f64>,
    events: Vec<Transition>,
}

const BEHAVIOURS: [Mode; 4] = [Mode::ClearCostmaps, Mode::Spin, Mode::Wait, Mode::BackUp];

impl Supervisor {
    /// A supervisor starting in NAVIGATE.
    pub fn new(cfg: SupervisorConfig) -> Self {
        Self {
            cfg,
            mode: Mode::Navigate,
            mode_since: 0.0,
            last_replan: f64::NEG_INFINITY,
            progress_ref: None,
            behaviours_without_progress: 0,
            next_behaviour: 0,
            backed_up: 0.0,
            last_time: None,
            abort_cause: None,
            pending_replan: true,
            success_since: None,
            events: Vec::new(),
        }
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// When the current mode began (s, the tick's `time_s`).
    pub fn mode_since(&self) -> f64 {
        self.mode_since
    }

    /// Every switch so far: (time, from, to, reason).
    pub fn events(&self) -> &[Transition] {
        &self.events
    }

    /// Restarts the progress check from the next NAVIGATE tick's position, as NAV2's controller
    /// server resets its progress checker on a new goal (entering NAVIGATE restarts it anyway).
    pub fn reset_progress(&mut self) {
        self.progress_ref = None;
    }

    /// Whether the input says the robot has fallen.
    pub fn is_fallen(&self, inp: &SupervisorInput) -> bool {
        inp.gravity_b[2] > self.cfg.fall_gravity_z || inp.trunk_contact
    }

    fn switch(&mut self, t: f64, to: Mode, reason: String) {
        let from = self.mode;
        tracing::info!(time_s = t, %from, %to, %reason, "supervisor switch");
        self.events.push(Transition {
            time_s: t,
            from,
            to,
            reason,
        });
        self.mode = to;
        self.mode_since = t;
        if to == Mode::Navigate {
            self.pending_replan = true;
            self.progress_ref = None;
            if from == Mode::Relocalize {
                // After a fall the robot may be anywhere: the behaviours count afresh.
                self.behaviours_without_progress = 0;
            }
        }
        if to == Mode::BackUp {
            self.backed_up = 0.0;
        }
        if to == Mode::Recover {
            self.success_since = None;
        }
    }

    /// Advances one tick.
    pub fn tick(&mut self, inp: &SupervisorInput) -> SupervisorOutput {
        let t = inp.time_s;
        let dt = self.last_time.map_or(0.0, |lt| (t - lt).max(0.0));
        self.last_time = Some(t);
        let loc_ok = inp.localization != LocalizationStatus::Lost;
        let mut clear = false;
        let mut reset = false;

        // Falls pre-empt everything but RECOVER itself and the terminal modes.
        if !matches!(self.mode, Mode::Recover | Mode::Succeeded | Mode::Aborted)
            && self.is_fallen(inp)
        {
            let why = if inp.trunk_contact {
                "fall: trunk contact".to_string()
            } else {
                format!(
                    "fall: g_b.z = {:.2} > {:.2}",
                    inp.gravity_b[2], self.cfg.fall_gravity_z
                )
            };
            self.switch(t, Mode::Recover, why);
        }

        match self.mode {
            Mode::Navigate => {
                if !loc_ok {
                    self.switch(t, Mode::Relocalize, "localization lost".into());
                } else if inp.distance_to_goal <= self.cfg.goal_tolerance {
                    self.switch(
                        t,
                        Mode::Succeeded,
                        format!("goal reached ({:.2} m)", inp.distance_to_goal),
                    );
                } else {
                    let p = inp.position;
                    let (reference, since) = *self.progress_ref.get_or_insert((p, t));
                    let moved = (p[0] - reference[0]).hypot(p[1] - reference[1]);
                    if moved > self.cfg.required_movement_radius {
                        self.progress_ref = Some((p, t));
                        self.behaviours_without_progress = 0;
                    } else if t - since > self.cfg.movement_time_allowance_s {
                        if self.behaviours_without_progress >= self.cfg.max_behaviours {
                            self.abort_cause = Some(AbortCause::Stuck);
                            self.switch(
                                t,
                                Mode::Aborted,
                                format!(
                                    "stuck after {} behaviours",
                                    self.behaviours_without_progress
                                ),
                            );
                        } else {
                            let b = BEHAVIOURS[self.next_behaviour % BEHAVIOURS.len()];
                            self.next_behaviour += 1;
                            self.behaviours_without_progress += 1;
                            let why = format!(
                                "stuck: moved {moved:.2} m < {:.2} m in {:.1} s",
                                self.cfg.required_movement_radius,
                                t - since
                            );
                            self.switch(t, b, why);
                        }
                    }
                }
            }
            Mode::Recover => {
                if !inp.recovery_success {
                    self.success_since = None;
                }
                let held = inp.recovery_success
                    && t - *self.success_since.get_or_insert(t) >= self.cfg.recover_settle_s;
                if held {
                    self.success_since = None;
                    self.switch(t, Mode::Relocalize, "recovery success test passed".into());
                } else if t - self.mode_since > self.cfg.recover_timeout_s {
                    self.abort_cause = Some(AbortCause::FallUnrecovered);
                    self.switch(
                        t,
                        Mode::Aborted,
                        format!("recovery not done in {:.1} s", self.cfg.recover_timeout_s),
                    );
                }
            }
            Mode::Relocalize => {
                if loc_ok && !self.is_fallen(inp) {
                    reset = true;
                    self.switch(
                        t,
                        Mode::Navigate,
                        format!("localization {:?}", inp.localization).to_lowercase(),
                    );
                } else if t - self.mode_since > self.cfg.relocalize_timeout_s {
                    self.abort_cause = Some(AbortCause::LocalizationLost);
                    self.switch(
                        t,
                        Mode::Aborted,
                        format!("not relocalised in {:.1} s", self.cfg.relocalize_timeout_s),
                    );
                }
            }
            Mode::ClearCostmaps => {
                clear = true;
                self.switch(t, Mode::Navigate, "costmaps cleared".into());
            }
            Mode::Spin => {
                let need = self.cfg.spin_angle / self.cfg.spin_speed.abs().max(1e-6);
                if t - self.mode_since >= need.min(self.cfg.behaviour_timeout_s) {
                    reset = true;
                    self.switch(t, Mode::Navigate, "spin done".into());
                }
            }
            Mode::Wait => {
                if t - self.mode_since >= self.cfg.wait_s {
                    reset = true;
                    self.switch(t, Mode::Navigate, "wait done".into());
                }
            }
            Mode::BackUp => {
                self.backed_up += inp.velocity.vx.hypot(inp.velocity.vy) * dt;
                if self.backed_up >= self.cfg.backup_distance
                    || t - self.mode_since >= self.cfg.behaviour_timeout_s
                {
                    reset = true;
                    let why = format!("backed up {:.2} m", self.backed_up);
                    self.switch(t, Mode::Navigate, why);
                }
            }
            Mode::Succeeded | Mode::Aborted => {}
        }

        let policy = match self.mode {
            Mode::Navigate => PolicyCommand::Locomotion(inp.nav_command),
            Mode::Recover => PolicyCommand::Recovery,
            Mode::Relocalize => {
                let wz = if t - self.mode_since > self.cfg.relocalize_spin_after_s {
                    self.cfg.relocalize_spin_speed
                } else {
                    0.0
                };
                PolicyCommand::Locomotion(Twist::new(0.0, 0.0, wz))
            }
            Mode::Spin => PolicyCommand::Locomotion(Twist::new(0.0, 0.0, self.cfg.spin_speed)),
            Mode::BackUp => PolicyCommand::Locomotion(Twist::new(-self.cfg.backup_speed, 0.0, 0.0)),
            Mode::ClearCostmaps | Mode::Wait | Mode::Succeeded | Mode::Aborted => {
                PolicyCommand::Locomotion(Twist::ZERO)
            }
        };
        let mut replan = false;
        if self.mode == Mode::Navigate {
            let period = 1.0 / self.cfg.replan_hz.max(1e-6);
            if self.pending_replan || t - self.last_replan >= period - 1e-9 {
                replan = true;
                self.pending_replan = false;
                self.last_replan = t;
            }
        }
        SupervisorOutput {
            mode: self.mode,
            policy,
            replan,
            clear_costmaps: clear,
            reset_controller: reset,
            abort_cause: self.abort_cause,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(t: f64) -> SupervisorInput {
        SupervisorInput {
            time_s: t,
            gravity_b: [0.0, 0.0, -1.0],
            trunk_contact: false,
            recovery_success: false,
            localization: LocalizationStatus::Ok,
            distance_to_goal: 10.0,
            position: [0.0, 0.0],
            velocity: Twist::new(0.5, 0.0, 0.0),
            nav_command: Twist::new(0.6, 0.1, 0.2),
        }
    }

    #[test]
    fn fall_recover_relocalize_navigate() {
        let mut s = Supervisor::new(SupervisorConfig::default());
        let dt = 0.02;
        let mut t = 0.0;
        let mut dist = 10.0;
        let mut replans = 0;
        for _ in 0..150 {
            dist -= 0.01;
            let out = s.tick(&SupervisorInput {
                distance_to_goal: dist,
                ..input(t)
            });
            assert_eq!(
                out.policy,
                PolicyCommand::Locomotion(Twist::new(0.6, 0.1, 0.2))
            );
            replans += usize::from(out.replan);
            t += dt;
        }
        // 3 s of NAVIGATE at 1 Hz: replans at 0, 1, 2 s.
        assert_eq!(replans, 3);
        // Tipped over.
        let out = s.tick(&SupervisorInput {
            gravity_b: [0.9, 0.0, -0.3],
            ..input(t)
        });
        assert_eq!(out.mode, Mode::Recover);
        assert_eq!(out.policy, PolicyCommand::Recovery);
        t += dt;
        // Trunk contact during recovery does not re-trigger; success moves on.
        let out = s.tick(&SupervisorInput {
            trunk_contact: true,
            ..input(t)
        });
        assert_eq!(out.mode, Mode::Recover);
        t += dt;
        let out = s.tick(&SupervisorInput {
            recovery_success: true,
            localization: LocalizationStatus::Lost,
            ..input(t)
        });
        assert_eq!(out.mode, Mode::Relocalize);
        assert_eq!(out.policy, PolicyCommand::Locomotion(Twist::ZERO));
        t += dt;
        let out = s.tick(&SupervisorInput {
            localization: LocalizationStatus::Lost,
            ..input(t)
        });
        assert_eq!(out.mode, Mode::Relocalize);
        t += dt;
        let out = s.tick(&SupervisorInput {
            localization: LocalizationStatus::Relocalized,
            ..input(t)
        });
        assert_eq!(out.mode, Mode::Navigate);
        assert!(out.replan && out.reset_controller);
        let modes: Vec<(Mode, Mode)> = s.events().iter().map(|e| (e.from, e.to)).collect();
        assert_eq!(
            modes,
            vec![
                (Mode::Navigate, Mode::Recover),
                (Mode::Recover, Mode::Relocalize),
                (Mode::Relocalize, Mode::Navigate)
            ]
        );
        assert!(s.events()[0].reason.contains("g_b.z"));
        // Goal.
        let out = s.tick(&SupervisorInput {
            distance_to_goal: 0.2,
            ..input(t + dt)
        });
        assert_eq!(out.mode, Mode::Succeeded);
    }

    #[test]
    fn recover_hands_over_only_after_the_success_test_held_for_the_settle_time() {
        let cfg = SupervisorConfig {
            recover_settle_s: 0.3,
            ..SupervisorConfig::default()
        };
        let mut s = Supervisor::new(cfg);
        let dt = 0.02;
        let out = s.tick(&SupervisorInput {
            gravity_b: [0.9, 0.0, -0.3],
            ..input(0.0)
        });
        assert_eq!(out.mode, Mode::Recover);
        // The test passes for 0.2 s, breaks once, then holds: the hold counts from the break.
        let mut handed_over = None;
        for k in 1..100 {
            let t = k as f64 * dt;
            let success = k != 11;
            let out = s.tick(&SupervisorInput {
                recovery_success: success,
                ..input(t)
            });
            if out.mode != Mode::Recover {
                handed_over = Some((k, out.mode));
                break;
            }
            assert_eq!(out.policy, PolicyCommand::Recovery, "tick {k}");
        }
        // Held from tick 12 (0.24 s): 0.3 s later is tick 27 (0.54 s).
        assert_eq!(handed_over, Some((27, Mode::Relocalize)));
    }

    #[test]
    fn stuck_runs_behaviours_then_aborts() {
        let cfg = SupervisorConfig {
            max_behaviours: 4,
            ..Default::default()
        };
        let mut s = Supervisor::new(cfg.clone());
        let dt = 0.02;
        let mut t = 0.0;
        let mut seen = Vec::new();
        let mut backup_cmd = None;
        let mut spin_cmd = None;
        let mut cleared = false;
        // Never any progress: the robot stays where it is.
        while t < 120.0 && s.mode() != Mode::Aborted {
            let vel = match s.mode() {
                Mode::BackUp => Twist::new(-0.15, 0.0, 0.0),
                _ => Twist::ZERO,
            };
            let out = s.tick(&SupervisorInput {
                velocity: vel,
                ..input(t)
            });
            if seen.last() != Some(&out.mode) {
                seen.push(out.mode);
            }
            match out.mode {
                Mode::BackUp => backup_cmd = Some(out.policy),
                Mode::Spin => spin_cmd = Some(out.policy),
                _ => {}
            }
            cleared |= out.clear_costmaps;
            t += dt;
        }
        assert!(cleared);
        assert_eq!(seen.first(), Some(&Mode::Navigate));
        let behaviours: Vec<Mode> = s
            .events()
            .iter()
            .map(|e| e.to)
            .filter(|m| *m != Mode::Navigate)
            .collect();
        assert_eq!(
            behaviours,
            vec![
                Mode::ClearCostmaps,
                Mode::Spin,
                Mode::Wait,
                Mode::BackUp,
                Mode::Aborted
            ]
        );
        assert_eq!(
            backup_cmd,
            Some(PolicyCommand::Locomotion(Twist::new(-0.15, 0.0, 0.0)))
        );
        assert_eq!(
            spin_cmd,
            Some(PolicyCommand::Locomotion(Twist::new(0.0, 0.0, 1.0)))
        );
        // First stuck after 10 s without moving.
        let first = &s.events()[0];
        assert!(
            (first.time_s - 10.0).abs() < 0.05,
            "stuck at {}",
            first.time_s
        );
        // Back-up ended on distance (0.3 m at 0.15 m/s: 2 s).
        let bu = s
            .events()
            .iter()
            .position(|e| e.to == Mode::BackUp)
            .expect("backup");
        let dur = s.events()[bu + 1].time_s - s.events()[bu].time_s;
        assert!((dur - 2.0).abs() < 0.1, "backup {dur} s");
        assert!(s
            .events()
            .last()
            .is_some_and(|e| e.reason.contains("stuck")));
        let out = s.tick(&input(t));
        assert_eq!(out.abort_cause, Some(AbortCause::Stuck));
    }

    #[test]
    fn unrecovered_fall_and_lost_localization_abort() {
        let mut s = Supervisor::new(SupervisorConfig::default());
        s.tick(&SupervisorInput {
            trunk_contact: true,
            ..input(0.0)
        });
        assert_eq!(s.mode(), Mode::Recover);
        let out = s.tick(&input(10.5));
        assert_eq!(out.abort_cause, Some(AbortCause::FallUnrecovered));
        let mut s = Supervisor::new(SupervisorConfig::default());
        s.tick(&SupervisorInput {
            localization: LocalizationStatus::Lost,
            ..input(0.0)
        });
        assert_eq!(s.mode(), Mode::Relocalize);
        let out = s.tick(&SupervisorInput {
            localization: LocalizationStatus::Lost,
            ..input(3.0)
        });
        let spin = SupervisorConfig::default().relocalize_spin_speed;
        assert_eq!(
            out.policy,
            PolicyCommand::Locomotion(Twist::new(0.0, 0.0, spin))
        );
        let out = s.tick(&SupervisorInput {
            localization: LocalizationStatus::Lost,
            ..input(15.5)
        });
        assert_eq!(out.abort_cause, Some(AbortCause::LocalizationLost));
    }
}
