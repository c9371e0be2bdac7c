//! Snapshot tests of every panel (egui_kittest, rendered with wgpu on
//! software Vulkan; images in `app/tests/snapshots/`, regenerated with
//! `UPDATE_SNAPSHOTS=1`) from a live session run headless on the simulated
//! world, plus the commands the panels return and playback annotation.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;

use super::app::{DexApp, View};
use super::live::{InputKind, Live, LiveCommand, Snapshot};
use super::playback::Playback;
use super::ui::{self, UiCommand};
use crate::session::SessionCommand;
use crate::session::sim::SimTask;
use crate::session::stats::Summary;
use crate::session::workflow::RecCommand;

pub(super) fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexstudio-gui-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub(super) fn task() -> SimTask {
    SimTask {
        hand: "inspire".into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    }
}

/// 4.5 s of the scripted pick (lifting), cameras on; wall-clock timings
/// replaced by fixed values so the images do not depend on the machine.
pub(super) fn live_snapshot(name: &str) -> Snapshot {
    let mut live = Live::new(task(), InputKind::Scripted, None, true, temp(name), false).unwrap();
    for _ in 0..90 {
        live.step().unwrap();
    }
    let mut s = Snapshot::default();
    live.fill(&mut s, true);
    let fixed = |median, p99, max| Summary {
        median,
        p99,
        max,
        n: 90,
    };
    for (_, x) in &mut s.stages {
        *x = fixed(40.0, 90.0, 120.0);
    }
    s.tick = Some(fixed(400.0, 900.0, 1200.0));
    s.glove_to_command = Some(fixed(300.0, 700.0, 900.0));
    s.recording.out_dir = "dexstudio-data".into();
    s
}

pub(super) struct Panel {
    pub(super) snap: Snapshot,
    pub(super) hand: retarget::Hand,
    pub(super) form: ui::settings::SettingsForm,
    pub(super) textures: ui::cameras::CameraTextures,
    pub(super) camera: ui::hand_view::OrbitCamera,
    pub(super) commands: Vec<UiCommand>,
}

pub(super) fn panel(name: &str) -> Panel {
    let snap = live_snapshot(name);
    Panel {
        hand: snap.task.load_hand().unwrap(),
        form: ui::settings::SettingsForm::new(snap.task.clone(), true),
        snap,
        textures: Default::default(),
        camera: ui::scene_view::default_camera(),
        commands: Vec::new(),
    }
}

pub(super) fn harness(
    size: (f32, f32),
    state: Panel,
    draw: fn(&mut egui::Ui, &mut Panel) -> Vec<UiCommand>,
) -> Harness<'static, Panel> {
    Harness::builder()
        .with_size(egui::vec2(size.0, size.1))
        .wgpu()
        .build_ui_state(
            move |ui, p: &mut Panel| {
                let c = draw(ui, p);
                p.commands.extend(c);
            },
            state,
        )
}

pub(super) fn snapshot(
    name: &str,
    size: (f32, f32),
    draw: fn(&mut egui::Ui, &mut Panel) -> Vec<UiCommand>,
) {
    let mut h = harness(size, panel(name), draw);
    h.run();
    h.snapshot(name);
}

#[test]
fn snapshot_recording_panel() {
    snapshot("panel_recording", (360.0, 260.0), |ui, p| {
        ui::recording::show(ui, &p.snap)
    });
}

#[test]
fn snapshot_settings_panel() {
    snapshot("panel_settings", (360.0, 420.0), |ui, p| {
        ui::settings::show(ui, &p.snap, &mut p.form)
    });
}

#[test]
fn snapshot_status_panel() {
    snapshot("panel_status", (420.0, 520.0), |ui, p| {
        ui::status::show(ui, &p.snap)
    });
}

#[test]
fn snapshot_plots_panel() {
    snapshot("panel_plots", (440.0, 640.0), |ui, p| {
        ui::plots::show(ui, &p.snap, &p.hand, 1)
    });
}

#[test]
fn snapshot_latent_panel() {
    snapshot("panel_latent", (320.0, 100.0), |ui, p| {
        ui::latent::show(ui, &p.snap.psi)
    });
}

#[test]
fn snapshot_cameras_panel() {
    snapshot("panel_cameras", (420.0, 340.0), |ui, p| {
        ui::cameras::show(ui, &p.snap.cameras, &mut p.textures)
    });
}

#[test]
fn snapshot_scene_view() {
    snapshot("panel_scene", (640.0, 480.0), |ui, p| {
        let mut poses = retarget::LinkPoses::new(&p.hand.model);
        p.hand.model.forward_unchecked(&p.snap.q_rad, &mut poses);
        ui::scene_view::show(ui, &p.hand, &poses, &p.snap, &mut p.camera)
    });
}

#[test]
fn snapshot_live_window() {
    let snap = live_snapshot("live_window");
    assert_eq!(
        snap.cameras.len(),
        3,
        "scene, its object template and wrist cameras"
    );
    assert!(snap.history.len() >= 90);
    let mut h = Harness::builder()
        .with_size(egui::vec2(1500.0, 900.0))
        .wgpu()
        .build_ui_state(
            |ui, app: &mut DexApp| app.show(ui),
            DexApp::with_snapshot(snap).unwrap(),
        );
    h.run();
    h.snapshot("live_window");
}

#[test]
fn panels_return_commands_instead_of_calling_devices() {
    let mut h = Harness::builder()
        .with_size(egui::vec2(420.0, 1100.0))
        .build_ui_state(
            |ui, p: &mut Panel| {
                let c = ui::status::show(ui, &p.snap);
                p.commands.extend(c);
                let c = ui::recording::show(ui, &p.snap);
                p.commands.extend(c);
            },
            panel("commands"),
        );
    h.run();
    h.get_by_label("E-STOP (Esc)").click();
    h.run();
    h.get_by_label("start recording (R)").click();
    h.run();
    let c = &h.state().commands;
    assert!(
        c.iter().any(|c| matches!(
            c,
            UiCommand::Live(LiveCommand::Session(SessionCommand::EStop))
        )),
        "{c:?}"
    );
    assert!(
        c.iter()
            .any(|c| matches!(c, UiCommand::Live(LiveCommand::Record(RecCommand::Start)))),
        "{c:?}"
    );
}

#[test]
fn the_live_thread_records_switches_hands_and_stops() {
    let dir = temp("thread");
    let mut live = Live::new(task(), InputKind::Scripted, None, false, dir.clone(), false).unwrap();
    live.handle(LiveCommand::Record(RecCommand::Start));
    for _ in 0..40 {
        live.step().unwrap();
    }
    let scale = live.session().operator_scale();
    live.handle(LiveCommand::Record(RecCommand::Save(
        recorder::Outcome::Success,
    )));
    let mut s = Snapshot::default();
    live.fill(&mut s, true);
    assert_eq!(s.recording.saved.len(), 1, "{:?}", s.messages);
    assert_eq!(s.recording.quota_label, "1 / 50 inspire · pick_place");
    let episode = s.recording.saved[0].path.clone();
    // The scripted operator's hand was scaled to the reference, and the
    // episode says by how much.
    assert!((scale - 1.0).abs() > 1e-6, "scale {scale}");
    let meta = recorder::EpisodeReader::open(&episode)
        .unwrap()
        .meta()
        .unwrap();
    assert_eq!(meta.operator_scale, Some(scale));
    // Switching hand (and input) without restarting the app.
    live.handle(LiveCommand::Restart {
        task: Box::new(SimTask {
            hand: "wuji12".into(),
            ..task()
        }),
        input: InputKind::Manual,
        replay: None,
        cameras: false,
    });
    live.step().unwrap();
    live.fill(&mut s, true);
    assert_eq!(s.hand_name, "wuji12", "{:?}", s.messages);
    assert_eq!(s.q_rad.len(), 12, "wuji12: two fingers disabled");
    assert!(s.manual.is_some());
    // An unknown hand is refused with a message, the session goes on.
    live.handle(LiveCommand::Restart {
        task: Box::new(SimTask {
            hand: "nohand".into(),
            ..task()
        }),
        input: InputKind::Scripted,
        replay: None,
        cameras: false,
    });
    live.fill(&mut s, true);
    assert_eq!(s.hand_name, "wuji12");
    assert!(
        s.messages.last().unwrap().contains("nohand"),
        "{:?}",
        s.messages
    );
    // A replayed recording as the input.
    live.handle(LiveCommand::Restart {
        task: Box::new(task()),
        input: InputKind::Replay,
        replay: Some(episode),
        cameras: false,
    });
    for _ in 0..20 {
        live.step().unwrap();
    }
    live.fill(&mut s, true);
    assert_eq!(s.input, Some(InputKind::Replay), "{:?}", s.messages);
    // The replay runs the glove through the scale it was recorded with.
    assert_eq!(live.session().operator_scale(), scale);
    let glove = s.devices.iter().find(|d| d.kind == "glove").unwrap();
    assert_eq!(glove.name, "replayed glove");
    assert!(glove.status.samples >= 19, "{:?}", glove.status);
    let _ = std::fs::remove_dir_all(&dir);
}

fn recorded_episode(name: &str) -> PathBuf {
    let dir = temp(name);
    let report = crate::cli::record::run(&crate::cli::record::RecordArgs::test_args(
        "inspire", dir, 1,
    ))
    .unwrap();
    report.episodes[0].path.clone()
}

#[test]
fn snapshot_playback_panel_and_annotation_round_trip() {
    let path = recorded_episode("playback");
    let messages_before = recorder::EpisodeReader::open(&path)
        .unwrap()
        .channels()
        .iter()
        .filter(|c| c.topic != recorder::schema::topic::ANNOTATIONS)
        .map(|c| c.messages)
        .sum::<u64>();
    let mut p = Playback::open(&path).unwrap();
    p.seek(p.start_ns + 4_500_000_000);
    let mut h = Harness::builder()
        .with_size(egui::vec2(520.0, 560.0))
        .wgpu()
        .build_ui_state(
            |ui, p: &mut Playback| {
                let _ = ui::playback::show(ui, p);
            },
            p,
        );
    h.run();
    h.snapshot("panel_playback");

    // Annotate through the app's commands, then read it back.
    let mut app = DexApp::new(crate::gui::scene::HandScene::bundled("inspire").unwrap());
    use ui::playback::PlaybackCommand as P;
    app.apply(UiCommand::Playback(P::Open(path.clone())));
    assert_eq!(app.view, View::Playback);
    let pb = app.playback.as_ref().unwrap();
    let (t0, t1) = (pb.start_ns, pb.end_ns);
    app.apply(UiCommand::Playback(P::Seek(t0 + 3_000_000_000)));
    app.apply(UiCommand::Playback(P::SetSegmentLabel("grasp".into())));
    app.apply(UiCommand::Playback(P::MarkSegment));
    app.apply(UiCommand::Playback(P::Seek(t0 + 5_000_000_000)));
    app.apply(UiCommand::Playback(P::MarkSegment));
    app.apply(UiCommand::Playback(P::TrimIn));
    app.apply(UiCommand::Playback(P::Seek(t1)));
    app.apply(UiCommand::Playback(P::TrimOut));
    app.apply(UiCommand::Playback(P::SetOutcome(
        recorder::Outcome::Failure,
    )));
    app.apply(UiCommand::Playback(P::Save));
    assert!(
        app.playback
            .as_ref()
            .unwrap()
            .message
            .as_deref()
            .unwrap_or("")
            .starts_with("saved"),
        "{:?}",
        app.playback.as_ref().unwrap().message
    );
    let r = recorder::EpisodeReader::open(&path).unwrap();
    let a = r.annotations().unwrap().unwrap();
    assert_eq!(a.outcome, recorder::Outcome::Failure);
    assert_eq!(a.segments.len(), 1);
    assert_eq!(a.segments[0].label, "grasp");
    assert_eq!(a.segments[0].end_ns - a.segments[0].start_ns, 2_000_000_000);
    assert_eq!(a.trim_in_ns, Some(t0 + 5_000_000_000));
    assert_eq!(a.trim_out_ns, Some(t1));
    let messages_after = r
        .channels()
        .iter()
        .filter(|c| c.topic != recorder::schema::topic::ANNOTATIONS)
        .map(|c| c.messages)
        .sum::<u64>();
    assert_eq!(messages_before, messages_after);
    // A bad file is a clear error in the app, not a crash.
    app.apply(UiCommand::Playback(P::Open("/no/such/episode.mcap".into())));
    assert!(
        app.last_error
            .as_deref()
            .unwrap_or("")
            .contains("/no/such/episode.mcap")
    );
}

#[test]
fn a_double_tap_of_the_clutch_starts_and_saves_a_recording() {
    let dir = temp("tap");
    let mut live = Live::new(task(), InputKind::Manual, None, false, dir.clone(), false).unwrap();
    let tap = |live: &mut Live| {
        live.handle(LiveCommand::Session(SessionCommand::Clutch(true)));
        live.step().unwrap();
        live.handle(LiveCommand::Session(SessionCommand::Clutch(false)));
        live.step().unwrap();
    };
    tap(&mut live);
    assert!(!live.session().is_recording(), "one tap is the clutch");
    for _ in 0..20 {
        live.step().unwrap();
    }
    tap(&mut live);
    assert!(
        !live.session().is_recording(),
        "taps 1 s apart are two clutches"
    );
    tap(&mut live);
    assert!(live.session().is_recording());
    for _ in 0..20 {
        live.step().unwrap();
    }
    tap(&mut live);
    tap(&mut live);
    assert!(!live.session().is_recording());
    let mut s = Snapshot::default();
    live.fill(&mut s, true);
    assert_eq!(s.recording.saved.len(), 1, "{:?}", s.messages);
    assert_eq!(s.recording.saved[0].outcome, recorder::Outcome::Unlabelled);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Playback draws the episode's own scene: the title names its task and
/// object, the table and the object are in the 3-D view at the recorded
/// pose, and the fingertip forces have their directions.
#[test]
fn playback_draws_the_episodes_own_scene() {
    let path = recorded_episode("playback-scene");
    let mut p = Playback::open(&path).unwrap();
    assert!(!p.object_poses.is_empty(), "no /world/object poses");
    p.seek(p.start_ns + 4_500_000_000);
    let mut s = Snapshot::default();
    p.snapshot(&mut s);
    assert_eq!(s.scene_label.as_deref(), Some("pick_place · guava"));
    // The table and the guava's parts.
    let guava = devices::sim::ObjectKind::Guava.spec();
    assert_eq!(s.scene.len(), 1 + guava.parts.len());
    let (_, pose) = p
        .object_poses
        .iter()
        .rev()
        .find(|(t, _)| *t <= p.now_ns())
        .unwrap();
    let drawn = s.scene[1].part_in_world;
    let want = pose * guava.parts[0].part_in_object;
    assert!((drawn.translation.vector - want.translation.vector).norm() < 1e-9);
    // Mid-episode the guava is off its resting spot (the hand carries it).
    let (_, first) = p.object_poses[0];
    assert!(
        (pose.translation.vector - first.translation.vector).norm() > 0.01,
        "the object did not move"
    );
    assert!(s.fingers.iter().any(|f| f.force_n > 0.1), "{:?}", s.fingers);
    for f in &s.fingers {
        let [x, y, z] = f.force_in_root_n;
        assert!(((x * x + y * y + z * z).sqrt() - f.force_n).abs() < 1e-9);
    }
    // No policy drove it: no rollout view.
    assert!(s.rollout.is_none());
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}

/// A recorded rollout plays back with its chunks, as the live panel shows
/// them: the chunk at the playhead, the steps executed since its
/// observation, the ticks counted on `/latent`.
#[test]
fn playback_shows_a_recorded_rollouts_chunks() {
    use recorder::record::{PolicyChunk, Record};
    let dir = temp("playback-chunks");
    let path = dir.join("rollout.mcap");
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let layout = recorder::EpisodeLayout::for_hand(&hand, &[], "test");
    let meta = recorder::EpisodeMeta {
        hand: "inspire".into(),
        task: "reach_lift".into(),
        object: "egg".into(),
        operator: "policy tiny.safetensors".into(),
        ..Default::default()
    };
    let mut w =
        recorder::EpisodeWriter::create(&path, meta, layout, &recorder::RecorderConfig::default())
            .unwrap();
    let n = hand.model.dof_count();
    let state = devices::HandState::zeros(n);
    let dt = 50_000_000u64;
    for tick in 0..40u64 {
        let t = tick * dt;
        let mut psi = [0.0f32; 15];
        psi[0] = tick as f32 * 0.01;
        w.write(&Record::Latent { t_ns: t, psi }).unwrap();
        let mut st = state.clone();
        st.t_ns = t;
        w.write(&Record::hand_joints(&st, &vec![0.0; n], &vec![0.0; n]))
            .unwrap();
        if tick % 10 == 0 {
            let horizon = 12u32;
            let actions = (0..horizon * 24).map(|i| (i % 24) as f32 * 0.001).collect();
            w.write(&Record::PolicyChunk {
                t_ns: t,
                chunk: std::sync::Arc::new(PolicyChunk {
                    index: (tick / 10) as u32,
                    observation_tick: tick,
                    latency_ms: 40.0 + tick as f64,
                    horizon,
                    action_dim: 24,
                    executed: 10,
                    actions,
                }),
            })
            .unwrap();
        }
    }
    w.finish(recorder::Outcome::Success, None).unwrap();
    let mut p = Playback::open(&path).unwrap();
    assert_eq!(p.chunks.len(), 4);
    p.seek(25 * dt);
    let mut s = Snapshot::default();
    p.snapshot(&mut s);
    let r = s.rollout.as_ref().expect("a rollout view");
    assert_eq!(r.tick, 25);
    assert_eq!(r.chunk.as_ref().unwrap().index, 2);
    assert!((r.rate_hz - 20.0).abs() < 1e-6, "{}", r.rate_hz);
    // Executed since the chunk's observation at tick 20: ticks 20..=25.
    let ticks: Vec<u64> = r.executed.iter().map(|e| e.tick).collect();
    assert_eq!(ticks, (20..=25).collect::<Vec<_>>());
    assert!((r.executed[5].psi[0] - 0.25).abs() < 1e-6);
    assert_eq!(r.latency_ms_last, Some(60.0));
    assert_eq!(s.scene_label.as_deref(), Some("reach_lift · egg"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `dexstudio --lab assets/labs/all-sim.toml`: a simulated lab's session
/// on the world, on the lab's hand whatever the task said; rollouts and
/// tasks (the world's own series) refused with the command that runs them
/// on a lab.
#[test]
fn a_simulated_lab_runs_the_live_session_on_its_hand() {
    let lab_path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/labs/all-sim.toml");
    let lab = devices::lab::Lab::load(&lab_path).unwrap();
    let dir = temp("sim-lab");
    let wuji = SimTask {
        hand: "wuji".into(),
        ..task()
    };
    let mut live = Live::on_lab(lab, wuji, false, dir.clone(), false).unwrap();
    for _ in 0..20 {
        live.step().unwrap();
    }
    let mut snap = Snapshot::default();
    live.fill(&mut snap, true);
    assert_eq!(snap.hand_name, "inspire", "the lab's hand");
    assert!(!snap.scene.is_empty(), "the world's table and object");
    assert!(snap.t_s > 0.9, "{}", snap.t_s);
    let rollout = super::rollout::RolloutSettings {
        policy: dir.join("none.safetensors"),
        ..Default::default()
    };
    live.handle(LiveCommand::Rollout(
        super::rollout::RolloutCommand::Start {
            settings: rollout,
            task: None,
        },
    ));
    live.fill(&mut snap, true);
    let said = snap.messages.join("\n");
    assert!(said.contains("rollout --policy P --lab"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}
