//! Where the session's hand and arm intent comes from.
//!
//! The session polls one [`Source`] per tick, without blocking, into an
//! [`Intent`] it owns: hand intent as keypoints (→ E → ψ → D → R_h), as a
//! latent ψ (→ D → R_h) or as joint targets (R_h bypassed), and arm intent as
//! an end-effector pose target in the world or a hold. Every hand intent then
//! goes through the same compliant controller and joint-limit guard.
//!
//! Sources: [`Teleop`] (glove, tracker, pedal and the clutch relay; a
//! replayed recording is a `Teleop` over the recorder's replay devices, see
//! `gui::replay_input`) and [`Constant`] (a fixed intent every tick: a
//! policy's stand-in in tests and benches). A policy or a task machine
//! implements [`Source`] the same way (`crate::policy::rollout::PolicySource`).

use std::sync::Arc;

use control::tick::FingerState;
use devices::{
    ArmState, ClutchRelay, Glove, GloveSample, HandState, Pedal, PedalSample, RgbdFrame, Tracker,
    TrackerSample, WrenchSample,
};
use nalgebra::Isometry3;
use recorder::record::{MAX_DOF, Record};
use retarget::keypoints::Keypoints;
use retarget::latent::DEFAULT_DIM;

use super::stats::DeviceStatus;

/// Up to [`MAX_DOF`] joint targets, rad, inline (no allocation per tick).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointTargets {
    q_rad: [f64; MAX_DOF],
    len: usize,
}

impl JointTargets {
    /// `None` when there are more than [`MAX_DOF`] joints.
    pub fn from_slice(q_rad: &[f64]) -> Option<Self> {
        if q_rad.len() > MAX_DOF {
            return None;
        }
        let mut v = [0.0; MAX_DOF];
        v[..q_rad.len()].copy_from_slice(q_rad);
        Some(Self {
            q_rad: v,
            len: q_rad.len(),
        })
    }

    pub fn as_slice(&self) -> &[f64] {
        &self.q_rad[..self.len]
    }
}

/// What the hand should do.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(
    clippy::large_enum_variant,
    reason = "inline so that no tick allocates; one intent lives in the session's reused buffer"
)]
pub enum HandIntent {
    /// Hand keypoints in the wrist frame, m (a glove's frame).
    Keypoints(Keypoints),
    /// A latent ψ (a policy's output), decoded by D before R_h.
    Latent([f64; DEFAULT_DIM]),
    /// Joint targets in the hand's joint order, rad: R_h is bypassed.
    Joints(JointTargets),
}

/// What the arm should do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArmIntent {
    /// Move the end effector (the hand's root link) to this pose in the world.
    EePose(Isometry3<f64>),
    /// Stop where it is.
    Hold,
}

/// One tick's intent, refilled by every poll.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Intent {
    /// New hand intent; `None`: nothing new (q_ref is held).
    pub hand: Option<HandIntent>,
    /// New arm intent; `None`: nothing new (the arm keeps its target).
    pub arm: Option<ArmIntent>,
    /// The clutch as the source applied it (pedal or keyboard).
    pub clutch: bool,
    /// The hand input is silent past the watchdog (q_ref is held).
    pub hand_timeout: bool,
    /// The arm input is silent past the watchdog (the arm is held).
    pub arm_timeout: bool,
}

impl Intent {
    fn clear(&mut self) {
        *self = Self::default();
    }
}

/// What the session tells a source before it polls.
#[derive(Clone, Copy, Debug)]
pub struct PollContext<'a> {
    /// Session time, ns.
    pub now_ns: u64,
    /// An input silent for longer than this is timed out, ns.
    pub watchdog_ns: u64,
    pub estop: bool,
    /// The keyboard's clutch.
    pub clutch_key: bool,
    /// The arm target must continue from where the arm is (an e-stop was
    /// released since the last poll).
    pub reanchor: bool,
    /// The arm's state after the last tick.
    pub arm: Option<&'a ArmState>,
    /// Each finger's contact state (f in the root frame, c, ρ, ℓ) after the
    /// last tick, in the hand's finger order (what `/hand/contact` records).
    pub contact: &'a [FingerState],
    /// The hand's state as read on the last tick (q, q̇, effort proxy).
    pub hand: &'a HandState,
    /// The last tick's joint torque τ (G_h, or the simulator's truth),
    /// N·m, per independent dof; zeros under position control.
    pub tau_nm: &'a [f64],
    /// The last tick's q_ref (what the controller was asked for), rad.
    pub q_ref_rad: &'a [f64],
    /// The command the hand applied on the last tick, rad.
    pub q_cmd_rad: &'a [f64],
    /// The newest wrist F/T sample (None before the first one or without a
    /// sensor), in the hand's root frame.
    pub wrist: Option<&'a WrenchSample>,
    /// The newest frame of each camera, as drained between ticks (None
    /// before a camera's first frame). Cloning an `Arc` allocates nothing.
    pub cameras: &'a [Option<Arc<RgbdFrame>>],
}

#[cfg(test)]
impl<'a> PollContext<'a> {
    /// A context at `now_ns` with nothing to report (no arm, contact,
    /// wrist, cameras or joint vectors, no e-stop); tests fill in what
    /// their source reads.
    pub fn idle(now_ns: u64, hand: &'a HandState) -> Self {
        Self {
            now_ns,
            watchdog_ns: 100_000_000,
            estop: false,
            clutch_key: false,
            reanchor: false,
            arm: None,
            contact: &[],
            hand,
            tau_nm: &[],
            q_ref_rad: &[],
            q_cmd_rad: &[],
            wrist: None,
            cameras: &[],
        }
    }
}

/// The session's status rows of a source's inputs (shown in the GUI as the
/// glove, tracker and pedal).
#[derive(Debug)]
pub struct InputStatus<'a> {
    pub glove: &'a mut DeviceStatus,
    pub tracker: &'a mut DeviceStatus,
    pub pedal: &'a mut DeviceStatus,
}

/// What the session tells a source when it records a tick.
#[derive(Clone, Copy, Debug)]
pub struct RecordContext<'a> {
    pub now_ns: u64,
    /// The hand intent of this tick was accepted (retargeted, decoded or
    /// taken as joint targets).
    pub hand_valid: bool,
    /// The ψ of this tick (encoded from keypoints or given), when the
    /// session has one to record.
    pub psi: Option<&'a [f64]>,
}

/// A source that failed this tick: counted on the hand input's row, the
/// session holds its last hand command and holds the arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SourceFault(pub &'static str);

impl std::fmt::Display for SourceFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0)
    }
}

impl std::error::Error for SourceFault {}

/// Hand and arm intent for the session, polled once per tick.
pub trait Source: Send {
    /// Writes this tick's intent into `out` (cleared first) without
    /// blocking or allocating.
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault>;

    /// Logs this tick's input records (after the poll). The default logs
    /// the ψ when there is one.
    fn record(&self, cx: &RecordContext<'_>, log: &mut dyn FnMut(Record)) {
        if let Some(psi) = cx.psi {
            log(latent_record(cx.now_ns, psi));
        }
    }

    /// The devices behind the source, as (kind, name).
    fn device_names(&self, out: &mut Vec<(&'static str, String)>);
}

pub(crate) fn latent_record(t_ns: u64, psi: &[f64]) -> Record {
    let mut v = [0f32; recorder::record::LATENT_DIM];
    for (d, s) in v.iter_mut().zip(psi) {
        *d = *s as f32;
    }
    Record::Latent { t_ns, psi: v }
}

fn finite_keypoints(k: &Keypoints) -> bool {
    k.iter().all(|p| p.iter().all(|v| v.is_finite()))
}

fn finite_pose(p: &Isometry3<f64>) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

/// Teleoperation: the glove's keypoints, the tracker through the clutch
/// relay, the pedal's clutch. A glove or tracker that sends non-finite
/// values is refused and counted; one silent past the watchdog is timed out
/// (the session holds q_ref / the arm); the arm target continues from where
/// the arm is when the tracker returns or an e-stop is released.
pub struct Teleop {
    glove: Box<dyn Glove>,
    tracker: Box<dyn Tracker>,
    pedal: Option<Box<dyn Pedal>>,
    relay: ClutchRelay,
    clutch_pedal: bool,
    reanchor: bool,
    tracker_timeout: bool,
    // This tick's samples, for the recorder.
    glove_sample: Option<GloveSample>,
    tracker_sample: Option<TrackerSample>,
    pedal_sample: Option<PedalSample>,
}

impl std::fmt::Debug for Teleop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Teleop")
            .field("glove", &self.glove.name())
            .field("tracker", &self.tracker.name())
            .field("pedal", &self.pedal.as_ref().map(|p| p.name()))
            .finish()
    }
}

impl Teleop {
    pub fn new(
        glove: Box<dyn Glove>,
        tracker: Box<dyn Tracker>,
        pedal: Option<Box<dyn Pedal>>,
    ) -> Self {
        Self {
            glove,
            tracker,
            pedal,
            relay: ClutchRelay::new(),
            clutch_pedal: false,
            reanchor: false,
            tracker_timeout: false,
            glove_sample: None,
            tracker_sample: None,
            pedal_sample: None,
        }
    }
}

/// A device's poll as a sample the tick may use: a read error or a sample
/// that fails `valid` is counted as a fault on `status` (with `invalid` or
/// "read error" as the reason) and dropped; a good sample is counted.
fn screened<T, E>(
    polled: Result<Option<T>, E>,
    valid: impl FnOnce(&T) -> bool,
    invalid: &'static str,
    status: &mut DeviceStatus,
    now_ns: u64,
) -> Option<T> {
    let reason = match polled {
        Ok(Some(s)) if valid(&s) => {
            status.sample(now_ns);
            return Some(s);
        }
        Ok(Some(_)) => invalid,
        Ok(None) => return None,
        Err(_) => "read error",
    };
    status.faults += 1;
    status.last_error = Some(reason);
    None
}

impl Source for Teleop {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        out.clear();
        let now = cx.now_ns;
        self.glove_sample = screened(
            self.glove.poll(),
            |s| finite_keypoints(&s.keypoints_in_wrist),
            "non-finite keypoints",
            status.glove,
            now,
        );
        out.hand_timeout = status.glove.check(now, cx.watchdog_ns);
        self.tracker_sample = screened(
            self.tracker.poll(),
            |s| finite_pose(&s.wrist_in_tracker),
            "non-finite pose",
            status.tracker,
            now,
        );
        let tracker_was_out = self.tracker_timeout;
        self.tracker_timeout = status.tracker.check(now, cx.watchdog_ns);
        out.arm_timeout = self.tracker_timeout;
        self.pedal_sample = None;
        if let Some(p) = self.pedal.as_mut() {
            match p.poll() {
                Ok(Some(mut s)) => {
                    // A pedal is an event source: it is stamped when read
                    // (a USB pedal's clock is not the session's).
                    s.t_ns = now;
                    self.clutch_pedal = s.clutch;
                    status.pedal.sample(now);
                    self.pedal_sample = Some(s);
                }
                Ok(None) => {}
                Err(_) => {
                    status.pedal.faults += 1;
                    status.pedal.last_error = Some("read error");
                }
            }
            status.pedal.check(now, 1_000_000_000);
        }
        out.clutch = self.clutch_pedal || cx.clutch_key;
        out.hand = self
            .glove_sample
            .as_ref()
            .map(|s| HandIntent::Keypoints(s.keypoints_in_wrist));
        self.reanchor |= cx.reanchor;
        if cx.estop || self.tracker_timeout {
            out.arm = Some(ArmIntent::Hold);
            self.reanchor = true;
        } else if let Some(tr) = &self.tracker_sample {
            if (self.reanchor || tracker_was_out)
                && let Some(a) = cx.arm
            {
                // Back from a hold: continue from where the arm is.
                self.relay.anchor(&tr.wrist_in_tracker, &a.ee_in_world);
                self.reanchor = false;
            }
            let target = self.relay.update(&tr.wrist_in_tracker, out.clutch);
            out.arm = Some(ArmIntent::EePose(target));
        }
        Ok(())
    }

    fn record(&self, cx: &RecordContext<'_>, log: &mut dyn FnMut(Record)) {
        if let Some(g) = &self.glove_sample {
            log(Record::glove(g, cx.hand_valid));
            if let Some(psi) = cx.psi {
                log(latent_record(g.t_ns, psi));
            }
        }
        if let Some(t) = &self.tracker_sample {
            log(Record::tracker(t));
        }
        if let Some(p) = &self.pedal_sample {
            log(Record::pedal(p));
        }
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("glove", self.glove.name().to_owned()));
        out.push(("tracker", self.tracker.name().to_owned()));
        if let Some(p) = &self.pedal {
            out.push(("pedal", p.name().to_owned()));
        }
    }
}

/// The same hand and arm intent every tick: a policy's stand-in (tests,
/// benches), or a pose to hold.
#[derive(Clone, Debug, PartialEq)]
pub struct Constant {
    pub hand: Option<HandIntent>,
    pub arm: Option<ArmIntent>,
}

impl Constant {
    pub fn new(hand: Option<HandIntent>, arm: Option<ArmIntent>) -> Self {
        Self { hand, arm }
    }
}

impl Source for Constant {
    fn poll(
        &mut self,
        cx: &PollContext<'_>,
        status: &mut InputStatus<'_>,
        out: &mut Intent,
    ) -> Result<(), SourceFault> {
        out.clear();
        out.hand = self.hand;
        out.arm = self.arm;
        out.clutch = cx.clutch_key;
        if out.hand.is_some() {
            status.glove.sample(cx.now_ns);
        }
        if out.arm.is_some() {
            status.tracker.sample(cx.now_ns);
        }
        Ok(())
    }

    fn device_names(&self, out: &mut Vec<(&'static str, String)>) {
        out.push(("source", "constant intent".to_owned()));
    }
}
