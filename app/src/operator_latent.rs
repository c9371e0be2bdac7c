//! Fitting the hand-pose latent to one operator's own glove (the paper fits
//! its autoencoder to ten minutes of glove motion, Sec. 4.1): the glove
//! frames of a free-motion session, collected while on-screen guidance
//! walks the operator through the grasps and gestures the latent must
//! cover ([`Collector`]); an autoencoder trained on them, and the shipped
//! model and PCA (fitted on the same training frames) scored beside it on
//! blocks of the operator's motion that neither training nor early
//! stopping saw ([`fit`]); the better of the fitted and the shipped model
//! kept. PCA is the yardstick, not a candidate: the session's latent is an
//! autoencoder (policies and recordings name it by its id).

use anyhow::{Context, Result, bail};
use retarget::keypoints::{Keypoints, N_VALUES, to_flat};
use retarget::latent::{KeypointErrors, LatentModel, Pca};
use retarget::latent_train::{EpochProgress, TrainConfig, evaluate, train};
use serde::Serialize;

/// How long the GUI asks the operator to move by default, minutes.
pub const DEFAULT_MINUTES: f64 = 10.0;
/// The shortest collection a fit may start from, s (at 20 Hz: 1200 frames).
pub const MIN_SECONDS: f64 = 60.0;
/// How long each guidance prompt stays on screen, s.
pub const GUIDE_S: f64 = 30.0;
/// What the operator is asked to do, in turn (then again): the postures a
/// teleoperated grasp passes through, so the latent covers them.
pub const GUIDANCE: [&str; 10] = [
    "open the hand wide and spread the fingers, then relax it; slowly, again and again",
    "close a slow fist, then open the hand again",
    "touch the thumb to each fingertip in turn: index, middle, ring, little",
    "pinch the air with thumb and index, then thumb and middle",
    "bend one finger at a time, the others straight",
    "wrap the hand around an imaginary bottle, squeeze, release",
    "tripod grasp (thumb, index, middle) of an imaginary ball, and release",
    "ripple the fingers as if playing a piano",
    "key pinch: the thumb's pad against the side of the index",
    "move freely: point, count on the fingers, everyday gestures",
];

/// Every this many blocks of the collection, one is held out for the
/// comparison (20 %).
const HELD_OUT_EVERY: usize = 5;
/// Frames per held-out block (5 s at 20 Hz): contiguous, so that the
/// score is not of frames a neighbour already taught.
const BLOCK_FRAMES: usize = 100;

/// The training settings of an operator fit: the shipped model's widths and
/// the recipe it was trained with (docs/latent.md), fewer epochs.
pub fn default_config() -> TrainConfig {
    TrainConfig {
        hidden: crate::cli::latent::DEFAULT_HIDDEN.to_vec(),
        max_epochs: 600,
        patience: 100,
        ..TrainConfig::default()
    }
}

/// The glove frames of a free-motion session.
#[derive(Clone, Debug)]
pub struct Collector {
    frames: Vec<[f64; N_VALUES]>,
    target_s: f64,
    start_ns: Option<u64>,
    now_ns: u64,
    /// Ticks whose keypoints repeated the frame before (a glove slower
    /// than the tick) or were not finite: not taken.
    skipped: usize,
}

impl Collector {
    /// A collection of `target_s` seconds at `rate_hz` (its frames
    /// allocated now).
    pub fn new(target_s: f64, rate_hz: f64) -> Self {
        let n = (target_s.max(0.0) * rate_hz.max(1.0) * 1.05).ceil() as usize;
        Self {
            frames: Vec::with_capacity(n),
            target_s,
            start_ns: None,
            now_ns: 0,
            skipped: 0,
        }
    }

    /// Takes this tick's glove keypoints (`None`: the glove gave none).
    pub fn push(&mut self, now_ns: u64, keypoints: Option<&Keypoints>) {
        let start = *self.start_ns.get_or_insert(now_ns);
        self.now_ns = now_ns.max(start);
        let Some(k) = keypoints else {
            return;
        };
        let mut f = [0.0; N_VALUES];
        to_flat(k, &mut f);
        if f.iter().any(|v| !v.is_finite()) || self.frames.last() == Some(&f) {
            self.skipped += 1;
            return;
        }
        self.frames.push(f);
    }

    pub fn elapsed_s(&self) -> f64 {
        self.start_ns
            .map_or(0.0, |s| self.now_ns.saturating_sub(s) as f64 * 1e-9)
    }

    pub fn target_s(&self) -> f64 {
        self.target_s
    }

    /// The target time has passed.
    pub fn done(&self) -> bool {
        self.elapsed_s() >= self.target_s
    }

    /// Enough has been collected to fit now.
    pub fn can_fit(&self) -> bool {
        self.elapsed_s() >= MIN_SECONDS.min(self.target_s)
            && self.frames.len() >= retarget::latent_train::MIN_FRAMES * 2
    }

    /// What the operator is asked to do now.
    pub fn guidance(&self) -> &'static str {
        GUIDANCE[(self.elapsed_s() / GUIDE_S) as usize % GUIDANCE.len()]
    }

    pub fn frames(&self) -> &[[f64; N_VALUES]] {
        &self.frames
    }

    pub fn skipped(&self) -> usize {
        self.skipped
    }

    pub fn into_frames(self) -> Vec<[f64; N_VALUES]> {
        self.frames
    }
}

/// The collection split into training frames and held-out blocks (every
/// [`HELD_OUT_EVERY`]th block of [`BLOCK_FRAMES`], the first kept for
/// training; a collection too short for two blocks of each keeps one
/// block in five of a fifth of its length).
pub fn split(frames: &[[f64; N_VALUES]]) -> (Vec<[f64; N_VALUES]>, Vec<[f64; N_VALUES]>) {
    let block = BLOCK_FRAMES.min(frames.len() / (2 * HELD_OUT_EVERY)).max(1);
    let mut train = Vec::with_capacity(frames.len());
    let mut held = Vec::with_capacity(frames.len() / HELD_OUT_EVERY + block);
    for (b, chunk) in frames.chunks(block).enumerate() {
        if b % HELD_OUT_EVERY == HELD_OUT_EVERY - 1 {
            held.extend_from_slice(chunk);
        } else {
            train.extend_from_slice(chunk);
        }
    }
    (train, held)
}

/// What an operator fit measured, on the held-out blocks.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitReport {
    pub frames: usize,
    pub train_frames: usize,
    pub held_out_frames: usize,
    pub epochs: usize,
    pub best_epoch: usize,
    pub shipped_id: String,
    pub fitted_id: String,
    pub shipped: KeypointErrors,
    pub fitted: KeypointErrors,
    /// PCA of the latent's dimension fitted on the training frames.
    pub pca: KeypointErrors,
    /// The fitted model is better than the shipped one here (mean error).
    pub keep_fitted: bool,
}

impl FitReport {
    /// One line: which model is kept and by how much.
    pub fn verdict(&self) -> String {
        let (s, f, p) = (
            self.shipped.overall_mean_mm,
            self.fitted.overall_mean_mm,
            self.pca.overall_mean_mm,
        );
        if self.keep_fitted {
            format!(
                "kept the fitted latent: {f:.2} mm mean on your held-out motion against the \
                 shipped {s:.2} mm (PCA {p:.2} mm)"
            )
        } else {
            format!(
                "kept the shipped latent: {s:.2} mm mean on your held-out motion; the fitted one \
                 reached {f:.2} mm (PCA {p:.2} mm)"
            )
        }
    }
}

/// Trains an autoencoder on the training part of `frames` and scores it,
/// `shipped` and PCA on the held-out part; returns the report and the
/// fitted model's file (safetensors).
pub fn fit(
    frames: &[[f64; N_VALUES]],
    config: &TrainConfig,
    shipped: &mut LatentModel,
    progress: &mut dyn FnMut(EpochProgress),
) -> Result<(FitReport, Vec<u8>)> {
    let (train_frames, held) = split(frames);
    if held.is_empty() {
        bail!(
            "{} glove frames: too few to hold any out for the comparison",
            frames.len()
        );
    }
    if shipped.dim() != config.dim {
        bail!(
            "the fit's latent has {} dimensions, the model it is compared with {}",
            config.dim,
            shipped.dim()
        );
    }
    let report = train(&train_frames, config, progress).context("training the latent")?;
    let mut fitted = LatentModel::from_safetensors(&report.model, "the operator's fit")
        .context("loading the fitted latent")?;
    let pca = Pca::fit(&train_frames, config.dim).context("fitting PCA")?;
    let (fitted_errors, pca_errors) = evaluate(&mut fitted, &pca, &held);
    let (shipped_errors, _) = evaluate(shipped, &pca, &held);
    let keep_fitted = fitted_errors.overall_mean_mm < shipped_errors.overall_mean_mm;
    Ok((
        FitReport {
            frames: frames.len(),
            train_frames: train_frames.len(),
            held_out_frames: held.len(),
            epochs: report.epochs,
            best_epoch: report.best_epoch,
            shipped_id: shipped.id().to_owned(),
            fitted_id: fitted.id().to_owned(),
            shipped: shipped_errors,
            fitted: fitted_errors,
            pca: pca_errors,
            keep_fitted,
        },
        report.model,
    ))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use retarget::keypoints::from_flat;

    /// Glove frames of one generated operator at 20 Hz, with a glove's
    /// noise.
    fn operator_frames(seconds: f64, seed: u64) -> Vec<[f64; N_VALUES]> {
        let mut g = retarget::motion::MotionGenerator::new(retarget::motion::MotionConfig {
            rate_hz: 20.0,
            seed,
            noise_mm: 1.0,
            population: retarget::motion::Hands::Adults.population(),
            ..Default::default()
        });
        (0..(seconds * 20.0) as usize)
            .map(|_| {
                let mut f = [0.0; N_VALUES];
                to_flat(&g.next_frame(), &mut f);
                f
            })
            .collect()
    }

    #[test]
    fn the_split_holds_out_whole_blocks_and_loses_no_frame() {
        let frames: Vec<[f64; N_VALUES]> = (0..1234)
            .map(|i| {
                let mut f = [0.0; N_VALUES];
                f[0] = i as f64;
                f
            })
            .collect();
        let (train, held) = split(&frames);
        assert_eq!(train.len() + held.len(), frames.len());
        // Blocks 4 and 9 of 13: frames 400..500 and 900..1000 held out.
        assert_eq!(held.len(), 200);
        assert_eq!(held[0][0], 400.0);
        assert_eq!(held[99][0], 499.0);
        assert_eq!(held[100][0], 900.0);
        assert!(
            train
                .iter()
                .all(|f| !(400.0..500.0).contains(&f[0]) && !(900.0..1000.0).contains(&f[0]))
        );
        // A short collection still holds out something.
        let (t, h) = split(&frames[..60]);
        assert!(!h.is_empty() && !t.is_empty());
    }

    #[test]
    fn the_collector_takes_new_finite_frames_and_walks_the_guidance() {
        let mut c = Collector::new(90.0, 20.0);
        let frames = operator_frames(3.0, 4);
        let k = from_flat(&frames[0]).unwrap();
        c.push(0, Some(&k));
        c.push(50_000_000, Some(&k));
        c.push(100_000_000, None);
        let mut bad = k;
        bad[3].x = f64::NAN;
        c.push(150_000_000, Some(&bad));
        assert_eq!(c.frames().len(), 1);
        assert_eq!(c.skipped(), 2);
        assert_eq!(c.guidance(), GUIDANCE[0]);
        c.push(31_000_000_000, Some(&from_flat(&frames[1]).unwrap()));
        assert_eq!(c.guidance(), GUIDANCE[1]);
        assert!(!c.done() && !c.can_fit());
        c.push(91_000_000_000, None);
        assert!(c.done());
    }

    #[test]
    fn a_fit_to_one_operator_is_scored_beside_the_shipped_model_and_pca_on_frames_it_never_saw() {
        // Two minutes of one generated operator at 20 Hz; a short training.
        let frames = operator_frames(120.0, 11);
        let config = TrainConfig {
            max_epochs: 60,
            patience: 60,
            ..default_config()
        };
        let mut shipped = LatentModel::default_model().unwrap();
        let mut epochs = 0;
        let (report, bytes) = fit(&frames, &config, &mut shipped, &mut |p| {
            epochs = p.epoch;
        })
        .unwrap();
        assert_eq!(report.frames, frames.len());
        assert_eq!(report.train_frames + report.held_out_frames, report.frames);
        assert_eq!(epochs, report.epochs);
        let fitted = LatentModel::from_safetensors(&bytes, "fit").unwrap();
        assert_eq!(fitted.id(), report.fitted_id);
        assert_eq!(fitted.dim(), 15);
        assert_ne!(report.fitted_id, report.shipped_id);
        for e in [&report.shipped, &report.fitted, &report.pca] {
            assert!(e.overall_mean_mm.is_finite() && e.overall_mean_mm > 0.0);
        }
        assert_eq!(
            report.keep_fitted,
            report.fitted.overall_mean_mm < report.shipped.overall_mean_mm
        );
        assert!(report.verdict().contains("kept the"));
    }

    #[test]
    fn a_fit_without_enough_frames_or_of_another_dimension_is_refused() {
        let frames = operator_frames(5.0, 3);
        let mut shipped = LatentModel::default_model().unwrap();
        let e = fit(&frames[..100], &default_config(), &mut shipped, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("training the latent"), "{e}");
        let config = TrainConfig {
            dim: 8,
            ..default_config()
        };
        let e = fit(&frames, &config, &mut shipped, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("8 dimensions"), "{e}");
    }
}
