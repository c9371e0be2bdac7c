//! Hand selection and a slider per independent joint.

use egui::Ui;

use super::UiCommand;
use crate::gui::scene::HandScene;

pub fn show(ui: &mut Ui, scene: &HandScene) -> Vec<UiCommand> {
    let mut commands = Vec::new();
    let m = &scene.hand.model;
    ui.heading("Hand");
    egui::ComboBox::from_label("bundled hand")
        .selected_text(&scene.hand_name)
        .show_ui(ui, |ui| {
            for b in retarget::bundled::HANDS {
                if ui
                    .selectable_label(b.name == scene.hand_name, b.name)
                    .on_hover_text(b.description)
                    .clicked()
                {
                    commands.push(UiCommand::SelectHand(b.name.to_owned()));
                }
            }
        });
    ui.label(format!(
        "{} fingers · {} joints · {} DoF · scale {:.2}",
        scene.hand.fingers.len(),
        m.joints.iter().filter(|j| j.kind.is_moving()).count(),
        m.dof_count(),
        scene.hand.human_to_robot_scale
    ));
    ui.horizontal(|ui| {
        if ui.button("Open").clicked() {
            commands.push(UiCommand::Curl(0.0));
        }
        if ui.button("Half").clicked() {
            commands.push(UiCommand::Curl(0.5));
        }
        if ui.button("Close").clicked() {
            commands.push(UiCommand::Curl(1.0));
        }
        if ui.button("Rest").clicked() {
            commands.push(UiCommand::ResetPose);
        }
    });
    ui.separator();
    egui::ScrollArea::vertical().show(ui, |ui| {
        for finger in &scene.hand.fingers {
            ui.strong(finger.name.as_str());
            for &d in &finger.dofs {
                let dof = &m.dofs[d];
                let mut v = scene.q[d];
                let slider = egui::Slider::new(&mut v, dof.lower..=dof.upper)
                    .text(&dof.name)
                    .fixed_decimals(2);
                if ui.add(slider).changed() {
                    commands.push(UiCommand::SetJoint {
                        dof: d,
                        angle_rad: v,
                    });
                }
            }
        }
    });
    commands
}
