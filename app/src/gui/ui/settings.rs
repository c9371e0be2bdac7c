//! Settings: hand (bundled or a URDF file), task, object, seed, input source
//! and cameras (applied by restarting the world — no app restart); the force
//! target f_d and the controller gains live, inside the ranges the
//! controller validates; speed, pause, reset; the manual input's controls.

use devices::sim::{ObjectKind, TaskKind};
use egui::Ui;

use super::UiCommand;
use crate::gui::live::{InputKind, LiveCommand, Snapshot};
use crate::gui::rollout::{RolloutCommand, RolloutSettings};
use crate::gui::task::{TaskCommand, TaskSettings};
use crate::session::SessionCommand;
use crate::session::manual::POSES;
use crate::session::sim::SimTask;

/// The form being edited (applied with "apply").
#[derive(Clone, Debug, PartialEq)]
pub struct SettingsForm {
    pub task: SimTask,
    pub input: InputKind,
    pub replay_path: String,
    pub cameras: bool,
    /// The checkpoint field as typed (a policy input).
    pub policy_path: String,
    /// The rollout series a policy input starts.
    pub rollout: RolloutSettings,
    /// The task series a task input starts.
    pub task_run: TaskSettings,
}

impl SettingsForm {
    pub fn new(task: SimTask, cameras: bool) -> Self {
        Self {
            task,
            input: InputKind::Scripted,
            replay_path: String::new(),
            cameras,
            policy_path: String::new(),
            rollout: RolloutSettings::default(),
            task_run: TaskSettings::default(),
        }
    }
}

/// What the manual controls ask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ManualAction {
    Blend { pose: usize, weight: f64 },
    Nudge([f64; 3]),
    Yaw(f64),
}

pub fn show(ui: &mut Ui, snap: &Snapshot, form: &mut SettingsForm) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    egui::Grid::new("settings").num_columns(2).show(ui, |ui| {
        let l = ui.label("hand");
        egui::ComboBox::from_id_salt("hand")
            .selected_text(&form.task.hand)
            .show_ui(ui, |ui| {
                for b in retarget::bundled::HANDS {
                    ui.selectable_value(&mut form.task.hand, b.name.to_owned(), b.name)
                        .on_hover_text(b.description);
                }
            })
            .response
            .labelled_by(l.id);
        ui.end_row();
        let l = ui.label("or URDF file");
        let mut urdf = if form.task.hand.ends_with(".urdf") {
            form.task.hand.clone()
        } else {
            String::new()
        };
        if ui
            .add(egui::TextEdit::singleline(&mut urdf).hint_text("/path/to/hand.urdf"))
            .labelled_by(l.id)
            .changed()
            && !urdf.is_empty()
        {
            form.task.hand = urdf;
        }
        ui.end_row();
        let l = ui.label("task");
        egui::ComboBox::from_id_salt("task")
            .selected_text(form.task.task.name())
            .show_ui(ui, |ui| {
                for t in [TaskKind::PickPlace, TaskKind::Handover] {
                    ui.selectable_value(&mut form.task.task, t, t.name());
                }
            })
            .response
            .labelled_by(l.id);
        ui.end_row();
        let l = ui.label("object");
        egui::ComboBox::from_id_salt("object")
            .selected_text(form.task.object.name())
            .show_ui(ui, |ui| {
                for o in ObjectKind::ALL {
                    ui.selectable_value(&mut form.task.object, o, o.name());
                }
            })
            .response
            .labelled_by(l.id);
        ui.end_row();
        let l = ui.label("seed");
        ui.add(egui::DragValue::new(&mut form.task.seed))
            .labelled_by(l.id);
        ui.end_row();
        let l = ui.label("input");
        egui::ComboBox::from_id_salt("input")
            .selected_text(form.input.name())
            .show_ui(ui, |ui| {
                for k in InputKind::ALL {
                    ui.selectable_value(&mut form.input, k, k.name());
                }
            })
            .response
            .labelled_by(l.id);
        ui.end_row();
        if form.input == InputKind::Replay {
            let l = ui.label("recording");
            ui.add(egui::TextEdit::singleline(&mut form.replay_path).hint_text("episode.mcap"))
                .labelled_by(l.id);
            ui.end_row();
        }
        if form.input == InputKind::Policy {
            let l = ui.label("checkpoint");
            ui.add(
                egui::TextEdit::singleline(&mut form.policy_path).hint_text("policy.safetensors"),
            )
            .labelled_by(l.id);
            ui.end_row();
            let l = ui.label("rollouts");
            ui.add(egui::DragValue::new(&mut form.rollout.episodes).range(1..=1000))
                .labelled_by(l.id);
            ui.end_row();
            let l = ui.label("seconds each");
            ui.add(egui::DragValue::new(&mut form.rollout.seconds).range(1.0..=120.0))
                .labelled_by(l.id);
            ui.end_row();
            let l = ui.label("first scene seed");
            ui.add(egui::DragValue::new(&mut form.rollout.scene_seed))
                .labelled_by(l.id);
            ui.end_row();
            ui.label("");
            ui.checkbox(&mut form.rollout.cross_embodiment, "cross-embodiment")
                .on_hover_text("roll out on a hand the policy was not trained on");
            ui.end_row();
        } else {
            if form.input == InputKind::Task {
                super::task::settings_rows(ui, &mut form.task_run);
            }
            ui.label("cameras");
            ui.checkbox(&mut form.cameras, "scene + wrist RGB-D");
            ui.end_row();
        }
    });
    ui.horizontal(|ui| {
        if form.input == InputKind::Policy {
            if ui.button("start rollouts").clicked() {
                // On the form's hand and object.
                let settings = RolloutSettings {
                    policy: form.policy_path.trim().into(),
                    ..form.rollout.clone()
                };
                commands.push(UiCommand::Live(LiveCommand::Rollout(
                    RolloutCommand::Start {
                        settings,
                        task: Some(Box::new(form.task.clone())),
                    },
                )));
            }
        } else if form.input == InputKind::Task {
            if ui.button("start task").clicked() {
                commands.push(UiCommand::Live(LiveCommand::Task(TaskCommand::Start {
                    settings: form.task_run.clone(),
                    hand: form.task.hand.clone(),
                    cameras: form.cameras,
                })));
            }
        } else if ui.button("apply (restarts the world)").clicked() {
            commands.push(UiCommand::Live(LiveCommand::Restart {
                task: Box::new(form.task.clone()),
                input: form.input,
                replay: (form.input == InputKind::Replay && !form.replay_path.is_empty())
                    .then(|| form.replay_path.clone().into()),
                cameras: form.cameras,
            }));
        }
        if ui.button("reset task").clicked() {
            commands.push(UiCommand::Live(LiveCommand::Reset));
        }
        let label = if snap.paused { "resume" } else { "pause" };
        if ui.button(label).clicked() {
            commands.push(UiCommand::Live(LiveCommand::Pause(!snap.paused)));
        }
    });
    let mut speed = snap.speed;
    if ui
        .add(
            egui::Slider::new(&mut speed, 0.1..=4.0)
                .text("speed ×")
                .logarithmic(true),
        )
        .changed()
    {
        commands.push(UiCommand::Live(LiveCommand::Speed(speed)));
    }
    ui.horizontal(|ui| {
        ui.label(format!("operator hand × {:.3}", snap.operator_scale));
        if ui
            .button("scale to my hand")
            .on_hover_text(
                "hold the hand open, fingers straight and together, then press: the glove's \
                 frame scales your hand to the reference hand the robot is mapped to",
            )
            .clicked()
        {
            commands.push(UiCommand::Live(LiveCommand::Session(
                crate::session::SessionCommand::CalibrateOperator,
            )));
        }
    });
    ui.separator();
    ui.strong("compliant controller (live)");
    if let Some(p) = snap.params {
        let mut f = p.force_target_n;
        if ui
            .add(egui::Slider::new(&mut f, 0.0..=20.0).text("f_d N"))
            .changed()
        {
            commands.push(UiCommand::Live(LiveCommand::Session(
                SessionCommand::SetForceTarget(f),
            )));
        }
        let (mut kp, mut ki, mut kd) = (p.kp_rad_per_nm, p.ki_rad_per_nm_s, p.kd_rad_s_per_nm);
        let mut changed = false;
        changed |= ui
            .add(egui::Slider::new(&mut kp, 0.0..=0.05).text("K_p rad/N·m"))
            .changed();
        changed |= ui
            .add(
                egui::Slider::new(&mut ki, 1e-2..=5.0)
                    .logarithmic(true)
                    .text("K_i rad/(N·m·s)"),
            )
            .changed();
        changed |= ui
            .add(egui::Slider::new(&mut kd, 0.0..=5.0).text("K_d rad·s/N·m"))
            .changed();
        if changed {
            commands.push(UiCommand::Live(LiveCommand::Session(
                SessionCommand::SetGains {
                    kp_rad_per_nm: kp,
                    ki_rad_per_nm_s: ki,
                    kd_rad_s_per_nm: kd,
                },
            )));
        }
    }
    if let Some(m) = &snap.manual {
        ui.separator();
        ui.strong("manual input");
        ui.label("arrows / PgUp PgDn move the wrist, Q / E turn it, 1–4 pick a pose");
        let state = m.state();
        for (i, name) in POSES.iter().enumerate().skip(1) {
            let mut w = state.blend[i - 1];
            if ui
                .add(egui::Slider::new(&mut w, 0.0..=1.0).text(*name))
                .changed()
            {
                commands.push(UiCommand::Manual(ManualAction::Blend {
                    pose: i - 1,
                    weight: w,
                }));
            }
        }
        ui.horizontal(|ui| {
            for (label, d) in [
                ("−x", [-0.01, 0.0, 0.0]),
                ("+x", [0.01, 0.0, 0.0]),
                ("−y", [0.0, -0.01, 0.0]),
                ("+y", [0.0, 0.01, 0.0]),
                ("down", [0.0, 0.0, -0.01]),
                ("up", [0.0, 0.0, 0.01]),
            ] {
                if ui.button(label).clicked() {
                    commands.push(UiCommand::Manual(ManualAction::Nudge(d)));
                }
            }
        });
    }
    commands
}
