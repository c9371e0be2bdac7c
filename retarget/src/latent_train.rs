//! Training the hand-pose latent autoencoder (feature `train`): candle on
//! the CPU, AdamW, a validation split by contiguous blocks (neighbouring
//! frames are nearly identical, so a random split would leak), early
//! stopping on validation loss, seeded initialisation and shuffling. PCA-d
//! is fitted on the same training frames as the baseline.

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};

use crate::keypoints::N_VALUES;
use crate::latent::{
    KeypointErrors, LatentModel, LayerWeights, Pca, keypoint_errors, to_safetensors,
};
use crate::rng::Rng;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TrainConfig {
    pub dim: usize,
    /// Encoder hidden widths (the decoder mirrors them).
    pub hidden: Vec<usize>,
    pub max_epochs: usize,
    pub batch: usize,
    pub learning_rate: f64,
    pub weight_decay: f64,
    /// Epochs without a better validation loss before stopping.
    pub patience: usize,
    pub validation_fraction: f64,
    /// Frames per contiguous block of the validation split.
    pub block_frames: usize,
    pub seed: u64,
}

impl TrainConfig {
    /// Refuses settings no run can use (checked before any training, so
    /// that a model inference could not load is never trained).
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |what: String| Err(TrainError::Config(what));
        if self.dim == 0 || self.dim >= N_VALUES {
            return bad(format!("latent dim {} must be in 1..{N_VALUES}", self.dim));
        }
        if let Some(w) = self
            .hidden
            .iter()
            .find(|w| **w == 0 || **w > crate::latent::MAX_WIDTH)
        {
            return bad(format!(
                "hidden width {w} must be in 1..={} (the largest layer inference runs)",
                crate::latent::MAX_WIDTH
            ));
        }
        if self.hidden.len() > MAX_HIDDEN_LAYERS {
            return bad(format!(
                "{} hidden layers; at most {MAX_HIDDEN_LAYERS}",
                self.hidden.len()
            ));
        }
        if self.batch == 0 || self.batch > MAX_BATCH {
            return bad(format!("batch {} must be in 1..={MAX_BATCH}", self.batch));
        }
        if self.max_epochs == 0 {
            return bad("max epochs must be at least 1".into());
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0)
        {
            return bad(format!(
                "learning rate {} must be in (0, 1)",
                self.learning_rate
            ));
        }
        if !(self.weight_decay.is_finite() && (0.0..1.0).contains(&self.weight_decay)) {
            return bad(format!(
                "weight decay {} must be in [0, 1)",
                self.weight_decay
            ));
        }
        if !(0.0..0.9).contains(&self.validation_fraction) {
            return bad(format!(
                "validation fraction {} must be in [0, 0.9)",
                self.validation_fraction
            ));
        }
        Ok(())
    }
}

/// Most hidden layers of the encoder (the decoder mirrors them).
pub const MAX_HIDDEN_LAYERS: usize = 8;
/// Largest batch (frames per step).
pub const MAX_BATCH: usize = 65_536;

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            dim: crate::latent::DEFAULT_DIM,
            hidden: vec![256, 128],
            max_epochs: 2000,
            batch: 256,
            learning_rate: 1e-3,
            weight_decay: 1e-5,
            patience: 200,
            validation_fraction: 0.1,
            block_frames: 300,
            seed: 0,
        }
    }
}

/// Fewest frames [`train`] accepts: at ~60 Hz a few seconds of motion, and
/// enough for ten validation blocks of 20 frames.
pub const MIN_FRAMES: usize = 200;

/// Fewest contiguous blocks the validation split is drawn from: with fewer
/// the split would hold all the data or none (a short file is cut into
/// shorter blocks instead).
const MIN_BLOCKS: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0} frames: at least {MIN_FRAMES} are needed to train and validate")]
    TooFewFrames(usize),
    #[error("a frame is not finite (index {0})")]
    NotFinite(usize),
    #[error("invalid training setting: {0}")]
    Config(String),
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Format(#[from] crate::latent::LatentError),
}

/// What a training run produced.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TrainReport {
    pub config: TrainConfig,
    pub train_frames: usize,
    pub validation_frames: usize,
    pub epochs: usize,
    pub best_epoch: usize,
    pub best_validation_loss: f64,
    /// On the validation split.
    pub autoencoder: KeypointErrors,
    pub pca: KeypointErrors,
    #[serde(skip)]
    pub model: Vec<u8>,
}

/// One epoch's numbers, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub struct EpochProgress {
    pub epoch: usize,
    pub max_epochs: usize,
    pub train_loss: f64,
    pub validation_loss: f64,
    pub best_validation_loss: f64,
}

struct Layer {
    w: Var,
    b: Var,
    n_in: usize,
    n_out: usize,
}

fn layer(rng: &mut Rng, n_in: usize, n_out: usize, dev: &Device) -> Result<Layer, TrainError> {
    // Xavier/Glorot for tanh.
    let s = (2.0 / (n_in + n_out) as f64).sqrt();
    let w: Vec<f32> = (0..n_in * n_out)
        .map(|_| (rng.normal() * s) as f32)
        .collect();
    Ok(Layer {
        w: Var::from_tensor(&Tensor::from_vec(w, (n_out, n_in), dev)?)?,
        b: Var::from_tensor(&Tensor::zeros(n_out, DType::F32, dev)?)?,
        n_in,
        n_out,
    })
}

fn forward(layers: &[Layer], x: &Tensor) -> Result<Tensor, TrainError> {
    let mut h = x.clone();
    for (k, l) in layers.iter().enumerate() {
        h = h
            .matmul(&l.w.as_tensor().t()?)?
            .broadcast_add(l.b.as_tensor())?;
        if k + 1 != layers.len() {
            h = h.tanh()?;
        }
    }
    Ok(h)
}

fn snapshot(layers: &[Layer]) -> Result<Vec<LayerWeights>, TrainError> {
    layers
        .iter()
        .map(|l| {
            Ok((
                l.w.as_tensor().flatten_all()?.to_vec1::<f32>()?,
                l.b.as_tensor().to_vec1::<f32>()?,
                l.n_in,
                l.n_out,
            ))
        })
        .collect()
}

/// Trains on `frames` (63 values each, wrist frame, metres).
pub fn train(
    frames: &[[f64; N_VALUES]],
    config: &TrainConfig,
    progress: &mut dyn FnMut(EpochProgress),
) -> Result<TrainReport, TrainError> {
    if frames.len() < MIN_FRAMES {
        return Err(TrainError::TooFewFrames(frames.len()));
    }
    if let Some(i) = frames.iter().position(|f| f.iter().any(|v| !v.is_finite())) {
        return Err(TrainError::NotFinite(i));
    }
    config.validate()?;
    let mut rng = Rng::new(config.seed);
    // Validation split by contiguous blocks; a file shorter than
    // MIN_BLOCKS blocks is cut into shorter ones, so that both splits
    // always hold frames.
    let block = config.block_frames.min(frames.len() / MIN_BLOCKS).max(1);
    let n_blocks = frames.len().div_ceil(block);
    let n_val_blocks =
        ((n_blocks as f64 * config.validation_fraction).round() as usize).clamp(1, n_blocks - 1);
    let mut blocks: Vec<usize> = (0..n_blocks).collect();
    for i in (1..blocks.len()).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize % (i + 1);
        blocks.swap(i, j);
    }
    let val_blocks: std::collections::HashSet<usize> =
        blocks[..n_val_blocks].iter().copied().collect();
    let (mut train_set, mut val_set) = (Vec::new(), Vec::new());
    for (i, f) in frames.iter().enumerate() {
        if val_blocks.contains(&(i / block)) {
            val_set.push(*f);
        } else {
            train_set.push(*f);
        }
    }
    // Normalisation from the training split.
    let mut mean = [0.0f64; N_VALUES];
    for f in &train_set {
        for i in 0..N_VALUES {
            mean[i] += f[i];
        }
    }
    for m in &mut mean {
        *m /= train_set.len() as f64;
    }
    // One scale for every coordinate (the RMS deviation over all of them):
    // the loss is then proportional to the squared error in millimetres, the
    // quantity the report and PCA care about. Per-coordinate standardisation
    // would weight the nearly still MCPs like the fingertips.
    let mut var = 0.0f64;
    for f in &train_set {
        for i in 0..N_VALUES {
            var += (f[i] - mean[i]).powi(2);
        }
    }
    let scale = (var / (train_set.len() * N_VALUES) as f64).sqrt().max(1e-3) as f32;
    let std: Vec<f32> = vec![scale; N_VALUES];
    let mean: Vec<f32> = mean.iter().map(|v| *v as f32).collect();
    let normalise = |set: &[[f64; N_VALUES]]| -> Vec<f32> {
        set.iter()
            .flat_map(|f| (0..N_VALUES).map(|i| (f[i] as f32 - mean[i]) / std[i]))
            .collect()
    };
    let dev = Device::Cpu;
    let train_x = normalise(&train_set);
    let val_x = Tensor::from_vec(normalise(&val_set), (val_set.len(), N_VALUES), &dev)?;

    let mut enc_sizes = vec![N_VALUES];
    enc_sizes.extend(&config.hidden);
    enc_sizes.push(config.dim);
    let dec_sizes: Vec<usize> = enc_sizes.iter().rev().copied().collect();
    let mut encoder = Vec::new();
    for w in enc_sizes.windows(2) {
        encoder.push(layer(&mut rng, w[0], w[1], &dev)?);
    }
    let mut decoder = Vec::new();
    for w in dec_sizes.windows(2) {
        decoder.push(layer(&mut rng, w[0], w[1], &dev)?);
    }
    let vars: Vec<Var> = encoder
        .iter()
        .chain(&decoder)
        .flat_map(|l| [l.w.clone(), l.b.clone()])
        .collect();
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: config.learning_rate,
            weight_decay: config.weight_decay,
            ..Default::default()
        },
    )?;

    let n = train_set.len();
    let mut order: Vec<usize> = (0..n).collect();
    let mut best = (
        f64::INFINITY,
        0usize,
        snapshot(&encoder)?,
        snapshot(&decoder)?,
    );
    let mut epochs = 0;
    let mut batch_buf = vec![0.0f32; config.batch * N_VALUES];
    for epoch in 1..=config.max_epochs {
        epochs = epoch;
        for i in (1..n).rev() {
            let j = (rng.uniform() * (i + 1) as f64) as usize % (i + 1);
            order.swap(i, j);
        }
        // Cosine-free step decay: halve the rate every 100 epochs.
        opt.set_learning_rate(config.learning_rate * 0.5f64.powi((epoch / 100) as i32));
        let mut train_loss = 0.0;
        let mut batches = 0;
        for chunk in order.chunks(config.batch) {
            let m = chunk.len();
            for (r, &i) in chunk.iter().enumerate() {
                batch_buf[r * N_VALUES..(r + 1) * N_VALUES]
                    .copy_from_slice(&train_x[i * N_VALUES..(i + 1) * N_VALUES]);
            }
            let x = Tensor::from_slice(&batch_buf[..m * N_VALUES], (m, N_VALUES), &dev)?;
            let z = forward(&encoder, &x)?;
            let y = forward(&decoder, &z)?;
            let loss = (y - &x)?.sqr()?.mean_all()?;
            opt.backward_step(&loss)?;
            train_loss += f64::from(loss.to_scalar::<f32>()?);
            batches += 1;
        }
        let val_loss = f64::from(
            (forward(&decoder, &forward(&encoder, &val_x)?)? - &val_x)?
                .sqr()?
                .mean_all()?
                .to_scalar::<f32>()?,
        );
        if val_loss < best.0 {
            best = (val_loss, epoch, snapshot(&encoder)?, snapshot(&decoder)?);
        }
        progress(EpochProgress {
            epoch,
            max_epochs: config.max_epochs,
            train_loss: train_loss / batches.max(1) as f64,
            validation_loss: val_loss,
            best_validation_loss: best.0,
        });
        if epoch - best.1 >= config.patience {
            break;
        }
    }
    let model = to_safetensors(
        config.dim,
        &mean,
        &std,
        &best.2,
        &best.3,
        &[
            ("seed", config.seed.to_string()),
            ("train_frames", train_set.len().to_string()),
            ("best_epoch", best.1.to_string()),
        ],
    )?;
    // Report on the validation split, AE and PCA fitted on the same data.
    let mut ae = LatentModel::from_safetensors(&model, "<trained>")?;
    let pca =
        Pca::fit(&train_set, config.dim).ok_or_else(|| TrainError::Config("PCA fit".into()))?;
    let (ae_err, pca_err) = evaluate(&mut ae, &pca, &val_set);
    Ok(TrainReport {
        config: config.clone(),
        train_frames: train_set.len(),
        validation_frames: val_set.len(),
        epochs,
        best_epoch: best.1,
        best_validation_loss: best.0,
        autoencoder: ae_err,
        pca: pca_err,
        model,
    })
}

/// Reconstruction errors of the autoencoder and of PCA on `frames`
/// (frames the autoencoder rejects count with their raw input as output,
/// so they show up as errors rather than vanish).
pub fn evaluate(
    ae: &mut LatentModel,
    pca: &Pca,
    frames: &[[f64; N_VALUES]],
) -> (KeypointErrors, KeypointErrors) {
    let mut ae_out = Vec::with_capacity(frames.len());
    let mut pca_out = Vec::with_capacity(frames.len());
    for f in frames {
        let k = crate::keypoints::from_flat(f)
            .unwrap_or([nalgebra::Vector3::zeros(); crate::keypoints::N_KEYPOINTS]);
        let mut r = k;
        let mut flat = [0.0; N_VALUES];
        if ae.reconstruct(&k, &mut r).is_ok() {
            crate::keypoints::to_flat(&r, &mut flat);
        } else {
            flat = [0.0; N_VALUES];
        }
        ae_out.push(flat);
        pca_out.push(pca.reconstruct(f));
    }
    (
        keypoint_errors(frames, &ae_out),
        keypoint_errors(frames, &pca_out),
    )
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::motion::{MotionConfig, MotionGenerator};

    fn frames(n: usize) -> Vec<[f64; N_VALUES]> {
        let mut g = MotionGenerator::new(MotionConfig {
            seed: 5,
            ..Default::default()
        });
        (0..n)
            .map(|_| {
                let mut f = [0.0; N_VALUES];
                crate::keypoints::to_flat(&g.next_frame(), &mut f);
                f
            })
            .collect()
    }

    fn quick() -> TrainConfig {
        TrainConfig {
            max_epochs: 2,
            hidden: vec![8],
            ..Default::default()
        }
    }

    /// D1: 200–300 frames (a 10 s `dexstudio motion` file) fall in one
    /// 300-frame block; the split had no block to give the training side
    /// and panicked. Short files are cut into shorter blocks instead.
    #[test]
    fn a_file_shorter_than_one_block_trains_on_both_splits() {
        for n in [MIN_FRAMES, 250, 300, 301, 599] {
            let r = train(&frames(n), &quick(), &mut |_| {}).unwrap();
            assert!(r.validation_frames > 0 && r.train_frames > 0, "{n}: {r:?}");
            assert_eq!(r.validation_frames + r.train_frames, n);
            assert!(r.validation_frames <= n / 5, "{n}: {r:?}");
        }
        let e = train(&frames(MIN_FRAMES - 1), &quick(), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("at least 200"), "{e}");
        // A zero block length is one frame per block, not a division by 0.
        let config = TrainConfig {
            block_frames: 0,
            ..quick()
        };
        assert!(train(&frames(MIN_FRAMES), &config, &mut |_| {}).is_ok());
    }

    /// Settings inference could not load (a 513-wide layer) or no
    /// optimiser can use are refused before a single epoch.
    #[test]
    fn unusable_settings_are_refused_before_training() {
        let data = frames(MIN_FRAMES);
        for (config, why) in [
            (
                TrainConfig {
                    hidden: vec![crate::latent::MAX_WIDTH + 1],
                    ..quick()
                },
                "hidden width 513",
            ),
            (
                TrainConfig {
                    hidden: vec![0],
                    ..quick()
                },
                "hidden width 0",
            ),
            (
                TrainConfig {
                    hidden: vec![8; MAX_HIDDEN_LAYERS + 1],
                    ..quick()
                },
                "hidden layers",
            ),
            (TrainConfig { dim: 63, ..quick() }, "latent dim 63"),
            (
                TrainConfig {
                    batch: 0,
                    ..quick()
                },
                "batch 0",
            ),
            (
                TrainConfig {
                    max_epochs: 0,
                    ..quick()
                },
                "max epochs",
            ),
            (
                TrainConfig {
                    learning_rate: f64::NAN,
                    ..quick()
                },
                "learning rate NaN",
            ),
            (
                TrainConfig {
                    weight_decay: -1.0,
                    ..quick()
                },
                "weight decay",
            ),
        ] {
            let mut epochs = 0;
            let e = train(&data, &config, &mut |_| epochs += 1).unwrap_err();
            assert!(e.to_string().contains(why), "{why}: {e}");
            assert_eq!(epochs, 0);
        }
    }
}
