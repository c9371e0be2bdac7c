//! `dexstudio train torque`: G_h from calibration logs (paper App. S2):
//! pooled by motor group (Table S3), split 80/10/10 by trial, normalised
//! MSE; the history-length and model-type ablations in the shape of Tables
//! S1/S2, the chosen models saved as a calibration bundle the contact
//! channel loads, and a plot of predicted against true torque over a
//! held-out trial per motor group.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use control::calibration::RigSample;
use control::calibration::dataset::{CalibrationSet, GroupData, Series, Split};
use control::calibration::train::{ModelSpec, ModelType, TrainConfig, TrainedModel, train};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::calibrate::CALIBRATION_TASK;

#[derive(Debug, Args)]
pub struct TrainTorqueArgs {
    /// The hand the logs were recorded with.
    #[arg(long)]
    pub hand: String,
    /// A calibration log, or a directory of them: at least 20 trials,
    /// half of them loaded, and 10 for each finger the logs tether (so
    /// that each has training, validation and test trials).
    #[arg(long)]
    pub data: PathBuf,
    /// The calibration bundle to write (safetensors); plots go beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Fewer epochs per model (for trying the pipeline).
    #[arg(long)]
    pub quick: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also run the trained (or, with `--repack`, the re-packed) bundle over
    /// grasps: session episodes recorded with `dexstudio record
    /// --ideal-torque` (a file or a directory), and report its error there
    /// beside the rig's — two bundles on the same grasps compare like for
    /// like.
    #[arg(long)]
    pub validate: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    /// Train this model for one motor group instead of the shipped choice
    /// (Table S3): `GROUP=mlp:N:W1,W2,…`, `GROUP=cnn:N:C` or
    /// `GROUP=lstm:N:H:L`, e.g. `j3j4=mlp:7:256,128,64`. Repeatable. A CNN
    /// can be tried but not saved (the runtime runs MLPs and LSTMs).
    #[arg(long = "model", value_name = "GROUP=SPEC")]
    pub models: Vec<String>,
    /// Train only the models of the bundle, not the history and model-type
    /// ablations (for tuning one hand's calibration quickly).
    #[arg(long)]
    pub no_ablation: bool,
    /// Wall-clock budget per LSTM in seconds (default 150, 40 with
    /// `--quick`; two thirds of it in the ablation); a flat model gets a
    /// fifth of it. At least 5 s, at most a day.
    #[arg(long, value_name = "S")]
    pub budget_s: Option<u64>,
    /// Write the bundle even when a motor group's held-out error exceeds
    /// 50 % (RMS error over RMS torque on the loaded validation and test
    /// trials). Without it such a bundle is refused: nothing is written and
    /// the command fails; with it, it is written with a warning.
    #[arg(long)]
    pub force: bool,
    /// AdamW's peak learning rate (cosine-decayed over the run and halved
    /// on validation plateaus; default 2e-3).
    #[arg(long, value_name = "LR")]
    pub learning_rate: Option<f64>,
    /// Train nothing: re-pack this existing bundle's models into `--out`
    /// with what newer bundles carry (the rig's sample rate, the hand's
    /// joints, the no-contact deadband measured on every no-load trial of
    /// `--data`, which must be a fresh log: `dexstudio calibrate` with a
    /// seed the bundle was not trained on).
    #[arg(long, value_name = "BUNDLE")]
    pub repack: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct Row {
    model: String,
    history: usize,
    params: usize,
    train_nmse: f64,
    val_nmse: f64,
    test_nmse: f64,
    test_rms_rel: f64,
    epochs: usize,
    seconds: f64,
}

impl Row {
    fn of(m: &TrainedModel) -> Self {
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
struct GroupReport {
    group: String,
    chosen: Row,
    /// The candidate it beat on validation NMSE (Table S3's LSTM against
    /// the MLP-large at n = 7).
    runner_up: Option<Row>,
    /// Where the shipped model's error sits on the held-out trials.
    held_out: HeldOut,
    plot: PathBuf,
}

/// A share of the held-out squared error (normalised units).
#[derive(Debug, Serialize)]
struct Share {
    what: String,
    /// Of the group's held-out squared error.
    share: f64,
    nmse: f64,
}

/// The shipped model's error on the validation and test trials, by finger,
/// and the trials that carry most of it (a rig operator's list of what to
/// look at or re-run: a few trials far from the rest often dominate).
#[derive(Debug, Serialize)]
struct HeldOut {
    by_finger: Vec<Share>,
    /// By what the group's joints were doing at the step: the first second
    /// of a trial (its history starts there), moving, stopped within the
    /// last 2 s (what a 40-step window still sees), or held longer.
    by_motion: Vec<Share>,
    worst_trials: Vec<Share>,
}

/// `--budget-s` bounds, s.
const MIN_BUDGET_S: u64 = 5;
const MAX_BUDGET_S: u64 = 86_400;

/// Largest held-out RMS error / RMS torque a bundle ships with without
/// `--force` (the shipped bundles: 5–10 %; a model this far off tells the
/// contact channel little more than the effort proxy alone).
pub const MAX_SHIP_RMS_REL: f64 = 0.5;

/// RMS torque error over RMS torque on the loaded validation and test
/// trials of `group`; `None` when they carry no torque to compare with.
fn held_out_rms_rel(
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
fn unfit_groups(scores: &[(String, Option<f64>)]) -> Vec<String> {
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
fn motion_classes(series: &Series, features: usize, rate_hz: f64) -> Vec<usize> {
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

const MOTION_CLASSES: [&str; 4] = ["first 1 s", "moving", "stopped <= 2 s", "held"];

/// Trials shown in `HeldOut::worst_trials`.
const WORST_TRIALS: usize = 3;

/// `load_samples` numbers the trials of the k-th log from `k << LOG_SHIFT`.
const LOG_SHIFT: u32 = 20;

/// What each trial was: "trial 12 (Index, Sinusoid)", with the log's
/// number when there are several.
fn trial_labels(samples: &[RigSample]) -> BTreeMap<u32, (String, String)> {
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

fn held_out(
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
struct Report {
    hand: String,
    trials: usize,
    samples: usize,
    ablation_group: String,
    history: Vec<Row>,
    types: Vec<Row>,
    groups: Vec<GroupReport>,
    bundle: PathBuf,
    /// The bundle on recorded grasps (`--validate`).
    grasps: Option<crate::cli::grasp_check::GraspCheck>,
    seconds: f64,
}

/// Every rig sample of the logs, trials renumbered across files.
/// The bundle of `files` with what it was calibrated on: the rig's rate (from
/// the log's timestamps), the hand's joints and the no-contact deadband
/// measured on the validation no-load trials (`calibration::deadband`).
fn bundle_with_deadband(
    hand: &retarget::Hand,
    calibration_id: String,
    files: &[(String, Vec<u8>)],
    samples: &[RigSample],
    include: impl Fn(u32) -> bool,
) -> Result<Vec<u8>> {
    use control::calibration::deadband;
    let m = &hand.model;
    let mut info = control::predictor::BundleInfo {
        hand: hand.name.clone(),
        calibration_id,
        sample_rate_hz: deadband::sample_rate_hz(samples)
            .context("the log is too short to tell the rig's sample rate")?,
        joint_names: m
            .dofs
            .iter()
            .map(|d| m.joints[d.joint].name.clone())
            .collect(),
        no_load_deadband_nm: Vec::new(),
    };
    let plain = control::predictor::write_bundle(&info, files)?;
    let measured = deadband::no_load_deadband(samples, include, m.dof_count(), || {
        control::predictor::predictor_from_bundle(&plain, "<new bundle>", hand).map(|(p, _)| p)
    })?;
    match measured {
        Some(d) => info.no_load_deadband_nm = d,
        None => return Ok(plain),
    }
    Ok(control::predictor::write_bundle(&info, files)?)
}

/// `--repack`: the models of `old` with new metadata, written to `--out`.
fn repack(
    args: &TrainTorqueArgs,
    old: &Path,
    hand: &retarget::Hand,
    samples: &[RigSample],
    grasps: Option<&crate::cli::grasp_check::Grasps>,
) -> Result<()> {
    let bytes = std::fs::read(old).with_context(|| format!("reading {}", old.display()))?;
    let name = old.to_string_lossy();
    let files = control::predictor::bundle_files(&bytes, &name)?;
    let (_, calibration_id) = control::predictor::bundle_hand_and_id(&bytes, &name)?;
    // A bundle re-packed on a fresh log was fitted on none of its trials.
    let bundle = bundle_with_deadband(hand, calibration_id, &files, samples, |_| true)?;
    let (_, info) = control::predictor::predictor_from_bundle(&bundle, &name, hand)
        .context("re-loading the re-packed bundle")?;
    std::fs::write(&args.out, &bundle)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "re-packed {} into {}: {} Hz, {} joints, no-load deadband (N·m) {:?}",
        old.display(),
        args.out.display(),
        info.sample_rate_hz,
        info.joint_names.len(),
        info.no_load_deadband_nm
    );
    // The same grasps as another bundle's `--validate`: a like-for-like
    // comparison of two calibrations.
    if let Some(g) = grasps {
        let check = g
            .score(&bundle, &args.out.to_string_lossy(), hand)
            .context("running the bundle over the grasps")?;
        print_grasps(&check);
    }
    Ok(())
}

fn load_samples(hand: &str, path: &Path) -> Result<Vec<RigSample>> {
    let mut all = Vec::new();
    for (k, file) in recorder::catalog::mcap_files(path, "a calibration log")?
        .iter()
        .enumerate()
    {
        let meta = recorder::EpisodeReader::open(file)
            .and_then(|r| r.meta())
            .with_context(|| format!("reading {}", file.display()))?;
        if meta.task != CALIBRATION_TASK {
            bail!(
                "{} is a {:?} episode, not a calibration log",
                file.display(),
                meta.task
            );
        }
        if meta.hand != hand {
            bail!(
                "{} was recorded with hand {:?}, not {hand:?}",
                file.display(),
                meta.hand
            );
        }
        let (_, samples) = recorder::calibration::read_samples(file)
            .with_context(|| format!("reading {}", file.display()))?;
        // Trials are renumbered into LOG_SHIFT bits per log: a trial number
        // past them (a corrupt log) or too many logs would collide.
        if let Some(s) = samples.iter().find(|s| s.trial >> LOG_SHIFT != 0) {
            bail!(
                "{}: sample at {} ns has trial number {} (at most {}): a corrupt log?",
                file.display(),
                s.t_ns,
                s.trial,
                (1u32 << LOG_SHIFT) - 1
            );
        }
        let log = u32::try_from(k)
            .ok()
            .filter(|k| *k < 1 << (32 - LOG_SHIFT))
            .with_context(|| format!("more than {} calibration logs", 1u32 << (32 - LOG_SHIFT)))?;
        all.extend(samples.into_iter().map(|mut s| {
            s.trial += log << LOG_SHIFT;
            s
        }));
    }
    Ok(all)
}

/// The small MLP of the model-type ablation (paper Table S2: "the smallest
/// MLP is used" where the types tie).
fn small_mlp() -> ModelSpec {
    ModelSpec::mlp(7, &[64, 32])
}

/// The MLP-large of Table S3 (the Inspire thumb) at n = 7.
fn large_mlp() -> ModelSpec {
    ModelSpec::mlp(7, &[256, 128, 64])
}

/// What the shipped choice of Table S3 has to beat on validation to ship,
/// if anything: a recurrent model is bounded by its time budget on these
/// cores (the flat MLP-large may beat it); a larger MLP may fit its few
/// hundred training trials rather than the actuator (the Inspire thumb's
/// MLP-large did: train NMSE 0.0013 against 0.010 on validation), and then
/// the small one validates better.
fn rival_spec(chosen: &ModelSpec) -> Option<ModelSpec> {
    match chosen.kind {
        ModelType::Lstm => Some(large_mlp()),
        ModelType::Mlp if *chosen != small_mlp() => Some(small_mlp()),
        _ => None,
    }
}

/// What each hand family ships (paper Table S3).
fn chosen_spec(family: retarget::HandFamily, group: &GroupData) -> ModelSpec {
    if family == retarget::HandFamily::Inspire {
        if group.outputs == 1 {
            small_mlp()
        } else {
            large_mlp()
        }
    } else {
        ModelSpec::lstm(25, 64, 2)
    }
}

/// How one job trains, from the run's base settings. Every model decays
/// its rate on plateaus of 4× the base patience and stops when the rate is
/// spent, on its budget or at its epoch cap, not on patience:
/// - the flat models (seconds an epoch) get 30× the epochs and a fifth of
///   the budget: 90 cosine epochs had left the MLP 64-32 at j3j4 test NMSE
///   0.022 where training to its plateaus reached 0.011 (Wuji);
/// - the LSTMs, still improving after 30 epochs, 3× the epochs, the whole
///   budget (two thirds in the ablation), batches of 64 (≈ 12 000
///   windows/s on two cores either way: more steps) and the every-step
///   loss; an early stall (epochs 10–22 of one log) is not their end.
fn job_config(base: &TrainConfig, what: &str, spec: &ModelSpec) -> TrainConfig {
    let mut config = base.clone();
    config.plateau_decay = Some(4 * base.patience);
    if spec.kind == ModelType::Lstm {
        config.max_epochs *= 3;
        config.batch = 64;
        config.every_step_loss = true;
        if !what.starts_with("final:") {
            config.time_budget = config.time_budget * 2 / 3;
        }
    } else {
        config.max_epochs *= 30;
        config.time_budget /= 5;
    }
    config.patience = config.max_epochs;
    config
}

/// `--model GROUP=SPEC` overrides, checked against the hand's motor groups.
fn model_overrides(args: &TrainTorqueArgs, groups: &[String]) -> Result<Vec<(String, ModelSpec)>> {
    let mut out: Vec<(String, ModelSpec)> = Vec::new();
    for text in &args.models {
        let (group, spec) = text.split_once('=').with_context(|| {
            format!("--model {text:?}: expected GROUP=SPEC, e.g. j3j4=lstm:25:64:2")
        })?;
        let group = group.trim();
        if !groups.iter().any(|g| g == group) {
            bail!(
                "--model {text:?}: {} has no motor group {group:?} (its groups: {})",
                args.hand,
                groups.join(", ")
            );
        }
        if out.iter().any(|(g, _)| g == group) {
            bail!("--model names motor group {group:?} twice");
        }
        let spec: ModelSpec = spec.parse().with_context(|| format!("--model {text:?}"))?;
        if spec.kind == ModelType::Cnn {
            bail!(
                "--model {text:?}: a CNN is compared in the ablation but cannot be saved in a \
                 bundle (the runtime runs MLPs and LSTMs)"
            );
        }
        out.push((group.to_string(), spec));
    }
    Ok(out)
}

pub fn run(args: &TrainTorqueArgs) -> Result<()> {
    let started = Instant::now();
    let hand = crate::hands::load(&crate::hands::HandSource::Bundled(&args.hand))?;
    let group_names: Vec<String> = control::predictor::motor_groups(&hand)
        .into_iter()
        .filter(|(_, queries)| !queries.is_empty())
        .map(|(name, _)| name.to_string())
        .collect();
    // Checked before the logs are read: a typo costs nothing.
    let overrides = model_overrides(args, &group_names)?;
    if let Some(lr) = args.learning_rate
        && !(lr.is_finite() && lr > 0.0 && lr < 1.0)
    {
        bail!("--learning-rate {lr}: expected a rate between 0 and 1, e.g. 2e-3");
    }
    if let Some(b) = args.budget_s
        && !(MIN_BUDGET_S..=MAX_BUDGET_S).contains(&b)
    {
        bail!(
            "--budget-s {b}: expected {MIN_BUDGET_S} to {MAX_BUDGET_S} s per model (a flat \
             model gets a fifth of it; below {MIN_BUDGET_S} s nothing trains far enough to ship)"
        );
    }
    let config = TrainConfig {
        seed: args.seed,
        max_epochs: if args.quick { 8 } else { 30 },
        patience: if args.quick { 3 } else { 6 },
        time_budget: std::time::Duration::from_secs(args.budget_s.unwrap_or(if args.quick {
            40
        } else {
            150
        })),
        learning_rate: args
            .learning_rate
            .unwrap_or(TrainConfig::default().learning_rate),
        ..TrainConfig::default()
    };
    // Model sizes against `calibration::train::limits`, for the features
    // each group will have, before anything is read or sized.
    for (name, queries) in control::predictor::motor_groups(&hand) {
        let (Some(q), Some((_, spec))) = (
            queries.first(),
            overrides.iter().find(|(g, _)| g.as_str() == name),
        ) else {
            continue;
        };
        let batch = job_config(&config, "final:", spec).batch;
        spec.check_size(3 * q.len(), q.len(), batch)
            .with_context(|| format!("--model {name}={}", spec.label()))?;
    }
    // Every path before the logs are read: a bad `--out` would otherwise
    // surface after the whole training run.
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    super::latent::check_output_file(&args.out, "--out")?;
    recorder::catalog::mcap_files(&args.data, "a calibration log")?;
    // The grasps are read and checked before the long part.
    let grasps = args
        .validate
        .as_deref()
        .map(|dir| {
            crate::cli::grasp_check::Grasps::load(&hand, dir)
                .with_context(|| format!("reading the grasps in {}", dir.display()))
        })
        .transpose()?;
    let samples = load_samples(&args.hand, &args.data)?;
    if let Some(old) = &args.repack {
        return repack(args, old, &hand, &samples, grasps.as_ref());
    }
    let set =
        CalibrationSet::build(&hand, &samples, args.seed).context("building the training set")?;
    let trials = set.split.len();
    let main = set
        .groups
        .iter()
        .max_by_key(|g| g.series.len())
        .context("no motor groups")?;
    let mut jobs: Vec<(String, &GroupData, ModelSpec)> = Vec::new();
    if !args.no_ablation {
        for n in [1, 5, 7, 15, 25, 40] {
            jobs.push(("history".into(), main, ModelSpec::mlp(n, &[256, 128, 64])));
        }
        for spec in [
            small_mlp(),
            ModelSpec::cnn(7, 32),
            ModelSpec::lstm(7, 64, 2),
        ] {
            jobs.push(("type".into(), main, spec));
        }
    }
    for g in &set.groups {
        let chosen = overrides.iter().find(|(name, _)| *name == g.name);
        let spec = chosen.map_or_else(|| chosen_spec(hand.family, g), |(_, spec)| spec.clone());
        // Table S3's choice ships only if it validates better than its
        // rival (an explicit `--model` has none).
        let rival = chosen.is_none().then(|| rival_spec(&spec)).flatten();
        jobs.push((format!("final:{}", g.name), g, spec));
        if let Some(rival) = rival {
            jobs.push((format!("rival:{}", g.name), g, rival));
        }
    }
    let max_epochs = config.max_epochs;
    let bar = ProgressBar::new((jobs.len() * max_epochs) as u64).with_style(
        ProgressStyle::with_template("{bar:40} {msg} · eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut history = Vec::new();
    let mut types = Vec::new();
    let mut finals: Vec<(&GroupData, TrainedModel)> = Vec::new();
    let mut rivals: Vec<(&GroupData, TrainedModel)> = Vec::new();
    let mut trained: Vec<(String, ModelSpec, TrainConfig, TrainedModel)> = Vec::new();
    for (k, (what, group, spec)) in jobs.iter().enumerate() {
        let label = format!("{} {} {}", what, group.name, spec.label());
        let base = (k * max_epochs) as u64;
        let config = job_config(&config, what, spec);
        // The same model of the same group with the same settings is the
        // same job, trained once: the MLP-large at n = 7 of the history
        // table is the Wuji LSTMs' rival, the model-type table's MLP 64-32
        // the Inspire fingers' shipped model.
        let cached = trained
            .iter()
            .find(|(g, s, c, _)| *g == group.name && s == spec && *c == config)
            .map(|t| t.3.clone());
        let m = match cached {
            Some(m) => m,
            None => {
                let m = train(group, &set.split, spec, &config, &mut |epoch, max, val| {
                    let epoch = epoch * max_epochs / max.max(1);
                    bar.set_position(base + epoch as u64);
                    bar.set_message(format!(
                        "[{}/{}] {label}: val NMSE {val:.4}",
                        k + 1,
                        jobs.len()
                    ));
                })
                .with_context(|| format!("training {label}"))?;
                trained.push((group.name.clone(), spec.clone(), config, m.clone()));
                m
            }
        };
        bar.set_position(base + max_epochs as u64);
        match what.as_str() {
            "history" => history.push(m),
            "type" => types.push(m),
            w if w.starts_with("rival:") => rivals.push((group, m)),
            _ => finals.push((group, m)),
        }
    }
    bar.finish_and_clear();
    // Per group: the shipped model and the one it beat on validation.
    let mut runners_up: Vec<Option<TrainedModel>> = Vec::new();
    for (g, m) in &mut finals {
        let Some(k) = rivals.iter().position(|(r, _)| r.name == g.name) else {
            runners_up.push(None);
            continue;
        };
        let (_, mut rival) = rivals.swap_remove(k);
        if rival.val_nmse < m.val_nmse {
            std::mem::swap(m, &mut rival);
        }
        runners_up.push(Some(rival));
    }

    // The bundle.
    let calibration_id = format!(
        "{}-{}",
        args.hand,
        args.out
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default()
    );
    // Refuse to ship a bundle that does not know the hand.
    let mut scores = Vec::new();
    for (g, m) in &finals {
        scores.push((
            g.name.clone(),
            held_out_rms_rel(g, m, &set).with_context(|| format!("scoring {}", g.name))?,
        ));
    }
    let unfit = unfit_groups(&scores);
    if !unfit.is_empty() {
        let why = format!(
            "the bundle is over the {:.0} % held-out error a bundle may ship with ({}); more \
             trials (`dexstudio calibrate` without --quick) or a longer --budget-s usually help",
            100.0 * MAX_SHIP_RMS_REL,
            unfit.join("; ")
        );
        if !args.force {
            bail!(
                "{why}; nothing written to {} (--force writes it anyway)",
                args.out.display()
            );
        }
        eprintln!("WARNING: {why}; writing it anyway (--force)");
    }
    let mut files = Vec::new();
    for (g, m) in &finals {
        let bytes = m
            .to_safetensors(&[("hand", args.hand.clone()), ("group", g.name.clone())])?
            .context("the chosen model has no runtime format")?;
        files.push((g.name.clone(), bytes));
    }
    let bundle = bundle_with_deadband(
        &hand,
        calibration_id,
        &files,
        &samples,
        control::calibration::deadband::validation(&set.split),
    )?;
    std::fs::write(&args.out, &bundle)
        .with_context(|| format!("writing {}", args.out.display()))?;
    // Check it loads the way the contact channel loads it.
    control::predictor::predictor_from_bundle(&bundle, &args.out.to_string_lossy(), &hand)
        .context("re-loading the written bundle")?;

    let grasps = grasps
        .map(|g| g.score(&bundle, &args.out.to_string_lossy(), &hand))
        .transpose()
        .context("running the bundle over the grasps")?;
    let labels = trial_labels(&samples);
    let mut groups = Vec::new();
    for ((g, m), runner_up) in finals.iter().zip(&runners_up) {
        let plot = plot_path(&args.out, &g.name);
        write_plot(&plot, &args.hand, g, m, &set)?;
        groups.push(GroupReport {
            group: g.name.clone(),
            chosen: Row::of(m),
            runner_up: runner_up.as_ref().map(Row::of),
            held_out: held_out(g, m, &set, &labels)
                .with_context(|| format!("the held-out error of {}", g.name))?,
            plot,
        });
    }
    let report = Report {
        hand: args.hand.clone(),
        trials,
        samples: samples.len(),
        ablation_group: main.name.clone(),
        history: history.iter().map(Row::of).collect(),
        types: types.iter().map(Row::of).collect(),
        groups,
        bundle: args.out.clone(),
        grasps,
        seconds: started.elapsed().as_secs_f64(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    if args.no_ablation {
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
    let which = if args.models.is_empty() {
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
    Ok(())
}

fn print_grasps(c: &crate::cli::grasp_check::GraspCheck) {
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

fn plot_path(out: &Path, group: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "torque".into());
    out.with_file_name(format!("{stem}-{group}.png"))
}

/// Predicted against true torque over the loaded held-out trial with the
/// most load, for the first joint of the group's query.
fn write_plot(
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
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
}
