//! Scenario: `dexstudio record` draws a new scene per episode; each file
//! carries its scene spec and the judge's verdict with its reason, and the
//! object's true pose on its own topic and as a `/tf` frame. The scripted
//! operator still lifts the guava with the inspire hand where the scene
//! puts it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use devices::sim::{ObjectKind, SceneSpec};
use dexstudio::cli::record::{RecordArgs, collect};
use dexstudio::session::sim::{SimSetup, SimTask};
use recorder::EpisodeReader;
use recorder::schema::topic;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("dexstudio-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn two_episodes_get_different_scenes_recorded_with_the_verdict() {
    let dir = temp_dir("scenes");
    let report = collect(
        &RecordArgs {
            scene_seed: Some(40),
            ..RecordArgs::test_args("inspire", dir.clone(), 2)
        },
        Default::default(),
    )
    .unwrap();
    assert_eq!(report.episodes.len(), 2);
    let mut scenes = Vec::new();
    for (i, e) in report.episodes.iter().enumerate() {
        let mut r = EpisodeReader::open(&e.path).unwrap();
        let meta = r.meta().unwrap();
        let scene = meta.scene.clone().expect("the scene spec in the metadata");
        let drawn = SceneSpec::draw(ObjectKind::Guava, 40 + i as u64);
        assert_eq!(scene.seed, Some(40 + i as u64));
        assert_eq!(scene.object_xy_m, drawn.object_xy_m);
        assert_eq!(scene.object_yaw_rad, drawn.object_yaw_rad);
        let verdict = meta.verdict.clone().expect("the verdict in the metadata");
        assert_eq!(verdict.success, meta.outcome == recorder::Outcome::Success);
        assert!(!verdict.reason.is_empty());
        assert_eq!(verdict.reason, e.verdict);
        // The object's true pose: its own topic, and a frame on /tf.
        let channels = r.channels();
        let poses = channels
            .iter()
            .find(|c| c.topic == topic::OBJECT_POSE)
            .map_or(0, |c| c.messages);
        assert!(poses > 100, "{poses} object poses");
        let tf = r.messages(&[topic::TF]).unwrap();
        let object_frames = tf
            .filter_map(Result::ok)
            .filter(|m| m.data.windows(6).any(|w| w == b"object"))
            .count();
        assert!(
            object_frames >= poses as usize,
            "{object_frames} object frames on /tf"
        );
        scenes.push(scene);
    }
    assert_ne!(scenes[0].object_xy_m, scenes[1].object_xy_m);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_scripted_operator_lifts_the_guava_on_shifted_scenes() {
    let dir = temp_dir("scenes-lift");
    // Seeds whose scenes put the guava well away from the nominal spot.
    let seeds: Vec<u64> = (0..200)
        .filter(|&s| {
            let xy = SceneSpec::draw(ObjectKind::Guava, s).object_xy_m;
            xy[0].hypot(xy[1]) > 0.04
        })
        .take(3)
        .collect();
    assert_eq!(seeds.len(), 3);
    for &s in &seeds {
        let report = collect(
            &RecordArgs {
                seed: s,
                scene_seed: Some(s),
                ..RecordArgs::test_args("inspire", dir.clone(), 1)
            },
            Default::default(),
        )
        .unwrap();
        let e = &report.episodes[0];
        let xy = SceneSpec::draw(ObjectKind::Guava, s).object_xy_m;
        assert!(
            e.verdict.starts_with("lifted") || e.verdict.starts_with("dropped"),
            "scene seed {s} at ({:.3}, {:.3}): {}",
            xy[0],
            xy[1],
            e.verdict
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_scene_off_the_table_is_refused_before_the_episode() {
    let mut scene = SceneSpec::nominal(ObjectKind::Guava);
    scene.object_xy_m = [0.58, 0.0];
    let task = SimTask {
        hand: "inspire".into(),
        object: ObjectKind::Guava,
        scene: Some(scene),
        ..SimTask::default()
    };
    let e = format!("{:#}", SimSetup::build(&task).unwrap_err());
    assert!(e.contains("table's edge"), "{e}");
}

#[test]
fn the_world_puts_the_object_where_the_scene_says_turned() {
    let scene = SceneSpec::draw(ObjectKind::Mango, 9);
    let task = SimTask {
        hand: "inspire".into(),
        object: ObjectKind::Mango,
        scene: Some(scene.clone()),
        ..SimTask::default()
    };
    let setup = SimSetup::build(&task).unwrap();
    let pose = setup
        .sim
        .with_world(|w| w.object_pose(setup.object))
        .unwrap();
    let want = scene.object_in_world();
    assert!((pose.translation.vector - want.translation.vector).norm() < 1e-9);
    assert!(pose.rotation.angle_to(&want.rotation) < 1e-9);
    // The operator turns its grasp with an elongated object.
    assert_eq!(task.operator_config().object_yaw_rad, scene.object_yaw_rad);
    assert_eq!(task.operator_config().object_xy_m, scene.object_xy_m);
    let start = setup.sim.with_world(|w| w.root_in_world());
    assert!(
        (start.translation.vector - scene.start_root_in_world.translation.vector).norm() < 1e-9
    );
}
