//! "Fit the latent to this operator": how long to move, the guidance while
//! the glove's frames are collected (with the time left), the training's
//! progress, and the comparison on the operator's held-out motion — the
//! shipped model, the fitted one and PCA as bars — with the model kept.

use egui::{Color32, RichText, Sense, Ui, Vec2};

use super::UiCommand;
use crate::gui::latent_fit::{FitCommand, FitState, FitView};
use crate::gui::live::{InputKind, LiveCommand};
use crate::operator_latent::{DEFAULT_MINUTES, FitReport};

const GOOD: Color32 = Color32::from_rgb(110, 200, 120);
const BAD: Color32 = Color32::from_rgb(240, 90, 90);

fn send(commands: &mut Vec<UiCommand>, c: FitCommand) {
    commands.push(UiCommand::Live(LiveCommand::LatentFit(c)));
}

fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}", s / 60, s % 60)
}

pub fn show(ui: &mut Ui, view: &FitView, input: Option<InputKind>) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    let teleop = matches!(input, Some(InputKind::Scripted | InputKind::Manual));
    match &view.state {
        FitState::Idle => {
            ui.label(
                "Move your hand freely in the glove while the panel guides you; dexstudio \
                 fits the latent to your motion and keeps it if it reconstructs your \
                 held-out motion better than the shipped one.",
            );
            let id = egui::Id::unique("dexstudio latent fit minutes");
            let mut minutes = ui.data_mut(|d| *d.get_temp_mut_or(id, DEFAULT_MINUTES));
            ui.horizontal(|ui| {
                ui.label("move for");
                ui.add(
                    egui::DragValue::new(&mut minutes)
                        .range(1.0..=30.0)
                        .speed(0.5)
                        .suffix(" min"),
                );
                let start = ui.add_enabled(teleop, egui::Button::new("start"));
                if start.clicked() {
                    send(
                        &mut commands,
                        FitCommand::Start {
                            seconds: minutes * 60.0,
                        },
                    );
                }
            });
            ui.data_mut(|d| d.insert_temp(id, minutes));
            if !teleop {
                ui.label("(with a teleoperated input: the glove or the scripted operator)");
            }
        }
        FitState::Collecting {
            elapsed_s,
            target_s,
            frames,
            guidance,
            can_fit,
        } => {
            ui.label(RichText::new(*guidance).size(16.0).strong());
            let share = (elapsed_s / target_s.max(1e-9)).clamp(0.0, 1.0) as f32;
            ui.add(egui::ProgressBar::new(share).text(format!(
                "{} / {} · {frames} frames",
                clock(*elapsed_s),
                clock(*target_s)
            )));
            ui.horizontal(|ui| {
                if ui
                    .add_enabled(*can_fit, egui::Button::new("fit now"))
                    .on_hover_text("fit on what has been collected so far (after a minute)")
                    .clicked()
                {
                    send(&mut commands, FitCommand::FitNow);
                }
                if ui.button("cancel").clicked() {
                    send(&mut commands, FitCommand::Cancel);
                }
            });
        }
        FitState::Training {
            frames,
            epoch,
            max_epochs,
            validation_loss,
        } => {
            ui.label(format!("training on {frames} frames…"));
            let share = *epoch as f32 / (*max_epochs).max(1) as f32;
            let loss = if validation_loss.is_finite() {
                format!(" · validation loss {validation_loss:.4}")
            } else {
                String::new()
            };
            ui.add(
                egui::ProgressBar::new(share)
                    .text(format!("epoch {epoch} / {max_epochs}{loss}"))
                    .animate(true),
            );
            if ui.button("cancel").clicked() {
                send(&mut commands, FitCommand::Cancel);
            }
        }
        FitState::Done { report, saved } => {
            comparison(ui, report);
            let color = if report.keep_fitted { GOOD } else { BAD };
            ui.colored_label(color, report.verdict());
            if let Some(p) = saved {
                ui.label(format!("saved to {}", p.display()));
            }
            if ui.button("fit again").clicked() {
                send(&mut commands, FitCommand::Cancel);
            }
        }
        FitState::Failed(m) => {
            ui.colored_label(BAD, m);
            if ui.button("try again").clicked() {
                send(&mut commands, FitCommand::Cancel);
            }
        }
    }
    ui.separator();
    match &view.kept {
        Some(p) => {
            ui.label(format!("teleoperation uses your latent ({})", file_name(p)));
            if ui.button("use the shipped latent").clicked() {
                send(&mut commands, FitCommand::UseShipped);
            }
        }
        None => {
            ui.label("teleoperation uses the shipped latent");
        }
    }
    ui.small(format!("latent in use: {}", view.latent_id));
    commands
}

fn file_name(p: &std::path::Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Mean (and p95) reconstruction error of each model on the held-out
/// motion, as bars on one scale.
fn comparison(ui: &mut Ui, r: &FitReport) {
    ui.label(format!(
        "on {} held-out frames of your motion (trained on {}, {} epochs, best {}):",
        r.held_out_frames, r.train_frames, r.epochs, r.best_epoch
    ));
    let rows = [
        ("shipped", &r.shipped, !r.keep_fitted),
        ("fitted", &r.fitted, r.keep_fitted),
        ("PCA", &r.pca, false),
    ];
    let top = rows
        .iter()
        .map(|(_, e, _)| e.overall_p95_mm)
        .fold(1e-6, f64::max);
    egui::Grid::new("latent fit comparison")
        .num_columns(3)
        .show(ui, |ui| {
            for (name, e, kept) in rows {
                let label = if kept {
                    RichText::new(format!("{name} (kept)")).strong()
                } else {
                    RichText::new(name)
                };
                ui.label(label);
                let (rect, _) = ui.allocate_exact_size(Vec2::new(150.0, 14.0), Sense::hover());
                let p = ui.painter_at(rect);
                p.rect_filled(rect, 2.0, Color32::from_gray(30));
                let x = |v: f64| rect.left() + (v / top).clamp(0.0, 1.0) as f32 * rect.width();
                let mean = egui::Rect::from_min_max(
                    rect.min,
                    egui::pos2(x(e.overall_mean_mm), rect.max.y),
                );
                let color = if kept {
                    GOOD
                } else {
                    Color32::from_rgb(90, 150, 220)
                };
                p.rect_filled(mean, 2.0, color);
                let p95 = x(e.overall_p95_mm);
                p.line_segment(
                    [egui::pos2(p95, rect.top()), egui::pos2(p95, rect.bottom())],
                    egui::Stroke::new(2.0, Color32::from_gray(200)),
                );
                ui.label(format!(
                    "{:.2} mm mean · {:.1} p95",
                    e.overall_mean_mm, e.overall_p95_mm
                ));
                ui.end_row();
            }
        });
}
