//! The hand-pose latent ψ as bars (one per dimension, ±3 full scale).

use egui::{Color32, Rect, Sense, Stroke, Ui, Vec2};

use super::UiCommand;

pub fn show(ui: &mut Ui, psi: &[f64]) -> Vec<UiCommand> {
    ui.label(format!("latent ψ ({} d)", psi.len()));
    let (rect, _) = ui.allocate_exact_size(Vec2::new(ui.available_width(), 70.0), Sense::hover());
    let p = ui.painter_at(rect);
    p.rect_filled(rect, 2.0, Color32::from_gray(24));
    let mid = rect.center().y;
    p.line_segment(
        [egui::pos2(rect.left(), mid), egui::pos2(rect.right(), mid)],
        Stroke::new(1.0, Color32::from_gray(80)),
    );
    let n = psi.len().max(1) as f32;
    let w = rect.width() / n;
    for (i, v) in psi.iter().enumerate() {
        let v = if v.is_finite() {
            v.clamp(-3.0, 3.0)
        } else {
            0.0
        } as f32;
        let x0 = rect.left() + i as f32 * w + 1.0;
        let y = mid - v / 3.0 * (rect.height() * 0.5 - 2.0);
        let bar = Rect::from_two_pos(egui::pos2(x0, mid), egui::pos2(x0 + w - 2.0, y));
        let c = if v >= 0.0 {
            Color32::from_rgb(90, 170, 230)
        } else {
            Color32::from_rgb(230, 140, 90)
        };
        p.rect_filled(bar, 1.0, c);
    }
    Vec::new()
}
