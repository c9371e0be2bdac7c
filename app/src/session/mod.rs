//! The teleoperation session: one fixed-rate loop on an injected clock.
//!
//! Per tick: the [`Source`] → hand intent (keypoints → E → ψ → D → R_h, ψ →
//! D → R_h, or joint targets) → q_ref; hand state → G_h → τ → f, γ →
//! compliant controller → q_cmd → hand (through the joint-limit guard);
//! arm intent (a pose target or a hold) → arm; every stream → the
//! recorder's queue (`recording`). The source is teleoperation
//! ([`source::Teleop`]: glove, tracker + clutch, pedal) unless another is
//! set; the devices are trait objects (sim, replay or real drivers); the
//! tick polls them without blocking, allocates nothing and never waits for
//! the recorder. Cameras are drained between ticks, never inside one.
//!
//! Recording: a writer that stops (disk full, file gone) is seen by the
//! next tick, which stops logging and shows the fault
//! ([`Session::recording_fault`]); what was flushed stays on disk. On a
//! clock that is not real time (headless runs, tests) each step waits, off
//! the tick, until the writer is at most [`RECORDER_LAG_STEPS`] steps (and
//! half its queue) behind, so such runs drop nothing while rendering and
//! encoding overlap; a real-time loop never waits and counts its drops.
//!
//! Safety: a glove silent for longer than the watchdog holds the last safe
//! q_ref; a silent tracker holds the arm (re-anchored without a jump when it
//! returns); the e-stop opens the hand to its rest pose and holds the arm
//! until released; live settings go through the controller's validation.

mod build;
pub mod clock;
mod commands;
pub mod faults;
pub mod judge;
pub mod lab;
mod live_view;
pub mod manual;
mod recording;
pub use recording::RECORDER_LAG_STEPS;
pub mod scripted;
pub mod sim;
pub mod source;
pub mod stats;
pub mod workflow;

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use control::params::{CompliantParams, ControlParams};
use control::tick::{ContactTick, TickOutput};
use devices::{
    Arm, Glove, Hand, HandState, JointLimitGuard, Pedal, RgbdCamera, RgbdFrame, Tracker, WristFt,
};
use nalgebra::Vector3;
use recorder::RecorderConfig;
use retarget::LinkPoses;
use retarget::keypoints::Keypoints;
use retarget::latent::LatentModel;
use retarget::solver::{RetargetConfig, Retargeter};

pub use clock::{Clock, SimClock};
pub use commands::{SafetyState, SessionCommand};
pub use live_view::LiveSink;
pub use recording::EpisodeSink;
use recording::{ActiveRecording, RecordScratch};
pub use source::{ArmIntent, HandIntent, Intent, Source};
use source::{InputStatus, PollContext, SourceFault};
pub use stats::{SessionStats, Stage};

/// The highest control rate the loop accepts.
pub const MAX_RATE_HZ: f64 = 500.0;

/// Identifier recorded when no calibration exists for a hand family and a
/// synthetic G_h stands in (only with [`SessionConfig::uncalibrated`]).
pub const UNCALIBRATED: &str = "uncalibrated-synthetic";

/// Identifier recorded when τ is the simulator's true joint torque (an
/// ideal calibration, [`TorqueSource::Ideal`]).
pub const SIM_TRUE_TORQUE: &str = "sim-true-torque";

/// Identifier recorded when no calibration exists for a hand family and
/// the compliant controller is off (position control, τ reads 0).
pub const NO_CALIBRATION: &str = "none-position-control";

/// Where τ comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TorqueSource {
    /// G_h on the hand's effort proxy (the product's path).
    Calibrated,
    /// The simulator's true joint torque (an ideal calibration; needs
    /// [`SessionDevices::true_torque`]).
    Ideal,
}

/// Session settings.
#[derive(Clone, Debug)]
pub struct SessionConfig {
    pub rate_hz: f64,
    /// A glove or tracker silent for longer than this is timed out.
    pub watchdog_ms: f64,
    /// Pass the keypoints through the latent (E → ψ → D) before R_h.
    pub latent: bool,
    pub retarget: RetargetConfig,
    /// The recorder's queue, chunking and flush interval.
    pub recorder: RecorderConfig,
    /// On a clock that is not real time, how long one step may wait for the
    /// writer to catch up before its records are dropped (counted); `None`
    /// never waits. A real-time clock never waits.
    pub recorder_wait: Option<Duration>,
    pub torque: TorqueSource,
    /// The controller's parameters instead of the hand family's shipped
    /// ones (`--control FILE`).
    pub control: Option<ControlParams>,
    /// Overrides the hand family's default f_d.
    pub force_target_n: Option<f64>,
    /// For a hand with no calibration: run the compliant controller on a
    /// synthetic (random-weight) G_h anyway. Off, such a hand runs position
    /// control (τ reads 0, the controller never retreats).
    pub uncalibrated: bool,
    /// Position control: the compliant controller off (τ reads 0, q_cmd =
    /// q_ref) — the baseline the compliant controller is compared with.
    pub position_control: bool,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            watchdog_ms: 100.0,
            latent: true,
            retarget: RetargetConfig::default(),
            recorder: RecorderConfig::default(),
            // A writer this far behind is stuck (a hung disk): dropping and
            // saying so beats hanging.
            recorder_wait: Some(Duration::from_secs(5)),
            torque: TorqueSource::Calibrated,
            control: None,
            force_target_n: None,
            uncalibrated: false,
            position_control: false,
        }
    }
}

/// Reports the task phase, where something knows it.
pub type PhaseFn = Box<dyn FnMut() -> Option<&'static str> + Send>;
/// Writes the true joint torque into the buffer (simulator ground truth).
pub type TorqueFn = Box<dyn FnMut(&mut [f64]) + Send>;
/// The task object's true pose in the world (simulator ground truth).
pub type ObjectPoseFn = Box<dyn FnMut() -> Option<nalgebra::Isometry3<f64>> + Send>;

/// The devices a session drives.
pub struct SessionDevices {
    pub glove: Box<dyn Glove>,
    pub tracker: Box<dyn Tracker>,
    pub pedal: Option<Box<dyn Pedal>>,
    pub hand: Box<dyn Hand>,
    pub arm: Box<dyn Arm>,
    pub wrist_ft: Option<Box<dyn WristFt>>,
    pub cameras: Vec<Box<dyn RgbdCamera>>,
    /// The task phase, where something knows it (the scripted operator).
    pub phase: Option<PhaseFn>,
    /// The true joint torque (simulator ground truth) into the buffer.
    pub true_torque: Option<TorqueFn>,
    /// The task object's true pose, recorded on `/world/object` and `/tf`.
    pub object_pose: Option<ObjectPoseFn>,
}

impl std::fmt::Debug for SessionDevices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SessionDevices")
            .field("glove", &self.glove.name())
            .field("tracker", &self.tracker.name())
            .field("hand", &self.hand.info().name)
            .field("arm", &self.arm.name())
            .field("cameras", &self.cameras.len())
            .finish()
    }
}

/// The devices other than the hand (which lives in the guard).
struct Io {
    source: Box<dyn Source>,
    arm: Box<dyn Arm>,
    wrist_ft: Option<Box<dyn WristFt>>,
    cameras: Vec<Box<dyn RgbdCamera>>,
    phase: Option<PhaseFn>,
    true_torque: Option<TorqueFn>,
    object_pose: Option<ObjectPoseFn>,
}

/// One teleoperation session.
pub struct Session {
    hand_name: String,
    hand: retarget::Hand,
    config: SessionConfig,
    io: Io,
    guard: JointLimitGuard<Box<dyn Hand>>,
    clock: Box<dyn Clock>,
    latent: LatentModel,
    retargeter: Retargeter,
    tick: ContactTick,
    calibration_id: String,
    /// No calibration and no `uncalibrated`: τ is 0, the controller idle.
    position_only: bool,
    // Per-tick buffers (sized once).
    state: HandState,
    psi: Vec<f64>,
    decoded: Keypoints,
    keypoints: Keypoints,
    q_ref: Vec<f64>,
    q_applied: Vec<f64>,
    safe_pose: Vec<f64>,
    tau_true: Vec<f64>,
    poses: LinkPoses,
    tips_in_root: Vec<Vector3<f64>>,
    arm: Option<devices::ArmState>,
    /// The newest wrist F/T sample, and whether it arrived this tick (it
    /// is recorded once).
    wrist: Option<devices::WrenchSample>,
    wrist_new: bool,
    arm_holding: bool,
    /// The arm target must continue from where the arm is (an e-stop was
    /// released); told to the source on its next poll.
    reanchor: bool,
    clutch_key: bool,
    safety: SafetyState,
    intent: Intent,
    /// This tick's hand intent was accepted.
    hand_valid: bool,
    /// This tick has a ψ to record (encoded or given).
    psi_this_tick: bool,
    next_tick_ns: u64,
    stats: SessionStats,
    recording: Option<ActiveRecording>,
    /// Why the writer of the current (or last) recording stopped.
    recording_fault: Option<String>,
    /// Buffers the tick's records are built in.
    scratch: RecordScratch,
    /// A viewer of every record (`--rerun`), recording or not.
    live_view: Option<Box<dyn LiveSink>>,
    /// The newest frame of each camera (for the GUI).
    camera_frames: Vec<Option<Arc<RgbdFrame>>>,
    /// The real drivers' fault queues and this tick's faults.
    driver_faults: faults::DriverFaults,
    /// The previous tick's time (driver faults are recorded no earlier).
    last_tick_ns: u64,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("hand", &self.hand_name)
            .field("rate_hz", &self.config.rate_hz)
            .field("ticks", &self.stats.ticks)
            .finish()
    }
}

impl Session {
    pub fn hand_name(&self) -> &str {
        &self.hand_name
    }

    pub fn hand(&self) -> &retarget::Hand {
        &self.hand
    }

    pub fn config(&self) -> &SessionConfig {
        &self.config
    }

    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }

    pub fn safety(&self) -> SafetyState {
        self.safety
    }

    pub fn calibration_id(&self) -> &str {
        &self.calibration_id
    }

    /// Whether τ comes from a real calibration (or the simulator's truth):
    /// false for position control and for the synthetic stand-in.
    pub fn is_calibrated(&self) -> bool {
        self.calibration_id != UNCALIBRATED && self.calibration_id != NO_CALIBRATION
    }

    pub fn compliant_params(&self) -> CompliantParams {
        self.tick.params().compliant
    }

    /// The calibration's no-contact deadband per dof, N·m.
    pub fn no_load_deadband(&self) -> &[f64] {
        self.tick.no_load_deadband()
    }

    /// The contact tick's outputs of the last tick (τ, τ_des, f, γ, ...).
    pub fn output(&self) -> &TickOutput {
        self.tick.output()
    }

    pub fn hand_state(&self) -> &HandState {
        &self.state
    }

    pub fn q_ref(&self) -> &[f64] {
        &self.q_ref
    }

    /// The command the hand applied on the last tick.
    pub fn q_cmd(&self) -> &[f64] {
        &self.q_applied
    }

    pub fn psi(&self) -> &[f64] {
        &self.psi
    }

    pub fn keypoints(&self) -> &Keypoints {
        &self.keypoints
    }

    /// This tick's operator keypoints, when its source gave keypoints (a
    /// glove, the scripted operator) and the session accepted them.
    pub fn glove_keypoints(&self) -> Option<&Keypoints> {
        match &self.intent.hand {
            Some(HandIntent::Keypoints(k)) if self.hand_valid => Some(k),
            _ => None,
        }
    }

    /// Scales the operator's hand to the reference hand the robot's scale
    /// was computed for, from an open-hand frame (between ticks; what a
    /// glove's operator does at the start, and the scripted operator's open
    /// hand in the simulated world). Returns the scale.
    pub fn calibrate_operator(&mut self, open: &Keypoints) -> Result<f64> {
        self.retargeter
            .calibrate_open_hand(open)
            .map_err(|r| anyhow::anyhow!("calibrating the operator's hand: {r:?}"))
    }

    /// Sets the operator scale (a recording's, for its replay).
    pub fn set_operator_scale(&mut self, scale: f64) -> Result<()> {
        self.retargeter
            .set_operator_scale(scale)
            .map_err(|_| anyhow::anyhow!("operator scale {scale} is not in [0.5, 2]"))
    }

    pub fn operator_scale(&self) -> f64 {
        self.retargeter.operator_scale()
    }

    /// The hand-pose latent's id (`retarget::latent::latent_id`).
    pub fn latent_id(&self) -> &str {
        self.latent.id()
    }

    /// Replaces the hand-pose latent (between ticks; an operator's own fit).
    /// Its ψ must have the session's dimension; a recording already running
    /// keeps the id it started with, so the swap is refused while recording.
    pub fn set_latent(&mut self, model: LatentModel) -> Result<()> {
        if self.recording.is_some() {
            bail!("stop the recording before changing the latent");
        }
        let dim = model.dim();
        if dim != self.psi.len() {
            bail!(
                "the latent {} has {dim} dimensions; the session's ψ has {}",
                model.id(),
                self.psi.len()
            );
        }
        self.latent = model;
        Ok(())
    }

    pub fn arm_state(&self) -> Option<&devices::ArmState> {
        self.arm.as_ref()
    }

    /// The newest wrist F/T sample.
    pub fn wrist(&self) -> Option<&devices::WrenchSample> {
        self.wrist.as_ref()
    }

    pub fn link_poses(&self) -> &LinkPoses {
        &self.poses
    }

    pub fn camera_frames(&self) -> &[Option<Arc<RgbdFrame>>] {
        &self.camera_frames
    }

    pub fn now_ns(&self) -> u64 {
        self.clock.now_ns()
    }

    pub fn device_names(&self) -> Vec<(&'static str, String)> {
        let mut v = Vec::new();
        self.io.source.device_names(&mut v);
        // The hand and the arm after the source's inputs, before a pedal.
        let at = v.iter().position(|(k, _)| *k == "pedal").unwrap_or(v.len());
        v.insert(at, ("arm", self.io.arm.name().to_owned()));
        v.insert(at, ("hand", self.guard.info().name.clone()));
        // A real wrist F/T (one with a driver) has a row of its own.
        if let Some(ft) = self
            .io
            .wrist_ft
            .as_ref()
            .filter(|f| f.fault_queue().is_some())
        {
            v.push(("wrist_ft", ft.name().to_owned()));
        }
        for c in &self.io.cameras {
            v.push(("camera", c.name().to_owned()));
        }
        v
    }

    /// Replaces the source of hand and arm intent (between ticks) and
    /// returns the one it replaces; the hand and the arm continue from
    /// where they are.
    pub fn set_source(&mut self, source: Box<dyn Source>) -> Box<dyn Source> {
        self.reanchor = true;
        self.q_ref.copy_from_slice(&self.state.q_rad);
        std::mem::replace(&mut self.io.source, source)
    }

    /// With `source` instead of the devices' teleoperation.
    pub fn with_source(mut self, source: Box<dyn Source>) -> Self {
        self.set_source(source);
        self
    }

    /// One tick now, then waits on the clock for the next one, draining
    /// the cameras every 10 ms of the wait (they run faster than a 20 Hz
    /// loop; each poll returns only the newest frame).
    pub fn step(&mut self) -> Result<()> {
        self.tick_once()?;
        self.service_cameras();
        self.wait_for_recorder();
        let period_ns = (1e9 / self.config.rate_hz).round() as u64;
        self.next_tick_ns += period_ns;
        let now = self.clock.now_ns();
        if self.clock.is_realtime() && now > self.next_tick_ns {
            // Late: count it and start the schedule again from now.
            self.stats.overruns += 1;
            self.next_tick_ns = now;
        }
        const SLICE_NS: u64 = 10_000_000;
        loop {
            let now = self.clock.now_ns();
            if now >= self.next_tick_ns {
                break;
            }
            if self.io.cameras.is_empty() {
                self.clock.wait_until(self.next_tick_ns);
                break;
            }
            self.clock.wait_until(self.next_tick_ns.min(now + SLICE_NS));
            self.service_cameras();
        }
        self.mark_queued();
        Ok(())
    }

    /// Runs ticks until the clock reaches `t_ns`.
    pub fn run_until(&mut self, t_ns: u64, mut progress: impl FnMut(u64)) -> Result<()> {
        while self.clock.now_ns() < t_ns {
            self.step()?;
            progress(self.clock.now_ns());
        }
        Ok(())
    }

    /// This tick's hand intent into q_ref (held while the e-stop is on);
    /// false when there was none or it was refused.
    fn set_q_ref(&mut self, stage: &mut impl FnMut(&mut SessionStats, Stage)) -> bool {
        self.psi_this_tick = false;
        let mut valid = false;
        let input = match &self.intent.hand {
            None => None,
            Some(HandIntent::Joints(q)) => {
                let q = q.as_slice();
                if q.len() != self.q_ref.len() {
                    self.stats.glove.faults += 1;
                    self.stats.glove.last_error = Some("wrong joint count");
                } else if !q.iter().all(|v| v.is_finite()) {
                    self.stats.glove.faults += 1;
                    self.stats.glove.last_error = Some("non-finite joint targets");
                } else {
                    valid = true;
                    if !self.safety.estop {
                        self.q_ref.copy_from_slice(q);
                    }
                }
                None
            }
            Some(HandIntent::Keypoints(k)) => {
                self.keypoints = *k;
                let mut decoded = false;
                if self.config.latent {
                    self.psi_this_tick = true;
                    decoded = self.latent.encode(k, &mut self.psi).is_ok()
                        && self.latent.decode(&self.psi, &mut self.decoded).is_ok();
                }
                Some(if decoded { &self.decoded } else { k })
            }
            Some(HandIntent::Latent(psi)) => {
                self.psi.copy_from_slice(psi);
                self.psi_this_tick = true;
                if psi.iter().all(|v| v.is_finite())
                    && self.latent.decode(psi, &mut self.decoded).is_ok()
                {
                    self.keypoints = self.decoded;
                    Some(&self.decoded)
                } else {
                    self.stats.glove.faults += 1;
                    self.stats.glove.last_error = Some("undecodable ψ");
                    None
                }
            }
        };
        stage(&mut self.stats, Stage::Latent);
        if let Some(input) = input {
            match self.retargeter.solve(input) {
                retarget::solver::Outcome::Solved(_) => {
                    valid = true;
                    if !self.safety.estop {
                        self.q_ref.copy_from_slice(self.retargeter.q());
                    }
                }
                retarget::solver::Outcome::Rejected(_) => self.stats.retarget_rejected += 1,
            }
        }
        stage(&mut self.stats, Stage::Retarget);
        valid
    }

    /// One control tick. Allocation-free; device errors are counted and
    /// shown (the last safe command is held), they do not stop the loop.
    pub fn tick_once(&mut self) -> Result<()> {
        let now = self.clock.now_ns();
        let watchdog_ns = (self.config.watchdog_ms * 1e6) as u64;
        let t0 = Instant::now();
        let mut lap = t0;
        let mut stage = |stats: &mut SessionStats, s: Stage| {
            let t = Instant::now();
            stats.stage_us[s as usize].push((t - lap).as_secs_f32() * 1e6);
            lap = t;
        };

        // ---- inputs
        if !self.driver_faults.is_empty() {
            self.driver_faults.drain(&mut self.stats);
        }
        self.wrist_new = false;
        if let Some(ft) = self.io.wrist_ft.as_mut() {
            self.stats.wrist_ft.check(now, watchdog_ns);
            match ft.poll() {
                Ok(Some(w)) => {
                    self.wrist = Some(w);
                    self.wrist_new = true;
                    self.stats.wrist_ft.sample(now);
                }
                Ok(None) => {}
                Err(_) => {
                    self.stats.wrist_ft.faults += 1;
                    self.stats.wrist_ft.last_error = Some("read error");
                }
            }
        }
        let cx = PollContext {
            now_ns: now,
            watchdog_ns,
            estop: self.safety.estop,
            clutch_key: self.clutch_key,
            reanchor: self.reanchor,
            arm: self.arm.as_ref(),
            contact: &self.tick.output().fingers,
            hand: &self.state,
            tau_nm: &self.tick.output().tau_nm,
            q_ref_rad: &self.q_ref,
            q_cmd_rad: &self.q_applied,
            wrist: self.wrist.as_ref(),
            cameras: &self.camera_frames,
        };
        let mut status = InputStatus {
            glove: &mut self.stats.glove,
            tracker: &mut self.stats.tracker,
            pedal: &mut self.stats.pedal,
        };
        if let Err(SourceFault(why)) = self.io.source.poll(&cx, &mut status, &mut self.intent) {
            self.stats.glove.faults += 1;
            self.stats.glove.last_error = Some(why);
            // Hold the hand (q_ref stays) and the arm: a failed source's last
            // target is not to be trusted.
            self.intent = Intent {
                arm: Some(ArmIntent::Hold),
                ..Intent::default()
            };
        }
        self.reanchor = false;
        self.safety.glove_timeout = self.intent.hand_timeout;
        self.safety.tracker_timeout = self.intent.arm_timeout;
        self.safety.clutch = self.intent.clutch;
        stage(&mut self.stats, Stage::Inputs);

        // ---- hand intent → (E → ψ →) D → R_h, or joint targets
        let hand_in = self.intent.hand.is_some().then(Instant::now);
        self.hand_valid = self.set_q_ref(&mut stage);
        // A timed-out glove leaves q_ref where it was: the last safe command.

        // ---- hand state → G_h → controller → hand
        self.safety.hand_fault = false;
        match self.guard.read(&mut self.state) {
            Ok(()) => self.stats.hand.sample(now),
            Err(_) => {
                self.stats.hand.faults += 1;
                self.stats.hand.last_error = Some("read error");
                self.safety.hand_fault = true;
            }
        }
        stage(&mut self.stats, Stage::HandRead);
        let dt_s = 1.0 / self.config.rate_hz;
        let command: &[f64] = if self.safety.estop || self.safety.hand_fault {
            if self.safety.estop {
                &self.safe_pose
            } else {
                &self.q_applied
            }
        } else {
            let stepped = match (self.config.torque, self.io.true_torque.as_mut()) {
                _ if self.position_only => {
                    self.tau_true.fill(0.0);
                    self.tick
                        .step_with_torque(&self.state.q_rad, &self.tau_true, &self.q_ref, dt_s)
                }
                (TorqueSource::Ideal, Some(f)) => {
                    f(&mut self.tau_true);
                    self.tick
                        .step_with_torque(&self.state.q_rad, &self.tau_true, &self.q_ref, dt_s)
                }
                _ => self.tick.step(
                    &self.state.q_rad,
                    &self.state.q_dot_rad_s,
                    &self.state.effort_proxy,
                    &self.q_ref,
                    dt_s,
                ),
            };
            stepped?
        };
        stage(&mut self.stats, Stage::Control);
        match self.guard.send(command) {
            Ok(applied) => self.q_applied.copy_from_slice(applied),
            Err(_) => {
                self.stats.hand.faults += 1;
                self.stats.hand.last_error = Some("send error");
                self.safety.hand_fault = true;
            }
        }
        self.stats.clamped_commands = self.guard.clamped_commands();
        stage(&mut self.stats, Stage::HandSend);
        if let Some(t) = hand_in {
            self.stats
                .glove_to_command_us
                .push(t.elapsed().as_secs_f32() * 1e6);
        }

        // ---- arm intent → arm
        if self.safety.estop {
            self.hold_arm();
        } else {
            match self.intent.arm {
                Some(ArmIntent::Hold) => self.hold_arm(),
                Some(ArmIntent::EePose(target)) if self.io.arm.command(&target).is_ok() => {
                    self.arm_holding = false;
                }
                _ => {}
            }
        }
        match self.io.arm.read() {
            Ok(a) => {
                self.arm = Some(a);
                self.stats.arm.sample(now);
            }
            Err(_) => {
                self.stats.arm.faults += 1;
                self.stats.arm.last_error = Some("read error");
            }
        }
        stage(&mut self.stats, Stage::Arm);

        // ---- record (queued, never waited for)
        self.hand
            .model
            .forward_unchecked(&self.state.q_rad, &mut self.poses);
        self.tips_in_root.clear();
        for f in &self.hand.fingers {
            let p = self.poses.root_from_link[f.tip_link]
                .transform_point(&Vector3::from(f.tip_in_link));
            self.tips_in_root.push(p);
        }
        self.record_tick(now);
        self.driver_faults.clear();
        self.last_tick_ns = now;
        stage(&mut self.stats, Stage::Record);
        self.stats.ticks += 1;
        let total = t0.elapsed();
        self.stats.tick_us.push(total.as_secs_f32() * 1e6);
        if self.clock.is_realtime() && total.as_secs_f64() > dt_s {
            self.stats.overruns += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
