//! Camera views: colour and depth of every RGB-D camera, as textures that
//! are re-uploaded only when a new frame arrives.

use std::collections::BTreeMap;

use devices::RgbdFrame;
use egui::{ColorImage, TextureHandle, TextureOptions, Ui};

use super::UiCommand;

/// Uploaded textures per camera (colour, depth) and the frame time they show.
#[derive(Default)]
pub struct CameraTextures {
    by_camera: BTreeMap<String, (u64, TextureHandle, TextureHandle)>,
}

impl std::fmt::Debug for CameraTextures {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraTextures")
            .field("cameras", &self.by_camera.len())
            .finish()
    }
}

fn depth_image(frame: &RgbdFrame) -> ColorImage {
    let (w, h) = (
        frame.intrinsics.width as usize,
        frame.intrinsics.height as usize,
    );
    let pixels: Vec<egui::Color32> = frame
        .depth_mm
        .iter()
        .map(|&d| {
            if d == 0 {
                egui::Color32::from_rgb(40, 0, 40)
            } else {
                // 0.2 m white … 1.5 m black.
                let k = 1.0 - ((f32::from(d) - 200.0) / 1300.0).clamp(0.0, 1.0);
                let g = (k * 255.0) as u8;
                egui::Color32::from_gray(g)
            }
        })
        .collect();
    ColorImage::new([w, h], pixels)
}

pub fn show(
    ui: &mut Ui,
    frames: &[std::sync::Arc<RgbdFrame>],
    textures: &mut CameraTextures,
) -> Vec<UiCommand> {
    if frames.is_empty() {
        ui.label("no cameras (enable them in the settings)");
        return Vec::new();
    }
    ui.horizontal_wrapped(|ui| {
        for f in frames {
            let (w, h) = (f.intrinsics.width as usize, f.intrinsics.height as usize);
            // Depth may be absent (playback shows the recorded colour).
            if f.rgb.len() != w * h * 3 || !(f.depth_mm.is_empty() || f.depth_mm.len() == w * h) {
                ui.label(format!("{}: malformed frame", f.camera));
                continue;
            }
            let entry = textures.by_camera.get(&f.camera);
            if entry.is_none_or(|(t, _, _)| *t != f.t_ns) {
                let color = ColorImage::from_rgb([w, h], &f.rgb);
                let depth = if f.depth_mm.is_empty() {
                    ColorImage::new([1, 1], vec![egui::Color32::BLACK])
                } else {
                    depth_image(f)
                };
                match textures.by_camera.get_mut(&f.camera) {
                    Some((t, c, d)) => {
                        c.set(color, TextureOptions::LINEAR);
                        d.set(depth, TextureOptions::LINEAR);
                        *t = f.t_ns;
                    }
                    None => {
                        let c = ui.ctx().load_texture(
                            format!("{}-rgb", f.camera),
                            color,
                            TextureOptions::LINEAR,
                        );
                        let d = ui.ctx().load_texture(
                            format!("{}-depth", f.camera),
                            depth,
                            TextureOptions::LINEAR,
                        );
                        textures.by_camera.insert(f.camera.clone(), (f.t_ns, c, d));
                    }
                }
            }
            if let Some((_, c, d)) = textures.by_camera.get(&f.camera) {
                let size = egui::vec2(w as f32 * 0.6, h as f32 * 0.6);
                ui.vertical(|ui| {
                    ui.label(format!("{} · {:.2} s", f.camera, f.t_ns as f64 * 1e-9));
                    ui.image((c.id(), size));
                    if !f.depth_mm.is_empty() {
                        ui.image((d.id(), size));
                    }
                });
            }
        }
    });
    Vec::new()
}
