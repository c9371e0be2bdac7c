//! What `dexstudio train torque` reports: the ablation rows, each motor
//! group's chosen model and where its held-out error sits, the grasps, the
//! text report and the per-group plots.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use control::calibration::RigSample;
use control::calibration::dataset::{CalibrationSet, GroupData, Series, Split};
use control::calibration::train::TrainedModel;
use serde::Serialize;

use super::{LOG_SHIFT, MAX_SHIP_RMS_REL};

#[derive(Debug, Serialize)]
pub(super) struct Row {
    pub(super) model: String,
    pub(super) history: usize,
    pub(super) params: usize,
    pub(super) train_nmse: f64,
    pub(super) val_nmse: f64,
    pub(super) test_nmse: f64,
    pub(super) test_rms_rel: f64,
    pub(super) epochs: usize,
    pub(super) seconds: f64,
}

impl Row {
    pub(super) fn of(m: &TrainedModel) -> Self {
        Self {
            model: m.spec.label(),
            history: m.spec.history,
            params: m.params,
            train_nmse: m.train_nmse,
            val_nmse: m.val_nmse,
            test_nmse: m.test_nmse,
            test_rms_rel: m.test_rms_rel,
            epochs: m.epochs,
            seconds: m.seconds,
        }
    }
}

#[derive(Debug, Serialize)]
pub(super) struct GroupReport {
    pub(super) group: String,
    pub(super) chosen: Row,
    /// The candidate it beat on validation NMSE (Table S3's LSTM against
    /// the MLP-large at n = 7).
    pub(super) runner_up: Option<Row>,
    /// Where the shipped model's error sits on the held-out trials.
    pub(super) held_out: HeldOut,
    pub(super) plot: PathBuf,
}

/// A share of the held-out squared error (normalised units).
#[derive(Debug, Serialize)]
pub(super) struct Share {
    pub(super) what: String,
    /// Of the group's held-out squared error.
    pub(super) share: f64,
    pub(super) nmse: f64,
}

/// The shipped model's error on the validation and test trials, by finger,
/// and the trials that carry most of it (a rig operator's list of what to
/// look at or re-run: a few trials far from the rest often dominate).
#[derive(Debug, Serialize)]
pub(super) struct HeldOut {
    pub(super) by_finger: Vec<Share>,
    /// By what the group's joints were doing at the step: the first second
    /// of a trial (its history starts there), moving, stopped within the
    /// last 2 s (what a 40-step window still sees), or held longer.
    pub(super) by_motion: Vec<Share>,
    pub(super) worst_trials: Vec<Share>,
}

/// RMS torque error over RMS torque on the loaded validation and test
/// trials of `group`; `None` when they carry no torque to compare with.
pub(super) fn held_out_rms_rel(
    group: &GroupData,
    model: &TrainedModel,
    set: &CalibrationSet,
) -> Result<Option<f64>> {
    let (mut err2, mut true2) = (0.0f64, 0.0f64);
    for series in group
        .series
        .iter()
        .filter(|s| s.loaded && set.split.get(&s.trial).is_some_and(|k| *k != Split::Train))
    {
        let pred = model.predict_series(series)?;
        for (p, y) in pred.iter().zip(&series.y) {
            err2 += f64::from(p - y).powi(2);
            true2 += f64::from(*y).powi(2);
        }
    }
    Ok((true2 > 1e-12 && err2.is_finite()).then_some((err2 / true2).sqrt()))
}

/// The groups whose held-out error is over [`MAX_SHIP_RMS_REL`] (or cannot
/// be told), as "group: what" lines; empty when the bundle may ship.
pub(super) fn unfit_groups(scores: &[(String, Option<f64>)]) -> Vec<String> {
    scores
        .iter()
        .filter_map(|(g, r)| match r {
            Some(r) if *r <= MAX_SHIP_RMS_REL => None,
            Some(r) => Some(format!("{g}: {:.0} % held-out RMS error", 100.0 * r)),
            None => Some(format!("{g}: no loaded held-out trial to score it on")),
        })
        .collect()
}

/// A joint slower than this is still (the Wuji gear's Stribeck speed).
const STILL_RAD_S: f32 = 0.02;

/// The motion class of each step of a series (`HeldOut::by_motion`), at
/// the rig's rate.
pub(super) fn motion_classes(series: &Series, features: usize, rate_hz: f64) -> Vec<usize> {
    let start = rate_hz.round() as usize;
    let recent = (2.0 * rate_hz).round() as usize;
    let mut since_move: Option<usize> = None;
    (0..series.steps)
        .map(|k| {
            let row = &series.x[k * features..(k + 1) * features];
            let moving = row.chunks(3).any(|f| f[1].abs() > STILL_RAD_S);
            since_move = if moving {
                Some(0)
            } else {
                since_move.map(|s| s + 1)
            };
            if k < start {
                0
            } else if moving {
                1
            } else if since_move.is_some_and(|s| s <= recent) {
                2
            } else {
                3
            }
        })
        .collect()
}

pub(super) const MOTION_CLASSES: [&str; 4] = ["first 1 s", "moving", "stopped <= 2 s", "held"];

/// Trials shown in `HeldOut::worst_trials`.
pub(super) const WORST_TRIALS: usize = 3;

/// What each trial was: "trial 12 (Index, Sinusoid)", with the log's
/// number when there are several.
pub(super) fn trial_labels(samples: &[RigSample]) -> BTreeMap<u32, (String, String)> {
    let mut out: BTreeMap<u32, (String, String)> = BTreeMap::new();
    for s in samples {
        out.entry(s.trial).or_insert_with(|| {
            let (log, trial) = (s.trial >> LOG_SHIFT, s.trial & ((1 << LOG_SHIFT) - 1));
            let log = if log == 0 {
                String::new()
            } else {
                format!("log {} ", log + 1)
            };
            (
                format!("{:?}", s.finger),
                format!("{log}trial {trial} ({:?}, {:?})", s.finger, s.primitive),
            )
        });
    }
    out
}

pub(super) fn held_out(
    group: &GroupData,
    model: &TrainedModel,
    set: &CalibrationSet,
    labels: &BTreeMap<u32, (String, String)>,
) -> Result<HeldOut> {
    let mut fingers: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let mut trials: Vec<(String, f64, usize)> = Vec::new();
    let mut motion = [(0.0, 0usize); MOTION_CLASSES.len()];
    let rate_hz = control::calibration::RigConfig::default().rate_hz;
    let mut total = 0.0;
    for series in group
        .series
        .iter()
        .filter(|s| set.split.get(&s.trial).is_some_and(|k| *k != Split::Train))
    {
        let pred = model.predict_series(series)?;
        let errors: Vec<f64> = pred
            .iter()
            .zip(&series.y)
            .enumerate()
            .map(|(i, (p, y))| f64::from((p - y) / model.norm.out_std[i % group.outputs]).powi(2))
            .collect();
        let e2: f64 = errors.iter().sum();
        for (class, step) in motion_classes(series, group.features, rate_hz)
            .into_iter()
            .zip(errors.chunks(group.outputs))
        {
            motion[class].0 += step.iter().sum::<f64>();
            motion[class].1 += step.len();
        }
        let (finger, trial) = labels
            .get(&series.trial)
            .cloned()
            .unwrap_or_else(|| ("?".into(), format!("trial {}", series.trial)));
        let f = fingers.entry(finger).or_default();
        f.0 += e2;
        f.1 += pred.len();
        trials.push((trial, e2, pred.len()));
        total += e2;
    }
    let share = |what: String, e2: f64, n: usize| Share {
        what,
        share: e2 / total.max(1e-12),
        nmse: e2 / n.max(1) as f64,
    };
    let mut by_finger: Vec<Share> = fingers
        .into_iter()
        .map(|(f, (e2, n))| share(f, e2, n))
        .collect();
    by_finger.sort_by(|a, b| b.share.total_cmp(&a.share));
    let by_motion = MOTION_CLASSES
        .iter()
        .zip(motion)
        .map(|(what, (e2, n))| share((*what).to_string(), e2, n))
        .collect();
    trials.sort_by(|a, b| b.1.total_cmp(&a.1));
    let worst_trials = trials
        .into_iter()
        .take(WORST_TRIALS)
        .map(|(t, e2, n)| share(t, e2, n))
        .collect();
    Ok(HeldOut {
        by_finger,
        by_motion,
        worst_trials,
    })
}

#[derive(Debug, Serialize)]
pub(super) struct Report {
    pub(super) hand: String,
    pub(super) trials: usize,
    pub(super) samples: usize,
    pub(super) ablation_group: String,
    pub(super) history: Vec<Row>,
    pub(super) types: Vec<Row>,
    pub(super) groups: Vec<GroupReport>,
    pub(super) bundle: PathBuf,
    /// The bundle on recorded grasps (`--validate`).
    pub(super) grasps: Option<crate::cli::grasp_check::GraspCheck>,
    pub(super) seconds: f64,
}

/// The report as the text `train torque` prints (the shipped `*-report.txt`).
pub(super) fn print(report: &Report, no_ablation: bool, overridden: bool) {
    if no_ablation {
        println!(
            "{}: {} trials, {} samples (normalised MSE)",
            report.hand, report.trials, report.samples
        );
    } else {
        println!(
            "{}: {} trials, {} samples; ablation on motor group {} (normalised test MSE)",
            report.hand, report.trials, report.samples, report.ablation_group
        );
        println!("\nHistory length (MLP 256-128-64, [q, q̇, τ̃])");
        println!("{:>4}  {:>9}", "n", "MSE");
        for r in &report.history {
            println!("{:>4}  {:>9.4}", r.history, r.test_nmse);
        }
        println!("\nModel type (n = 7)");
        println!("{:<20} {:>8} {:>9}", "type", "params", "MSE");
        for r in &report.types {
            println!("{:<20} {:>8} {:>9.4}", r.model, r.params, r.test_nmse);
        }
    }
    let which = if !overridden {
        "Chosen models (Table S3)"
    } else {
        "Models (Table S3 unless --model)"
    };
    println!("\n{which} → {}", report.bundle.display());
    println!(
        "{:<10} {:<22} {:>8} {:>8} {:>8} {:>9} {:>12} {:>7}",
        "group", "model", "params", "train", "val", "test MSE", "RMS err/RMS", "s"
    );
    let row = |group: &str, r: &Row, note: &str| {
        println!(
            "{:<10} {:<22} {:>8} {:>8.4} {:>8.4} {:>9.4} {:>11.1}% {:>7.0}   {note}",
            group,
            r.model,
            r.params,
            r.train_nmse,
            r.val_nmse,
            r.test_nmse,
            100.0 * r.test_rms_rel,
            r.seconds
        );
    };
    for g in &report.groups {
        row(&g.group, &g.chosen, &format!("plot {}", g.plot.display()));
    }
    for g in &report.groups {
        if let Some(r) = &g.runner_up {
            row(&g.group, r, "not shipped: higher validation NMSE");
        }
    }
    println!("\nWhere the held-out error sits (validation + test trials, share of squared error)");
    let shares = |v: &[Share]| {
        v.iter()
            .map(|s| format!("{} {:.0}% (NMSE {:.3})", s.what, 100.0 * s.share, s.nmse))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for g in &report.groups {
        println!(
            "{:<10} by finger: {}",
            g.group,
            shares(&g.held_out.by_finger)
        );
        println!("{:<10} by motion: {}", "", shares(&g.held_out.by_motion));
        println!(
            "{:<10} worst trials: {}",
            "",
            shares(&g.held_out.worst_trials)
        );
    }
    if let Some(c) = &report.grasps {
        print_grasps(c);
    }
    println!("\ntrained in {:.0} s", report.seconds);
}

pub(super) fn print_grasps(c: &crate::cli::grasp_check::GraspCheck) {
    println!(
        "\nOn grasps ({} episodes with the true torque): RMS err/RMS {:.1}% over {} joint \
         samples in contact (|τ| > {} N·m); {:.3} N·m RMS without contact",
        c.episodes,
        100.0 * c.contact_rms_rel,
        c.contact_samples,
        crate::cli::grasp_check::CONTACT_NM,
        c.free_rms_nm
    );
    for g in &c.groups {
        println!(
            "  {:<10} joint {}: {:>5.1}% of {:.3} N·m RMS over {} samples",
            g.group,
            g.joint + 1,
            100.0 * g.contact_rms_rel,
            g.contact_rms_nm,
            g.contact_samples
        );
    }
}

pub(super) fn plot_path(out: &Path, group: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "torque".into());
    out.with_file_name(format!("{stem}-{group}.png"))
}

/// Predicted against true torque over the loaded held-out trial with the
/// most load, for the first joint of the group's query.
pub(super) fn write_plot(
    path: &Path,
    hand: &str,
    g: &GroupData,
    m: &TrainedModel,
    set: &CalibrationSet,
) -> Result<()> {
    let series = g
        .series
        .iter()
        .filter(|s| s.loaded && set.split.get(&s.trial) == Some(&Split::Test))
        .max_by(|a, b| {
            let e = |s: &&control::calibration::dataset::Series| {
                s.y.iter().map(|v| v.abs()).sum::<f32>()
            };
            e(a).total_cmp(&e(b))
        })
        .context("no loaded test trial to plot")?;
    let pred = m.predict_series(series)?;
    let o = g.outputs;
    let truth: Vec<f64> = series.y.iter().step_by(o).map(|&v| f64::from(v)).collect();
    let predicted: Vec<f64> = pred.iter().step_by(o).map(|&v| f64::from(v)).collect();
    let title = format!(
        "{hand} {} {} - trial {} - N.m true (black) vs predicted (red)",
        g.name,
        m.spec.label(),
        series.trial & 0xfffff
    );
    crate::plot::line_plot(
        path,
        &title,
        &[(&truth, [20, 20, 20]), (&predicted, [220, 40, 40])],
    )
}
