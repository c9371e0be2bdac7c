#![allow(clippy::unwrap_used, clippy::expect_used)]
use super::report::{MOTION_CLASSES, WORST_TRIALS};
use super::*;
use crate::cli::calibrate::{CalibrateArgs, run as calibrate};

fn args(hand: &str, data: PathBuf, out: PathBuf) -> TrainTorqueArgs {
    TrainTorqueArgs {
        hand: hand.into(),
        data,
        out,
        quick: true,
        seed: 0,
        validate: None,
        json: false,
        models: Vec::new(),
        no_ablation: false,
        budget_s: None,
        learning_rate: None,
        repack: None,
        force: false,
    }
}

/// D3, D17, D21: oversized models, a budget too small to train
/// anything, and an `--out` that cannot be written are refused before
/// any log is read (the `--data` here does not exist: reading it would
/// be the error otherwise).
#[test]
fn arguments_are_checked_before_the_logs_are_read() {
    let dir = std::env::temp_dir().join(format!("dexstudio-tt-args-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("m.safetensors");
    let nowhere = dir.join("nowhere");
    let check = |a: TrainTorqueArgs, why: &str| {
        let e = format!("{:#}", run(&a).unwrap_err());
        assert!(e.contains(why), "{why}: {e}");
        assert!(!e.contains("nowhere"), "the logs were looked at first: {e}");
    };
    for (model, why) in [
        (
            "thumb=lstm:7:100000:50",
            "hidden size 100000 must be in 1..=512",
        ),
        ("thumb=mlp:100000:64", "history 100000 must be in 1..=200"),
        (
            "non_thumb=mlp:200:1024,1024,1024,1024,1024",
            "parameters for 3 inputs per step; at most 4000000",
        ),
    ] {
        check(
            TrainTorqueArgs {
                models: vec![model.into()],
                ..args("inspire", nowhere.clone(), out.clone())
            },
            why,
        );
    }
    for b in [0, 4, MAX_BUDGET_S + 1, u64::MAX] {
        check(
            TrainTorqueArgs {
                budget_s: Some(b),
                ..args("inspire", nowhere.clone(), out.clone())
            },
            &format!("--budget-s {b}: expected 5 to 86400 s"),
        );
    }
    // --out: a directory, under a file, in a directory that is not
    // there after all (a parent that cannot be created).
    let file = dir.join("file");
    std::fs::write(&file, b"x").unwrap();
    check(
        args("inspire", nowhere.clone(), dir.clone()),
        "is a directory",
    );
    check(
        args("inspire", nowhere.clone(), file.join("m.safetensors")),
        "creating",
    );
    // A good --out is left as it was (absent) and the data is next.
    let e = format!(
        "{:#}",
        run(&args("inspire", nowhere.clone(), out.clone())).unwrap_err()
    );
    assert!(e.contains("nowhere") && !out.exists(), "{e}");
    // An existing --out is not touched by the check.
    std::fs::write(&out, b"old").unwrap();
    let _ = run(&args("inspire", nowhere, out.clone()));
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A corrupt log's trial number past the per-log renumbering (trials of
/// the k-th log become k << 20 + trial) is refused naming the file; it
/// overflowed (a panic) for the second log of a directory.
#[test]
fn trial_numbers_past_the_renumbering_are_refused() {
    let dir = std::env::temp_dir().join(format!("dexstudio-tt-trial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let hand = crate::hands::load(&crate::hands::HandSource::Bundled("inspire")).unwrap();
    let n = hand.model.dof_count();
    for (name, trial) in [("a.mcap", 0), ("b.mcap", u32::MAX)] {
        let meta = recorder::EpisodeMeta {
            hand: "inspire".into(),
            task: CALIBRATION_TASK.into(),
            ..Default::default()
        };
        let layout = recorder::EpisodeLayout::for_hand(&hand, &[], "none");
        let mut w = recorder::EpisodeWriter::create(
            &dir.join(name),
            meta,
            layout,
            &recorder::RecorderConfig::default(),
        )
        .unwrap();
        let s = RigSample {
            t_ns: 1,
            trial,
            finger: retarget::FingerName::Index,
            excited: vec![],
            primitive: control::calibration::PrimitiveKind::Linear,
            loaded: true,
            q_rad: vec![0.0; n],
            q_dot_rad_s: vec![0.0; n],
            effort_proxy: vec![0.0; n],
            q_cmd_rad: vec![0.0; n],
            force_in_root_n: nalgebra::Vector3::zeros(),
            tau_nm: vec![0.0; n],
            tether: devices::TetherSetup::string(0.0),
        };
        w.write(&recorder::Record::calibration(&s)).unwrap();
        w.finish(recorder::Outcome::Unlabelled, None).unwrap();
    }
    let e = format!(
        "{:#}",
        run(&args("inspire", dir.clone(), dir.join("m.safetensors"))).unwrap_err()
    );
    assert!(
        e.contains("b.mcap") && e.contains("trial number 4294967295"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The ship policy: every group at or under 50 % held-out RMS error,
/// and scored at all.
#[test]
fn bundles_over_the_held_out_error_cap_are_named() {
    assert!(unfit_groups(&[("a".into(), Some(0.05)), ("b".into(), Some(0.5))]).is_empty());
    let u = unfit_groups(&[
        ("a".into(), Some(1.35)),
        ("b".into(), None),
        ("c".into(), Some(0.2)),
    ]);
    assert_eq!(
        u,
        vec![
            "a: 135 % held-out RMS error".to_string(),
            "b: no loaded held-out trial to score it on".to_string()
        ]
    );
}

#[test]
fn table_s3_choices_meet_the_rival_they_must_beat_on_validation() {
    assert_eq!(rival_spec(&ModelSpec::lstm(25, 64, 2)), Some(large_mlp()));
    assert_eq!(rival_spec(&large_mlp()), Some(small_mlp()));
    assert_eq!(rival_spec(&small_mlp()), None);
    assert_eq!(rival_spec(&ModelSpec::cnn(7, 32)), None);
}

/// Bad input is refused with a clear error before any training: a log
/// of another hand, a file that is not a calibration log, too few trials.
#[test]
fn bad_calibration_data_is_refused_before_training() {
    let dir = std::env::temp_dir().join(format!("dexstudio-cal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // A real (quick) rig run on the simulated world.
    let log = calibrate(&CalibrateArgs {
        hand: "inspire".into(),
        out: dir.clone(),
        quick: true,
        seed: 1,
        tether_m: 0.12,
        lab: None,
    })
    .unwrap();
    let out = dir.join("m.safetensors");
    let e = format!(
        "{:#}",
        run(&args("wuji", log.clone(), out.clone())).unwrap_err()
    );
    assert!(e.contains("recorded with hand \"inspire\""), "{e}");

    // A sim episode is not a calibration log.
    let ep = dir.join("episode").join("ep.mcap");
    std::fs::create_dir_all(ep.parent().unwrap()).unwrap();
    crate::cli::sim::run(&crate::cli::sim::SimArgs {
        controller: crate::cli::sim::ControllerKind::Position,
        record: Some(ep.clone()),
        ..crate::cli::sim::test_args("guava")
    })
    .unwrap();
    let e = format!("{:#}", run(&args("inspire", ep, out.clone())).unwrap_err());
    assert!(e.contains("not a calibration log"), "{e}");

    // Too few trials: keep only the first 10 trials of the log.
    let (_, samples) = recorder::calibration::read_samples(&log).unwrap();
    let few: Vec<_> = samples.into_iter().filter(|s| s.trial < 10).collect();
    let hand = crate::hands::load(&crate::hands::HandSource::Bundled("inspire")).unwrap();
    let e = CalibrationSet::build(&hand, &few, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 20"), "{e}");
    // A log whose samples have the wrong joint count (another hand).
    let wuji = crate::hands::load(&crate::hands::HandSource::Bundled("wuji")).unwrap();
    let e = CalibrationSet::build(&wuji, &few, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("another hand"), "{e}");

    // A `--model` that cannot be trained or saved is refused before the
    // logs are read.
    for (model, why) in [
        (
            "j3j4=mlp:7:64,32",
            "no motor group \"j3j4\" (its groups: non_thumb, thumb)",
        ),
        ("thumb=gru:7:64", "unknown model type"),
        ("thumb=cnn:7:32", "cannot be saved"),
        ("thumb", "expected GROUP=SPEC"),
    ] {
        let a = TrainTorqueArgs {
            models: vec![model.into()],
            ..args("inspire", dir.join("nowhere"), out.clone())
        };
        let e = format!("{:#}", run(&a).unwrap_err());
        assert!(e.contains(why), "{model}: {e}");
    }
    // So is a learning rate no optimiser can use.
    for lr in [0.0, -1e-3, f64::NAN, 3.0] {
        let a = TrainTorqueArgs {
            learning_rate: Some(lr),
            ..args("inspire", dir.join("nowhere"), out.clone())
        };
        let e = format!("{:#}", run(&a).unwrap_err());
        assert!(e.contains("--learning-rate"), "{lr}: {e}");
    }
    assert!(!out.exists());

    // Tuning: only the bundle's models, one of them chosen by hand.
    // (A quick log's thumb trained for 2 s is ~60 % off held out: over
    // the ship cap, so --force.)
    let tuned = dir.join("tuned.safetensors");
    run(&TrainTorqueArgs {
        models: vec!["non_thumb=mlp:1:16".into()],
        no_ablation: true,
        budget_s: Some(10),
        learning_rate: Some(3e-3),
        force: true,
        ..args("inspire", log.clone(), tuned.clone())
    })
    .unwrap();
    // D17: a bundle that did not learn the hand (a rate too small to
    // move the weights) is refused, nothing written, unless --force.
    let untrained = dir.join("untrained.safetensors");
    let lazy = || TrainTorqueArgs {
        models: vec!["non_thumb=mlp:1:4".into()],
        no_ablation: true,
        budget_s: Some(MIN_BUDGET_S),
        learning_rate: Some(1e-9),
        ..args("inspire", log.clone(), untrained.clone())
    };
    let e = format!("{:#}", run(&lazy()).unwrap_err());
    assert!(
        e.contains("over the 50 % held-out error") && e.contains("--force"),
        "{e}"
    );
    assert!(!untrained.exists());
    let forced = run(&TrainTorqueArgs {
        force: true,
        ..lazy()
    });
    assert!(untrained.exists());
    // Written; the bundle reader may still refuse the no-load deadband
    // such a model measures (its own check, after the write).
    if let Err(e) = forced {
        let e = format!("{e:#}");
        assert!(e.contains("re-loading the written bundle"), "{e}");
    }

    let bytes = std::fs::read(&tuned).unwrap();
    let (p, _) = control::predictor::predictor_from_bundle(&bytes, "tuned", &hand).unwrap();
    let model = |name: &str| &p.groups.iter().find(|g| g.name == name).unwrap().model;
    // 3 inputs → 16 → 1, and the shipped thumb MLP at n = 7.
    assert_eq!(model("non_thumb").history, 1);
    assert_eq!(model("non_thumb").parameters(), 3 * 16 + 16 + 16 + 1);
    assert_eq!(model("thumb").history, 7);

    // Where a model's held-out error sits: shares of one whole, largest
    // first, by finger and for the worst trials.
    let (_, samples) = recorder::calibration::read_samples(&log).unwrap();
    let set = CalibrationSet::build(&hand, &samples, 0).unwrap();
    let g = set.groups.iter().find(|g| g.name == "non_thumb").unwrap();
    let m = train(
        g,
        &set.split,
        &ModelSpec::mlp(1, &[8]),
        &TrainConfig {
            max_epochs: 3,
            ..TrainConfig::default()
        },
        &mut |_, _, _| {},
    )
    .unwrap();
    let h = held_out(g, &m, &set, &trial_labels(&samples)).unwrap();
    assert_eq!(h.by_finger.len(), 4, "{h:?}");
    let total: f64 = h.by_finger.iter().map(|s| s.share).sum();
    assert!((total - 1.0).abs() < 1e-9, "{h:?}");
    assert_eq!(h.worst_trials.len(), WORST_TRIALS);
    for w in [&h.by_finger, &h.worst_trials] {
        assert!(w.windows(2).all(|p| p[0].share >= p[1].share), "{w:?}");
    }
    assert!(h.worst_trials[0].what.starts_with("trial "), "{h:?}");
    // By motion: the four classes, one whole; the rig moves one joint at
    // a time, so some steps move and some hold.
    assert_eq!(h.by_motion.len(), MOTION_CLASSES.len(), "{h:?}");
    let total: f64 = h.by_motion.iter().map(|s| s.share).sum();
    assert!((total - 1.0).abs() < 1e-9, "{h:?}");
    assert!(
        h.by_motion[1].share > 0.0 && h.by_motion[3].share > 0.0,
        "{h:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
