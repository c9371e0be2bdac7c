//! What the GUI draws of the live session: the snapshot the session thread
//! fills (after every tick, without waiting for the GUI) and the panels
//! read.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use control::params::CompliantParams;
use devices::RgbdFrame;
use devices::sim::ScenePart;
use nalgebra::Isometry3;

use super::{InputKind, Live};
use crate::gui::rollout::RolloutView;
use crate::gui::task::TaskView;
use crate::session::manual::ManualInput;
use crate::session::sim::SimTask;
use crate::session::stats::{DeviceStatus, Summary};
use crate::session::workflow::{RecState, Saved};
use crate::session::{SafetyState, Stage};

/// One row of the device table.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DeviceRow {
    pub kind: &'static str,
    pub name: String,
    pub status: DeviceStatus,
}

/// One finger's contact state for display.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FingerView {
    pub name: &'static str,
    pub force_in_root_n: [f64; 3],
    pub force_n: f64,
    pub c: f64,
    pub rho: f64,
    pub lateral: f64,
}

/// One history row for the plots.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HistoryRow {
    pub t_s: f64,
    pub tau_nm: Vec<f64>,
    pub q_ref_rad: Vec<f64>,
    pub q_cmd_rad: Vec<f64>,
    pub force_n: Vec<f64>,
    pub c: Vec<f64>,
    pub rho: Vec<f64>,
    pub lateral: Vec<f64>,
}

/// The recording panel's view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingView {
    pub state: Option<RecState>,
    pub quota_label: String,
    /// Successful episodes of this hand and task in the directory.
    pub successes: usize,
    pub out_dir: PathBuf,
    pub current: Option<PathBuf>,
    pub written: u64,
    pub dropped: u64,
    pub queued: u64,
    pub saved: Vec<Saved>,
    pub discarded: usize,
    pub reset_s: f64,
    pub quota: usize,
    pub finishing: usize,
    /// Why the writer of the current or last episode stopped (a full disk).
    pub fault: Option<String>,
}

/// Everything the GUI draws of the live session.
#[derive(Clone, Debug, Default)]
pub struct Snapshot {
    pub hand_name: String,
    pub task: SimTask,
    pub input: Option<InputKind>,
    pub paused: bool,
    pub speed: f64,
    pub t_s: f64,
    pub rate_hz: f64,
    pub dof_names: Vec<String>,
    pub q_rad: Vec<f64>,
    pub q_ref_rad: Vec<f64>,
    pub q_cmd_rad: Vec<f64>,
    pub tau_nm: Vec<f64>,
    pub tau_des_nm: Vec<f64>,
    pub fingers: Vec<FingerView>,
    pub psi: Vec<f64>,
    pub safety: SafetyState,
    pub root_in_world: Option<Isometry3<f64>>,
    pub target_in_world: Option<Isometry3<f64>>,
    /// The world's parts (table, objects) — not the hand, drawn from q.
    pub scene: Vec<ScenePart>,
    pub cameras: Vec<Arc<RgbdFrame>>,
    pub stages: Vec<(&'static str, Summary)>,
    pub tick: Option<Summary>,
    pub glove_to_command: Option<Summary>,
    pub overruns: u64,
    pub ticks: u64,
    pub retarget_rejected: u64,
    pub clamped_commands: u64,
    pub devices: Vec<DeviceRow>,
    pub recording: RecordingView,
    pub params: Option<CompliantParams>,
    pub calibration_id: String,
    /// The retargeter's operator-hand scale (1: not calibrated).
    pub operator_scale: f64,
    pub history: VecDeque<HistoryRow>,
    pub messages: Vec<String>,
    pub manual: Option<ManualInput>,
    /// The policy rollout series, when the input is a policy.
    pub rollout: Option<RolloutView>,
    /// The task series, when the input is a task.
    pub task_run: Option<TaskView>,
    /// The operator's latent fit.
    pub latent_fit: crate::gui::latent_fit::FitView,
    /// The rerun live view's status line (`--rerun`).
    pub live_view: Option<String>,
    /// What the 3-D view's title says of the task (playback: the
    /// episode's); None: the live task's label.
    pub scene_label: Option<String>,
}

impl Live {
    /// Copies the state into the shared snapshot without waiting for it.
    pub fn publish_into(&mut self, shared: &Mutex<Snapshot>, full: bool) {
        let Ok(mut g) = shared.try_lock() else {
            return;
        };
        self.fill(&mut g, full);
    }

    /// Fills a snapshot (the GUI's and the tests').
    pub fn fill(&mut self, g: &mut Snapshot, full: bool) {
        let s = &self.session;
        let out = s.output();
        let hand = s.hand();
        g.hand_name.clone_from(&self.setup.hand_name);
        g.task.clone_from(&self.setup.task);
        g.input = Some(self.input);
        g.paused = self.paused;
        g.speed = self.speed;
        g.t_s = s.now_ns() as f64 * 1e-9;
        g.rate_hz = s.config().rate_hz;
        g.live_view = s.live_view_status().or_else(|| {
            self.live_view_error
                .clone()
                .map(|e| format!("rerun off: {e}"))
        });
        if g.dof_names.len() != hand.model.dofs.len() {
            g.dof_names = hand.model.dofs.iter().map(|d| d.name.clone()).collect();
        }
        g.q_rad.clone_from(&s.hand_state().q_rad);
        g.q_ref_rad.clone_from(&out.q_ref_rad);
        g.q_cmd_rad.clear();
        g.q_cmd_rad.extend_from_slice(s.q_cmd());
        g.tau_nm.clone_from(&out.tau_nm);
        g.tau_des_nm.clone_from(&out.tau_des_nm);
        g.fingers.clear();
        for f in &out.fingers {
            let v = f.tip.force_n;
            g.fingers.push(FingerView {
                name: f.name.map_or("?", |n| n.as_str()),
                force_in_root_n: [v.x, v.y, v.z],
                force_n: v.norm(),
                c: f.descriptors.c,
                rho: f.descriptors.rho,
                lateral: f.descriptors.lateral,
            });
        }
        g.psi.clear();
        g.psi.extend_from_slice(s.psi());
        g.safety = s.safety();
        g.root_in_world = s.arm_state().map(|a| a.ee_in_world);
        g.target_in_world = s.arm_state().map(|a| a.target_in_world);
        let mut scene = devices::sim::Scene::default();
        if let Some(lab) = self.real_lab() {
            // No world truth on a real lab: the hand alone, the lab named.
            g.scene_label = Some(format!("lab {} (no world truth)", lab.name));
        } else {
            // The hand's own parts come last in the scene; the GUI draws the
            // hand from q, so keep the table and the objects.
            self.setup.sim.with_world(|w| {
                w.scene(&mut scene);
                let n_hand = w.hand_part_count();
                scene
                    .parts
                    .truncate(scene.parts.len().saturating_sub(n_hand));
            });
        }
        g.scene = scene.parts;
        g.cameras.clear();
        g.cameras
            .extend(s.camera_frames().iter().flatten().cloned());
        let st = s.stats();
        g.ticks = st.ticks;
        g.overruns = st.overruns;
        g.retarget_rejected = st.retarget_rejected;
        g.clamped_commands = st.clamped_commands;
        if full || g.stages.is_empty() {
            g.stages = Stage::ALL
                .iter()
                .filter_map(|&k| st.stage_us[k as usize].summary().map(|x| (k.name(), x)))
                .collect();
            g.tick = st.tick_us.summary();
            g.glove_to_command = st.glove_to_command_us.summary();
        }
        let names = s.device_names();
        g.devices.clear();
        let mut cam_i = 0;
        for (kind, name) in names {
            let status = match kind {
                "glove" => st.glove,
                "tracker" => st.tracker,
                "pedal" => st.pedal,
                "hand" => st.hand,
                "arm" => st.arm,
                "wrist_ft" => st.wrist_ft,
                "camera" => {
                    st.cameras
                        .get(cam_i)
                        .cloned()
                        .map_or_else(DeviceStatus::default, |c| {
                            cam_i += 1;
                            c
                        })
                }
                _ => DeviceStatus::default(),
            };
            g.devices.push(DeviceRow { kind, name, status });
        }
        let rs = s.recorder_stats();
        g.recording = RecordingView {
            state: Some(self.workflow.state),
            quota_label: self.workflow.quota_label(),
            successes: self.workflow.successes,
            out_dir: self.workflow.out_dir.clone(),
            current: s.recording_path().map(|p| p.to_path_buf()),
            written: rs.as_ref().map_or(0, |r| r.written),
            dropped: rs.as_ref().map_or(0, |r| r.dropped()) + st.recorder_dropped,
            queued: rs.as_ref().map_or(0, |r| r.queued),
            saved: self.workflow.saved.clone(),
            discarded: self.workflow.discarded,
            reset_s: self.workflow.reset_s,
            quota: self.workflow.quota,
            finishing: self.finishing.len(),
            fault: s.recording_fault().map(str::to_owned),
        };
        g.params = Some(s.compliant_params());
        g.operator_scale = s.operator_scale();
        g.calibration_id.clear();
        g.calibration_id.push_str(s.calibration_id());
        g.history.clone_from(&self.history);
        g.messages.clone_from(&self.messages);
        g.manual.clone_from(&self.manual);
        g.rollout = self.rollout.as_ref().map(|r| r.view(&self.session));
        g.task_run = self.task_run.as_ref().map(|t| t.view(&self.session));
        g.latent_fit = self.latent_fit.view(&self.session);
    }
}
