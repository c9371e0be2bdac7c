//! "Fit the latent to this operator": a short fit run by the live session
//! on the scripted operator's glove (collection, training on its helper
//! thread, the comparison, the message), the kept latent driving
//! teleoperation and not a replay, and snapshots of the panel while it
//! guides and once it has compared (from fixed views, so the images do not
//! depend on the machine).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use retarget::latent::{KeypointErrors, LatentModel, shipped_latent_id};
use retarget::latent_train::TrainConfig;

use super::latent_fit::{FitCommand, FitState, FitView, LiveFit};
use super::live::{InputKind, Live, LiveCommand, Snapshot};
use super::tests::{snapshot, task, temp};
use super::ui;
use crate::operator_latent::{FitReport, GUIDANCE, default_config};

fn fit_state(live: &mut Live) -> FitState {
    let mut s = Snapshot::default();
    live.fill(&mut s, false);
    s.latent_fit.state
}

#[test]
fn the_live_session_collects_the_glove_trains_and_says_which_latent_it_kept() {
    let dir = temp("latent-fit");
    let mut live = Live::new(task(), InputKind::Scripted, None, false, dir.clone(), false).unwrap();
    *live.latent_fit_mut() = LiveFit::new(TrainConfig {
        max_epochs: 30,
        patience: 30,
        ..default_config()
    });
    live.handle(LiveCommand::LatentFit(FitCommand::Start { seconds: 30.0 }));
    for _ in 0..100 {
        live.step().unwrap();
    }
    match fit_state(&mut live) {
        FitState::Collecting {
            frames,
            guidance,
            can_fit,
            ..
        } => {
            assert!(frames > 50, "{frames} frames in 5 s");
            assert_eq!(guidance, GUIDANCE[0]);
            assert!(!can_fit);
        }
        s => panic!("{s:?}"),
    }
    // Fitting before there is enough is refused, and the collection goes on.
    live.handle(LiveCommand::LatentFit(FitCommand::FitNow));
    assert!(matches!(fit_state(&mut live), FitState::Collecting { .. }));
    // 30 s at 20 Hz: the collection ends by itself and training starts.
    for _ in 0..520 {
        live.step().unwrap();
    }
    assert!(
        matches!(fit_state(&mut live), FitState::Training { .. }),
        "{:?}",
        fit_state(&mut live)
    );
    let t0 = std::time::Instant::now();
    while !matches!(
        fit_state(&mut live),
        FitState::Done { .. } | FitState::Failed(_)
    ) {
        assert!(t0.elapsed().as_secs() < 300, "the fit never finished");
        std::thread::sleep(std::time::Duration::from_millis(50));
        live.poll_latent_fit();
    }
    let mut s = Snapshot::default();
    live.fill(&mut s, false);
    let FitState::Done { report, saved } = &s.latent_fit.state else {
        panic!("{:?}", s.latent_fit.state);
    };
    assert!(report.frames >= 550, "{}", report.frames);
    assert_eq!(report.shipped_id, shipped_latent_id());
    assert!(
        s.messages.last().unwrap().contains("kept the"),
        "{:?}",
        s.messages
    );
    // A kept fit is saved and drives the next tick; a shipped one leaves it.
    live.step().unwrap();
    if report.keep_fitted {
        let path = saved.as_ref().unwrap();
        assert!(path.starts_with(dir.join("latent")) && path.exists());
        assert_eq!(live.session().latent_id(), report.fitted_id);
    } else {
        assert!(saved.is_none());
        assert_eq!(live.session().latent_id(), shipped_latent_id());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A latent other than the shipped one (a few epochs on generated motion).
fn other_latent() -> LatentModel {
    let mut g = retarget::motion::MotionGenerator::new(retarget::motion::MotionConfig {
        rate_hz: 20.0,
        seed: 5,
        ..Default::default()
    });
    let frames: Vec<[f64; retarget::keypoints::N_VALUES]> = (0..400)
        .map(|_| {
            let mut f = [0.0; retarget::keypoints::N_VALUES];
            retarget::keypoints::to_flat(&g.next_frame(), &mut f);
            f
        })
        .collect();
    let config = TrainConfig {
        max_epochs: 3,
        ..default_config()
    };
    let r = retarget::latent_train::train(&frames, &config, &mut |_| {}).unwrap();
    LatentModel::from_safetensors(&r.model, "other").unwrap()
}

#[test]
fn a_kept_latent_drives_teleoperation_until_the_shipped_one_is_chosen_again() {
    let dir = temp("latent-keep");
    let mut live = Live::new(task(), InputKind::Scripted, None, false, dir.clone(), false).unwrap();
    let model = other_latent();
    let id = model.id().to_owned();
    assert_ne!(id, shipped_latent_id());
    live.latent_fit_mut()
        .keep(model, dir.join("operator.safetensors"));
    live.step().unwrap();
    assert_eq!(live.session().latent_id(), id);
    // A new session (the next seed) gets it too.
    live.handle(LiveCommand::Reset);
    live.step().unwrap();
    assert_eq!(live.session().latent_id(), id);
    let mut s = Snapshot::default();
    live.fill(&mut s, false);
    assert_eq!(s.latent_fit.kept, Some(dir.join("operator.safetensors")));
    live.handle(LiveCommand::LatentFit(FitCommand::UseShipped));
    live.step().unwrap();
    assert_eq!(live.session().latent_id(), shipped_latent_id());
    let _ = std::fs::remove_dir_all(&dir);
}

fn errors(mean_mm: f64, p95_mm: f64) -> KeypointErrors {
    KeypointErrors {
        mean_mm: vec![mean_mm; 21],
        p95_mm: vec![p95_mm; 21],
        overall_mean_mm: mean_mm,
        overall_p95_mm: p95_mm,
    }
}

#[test]
fn snapshot_latent_fit_panel_guiding() {
    snapshot("panel_latent_fit_guiding", (360.0, 200.0), |ui, _| {
        let view = FitView {
            state: FitState::Collecting {
                elapsed_s: 192.0,
                target_s: 600.0,
                frames: 3840,
                guidance: GUIDANCE[6],
                can_fit: true,
            },
            kept: None,
            latent_id: shipped_latent_id().to_owned(),
        };
        ui::latent_fit::show(ui, &view, Some(InputKind::Manual))
    });
}

#[test]
fn snapshot_latent_fit_panel_compared() {
    snapshot("panel_latent_fit_compared", (420.0, 260.0), |ui, _| {
        let view = FitView {
            state: FitState::Done {
                report: Box::new(FitReport {
                    frames: 12000,
                    train_frames: 9600,
                    held_out_frames: 2400,
                    epochs: 412,
                    best_epoch: 312,
                    shipped_id: shipped_latent_id().to_owned(),
                    fitted_id: "ae15-0123456789abcdef".into(),
                    shipped: errors(6.1, 14.2),
                    fitted: errors(2.3, 5.8),
                    pca: errors(3.9, 9.6),
                    keep_fitted: true,
                }),
                saved: Some("dexstudio-data/latent/operator-1797600000.safetensors".into()),
            },
            kept: Some("dexstudio-data/latent/operator-1797600000.safetensors".into()),
            latent_id: "ae15-0123456789abcdef".into(),
        };
        ui::latent_fit::show(ui, &view, Some(InputKind::Manual))
    });
}
