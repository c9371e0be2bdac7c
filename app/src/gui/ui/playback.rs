//! Playback and annotation: open an episode, scrub the timeline, play and
//! pause at a speed, set the outcome, mark phase segments and trim points,
//! and write them back into the file (the recorded messages untouched).

use std::path::PathBuf;

use egui::Ui;
use egui_plot::{Legend, Line, Plot, PlotPoints, VLine};
use recorder::Outcome;

use super::UiCommand;
use crate::gui::playback::Playback;

#[derive(Clone, Debug, PartialEq)]
pub enum PlaybackCommand {
    Open(PathBuf),
    Close,
    Seek(u64),
    Play(bool),
    Speed(f64),
    SetOutcome(Outcome),
    SetSegmentLabel(String),
    MarkSegment,
    RemoveSegment(usize),
    TrimIn,
    TrimOut,
    ClearTrim,
    SetNote(String),
    Save,
}

/// The file-open row (shown with or without an episode loaded).
pub fn open_row(ui: &mut Ui, path: &mut String) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    ui.horizontal(|ui| {
        ui.label("episode");
        ui.add(
            egui::TextEdit::singleline(path)
                .hint_text("/path/to/episode.mcap")
                .desired_width(320.0),
        );
        if ui.button("open").clicked() && !path.is_empty() {
            commands.push(UiCommand::Playback(PlaybackCommand::Open(
                path.clone().into(),
            )));
        }
    });
    commands
}

pub fn show(ui: &mut Ui, p: &Playback) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    let mut send = |c: PlaybackCommand| commands.push(UiCommand::Playback(c));
    let m = &p.meta;
    ui.strong(format!(
        "{} · {} · {} · {} · {}",
        p.path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
        m.hand,
        m.task,
        m.object,
        m.outcome.name()
    ));
    let span_s = (p.end_ns - p.start_ns) as f64 * 1e-9;
    let mut t = (p.now_ns() - p.start_ns) as f64 * 1e-9;
    ui.horizontal(|ui| {
        if ui
            .button(if p.playing { "pause" } else { "play" })
            .clicked()
        {
            send(PlaybackCommand::Play(!p.playing));
        }
        let mut speed = p.speed;
        if ui
            .add(
                egui::Slider::new(&mut speed, 0.1..=4.0)
                    .logarithmic(true)
                    .text("speed ×"),
            )
            .changed()
        {
            send(PlaybackCommand::Speed(speed));
        }
        if ui.button("close").clicked() {
            send(PlaybackCommand::Close);
        }
    });
    ui.spacing_mut().slider_width = (ui.available_width() - 100.0).max(100.0);
    if ui
        .add(
            egui::Slider::new(&mut t, 0.0..=span_s)
                .suffix(" s")
                .fixed_decimals(2)
                .text("t"),
        )
        .changed()
    {
        send(PlaybackCommand::Seek(p.start_ns + (t * 1e9) as u64));
    }
    let cursor = t;
    let h = 110.0;
    let rel = |ts: u64| (ts.saturating_sub(p.start_ns)) as f64 * 1e-9;
    Plot::new("pb_force")
        .height(h)
        .legend(Legend::default())
        .y_axis_label("|f| N")
        .show(ui, |pu| {
            for (i, name) in p.finger_names.iter().enumerate() {
                let pts: Vec<[f64; 2]> = p
                    .forces
                    .iter()
                    .filter_map(|(ts, v)| v.get(i).map(|f| [rel(*ts), *f]))
                    .collect();
                pu.line(Line::new(name.clone(), PlotPoints::from(pts)));
            }
            pu.vline(VLine::new("playhead", cursor));
            for s in &p.annotations.segments {
                pu.vline(VLine::new(format!("{} start", s.label), rel(s.start_ns)));
                pu.vline(VLine::new(format!("{} end", s.label), rel(s.end_ns)));
            }
        });
    Plot::new("pb_tau")
        .height(h)
        .y_axis_label("τ N·m")
        .show(ui, |pu| {
            let n = p.tau.first().map_or(0, |(_, v)| v.len());
            for d in 0..n {
                let pts: Vec<[f64; 2]> = p
                    .tau
                    .iter()
                    .filter_map(|(ts, v)| v.get(d).map(|x| [rel(*ts), *x]))
                    .collect();
                pu.line(Line::new(
                    p.hand
                        .model
                        .dofs
                        .get(d)
                        .map_or_else(String::new, |x| x.name.clone()),
                    PlotPoints::from(pts),
                ));
            }
            pu.vline(VLine::new("playhead", cursor));
        });
    ui.separator();
    ui.horizontal(|ui| {
        ui.label("outcome");
        for o in Outcome::ALL {
            if ui
                .selectable_label(p.annotations.outcome == o, o.name())
                .clicked()
            {
                send(PlaybackCommand::SetOutcome(o));
            }
        }
    });
    ui.horizontal(|ui| {
        let mut label = p.segment_label.clone();
        let l = ui.label("segment");
        if ui
            .add(egui::TextEdit::singleline(&mut label).desired_width(100.0))
            .labelled_by(l.id)
            .changed()
        {
            send(PlaybackCommand::SetSegmentLabel(label));
        }
        let text = if p.segment_start_ns.is_some() {
            "end segment here"
        } else {
            "start segment here"
        };
        if ui.button(text).clicked() {
            send(PlaybackCommand::MarkSegment);
        }
        if ui.button("trim in").clicked() {
            send(PlaybackCommand::TrimIn);
        }
        if ui.button("trim out").clicked() {
            send(PlaybackCommand::TrimOut);
        }
        if ui.button("clear trim").clicked() {
            send(PlaybackCommand::ClearTrim);
        }
    });
    let a = &p.annotations;
    let trim = |v: Option<u64>| v.map_or_else(|| "—".into(), |t| format!("{:.2} s", rel(t)));
    ui.label(format!(
        "trim: {} … {}",
        trim(a.trim_in_ns),
        trim(a.trim_out_ns)
    ));
    for (i, s) in a.segments.iter().enumerate() {
        ui.horizontal(|ui| {
            ui.label(format!(
                "{}: {:.2} – {:.2} s",
                s.label,
                rel(s.start_ns),
                rel(s.end_ns)
            ));
            if ui.small_button("remove").clicked() {
                send(PlaybackCommand::RemoveSegment(i));
            }
        });
    }
    let mut note = a.note.clone();
    let l = ui.label("note");
    if ui
        .add(egui::TextEdit::singleline(&mut note).hint_text("note"))
        .labelled_by(l.id)
        .changed()
    {
        send(PlaybackCommand::SetNote(note));
    }
    if ui.button("save annotations into the episode").clicked() {
        send(PlaybackCommand::Save);
    }
    if let Some(msg) = &p.message {
        ui.label(msg);
    }
    commands
}
