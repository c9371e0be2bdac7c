//! Replay devices: a recording played back through the same traits as the
//! live devices (`Glove`, `Tracker`, `Pedal`, `Hand`), driven by a shared
//! [`PlaybackClock`] the player moves (play at any speed, pause, scrub).
//!
//! Each `poll` returns the newest recorded sample at or before the clock
//! that it has not returned yet — exactly what a live device does at its
//! rate. Scrubbing backwards returns the sample at the new position.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use devices::{DeviceError, GloveSample, HandInfo, HandState, PedalSample, TrackerSample};
use nalgebra::Vector3;

use crate::error::{RecorderError, Result};
use crate::reader::EpisodeReader;
use crate::schema::{topic, v1};

/// The playhead, in session-clock ns (the recording's log times).
#[derive(Clone, Debug, Default)]
pub struct PlaybackClock(Arc<AtomicU64>);

impl PlaybackClock {
    pub fn new(t_ns: u64) -> Self {
        Self(Arc::new(AtomicU64::new(t_ns)))
    }
    pub fn set(&self, t_ns: u64) {
        self.0.store(t_ns, Ordering::Relaxed);
    }
    pub fn now(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
    /// Moves the playhead by `dt_s × speed` (negative to rewind).
    pub fn advance(&self, dt_s: f64, speed: f64) {
        let delta = dt_s * speed * 1e9;
        let t = (self.now() as f64 + delta).max(0.0);
        self.set(t as u64);
    }
}

/// One recorded hand frame: state and the command that was sent.
#[derive(Clone, Debug, PartialEq)]
pub struct HandFrame {
    pub state: HandState,
    pub q_ref_rad: Vec<f64>,
    pub q_cmd_rad: Vec<f64>,
}

/// The device streams of a recording, loaded into memory.
#[derive(Clone, Debug)]
pub struct Recording {
    pub hand: HandInfo,
    pub glove: Arc<[GloveSample]>,
    pub tracker: Arc<[TrackerSample]>,
    pub pedal: Arc<[PedalSample]>,
    pub hand_frames: Arc<[HandFrame]>,
    pub start_ns: u64,
    pub end_ns: u64,
}

fn vec3(v: Option<v1::Vec3>) -> Vector3<f64> {
    v.map(|v| Vector3::new(v.x, v.y, v.z))
        .unwrap_or_else(Vector3::zeros)
}

fn isometry(p: Option<v1::Pose>) -> nalgebra::Isometry3<f64> {
    let p = p.unwrap_or_default();
    let t = vec3(p.position_m);
    let q = p.orientation.unwrap_or(v1::Quat {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    });
    nalgebra::Isometry3::from_parts(
        t.into(),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

impl Recording {
    /// Loads the glove, tracker, pedal and hand streams. The hand stream
    /// must be there and match the recorded hand's joints.
    pub fn load(reader: &mut EpisodeReader) -> Result<Self> {
        let hand = reader.hand()?.info;
        let n = hand.dof_count();
        let path = reader.path().to_path_buf();
        let bad = |reason: String| RecorderError::Format {
            path: path.clone(),
            reason,
        };
        let glove: Vec<GloveSample> = reader
            .read_topic::<v1::GloveKeypoints>(topic::GLOVE)?
            .into_iter()
            .map(|(t, m)| {
                if m.keypoints_m.len() != 63 {
                    return Err(bad(format!(
                        "glove frame at {t} ns has {} values, not 63",
                        m.keypoints_m.len()
                    )));
                }
                Ok(GloveSample {
                    t_ns: t,
                    keypoints_in_wrist: std::array::from_fn(|k| {
                        Vector3::new(
                            m.keypoints_m[3 * k],
                            m.keypoints_m[3 * k + 1],
                            m.keypoints_m[3 * k + 2],
                        )
                    }),
                })
            })
            .collect::<Result<_>>()?;
        let tracker = reader
            .read_topic::<v1::TrackerPose>(topic::TRACKER)?
            .into_iter()
            .map(|(t, m)| TrackerSample {
                t_ns: t,
                wrist_in_tracker: isometry(m.wrist_in_tracker),
            })
            .collect::<Vec<_>>();
        let pedal = reader
            .read_topic::<v1::Pedal>(topic::PEDAL)?
            .into_iter()
            .map(|(t, m)| PedalSample {
                t_ns: t,
                clutch: m.clutch,
            })
            .collect::<Vec<_>>();
        let hand_frames = reader
            .read_topic::<v1::HandJointState>(topic::HAND_JOINTS)?
            .into_iter()
            .map(|(t, m)| {
                for (what, v) in [
                    ("q", &m.q_rad),
                    ("q̇", &m.q_dot_rad_s),
                    ("τ̃", &m.effort_proxy),
                ] {
                    if v.len() != n {
                        return Err(bad(format!(
                            "hand {what} at {t} ns has {} values for {n} joints",
                            v.len()
                        )));
                    }
                }
                let cmd = if m.q_cmd_rad.len() == n {
                    m.q_cmd_rad
                } else {
                    m.q_rad.clone()
                };
                Ok(HandFrame {
                    state: HandState {
                        t_ns: t,
                        q_rad: m.q_rad,
                        q_dot_rad_s: m.q_dot_rad_s,
                        effort_proxy: m.effort_proxy,
                    },
                    q_ref_rad: m.q_ref_rad,
                    q_cmd_rad: cmd,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        if hand_frames.is_empty() {
            return Err(bad("no hand joint states: nothing to replay".into()));
        }
        let meta = reader.meta()?;
        let end_ns = meta.end_ns.unwrap_or_else(|| {
            [
                glove.last().map(|s| s.t_ns),
                hand_frames.last().map(|h| h.state.t_ns),
            ]
            .into_iter()
            .flatten()
            .max()
            .unwrap_or(meta.start_ns)
        });
        Ok(Self {
            hand,
            glove: glove.into(),
            tracker: tracker.into(),
            pedal: pedal.into(),
            hand_frames: hand_frames.into(),
            start_ns: meta.start_ns,
            end_ns,
        })
    }

    pub fn glove_device(&self, clock: &PlaybackClock) -> ReplayGlove {
        ReplayGlove(Cursor::new(self.glove.clone(), clock.clone(), |s| s.t_ns))
    }
    pub fn tracker_device(&self, clock: &PlaybackClock) -> ReplayTracker {
        ReplayTracker(Cursor::new(self.tracker.clone(), clock.clone(), |s| s.t_ns))
    }
    pub fn pedal_device(&self, clock: &PlaybackClock) -> ReplayPedal {
        ReplayPedal(Cursor::new(self.pedal.clone(), clock.clone(), |s| s.t_ns))
    }
    pub fn hand_device(&self, clock: &PlaybackClock) -> ReplayHand {
        ReplayHand {
            info: self.hand.clone(),
            cursor: Cursor::new(self.hand_frames.clone(), clock.clone(), |f| f.state.t_ns),
            applied: vec![0.0; self.hand.dof_count()],
        }
    }
}

/// The newest not-yet-returned sample at or before the clock.
struct Cursor<T> {
    samples: Arc<[T]>,
    clock: PlaybackClock,
    time: fn(&T) -> u64,
    last: Option<usize>,
}

impl<T> std::fmt::Debug for Cursor<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cursor")
            .field("samples", &self.samples.len())
            .field("last", &self.last)
            .finish()
    }
}

impl<T> Cursor<T> {
    fn new(samples: Arc<[T]>, clock: PlaybackClock, time: fn(&T) -> u64) -> Self {
        Self {
            samples,
            clock,
            time,
            last: None,
        }
    }

    /// Index of the newest sample at or before the clock.
    fn at_clock(&self) -> Option<usize> {
        let now = self.clock.now();
        let time = self.time;
        self.samples
            .partition_point(|s| time(s) <= now)
            .checked_sub(1)
    }

    fn poll(&mut self) -> Option<&T> {
        let i = self.at_clock()?;
        if self.last == Some(i) {
            return None;
        }
        self.last = Some(i);
        self.samples.get(i)
    }
}

/// A recorded glove.
#[derive(Debug)]
pub struct ReplayGlove(Cursor<GloveSample>);

impl devices::Glove for ReplayGlove {
    fn name(&self) -> &str {
        "replayed glove"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        Ok(self.0.poll().cloned())
    }
}

/// A recorded wrist tracker.
#[derive(Debug)]
pub struct ReplayTracker(Cursor<TrackerSample>);

impl devices::Tracker for ReplayTracker {
    fn name(&self) -> &str {
        "replayed tracker"
    }
    fn poll(&mut self) -> devices::Result<Option<TrackerSample>> {
        Ok(self.0.poll().copied())
    }
}

/// A recorded pedal.
#[derive(Debug)]
pub struct ReplayPedal(Cursor<PedalSample>);

impl devices::Pedal for ReplayPedal {
    fn name(&self) -> &str {
        "replayed pedal"
    }
    fn poll(&mut self) -> devices::Result<Option<PedalSample>> {
        Ok(self.0.poll().copied())
    }
}

/// A recorded hand. `read` reports the recorded state at the playhead;
/// a recording cannot be commanded, so `send` checks the command like a
/// live hand and returns what the recorded hand was commanded then.
#[derive(Debug)]
pub struct ReplayHand {
    info: HandInfo,
    cursor: Cursor<HandFrame>,
    applied: Vec<f64>,
}

impl ReplayHand {
    /// The recorded frame at the playhead (before the first: the first).
    pub fn frame(&self) -> &HandFrame {
        let i = self.cursor.at_clock().unwrap_or(0);
        &self.cursor.samples[i.min(self.cursor.samples.len() - 1)]
    }
}

impl devices::Hand for ReplayHand {
    fn info(&self) -> &HandInfo {
        &self.info
    }

    fn read(&mut self, out: &mut HandState) -> devices::Result<()> {
        let f = &self.frame().state;
        out.t_ns = f.t_ns;
        // Reuses the caller's buffers: no allocation once they are sized.
        for (dst, src) in [
            (&mut out.q_rad, &f.q_rad),
            (&mut out.q_dot_rad_s, &f.q_dot_rad_s),
            (&mut out.effort_proxy, &f.effort_proxy),
        ] {
            dst.clear();
            dst.extend_from_slice(src);
        }
        Ok(())
    }

    fn send(&mut self, q_cmd_rad: &[f64]) -> devices::Result<&[f64]> {
        let n = self.info.dof_count();
        if q_cmd_rad.len() != n {
            return Err(DeviceError::Dimension {
                device: "replayed hand".into(),
                what: "q_cmd",
                expected: n,
                got: q_cmd_rad.len(),
            });
        }
        if q_cmd_rad.iter().any(|v| !v.is_finite()) {
            return Err(DeviceError::NotFinite {
                device: "replayed hand".into(),
                what: "q_cmd",
            });
        }
        let i = self.cursor.at_clock().unwrap_or(0);
        self.applied
            .copy_from_slice(&self.cursor.samples[i.min(self.cursor.samples.len() - 1)].q_cmd_rad);
        Ok(&self.applied)
    }
}
