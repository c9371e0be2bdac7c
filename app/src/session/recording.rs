//! The session's recording: starting an episode on a file or any sink,
//! queueing every stream of a tick (never waited for) to the recorder and
//! the live view, the cameras' frames between ticks, and the off-real-time
//! wait for the writer.

use std::io::{Seek, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use nalgebra::Isometry3;
use recorder::record::{ControlMode, Record};
use recorder::{EpisodeLayout, EpisodeMeta, EpisodeWriter, Recorder};

use super::Session;
use super::source::RecordContext;

/// Where an episode can be written: a file, or a test's failing disk.
pub trait EpisodeSink: Write + Seek + Send {}
impl<T: Write + Seek + Send> EpisodeSink for T {}

/// A recording in progress.
pub(super) struct ActiveRecording {
    recorder: Recorder,
    /// Records queued by the end of each of the last [`RECORDER_LAG_STEPS`]
    /// steps, oldest first (a headless step waits for the oldest).
    enqueued_by_step: [u64; RECORDER_LAG_STEPS],
}

/// Off real time, how many steps the writer may lag behind the session.
/// One step of lag kept the two in lock-step: the session waited for the
/// previous step's PNGs while the renderer sat idle. A few steps let the
/// rendering and the encoding overlap on the two cores, and still bound
/// what is queued (a few dozen records) and how late a write error is seen.
pub const RECORDER_LAG_STEPS: usize = 4;

/// The buffers the tick's records are built in (sized once, for the
/// recorder and the live view alike).
pub(super) struct RecordScratch {
    links: Vec<Isometry3<f64>>,
    /// Index into `links` of each model link (None for the root).
    slots: Vec<Option<usize>>,
    /// The phase last logged (a phase is logged when it changes).
    pub(super) last_phase: Option<&'static str>,
}

impl RecordScratch {
    pub(super) fn for_hand(hand: &retarget::Hand) -> Self {
        let slots = EpisodeLayout::link_slots(hand);
        let n_links = slots.iter().flatten().count();
        Self {
            links: vec![Isometry3::identity(); n_links],
            slots,
            last_phase: None,
        }
    }
}

impl Session {
    pub fn is_recording(&self) -> bool {
        self.recording.is_some()
    }

    pub fn recorder_stats(&self) -> Option<recorder::RecorderStats> {
        self.recording.as_ref().map(|r| r.recorder.stats())
    }

    pub fn recording_path(&self) -> Option<&std::path::Path> {
        self.recording.as_ref().map(|r| r.recorder.path())
    }

    /// Why the recorder of the current (or last) episode stopped writing (a
    /// full disk, a vanished file), from the tick after it did until the
    /// next recording starts. Nothing is logged after it.
    pub fn recording_fault(&self) -> Option<&str> {
        self.recording_fault.as_deref()
    }

    /// Off real time only: waits (up to `recorder_wait`) until the writer
    /// has dealt with every record queued [`RECORDER_LAG_STEPS`] steps ago
    /// and is at most half its queue behind, so it lags that many steps at
    /// most: nothing is dropped, and a write error is seen within those
    /// steps of simulated time.
    pub(super) fn wait_for_recorder(&mut self) {
        let (Some(limit), Some(rec)) = (self.config.recorder_wait, self.recording.as_ref()) else {
            return;
        };
        if self.clock.is_realtime() {
            return;
        }
        // Never more than half the queue behind, whatever the rate (a 500 Hz
        // step queues about as much as a 20 Hz one without its frames).
        let headroom = (self.config.recorder.queue_capacity / 2) as u64;
        let started = Instant::now();
        let mut polls = 0u32;
        while !rec.recorder.has_stopped() && started.elapsed() < limit {
            let s = rec.recorder.stats();
            if s.written + s.out_of_order >= rec.enqueued_by_step[0] && s.queued <= headroom {
                return;
            }
            polls += 1;
            if polls < 100 {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }

    /// Off real time: the records queued by the end of this step, which the
    /// step [`RECORDER_LAG_STEPS`] later waits for.
    pub(super) fn mark_queued(&mut self) {
        if !self.clock.is_realtime()
            && let Some(rec) = self.recording.as_mut()
        {
            rec.enqueued_by_step.rotate_left(1);
            rec.enqueued_by_step[RECORDER_LAG_STEPS - 1] = rec.recorder.stats().enqueued;
        }
    }

    /// Queues this tick's records, unless the writer has stopped (seen
    /// here once: its reason is kept for the operator).
    pub(super) fn record_tick(&mut self, now: u64) {
        if let Some(rec) = &self.recording
            && self.recording_fault.is_none()
            && rec.recorder.has_stopped()
        {
            // Once, when the writer stops: the reason for the operator.
            self.recording_fault = Some(
                rec.recorder
                    .stats()
                    .error
                    .unwrap_or_else(|| "the writer thread ended".into()),
            );
        }
        let to_recorder = self.recording.is_some() && self.recording_fault.is_none();
        if to_recorder || self.live_view.is_some() {
            self.log_tick(now, to_recorder);
        }
    }

    /// Builds the tick's records and queues each to the recorder (when
    /// `to_recorder`) and the live view (when there is one).
    fn log_tick(&mut self, now: u64, to_recorder: bool) {
        let recorder = self
            .recording
            .as_ref()
            .filter(|_| to_recorder)
            .map(|r| &r.recorder);
        let live = self.live_view.as_deref();
        let mut dropped = 0;
        let mut log = |record: Record| {
            if let Some(view) = live {
                view.log(record.clone());
            }
            if let Some(r) = recorder
                && !r.log(record)
            {
                dropped += 1;
            }
        };
        self.io.source.record(
            &RecordContext {
                now_ns: now,
                hand_valid: self.hand_valid,
                psi: self.psi_this_tick.then_some(&self.psi[..]),
            },
            &mut log,
        );
        log(Record::hand_joints(
            &self.state,
            &self.q_ref,
            &self.q_applied,
        ));
        let out = self.tick.output();
        log(Record::torque(now, out));
        log(Record::contact(now, out));
        let mode = if self.safety.estop {
            ControlMode::EStop
        } else if self.safety.glove_timeout || self.safety.hand_fault {
            ControlMode::Hold
        } else {
            ControlMode::Compliant
        };
        log(Record::controller(
            now,
            mode,
            self.tick.params().compliant.force_target_n,
            out,
        ));
        // Driver faults before the tick's own record: the channel's times
        // must not go backwards, so each is placed within this tick.
        for (slot, e) in self.driver_faults.take() {
            log(Record::DriverFault {
                t_ns: e.t_ns.clamp(self.last_tick_ns, now),
                slot: slot.name(),
                fault: e.fault,
            });
        }
        log(Record::Faults {
            t_ns: now,
            fault: out.fault,
            glove_timeout: self.safety.glove_timeout,
            tracker_timeout: self.safety.tracker_timeout,
        });
        log(Record::fingertips(now, &self.tips_in_root));
        if let Some(a) = &self.arm {
            log(Record::end_effector(a));
        }
        if self.wrist_new
            && let Some(w) = &self.wrist
        {
            log(Record::wrist_wrench(w));
        }
        let scratch = &mut self.scratch;
        for (i, slot) in scratch.slots.iter().enumerate() {
            if let (Some(k), Some(p)) = (slot, self.poses.root_from_link.get(i)) {
                scratch.links[*k] = p.to_isometry();
            }
        }
        log(Record::link_poses(now, &scratch.links));
        if let Some(pose_of) = self.io.object_pose.as_mut()
            && let Some(p) = pose_of()
        {
            log(Record::ObjectPose {
                t_ns: now,
                object_in_world: recorder::record::PoseRec::from_isometry(&p),
            });
        }
        if let Some(phase_of) = self.io.phase.as_mut()
            && let Some(phase) = phase_of()
            && scratch.last_phase != Some(phase)
        {
            log(Record::Phase { t_ns: now, phase });
            scratch.last_phase = Some(phase);
        }
        self.stats.recorder_dropped += dropped;
    }

    /// Drains the cameras (between ticks): the newest frame of each is kept
    /// for display and queued to the recorder.
    pub fn service_cameras(&mut self) {
        let now = self.clock.now_ns();
        for ((cam, slot), status) in self
            .io
            .cameras
            .iter_mut()
            .zip(self.camera_frames.iter_mut())
            .zip(self.stats.cameras.iter_mut())
        {
            status.check(now, 1_000_000_000);
            let polled = cam.poll();
            if polled.is_err() {
                status.faults += 1;
                status.last_error = Some("camera error");
            }
            if let Ok(Some(frame)) = polled {
                status.sample(now);
                let frame = Arc::new(frame);
                if let Some(rec) = &self.recording
                    && self.recording_fault.is_none()
                    && !rec.recorder.log(Record::Camera(frame.clone()))
                {
                    self.stats.recorder_dropped += 1;
                }
                if let Some(view) = &self.live_view {
                    view.log(Record::Camera(frame.clone()));
                }
                *slot = Some(frame);
            }
        }
    }

    /// Starts recording an episode into `path` (which must not exist).
    pub fn start_recording(&mut self, path: &std::path::Path, meta: EpisodeMeta) -> Result<()> {
        let (meta, layout) = self.episode_layout(meta)?;
        let recorder = Recorder::start(path, meta, layout, self.config.recorder.clone())
            .with_context(|| format!("starting the recording {}", path.display()))?;
        self.begin_recording(recorder);
        Ok(())
    }

    /// Starts recording an episode into `sink` (`path` names it in errors).
    pub fn start_recording_on(
        &mut self,
        sink: impl EpisodeSink + 'static,
        path: &std::path::Path,
        meta: EpisodeMeta,
    ) -> Result<()> {
        let (meta, layout) = self.episode_layout(meta)?;
        let config = &self.config.recorder;
        let recorder = EpisodeWriter::new(sink, path, meta, layout, config)
            .and_then(|w| Recorder::start_with(w, config.queue_capacity))
            .with_context(|| format!("starting the recording {}", path.display()))?;
        self.begin_recording(recorder);
        Ok(())
    }

    fn episode_layout(&self, mut meta: EpisodeMeta) -> Result<(EpisodeMeta, EpisodeLayout)> {
        if self.recording.is_some() {
            bail!("already recording");
        }
        let names: Vec<String> = self
            .io
            .cameras
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
        let cams: Vec<&str> = names.iter().map(String::as_str).collect();
        let layout = EpisodeLayout::for_hand(&self.hand, &cams, &self.calibration_id);
        meta.calibration_id = self.calibration_id.clone();
        meta.latent_id = self.latent.id().to_owned();
        meta.operator_scale = Some(self.retargeter.operator_scale());
        meta.start_ns = self.clock.now_ns();
        Ok((meta, layout))
    }

    fn begin_recording(&mut self, recorder: Recorder) {
        self.recording_fault = None;
        // The new episode gets the current phase at its first tick.
        self.scratch.last_phase = None;
        self.recording = Some(ActiveRecording {
            recorder,
            enqueued_by_step: [0; RECORDER_LAG_STEPS],
        });
    }

    /// Takes the recorder out of the loop; the caller finishes or discards
    /// it (on another thread when the loop must keep its rate).
    pub fn take_recording(&mut self) -> Option<Recorder> {
        self.recording.take().map(|r| r.recorder)
    }
}
