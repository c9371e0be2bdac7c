//! Scenario: two simulated episodes recorded with their cameras, exported
//! with `dexstudio export lerobot`, and loaded by the real PyPI `lerobot`
//! (`python/check_lerobot.py`: features, shapes, fps, counts, decoded
//! colour frames against the MCAP's, depth exact, tasks, stats against
//! numpy). Then the bad input: an existing target, a truncated episode,
//! episodes with different camera sets, resampling with `--fps`.
//!
//! `./x test` makes the LeRobot venv (cached outside the clone) and sets
//! `DEXSTUDIO_LEROBOT_PYTHON` and `DEXSTUDIO_REQUIRE_LEROBOT=1`, so a
//! missing reader fails the run. Without them the test looks for that
//! cache itself, and if there is none it still runs every Rust-side check
//! and fails only the Python part, with a note on how to get it, unless
//! `DEXSTUDIO_REQUIRE_LEROBOT=0` says to skip it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

use dexstudio::cli::export::{LerobotArgs, run_lerobot};
use dexstudio::cli::record::{CameraMode, RecordArgs, run};
use dexstudio::cli::sim::Task;

fn lerobot_python() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("DEXSTUDIO_LEROBOT_PYTHON") {
        return Ok(PathBuf::from(p));
    }
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .map(|c| c.join("dexstudio"));
    let found = cache
        .and_then(|c| std::fs::read_dir(c).ok())
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("lerobot-venv-"))
                && p.join(".dexstudio-complete").exists()
        })
        .max();
    found.map(|v| v.join("bin/python")).ok_or_else(|| {
        "no LeRobot venv: run ./x test (it makes one under ~/.cache/dexstudio), or set \
         DEXSTUDIO_LEROBOT_PYTHON to a Python with python/requirements-lerobot.txt installed"
            .to_string()
    })
}

/// The `/latent` log times from the first at which every exported stream
/// (end effector, contact, torque, each camera's colour and depth) has a
/// message, to the last: the ticks the export must make rows of.
fn exported_ticks(mcap: &Path, ds: &recorder::lerobot::LeRobotDataset) -> Vec<i64> {
    use recorder::schema::topic;
    let mut topics = vec![
        topic::END_EFFECTOR.to_string(),
        topic::CONTACT.into(),
        topic::TORQUE.into(),
    ];
    for v in &ds.videos {
        let cam = v.key.strip_prefix("observation.images.").unwrap();
        topics.push(topic::camera_color(cam));
        topics.push(topic::camera_depth(cam));
    }
    let mut wanted: Vec<&str> = topics.iter().map(String::as_str).collect();
    wanted.push(topic::LATENT);
    let mut reader = recorder::EpisodeReader::open(mcap).unwrap();
    let raw = reader.messages_by_topic(&wanted).unwrap();
    let first = topics.iter().map(|t| raw[t.as_str()][0].0).max().unwrap();
    raw[topic::LATENT]
        .iter()
        .map(|(t, _)| *t)
        .filter(|t| *t >= first)
        .map(|t| i64::try_from(t).unwrap())
        .collect()
}

fn args(paths: Vec<PathBuf>, out: &Path) -> LerobotArgs {
    LerobotArgs {
        paths,
        out: out.to_path_buf(),
        fps: None,
        only_success: false,
        episodes: None,
        overwrite: false,
        ffmpeg: PathBuf::from("ffmpeg"),
    }
}

#[test]
fn two_episodes_export_and_load_in_lerobot() {
    let base =
        std::env::temp_dir().join(format!("dexstudio-lerobot-export-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let rec = base.join("episodes");
    let report = run(&RecordArgs {
        task: Task::PickPlace,
        object: "guava".into(),
        cameras: CameraMode::Sync,
        ..RecordArgs::test_args("inspire", rec.clone(), 2)
    })
    .unwrap();
    assert_eq!(report.episodes.len(), 2);

    let out = base.join("lerobot");
    let r = run_lerobot(&args(vec![rec.clone()], &out)).unwrap();
    assert_eq!(r.summary.episodes, 2);
    assert!(r.skipped.is_empty(), "{:?}", r.skipped);
    // 20 Hz ticks, every tick a row: about the episodes' length × 20.
    let frames = r.summary.frames as f64;
    assert!(
        (frames - r.source_s * 20.0).abs() < 2.0 * 20.0,
        "{frames} rows for {} s",
        r.source_s
    );
    assert!(out.join("meta/info.json").is_file());
    assert!(!recorder::lerobot::partial_path(&out).exists());
    // Every tick from the first at which every stream has a message to the
    // last is a row, in order, its `source_time_ns` the tick's log time.
    let ds = recorder::lerobot::LeRobotDataset::open(&out).unwrap();
    let (sources, lengths) = (ds.strs("source_file").unwrap(), ds.i64s("length").unwrap());
    let (from, starts) = (
        ds.i64s("dataset_from_index").unwrap(),
        ds.i64s("source_start_ns").unwrap(),
    );
    let row_ns = ds.data_i64s("source_time_ns").unwrap();
    assert_eq!(row_ns.len(), r.summary.frames);
    for e in 0..ds.episode_count() {
        let ticks = exported_ticks(&rec.join(&sources[e]), &ds);
        assert_eq!(lengths[e] as usize, ticks.len(), "{}: rows", sources[e]);
        assert_eq!(starts[e], ticks[0], "{}: source_start_ns", sources[e]);
        let f = from[e] as usize;
        assert_eq!(
            row_ns[f..f + ticks.len()],
            ticks[..],
            "{}: source_time_ns",
            sources[e]
        );
    }

    // The real reader.
    let require = std::env::var("DEXSTUDIO_REQUIRE_LEROBOT").map_or(true, |v| v != "0");
    match lerobot_python() {
        Ok(py) => {
            let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../python/check_lerobot.py");
            let o = Command::new(&py)
                .arg(script)
                .arg(&out)
                .arg(&rec)
                .env("HF_HUB_OFFLINE", "1")
                .env("HF_HOME", base.join("hf-home"))
                .output()
                .unwrap_or_else(|e| panic!("running {}: {e}", py.display()));
            let stdout = String::from_utf8_lossy(&o.stdout);
            let stderr = String::from_utf8_lossy(&o.stderr);
            assert!(
                o.status.success(),
                "python/check_lerobot.py failed:\n{stdout}\n{stderr}"
            );
            assert!(stdout.contains("ok: 2 episodes"), "{stdout}");
            eprintln!("{stdout}");
        }
        Err(why) if require => panic!("{why} (DEXSTUDIO_REQUIRE_LEROBOT=0 skips this part)"),
        Err(why) => eprintln!("skipped the LeRobot reader check: {why}"),
    }

    // An existing target: refused, then replaced with --overwrite.
    let e = run_lerobot(&args(vec![rec.clone()], &out)).unwrap_err();
    assert!(format!("{e:#}").contains("--overwrite"), "{e:#}");

    // Resampled to 10 Hz: half the rows, still every episode.
    let r10 = run_lerobot(&LerobotArgs {
        fps: Some(10),
        overwrite: true,
        ..args(vec![rec.clone()], &out)
    })
    .unwrap();
    assert_eq!(r10.summary.episodes, 2);
    let half = r.summary.frames as f64 / 2.0;
    assert!(
        (r10.summary.frames as f64 - half).abs() <= 2.0,
        "{} vs {half}",
        r10.summary.frames
    );

    // A truncated episode is skipped with the reason; the rest exports.
    let mixed = base.join("with-truncated");
    std::fs::create_dir_all(&mixed).unwrap();
    let first = &report.episodes[0].path;
    std::fs::copy(first, mixed.join("a.mcap")).unwrap();
    let bytes = std::fs::read(first).unwrap();
    std::fs::write(mixed.join("b.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let out2 = base.join("lerobot2");
    let r2 = run_lerobot(&args(vec![mixed.clone()], &out2)).unwrap();
    assert_eq!(r2.summary.episodes, 1);
    assert_eq!(r2.skipped.len(), 1);
    assert!(r2.skipped[0].1.contains("truncated"), "{:?}", r2.skipped[0]);

    // An episode without cameras beside ones with: refused, naming them.
    let nocam = base.join("nocam");
    let nc = run(&RecordArgs {
        task: Task::PickPlace,
        object: "guava".into(),
        cameras: CameraMode::None,
        ..RecordArgs::test_args("inspire", nocam.clone(), 1)
    })
    .unwrap();
    let e = run_lerobot(&args(
        vec![first.clone(), nc.episodes[0].path.clone()],
        &base.join("lerobot3"),
    ))
    .unwrap_err();
    let text = format!("{e:#}");
    assert!(text.contains("mix camera sets"), "{text}");
    assert!(!base.join("lerobot3").exists());
    let _ = std::fs::remove_dir_all(&base);
}
