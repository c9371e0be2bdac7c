//! Panels: each draws from read-only state (a scene or a snapshot) and
//! returns [`UiCommand`]s; none of them calls a device.

pub mod cameras;
pub mod hand_panel;
pub mod hand_view;
pub mod latent;
pub mod latent_fit;
pub mod playback;
pub mod plots;
pub mod recording;
pub mod rollout;
pub mod scene_view;
pub mod settings;
pub mod status;
pub mod task;

use crate::gui::live::LiveCommand;

/// What a panel asks the app to do.
#[derive(Clone, Debug)]
pub enum UiCommand {
    // The hand model inspector.
    SelectHand(String),
    SetJoint { dof: usize, angle_rad: f64 },
    Curl(f64),
    ResetPose,
    // The live session.
    Live(LiveCommand),
    Manual(settings::ManualAction),
    SelectFinger(usize),
    // Playback.
    Playback(playback::PlaybackCommand),
}

/// The row under a series' header (rollouts, tasks): stop the series (or
/// "series over"), pause / resume, one tick.
pub(crate) fn series_controls(
    ui: &mut egui::Ui,
    finished: bool,
    stop: (&str, LiveCommand),
    paused: bool,
    commands: &mut Vec<UiCommand>,
) {
    ui.horizontal(|ui| {
        let (stop_label, stop_command) = stop;
        if finished {
            ui.label("series over");
        } else if ui.button(stop_label).clicked() {
            commands.push(UiCommand::Live(stop_command));
        }
        let label = if paused { "resume" } else { "pause" };
        if ui.button(label).clicked() {
            commands.push(UiCommand::Live(LiveCommand::Pause(!paused)));
        }
        if ui
            .button("step")
            .on_hover_text("pause and run one tick")
            .clicked()
        {
            commands.push(UiCommand::Live(LiveCommand::StepOnce));
        }
    });
}
