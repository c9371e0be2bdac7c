//! `dexstudio train torque`: G_h from calibration logs (paper App. S2):
//! pooled by motor group (Table S3), split 80/10/10 by trial, normalised
//! MSE; the history-length and model-type ablations in the shape of Tables
//! S1/S2, the chosen models saved as a calibration bundle the contact
//! channel loads, and a plot of predicted against true torque over a
//! held-out trial per motor group.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use control::calibration::RigSample;
use control::calibration::dataset::{CalibrationSet, GroupData};
use control::calibration::train::{ModelSpec, ModelType, TrainConfig, TrainedModel, train};
use indicatif::{ProgressBar, ProgressStyle};

use super::calibrate::CALIBRATION_TASK;

mod report;

use report::{
    GroupReport, Report, Row, held_out, held_out_rms_rel, plot_path, print_grasps, trial_labels,
    unfit_groups, write_plot,
};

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

/// `load_samples` numbers the trials of the k-th log from `k << LOG_SHIFT`.
const LOG_SHIFT: u32 = 20;

/// `--budget-s` bounds, s.
const MIN_BUDGET_S: u64 = 5;
const MAX_BUDGET_S: u64 = 86_400;

/// Largest held-out RMS error / RMS torque a bundle ships with without
/// `--force` (the shipped bundles: 5–10 %; a model this far off tells the
/// contact channel little more than the effort proxy alone).
pub const MAX_SHIP_RMS_REL: f64 = 0.5;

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

/// Every rig sample of the logs, trials renumbered across files.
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
    report::print(&report, args.no_ablation, !args.models.is_empty());
    Ok(())
}

#[cfg(test)]
#[path = "train_torque/tests.rs"]
mod tests;
