//! Training G_h (feature `train`): MLP, 1-D CNN and LSTM regressors on the
//! calibration windows of one motor group (candle on the CPU, AdamW, early
//! stopping on the validation split), normalised MSE as in the paper, and
//! export of MLPs and LSTMs in the predictor's safetensors format.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use retarget::rng::Rng;

use super::CalibrationError;
use super::dataset::{GroupData, Split, Windows};
use super::fused::{self, Arch, FusedNet, MlpShape};
use crate::predictor::{ModelKind, ModelWriter};

type Result<T> = std::result::Result<T, CalibrationError>;

/// Named weights: (name, shape, values).
type Weights = fused::Weights;

/// The regressor families of the ablation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelType {
    Mlp,
    Cnn,
    Lstm,
}

impl ModelType {
    pub fn name(self) -> &'static str {
        match self {
            Self::Mlp => "MLP",
            Self::Cnn => "CNN",
            Self::Lstm => "LSTM",
        }
    }
}

/// One architecture at one history length.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelSpec {
    pub kind: ModelType,
    pub history: usize,
    /// MLP hidden widths.
    pub widths: Vec<usize>,
    /// CNN channels (two causal kernel-3 convolutions, then a linear head).
    pub channels: usize,
    pub hidden: usize,
    pub layers: usize,
}

impl ModelSpec {
    pub fn mlp(history: usize, widths: &[usize]) -> Self {
        Self {
            kind: ModelType::Mlp,
            history,
            widths: widths.to_vec(),
            channels: 0,
            hidden: 0,
            layers: 0,
        }
    }
    pub fn cnn(history: usize, channels: usize) -> Self {
        Self {
            kind: ModelType::Cnn,
            history,
            widths: vec![],
            channels,
            hidden: 0,
            layers: 0,
        }
    }
    pub fn lstm(history: usize, hidden: usize, layers: usize) -> Self {
        Self {
            kind: ModelType::Lstm,
            history,
            widths: vec![],
            channels: 0,
            hidden,
            layers,
        }
    }

    pub fn label(&self) -> String {
        match self.kind {
            ModelType::Mlp => format!(
                "MLP {} n{}",
                self.widths
                    .iter()
                    .map(|w| w.to_string())
                    .collect::<Vec<_>>()
                    .join("-"),
                self.history
            ),
            ModelType::Cnn => format!("CNN c{} n{}", self.channels, self.history),
            ModelType::Lstm => format!("LSTM h{} L{} n{}", self.hidden, self.layers, self.history),
        }
    }
}

impl std::str::FromStr for ModelSpec {
    type Err = CalibrationError;

    /// `mlp:N:W1,W2,…`, `cnn:N:C` or `lstm:N:H:L` (N: history length in
    /// steps; W: hidden widths; C: channels; H: hidden size; L: layers).
    fn from_str(text: &str) -> std::result::Result<Self, Self::Err> {
        let bad = |why: &str| {
            CalibrationError::Config(format!(
                "model {text:?}: {why} (expected mlp:N:W1,W2,…, cnn:N:C or lstm:N:H:L, \
                 e.g. mlp:7:64,32 or lstm:25:64:2)"
            ))
        };
        let number = |part: &str, what: &str| -> std::result::Result<usize, CalibrationError> {
            match part.trim().parse::<usize>() {
                Ok(v) if v > 0 => Ok(v),
                _ => Err(bad(&format!(
                    "{what} {part:?} is not a positive whole number"
                ))),
            }
        };
        let parts: Vec<&str> = text.split(':').collect();
        let kind = parts.first().map(|k| k.trim().to_ascii_lowercase());
        let spec = match (kind.as_deref(), parts.len()) {
            (Some("mlp"), 3) => {
                let widths = parts[2]
                    .split(',')
                    .map(|w| number(w, "width"))
                    .collect::<std::result::Result<Vec<_>, _>>()?;
                Self::mlp(number(parts[1], "history")?, &widths)
            }
            (Some("cnn"), 3) => {
                Self::cnn(number(parts[1], "history")?, number(parts[2], "channels")?)
            }
            (Some("lstm"), 4) => Self::lstm(
                number(parts[1], "history")?,
                number(parts[2], "hidden size")?,
                number(parts[3], "layers")?,
            ),
            (Some("mlp" | "cnn" | "lstm"), _) => return Err(bad("wrong number of fields")),
            _ => return Err(bad("unknown model type")),
        };
        spec.check_dims()?;
        Ok(spec)
    }
}

/// Size caps of a trainable model, checked before any data is read or any
/// buffer is sized (a typo such as `lstm:7:100000:50` asked for 15 TB).
/// History, LSTM hidden size and layers are the predictor's own limits, so
/// whatever trains can also be loaded and run.
pub mod limits {
    /// Steps of history (the predictor loads at most this many).
    pub const MAX_HISTORY: usize = 200;
    /// MLP hidden layers and the width of each (the predictor's limits).
    pub const MAX_MLP_LAYERS: usize = crate::predictor::MAX_MLP_LAYERS;
    pub const MAX_MLP_WIDTH: usize = crate::predictor::MAX_MLP_WIDTH;
    /// CNN channels.
    pub const MAX_CNN_CHANNELS: usize = 256;
    /// LSTM hidden size and layers (the predictor's limits).
    pub const MAX_LSTM_HIDDEN: usize = 512;
    pub const MAX_LSTM_LAYERS: usize = 4;
    /// Weights and biases of one model (16 MB of f32; the shipped models
    /// have ≈ 50 000).
    pub const MAX_PARAMETERS: usize = 4_000_000;
    /// Estimated memory of one training step: weights, gradients and the
    /// optimiser's two moments, plus one batch's activations kept for the
    /// backward pass.
    pub const MAX_TRAINING_BYTES: u64 = 4 << 30;
    /// Training, validation and test windows of one group together (each
    /// window holds its whole history).
    pub const MAX_WINDOW_BYTES: u64 = 8 << 30;
}

impl ModelSpec {
    /// Each dimension within [`limits`] (no data needed).
    pub fn check_dims(&self) -> Result<()> {
        use limits::*;
        let over = |what: String| {
            Err(CalibrationError::Config(format!(
                "model {}: {what}",
                self.label()
            )))
        };
        if self.history == 0 || self.history > MAX_HISTORY {
            return over(format!(
                "history {} must be in 1..={MAX_HISTORY} steps",
                self.history
            ));
        }
        match self.kind {
            ModelType::Mlp => {
                if self.widths.is_empty() || self.widths.len() > MAX_MLP_LAYERS {
                    return over(format!(
                        "{} hidden layers; 1..={MAX_MLP_LAYERS} allowed",
                        self.widths.len()
                    ));
                }
                if let Some(w) = self.widths.iter().find(|w| **w == 0 || **w > MAX_MLP_WIDTH) {
                    return over(format!("width {w} must be in 1..={MAX_MLP_WIDTH}"));
                }
            }
            ModelType::Cnn => {
                if self.channels == 0 || self.channels > MAX_CNN_CHANNELS {
                    return over(format!(
                        "{} channels must be in 1..={MAX_CNN_CHANNELS}",
                        self.channels
                    ));
                }
            }
            ModelType::Lstm => {
                if self.hidden == 0 || self.hidden > MAX_LSTM_HIDDEN {
                    return over(format!(
                        "hidden size {} must be in 1..={MAX_LSTM_HIDDEN} (the predictor's limit)",
                        self.hidden
                    ));
                }
                if self.layers == 0 || self.layers > MAX_LSTM_LAYERS {
                    return over(format!(
                        "{} layers must be in 1..={MAX_LSTM_LAYERS} (the predictor's limit)",
                        self.layers
                    ));
                }
            }
        }
        Ok(())
    }

    /// Weights and biases for `features` inputs per step and `outputs`
    /// (saturating: only compared against a cap).
    pub fn parameter_count(&self, features: usize, outputs: usize) -> usize {
        let dense = |n_in: usize, n_out: usize| n_in.saturating_mul(n_out).saturating_add(n_out);
        match self.kind {
            ModelType::Mlp => {
                let mut n_in = self.history.saturating_mul(features);
                let mut total = 0usize;
                for &w in self.widths.iter().chain(std::iter::once(&outputs)) {
                    total = total.saturating_add(dense(n_in, w));
                    n_in = w;
                }
                total
            }
            ModelType::Cnn => {
                let c = self.channels;
                dense(3usize.saturating_mul(features), c)
                    .saturating_add(dense(3usize.saturating_mul(c), c))
                    .saturating_add(dense(c.saturating_mul(self.history), outputs))
            }
            ModelType::Lstm => {
                let h = self.hidden;
                let mut total = dense(h, outputs);
                for l in 0..self.layers {
                    let n_in = if l == 0 { features } else { h };
                    // W_ih, W_hh and two biases.
                    let layer = (4usize.saturating_mul(h))
                        .saturating_mul(n_in.saturating_add(h).saturating_add(2));
                    total = total.saturating_add(layer);
                }
                total
            }
        }
    }

    /// Estimated bytes of one training step with `batch` windows (see
    /// [`limits::MAX_TRAINING_BYTES`]).
    pub fn training_bytes_estimate(&self, features: usize, outputs: usize, batch: usize) -> u64 {
        let params = self.parameter_count(features, outputs) as u64;
        let (n, b) = (self.history as u64, batch as u64);
        // Floats per window kept for the backward pass, and their gradients.
        let per_window: u64 = match self.kind {
            ModelType::Mlp => {
                n * features as u64 + self.widths.iter().map(|&w| 2 * w as u64).sum::<u64>()
            }
            ModelType::Cnn => n * (features as u64 + 4 * self.channels as u64),
            // Gates, cell and hidden state at every step of every layer.
            ModelType::Lstm => n * self.layers as u64 * 7 * self.hidden as u64,
        };
        let floats = params
            .saturating_mul(4)
            .saturating_add(b.saturating_mul(per_window).saturating_mul(2));
        floats.saturating_mul(4)
    }

    /// Every cap of [`limits`] for a group of `features` inputs per step
    /// and `outputs`, trained in batches of `batch`; the parameter count.
    pub fn check_size(&self, features: usize, outputs: usize, batch: usize) -> Result<usize> {
        use limits::*;
        self.check_dims()?;
        let params = self.parameter_count(features, outputs);
        if params > MAX_PARAMETERS {
            return Err(CalibrationError::Config(format!(
                "model {}: {params} parameters for {features} inputs per step; at most \
                 {MAX_PARAMETERS}",
                self.label()
            )));
        }
        let bytes = self.training_bytes_estimate(features, outputs, batch);
        if bytes > MAX_TRAINING_BYTES {
            return Err(CalibrationError::Config(format!(
                "model {}: training it in batches of {batch} needs about {:.1} GiB; at most \
                 {} GiB (a shorter history or a smaller model)",
                self.label(),
                bytes as f64 / f64::from(1u32 << 30),
                MAX_TRAINING_BYTES >> 30
            )));
        }
        Ok(params)
    }
}

/// Optimiser settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    pub max_epochs: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    pub batch: usize,
    pub learning_rate: f64,
    /// Training windows per epoch (a seeded subsample when there are more).
    pub max_windows_per_epoch: usize,
    /// Wall-clock budget per model.
    pub time_budget: Duration,
    /// Recurrent models: learn from the output after every step of the
    /// second half of each window, not only the last (each forward pass
    /// then supervises n/2 predictions with n/2…n steps of context; the run
    /// time uses the last, with all n).
    pub every_step_loss: bool,
    /// Also decay on plateaus: halve the learning rate after this many
    /// epochs without a better validation loss, and stop once it has fallen
    /// below [`LR_FLOOR`] of the peak. The rate is the smaller of this and
    /// the cosine over the run, so a model that converges early stops
    /// early, one that does not still anneals by its budget, and a stall
    /// is met with smaller steps rather than the end of the run.
    pub plateau_decay: Option<usize>,
    pub seed: u64,
}

/// The smallest learning rate either schedule reaches, as a share of the
/// peak.
pub const LR_FLOOR: f64 = 0.03;

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            max_epochs: 40,
            patience: 6,
            batch: 256,
            learning_rate: 2e-3,
            max_windows_per_epoch: 20_000,
            time_budget: Duration::from_secs(120),
            every_step_loss: false,
            plateau_decay: None,
            seed: 0,
        }
    }
}

/// Per-feature and per-output normalisation (from the training split).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalisation {
    pub in_mean: Vec<f32>,
    pub in_std: Vec<f32>,
    pub out_mean: Vec<f32>,
    pub out_std: Vec<f32>,
}

fn stats(values: &[f32], width: usize) -> (Vec<f32>, Vec<f32>) {
    let rows = (values.len() / width.max(1)).max(1);
    let mut mean = vec![0f64; width];
    let mut sq = vec![0f64; width];
    for r in values.chunks_exact(width) {
        for (i, &v) in r.iter().enumerate() {
            mean[i] += f64::from(v);
            sq[i] += f64::from(v) * f64::from(v);
        }
    }
    let mut m = Vec::with_capacity(width);
    let mut s = Vec::with_capacity(width);
    for i in 0..width {
        let mu = mean[i] / rows as f64;
        let var = (sq[i] / rows as f64 - mu * mu).max(0.0);
        m.push(mu as f32);
        s.push(var.sqrt().max(1e-6 + 1e-3 * mu.abs()) as f32);
    }
    (m, s)
}

/// A trained model and how it scored.
#[derive(Clone, Debug)]
pub struct TrainedModel {
    pub spec: ModelSpec,
    pub features: usize,
    pub outputs: usize,
    pub params: usize,
    pub norm: Normalisation,
    /// Normalised MSE on (evenly spaced windows of) the training split —
    /// beside the validation figure it tells under- from over-fitting.
    pub train_nmse: f64,
    /// Normalised MSE on the validation and test splits.
    pub val_nmse: f64,
    pub test_nmse: f64,
    /// RMS of the torque error over RMS of the true torque, loaded test
    /// trials, N·m.
    pub test_rms_rel: f64,
    pub epochs: usize,
    pub seconds: f64,
    /// (name, shape, values) in the predictor's tensor names.
    weights: Weights,
}

struct Net {
    spec: ModelSpec,
    /// Named variables, in a fixed order.
    vars: Vec<(String, Var)>,
}

fn var(rng: &mut Rng, shape: &[usize], scale: f64, dev: &Device) -> Result<Var> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| (rng.normal() * scale) as f32).collect();
    Ok(Var::from_tensor(&Tensor::from_vec(v, shape, dev)?)?)
}

fn zeros(shape: &[usize], dev: &Device) -> Result<Var> {
    Ok(Var::from_tensor(&Tensor::zeros(shape, DType::F32, dev)?)?)
}

impl Net {
    fn new(
        spec: &ModelSpec,
        features: usize,
        outputs: usize,
        rng: &mut Rng,
        dev: &Device,
    ) -> Result<Self> {
        let mut vars = Vec::new();
        let n = spec.history;
        match spec.kind {
            ModelType::Mlp => {
                let mut n_in = n * features;
                for (k, &w) in spec
                    .widths
                    .iter()
                    .chain(std::iter::once(&outputs))
                    .enumerate()
                {
                    vars.push((
                        format!("mlp.{k}.weight"),
                        var(rng, &[w, n_in], (2.0 / n_in as f64).sqrt(), dev)?,
                    ));
                    vars.push((format!("mlp.{k}.bias"), zeros(&[w], dev)?));
                    n_in = w;
                }
            }
            ModelType::Cnn => {
                let c = spec.channels;
                vars.push((
                    "cnn.0.weight".into(),
                    var(
                        rng,
                        &[c, features, 3],
                        (2.0 / (3 * features) as f64).sqrt(),
                        dev,
                    )?,
                ));
                vars.push(("cnn.0.bias".into(), zeros(&[c], dev)?));
                vars.push((
                    "cnn.1.weight".into(),
                    var(rng, &[c, c, 3], (2.0 / (3 * c) as f64).sqrt(), dev)?,
                ));
                vars.push(("cnn.1.bias".into(), zeros(&[c], dev)?));
                vars.push((
                    "head.weight".into(),
                    var(rng, &[outputs, c * n], (1.0 / (c * n) as f64).sqrt(), dev)?,
                ));
                vars.push(("head.bias".into(), zeros(&[outputs], dev)?));
            }
            ModelType::Lstm => {
                let h = spec.hidden;
                let s = 1.0 / (h as f64).sqrt();
                for l in 0..spec.layers {
                    let n_in = if l == 0 { features } else { h };
                    vars.push((
                        format!("lstm.{l}.weight_ih"),
                        var(rng, &[4 * h, n_in], s, dev)?,
                    ));
                    vars.push((
                        format!("lstm.{l}.weight_hh"),
                        var(rng, &[4 * h, h], s, dev)?,
                    ));
                    // Forget-gate bias 1 (gate order i, f, g, o).
                    let mut b = vec![0f32; 4 * h];
                    b[h..2 * h].fill(1.0);
                    vars.push((
                        format!("lstm.{l}.bias_ih"),
                        Var::from_tensor(&Tensor::from_vec(b, 4 * h, dev)?)?,
                    ));
                    vars.push((format!("lstm.{l}.bias_hh"), zeros(&[4 * h], dev)?));
                }
                vars.push(("head.weight".into(), var(rng, &[outputs, h], s, dev)?));
                vars.push(("head.bias".into(), zeros(&[outputs], dev)?));
            }
        }
        Ok(Self {
            spec: spec.clone(),
            vars,
        })
    }

    fn get(&self, name: &str) -> Result<&Tensor> {
        self.vars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_tensor())
            .ok_or_else(|| CalibrationError::Config(format!("no variable {name}")))
    }

    /// x: [B, n, f] normalised → [B, outputs] normalised.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let n = x.dim(1)?;
        self.forward_from(x, n - 1)?.squeeze(1).map_err(Into::into)
    }

    /// The outputs after steps `from..n` (the LSTM; the flat models have
    /// only the last): [B, n − from, outputs].
    fn forward_from(&self, x: &Tensor, from: usize) -> Result<Tensor> {
        let (b, n, f) = x.dims3()?;
        let linear = |x: &Tensor, w: &str, bias: &str| -> Result<Tensor> {
            Ok(x.matmul(&self.get(w)?.t()?)?
                .broadcast_add(self.get(bias)?)?)
        };
        match self.spec.kind {
            ModelType::Mlp => {
                let mut h = x.reshape((b, n * f))?;
                let layers = self.spec.widths.len() + 1;
                for k in 0..layers {
                    h = linear(&h, &format!("mlp.{k}.weight"), &format!("mlp.{k}.bias"))?;
                    if k + 1 < layers {
                        h = h.relu()?;
                    }
                }
                Ok(h.unsqueeze(1)?)
            }
            ModelType::Cnn => {
                // Two causal kernel-3 convolutions, written as one product
                // per tap over every (window, step) row: candle's conv1d
                // trained these layers to a 10–100× worse fit (MLP-level
                // accuracy came back once the taps were products).
                let mut h = x.clone(); // [B, n, f]
                for k in 0..2 {
                    let w = self.get(&format!("cnn.{k}.weight"))?; // [c, f_in, 3]
                    let bias = self.get(&format!("cnn.{k}.bias"))?;
                    let c = bias.dims1()?;
                    let f_in = h.dim(2)?;
                    // Causal: two steps of zeros on the past side.
                    let padded = h.pad_with_zeros(1, 2, 0)?; // [B, n + 2, f_in]
                    let mut acc = bias
                        .reshape((1, c))?
                        .broadcast_as((b * n, c))?
                        .contiguous()?;
                    for tap in 0..3 {
                        let xs = padded
                            .narrow(1, tap, n)?
                            .contiguous()?
                            .reshape((b * n, f_in))?;
                        let wt = w.narrow(2, tap, 1)?.squeeze(2)?.t()?; // [f_in, c]
                        acc = (acc + xs.matmul(&wt)?)?;
                    }
                    h = acc.relu()?.reshape((b, n, c))?;
                }
                // Head over [c × n], channel-major as before.
                let c = h.dim(2)?;
                let flat = h.transpose(1, 2)?.contiguous()?.reshape((b, c * n))?;
                Ok(linear(&flat, "head.weight", "head.bias")?.unsqueeze(1)?)
            }
            ModelType::Lstm => {
                let hdim = self.spec.hidden;
                let mut seq = x.clone();
                let mut tops = Vec::with_capacity(n - from);
                for l in 0..self.spec.layers {
                    let n_in = seq.dim(2)?;
                    let w_ih = self.get(&format!("lstm.{l}.weight_ih"))?;
                    let w_hh = self.get(&format!("lstm.{l}.weight_hh"))?.t()?;
                    let bias = self
                        .get(&format!("lstm.{l}.bias_ih"))?
                        .broadcast_add(self.get(&format!("lstm.{l}.bias_hh"))?)?;
                    // One product for the input side of every step.
                    let pre = seq
                        .reshape((b * n, n_in))?
                        .matmul(&w_ih.t()?)?
                        .broadcast_add(&bias)?
                        .reshape((b, n, 4 * hdim))?;
                    let mut h = Tensor::zeros((b, hdim), DType::F32, x.device())?;
                    let mut c = h.clone();
                    let mut outs = Vec::with_capacity(n);
                    for t in 0..n {
                        let g = (pre.narrow(1, t, 1)?.squeeze(1)? + h.matmul(&w_hh)?)?;
                        let gates = g.chunk(4, 1)?;
                        let i = candle_nn::ops::sigmoid(&gates[0])?;
                        let fg = candle_nn::ops::sigmoid(&gates[1])?;
                        let gg = gates[2].tanh()?;
                        let o = candle_nn::ops::sigmoid(&gates[3])?;
                        c = ((fg * &c)? + (i * gg)?)?;
                        h = (o * c.tanh()?)?;
                        if l + 1 < self.spec.layers {
                            outs.push(h.clone());
                        } else if t >= from {
                            tops.push(h.clone());
                        }
                    }
                    if l + 1 < self.spec.layers {
                        seq = Tensor::stack(&outs, 1)?;
                    }
                }
                if tops.is_empty() {
                    return Err(CalibrationError::Config("LSTM with no layers".into()));
                }
                let k = tops.len();
                let h = Tensor::stack(&tops, 1)?.reshape((b * k, hdim))?;
                let o = linear(&h, "head.weight", "head.bias")?;
                let outputs = o.dim(1)?;
                Ok(o.reshape((b, k, outputs))?)
            }
        }
    }

    fn params(&self) -> usize {
        self.vars
            .iter()
            .map(|(_, v)| v.as_tensor().elem_count())
            .sum()
    }

    fn snapshot(&self) -> Result<Weights> {
        self.vars
            .iter()
            .map(|(n, v)| {
                let t = v.as_tensor();
                Ok((
                    n.clone(),
                    t.dims().to_vec(),
                    t.flatten_all()?.to_vec1::<f32>()?,
                ))
            })
            .collect()
    }

    fn restore(&self, weights: &Weights, dev: &Device) -> Result<()> {
        for ((_, v), (_, shape, w)) in self.vars.iter().zip(weights) {
            v.set(&Tensor::from_slice(w, shape.as_slice(), dev)?)?;
        }
        Ok(())
    }
}

// Normalised inputs are clipped to ±INPUT_CLIP standard deviations, in
// training and at run time: rare extreme values (stall impacts in q̇)
// otherwise send ReLU networks far outside what they were fit on.
use crate::predictor::INPUT_CLIP;

fn normalise(w: &Windows, norm: &Normalisation) -> (Vec<f32>, Vec<f32>) {
    let f = w.features;
    let o = w.outputs;
    let x =
        w.x.iter()
            .enumerate()
            .map(|(i, v)| {
                ((v - norm.in_mean[i % f]) / norm.in_std[i % f]).clamp(-INPUT_CLIP, INPUT_CLIP)
            })
            .collect();
    let y =
        w.y.iter()
            .enumerate()
            .map(|(i, v)| (v - norm.out_mean[i % o]) / norm.out_std[i % o])
            .collect();
    (x, y)
}

/// Predictions (normalised) for normalised windows, in batches.
fn predict_norm(
    net: &Net,
    x: &[f32],
    count: usize,
    n: usize,
    f: usize,
    dev: &Device,
) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    let batch = 4096;
    let mut start = 0;
    while start < count {
        let m = batch.min(count - start);
        let xb = Tensor::from_slice(&x[start * n * f..(start + m) * n * f], (m, n, f), dev)?;
        out.extend(net.forward(&xb)?.flatten_all()?.to_vec1::<f32>()?);
        start += m;
    }
    Ok(out)
}

/// A regressor being trained: the MLP and the LSTM through the hand-fused
/// trainer, the CNN (an ablation only) through candle, whose MLP and LSTM
/// are the fused trainer's test reference.
enum Model {
    Candle { net: Net, opt: Box<AdamW> },
    Fused(FusedNet),
}

/// AdamW's decoupled weight decay, every model.
const WEIGHT_DECAY: f64 = 1e-5;

impl Model {
    fn new(
        spec: &ModelSpec,
        features: usize,
        outputs: usize,
        config: &TrainConfig,
        rng: &mut Rng,
    ) -> Result<Self> {
        match spec.kind {
            ModelType::Lstm => {
                return Ok(Self::Fused(FusedNet::new(
                    Arch::Lstm(fused::Shape {
                        features,
                        hidden: spec.hidden,
                        layers: spec.layers,
                        outputs,
                    }),
                    rng,
                )));
            }
            ModelType::Mlp => {
                return Ok(Self::Fused(FusedNet::new(
                    Arch::Mlp(MlpShape {
                        inputs: spec.history * features,
                        widths: spec.widths.clone(),
                        outputs,
                    }),
                    rng,
                )));
            }
            ModelType::Cnn => {}
        }
        let net = Net::new(spec, features, outputs, rng, &Device::Cpu)?;
        let opt = AdamW::new(
            net.vars.iter().map(|(_, v)| v.clone()).collect(),
            ParamsAdamW {
                lr: config.learning_rate,
                weight_decay: WEIGHT_DECAY,
                ..Default::default()
            },
        )?;
        Ok(Self::Candle {
            net,
            opt: Box::new(opt),
        })
    }

    /// A trained model from its weights (prediction only).
    fn from_weights(
        spec: &ModelSpec,
        features: usize,
        outputs: usize,
        weights: &Weights,
    ) -> Result<Self> {
        let mut model = Self::new(
            spec,
            features,
            outputs,
            &TrainConfig::default(),
            &mut Rng::new(0),
        )?;
        model.restore(weights)?;
        Ok(model)
    }

    /// One optimiser step on `m` windows `x` [m × n × f] against the
    /// outputs after steps `from..n`, `y` [m × (n − from) × o].
    fn step(
        &mut self,
        x: &[f32],
        y: &[f32],
        m: usize,
        n: usize,
        from: usize,
        learning_rate: f64,
    ) -> Result<()> {
        match self {
            Self::Candle { net, opt } => {
                let dev = Device::Cpu;
                let f = x.len() / (m * n);
                let xt = Tensor::from_slice(x, (m, n, f), &dev)?;
                let o = y.len() / (m * (n - from));
                let yt = Tensor::from_slice(y, (m, n - from, o), &dev)?;
                opt.set_learning_rate(learning_rate);
                let loss = (net.forward_from(&xt, from)? - yt)?.sqr()?.mean_all()?;
                opt.backward_step(&loss)?;
            }
            Self::Fused(fused) => {
                fused.train_step(x, y, m, n, from, learning_rate, WEIGHT_DECAY);
            }
        }
        Ok(())
    }

    /// Normalised predictions (after the last step) of `count` windows.
    fn predict(&mut self, x: &[f32], count: usize, n: usize, f: usize) -> Result<Vec<f32>> {
        match self {
            Self::Candle { net, .. } => predict_norm(net, x, count, n, f, &Device::Cpu),
            Self::Fused(fused) => Ok(fused.predict(&x[..count * n * f], count, n, n - 1)),
        }
    }

    fn snapshot(&self) -> Result<Weights> {
        match self {
            Self::Candle { net, .. } => net.snapshot(),
            Self::Fused(fused) => Ok(fused.snapshot()),
        }
    }

    fn restore(&mut self, weights: &Weights) -> Result<()> {
        match self {
            Self::Candle { net, .. } => net.restore(weights, &Device::Cpu),
            Self::Fused(fused) => {
                fused.restore(weights);
                Ok(())
            }
        }
    }

    fn params(&self) -> usize {
        match self {
            Self::Candle { net, .. } => net.params(),
            Self::Fused(fused) => fused.params(),
        }
    }
}

/// Validation windows early stopping looks at, at most.
const MAX_VALIDATION_WINDOWS: usize = 8_192;

/// `max` windows drawn at random (seeded, without replacement, in order),
/// all when there are fewer: an unbiased sample of data laid out in
/// regular blocks (trials × queries × steps), where every k-th window can
/// fall on the same phase of each block.
fn random_subsample(
    x: &[f32],
    y: &[f32],
    count: usize,
    x_width: usize,
    y_width: usize,
    max: usize,
    seed: u64,
) -> (Vec<f32>, Vec<f32>, usize) {
    let mut keep: Vec<usize> = (0..count).collect();
    if count > max {
        let mut rng = Rng::new(seed ^ 0x7a11_5a3b);
        for i in 0..max {
            let j = i + (rng.uniform() * (count - i) as f64) as usize % (count - i);
            keep.swap(i, j);
        }
        keep.truncate(max);
        keep.sort_unstable();
    }
    gather(x, y, &keep, x_width, y_width)
}

/// The windows `keep` of `x` and `y`, and their count.
fn gather(
    x: &[f32],
    y: &[f32],
    keep: &[usize],
    x_width: usize,
    y_width: usize,
) -> (Vec<f32>, Vec<f32>, usize) {
    let mut sx = Vec::with_capacity(keep.len() * x_width);
    let mut sy = Vec::with_capacity(keep.len() * y_width);
    for &i in keep {
        sx.extend_from_slice(&x[i * x_width..(i + 1) * x_width]);
        sy.extend_from_slice(&y[i * y_width..(i + 1) * y_width]);
    }
    (sx, sy, keep.len())
}

/// Every k-th window so that at most `max` remain.
fn subsample(
    x: &[f32],
    y: &[f32],
    count: usize,
    x_width: usize,
    y_width: usize,
    max: usize,
) -> (Vec<f32>, Vec<f32>, usize) {
    let step = count.div_ceil(max.max(1)).max(1);
    let keep: Vec<usize> = (0..count).step_by(step).collect();
    gather(x, y, &keep, x_width, y_width)
}

fn nmse(pred: &[f32], target: &[f32]) -> f64 {
    if target.is_empty() {
        return f64::NAN;
    }
    pred.iter()
        .zip(target)
        .map(|(p, t)| f64::from(p - t).powi(2))
        .sum::<f64>()
        / target.len() as f64
}

/// Epoch progress: (epoch, max epochs, validation NMSE).
pub type EpochCallback<'a> = &'a mut dyn FnMut(usize, usize, f64);

/// Trains `spec` on one group's windows.
pub fn train(
    group: &GroupData,
    split: &BTreeMap<u32, Split>,
    spec: &ModelSpec,
    config: &TrainConfig,
    progress: EpochCallback<'_>,
) -> Result<TrainedModel> {
    let started = Instant::now();
    let n = spec.history;
    let f = group.features;
    let o = group.outputs;
    let every_step = config.every_step_loss && spec.kind == ModelType::Lstm;
    spec.check_size(f, o, config.batch)?;
    if config.batch == 0 || config.max_epochs == 0 {
        return Err(CalibrationError::Config(format!(
            "batch {} and max epochs {} must be at least 1",
            config.batch, config.max_epochs
        )));
    }
    // The windows copy each step's features into every window that sees
    // it: bound them before building them.
    let steps: u64 = group.series.iter().map(|s| s.steps as u64).sum();
    let per_step = (f + if every_step { o } else { 0 }) as u64;
    let window_bytes = steps
        .saturating_mul(n as u64)
        .saturating_mul(per_step)
        .saturating_mul(4);
    if window_bytes > limits::MAX_WINDOW_BYTES {
        return Err(CalibrationError::Data(format!(
            "group {}: {steps} steps with a history of {n} make about {:.1} GiB of windows; at \
             most {} GiB (a shorter history)",
            group.name,
            window_bytes as f64 / f64::from(1u32 << 30),
            limits::MAX_WINDOW_BYTES >> 30
        )));
    }
    let train_w = Windows::build_with(group, split, Split::Train, n, every_step);
    let val_w = Windows::build(group, split, Split::Validation, n);
    let test_w = Windows::build(group, split, Split::Test, n);
    if train_w.count < config.batch || val_w.count == 0 || test_w.count == 0 {
        return Err(CalibrationError::Data(format!(
            "group {}: {} training, {} validation and {} test windows — too few",
            group.name, train_w.count, val_w.count, test_w.count
        )));
    }
    let (in_mean, in_std) = stats(&train_w.x, f);
    let (out_mean, out_std) = stats(&train_w.y, o);
    let norm = Normalisation {
        in_mean,
        in_std,
        out_mean,
        out_std,
    };
    let (tx, ty) = normalise(&train_w, &norm);
    let (vx, vy) = normalise(&val_w, &norm);
    // Per-step targets of the second half of each window.
    let from = if every_step { n / 2 } else { n - 1 };
    let k_out = n - from;
    let ty_steps: Vec<f32> = if every_step {
        train_w
            .y_steps
            .iter()
            .enumerate()
            .map(|(i, v)| (v - norm.out_mean[i % o]) / norm.out_std[i % o])
            .collect()
    } else {
        Vec::new()
    };
    let mut rng = Rng::new(config.seed ^ (n as u64) << 8);
    // Early stopping looks at a fixed, evenly spaced subset of the
    // validation windows: the full split costs a recurrent model a third of
    // its epoch, and neighbouring windows overlap almost entirely.
    let (vx, vy, val_count) = subsample(&vx, &vy, val_w.count, n * f, o, MAX_VALIDATION_WINDOWS);
    let mut model = Model::new(spec, f, o, config, &mut rng)?;
    let mut order: Vec<usize> = (0..train_w.count).collect();
    let mut best = (f64::INFINITY, 0usize, model.snapshot()?);
    let mut xb = vec![0f32; config.batch * n * f];
    let mut yb = vec![0f32; config.batch * k_out * o];
    let mut epochs = 0;
    let (mut plateau_scale, mut last_decay) = (1.0f64, 0usize);
    for epoch in 1..=config.max_epochs {
        epochs = epoch;
        for i in (1..order.len()).rev() {
            let j = (rng.uniform() * (i + 1) as f64) as usize % (i + 1);
            order.swap(i, j);
        }
        let take = order.len().min(config.max_windows_per_epoch);
        for chunk in order[..take].chunks(config.batch) {
            // Cosine decay over the run — by epochs or by the time budget,
            // whichever ends it first (a budget-bound model would otherwise
            // never reach the small steps) — and halved on every plateau, if
            // asked (the smaller of the two).
            let progress = ((epoch - 1) as f64 / config.max_epochs as f64)
                .max(started.elapsed().as_secs_f64() / config.time_budget.as_secs_f64().max(1e-3))
                .min(1.0);
            let cosine =
                LR_FLOOR + (1.0 - LR_FLOOR) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
            let learning_rate = config.learning_rate * cosine.min(plateau_scale);
            let m = chunk.len();
            for (r, &i) in chunk.iter().enumerate() {
                xb[r * n * f..(r + 1) * n * f].copy_from_slice(&tx[i * n * f..(i + 1) * n * f]);
                if every_step {
                    yb[r * k_out * o..(r + 1) * k_out * o]
                        .copy_from_slice(&ty_steps[(i * n + from) * o..(i + 1) * n * o]);
                } else {
                    yb[r * o..(r + 1) * o].copy_from_slice(&ty[i * o..(i + 1) * o]);
                }
            }
            model.step(
                &xb[..m * n * f],
                &yb[..m * k_out * o],
                m,
                n,
                from,
                learning_rate,
            )?;
        }
        let val = nmse(&model.predict(&vx, val_count, n, f)?, &vy);
        if val < best.0 {
            best = (val, epoch, model.snapshot()?);
        }
        progress(epoch, config.max_epochs, val);
        if epoch - best.1 >= config.patience || started.elapsed() > config.time_budget {
            break;
        }
        if let Some(after) = config.plateau_decay
            && epoch - best.1.max(last_decay) >= after
        {
            if plateau_scale * 0.5 < LR_FLOOR {
                break;
            }
            plateau_scale *= 0.5;
            last_decay = epoch;
        }
    }
    model.restore(&best.2)?;
    // At random: every k-th training window fell on the same phases of the
    // trials and read j3j4's fit 0.071 where all its trials read 0.04.
    let (fx, fy, fit_count) = random_subsample(
        &tx,
        &ty,
        train_w.count,
        n * f,
        o,
        MAX_VALIDATION_WINDOWS,
        config.seed,
    );
    let train_nmse = nmse(&model.predict(&fx, fit_count, n, f)?, &fy);
    let (sx, sy) = normalise(&test_w, &norm);
    let pred = model.predict(&sx, test_w.count, n, f)?;
    let test_nmse = nmse(&pred, &sy);
    // Relative RMS in N·m on the loaded test trials.
    let mut loaded_windows = Vec::new();
    for s in group
        .series
        .iter()
        .filter(|s| split.get(&s.trial) == Some(&Split::Test))
    {
        loaded_windows.extend(std::iter::repeat_n(s.loaded, s.steps));
    }
    let (mut err2, mut true2) = (0f64, 0f64);
    for (w, loaded) in loaded_windows.iter().enumerate() {
        if !loaded {
            continue;
        }
        for k in 0..o {
            let i = w * o + k;
            let p = f64::from(pred[i] * norm.out_std[k] + norm.out_mean[k]);
            let t = f64::from(test_w.y[i]);
            err2 += (p - t).powi(2);
            true2 += t * t;
        }
    }
    Ok(TrainedModel {
        spec: spec.clone(),
        features: f,
        outputs: o,
        params: model.params(),
        norm,
        train_nmse,
        val_nmse: best.0,
        test_nmse,
        test_rms_rel: (err2 / true2.max(1e-12)).sqrt(),
        epochs,
        seconds: started.elapsed().as_secs_f64(),
        weights: best.2,
    })
}

impl TrainedModel {
    /// The model in the predictor's safetensors format (MLP and LSTM; the
    /// CNN is an ablation only and has no runtime).
    pub fn to_safetensors(&self, extra_meta: &[(&str, String)]) -> Result<Option<Vec<u8>>> {
        let kind = match self.spec.kind {
            ModelType::Mlp => ModelKind::Mlp,
            ModelType::Lstm => ModelKind::Lstm,
            ModelType::Cnn => return Ok(None),
        };
        let mut w = ModelWriter::new(kind, self.spec.history, self.features, self.outputs)
            .tensor("norm.in_mean", &[self.features], &self.norm.in_mean)
            .tensor("norm.in_std", &[self.features], &self.norm.in_std)
            .tensor("norm.out_mean", &[self.outputs], &self.norm.out_mean)
            .tensor("norm.out_std", &[self.outputs], &self.norm.out_std)
            .meta("test_nmse", self.test_nmse)
            .meta("val_nmse", self.val_nmse);
        if kind == ModelKind::Lstm {
            w = w
                .meta("hidden", self.spec.hidden)
                .meta("layers", self.spec.layers);
        }
        for (k, v) in extra_meta {
            w = w.meta(k, v);
        }
        for (name, shape, values) in &self.weights {
            w = w.tensor(name, shape, values);
        }
        Ok(Some(w.to_bytes()?))
    }

    /// Predicted torque (N·m) for every step of one series.
    pub fn predict_series(&self, series: &super::dataset::Series) -> Result<Vec<f32>> {
        let g = GroupData {
            name: String::new(),
            queries: vec![],
            features: self.features,
            outputs: self.outputs,
            series: vec![series.clone()],
        };
        let split = BTreeMap::from([(series.trial, Split::Test)]);
        let w = Windows::build(&g, &split, Split::Test, self.spec.history);
        let (x, _) = normalise(&w, &self.norm);
        let mut model =
            Model::from_weights(&self.spec, self.features, self.outputs, &self.weights)?;
        let p = model.predict(&x, w.count, self.spec.history, self.features)?;
        Ok(p.iter()
            .enumerate()
            .map(|(i, v)| {
                v * self.norm.out_std[i % self.outputs] + self.norm.out_mean[i % self.outputs]
            })
            .collect())
    }
}

/// One optimiser step of the Table S3 LSTM through either trainer, for
/// `cargo bench -p control --features train --bench train` (not an API).
#[doc(hidden)]
#[derive(Debug)]
pub struct LstmStepBench {
    model: Model,
    x: Vec<f32>,
    y: Vec<f32>,
    batch: usize,
    history: usize,
    from: usize,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Candle { .. } => "Model::Candle",
            Self::Fused(_) => "Model::Fused",
        })
    }
}

impl LstmStepBench {
    /// `features` inputs and `outputs` torques per step, `batch` windows of
    /// `history` steps, supervised after every step of the second half;
    /// `candle`: the reference trainer instead of the fused one.
    pub fn new(
        spec: &ModelSpec,
        features: usize,
        outputs: usize,
        batch: usize,
        candle: bool,
    ) -> Result<Self> {
        let n = spec.history;
        let mut rng = Rng::new(1);
        let model = if candle {
            let net = Net::new(spec, features, outputs, &mut rng, &Device::Cpu)?;
            let opt = AdamW::new(
                net.vars.iter().map(|(_, v)| v.clone()).collect(),
                ParamsAdamW::default(),
            )?;
            Model::Candle {
                net,
                opt: Box::new(opt),
            }
        } else {
            Model::new(spec, features, outputs, &TrainConfig::default(), &mut rng)?
        };
        let from = n / 2;
        let x = (0..batch * n * features)
            .map(|_| rng.normal() as f32)
            .collect();
        let y = (0..batch * (n - from) * outputs)
            .map(|_| rng.normal() as f32)
            .collect();
        Ok(Self {
            model,
            x,
            y,
            batch,
            history: n,
            from,
        })
    }

    pub fn step(&mut self) -> Result<()> {
        self.model
            .step(&self.x, &self.y, self.batch, self.history, self.from, 1e-3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::dataset::Series;
    use crate::predictor::{Group, TorqueModel, TorquePredictor};

    /// A toy group: τ depends on the current effort and on the one before.
    fn toy(trials: u32) -> (GroupData, BTreeMap<u32, Split>) {
        let mut rng = Rng::new(5);
        let mut series = Vec::new();
        let mut split = BTreeMap::new();
        for trial in 0..trials {
            let steps = 60;
            let mut x = Vec::new();
            let mut y = Vec::new();
            let mut prev = 0.0f32;
            for t in 0..steps {
                let e = (t as f32 * 0.2 + trial as f32).sin() + 0.1 * rng.normal() as f32;
                x.extend([0.3 * e, 0.1 * (t as f32).cos(), e]);
                y.push(0.5 * e + 0.3 * prev);
                prev = e;
            }
            series.push(Series {
                trial,
                loaded: true,
                x,
                y,
                steps,
            });
            split.insert(
                trial,
                match trial % 10 {
                    0 => Split::Test,
                    1 => Split::Validation,
                    _ => Split::Train,
                },
            );
        }
        (
            GroupData {
                name: "toy".into(),
                queries: vec![vec![0]],
                features: 3,
                outputs: 1,
                series,
            },
            split,
        )
    }

    /// What the runtime predictor (control::predictor) computes from an
    /// exported model equals the trainer's own forward pass.
    /// The hand-fused LSTM and MLP are candle's: the same outputs from the
    /// same weights, and the same weights after the same AdamW steps.
    #[test]
    fn the_fused_trainer_computes_what_candle_computes() {
        let (n, f, o, m) = (6, 3, 2, 40);
        for (spec, from) in [
            (ModelSpec::lstm(n, 8, 2), n / 2),
            (ModelSpec::mlp(n, &[16, 8]), n - 1),
        ] {
            let config = TrainConfig::default();
            let mut fused = Model::new(&spec, f, o, &config, &mut Rng::new(9)).expect("fused");
            assert!(matches!(fused, Model::Fused(_)));
            // Candle trains these two only here, as the reference.
            let net = Net::new(&spec, f, o, &mut Rng::new(1), &Device::Cpu).expect("net");
            let opt = AdamW::new(
                net.vars.iter().map(|(_, v)| v.clone()).collect(),
                ParamsAdamW {
                    lr: 1e-2,
                    weight_decay: WEIGHT_DECAY,
                    ..Default::default()
                },
            )
            .expect("adamw");
            let mut candle = Model::Candle {
                net,
                opt: Box::new(opt),
            };
            assert_eq!(candle.params(), fused.params());
            candle
                .restore(&fused.snapshot().expect("snapshot"))
                .expect("restore");
            let mut rng = Rng::new(2);
            let x: Vec<f32> = (0..m * n * f).map(|_| rng.normal() as f32).collect();
            let y: Vec<f32> = (0..m * (n - from) * o)
                .map(|_| rng.normal() as f32)
                .collect();
            let label = spec.label();
            // Within the runtime's rational tanh (≤ 1e-4 from libm's).
            let close = |a: &[f32], b: &[f32], what: &str| {
                assert_eq!(a.len(), b.len());
                for (i, (a, b)) in a.iter().zip(b).enumerate() {
                    assert!(
                        (a - b).abs() < 5e-4 * (1.0 + a.abs()),
                        "{label} {what} {i}: {a} vs {b}"
                    );
                }
            };
            close(
                &fused.predict(&x, m, n, f).expect("fused"),
                &candle.predict(&x, m, n, f).expect("candle"),
                "output",
            );
            for _ in 0..5 {
                fused.step(&x, &y, m, n, from, 1e-2).expect("fused step");
                candle.step(&x, &y, m, n, from, 1e-2).expect("candle step");
            }
            let (a, b) = (fused.snapshot().expect("a"), candle.snapshot().expect("b"));
            for ((name, _, wa), (_, _, wb)) in a.iter().zip(&b) {
                let diff = wa
                    .iter()
                    .zip(wb)
                    .map(|(p, q)| (p - q).abs())
                    .fold(0f32, f32::max);
                // Five steps of at most ~lr each: equal to well under one.
                assert!(
                    diff < 2e-3,
                    "{label} {name}: weights differ by {diff} after five steps"
                );
            }
            close(
                &fused.predict(&x, m, n, f).expect("fused"),
                &candle.predict(&x, m, n, f).expect("candle"),
                "output after training",
            );
        }
    }

    /// The fit figure's sample is not fooled by a layout in regular
    /// blocks, as every k-th window is.
    #[test]
    fn the_random_subsample_does_not_alias_with_blocks() {
        // Blocks of 10 windows; the value is the phase within the block.
        let count = 100_000;
        let x: Vec<f32> = (0..count).map(|i| (i % 10) as f32).collect();
        let (even, _, _) = subsample(&x, &x, count, 1, 1, 1000);
        let (random, _, kept) = random_subsample(&x, &x, count, 1, 1, 1000, 0);
        let mean = |v: &[f32]| v.iter().map(|&a| f64::from(a)).sum::<f64>() / v.len() as f64;
        // Every 100th window: always phase 0.
        assert_eq!(mean(&even), 0.0);
        assert_eq!(kept, 1000);
        assert!((mean(&random) - 4.5).abs() < 0.3, "{}", mean(&random));
        let (all, _, n) = random_subsample(&x, &x, 50, 1, 1, 1000, 0);
        assert_eq!((n, all), (50, x[..50].to_vec()));
    }

    #[test]
    fn exported_models_predict_like_the_trainer() {
        let (g, split) = toy(30);
        let config = TrainConfig {
            max_epochs: 3,
            patience: 3,
            batch: 64,
            ..Default::default()
        };
        for (spec, every_step_loss) in [
            (ModelSpec::lstm(5, 8, 2), false),
            (ModelSpec::lstm(6, 8, 2), true),
            (ModelSpec::mlp(4, &[16, 8]), true),
        ] {
            let config = TrainConfig {
                every_step_loss,
                ..config.clone()
            };
            let m = train(&g, &split, &spec, &config, &mut |_, _, _| {}).expect("train");
            assert!(m.test_nmse.is_finite() && m.params > 0);
            let bytes = m
                .to_safetensors(&[])
                .expect("export")
                .expect("runtime format");
            let model = TorqueModel::from_safetensors(&bytes, "toy").expect("load");
            let group = Group::new("toy", model, vec![vec![0]]).expect("group");
            let mut p = TorquePredictor::new(vec![group], 1).expect("predictor");
            let s = &g.series[0];
            let trainer = m.predict_series(s).expect("predict");
            let mut tau = [0.0];
            for t in 0..s.steps {
                let row = &s.x[3 * t..3 * t + 3];
                p.push(
                    &[f64::from(row[0])],
                    &[f64::from(row[1])],
                    &[f64::from(row[2])],
                )
                .expect("push");
                p.predict(&mut tau);
                if t + 1 >= spec.history {
                    let d = (tau[0] as f32 - trainer[t]).abs();
                    assert!(
                        d < 1e-3 * (1.0 + trainer[t].abs()),
                        "{}: step {t}: {} vs {}",
                        spec.label(),
                        tau[0],
                        trainer[t]
                    );
                }
            }
        }
        // The CNN trains too (ablation only: no runtime format).
        let m = train(
            &g,
            &split,
            &ModelSpec::cnn(5, 4),
            &config,
            &mut |_, _, _| {},
        )
        .expect("cnn");
        assert!(m.to_safetensors(&[]).expect("export").is_none());
    }

    /// On plateaus the rate halves until it is under the floor, and then
    /// the run stops by itself, long before its epoch cap: each of the six
    /// rates (1, ½ … 1/32 of the peak) waited out at least `after` epochs.
    #[test]
    fn plateau_decay_trains_until_converged_and_then_stops() {
        let (g, split) = toy(40);
        let after = 4;
        let config = TrainConfig {
            max_epochs: 2_000,
            patience: 2_000,
            batch: 64,
            learning_rate: 1e-2,
            plateau_decay: Some(after),
            time_budget: Duration::from_secs(600),
            ..Default::default()
        };
        let mut seen = Vec::new();
        let m = train(
            &g,
            &split,
            &ModelSpec::mlp(2, &[16]),
            &config,
            &mut |epoch, _, val| seen.push((epoch, val)),
        )
        .expect("train");
        assert!(
            m.epochs >= 6 * after && m.epochs < config.max_epochs,
            "{} epochs",
            m.epochs
        );
        assert_eq!(seen.len(), m.epochs);
        // It stopped on a plateau: the last `after` epochs did not improve
        // on the best, which is what it keeps.
        let best = seen.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        assert!(seen[seen.len() - after..].iter().all(|s| s.1 >= best));
        assert_eq!(m.val_nmse, best);
        assert!(m.test_nmse < 0.05, "{}", m.test_nmse);
    }

    /// The toy's τ needs the step before: an LSTM learning from every step
    /// of its windows and a causal CNN fit it on held-out trials, and a flat
    /// model that sees only the current step cannot.
    #[test]
    fn the_lstm_and_the_cnn_learn_a_one_step_memory() {
        let (g, split) = toy(40);
        let config = TrainConfig {
            max_epochs: 25,
            patience: 25,
            batch: 64,
            learning_rate: 1e-2,
            every_step_loss: true,
            ..Default::default()
        };
        let lstm = train(
            &g,
            &split,
            &ModelSpec::lstm(4, 16, 2),
            &config,
            &mut |_, _, _| {},
        )
        .expect("lstm");
        let flat = train(
            &g,
            &split,
            &ModelSpec::mlp(1, &[16]),
            &config,
            &mut |_, _, _| {},
        )
        .expect("mlp");
        // The causal CNN sees the step before through its kernel (its taps
        // are products; candle's conv1d fitted it 10–100× worse).
        let cnn = train(
            &g,
            &split,
            &ModelSpec::cnn(4, 8),
            &TrainConfig {
                every_step_loss: false,
                ..config
            },
            &mut |_, _, _| {},
        )
        .expect("cnn");
        for (name, m) in [("LSTM", &lstm), ("CNN", &cnn)] {
            assert!(
                m.test_nmse < 0.05 && m.test_nmse * 3.0 < flat.test_nmse,
                "{name} {} vs MLP n1 {}",
                m.test_nmse,
                flat.test_nmse
            );
        }
        // What the flat model lacks is information, not fit: it is as far
        // off on its own training windows.
        assert!(
            lstm.train_nmse < 0.05 && flat.train_nmse > 3.0 * lstm.train_nmse,
            "train NMSE: LSTM {} vs MLP n1 {}",
            lstm.train_nmse,
            flat.train_nmse
        );
    }

    #[test]
    fn model_specs_parse_from_the_command_line_form() {
        let cases = [
            ("mlp:7:64,32", ModelSpec::mlp(7, &[64, 32])),
            ("MLP:25:256,128,64", ModelSpec::mlp(25, &[256, 128, 64])),
            ("cnn:7:32", ModelSpec::cnn(7, 32)),
            ("lstm:25:64:2", ModelSpec::lstm(25, 64, 2)),
        ];
        for (text, want) in cases {
            assert_eq!(text.parse::<ModelSpec>().expect(text), want, "{text}");
        }
        for (text, why) in [
            ("gru:7:64", "unknown model type"),
            ("lstm:25:64", "wrong number of fields"),
            ("mlp:0:64", "history \"0\""),
            ("mlp:7:64,x", "width \"x\""),
            ("cnn:7:", "channels"),
        ] {
            let e = text.parse::<ModelSpec>().unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("lstm:N:H:L"), "{text}: {e}");
        }
    }

    /// D3: `thumb=lstm:7:100000:50` asked for 15 TB and aborted,
    /// `thumb=mlp:100000:64` grew to 24 GB. Every dimension and the total
    /// are bounded, and refused before a buffer is sized.
    #[test]
    fn oversized_models_are_refused_before_anything_is_allocated() {
        for (text, why) in [
            ("lstm:7:100000:50", "hidden size 100000 must be in 1..=512"),
            ("lstm:7:64:50", "50 layers must be in 1..=4"),
            ("mlp:100000:64", "history 100000 must be in 1..=200"),
            ("mlp:7:64,5000", "width 5000 must be in 1..=1024"),
            ("mlp:7:8,8,8,8,8,8,8,8,8", "9 hidden layers"),
            ("cnn:7:100000", "100000 channels"),
            ("cnn:201:8", "history 201"),
        ] {
            let e = text.parse::<ModelSpec>().unwrap_err().to_string();
            assert!(e.contains(why), "{text}: {e}");
        }
        // Each dimension within its cap, the total not.
        let wide = ModelSpec::mlp(200, &[1024, 1024, 1024, 1024, 1024]);
        wide.check_dims().unwrap();
        let e = wide.check_size(6, 2, 256).unwrap_err().to_string();
        assert!(
            e.contains("parameters") && e.contains("at most 4000000"),
            "{e}"
        );
        let deep = ModelSpec::lstm(200, 512, 1);
        let e = deep.check_size(6, 2, 4096).unwrap_err().to_string();
        assert!(e.contains("GiB") && e.contains("batches of 4096"), "{e}");
        // What ships and what the ablation trains fit with room to spare.
        for (spec, batch) in [
            (ModelSpec::lstm(25, 64, 2), 64),
            (ModelSpec::lstm(7, 64, 2), 64),
            (ModelSpec::mlp(40, &[256, 128, 64]), 256),
            (ModelSpec::mlp(7, &[64, 32]), 256),
            (ModelSpec::cnn(7, 32), 256),
        ] {
            let params = spec.check_size(6, 2, batch).unwrap();
            assert!(params * 10 < limits::MAX_PARAMETERS, "{spec:?}");
            assert!(spec.training_bytes_estimate(6, 2, batch) * 10 < limits::MAX_TRAINING_BYTES);
        }
        // The trainer itself refuses them (a spec built in code skips the
        // parser): this returned only after trying to allocate.
        let (g, split) = toy(20);
        for spec in [
            ModelSpec::lstm(7, 100_000, 50),
            ModelSpec::mlp(100_000, &[64]),
            ModelSpec::mlp(7, &[]),
        ] {
            let e = train(
                &g,
                &split,
                &spec,
                &TrainConfig::default(),
                &mut |_, _, _| {},
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("must be in") || e.contains("hidden layers"),
                "{e}"
            );
        }
        // Windows copy each step's features n times: a history of 200 over
        // a log of 10⁹ steps is refused on the count alone (the series'
        // buffers are never touched).
        let mut huge = g.clone();
        huge.series.truncate(1);
        huge.series[0].steps = 1_000_000_000;
        let e = train(
            &huge,
            &split,
            &ModelSpec::mlp(200, &[8]),
            &TrainConfig::default(),
            &mut |_, _, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("GiB of windows") && e.contains("shorter history"),
            "{e}"
        );
        // The parameter count agrees with the networks actually built.
        let cfg = TrainConfig {
            max_epochs: 1,
            batch: 16,
            ..TrainConfig::default()
        };
        for spec in [
            ModelSpec::mlp(3, &[8, 4]),
            ModelSpec::cnn(3, 4),
            ModelSpec::lstm(3, 8, 2),
        ] {
            let m = train(&g, &split, &spec, &cfg, &mut |_, _, _| {}).unwrap();
            assert_eq!(m.params, spec.parameter_count(3, 1), "{spec:?}");
        }
    }

    #[test]
    fn too_little_data_is_an_error_before_training() {
        let (g, split) = toy(3);
        let config = TrainConfig::default();
        let e = train(
            &g,
            &split,
            &ModelSpec::mlp(3, &[8]),
            &config,
            &mut |_, _, _| {},
        )
        .unwrap_err();
        assert!(e.to_string().contains("too few"), "{e}");
    }
}
