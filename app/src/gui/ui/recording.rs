//! The recording panel: the quota with progress, start / save (success,
//! failure, unlabelled) / discard-and-redo, the reset period, what the
//! recorder wrote and dropped, and this session's episodes.

use egui::{Color32, RichText, Ui};
use recorder::Outcome;

use super::UiCommand;
use crate::gui::live::{LiveCommand, Snapshot};
use crate::session::workflow::{RecCommand, RecState};

pub fn show(ui: &mut Ui, snap: &Snapshot) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    let r = &snap.recording;
    let mut send = |c: RecCommand| commands.push(UiCommand::Live(LiveCommand::Record(c)));
    ui.strong(&r.quota_label);
    let done = r.successes as f32;
    let quota = r.quota.max(1) as f32;
    ui.add(egui::ProgressBar::new((done / quota.max(1.0)).min(1.0)).show_percentage());
    ui.label(format!("into {}", r.out_dir.display()));
    if let Some(fault) = &r.fault {
        ui.colored_label(
            Color32::from_rgb(240, 90, 90),
            format!("recording stopped: {fault}"),
        );
    }
    match r.state {
        Some(RecState::Recording { started_ns }) => {
            let secs = snap.t_s - started_ns as f64 * 1e-9;
            ui.colored_label(
                Color32::from_rgb(240, 90, 90),
                RichText::new(format!("REC {secs:.1} s")).strong(),
            );
            if let Some(p) = &r.current {
                ui.label(
                    p.file_name()
                        .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                );
            }
            ui.label(format!(
                "{} written · {} queued · {} dropped",
                r.written, r.queued, r.dropped
            ));
            ui.horizontal(|ui| {
                if ui.button("save: success (S)").clicked() {
                    send(RecCommand::Save(Outcome::Success));
                }
                if ui.button("save: failure (F)").clicked() {
                    send(RecCommand::Save(Outcome::Failure));
                }
            });
            ui.horizontal(|ui| {
                if ui.button("save unlabelled (R)").clicked() {
                    send(RecCommand::Save(Outcome::Unlabelled));
                }
                if ui.button("discard and redo (D)").clicked() {
                    send(RecCommand::Discard);
                }
            });
        }
        Some(RecState::Resetting { until_ns }) => {
            ui.label(format!(
                "resetting the scene: {:.1} s",
                (until_ns as f64 * 1e-9 - snap.t_s).max(0.0)
            ));
        }
        _ => {
            if ui
                .button(RichText::new("start recording (R)").strong())
                .clicked()
            {
                send(RecCommand::Start);
            }
        }
    }
    let mut q = r.quota;
    ui.horizontal(|ui| {
        let l = ui.label("quota");
        if ui
            .add(egui::DragValue::new(&mut q).range(1..=10_000))
            .labelled_by(l.id)
            .changed()
        {
            commands.push(UiCommand::Live(LiveCommand::SetQuota(q)));
        }
    });
    let mut reset = r.reset_s;
    if ui
        .add(egui::Slider::new(&mut reset, 0.0..=30.0).text("reset period s"))
        .changed()
    {
        commands.push(UiCommand::Live(LiveCommand::SetResetPeriod(reset)));
    }
    if r.finishing > 0 {
        ui.label(format!("finishing {} file(s)…", r.finishing));
    }
    ui.label(format!(
        "this session: {} saved, {} discarded",
        r.saved.len(),
        r.discarded
    ));
    for s in r.saved.iter().rev().take(5) {
        ui.label(format!(
            "{} [{}] {} msgs{}",
            s.path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            s.outcome.name(),
            s.messages,
            if s.dropped > 0 {
                format!(", {} dropped", s.dropped)
            } else {
                String::new()
            }
        ));
    }
    commands
}

#[cfg(test)]
mod tests {
    use egui_kittest::Harness;
    use egui_kittest::kittest::Queryable;

    use super::*;

    /// A writer that stopped (a full disk) is in the panel, in words.
    #[test]
    fn a_stopped_writer_is_shown() {
        let mut snap = Snapshot::default();
        snap.recording.fault = Some("e.mcap: no space left on device".into());
        let mut h = Harness::new_ui(|ui| {
            show(ui, &snap);
        });
        h.run();
        h.get_by_label_contains("recording stopped: e.mcap: no space left on device");
    }
}
