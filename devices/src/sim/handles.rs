//! Device handles onto the simulated world. Each implements its device trait
//! exactly as a real driver would; they share one [`SimWorld`] (and the
//! scripted operator, when there is one) behind a mutex.
//!
//! Sample rates: glove 60 Hz, tracker and pedal 100 Hz, wrist F/T 500 Hz,
//! load cell 1 kHz, hand state every physics step. A poll returns the newest
//! sample since the last poll, or `None` when no new one is due.

use std::sync::{Arc, Mutex, MutexGuard};

use nalgebra::Isometry3;

use super::operator::{OperatorSample, ScriptedOperator};
use super::world::SimWorld;
use crate::error::{DeviceError, Result};
use crate::traits::{Arm, Glove, Hand, LoadCell, Pedal, Tether, Tracker, WristFt};
use crate::types::{
    ArmState, GloveSample, HandInfo, HandState, PedalSample, TimeNs, TrackerSample, WrenchSample,
};

pub const GLOVE_RATE_HZ: f64 = 60.0;
pub const TRACKER_RATE_HZ: f64 = 100.0;
pub const FT_RATE_HZ: f64 = 500.0;
pub const LOAD_CELL_RATE_HZ: f64 = 1000.0;

/// The world, the operator and the scene automation (the person).
#[derive(Debug)]
pub struct SimShared {
    pub world: SimWorld,
    pub operator: Option<ScriptedOperator>,
    /// The object the operator's task is about (index of its first body).
    pub task_object: Option<usize>,
    person_started: bool,
    last_sample: Option<(u64, OperatorSample)>,
}

impl SimShared {
    /// The operator's output at the current world time, computed once per
    /// physics step however many devices ask.
    fn operator_sample(&mut self) -> Option<OperatorSample> {
        let step = self.world.time_ns();
        if let Some((s, sample)) = &self.last_sample
            && *s == step
        {
            return Some(sample.clone());
        }
        let t = self.world.time_s();
        let grip_n = self.task_object.map_or(0.0, |o| self.world.grip_force_n(o));
        let op = self.operator.as_mut()?;
        op.observe(t, grip_n);
        let sample = op.sample(t);
        self.last_sample = Some((step, sample.clone()));
        Some(sample)
    }

    fn automate(&mut self) {
        if self.person_started {
            return;
        }
        let (Some(op), Some(obj)) = (&self.operator, self.task_object) else {
            return;
        };
        if let Some(pull) = op.person_pull(self.world.time_s(), obj) {
            self.world.start_person_pull(pull);
            self.person_started = true;
        }
    }
}

/// The shared simulated world; hands out device handles.
#[derive(Clone, Debug)]
pub struct Sim {
    shared: Arc<Mutex<SimShared>>,
}

fn lock(shared: &Mutex<SimShared>) -> MutexGuard<'_, SimShared> {
    // A panic elsewhere while holding the lock leaves the world usable.
    shared
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Sim {
    pub fn new(
        world: SimWorld,
        operator: Option<ScriptedOperator>,
        task_object: Option<usize>,
    ) -> Self {
        Self {
            shared: Arc::new(Mutex::new(SimShared {
                world,
                operator,
                task_object,
                person_started: false,
                last_sample: None,
            })),
        }
    }

    /// Advances the world by `seconds` in physics steps.
    pub fn advance(&self, seconds: f64) {
        let mut s = lock(&self.shared);
        let n = (seconds / s.world.config().dt_s).round().max(0.0) as u64;
        for _ in 0..n {
            s.automate();
            s.world.step();
        }
    }

    /// Runs `f` on the world (ground truth, set-up, tests).
    pub fn with_world<R>(&self, f: impl FnOnce(&mut SimWorld) -> R) -> R {
        f(&mut lock(&self.shared).world)
    }

    /// Runs `f` on the world, the operator and the task object.
    pub fn with_shared<R>(&self, f: impl FnOnce(&mut SimShared) -> R) -> R {
        f(&mut lock(&self.shared))
    }

    /// Replaces the scripted operator (a new episode).
    pub fn set_operator(&self, operator: Option<ScriptedOperator>, task_object: Option<usize>) {
        let mut s = lock(&self.shared);
        s.operator = operator;
        s.task_object = task_object;
        s.person_started = false;
        s.last_sample = None;
    }

    pub fn time_ns(&self) -> TimeNs {
        lock(&self.shared).world.time_ns()
    }

    pub fn hand(&self) -> SimHand {
        let info = lock(&self.shared).world.info().clone();
        let n = info.dof_count();
        SimHand {
            shared: self.shared.clone(),
            info,
            applied: vec![0.0; n],
        }
    }

    pub fn glove(&self) -> SimGlove {
        SimGlove {
            shared: self.shared.clone(),
            gate: RateGate::new(GLOVE_RATE_HZ),
        }
    }

    pub fn tracker(&self) -> SimTracker {
        SimTracker {
            shared: self.shared.clone(),
            gate: RateGate::new(TRACKER_RATE_HZ),
        }
    }

    pub fn pedal(&self) -> SimPedal {
        SimPedal {
            shared: self.shared.clone(),
            gate: RateGate::new(TRACKER_RATE_HZ),
        }
    }

    pub fn wrist_ft(&self) -> SimWristFt {
        SimWristFt {
            shared: self.shared.clone(),
            gate: RateGate::new(FT_RATE_HZ),
        }
    }

    pub fn load_cell(&self) -> SimLoadCell {
        SimLoadCell {
            shared: self.shared.clone(),
            gate: RateGate::new(LOAD_CELL_RATE_HZ),
        }
    }

    pub fn arm(&self) -> SimArm {
        SimArm {
            shared: self.shared.clone(),
        }
    }

    /// The calibration rig's string (anchored `distance_m` behind the
    /// fingertip when attached).
    pub fn tether(&self, distance_m: f64) -> SimTether {
        SimTether {
            shared: self.shared.clone(),
            distance_m,
        }
    }
}

/// Emits at most one sample per period of a fixed rate.
#[derive(Clone, Copy, Debug)]
struct RateGate {
    period_ns: u64,
    last: Option<u64>,
}

impl RateGate {
    fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz).round() as u64,
            last: None,
        }
    }

    /// The capture time of the newest due sample, if not yet returned.
    fn due(&mut self, now_ns: TimeNs) -> Option<TimeNs> {
        let k = now_ns / self.period_ns;
        if self.last == Some(k) {
            return None;
        }
        self.last = Some(k);
        Some(k * self.period_ns)
    }
}

/// The simulated hand.
#[derive(Debug)]
pub struct SimHand {
    shared: Arc<Mutex<SimShared>>,
    info: HandInfo,
    applied: Vec<f64>,
}

impl Hand for SimHand {
    fn info(&self) -> &HandInfo {
        &self.info
    }

    fn read(&mut self, out: &mut HandState) -> Result<()> {
        let s = lock(&self.shared);
        let w = &s.world;
        let n = self.info.dof_count();
        if out.q_rad.len() != n {
            *out = HandState::zeros(n);
        }
        out.t_ns = w.time_ns();
        out.q_rad.copy_from_slice(w.q_rad());
        out.q_dot_rad_s.copy_from_slice(w.q_dot_rad_s());
        out.effort_proxy.copy_from_slice(w.effort_proxy());
        Ok(())
    }

    fn send(&mut self, q_cmd_rad: &[f64]) -> Result<&[f64]> {
        let mut s = lock(&self.shared);
        let applied = s.world.command_hand(q_cmd_rad)?;
        self.applied.copy_from_slice(applied);
        Ok(&self.applied)
    }
}

/// The scripted operator's glove.
#[derive(Debug)]
pub struct SimGlove {
    shared: Arc<Mutex<SimShared>>,
    gate: RateGate,
}

impl Glove for SimGlove {
    fn name(&self) -> &str {
        "sim glove (scripted operator)"
    }

    fn poll(&mut self) -> Result<Option<GloveSample>> {
        let mut s = lock(&self.shared);
        let Some(t_ns) = self.gate.due(s.world.time_ns()) else {
            return Ok(None);
        };
        Ok(s.operator_sample().map(|o| GloveSample {
            t_ns,
            keypoints_in_wrist: o.keypoints,
        }))
    }
}

/// The scripted operator's wrist tracker.
#[derive(Debug)]
pub struct SimTracker {
    shared: Arc<Mutex<SimShared>>,
    gate: RateGate,
}

impl Tracker for SimTracker {
    fn name(&self) -> &str {
        "sim tracker (scripted operator)"
    }

    fn poll(&mut self) -> Result<Option<TrackerSample>> {
        let mut s = lock(&self.shared);
        let Some(t_ns) = self.gate.due(s.world.time_ns()) else {
            return Ok(None);
        };
        Ok(s.operator_sample().map(|o| TrackerSample {
            t_ns,
            wrist_in_tracker: o.wrist_in_tracker,
        }))
    }
}

/// The scripted operator's clutch pedal.
#[derive(Debug)]
pub struct SimPedal {
    shared: Arc<Mutex<SimShared>>,
    gate: RateGate,
}

impl Pedal for SimPedal {
    fn name(&self) -> &str {
        "sim pedal (scripted operator)"
    }

    fn poll(&mut self) -> Result<Option<PedalSample>> {
        let mut s = lock(&self.shared);
        let Some(t_ns) = self.gate.due(s.world.time_ns()) else {
            return Ok(None);
        };
        Ok(s.operator_sample().map(|o| PedalSample {
            t_ns,
            clutch: o.clutch,
        }))
    }
}

/// The wrist force/torque sensor (hand root frame).
#[derive(Debug)]
pub struct SimWristFt {
    shared: Arc<Mutex<SimShared>>,
    gate: RateGate,
}

impl WristFt for SimWristFt {
    fn name(&self) -> &str {
        "sim wrist F/T"
    }

    fn poll(&mut self) -> Result<Option<WrenchSample>> {
        let mut s = lock(&self.shared);
        let Some(t_ns) = self.gate.due(s.world.time_ns()) else {
            return Ok(None);
        };
        Ok(Some(WrenchSample {
            t_ns,
            wrench: s.world.wrist_ft_reading(),
        }))
    }

    fn tare(&mut self) -> Result<()> {
        lock(&self.shared).world.tare_wrist_ft();
        Ok(())
    }
}

/// The calibration rig's load cell (world-aligned frame).
#[derive(Debug)]
pub struct SimLoadCell {
    shared: Arc<Mutex<SimShared>>,
    gate: RateGate,
}

impl LoadCell for SimLoadCell {
    fn name(&self) -> &str {
        "sim load cell"
    }

    fn poll(&mut self) -> Result<Option<WrenchSample>> {
        let mut s = lock(&self.shared);
        let Some(t_ns) = self.gate.due(s.world.time_ns()) else {
            return Ok(None);
        };
        if s.world.tether().is_none() {
            return Err(DeviceError::Unavailable {
                device: "sim load cell".into(),
                reason: "no string attached to the rig".into(),
            });
        }
        Ok(Some(WrenchSample {
            t_ns,
            wrench: s.world.load_cell_reading(),
        }))
    }
}

/// The kinematic arm carrying the hand.
#[derive(Debug)]
pub struct SimArm {
    shared: Arc<Mutex<SimShared>>,
}

impl Arm for SimArm {
    fn name(&self) -> &str {
        "sim arm"
    }

    fn command(&mut self, ee_target_in_world: &Isometry3<f64>) -> Result<()> {
        let t = ee_target_in_world;
        let finite = t.translation.vector.iter().all(|v| v.is_finite())
            && t.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(DeviceError::NotFinite {
                device: "sim arm".into(),
                what: "end-effector target",
            });
        }
        lock(&self.shared).world.command_arm(t);
        Ok(())
    }

    fn read(&mut self) -> Result<ArmState> {
        let s = lock(&self.shared);
        let w = &s.world;
        let (v, om) = w.arm_velocity();
        Ok(ArmState {
            t_ns: w.time_ns(),
            ee_in_world: w.root_in_world(),
            linear_velocity_m_s: v,
            angular_velocity_rad_s: om,
            target_in_world: w.arm_target(),
        })
    }

    fn hold(&mut self) -> Result<()> {
        lock(&self.shared).world.hold_arm();
        Ok(())
    }
}

/// The simulated calibration string to the load cell.
#[derive(Debug)]
pub struct SimTether {
    shared: Arc<Mutex<SimShared>>,
    distance_m: f64,
}

impl Tether for SimTether {
    fn name(&self) -> &str {
        "sim tether"
    }

    fn attach(&mut self, finger: retarget::FingerName, setup: &crate::TetherSetup) -> Result<()> {
        let mut s = lock(&self.shared);
        let t = s.world.tether_behind(finger, self.distance_m, setup)?;
        s.world.attach_tether(t)
    }

    fn detach(&mut self) -> Result<()> {
        lock(&self.shared).world.detach_tether();
        Ok(())
    }
}
