//! The eframe application: owns the live session's handle, the playback,
//! the hand-model inspector and the view state; lays out the panels and
//! applies the commands they return. Keys: Esc e-stop, Space clutch (held),
//! R start / save unlabelled, S save success, F save failure, D discard;
//! with manual input, arrows / PgUp / PgDn move the wrist, Q / E turn it,
//! 1–4 pick open / power / pinch / tripod.

use std::path::PathBuf;

use recorder::Outcome;
use retarget::LinkPoses;

use crate::gui::live::{InputKind, LiveCommand, LiveHandle, Snapshot};
use crate::gui::playback::Playback;
use crate::gui::rollout::RolloutSettings;
use crate::gui::scene::HandScene;
use crate::gui::ui::playback::PlaybackCommand;
use crate::gui::ui::settings::{ManualAction, SettingsForm};
use crate::gui::ui::{self, UiCommand};
use crate::session::SessionCommand;
use crate::session::sim::SimTask;
use crate::session::workflow::{RecCommand, RecState};

/// Which screen is shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    Live,
    Playback,
    Model,
}

/// The hand the live or played-back snapshot shows, with its link poses.
struct DrawnHand {
    name: String,
    hand: retarget::Hand,
    poses: LinkPoses,
}

pub struct DexApp {
    pub view: View,
    pub scene: HandScene,
    pub camera: ui::hand_view::OrbitCamera,
    pub world_camera: ui::hand_view::OrbitCamera,
    pub live: Option<LiveHandle>,
    pub snap: Snapshot,
    drawn: Option<DrawnHand>,
    pub form: SettingsForm,
    pub finger: usize,
    /// The ψ dimension the rollout panel plots.
    pub psi_dim: usize,
    textures: ui::cameras::CameraTextures,
    pub playback: Option<Playback>,
    pub episode_path: String,
    pub last_error: Option<String>,
    clutch_key: bool,
    last_frame: Option<std::time::Instant>,
    /// Save a screenshot after this many frames, then close (the window
    /// test).
    pub screenshot: Option<Screenshot>,
    /// Frame timing of the real window (empty when drawn by the tests).
    pub frames: crate::gui::frames::FrameStats,
    /// The panels' fill (dark, light theme), drawn as the window's clear
    /// colour instead (`eframe::App::ui`); None until the first frame.
    panel_fills: Option<[egui::Color32; 2]>,
}

/// A screenshot to take of the real window.
#[derive(Clone, Debug)]
pub struct Screenshot {
    pub path: PathBuf,
    pub after_frames: u32,
    frames: u32,
    requested: bool,
    closing: bool,
    done: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Screenshot {
    pub fn new(path: PathBuf, after_frames: u32) -> Self {
        Self {
            path,
            after_frames,
            frames: 0,
            requested: false,
            closing: false,
            done: Default::default(),
        }
    }
}

fn save_png(path: &std::path::Path, image: &egui::ColorImage) -> anyhow::Result<()> {
    use anyhow::Context;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let [w, h] = image.size;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_array()).collect();
    writer.write_image_data(&bytes)?;
    Ok(())
}

impl std::fmt::Debug for DexApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DexApp")
            .field("view", &self.view)
            .field("hand", &self.scene.hand_name)
            .finish()
    }
}

impl DexApp {
    /// The hand-model inspector only (no session).
    pub fn new(scene: HandScene) -> Self {
        Self {
            view: View::Model,
            form: SettingsForm::new(
                SimTask {
                    hand: scene.hand_name.clone(),
                    ..SimTask::default()
                },
                true,
            ),
            scene,
            camera: ui::hand_view::OrbitCamera::default(),
            world_camera: ui::scene_view::default_camera(),
            live: None,
            snap: Snapshot::default(),
            drawn: None,
            finger: 1,
            psi_dim: 0,
            textures: ui::cameras::CameraTextures::default(),
            playback: None,
            episode_path: String::new(),
            last_error: None,
            clutch_key: false,
            last_frame: None,
            screenshot: None,
            frames: Default::default(),
            panel_fills: None,
        }
    }

    /// The live session on the simulated world (or `lab`'s devices).
    /// With `rollout`, a policy series starts at once (an error if it
    /// cannot).
    pub fn live(
        task: SimTask,
        out_dir: PathBuf,
        cameras: bool,
        rollout: Option<RolloutSettings>,
        live_view: crate::cli::live_view::LiveViewArgs,
        lab: Option<devices::lab::Lab>,
    ) -> anyhow::Result<Self> {
        let task = match &lab {
            Some(lab) => SimTask {
                hand: lab.hand.clone(),
                ..task
            },
            None => task,
        };
        let scene = HandScene::new(task.load_hand()?);
        let mut app = Self::new(scene);
        app.form = SettingsForm::new(task.clone(), cameras);
        if let Some(r) = &rollout {
            app.form.input = InputKind::Policy;
            app.form.rollout = r.clone();
            app.form.policy_path = r.policy.display().to_string();
        }
        app.live = Some(LiveHandle::start(
            task, out_dir, cameras, rollout, live_view, lab,
        )?);
        app.view = View::Live;
        Ok(app)
    }

    /// A fixed live snapshot (tests: panels drawn without a running loop).
    pub fn with_snapshot(snap: Snapshot) -> anyhow::Result<Self> {
        let scene = HandScene::new(snap.task.load_hand()?);
        let mut app = Self::new(scene);
        app.form = SettingsForm::new(snap.task.clone(), true);
        app.snap = snap;
        app.view = View::Live;
        Ok(app)
    }

    fn send(&mut self, c: LiveCommand) {
        match &self.live {
            Some(l) => l.send(c),
            None => self.last_error = Some("no live session".into()),
        }
    }

    pub fn apply(&mut self, command: UiCommand) {
        match command {
            UiCommand::SelectHand(name) => match HandScene::bundled(&name) {
                Ok(scene) => {
                    self.scene = scene;
                    self.last_error = None;
                }
                Err(e) => self.last_error = Some(crate::cli::error_line(&e)),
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
            UiCommand::Live(c) => self.send(c),
            UiCommand::SelectFinger(i) => self.finger = i,
            UiCommand::Manual(a) => {
                if let Some(m) = &self.snap.manual {
                    m.update(|s| match a {
                        ManualAction::Blend { pose, weight } => s.set_blend(pose, weight),
                        ManualAction::Nudge(d) => s.nudge(nalgebra::Vector3::from(d)),
                        ManualAction::Yaw(a) => s.yaw(a),
                    });
                }
            }
            UiCommand::Playback(c) => self.apply_playback(c),
        }
    }

    fn apply_playback(&mut self, c: PlaybackCommand) {
        if let PlaybackCommand::Open(path) = &c {
            match Playback::open(path) {
                Ok(p) => {
                    self.playback = Some(p);
                    self.view = View::Playback;
                    self.last_error = None;
                }
                Err(e) => self.last_error = Some(crate::cli::error_line(&e)),
            }
            return;
        }
        let Some(p) = self.playback.as_mut() else {
            return;
        };
        let now = p.now_ns();
        match c {
            PlaybackCommand::Open(_) => {}
            PlaybackCommand::Close => self.playback = None,
            PlaybackCommand::Seek(t) => p.seek(t),
            PlaybackCommand::Play(on) => {
                if on && p.now_ns() >= p.end_ns {
                    p.seek(p.start_ns);
                }
                p.playing = on;
            }
            PlaybackCommand::Speed(s) => p.speed = s.clamp(0.1, 4.0),
            PlaybackCommand::SetOutcome(o) => p.annotations.outcome = o,
            PlaybackCommand::SetSegmentLabel(l) => p.segment_label = l,
            PlaybackCommand::MarkSegment => p.mark_segment(),
            PlaybackCommand::RemoveSegment(i) => {
                if i < p.annotations.segments.len() {
                    p.annotations.segments.remove(i);
                }
            }
            PlaybackCommand::TrimIn => p.annotations.trim_in_ns = Some(now),
            PlaybackCommand::TrimOut => p.annotations.trim_out_ns = Some(now),
            PlaybackCommand::ClearTrim => {
                p.annotations.trim_in_ns = None;
                p.annotations.trim_out_ns = None;
            }
            PlaybackCommand::SetNote(n) => p.annotations.note = n,
            PlaybackCommand::Save => {
                if let Err(e) = p.save() {
                    p.message = Some(crate::cli::error_line(&e));
                }
            }
        }
    }

    /// Keyboard shortcuts of the live view, as commands.
    fn keys(&mut self, ctx: &egui::Context) -> Vec<UiCommand> {
        use egui::Key;
        let mut out = Vec::new();
        if ctx.egui_wants_keyboard_input() {
            return out;
        }
        let recording = matches!(self.snap.recording.state, Some(RecState::Recording { .. }));
        let live = |c| UiCommand::Live(c);
        ctx.input(|i| {
            if i.key_pressed(Key::Escape) {
                out.push(live(LiveCommand::Session(SessionCommand::EStop)));
            }
            let space = i.key_down(Key::Space);
            if space != self.clutch_key {
                self.clutch_key = space;
                out.push(live(LiveCommand::Session(SessionCommand::Clutch(space))));
            }
            if i.key_pressed(Key::R) {
                out.push(live(LiveCommand::Record(if recording {
                    RecCommand::Save(Outcome::Unlabelled)
                } else {
                    RecCommand::Start
                })));
            }
            if recording && i.key_pressed(Key::S) {
                out.push(live(LiveCommand::Record(RecCommand::Save(
                    Outcome::Success,
                ))));
            }
            if recording && i.key_pressed(Key::F) {
                out.push(live(LiveCommand::Record(RecCommand::Save(
                    Outcome::Failure,
                ))));
            }
            if recording && (i.key_pressed(Key::D) || i.key_pressed(Key::Backspace)) {
                out.push(live(LiveCommand::Record(RecCommand::Discard)));
            }
            if self.snap.manual.is_some() {
                let step = 0.004;
                for (k, d) in [
                    (Key::ArrowUp, [step, 0.0, 0.0]),
                    (Key::ArrowDown, [-step, 0.0, 0.0]),
                    (Key::ArrowLeft, [0.0, step, 0.0]),
                    (Key::ArrowRight, [0.0, -step, 0.0]),
                    (Key::PageUp, [0.0, 0.0, step]),
                    (Key::PageDown, [0.0, 0.0, -step]),
                ] {
                    if i.key_down(k) {
                        out.push(UiCommand::Manual(ManualAction::Nudge(d)));
                    }
                }
                if i.key_down(Key::Q) {
                    out.push(UiCommand::Manual(ManualAction::Yaw(0.02)));
                }
                if i.key_down(Key::E) {
                    out.push(UiCommand::Manual(ManualAction::Yaw(-0.02)));
                }
                for (k, pose) in [
                    (Key::Num1, None),
                    (Key::Num2, Some(0)),
                    (Key::Num3, Some(1)),
                    (Key::Num4, Some(2)),
                ] {
                    if i.key_pressed(k) {
                        for p in 0..3 {
                            out.push(UiCommand::Manual(ManualAction::Blend {
                                pose: p,
                                weight: if Some(p) == pose { 1.0 } else { 0.0 },
                            }));
                        }
                    }
                }
            }
        });
        out
    }

    /// Loads the hand a snapshot shows (when it changed) and its poses.
    fn drawn_hand(&mut self) -> Option<&DrawnHand> {
        let name = &self.snap.hand_name;
        if self.drawn.as_ref().is_none_or(|d| &d.name != name) {
            let hand = if self.view == View::Playback {
                retarget::bundled::find(name).and_then(|b| b.load().ok())
            } else {
                self.snap.task.load_hand().ok()
            };
            self.drawn = hand.map(|hand| DrawnHand {
                name: name.clone(),
                poses: LinkPoses::new(&hand.model),
                hand,
            });
        }
        let d = self.drawn.as_mut()?;
        if self.snap.q_rad.len() == d.hand.model.dof_count() {
            d.hand
                .model
                .forward_unchecked(&self.snap.q_rad, &mut d.poses);
        }
        Some(d)
    }

    fn top_bar(&mut self, ui: &mut egui::Ui, commands: &mut Vec<UiCommand>) {
        egui::Panel::top("top").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.strong("dexstudio");
                for (v, name) in [
                    (View::Live, "live"),
                    (View::Playback, "playback"),
                    (View::Model, "hand model"),
                ] {
                    if ui.selectable_label(self.view == v, name).clicked() {
                        self.view = v;
                    }
                }
                ui.separator();
                if self.view == View::Live {
                    ui.label(&self.snap.recording.quota_label);
                    if matches!(self.snap.recording.state, Some(RecState::Recording { .. })) {
                        ui.colored_label(egui::Color32::from_rgb(240, 90, 90), "REC");
                    }
                    if self.snap.safety.estop {
                        ui.colored_label(egui::Color32::LIGHT_RED, "E-STOP");
                    } else if ui.button("E-STOP").clicked() {
                        commands.push(UiCommand::Live(LiveCommand::Session(SessionCommand::EStop)));
                    }
                }
                if let Some(e) = self.last_error.as_ref().or(self.snap.messages.last()) {
                    ui.colored_label(egui::Color32::from_rgb(255, 180, 60), e);
                }
            });
        });
    }

    fn live_view(&mut self, ui: &mut egui::Ui, commands: &mut Vec<UiCommand>) {
        if let Some(l) = &self.live {
            l.snapshot_into(&mut self.snap);
        }
        self.drawn_hand();
        // The panels read the snapshot while the app's other state is
        // borrowed mutably: move it out for the frame.
        let snap = std::mem::take(&mut self.snap);
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(340.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    egui::CollapsingHeader::new("recording")
                        .default_open(true)
                        .show(ui, |ui| commands.extend(ui::recording::show(ui, &snap)));
                    egui::CollapsingHeader::new("settings")
                        .default_open(true)
                        .show(ui, |ui| {
                            commands.extend(ui::settings::show(ui, &snap, &mut self.form));
                        });
                    // Held open while the operator is being guided.
                    let fitting = matches!(
                        snap.latent_fit.state,
                        crate::gui::latent_fit::FitState::Collecting { .. }
                            | crate::gui::latent_fit::FitState::Training { .. }
                    );
                    egui::CollapsingHeader::new("fit the latent to this operator")
                        .default_open(false)
                        .open(fitting.then_some(true))
                        .show(ui, |ui| {
                            commands.extend(ui::latent_fit::show(ui, &snap.latent_fit, snap.input));
                        });
                    egui::CollapsingHeader::new("devices and timing")
                        .default_open(true)
                        .show(ui, |ui| {
                            commands.extend(ui::status::show(ui, &snap));
                            ui::status::frames(ui, &self.frames);
                        });
                });
            });
        egui::Panel::right("plots")
            .resizable(true)
            .default_size(420.0)
            .show(ui, |ui| {
                if snap.task_run.is_some() {
                    egui::CollapsingHeader::new("task")
                        .default_open(true)
                        .show(ui, |ui| commands.extend(ui::task::show(ui, &snap)));
                }
                if snap.rollout.is_some() {
                    egui::CollapsingHeader::new("policy rollout")
                        .default_open(true)
                        .show(ui, |ui| {
                            if let Some(d) = &self.drawn {
                                commands.extend(ui::rollout::show(
                                    ui,
                                    &snap,
                                    &d.hand,
                                    &mut self.psi_dim,
                                ));
                            }
                        });
                }
                commands.extend(ui::latent::show(ui, &snap.psi));
                if let Some(d) = &self.drawn {
                    commands.extend(ui::plots::show(ui, &snap, &d.hand, self.finger));
                }
            });
        egui::Panel::bottom("cameras")
            .resizable(true)
            .default_size(170.0)
            .show(ui, |ui| {
                commands.extend(ui::cameras::show(ui, &snap.cameras, &mut self.textures));
            });
        self.snap = snap;
        if !self.scene_panel(ui, commands) {
            egui::CentralPanel::default().show(ui, |ui| {
                ui.label("starting the session…");
            });
        }
    }

    /// The 3-D scene of the snapshot in the central panel; false when its
    /// hand could not be loaded (nothing drawn).
    fn scene_panel(&mut self, ui: &mut egui::Ui, commands: &mut Vec<UiCommand>) -> bool {
        let Some(d) = &self.drawn else {
            return false;
        };
        egui::CentralPanel::no_frame().show(ui, |ui| {
            commands.extend(ui::scene_view::show(
                ui,
                &d.hand,
                &d.poses,
                &self.snap,
                &mut self.world_camera,
            ));
        });
        true
    }

    fn playback_view(&mut self, ui: &mut egui::Ui, commands: &mut Vec<UiCommand>) {
        let now = std::time::Instant::now();
        let dt = self
            .last_frame
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64().min(0.1));
        self.last_frame = Some(now);
        if let Some(p) = self.playback.as_mut() {
            p.advance(dt);
            p.snapshot(&mut self.snap);
        }
        egui::Panel::left("playback")
            .resizable(true)
            .default_size(520.0)
            .show(ui, |ui| {
                commands.extend(ui::playback::open_row(ui, &mut self.episode_path));
                egui::ScrollArea::vertical().show(ui, |ui| match &self.playback {
                    Some(p) => {
                        commands.extend(ui::latent::show(ui, &self.snap.psi));
                        commands.extend(ui::playback::show(ui, p));
                        if self.snap.rollout.is_some() {
                            ui.separator();
                            egui::CollapsingHeader::new("policy rollout")
                                .default_open(true)
                                .show(ui, |ui| {
                                    ui::rollout::show_recorded(
                                        ui,
                                        &self.snap,
                                        &p.hand,
                                        &mut self.psi_dim,
                                    );
                                });
                        }
                        ui.separator();
                        commands.extend(ui::cameras::show(
                            ui,
                            &self.snap.cameras,
                            &mut self.textures,
                        ));
                    }
                    None => {
                        ui.label("open an episode (.mcap) to scrub, play and annotate it");
                    }
                });
            });
        let drawn = self.playback.is_some()
            && self.drawn_hand().is_some()
            && self.scene_panel(ui, commands);
        if !drawn {
            egui::CentralPanel::default().show(ui, |_| {});
        }
    }

    fn model_view(&mut self, ui: &mut egui::Ui, commands: &mut Vec<UiCommand>) {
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
    }

    /// Draws one frame into `ui`; shared by eframe and the tests.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let mut commands = Vec::new();
        if self.view != View::Model {
            self.top_bar(ui, &mut commands);
        }
        match self.view {
            View::Live => {
                let keys = self.keys(ui.ctx());
                commands.extend(keys);
                self.live_view(ui, &mut commands);
            }
            View::Playback => self.playback_view(ui, &mut commands),
            View::Model => self.model_view(ui, &mut commands),
        }
        for c in commands {
            self.apply(c);
        }
        self.take_screenshot(ui.ctx());
        // 60 fps while something moves: the next frame a frame period
        // after this one started (egui counts the delay from now).
        if self.live.is_some() || self.playback.as_ref().is_some_and(|p| p.playing) {
            let period =
                std::time::Duration::from_secs_f32(crate::gui::frames::FRAME_TARGET_MS * 1e-3);
            let wait = self.frames.until_next_frame(period).unwrap_or(period);
            ui.ctx().request_repaint_after(wait);
        }
    }
}

impl DexApp {
    fn take_screenshot(&mut self, ctx: &egui::Context) {
        let Some(shot) = self.screenshot.as_mut() else {
            return;
        };
        shot.frames += 1;
        if shot.frames >= shot.after_frames && !shot.requested {
            shot.requested = true;
            let (path, done) = (shot.path.clone(), shot.done.clone());
            ctx.request_screenshot(move |image| {
                if let Err(e) = save_png(&path, &image) {
                    eprintln!("dexstudio: {}", crate::cli::error_line(&e));
                }
                done.store(true, std::sync::atomic::Ordering::SeqCst);
            });
        }
        if shot.done.load(std::sync::atomic::Ordering::SeqCst) && !shot.closing {
            shot.closing = true;
            if let Some(line) = self.frames.line() {
                println!("dexstudio gui: {line}");
            }
            if let Some(line) = &self.snap.live_view {
                println!("dexstudio gui: {line}");
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
        ctx.request_repaint();
    }
}

impl eframe::App for DexApp {
    /// The panels' own fill: they are drawn unfilled over it.
    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        let fill = match self.panel_fills {
            Some([dark, light]) => {
                if visuals.dark_mode {
                    dark
                } else {
                    light
                }
            }
            None => visuals.panel_fill,
        };
        fill.to_normalized_gamma_f32()
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        // Every panel's background is one layer of fill over the whole
        // window: under software rendering the frame time is set by the
        // pixels drawn (28 of 116 ms per frame at 1500 × 900 on lavapipe),
        // so the panels are drawn unfilled over a clear of their colour.
        if self.panel_fills.is_none() {
            let ctx = ui.ctx();
            let dark = ctx.style_of(egui::Theme::Dark).visuals.panel_fill;
            let light = ctx.style_of(egui::Theme::Light).visuals.panel_fill;
            self.panel_fills = Some([dark, light]);
            ctx.all_styles_mut(|s| s.visuals.panel_fill = egui::Color32::TRANSPARENT);
        }
        self.frames.begin();
        self.show(ui);
        self.frames.end();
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
