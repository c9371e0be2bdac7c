//! Scenario: two simulated episodes recorded with their cameras, exported
//! with `dexstudio export lerobot`, imported back with `dexstudio import
//! lerobot`, and every exported stream of the imported MCAP compared with
//! the original's at the exported ticks: ψ, contact and torque to f32
//! rounding, the poses through the 6-D rotation to 1e-5, depth exact,
//! colour within the H.264 tolerance of the export test (mean absolute
//! error < 8/255), the phases, metadata and annotations equal. Then the
//! refusals: a dataset that is not dexstudio's, an existing target.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use dexstudio::cli::export::{LerobotArgs, run_lerobot};
use dexstudio::cli::import::{ImportLerobotArgs, run_lerobot as run_import};
use dexstudio::cli::record::{CameraMode, RecordArgs, run};
use dexstudio::cli::sim::Task;
use recorder::schema::{topic, v1};
use recorder::{Annotations, EpisodeReader, Outcome, Segment};

fn import_args(dataset: &Path, out: &Path) -> ImportLerobotArgs {
    ImportLerobotArgs {
        dataset: dataset.to_path_buf(),
        out: out.to_path_buf(),
        overwrite: false,
        ffmpeg: PathBuf::from("ffmpeg"),
    }
}

/// The latest of `msgs` at or before `t`.
fn latest<T>(msgs: &[(u64, T)], t: u64) -> &(u64, T) {
    let i = msgs.partition_point(|(x, _)| *x <= t);
    assert!(i > 0, "no message at or before {t}");
    &msgs[i - 1]
}

fn quat(p: &v1::Pose) -> nalgebra::UnitQuaternion<f64> {
    let q = p.orientation.as_ref().unwrap();
    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z))
}

fn assert_pose_close(a: &v1::Pose, b: &v1::Pose, what: &str) {
    let (pa, pb) = (
        a.position_m.as_ref().unwrap(),
        b.position_m.as_ref().unwrap(),
    );
    for (x, y) in [(pa.x, pb.x), (pa.y, pb.y), (pa.z, pb.z)] {
        assert!(
            (x - y).abs() <= 1e-6 * x.abs().max(1.0),
            "{what}: {x} vs {y}"
        );
    }
    let angle = quat(a).angle_to(&quat(b));
    assert!(angle < 1e-5, "{what}: rotations {angle} rad apart");
}

/// `b` is `a` rounded to f32 (what the export stores), exactly.
fn assert_f32(a: f64, b: f64, what: &str) {
    assert_eq!(f64::from(a as f32), b, "{what}");
}

/// Per camera, its raw messages on one stream.
type CameraFrames = Vec<(String, Vec<(u64, Vec<u8>)>)>;

struct Episode {
    reader: EpisodeReader,
    latent: Vec<(u64, v1::Latent)>,
    ee: Vec<(u64, v1::EndEffector)>,
    contact: Vec<(u64, v1::Contact)>,
    torque: Vec<(u64, v1::JointTorque)>,
    phase: Vec<(u64, v1::TaskPhase)>,
    color: CameraFrames,
    depth: CameraFrames,
}

fn load(path: &Path, cameras: &[&str]) -> Episode {
    let mut reader = EpisodeReader::open(path).unwrap();
    let color_topics: Vec<String> = cameras.iter().map(|c| topic::camera_color(c)).collect();
    let depth_topics: Vec<String> = cameras.iter().map(|c| topic::camera_depth(c)).collect();
    let mut topics = vec![
        topic::LATENT,
        topic::END_EFFECTOR,
        topic::CONTACT,
        topic::TORQUE,
        topic::PHASE,
    ];
    topics.extend(color_topics.iter().map(String::as_str));
    topics.extend(depth_topics.iter().map(String::as_str));
    let mut raw = reader.messages_by_topic(&topics).unwrap();
    let mut take = |t: &str| raw.remove(t).unwrap_or_default();
    let latent = reader
        .decode_topic(topic::LATENT, &take(topic::LATENT))
        .unwrap();
    let ee = reader
        .decode_topic(topic::END_EFFECTOR, &take(topic::END_EFFECTOR))
        .unwrap();
    let contact = reader
        .decode_topic(topic::CONTACT, &take(topic::CONTACT))
        .unwrap();
    let torque = reader
        .decode_topic(topic::TORQUE, &take(topic::TORQUE))
        .unwrap();
    let phase = reader
        .decode_topic(topic::PHASE, &take(topic::PHASE))
        .unwrap();
    let color = cameras
        .iter()
        .zip(&color_topics)
        .map(|(c, t)| (c.to_string(), take(t)))
        .collect();
    let depth = cameras
        .iter()
        .zip(&depth_topics)
        .map(|(c, t)| (c.to_string(), take(t)))
        .collect();
    Episode {
        reader,
        latent,
        ee,
        contact,
        torque,
        phase,
        color,
        depth,
    }
}

/// The phase labels as they change, with their times.
fn phase_changes(p: &[(u64, v1::TaskPhase)]) -> Vec<(u64, String)> {
    let mut out: Vec<(u64, String)> = Vec::new();
    for (t, m) in p {
        if out.last().map(|(_, l)| l) != Some(&m.phase) {
            out.push((*t, m.phase.clone()));
        }
    }
    out
}

fn compare(orig: &Path, imported: &Path, cameras: &[&str], fps: f64) {
    let o = load(orig, cameras);
    let i = load(imported, cameras);
    let what = orig.display().to_string();

    let (mo, mi) = (o.reader.meta().unwrap(), i.reader.meta().unwrap());
    assert_eq!(
        (
            &mo.hand,
            &mo.task,
            &mo.object,
            &mo.operator,
            mo.outcome,
            mo.seed
        ),
        (
            &mi.hand,
            &mi.task,
            &mi.object,
            &mi.operator,
            mi.outcome,
            mi.seed
        ),
        "{what}: metadata"
    );
    assert_eq!(
        mo.verdict.as_ref().map(|v| &v.reason),
        mi.verdict.as_ref().map(|v| &v.reason),
        "{what}: verdict reason"
    );
    assert_eq!(mo.outcome, mi.outcome, "{what}: outcome");
    let ao = o.reader.annotations().unwrap().unwrap_or_default();
    let ai = i.reader.annotations().unwrap().unwrap_or_default();
    assert_eq!(
        (&ao.segments, ao.trim_in_ns, ao.trim_out_ns, &ao.note),
        (&ai.segments, ai.trim_in_ns, ai.trim_out_ns, &ai.note),
        "{what}: annotations"
    );

    // At the default fps (the session's tick rate) every tick from the
    // first at which every exported stream has a message to the last is a
    // row, and comes back at exactly its recorded log time.
    assert_eq!(fps, 20.0, "{what}: the session's tick rate");
    let mut first = vec![o.ee[0].0, o.contact[0].0, o.torque[0].0];
    first.extend(o.color.iter().chain(&o.depth).map(|(_, m)| m[0].0));
    let first = first.into_iter().max().unwrap();
    let ticks: Vec<u64> = o
        .latent
        .iter()
        .map(|(t, _)| *t)
        .filter(|t| *t >= first)
        .collect();
    let rows = ticks.len();
    let times: Vec<u64> = i.latent.iter().map(|(t, _)| *t).collect();
    assert_eq!(times, ticks, "{what}: the rows' log times");
    for (name, n) in [
        (topic::END_EFFECTOR, i.ee.len()),
        (topic::CONTACT, i.contact.len()),
        (topic::TORQUE, i.torque.len()),
    ] {
        assert_eq!(n, rows, "{what}: {name} messages");
    }
    let mut colour_err = 0.0f64;
    for (k, (t, lat)) in i.latent.iter().enumerate() {
        for (name, at) in [
            (topic::END_EFFECTOR, i.ee[k].0),
            (topic::CONTACT, i.contact[k].0),
            (topic::TORQUE, i.torque[k].0),
        ] {
            assert_eq!(at, *t, "{what}: {name} at row {k}");
        }
        let (tick, olat) = latest(&o.latent, *t);
        assert_eq!(tick, t, "{what}: row {k} is a recorded tick");
        assert_eq!(lat.psi, olat.psi, "{what}: ψ at row {k}");
        let (_, oee) = latest(&o.ee, *tick);
        let iee = &i.ee[k].1;
        assert_pose_close(
            oee.ee_in_world.as_ref().unwrap(),
            iee.ee_in_world.as_ref().unwrap(),
            &format!("{what}: ee at row {k}"),
        );
        assert_pose_close(
            oee.target_in_world.as_ref().unwrap(),
            iee.target_in_world.as_ref().unwrap(),
            &format!("{what}: target at row {k}"),
        );
        let (_, oc) = latest(&o.contact, *tick);
        let ic = &i.contact[k].1;
        assert_eq!(
            oc.fingers.len(),
            ic.fingers.len(),
            "{what}: fingers at row {k}"
        );
        for (a, b) in oc.fingers.iter().zip(&ic.fingers) {
            assert_eq!(a.finger, b.finger);
            let (fa, fb) = (a.force_in_root_n.unwrap(), b.force_in_root_n.unwrap());
            let w = format!("{what}: {} at row {k}", a.finger);
            for (x, y) in [(fa.x, fb.x), (fa.y, fb.y), (fa.z, fb.z)] {
                assert_f32(x, y, &w);
            }
            assert_f32(a.c, b.c, &w);
            assert_f32(a.rho, b.rho, &w);
            assert_f32(a.lateral, b.lateral, &w);
        }
        let (_, ot) = latest(&o.torque, *tick);
        let it = &i.torque[k].1;
        assert_eq!(ot.tau_nm.len(), it.tau_nm.len());
        for (x, y) in ot.tau_nm.iter().zip(&it.tau_nm) {
            assert_f32(*x, *y, &format!("{what}: τ at row {k}"));
        }
        for ((name, oc), (_, ic)) in o.color.iter().zip(&i.color) {
            assert_eq!(ic.len(), rows, "{what}: {name} colour frames");
            let png = |m: &[u8]| {
                let data = recorder::image::compressed_image_data(m).unwrap();
                recorder::image::decode_png_rgb8(&data).unwrap()
            };
            let (w0, h0, a) = png(&latest(oc, *tick).1);
            assert_eq!(ic[k].0, *t, "{what}: {name} colour at row {k}");
            let (w1, h1, b) = png(&ic[k].1);
            assert_eq!((w0, h0), (w1, h1), "{what}: {name} size");
            let mae = a
                .iter()
                .zip(&b)
                .map(|(x, y)| f64::from(x.abs_diff(*y)))
                .sum::<f64>()
                / a.len() as f64;
            assert!(mae < 8.0, "{what}: {name} row {k}: mean abs error {mae}");
            colour_err = colour_err.max(mae);
        }
        for ((name, od), (_, id)) in o.depth.iter().zip(&i.depth) {
            assert_eq!(id.len(), rows, "{what}: {name} depth frames");
            let a = recorder::image::decode_depth_mm(&latest(od, *tick).1).unwrap();
            assert_eq!(id[k].0, *t, "{what}: {name} depth at row {k}");
            let b = recorder::image::decode_depth_mm(&id[k].1).unwrap();
            assert!(a == b, "{what}: {name} depth at row {k} differs");
        }
    }
    eprintln!(
        "{what}: {} rows equal; colour MAE ≤ {colour_err:.2}/255",
        rows
    );

    // The phases as they changed, at their times.
    assert_eq!(
        phase_changes(&o.phase),
        phase_changes(&i.phase),
        "{what}: phases"
    );
}

#[test]
fn export_then_import_keeps_every_exported_stream() {
    let base =
        std::env::temp_dir().join(format!("dexstudio-lerobot-import-{}", std::process::id()));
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
    // The first episode annotated (relabelled, two segments, trims, a
    // note), so that the episode columns carry something to bring back.
    let first = &report.episodes[0].path;
    let m = EpisodeReader::open(first).unwrap().meta().unwrap();
    let s = m.start_ns;
    recorder::annotate::annotate(
        first,
        &Annotations {
            outcome: Outcome::Failure,
            segments: vec![
                Segment {
                    label: "reach".into(),
                    start_ns: s + 1_000_000_000,
                    end_ns: s + 2_500_000_007,
                },
                Segment {
                    label: "lift".into(),
                    start_ns: s + 3_000_000_000,
                    end_ns: s + 4_123_456_789,
                },
            ],
            trim_in_ns: Some(s + 250_000_001),
            trim_out_ns: Some(s + 9_000_000_000),
            note: "slipped; relabelled".into(),
        },
    )
    .unwrap();

    let ds = base.join("lerobot");
    let ex = run_lerobot(&LerobotArgs {
        paths: vec![rec.clone()],
        out: ds.clone(),
        fps: None,
        only_success: false,
        episodes: None,
        overwrite: false,
        ffmpeg: PathBuf::from("ffmpeg"),
    })
    .unwrap();
    assert_eq!(ex.summary.episodes, 2);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("meta/info.json")).unwrap()).unwrap();
    let fps = info["fps"].as_f64().unwrap();
    let cameras: Vec<String> = info["features"]
        .as_object()
        .unwrap()
        .keys()
        .filter_map(|k| k.strip_prefix("observation.images.").map(String::from))
        .collect();
    assert!(!cameras.is_empty());
    let cameras: Vec<&str> = cameras.iter().map(String::as_str).collect();

    let out = base.join("imported");
    let r = run_import(&import_args(&ds, &out)).unwrap();
    eprintln!(
        "imported {} episodes, {} frames in {:.2} s",
        r.episodes.len(),
        r.frames,
        r.elapsed_s
    );
    assert_eq!(r.episodes.len(), 2);
    assert_eq!(r.frames, ex.summary.frames);
    assert!(!recorder::lerobot::partial_path(&out).exists());
    for ep in &report.episodes {
        let name = ep.path.file_name().unwrap();
        compare(&ep.path, &out.join(name), &cameras, fps);
    }

    // An existing target: refused, then replaced with --overwrite.
    let e = run_import(&import_args(&ds, &out)).unwrap_err();
    assert!(format!("{e:#}").contains("--overwrite"), "{e:#}");
    run_import(&ImportLerobotArgs {
        overwrite: true,
        ..import_args(&ds, &out)
    })
    .unwrap();

    // --overwrite never replaces a directory of anything but episodes.
    let notes = base.join("notes");
    std::fs::create_dir_all(&notes).unwrap();
    std::fs::write(notes.join("keep.txt"), "mine").unwrap();
    let e = run_import(&ImportLerobotArgs {
        overwrite: true,
        ..import_args(&ds, &notes)
    })
    .unwrap_err();
    assert!(format!("{e:#}").contains("not only episode files"), "{e:#}");
    assert!(notes.join("keep.txt").exists());

    // Not a dexstudio dataset: info.json without its `dexstudio` section.
    let foreign = base.join("foreign");
    std::fs::create_dir_all(foreign.join("meta")).unwrap();
    let mut other = info.clone();
    other.as_object_mut().unwrap().remove("dexstudio");
    std::fs::write(foreign.join("meta/info.json"), other.to_string()).unwrap();
    let e = run_import(&import_args(&foreign, &base.join("out2"))).unwrap_err();
    let text = format!("{e:#}");
    assert!(
        text.contains("no `dexstudio` section") && text.contains("dexstudio export lerobot"),
        "{text}"
    );
    assert!(!base.join("out2").exists());
    // Not a LeRobot dataset at all.
    let e = run_import(&import_args(&rec, &base.join("out3"))).unwrap_err();
    assert!(format!("{e:#}").contains("no meta/info.json"), "{e:#}");
    let _ = std::fs::remove_dir_all(&base);
}
