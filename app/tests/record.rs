//! Scenario: `dexstudio record` collects three simulated demonstrations
//! headless through the full session loop (cameras included), and the
//! reader finds every stream, the labels and the quota in them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use dexstudio::cli::record::{CameraMode, RecordArgs, run};
use dexstudio::cli::sim::Task;
use recorder::EpisodeReader;
use recorder::schema::{topic, v1};

#[test]
fn three_recorded_episodes_read_back_complete() {
    let dir = std::env::temp_dir().join(format!("dexstudio-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let report = run(&RecordArgs {
        hand: "inspire".into(),
        task: Task::PickPlace,
        object: "guava".into(),
        episodes: 3,
        out: dir.clone(),
        seed: 0,
        rate_hz: 20.0,
        cameras: CameraMode::Sync,
        ideal_torque: false,
        raw_keypoints: false,
        force_n: None,
        quota: 50,
        json: true,
    })
    .unwrap();
    assert_eq!(report.episodes.len(), 3);
    assert_eq!(report.recorder_dropped, 0);
    assert!(report.glove_to_command_p99_us > 0.0);
    let successes = report
        .episodes
        .iter()
        .filter(|e| e.outcome == "success")
        .count();
    assert!(successes >= 2, "{:?}", report.episodes);
    assert_eq!(
        report.quota,
        format!("{successes} / 50 inspire · pick_place")
    );
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    for (i, e) in report.episodes.iter().enumerate() {
        let mut r = EpisodeReader::open(&e.path).unwrap();
        let meta = r.meta().unwrap();
        assert_eq!(meta.hand, "inspire");
        assert_eq!(meta.task, "pick_place");
        assert_eq!(meta.object, "guava");
        assert_eq!(meta.operator, "scripted");
        assert_eq!(meta.seed, Some(i as u64));
        assert_eq!(meta.outcome.name(), e.outcome);
        assert!(
            meta.calibration_id.starts_with("inspire"),
            "{}",
            meta.calibration_id
        );
        let span_s = (meta.end_ns.unwrap() - meta.start_ns) as f64 * 1e-9;
        assert!(span_s > 10.0, "{span_s}");
        let channels = r.channels();
        let count = |t: &str| {
            channels
                .iter()
                .find(|c| c.topic == t)
                .map_or(0, |c| c.messages)
        };
        for t in [
            topic::GLOVE,
            topic::TRACKER,
            topic::LATENT,
            topic::HAND_JOINTS,
            topic::TORQUE,
            topic::CONTACT,
            topic::FINGERTIPS,
            topic::END_EFFECTOR,
            topic::WRIST_WRENCH,
            topic::PEDAL,
            topic::CONTROLLER,
            topic::PHASE,
            topic::FAULTS,
            topic::TF,
        ] {
            assert!(count(t) > 0, "{t} empty in {}", e.path.display());
        }
        // One hand state per 20 Hz tick; every camera frame at 30 Hz.
        let ticks = count(topic::HAND_JOINTS) as f64;
        assert!(
            (ticks - span_s * 20.0).abs() <= 2.0,
            "{ticks} ticks in {span_s} s"
        );
        for cam in ["scene", "wrist"] {
            let frames = count(&format!("/camera/{cam}/color")) as f64;
            assert!(
                (frames - span_s * 30.0).abs() <= 3.0,
                "{cam}: {frames} frames in {span_s} s"
            );
            assert_eq!(frames as u64, count(&format!("/camera/{cam}/depth")));
        }
        // Commands inside the limits, τ from the calibration.
        for (_, m) in r
            .read_topic::<v1::HandJointState>(topic::HAND_JOINTS)
            .unwrap()
        {
            for (q, d) in m.q_cmd_rad.iter().zip(&hand.model.dofs) {
                assert!(*q >= d.lower - 1e-9 && *q <= d.upper + 1e-9);
            }
        }
        let phases: Vec<String> = r
            .read_topic::<v1::TaskPhase>(topic::PHASE)
            .unwrap()
            .into_iter()
            .map(|(_, p)| p.phase)
            .collect();
        assert!(
            phases.iter().any(|p| p == "grasp") && phases.iter().any(|p| p == "place"),
            "{phases:?}"
        );
        // The replay devices load it.
        let rec = recorder::replay::Recording::load(&mut r).unwrap();
        assert_eq!(rec.hand.dof_count(), 6);
    }
    // Playback shows the recorded colour frames at the playhead.
    let mut p = dexstudio::gui::playback::Playback::open(&report.episodes[0].path).unwrap();
    p.seek(p.start_ns + 5_000_000_000);
    let mut snap = dexstudio::gui::live::Snapshot::default();
    p.snapshot(&mut snap);
    assert_eq!(snap.cameras.len(), 2);
    for f in &snap.cameras {
        assert_eq!(f.rgb.len(), 320 * 240 * 3, "{}", f.camera);
        assert!(f.t_ns <= p.now_ns() && f.t_ns + 40_000_000 > p.now_ns());
    }
    let catalog = recorder::catalog::Catalog::scan(&dir, |_, _| {}).unwrap();
    assert_eq!(catalog.episodes.len(), 3);
    assert!(catalog.problems.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}
