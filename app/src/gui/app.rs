//! The eframe application: owns the scene and the persisted view state,
//! lays out the panels and applies the commands they return.

use crate::gui::scene::HandScene;
use crate::gui::ui::{self, UiCommand};

pub struct DexApp {
    pub scene: HandScene,
    pub camera: ui::hand_view::OrbitCamera,
    pub last_error: Option<String>,
}

impl std::fmt::Debug for DexApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DexApp")
            .field("hand", &self.scene.hand_name)
            .finish()
    }
}

impl DexApp {
    pub fn new(scene: HandScene) -> Self {
        Self {
            scene,
            camera: ui::hand_view::OrbitCamera::default(),
            last_error: None,
        }
    }

    pub fn apply(&mut self, command: UiCommand) {
        match command {
            UiCommand::SelectHand(name) => match HandScene::bundled(&name) {
                Ok(scene) => {
                    self.scene = scene;
                    self.last_error = None;
                }
                Err(e) => self.last_error = Some(format!("{e:#}")),
            },
            UiCommand::SetJoint { dof, angle_rad } => {
                if let Some(v) = self.scene.q.get_mut(dof) {
                    *v = angle_rad;
                }
                self.scene.update();
            }
            UiCommand::Curl(fraction) => self.scene.set_curl(fraction),
            UiCommand::ResetPose => {
                self.scene.q = self.scene.hand.model.rest_configuration();
                self.scene.update();
            }
        }
    }

    /// Draws one frame into `ui`; shared by eframe and the tests.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let mut commands = Vec::new();
        egui::Panel::left("hand_panel")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                commands.extend(ui::hand_panel::show(ui, &self.scene));
                if let Some(e) = &self.last_error {
                    ui.colored_label(egui::Color32::LIGHT_RED, e);
                }
            });
        egui::CentralPanel::no_frame().show(ui, |ui| {
            commands.extend(ui::hand_view::show(ui, &self.scene, &mut self.camera));
        });
        for c in commands {
            self.apply(c);
        }
    }
}

impl eframe::App for DexApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}

#[cfg(test)]
mod tests {
    use egui_kittest::Harness;
    use egui_kittest::kittest::Queryable;

    use super::*;

    fn app(hand: &str) -> DexApp {
        DexApp::new(HandScene::bundled(hand).expect("bundled hand"))
    }

    fn harness(hand: &str) -> Harness<'static, DexApp> {
        Harness::builder()
            .with_size(egui::vec2(1000.0, 640.0))
            .build_ui_state(|ui, app: &mut DexApp| app.show(ui), app(hand))
    }

    #[test]
    fn panel_shows_the_hand_and_buttons_move_it() {
        let mut h = harness("wuji");
        h.run();
        h.get_by_label_contains("5 fingers · 20 joints · 20 DoF");
        h.get_by_label("Close").click();
        h.run();
        let s = &h.state().scene;
        for (q, d) in s.q.iter().zip(&s.hand.model.dofs) {
            assert!((q - d.upper).abs() < 1e-12);
        }
        h.get_by_label("Rest").click();
        h.run();
        let s = &h.state().scene;
        assert_eq!(s.q, s.hand.model.rest_configuration());
    }

    #[test]
    fn selecting_a_hand_swaps_the_scene_and_joints_stay_in_limits() {
        let mut a = app("wuji");
        a.apply(UiCommand::SelectHand("inspire".into()));
        assert_eq!(a.scene.hand_name, "inspire");
        assert_eq!(a.scene.q.len(), 6);
        a.apply(UiCommand::SetJoint {
            dof: 0,
            angle_rad: 99.0,
        });
        assert_eq!(a.scene.q[0], a.scene.hand.model.dofs[0].upper);
        a.apply(UiCommand::SelectHand("no-such-hand".into()));
        assert!(
            a.last_error
                .as_deref()
                .unwrap_or("")
                .contains("unknown hand")
        );
        assert_eq!(a.scene.hand_name, "inspire");
    }

    /// Rendered with wgpu (software Vulkan on CI); compared with
    /// `tests/snapshots/*.png`, regenerated with `UPDATE_SNAPSHOTS=1`.
    fn snapshot(hand: &str) {
        let mut h = Harness::builder()
            .with_size(egui::vec2(1000.0, 640.0))
            .wgpu()
            .build_ui_state(|ui, app: &mut DexApp| app.show(ui), app(hand));
        h.state_mut().apply(UiCommand::Curl(0.35));
        h.run();
        h.snapshot(format!("main_window_{hand}"));
    }

    #[test]
    fn snapshot_wuji() {
        snapshot("wuji");
    }

    #[test]
    fn snapshot_inspire() {
        snapshot("inspire");
    }
}
