//! `dexstudio train latent` and `dexstudio latent eval`: the hand-pose
//! autoencoder (paper Sec. 4.1) and its PCA baseline.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use retarget::keypoints::keypoint_name;
use retarget::keypoints::{N_VALUES, to_flat};
use retarget::latent::{KeypointErrors, LatentModel, Pca};
use retarget::latent_train::{TrainConfig, evaluate, train};

use super::keypoints_csv;

#[derive(Debug, Args)]
pub struct TrainLatentArgs {
    /// Keypoint CSV, or a directory of them.
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write the model (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = retarget::latent::DEFAULT_DIM)]
    pub dim: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 2000)]
    pub max_epochs: usize,
    /// Encoder hidden widths, comma-separated (the decoder mirrors them).
    #[arg(long, value_delimiter = ',', default_values_t = vec![256usize, 128])]
    pub hidden: Vec<usize>,
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    #[arg(long, default_value_t = 1e-5)]
    pub weight_decay: f64,
    #[arg(long, default_value_t = 200)]
    pub patience: usize,
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Subcommand)]
pub enum LatentCommand {
    /// Reconstruction error of a model and of PCA (fitted on the same file)
    /// on any keypoint file.
    Eval(EvalArgs),
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Model (safetensors); default: the shipped one.
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long)]
    pub input: PathBuf,
    /// Also fit PCA of the same dimension on this file for comparison
    /// (an optimistic baseline: PCA sees the data it is scored on).
    #[arg(long)]
    pub pca_on: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

fn read_frames(path: &Path) -> Result<Vec<[f64; N_VALUES]>> {
    let mut files = Vec::new();
    if path.is_dir() {
        for e in std::fs::read_dir(path).with_context(|| format!("reading {}", path.display()))? {
            let p = e?.path();
            if p.extension().is_some_and(|x| x == "csv") {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            bail!("{}: no .csv files", path.display());
        }
    } else {
        files.push(path.to_path_buf());
    }
    let mut frames = Vec::new();
    for f in files {
        for k in keypoints_csv::read(&f)? {
            let mut flat = [0.0; N_VALUES];
            to_flat(&k, &mut flat);
            frames.push(flat);
        }
    }
    Ok(frames)
}

fn print_table(
    out: &mut dyn Write,
    ae: &KeypointErrors,
    pca: &KeypointErrors,
    dim: usize,
) -> Result<()> {
    writeln!(
        out,
        "{:<12} {:>10} {:>10} {:>10} {:>10}",
        "keypoint", "AE mean", "AE p95", "PCA mean", "PCA p95"
    )?;
    for k in 0..ae.mean_mm.len() {
        writeln!(
            out,
            "{:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2}",
            keypoint_name(k),
            ae.mean_mm[k],
            ae.p95_mm[k],
            pca.mean_mm[k],
            pca.p95_mm[k]
        )?;
    }
    let gain = 100.0 * (1.0 - ae.overall_mean_mm / pca.overall_mean_mm.max(1e-12));
    writeln!(
        out,
        "{:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2}   (mm; AE-{dim} is {gain:.0} % below PCA-{dim})",
        "all", ae.overall_mean_mm, ae.overall_p95_mm, pca.overall_mean_mm, pca.overall_p95_mm
    )?;
    Ok(())
}

pub fn run_train(args: &TrainLatentArgs) -> Result<()> {
    let frames = read_frames(&args.input)?;
    let config = TrainConfig {
        dim: args.dim,
        seed: args.seed,
        max_epochs: args.max_epochs,
        hidden: args.hidden.clone(),
        learning_rate: args.learning_rate,
        weight_decay: args.weight_decay,
        patience: args.patience,
        batch: args.batch,
        ..Default::default()
    };
    let bar = ProgressBar::new(config.max_epochs as u64).with_style(
        ProgressStyle::with_template("{bar:40} epoch {pos}/{len} {msg} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = train(&frames, &config, &mut |p| {
        bar.set_position(p.epoch as u64);
        bar.set_message(format!(
            "train {:.4} val {:.4} best {:.4}",
            p.train_loss, p.validation_loss, p.best_validation_loss
        ));
    })
    .context("training the latent autoencoder")?;
    bar.finish_and_clear();
    std::fs::write(&args.out, &report.model)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        writeln!(
            out,
            "trained on {} frames, validated on {} ({} epochs, best {} with loss {:.5}); wrote {}",
            report.train_frames,
            report.validation_frames,
            report.epochs,
            report.best_epoch,
            report.best_validation_loss,
            args.out.display()
        )?;
        print_table(&mut out, &report.autoencoder, &report.pca, args.dim)?;
    }
    Ok(())
}

#[derive(Debug, serde::Serialize)]
struct EvalReport {
    frames: usize,
    dim: usize,
    autoencoder: KeypointErrors,
    pca: KeypointErrors,
}

pub fn run_eval(args: &EvalArgs) -> Result<()> {
    let mut model = match &args.model {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            LatentModel::from_safetensors(&bytes, &p.display().to_string())?
        }
        None => LatentModel::default_model()?,
    };
    let frames = read_frames(&args.input)?;
    if frames.is_empty() {
        bail!("{}: no frames", args.input.display());
    }
    let pca_frames = match &args.pca_on {
        Some(p) => read_frames(p)?,
        None => frames.clone(),
    };
    let pca = Pca::fit(&pca_frames, model.dim).context("fitting PCA")?;
    let (ae, pca_err) = evaluate(&mut model, &pca, &frames);
    let report = EvalReport {
        frames: frames.len(),
        dim: model.dim,
        autoencoder: ae,
        pca: pca_err,
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        writeln!(out, "{} frames, latent dim {}", report.frames, report.dim)?;
        print_table(&mut out, &report.autoencoder, &report.pca, report.dim)?;
    }
    Ok(())
}
