//! An episode opened for playback and annotation: the recording's streams
//! through the recorder's replay devices on a playhead, the torque / contact
//! / latent / arm streams read for the plots, and the annotations being
//! edited (outcome, phase segments, trim points), written back with
//! `recorder::annotate` without touching the recorded messages.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use devices::{Glove, Hand, HandState};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use recorder::replay::{PlaybackClock, Recording, ReplayGlove, ReplayHand};
use recorder::schema::{topic, v1};
use recorder::{Annotations, EpisodeMeta, EpisodeReader, Segment};
use retarget::LinkPoses;

use std::sync::Arc;

use devices::RgbdFrame;

use crate::gui::live::{FingerView, Snapshot};

/// A camera's recorded colour frames: (capture time, PNG bytes).
pub type PngFrames = Vec<(u64, Vec<u8>)>;

/// The end effector and its target, world frame.
pub type EePoses = (Isometry3<f64>, Isometry3<f64>);

/// A loaded episode.
pub struct Playback {
    pub path: PathBuf,
    pub meta: EpisodeMeta,
    pub hand: retarget::Hand,
    pub clock: PlaybackClock,
    hand_dev: ReplayHand,
    glove_dev: ReplayGlove,
    pub state: HandState,
    pub poses: LinkPoses,
    pub start_ns: u64,
    pub end_ns: u64,
    pub playing: bool,
    pub speed: f64,
    pub annotations: Annotations,
    /// A segment being marked: its start.
    pub segment_start_ns: Option<u64>,
    pub segment_label: String,
    pub tau: Vec<(u64, Vec<f64>)>,
    pub forces: Vec<(u64, Vec<f64>)>,
    pub latent: Vec<(u64, Vec<f64>)>,
    /// (end effector, its target) in the world.
    pub ee: Vec<(u64, EePoses)>,
    pub finger_names: Vec<String>,
    /// Per camera: its PNG colour frames, and the frame decoded at the
    /// playhead (index, frame).
    pub cameras: Vec<(String, PngFrames)>,
    decoded: Vec<Option<(usize, Arc<RgbdFrame>)>>,
    pub message: Option<String>,
}

impl std::fmt::Debug for Playback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Playback")
            .field("path", &self.path)
            .finish()
    }
}

fn pose(p: Option<&v1::Pose>) -> Isometry3<f64> {
    let Some(p) = p else {
        return Isometry3::identity();
    };
    let t = p.position_m.as_ref().map_or(Translation3::identity(), |v| {
        Translation3::new(v.x, v.y, v.z)
    });
    let r = p
        .orientation
        .as_ref()
        .map_or(UnitQuaternion::identity(), |q| {
            UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
        });
    Isometry3::from_parts(t, r)
}

/// The sample at or before `t` in a time-sorted series.
fn at<T>(series: &[(u64, T)], t: u64) -> Option<&T> {
    let i = series.partition_point(|(s, _)| *s <= t);
    series.get(i.checked_sub(1)?).map(|(_, v)| v)
}

impl Playback {
    pub fn open(path: &Path) -> Result<Self> {
        let mut reader =
            EpisodeReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        let meta = reader.meta()?;
        let recording = Recording::load(&mut reader)
            .with_context(|| format!("loading the streams of {}", path.display()))?;
        let hand = match retarget::bundled::find(&meta.hand) {
            Some(b) => b.load()?,
            None => bail!(
                "{} was recorded with {:?}, which is not a bundled hand; open it with that URDF loaded",
                path.display(),
                meta.hand
            ),
        };
        if hand.model.dof_count() != recording.hand.dof_count() {
            bail!(
                "{} has {} joints, the bundled {} has {}",
                path.display(),
                recording.hand.dof_count(),
                meta.hand,
                hand.model.dof_count()
            );
        }
        let tau = reader
            .read_topic::<v1::JointTorque>(topic::TORQUE)?
            .into_iter()
            .map(|(t, m)| (t, m.tau_nm))
            .collect();
        let contact = reader.read_topic::<v1::Contact>(topic::CONTACT)?;
        let finger_names = contact
            .first()
            .map(|(_, c)| c.fingers.iter().map(|f| f.finger.clone()).collect())
            .unwrap_or_default();
        let forces = contact
            .into_iter()
            .map(|(t, c)| {
                let v = c
                    .fingers
                    .iter()
                    .map(|f| {
                        f.force_in_root_n
                            .as_ref()
                            .map_or(0.0, |v| (v.x * v.x + v.y * v.y + v.z * v.z).sqrt())
                    })
                    .collect();
                (t, v)
            })
            .collect();
        let latent = reader
            .read_topic::<v1::Latent>(topic::LATENT)?
            .into_iter()
            .map(|(t, m)| (t, m.psi.iter().map(|&v| f64::from(v)).collect()))
            .collect();
        let ee = reader
            .read_topic::<v1::EndEffector>(topic::END_EFFECTOR)?
            .into_iter()
            .map(|(t, m)| {
                (
                    t,
                    (
                        pose(m.ee_in_world.as_ref()),
                        pose(m.target_in_world.as_ref()),
                    ),
                )
            })
            .collect::<Vec<_>>();
        let mut cameras = Vec::new();
        for name in reader.camera_names() {
            let frames = reader.camera_color_png(&name)?;
            cameras.push((name, frames));
        }
        let annotations = reader.annotations()?.unwrap_or(Annotations {
            outcome: meta.outcome,
            ..Default::default()
        });
        let clock = PlaybackClock::new(recording.start_ns);
        let n = hand.model.dof_count();
        let mut p = Self {
            path: path.to_path_buf(),
            hand_dev: recording.hand_device(&clock),
            glove_dev: recording.glove_device(&clock),
            state: HandState::zeros(n),
            poses: LinkPoses::new(&hand.model),
            start_ns: recording.start_ns,
            end_ns: recording.end_ns,
            playing: false,
            speed: 1.0,
            annotations,
            segment_start_ns: None,
            segment_label: "grasp".into(),
            tau,
            forces,
            latent,
            ee,
            finger_names,
            decoded: vec![None; cameras.len()],
            cameras,
            message: None,
            meta,
            hand,
            clock,
        };
        p.seek(p.start_ns);
        Ok(p)
    }

    pub fn now_ns(&self) -> u64 {
        self.clock.now()
    }

    /// Moves the playhead and reads the replay devices there.
    pub fn seek(&mut self, t_ns: u64) {
        self.clock
            .set(t_ns.clamp(self.start_ns, self.end_ns.max(self.start_ns)));
        self.refresh();
    }

    /// Decodes each camera's frame at the playhead (when it changed).
    fn decode_cameras(&mut self) {
        let t = self.clock.now();
        for ((name, frames), slot) in self.cameras.iter().zip(self.decoded.iter_mut()) {
            let Some(i) = frames.partition_point(|(s, _)| *s <= t).checked_sub(1) else {
                *slot = None;
                continue;
            };
            if slot.as_ref().is_some_and(|(k, _)| *k == i) {
                continue;
            }
            let (ts, png) = &frames[i];
            if let Ok((w, h, rgb)) = recorder::image::decode_png_rgb8(png) {
                *slot = Some((
                    i,
                    Arc::new(RgbdFrame {
                        t_ns: *ts,
                        camera: name.clone(),
                        intrinsics: devices::Intrinsics::from_fov(w, h, 1.2),
                        camera_in_world: Isometry3::identity(),
                        rgb,
                        depth_mm: Vec::new(),
                    }),
                ));
            }
        }
    }

    fn refresh(&mut self) {
        if self.hand_dev.read(&mut self.state).is_ok() {
            self.hand
                .model
                .forward_unchecked(&self.state.q_rad, &mut self.poses);
        }
        let _ = self.glove_dev.poll();
        self.decode_cameras();
    }

    /// Advances the playhead by `dt_s` of wall time when playing.
    pub fn advance(&mut self, dt_s: f64) {
        if !self.playing {
            return;
        }
        self.clock.advance(dt_s, self.speed);
        if self.clock.now() >= self.end_ns {
            self.clock.set(self.end_ns);
            self.playing = false;
        }
        self.refresh();
    }

    /// The live panels' view of the playhead.
    pub fn snapshot(&self, out: &mut Snapshot) {
        let t = self.now_ns();
        out.hand_name.clone_from(&self.meta.hand);
        out.t_s = (t - self.start_ns) as f64 * 1e-9;
        out.q_rad.clone_from(&self.state.q_rad);
        out.tau_nm = at(&self.tau, t).cloned().unwrap_or_default();
        out.psi = at(&self.latent, t).cloned().unwrap_or_default();
        out.fingers = at(&self.forces, t)
            .map(|v| {
                v.iter()
                    .zip(&self.finger_names)
                    .map(|(f, _)| FingerView {
                        force_n: *f,
                        ..Default::default()
                    })
                    .collect()
            })
            .unwrap_or_default();
        out.cameras = self
            .decoded
            .iter()
            .flatten()
            .map(|(_, f)| f.clone())
            .collect();
        let ee = at(&self.ee, t);
        out.root_in_world = ee.map(|(a, _)| *a);
        out.target_in_world = ee.map(|(_, b)| *b);
    }

    pub fn mark_segment(&mut self) {
        let t = self.now_ns();
        match self.segment_start_ns.take() {
            None => self.segment_start_ns = Some(t),
            Some(s) => {
                let (a, b) = if s <= t { (s, t) } else { (t, s) };
                self.annotations.segments.push(Segment {
                    label: self.segment_label.clone(),
                    start_ns: a,
                    end_ns: b,
                });
            }
        }
    }

    /// Writes the annotations back into the episode.
    pub fn save(&mut self) -> Result<()> {
        recorder::annotate::annotate(&self.path, &self.annotations)
            .with_context(|| format!("annotating {}", self.path.display()))?;
        self.message = Some(format!("saved annotations into {}", self.path.display()));
        Ok(())
    }
}
