use super::*;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Int64Type};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dexstudio-lerobot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(partial_path(&d));
    d
}

fn spec(with_video: bool) -> DatasetSpec {
    DatasetSpec {
        fps: 10,
        robot_type: "inspire".into(),
        vectors: vec![
            VectorFeature {
                key: "observation.state".into(),
                names: vec!["a".into(), "b".into()],
            },
            VectorFeature {
                key: "action".into(),
                names: vec!["x".into()],
            },
        ],
        int_features: vec!["source_time_ns".into()],
        videos: if with_video {
            vec![ImageFeature {
                key: "observation.images.scene".into(),
                width: 8,
                height: 6,
            }]
        } else {
            Vec::new()
        },
        depths: if with_video {
            vec![ImageFeature {
                key: "observation.depth.scene".into(),
                width: 8,
                height: 6,
            }]
        } else {
            Vec::new()
        },
        info_extra: json!({"source": "test"}),
    }
}

fn episode(len: usize, task: &str, k: f32) -> EpisodeData {
    EpisodeData {
        task: task.into(),
        len,
        vectors: vec![
            (0..len * 2).map(|i| k + i as f32).collect(),
            (0..len).map(|i| -(i as f32)).collect(),
        ],
        ints: vec![(0..len as i64).map(|i| 1_000 + 50 * i).collect()],
        extra: vec![
            ("outcome".into(), Extra::Str("success".into())),
            ("trim_in_s".into(), Extra::OptF64(None)),
            ("phase_labels".into(), Extra::StrList(vec!["reach".into()])),
            ("phase_start_s".into(), Extra::F64List(vec![0.0])),
        ],
    }
}

fn ffmpeg() -> &'static Path {
    let p = Path::new("ffmpeg");
    if let Err(e) = check_ffmpeg(p) {
        panic!("the LeRobot export tests need ffmpeg (`./x test` installs it): {e}");
    }
    p
}

fn no_frames(_: &mut [StreamSink]) -> Result<()> {
    Ok(())
}

#[test]
fn tables_round_trip_through_the_parquet_reader() {
    let out = tmp("round-trip");
    let mut w = LeRobotWriter::create(&out, spec(false), false, Path::new("ffmpeg")).unwrap();
    w.write_episode(episode(3, "pick_place guava", 0.0), no_frames)
        .unwrap();
    w.write_episode(episode(2, "pick_place egg", 100.0), no_frames)
        .unwrap();
    w.write_episode(episode(1, "pick_place guava", 200.0), no_frames)
        .unwrap();
    let s = w.finish().unwrap();
    assert_eq!((s.episodes, s.frames, s.tasks), (3, 6, 2));
    assert!(!partial_path(&out).exists());

    let (schema, batches) = table::read(&out.join(DATA_PATH_0)).unwrap();
    let b = &batches[0];
    assert_eq!(b.num_rows(), 6);
    let state = b
        .column(schema.index_of("observation.state").unwrap())
        .as_fixed_size_list();
    assert_eq!(state.value_length(), 2);
    let v = state.values().as_primitive::<Float32Type>();
    assert_eq!(v.value(0), 0.0);
    assert_eq!(v.value(7), 101.0); // episode 1, frame 0, dimension b
    let col = |name: &str| {
        b.column(schema.index_of(name).unwrap())
            .as_primitive::<Int64Type>()
            .values()
            .to_vec()
    };
    assert_eq!(col("episode_index"), [0, 0, 0, 1, 1, 2]);
    assert_eq!(col("frame_index"), [0, 1, 2, 0, 1, 0]);
    assert_eq!(col("index"), [0, 1, 2, 3, 4, 5]);
    assert_eq!(col("task_index"), [0, 0, 0, 1, 1, 0]);
    assert_eq!(
        col("source_time_ns"),
        [1_000, 1_050, 1_100, 1_000, 1_050, 1_000]
    );
    let ts = b
        .column(schema.index_of("timestamp").unwrap())
        .as_primitive::<Float32Type>();
    assert_eq!(ts.value(2), 0.2);

    let (schema, batches) = table::read(&out.join(EPISODES_PATH)).unwrap();
    let b = &batches[0];
    let col = |name: &str| {
        b.column(schema.index_of(name).unwrap())
            .as_primitive::<Int64Type>()
            .values()
            .to_vec()
    };
    assert_eq!(col("dataset_from_index"), [0, 3, 5]);
    assert_eq!(col("dataset_to_index"), [3, 5, 6]);
    assert_eq!(col("length"), [3, 2, 1]);
    assert!(schema.index_of("outcome").is_ok());
    assert!(schema.index_of("phase_labels").is_ok());

    // The tasks with pandas' index metadata, so pandas restores them as the
    // index (LeRobot reads `tasks.iloc[i].name`).
    let (schema, batches) = table::read(&out.join(TASKS_PATH)).unwrap();
    let pandas: Value = serde_json::from_str(&schema.metadata()["pandas"]).unwrap();
    assert_eq!(pandas["index_columns"], json!(["__index_level_0__"]));
    let tasks = batches[0]
        .column(schema.index_of("__index_level_0__").unwrap())
        .as_string::<i32>();
    assert_eq!(tasks.value(0), "pick_place guava");
    assert_eq!(tasks.value(1), "pick_place egg");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn info_and_stats_have_lerobots_shape() {
    let out = tmp("info");
    let mut w = LeRobotWriter::create(&out, spec(true), false, ffmpeg()).unwrap();
    for (k, len) in [(0.0, 4usize), (50.0, 3)] {
        w.write_episode(episode(len, "t", k), |sinks| {
            for _ in 0..len {
                sinks[0].push_rgb8(&[(k as u8).wrapping_add(10); 8 * 6 * 3])?;
                sinks[1].push_depth_mm(&[1234; 8 * 6])?;
            }
            Ok(())
        })
        .unwrap();
    }
    w.finish().unwrap();
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 2);
    assert_eq!(info["total_frames"], 7);
    assert_eq!(info["total_tasks"], 1);
    assert_eq!(info["data_path"], DATA_PATH);
    assert_eq!(info["video_path"], VIDEO_PATH);
    let f = &info["features"];
    assert_eq!(f["observation.state"]["shape"], json!([2]));
    assert_eq!(f["observation.state"]["names"], json!(["a", "b"]));
    assert_eq!(f["observation.images.scene"]["dtype"], "video");
    assert_eq!(f["observation.images.scene"]["shape"], json!([6, 8, 3]));
    assert_eq!(f["timestamp"]["dtype"], "float32");
    assert_eq!(
        f["source_time_ns"],
        json!({"dtype": "int64", "shape": [1], "names": null})
    );
    assert!(
        f.get("observation.depth.scene").is_none(),
        "depth is no feature"
    );
    assert_eq!(
        info["dexstudio"]["depth"]["observation.depth.scene"]["codec"],
        "ffvhuff"
    );
    assert!(
        out.join(stream_file(StreamKind::Color, "observation.images.scene"))
            .is_file()
    );
    assert!(
        out.join(stream_file(StreamKind::Depth, "observation.depth.scene"))
            .is_file()
    );

    let stats: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("meta/stats.json")).unwrap())
            .unwrap();
    let a = &stats["action"];
    assert_eq!(a["min"], json!([-3.0]));
    assert_eq!(a["max"], json!([0.0]));
    assert_eq!(a["count"], json!([7]));
    let img = &stats["observation.images.scene"];
    assert_eq!(img["count"], json!([7]));
    assert_eq!(img["mean"].as_array().map(Vec::len), Some(3));
    let m = img["mean"][0][0][0].as_f64().unwrap();
    let want = (4.0 * 10.0 + 3.0 * 60.0) / 7.0 / 255.0;
    assert!((m - want).abs() < 1e-12, "{m} vs {want}");
    assert_eq!(stats["index"]["max"], json!([6.0]));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn an_existing_target_is_refused_unless_overwriting_a_dataset() {
    let out = tmp("exists");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let e = LeRobotWriter::create(&out, spec(false), false, Path::new("ffmpeg")).unwrap_err();
    assert!(e.to_string().contains("--overwrite"), "{e}");
    // Not a dataset: even --overwrite leaves it alone.
    let e = LeRobotWriter::create(&out, spec(false), true, Path::new("ffmpeg")).unwrap_err();
    assert!(e.to_string().contains("not a LeRobot dataset"), "{e}");
    assert!(out.join("notes.txt").exists());

    // A dataset is replaced, but only when the new one is complete.
    std::fs::remove_file(out.join("notes.txt")).unwrap();
    let mut w = LeRobotWriter::create(&out, spec(false), true, Path::new("ffmpeg")).unwrap();
    w.write_episode(episode(2, "first", 0.0), no_frames)
        .unwrap();
    w.finish().unwrap();
    let mut w = LeRobotWriter::create(&out, spec(false), true, Path::new("ffmpeg")).unwrap();
    w.write_episode(episode(5, "second", 0.0), no_frames)
        .unwrap();
    drop(w); // interrupted: the old dataset stays, the partial one is not it
    assert!(out.join("meta/info.json").exists());
    assert!(partial_path(&out).join(PARTIAL_MARKER).exists());
    assert!(!partial_path(&out).join("meta/info.json").exists());
    let mut w = LeRobotWriter::create(&out, spec(false), true, Path::new("ffmpeg")).unwrap();
    w.write_episode(episode(5, "second", 0.0), no_frames)
        .unwrap();
    assert_eq!(w.finish().unwrap().frames, 5);
    assert!(!partial_path(&out).exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_missing_ffmpeg_is_named() {
    let out = tmp("no-ffmpeg");
    let e = LeRobotWriter::create(&out, spec(true), false, Path::new("/nonexistent/ffmpeg"))
        .unwrap_err();
    let text = e.to_string();
    assert!(text.contains("install Debian's ffmpeg"), "{text}");
    assert!(!out.exists() && !partial_path(&out).exists());
}

#[test]
fn bad_episodes_are_refused() {
    let out = tmp("bad");
    let mut w = LeRobotWriter::create(&out, spec(false), false, Path::new("ffmpeg")).unwrap();
    let mut ep = episode(2, "t", 0.0);
    ep.vectors[0][1] = f32::NAN;
    let e = w.write_episode(ep, no_frames).unwrap_err().to_string();
    assert!(e.contains("non-finite") && e.contains("frame 0, b"), "{e}");
    let mut ep = episode(2, "t", 0.0);
    ep.vectors[1].pop();
    assert!(w.write_episode(ep, no_frames).is_err());
    w.write_episode(episode(2, "t", 0.0), no_frames).unwrap();
    let mut ep = episode(2, "t", 0.0);
    ep.extra.pop();
    let e = w.write_episode(ep, no_frames).unwrap_err().to_string();
    assert!(e.contains("extra columns"), "{e}");
    drop(w);
    std::fs::remove_dir_all(partial_path(&out)).unwrap();
}

#[test]
fn a_stream_short_of_frames_fails_the_export() {
    let out = tmp("short");
    let mut w = LeRobotWriter::create(&out, spec(true), false, ffmpeg()).unwrap();
    let e = w
        .write_episode(episode(2, "t", 0.0), |sinks| {
            sinks[0].push_rgb8(&[0; 8 * 6 * 3])?;
            sinks[1].push_depth_mm(&[0; 8 * 6])
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("got 1 frames"), "{e}");
    assert!(w.finish().is_err());
    assert!(!out.exists());
    std::fs::remove_dir_all(partial_path(&out)).unwrap();
}
