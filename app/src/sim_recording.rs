//! Recording a simulated episode: every control tick of
//! `control::episode::run_episode_observed` becomes the records of one tick
//! (glove, tracker, pedal, latent ψ, hand joints, torque, contact,
//! fingertips, end effector, wrist wrench, controller, phase, faults, link
//! poses), handed to a [`Recorder`] without blocking.

use std::path::Path;

use anyhow::{Context, Result};
use control::episode::TickView;
use devices::ArmState;
use recorder::record::{ControlMode, Record};
use recorder::{EpisodeLayout, EpisodeMeta, Recorder, RecorderConfig};
use retarget::latent::LatentModel;

/// Identifier of the torque source in simulated episodes: the simulator's
/// true joint torque (an ideal calibration).
pub const SIM_TRUE_TORQUE: &str = "sim-true-torque";

/// Turns episode ticks into records.
pub struct SimRecording {
    pub recorder: Recorder,
    latent: LatentModel,
    psi: Vec<f64>,
    tips: Vec<nalgebra::Vector3<f64>>,
    links: Vec<nalgebra::Isometry3<f64>>,
    slots: Vec<Option<usize>>,
    force_target_n: f64,
    last_phase: Option<&'static str>,
}

impl std::fmt::Debug for SimRecording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimRecording")
            .field("path", &self.recorder.path())
            .finish()
    }
}

impl SimRecording {
    pub fn start(
        path: &Path,
        hand_name: &str,
        meta: EpisodeMeta,
        force_target_n: f64,
    ) -> Result<Self> {
        let hand = retarget::bundled::find(hand_name)
            .with_context(|| format!("no bundled hand {hand_name:?}"))?
            .load()?;
        let layout = EpisodeLayout::for_hand(&hand, &[], SIM_TRUE_TORQUE);
        let slots = EpisodeLayout::link_slots(&hand);
        let n_links = layout.links.len();
        let recorder = Recorder::start(path, meta, layout, RecorderConfig::default())
            .with_context(|| format!("starting the recording {}", path.display()))?;
        Ok(Self {
            recorder,
            latent: LatentModel::default_model()?,
            psi: vec![0.0; retarget::latent::DEFAULT_DIM],
            tips: Vec::with_capacity(5),
            links: vec![nalgebra::Isometry3::identity(); n_links],
            slots,
            force_target_n,
            last_phase: None,
        })
    }

    /// Queues the records of one tick; never blocks.
    pub fn on_tick(&mut self, v: &TickView<'_>) {
        let w = v.world;
        let r = &self.recorder;
        let ts = v.sampled_ns;
        r.log(Record::glove(
            &devices::GloveSample {
                t_ns: ts,
                keypoints_in_wrist: v.operator.keypoints,
            },
            v.glove_valid,
        ));
        r.log(Record::tracker(&devices::TrackerSample {
            t_ns: ts,
            wrist_in_tracker: v.operator.wrist_in_tracker,
        }));
        r.log(Record::pedal(&devices::PedalSample {
            t_ns: ts,
            clutch: v.operator.clutch,
        }));
        if self
            .latent
            .encode(&v.operator.keypoints, &mut self.psi)
            .is_ok()
        {
            let mut psi = [0f32; recorder::record::LATENT_DIM];
            for (d, s) in psi.iter_mut().zip(&self.psi) {
                *d = *s as f32;
            }
            r.log(Record::Latent { t_ns: ts, psi });
        }
        let t = v.t_ns;
        let state = devices::HandState {
            t_ns: t,
            q_rad: w.q_rad().to_vec(),
            q_dot_rad_s: w.q_dot_rad_s().to_vec(),
            effort_proxy: w.effort_proxy().to_vec(),
        };
        r.log(Record::hand_joints(&state, v.q_ref_rad, v.q_cmd_rad));
        match v.tick {
            Some(out) => {
                r.log(Record::torque(t, out));
                r.log(Record::contact(t, out));
                r.log(Record::controller(
                    t,
                    ControlMode::Compliant,
                    self.force_target_n,
                    out,
                ));
                r.log(Record::Faults {
                    t_ns: t,
                    fault: out.fault,
                    glove_timeout: false,
                    tracker_timeout: false,
                });
            }
            None => {
                r.log(Record::Torque {
                    t_ns: t,
                    tau_nm: recorder::record::Dofs::from_slice(w.true_torque_nm()),
                    tau_des_nm: recorder::record::Dofs::default(),
                });
                r.log(Record::Controller {
                    t_ns: t,
                    mode: ControlMode::Position,
                    force_target_n: 0.0,
                    retreat_rad: Default::default(),
                    integrator: Default::default(),
                });
            }
        }
        let root = w.root_in_world();
        let root_inv = root.inverse();
        self.tips.clear();
        for f in &w.hand().fingers {
            if let Some(p) = w.tip_in_world(f.name) {
                self.tips
                    .push((root_inv * nalgebra::Point3::from(p)).coords);
            }
        }
        r.log(Record::fingertips(t, &self.tips));
        let (lin, ang) = w.arm_velocity();
        r.log(Record::end_effector(&ArmState {
            t_ns: t,
            ee_in_world: root,
            linear_velocity_m_s: lin,
            angular_velocity_rad_s: ang,
            target_in_world: w.arm_target(),
        }));
        r.log(Record::wrist_wrench(&devices::WrenchSample {
            t_ns: t,
            wrench: w.wrist_wrench_raw(),
        }));
        let poses = &w.link_poses().root_from_link;
        for (i, slot) in self.slots.iter().enumerate() {
            if let (Some(k), Some(p)) = (slot, poses.get(i)) {
                self.links[*k] = p.to_isometry();
            }
        }
        r.log(Record::link_poses(t, &self.links));
        let phase = v.operator.phase.name();
        if self.last_phase != Some(phase) {
            r.log(Record::Phase { t_ns: ts, phase });
            self.last_phase = Some(phase);
        }
    }
}
