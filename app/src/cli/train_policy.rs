//! `dexstudio train policy`: MARC (or sDiT, or an ablation) trained on
//! recorded demonstrations — successful episodes only, trimmed, up to the
//! end of the lift — with held-out episodes for a validation loss, a
//! progress bar, checkpoints every N steps, `--resume`, and a loss-curve PNG
//! beside the checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use control::policy::checkpoint::{Checkpoint, Tensors};
use control::policy::train::Trainer;
use control::policy::{Demo, PolicyConfig, PolicyDataset, Variant};
use indicatif::{ProgressBar, ProgressStyle};
use retarget::rng::Rng;

use crate::policy::dataset::load_demos;

#[derive(Debug, Args)]
pub struct TrainPolicyArgs {
    /// Dataset directories or episode files (several are pooled: the action
    /// space is shared across hands).
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// `cpu`, `paper` or a TOML file with every setting (docs/policy.md).
    #[arg(long, default_value = "cpu")]
    pub config: String,
    /// marc, sdit, no-force, no-tip-position or h48.
    #[arg(long, default_value = "marc")]
    pub variant: String,
    /// The checkpoint (safetensors); the loss curve goes beside it as .png.
    #[arg(long)]
    pub out: PathBuf,
    /// Optimisation steps (default: the config's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Continue from `--out` (its weights and step count).
    #[arg(long)]
    pub resume: bool,
    /// Start every stream's backbone from a torchvision ResNet-18 state dict
    /// (safetensors, torchvision names; fits the `paper` widths).
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The share of episodes held out for the validation loss (at least one
    /// when there are two or more).
    #[arg(long, default_value_t = 0.1)]
    pub val_fraction: f64,
    /// No progress bar (logs and tests).
    #[arg(long)]
    pub quiet: bool,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct TrainReport {
    pub train_episodes: usize,
    pub val_episodes: usize,
    pub steps: usize,
    pub final_loss: f32,
    pub val_loss: Option<f32>,
    pub steps_per_s: f64,
}

pub fn run(args: &TrainPolicyArgs) -> Result<TrainReport> {
    let variant = Variant::from_name(&args.variant).with_context(|| {
        format!(
            "unknown variant `{}` (marc, sdit, no-force, no-tip-position, h48)",
            args.variant
        )
    })?;
    let mut cfg = PolicyConfig::named_or_file(&args.config)
        .with_context(|| format!("reading the policy config `{}`", args.config))?
        .with_variant(variant);
    if let Some(n) = args.steps {
        cfg.steps = n;
    }
    cfg.validate()?;
    let bar = progress(
        args.quiet,
        0,
        "{bar:40} {pos}/{len} episodes decoded · {msg}",
    );
    let loaded = load_demos(&args.dataset, &cfg, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })
    .context("reading the demonstrations")?;
    bar.finish_and_clear();
    for (p, why) in &loaded.skipped {
        eprintln!("skipped {}: {why}", p.display());
    }
    if loaded.demos.is_empty() {
        bail!(
            "no successful episode to train on in {} ({} skipped)",
            args.dataset
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            loaded.skipped.len()
        );
    }
    let (train, val) = split(loaded.demos, args.val_fraction, args.seed);
    let mut hands: Vec<String> = train.iter().map(|d| d.hand.clone()).collect();
    hands.sort();
    hands.dedup();
    let episodes: Vec<String> = train.iter().map(|d| d.id.clone()).collect();
    let (n_train, n_val) = (train.len(), val.len());
    let ticks: usize = train.iter().map(Demo::len).sum();
    let data = PolicyDataset::new(train)?;
    if args.resume && args.backbone.is_some() && args.out.exists() {
        bail!(
            "--backbone starts a new training; --resume continues {} with its own weights",
            args.out.display()
        );
    }
    let mut trainer = if args.resume && args.out.exists() {
        let ckpt = Checkpoint::load(&args.out).context("reading the checkpoint to resume")?;
        check_resume(&ckpt, &cfg, variant, &hands, &args.out)?;
        let mut t = Trainer::resume(&ckpt, data, val)?;
        t.cfg.steps = cfg.steps;
        t
    } else {
        let mut t = Trainer::new(cfg.clone(), variant, data, val, args.seed)?;
        if let Some(file) = &args.backbone {
            let got = t
                .load_backbone(file)
                .with_context(|| format!("loading the backbone {}", file.display()))?;
            println!(
                "backbone {}: {} parameters into each of {} encoders",
                file.display(),
                got.per_stream,
                got.streams
            );
        }
        t
    };
    println!(
        "training {} ({} config) on {n_train} episodes ({ticks} ticks) of {}, {n_val} held out; {} steps of batch {}",
        variant.name(),
        args.config,
        hands.join(", "),
        cfg.steps,
        cfg.batch
    );
    let bar = progress(
        args.quiet,
        cfg.steps as u64,
        "{bar:40} {pos}/{len} steps · {msg} · eta {eta}",
    );
    bar.set_position(trainer.step as u64);
    let mut losses: Vec<f64> = Vec::new();
    let mut vals: Vec<(usize, f64)> = Vec::new();
    let mut ema: Option<f32> = None;
    let mut last_val = None;
    let start = Instant::now();
    let first_step = trainer.step;
    let version = env!("CARGO_PKG_VERSION");
    while trainer.step < cfg.steps {
        let loss = trainer.step()?;
        let e = ema.map_or(loss, |e| 0.95 * e + 0.05 * loss);
        ema = Some(e);
        losses.push(f64::from(loss));
        let done = trainer.step - first_step;
        let rate = done as f64 / start.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(trainer.step as u64);
        bar.set_message(format!(
            "loss {e:.4}{} · {rate:.2} steps/s",
            last_val
                .map(|v: f32| format!(" · val {v:.4}"))
                .unwrap_or_default()
        ));
        if trainer.step % cfg.checkpoint_every == 0 || trainer.step == cfg.steps {
            last_val = trainer.validate()?;
            if let Some(v) = last_val {
                vals.push((losses.len(), f64::from(v)));
            }
            let meta = trainer.meta(hands.clone(), episodes.clone(), version, e, last_val);
            save(&args.out, &meta, &trainer.tensors()?)?;
            plot_losses(&args.out, &losses, &vals)?;
            if bar.is_hidden() {
                // No terminal to draw on (a log, --quiet): one line per checkpoint.
                println!(
                    "step {}/{} · loss {e:.4}{} · {rate:.2} steps/s · checkpoint {}",
                    trainer.step,
                    cfg.steps,
                    last_val
                        .map(|v| format!(" · val {v:.4}"))
                        .unwrap_or_default(),
                    args.out.display()
                );
            }
        }
    }
    bar.finish_and_clear();
    let steps_per_s = (trainer.step - first_step) as f64 / start.elapsed().as_secs_f64().max(1e-9);
    let report = TrainReport {
        train_episodes: n_train,
        val_episodes: n_val,
        steps: trainer.step,
        final_loss: ema.unwrap_or(f32::NAN),
        val_loss: last_val,
        steps_per_s,
    };
    println!(
        "{}: {} steps, loss {:.4}{}, {:.2} steps/s; loss curve {}",
        args.out.display(),
        report.steps,
        report.final_loss,
        report
            .val_loss
            .map(|v| format!(", validation {v:.4}"))
            .unwrap_or_default(),
        report.steps_per_s,
        args.out.with_extension("png").display()
    );
    Ok(report)
}

fn progress(quiet: bool, len: u64, template: &str) -> ProgressBar {
    let bar = ProgressBar::new(len).with_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Held-out episodes: a seeded shuffle, the first `fraction` of them (at
/// least one when there are two or more).
fn split(mut demos: Vec<Demo>, fraction: f64, seed: u64) -> (Vec<Demo>, Vec<Demo>) {
    demos.sort_by(|a, b| a.id.cmp(&b.id));
    let mut rng = Rng::new(seed ^ 0x0A11_0CA7_E5E7_5EED);
    for i in (1..demos.len()).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize;
        demos.swap(i, j.min(i));
    }
    let n_val = if demos.len() >= 2 {
        ((demos.len() as f64 * fraction.clamp(0.0, 0.5)).round() as usize).max(1)
    } else {
        0
    };
    let val = demos.drain(..n_val).collect();
    (demos, val)
}

/// A resumed run must be the same network, variant and hands.
fn check_resume(
    ckpt: &Checkpoint,
    cfg: &PolicyConfig,
    variant: Variant,
    hands: &[String],
    path: &Path,
) -> Result<()> {
    let m = &ckpt.meta;
    let mut theirs = m.config.clone();
    theirs.steps = cfg.steps;
    if theirs != *cfg {
        bail!(
            "{}: the checkpoint's config differs from this run's (resume with the same --config and --variant):\n{}",
            path.display(),
            config_diff(&m.config, cfg)
        );
    }
    if m.variant != variant {
        bail!(
            "{}: the checkpoint is {}, this run asks for {}",
            path.display(),
            m.variant.name(),
            variant.name()
        );
    }
    if m.hands != hands {
        bail!(
            "{}: the checkpoint was trained on {}, this dataset has {}",
            path.display(),
            m.hands.join(", "),
            hands.join(", ")
        );
    }
    Ok(())
}

fn config_diff(a: &PolicyConfig, b: &PolicyConfig) -> String {
    let (ta, tb) = (a.to_toml(), b.to_toml());
    ta.lines()
        .zip(tb.lines())
        .filter(|(x, y)| x != y)
        .map(|(x, y)| format!("  checkpoint {x}  ·  here {y}"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn save(path: &Path, meta: &control::policy::CheckpointMeta, tensors: &Tensors) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Checkpoint::save(path, meta, tensors)
        .with_context(|| format!("writing the checkpoint {}", path.display()))
}

/// The training loss (a moving average over 50 steps, blue) and the
/// validation loss held between its evaluations (orange).
fn plot_losses(out: &Path, losses: &[f64], vals: &[(usize, f64)]) -> Result<()> {
    let smooth: Vec<f64> = losses
        .iter()
        .enumerate()
        .map(|(i, _)| {
            let lo = i.saturating_sub(49);
            losses[lo..=i].iter().sum::<f64>() / (i + 1 - lo) as f64
        })
        .collect();
    let mut val_series = vec![f64::NAN; losses.len()];
    for w in 0..vals.len() {
        let (from, v) = vals[w];
        let to = vals.get(w + 1).map_or(losses.len(), |n| n.0);
        for x in val_series.iter_mut().take(to).skip(from.saturating_sub(1)) {
            *x = v;
        }
    }
    crate::plot::line_plot(
        &out.with_extension("png"),
        "flow-matching loss (blue: training, 50-step mean; orange: validation)",
        &[(&smooth, [40, 90, 200]), (&val_series, [230, 120, 20])],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo(id: &str) -> Demo {
        Demo {
            id: id.into(),
            ..Demo::default()
        }
    }

    #[test]
    fn the_split_holds_out_a_share_and_is_seeded() {
        let demos: Vec<Demo> = (0..20).map(|i| demo(&format!("e{i:02}"))).collect();
        let (t, v) = split(demos.clone(), 0.1, 3);
        assert_eq!((t.len(), v.len()), (18, 2));
        let (_, v2) = split(demos, 0.1, 3);
        assert_eq!(
            v.iter().map(|d| &d.id).collect::<Vec<_>>(),
            v2.iter().map(|d| &d.id).collect::<Vec<_>>()
        );
        let (t, v) = split(vec![demo("a")], 0.1, 0);
        assert_eq!((t.len(), v.len()), (1, 0));
    }
}
