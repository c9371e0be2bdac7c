//! Scenario: `dexstudio record` collects three simulated demonstrations
//! headless through the full session loop (cameras included), and the
//! reader finds every stream, the labels and the quota in them. Then what
//! a run costs when things go wrong: a disk that fills mid-episode, a
//! writer that stalls, a signal, seeds that would wrap, `--out` on a file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

mod common;

use common::temp_dir;
use dexstudio::cli::record::{CameraMode, Hooks, RecordArgs, Stopped, collect, run};
use dexstudio::cli::sim::Task;
use recorder::EpisodeReader;
use recorder::schema::{topic, v1};

#[test]
fn three_recorded_episodes_read_back_complete() {
    let dir = std::env::temp_dir().join(format!("dexstudio-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let report = run(&RecordArgs {
        task: Task::PickPlace,
        object: "guava".into(),
        cameras: CameraMode::Sync,
        quota: 50,
        ..RecordArgs::test_args("inspire", dir.clone(), 3)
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
        // Each episode runs its own operator's script (9–12 s) and 0.5 s.
        assert!(span_s > 9.0, "{span_s}");
        let channels = r.channels();
        let count = |t: &str| common::message_count(&channels, t);
        common::assert_streams(
            &channels,
            &[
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
            ],
            &e.path.display().to_string(),
        );
        // One hand state per 20 Hz tick; every camera frame at 30 Hz.
        let ticks = count(topic::HAND_JOINTS) as f64;
        assert!(
            (ticks - span_s * 20.0).abs() <= 2.0,
            "{ticks} ticks in {span_s} s"
        );
        for cam in ["scene", "scene_template", "wrist"] {
            let frames = count(&format!("/camera/{cam}/color")) as f64;
            assert!(
                (frames - span_s * 30.0).abs() <= 3.0,
                "{cam}: {frames} frames in {span_s} s"
            );
            assert_eq!(frames as u64, count(&format!("/camera/{cam}/depth")));
        }
        // Commands inside the limits, τ from the calibration.
        let joints = r
            .read_topic::<v1::HandJointState>(topic::HAND_JOINTS)
            .unwrap();
        common::assert_commands_within_limits(&joints, &hand);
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
    // Scene, its object-template crop (96 × 96) and wrist.
    assert_eq!(snap.cameras.len(), 3);
    for f in &snap.cameras {
        let side = if f.camera == "scene_template" {
            96 * 96
        } else {
            320 * 240
        };
        assert_eq!(f.rgb.len(), side * 3, "{}", f.camera);
        assert!(f.t_ns <= p.now_ns() && f.t_ns + 40_000_000 > p.now_ns());
    }
    let catalog = recorder::catalog::Catalog::scan(&dir, |_, _| {}).unwrap();
    assert_eq!(catalog.episodes.len(), 3);
    assert!(catalog.problems.is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `.mcap` files in `dir`.
fn episode_files(dir: &Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |d| {
        d.filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.path().extension() == Some("mcap".as_ref()))
        })
        .count()
    })
}

/// A disk for one episode: a real file that, once the episode's simulated
/// clock (`now_ns`, set by the progress hook) reaches `full_from_ns`, fails
/// every write with "no space left"; or, while `gate` is shut after the
/// header, stalls every write (a hung disk).
struct Disk {
    file: File,
    now_ns: Arc<AtomicU64>,
    full_from_ns: u64,
    failed_at_ns: Arc<AtomicU64>,
    gate: Option<Arc<AtomicBool>>,
}

impl Write for Disk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let now = self.now_ns.load(Ordering::SeqCst);
        if now >= self.full_from_ns {
            let _ = self.failed_at_ns.compare_exchange(
                u64::MAX,
                now,
                Ordering::SeqCst,
                Ordering::SeqCst,
            );
            return Err(std::io::ErrorKind::StorageFull.into());
        }
        if let Some(gate) = &self.gate {
            // Past the header (written before the first step); a minute
            // bounds it should the test go wrong.
            let mut waited_ms = 0;
            while now > 0 && !gate.load(Ordering::SeqCst) && waited_ms < 60_000 {
                std::thread::sleep(std::time::Duration::from_millis(1));
                waited_ms += 1;
            }
        }
        self.file.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Disk {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.file.seek(pos)
    }
}

/// Hooks whose episode `which` is written to a [`Disk`]; the progress hook
/// keeps the disk's clock (time into the episode).
fn disk_hooks(
    which: usize,
    full_from_s: f64,
    gate: Option<Arc<AtomicBool>>,
) -> (Hooks, Arc<AtomicU64>) {
    let now_ns = Arc::new(AtomicU64::new(0));
    let failed_at_ns = Arc::new(AtomicU64::new(u64::MAX));
    let (now, failed) = (Arc::clone(&now_ns), Arc::clone(&failed_at_ns));
    let mut start: Option<(usize, u64)> = None;
    let hooks = Hooks {
        sink: Some(Box::new(move |i: usize, path: &Path| {
            let file = File::options().write(true).create_new(true).open(path)?;
            if i != which {
                return Ok(Box::new(file) as Box<dyn dexstudio::session::EpisodeSink>);
            }
            now.store(0, Ordering::SeqCst);
            Ok(Box::new(Disk {
                file,
                now_ns: Arc::clone(&now),
                full_from_ns: (full_from_s * 1e9) as u64,
                failed_at_ns: Arc::clone(&failed),
                gate: gate.clone(),
            }))
        })),
        progress: Some(Box::new({
            let now = Arc::clone(&now_ns);
            move |i, session| {
                let t = session.now_ns();
                let t0 = match start {
                    Some((j, t0)) if j == i => t0,
                    _ => {
                        start = Some((i, t));
                        t
                    }
                };
                if i == which {
                    // At least 1 ns: the header was written at 0.
                    now.store((t - t0).max(1), Ordering::SeqCst);
                }
            }
        })),
        ..Hooks::default()
    };
    (hooks, failed_at_ns)
}

/// D7: the disk fills 3 s into the second of three episodes. The session
/// sees the write error within about a second of simulated time (the
/// writer's flush interval and a step), stops that episode there, keeps its
/// file, starts no third, and the report lists the one saved before.
#[test]
fn a_full_disk_stops_the_episode_within_a_second_and_keeps_what_was_saved() {
    let dir = temp_dir("record-full");
    let (hooks, failed_at_ns) = disk_hooks(1, 3.0, None);
    let report = collect(&RecordArgs::test_args("inspire", dir.clone(), 3), hooks).unwrap();
    // The first write after the disk filled comes with the writer's next
    // flush (at most 1 s of log time later).
    let failed_at_s = failed_at_ns.load(Ordering::SeqCst) as f64 * 1e-9;
    assert!((3.0..4.2).contains(&failed_at_s), "{failed_at_s}");
    let Some(Stopped::WriteFailed {
        episode,
        path,
        error,
        at_s,
    }) = &report.stopped
    else {
        panic!("{:?}", report.stopped);
    };
    assert_eq!(*episode, 1);
    // Seen within the writer's lag and a step after the failed write
    // (20 Hz: 0.05 s a step), not at the end of the episode.
    let lag_s = (dexstudio::session::RECORDER_LAG_STEPS + 2) as f64 * 0.05;
    assert!(
        *at_s >= failed_at_s && *at_s <= failed_at_s + lag_s,
        "the write failed {failed_at_s} s into the episode, seen at {at_s} s"
    );
    assert!(error.contains(&std::io::Error::from(std::io::ErrorKind::StorageFull).to_string()));
    assert_eq!(report.episodes.len(), 2, "{:?}", report.episodes);
    let (saved, cut) = (&report.episodes[0], &report.episodes[1]);
    assert!(saved.complete && saved.outcome != "write_failed");
    assert_eq!(
        EpisodeReader::open(&saved.path)
            .unwrap()
            .meta()
            .unwrap()
            .seed,
        Some(0)
    );
    assert_eq!(
        (cut.outcome.as_str(), cut.complete),
        ("write_failed", false)
    );
    assert_eq!(&cut.path, path);
    assert!(std::fs::metadata(path).unwrap().len() > 0, "kept on disk");
    assert_eq!(episode_files(&dir), 2, "no episode after the failed one");
    let failure = report.verdict().unwrap_err();
    assert_eq!(failure.exit_code, 1);
    for part in [
        "episode 2",
        "1 episode(s) saved (listed above)",
        "dexstudio repair",
    ] {
        assert!(
            failure.message.contains(part),
            "{part}: {}",
            failure.message
        );
    }
    assert!(failure.message.contains(&path.display().to_string()));
    let _ = std::fs::remove_dir_all(&dir);
}

/// D8: 500 Hz without cameras, headless, on a queue that holds only a few
/// ticks: the session waits for the writer, so nothing is dropped and every
/// tick is in the file.
#[test]
fn a_headless_500_hz_recording_drops_nothing() {
    let dir = temp_dir("record-500");
    let mut args = RecordArgs::test_args("inspire", dir.clone(), 1);
    args.rate_hz = 500.0;
    let hooks = Hooks {
        config: Some(Box::new(|c: &mut dexstudio::session::SessionConfig| {
            c.recorder.queue_capacity = 64;
        })),
        ..Hooks::default()
    };
    let report = collect(&args, hooks).unwrap();
    assert_eq!(report.recorder_dropped, 0);
    assert!(report.verdict().is_ok(), "{:?}", report.verdict());
    let e = &report.episodes[0];
    assert_eq!((e.dropped, e.complete), (0, true));
    let r = EpisodeReader::open(&e.path).unwrap();
    let ticks = r
        .channels()
        .iter()
        .find(|c| c.topic == topic::HAND_JOINTS)
        .map_or(0, |c| c.messages) as f64;
    assert!(
        (ticks - e.recorded_s * 500.0).abs() <= 2.0,
        "{ticks} ticks in {} s",
        e.recorded_s
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// D8: a writer that stalls (a hung disk) while the loop does not wait for
/// it drops records, and the run fails saying so.
#[test]
fn a_dropped_record_fails_the_run() {
    let dir = temp_dir("record-drop");
    let gate = Arc::new(AtomicBool::new(false));
    let (mut hooks, _) = disk_hooks(0, f64::INFINITY, Some(Arc::clone(&gate)));
    hooks.config = Some(Box::new(|c: &mut dexstudio::session::SessionConfig| {
        c.recorder.queue_capacity = 16;
        c.recorder_wait = None;
    }));
    let mut progress = hooks.progress.take().unwrap();
    hooks.progress = Some(Box::new(move |i, session| {
        progress(i, session);
        // Once records were dropped, let the disk go on.
        if session.stats().recorder_dropped > 0 {
            gate.store(true, Ordering::SeqCst);
        }
    }));
    let report = collect(&RecordArgs::test_args("inspire", dir.clone(), 1), hooks).unwrap();
    assert!(report.recorder_dropped > 0);
    assert!(report.episodes[0].complete);
    let failure = report.verdict().unwrap_err();
    assert_eq!(failure.exit_code, 1);
    assert!(failure.message.contains("dropped"), "{}", failure.message);
    let _ = std::fs::remove_dir_all(&dir);
}

/// D18: seeds that would pass u64::MAX are refused before anything is
/// written (they used to wrap to 0).
#[test]
fn seeds_that_would_wrap_are_refused() {
    let dir = temp_dir("record-seed");
    let mut args = RecordArgs::test_args("inspire", dir.clone(), 2);
    args.seed = u64::MAX;
    let e = format!("{:#}", collect(&args, Hooks::default()).unwrap_err());
    assert!(e.contains("--seed 18446744073709551614 or less"), "{e}");
    assert!(!dir.exists());
}

/// D21: `--out` naming a file says which and what to give instead.
#[test]
fn out_on_a_file_says_it_wants_a_directory() {
    let file = temp_dir("record-out-file");
    std::fs::write(&file, "not a directory").unwrap();
    let args = RecordArgs::test_args("inspire", file.clone(), 1);
    let e = format!("{:#}", collect(&args, Hooks::default()).unwrap_err());
    assert!(e.contains(&file.display().to_string()), "{e}");
    assert!(e.contains("give a directory"), "{e}");
    let _ = std::fs::remove_file(&file);
}

/// D19: SIGTERM or SIGINT during `record` (the binary): the episode in
/// progress is finished, complete and labelled interrupted, the report is
/// printed and the exit status is 128 + the signal.
#[test]
fn a_signal_finishes_the_episode_as_interrupted_and_exits_128_plus_it() {
    for (signal, code) in [("TERM", 143), ("INT", 130)] {
        let dir = temp_dir(&format!("record-sig{signal}"));
        let child = std::process::Command::new(env!("CARGO_BIN_EXE_dexstudio"))
            .args(["record", "--hand", "inspire", "--cameras", "none", "--json"])
            // More episodes than it can finish before the signal lands,
            // however fast the machine.
            .args(["--episodes", "50", "--out"])
            .arg(&dir)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // The first episode's file exists once its recording started (the
        // handlers are installed before).
        let mut polls = 0;
        while episode_files(&dir) == 0 {
            assert!(polls < 120_000, "no episode started");
            std::thread::sleep(std::time::Duration::from_millis(1));
            polls += 1;
        }
        let kill = std::process::Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{stderr}");
        assert!(stderr.contains("interrupted"), "{stderr}");
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["stopped"]["kind"], "signal", "{report}");
        let episodes = report["episodes"].as_array().unwrap();
        let last = episodes.last().unwrap();
        assert_eq!(last["outcome"], "interrupted", "{report}");
        assert_eq!(last["complete"], true);
        let path = PathBuf::from(last["path"].as_str().unwrap());
        let r = EpisodeReader::open(&path).unwrap();
        assert_eq!(r.meta().unwrap().outcome, recorder::Outcome::Unlabelled);
        let note = r.annotations().unwrap().unwrap().note;
        assert!(note.contains("interrupted by SIG"), "{note}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// D21: a recording onto an existing file names it and says what to do
/// (it said only "File exists", twice).
#[test]
fn recording_onto_an_existing_file_says_what_to_do() {
    let path = temp_dir("record-exists.mcap");
    std::fs::write(&path, "an earlier take").unwrap();
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let layout = recorder::EpisodeLayout::for_hand(&hand, &[], "none");
    let e = recorder::Recorder::start(
        &path,
        recorder::EpisodeMeta::default(),
        layout,
        recorder::RecorderConfig::default(),
    )
    .unwrap_err();
    let e = dexstudio::cli::error_line(&anyhow::Error::new(e).context("starting the recording"));
    assert!(e.contains(&path.display().to_string()), "{e}");
    assert!(e.contains("choose a new name"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), b"an earlier take");
    let _ = std::fs::remove_file(&path);
}

/// D7, the session's side (what the GUI shows): a writer that fails is
/// seen by the next step as the session's recording fault, and nothing is
/// queued after it.
#[test]
fn the_session_shows_a_failed_writer_and_stops_logging() {
    use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
    let setup = SimSetup::build(&SimTask {
        hand: "inspire".into(),
        ..SimTask::default()
    })
    .unwrap();
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    let mut session = setup
        .session(devices, false, dexstudio::session::SessionConfig::default())
        .unwrap();
    let dir = temp_dir("record-session-fault");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("e.mcap");
    let now_ns = Arc::new(AtomicU64::new(0));
    let disk = Disk {
        file: File::create(&path).unwrap(),
        now_ns: Arc::clone(&now_ns),
        full_from_ns: 1,
        failed_at_ns: Arc::new(AtomicU64::new(u64::MAX)),
        gate: None,
    };
    session
        .start_recording_on(disk, &path, recorder::EpisodeMeta::default())
        .unwrap();
    // The header is on disk; from now on every write fails.
    now_ns.store(1, Ordering::SeqCst);
    let mut steps = 0;
    while session.recording_fault().is_none() {
        assert!(steps < 20 * 3, "no fault after {steps} steps");
        session.step().unwrap();
        steps += 1;
    }
    let fault = session.recording_fault().unwrap().to_owned();
    assert!(fault.contains(&path.display().to_string()), "{fault}");
    let queued = session.recorder_stats().unwrap().enqueued;
    for _ in 0..10 {
        session.step().unwrap();
    }
    assert_eq!(session.recorder_stats().unwrap().enqueued, queued);
    assert_eq!(session.recording_fault(), Some(fault.as_str()));
    assert!(
        session
            .take_recording()
            .unwrap()
            .finish(recorder::Outcome::Unlabelled, None)
            .is_err()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
