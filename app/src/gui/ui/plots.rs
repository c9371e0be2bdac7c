//! Live plots (egui_plot) over the last 10 s: fingertip force |f| per
//! finger; for the selected finger its descriptors γ = (c, ρ, ℓ), its joint
//! torques τ, and q_ref against q_cmd.

use egui::Ui;
use egui_plot::{Legend, Line, Plot, PlotPoints};

use super::UiCommand;
use crate::gui::live::Snapshot;

fn series(
    snap: &Snapshot,
    f: impl Fn(&crate::gui::live::HistoryRow) -> Option<f64>,
) -> PlotPoints<'static> {
    let t_end = snap.history.back().map_or(0.0, |r| r.t_s);
    snap.history
        .iter()
        .filter_map(|r| f(r).map(|v| [r.t_s - t_end, v]))
        .collect::<Vec<_>>()
        .into()
}

pub fn show(ui: &mut Ui, snap: &Snapshot, hand: &retarget::Hand, finger: usize) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    ui.horizontal(|ui| {
        ui.label("finger:");
        for (i, f) in hand.fingers.iter().enumerate() {
            if ui.selectable_label(i == finger, f.name.as_str()).clicked() {
                commands.push(UiCommand::SelectFinger(i));
            }
        }
    });
    let h = ((ui.available_height() - 24.0) / 4.0).max(60.0);
    let names: Vec<&str> = hand.fingers.iter().map(|f| f.name.as_str()).collect();
    Plot::new("force")
        .height(h)
        .legend(Legend::default())
        .y_axis_label("|f| N")
        .show(ui, |p| {
            for (i, n) in names.iter().enumerate() {
                p.line(Line::new(*n, series(snap, |r| r.force_n.get(i).copied())));
            }
        });
    let i = finger;
    Plot::new("gamma")
        .height(h)
        .legend(Legend::default())
        .y_axis_label(format!("γ {}", names.get(i).copied().unwrap_or("")))
        .show(ui, |p| {
            p.line(Line::new("c", series(snap, |r| r.c.get(i).copied())));
            p.line(Line::new("ρ", series(snap, |r| r.rho.get(i).copied())));
            p.line(Line::new("ℓ", series(snap, |r| r.lateral.get(i).copied())));
        });
    let dofs: Vec<usize> = hand
        .fingers
        .get(finger)
        .map(|f| f.dofs.clone())
        .unwrap_or_default();
    Plot::new("tau")
        .height(h)
        .legend(Legend::default())
        .y_axis_label("τ N·m")
        .show(ui, |p| {
            for &d in &dofs {
                let name = snap.dof_names.get(d).cloned().unwrap_or_default();
                p.line(Line::new(name, series(snap, |r| r.tau_nm.get(d).copied())));
            }
        });
    Plot::new("q")
        .height(h)
        .legend(Legend::default())
        .y_axis_label("q rad")
        .x_axis_label("s")
        .show(ui, |p| {
            for &d in &dofs {
                let name = snap.dof_names.get(d).cloned().unwrap_or_default();
                p.line(Line::new(
                    format!("{name} ref"),
                    series(snap, |r| r.q_ref_rad.get(d).copied()),
                ));
                p.line(Line::new(
                    format!("{name} cmd"),
                    series(snap, |r| r.q_cmd_rad.get(d).copied()),
                ));
            }
        });
    commands
}
