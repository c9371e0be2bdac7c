//! `dexstudio train latent` and `dexstudio latent eval`: the hand-pose
//! autoencoder (paper Sec. 4.1) and its PCA baseline.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use retarget::keypoints::N_VALUES;
use retarget::keypoints::keypoint_name;
use retarget::latent::{KeypointErrors, LatentModel, Pca};
use retarget::latent_train::{TrainConfig, evaluate, train};

use super::keypoints_csv;

#[derive(Debug, Args)]
pub struct TrainLatentArgs {
    /// Keypoint CSV or recorded episode (MCAP: its `/glove/keypoints`), or a
    /// directory of them.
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
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_HIDDEN.to_vec())]
    pub hidden: Vec<usize>,
    #[arg(long, default_value_t = 1e-3)]
    pub learning_rate: f64,
    #[arg(long, default_value_t = 1e-5)]
    pub weight_decay: f64,
    #[arg(long, default_value_t = 200)]
    pub patience: usize,
    #[arg(long, default_value_t = 256)]
    pub batch: usize,
    /// Fit an operator's own latent: every fifth 5-s block of the input is
    /// held out from training and early stopping, and the fitted model,
    /// the shipped one and PCA are compared on it (what the GUI's "fit the
    /// latent to this operator" does); the report says which is better.
    #[arg(long)]
    pub against_shipped: bool,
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

/// The shipped model's encoder widths (`assets/latent/`), so the command in
/// docs/latent.md with the defaults reproduces it.
pub const DEFAULT_HIDDEN: [usize; 2] = [128, 64];

fn is_episode(p: &Path) -> bool {
    p.extension().is_some_and(|x| x == "mcap")
}

/// The valid glove frames of a recorded episode (frames the session marked
/// rejected, or with non-finite values, are left out).
fn read_episode(path: &Path) -> Result<Vec<[f64; N_VALUES]>> {
    use recorder::schema::{topic, v1};
    let mut reader = recorder::EpisodeReader::open(path)
        .with_context(|| format!("opening episode {}", path.display()))?;
    let messages = reader
        .read_topic::<v1::GloveKeypoints>(topic::GLOVE)
        .with_context(|| format!("reading {} from {}", topic::GLOVE, path.display()))?;
    let mut frames = Vec::with_capacity(messages.len());
    for (t_ns, m) in messages {
        if m.keypoints_m.len() != N_VALUES {
            bail!(
                "{}: glove frame at {t_ns} ns has {} values, not {N_VALUES}",
                path.display(),
                m.keypoints_m.len()
            );
        }
        if !m.valid || m.keypoints_m.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let mut f = [0.0; N_VALUES];
        f.copy_from_slice(&m.keypoints_m);
        frames.push(f);
    }
    Ok(frames)
}

fn read_frames(path: &Path) -> Result<Vec<[f64; N_VALUES]>> {
    let mut files = Vec::new();
    if path.is_dir() {
        for e in std::fs::read_dir(path).with_context(|| format!("reading {}", path.display()))? {
            let p = e?.path();
            if p.extension().is_some_and(|x| x == "csv") || is_episode(&p) {
                files.push(p);
            }
        }
        files.sort();
        if files.is_empty() {
            bail!("{}: no .csv or .mcap files", path.display());
        }
    } else {
        files.push(path.to_path_buf());
    }
    let mut frames = Vec::new();
    for f in files {
        if is_episode(&f) {
            frames.extend(read_episode(&f)?);
            continue;
        }
        for row in keypoints_csv::Reader::open(&f)? {
            let row = row?;
            // The autoencoder would reject the frame and PCA turn it into
            // NaN errors for every keypoint: refuse it, as training does.
            if let Some(c) = row.values.iter().position(|v| !v.is_finite()) {
                bail!(
                    "{}:{}: {} is {}; NaN or inf keypoints cannot be used (drop or fill the \
                     frame)",
                    f.display(),
                    row.line,
                    retarget::keypoints::column_names()[c],
                    row.values[c]
                );
            }
            frames.push(row.values);
        }
    }
    Ok(frames)
}

/// Refuses an output path before any long work (`flag` names it): a
/// directory, a missing parent directory, a place that cannot be written.
/// An existing file is left as it was (it is replaced only at the end).
pub(crate) fn check_output_file(path: &Path, flag: &str) -> Result<()> {
    if path.is_dir() {
        bail!("{flag} {}: is a directory; expected a file", path.display());
    }
    let parent = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !parent.is_dir() {
        bail!(
            "{flag} {}: directory {} does not exist",
            path.display(),
            parent.display()
        );
    }
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .with_context(|| format!("{flag} {}: cannot be written", path.display()))?;
    if !existed {
        // Only the probe made it; the run writes it when it has something.
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// Fewest frames `latent eval` scores (and fits PCA on): PCA-d fitted on
/// a handful of frames reproduces them almost exactly, so the comparison
/// would be meaningless.
pub const MIN_EVAL_FRAMES: usize = 20;

/// The closing comparison of the table: how far the AE's mean error is
/// below PCA's, or why there is no percentage to give.
fn comparison(ae: &KeypointErrors, pca: &KeypointErrors, dim: usize) -> String {
    // Below a micrometre PCA has fitted the frames exactly (as many frames
    // as dimensions): a ratio against it means nothing.
    if !(pca.overall_mean_mm.is_finite() && pca.overall_mean_mm > 1e-3) {
        return format!("PCA-{dim} reproduces these frames exactly; no comparison");
    }
    let gain = 100.0 * (1.0 - ae.overall_mean_mm / pca.overall_mean_mm);
    if gain >= 0.0 {
        format!("AE-{dim} is {gain:.0} % below PCA-{dim}")
    } else {
        format!("AE-{dim} is {:.0} % above PCA-{dim}", -gain)
    }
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
    writeln!(
        out,
        "{:<12} {:>10.2} {:>10.2} {:>10.2} {:>10.2}   (mm; {})",
        "all",
        ae.overall_mean_mm,
        ae.overall_p95_mm,
        pca.overall_mean_mm,
        pca.overall_p95_mm,
        comparison(ae, pca, dim)
    )?;
    Ok(())
}

pub fn run_train(args: &TrainLatentArgs) -> Result<()> {
    check_output_file(&args.out, "--out")?;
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
    config
        .validate()
        .context("training the latent autoencoder")?;
    let frames = read_frames(&args.input)?;
    if args.against_shipped {
        return run_against_shipped(args, &config, &frames);
    }
    let bar = epoch_bar(config.max_epochs);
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

fn epoch_bar(max_epochs: usize) -> ProgressBar {
    ProgressBar::new(max_epochs as u64).with_style(
        ProgressStyle::with_template("{bar:40} epoch {pos}/{len} {msg} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// `train latent --against-shipped`: [`crate::operator_latent::fit`] on the
/// input, the fitted model written to `--out` either way.
fn run_against_shipped(
    args: &TrainLatentArgs,
    config: &TrainConfig,
    frames: &[[f64; N_VALUES]],
) -> Result<()> {
    let mut shipped = LatentModel::default_model()?;
    let bar = epoch_bar(config.max_epochs);
    let (report, model) = crate::operator_latent::fit(frames, config, &mut shipped, &mut |p| {
        bar.set_position(p.epoch as u64);
        bar.set_message(format!("val {:.4}", p.validation_loss));
    })?;
    bar.finish_and_clear();
    std::fs::write(&args.out, &model).with_context(|| format!("writing {}", args.out.display()))?;
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "trained on {} frames ({} epochs, best {}); held out {} frames in 5-s blocks; wrote {}",
        report.train_frames,
        report.epochs,
        report.best_epoch,
        report.held_out_frames,
        args.out.display()
    )?;
    writeln!(out, "{:<10} {:>10} {:>10}", "model", "mean mm", "p95 mm")?;
    for (name, e) in [
        ("shipped", &report.shipped),
        ("fitted", &report.fitted),
        ("PCA", &report.pca),
    ] {
        writeln!(
            out,
            "{name:<10} {:>10.2} {:>10.2}",
            e.overall_mean_mm, e.overall_p95_mm
        )?;
    }
    writeln!(out, "{}", report.verdict())?;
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
    let enough = |path: &Path, n: usize| -> Result<()> {
        if n < MIN_EVAL_FRAMES {
            bail!(
                "{}: {n} frames; latent eval needs at least {MIN_EVAL_FRAMES} (PCA-{} fitted \
                 on fewer reproduces them almost exactly, so the comparison means nothing)",
                path.display(),
                model.dim
            );
        }
        Ok(())
    };
    enough(&args.input, frames.len())?;
    let pca_frames = match &args.pca_on {
        Some(p) => {
            let f = read_frames(p)?;
            enough(p, f.len())?;
            f
        }
        None => frames.clone(),
    };
    let pca = Pca::fit(&pca_frames, model.dim)
        .with_context(|| format!("fitting PCA-{} on {} frames", model.dim, pca_frames.len()))?;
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use retarget::keypoints::to_flat;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("dexstudio-latent-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// `rows` generated frames, with `edit` applied to the flat values of
    /// each (row index, values).
    fn csv(path: &Path, rows: usize, edit: impl Fn(usize, &mut [f64; N_VALUES])) {
        let mut g = retarget::motion::MotionGenerator::new(Default::default());
        let mut out = std::fs::File::create(path).unwrap();
        keypoints_csv::write_header(&mut out).unwrap();
        for r in 0..rows {
            let mut flat = [0.0; N_VALUES];
            to_flat(&g.next_frame(), &mut flat);
            edit(r, &mut flat);
            let cells: Vec<String> = flat.iter().map(|v| v.to_string()).collect();
            writeln!(out, "{}", cells.join(",")).unwrap();
        }
    }

    fn eval(input: PathBuf) -> Result<()> {
        run_eval(&EvalArgs {
            model: None,
            input,
            pca_on: None,
            json: true,
        })
    }

    /// D13: NaN/inf frames are refused naming the file, frame and column,
    /// not scored into NaN tables.
    #[test]
    fn eval_refuses_non_finite_frames_by_row() {
        let d = dir("nan");
        for (bad, shown) in [
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
            (f64::NEG_INFINITY, "-inf"),
        ] {
            let p = d.join("k.csv");
            csv(&p, 50, |r, f| {
                if r == 30 {
                    f[7] = bad;
                }
            });
            let e = format!("{:#}", eval(p).unwrap_err());
            assert!(
                e.contains("k.csv:32: thumb_mcp_y is") && e.contains(shown),
                "{e}"
            );
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    /// D21: one row, or fewer than the minimum, is refused naming the
    /// minimum; the percentage never divides by a PCA error of ~0.
    #[test]
    fn eval_refuses_too_few_frames_and_never_prints_a_runaway_percentage() {
        let d = dir("few");
        for rows in [0, 1, 2, 16, MIN_EVAL_FRAMES - 1] {
            let p = d.join(format!("k{rows}.csv"));
            csv(&p, rows, |_, _| {});
            let e = format!("{:#}", eval(p).unwrap_err());
            assert!(
                e.contains(&format!("{rows} frames")) && e.contains("at least 20"),
                "{e}"
            );
        }
        let p = d.join("ok.csv");
        csv(&p, MIN_EVAL_FRAMES, |_, _| {});
        eval(p.clone()).unwrap();
        // --pca-on is held to the same minimum.
        let few = d.join("few.csv");
        csv(&few, 3, |_, _| {});
        let e = format!(
            "{:#}",
            run_eval(&EvalArgs {
                model: None,
                input: p,
                pca_on: Some(few),
                json: true,
            })
            .unwrap_err()
        );
        assert!(e.contains("few.csv: 3 frames"), "{e}");

        let errors = |mm: f64| KeypointErrors {
            mean_mm: vec![mm; 21],
            p95_mm: vec![mm; 21],
            overall_mean_mm: mm,
            overall_p95_mm: mm,
        };
        assert_eq!(
            comparison(&errors(1.0), &errors(2.0), 15),
            "AE-15 is 50 % below PCA-15"
        );
        assert_eq!(
            comparison(&errors(3.0), &errors(2.0), 15),
            "AE-15 is 50 % above PCA-15"
        );
        for tiny in [0.0, 1e-9, f64::NAN] {
            let c = comparison(&errors(5.0), &errors(tiny), 15);
            assert!(c.contains("no comparison"), "{tiny}: {c}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    /// `train latent` refuses an unwritable `--out` and bad settings before
    /// reading the input or training.
    #[test]
    fn train_checks_out_and_settings_first() {
        let d = dir("train");
        let args = |out: PathBuf| TrainLatentArgs {
            input: d.join("missing.csv"),
            out,
            dim: 15,
            seed: 0,
            max_epochs: 1,
            hidden: vec![8],
            learning_rate: 1e-3,
            weight_decay: 1e-5,
            patience: 1,
            batch: 16,
            against_shipped: false,
            json: true,
        };
        for (out, why) in [
            (d.clone(), "is a directory"),
            (d.join("no/such/dir/m.safetensors"), "does not exist"),
        ] {
            let e = format!("{:#}", run_train(&args(out)).unwrap_err());
            assert!(e.contains(why), "{e}");
        }
        let e = format!(
            "{:#}",
            run_train(&TrainLatentArgs {
                hidden: vec![100_000],
                ..args(d.join("m.safetensors"))
            })
            .unwrap_err()
        );
        assert!(e.contains("hidden width 100000"), "{e}");
        assert!(!d.join("m.safetensors").exists());
        // With good settings the missing input is what is reported.
        let e = format!(
            "{:#}",
            run_train(&args(d.join("m.safetensors"))).unwrap_err()
        );
        assert!(e.contains("missing.csv"), "{e}");
        assert!(!d.join("m.safetensors").exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    /// `--against-shipped` trains on four blocks in five and writes the
    /// fitted model, whichever wins the comparison.
    #[test]
    fn an_operator_fit_against_the_shipped_model_writes_its_model() {
        let d = dir("operator");
        let csv = d.join("operator.csv");
        let mut g = retarget::motion::MotionGenerator::new(retarget::motion::MotionConfig {
            rate_hz: 20.0,
            seed: 9,
            ..Default::default()
        });
        let mut f = std::io::BufWriter::new(std::fs::File::create(&csv).unwrap());
        keypoints_csv::write_header(&mut f).unwrap();
        for _ in 0..600 {
            keypoints_csv::write_frame(&mut f, &g.next_frame()).unwrap();
        }
        drop(f);
        let out = d.join("operator.safetensors");
        run_train(&TrainLatentArgs {
            input: csv,
            out: out.clone(),
            dim: 15,
            seed: 0,
            max_epochs: 5,
            hidden: DEFAULT_HIDDEN.to_vec(),
            learning_rate: 1e-3,
            weight_decay: 1e-5,
            patience: 5,
            batch: 64,
            against_shipped: true,
            json: false,
        })
        .unwrap();
        let m = LatentModel::from_safetensors(&std::fs::read(&out).unwrap(), "fit").unwrap();
        assert_eq!(m.dim(), 15);
        assert_ne!(m.id(), retarget::latent::shipped_latent_id());
        let _ = std::fs::remove_dir_all(&d);
    }

    /// `--input` takes recorded episodes: their valid `/glove/keypoints`
    /// frames, alone or mixed with CSVs in a directory.
    #[test]
    fn episodes_are_read_from_their_glove_stream() {
        use recorder::{EpisodeLayout, EpisodeMeta, EpisodeWriter, Record, RecorderConfig};
        let d = dir("mcap");
        let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
        let layout = EpisodeLayout::for_hand(&hand, &[], "test");
        let meta = EpisodeMeta {
            hand: "inspire".into(),
            operator: "test".into(),
            ..EpisodeMeta::default()
        };
        let path = d.join("ep.mcap");
        let mut w = EpisodeWriter::create(&path, meta, layout, &RecorderConfig::default()).unwrap();
        let mut g = retarget::motion::MotionGenerator::new(Default::default());
        let mut expected = Vec::new();
        for i in 0..40u64 {
            let k = g.next_frame();
            let mut keypoints_m = [[0.0; 3]; 21];
            for (o, p) in keypoints_m.iter_mut().zip(&k) {
                *o = [p.x, p.y, p.z];
            }
            // Every fifth frame was rejected by the session.
            let valid = !i.is_multiple_of(5);
            w.write(&Record::Glove {
                t_ns: 1_000_000 + i * 33_000_000,
                keypoints_m,
                valid,
            })
            .unwrap();
            if valid {
                let mut f = [0.0; N_VALUES];
                to_flat(&k, &mut f);
                expected.push(f);
            }
        }
        w.finish(recorder::Outcome::Unlabelled, None).unwrap();
        let frames = read_frames(&path).unwrap();
        assert_eq!(frames, expected);
        csv(&d.join("more.csv"), 25, |_, _| {});
        assert_eq!(read_frames(&d).unwrap().len(), expected.len() + 25);
        let _ = std::fs::remove_dir_all(&d);
    }

    /// The shipped model has the architecture the documented command (the
    /// defaults) trains.
    #[test]
    fn shipped_model_has_the_default_architecture() {
        let m = LatentModel::default_model().unwrap();
        assert_eq!(m.dim, retarget::latent::DEFAULT_DIM);
        assert_eq!(m.encoder_widths(), DEFAULT_HIDDEN.to_vec());
    }
}
