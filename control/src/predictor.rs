//! The torque predictor G_h (paper Eq. 2, App. S2, Table S3): an MLP or a
//! 2-layer LSTM over an n-step history of [q, q̇, τ̃] per motor group, with
//! input/output normalisation, weights in safetensors.
//!
//! File format (`FORMAT` / `FORMAT_VERSION` in the safetensors metadata):
//! metadata `kind` = `mlp` | `lstm`, `history`, `features` (per step),
//! `outputs`, and for LSTMs `hidden`, `layers`. Tensors (f32):
//! `norm.in_mean`, `norm.in_std` [features]; `norm.out_mean`, `norm.out_std`
//! [outputs]; MLP `mlp.{k}.weight` [out, in], `mlp.{k}.bias` [out] (ReLU
//! between layers, input = the history flattened oldest first); LSTM
//! `lstm.{l}.weight_ih` [4H, in], `lstm.{l}.weight_hh` [4H, H],
//! `lstm.{l}.bias_ih`, `lstm.{l}.bias_hh` [4H] (PyTorch gate order i, f, g, o),
//! `head.weight` [outputs, H], `head.bias` [outputs] on the last hidden state.
//!
//! Inference batches every query of a group (e.g. the ten j3/j4 joints of a
//! Wuji hand share one pooled model) into one matrix product per step and
//! layer; all buffers are sized when the predictor is built.

use std::collections::HashMap;

use nalgebra::DMatrix;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::error::{Error, Result};

pub const FORMAT: &str = "dexstudio-torque-model";
pub const FORMAT_VERSION: u32 = 1;

/// Which network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    Mlp,
    Lstm,
}

#[derive(Clone, Debug)]
struct Dense {
    /// [out × in]
    w: DMatrix<f32>,
    b: Vec<f32>,
}

#[derive(Clone, Debug)]
struct LstmLayer {
    /// [4H × (in + H)]: W_ih and W_hh side by side, so one product per step.
    w: DMatrix<f32>,
    /// b_ih + b_hh
    b: Vec<f32>,
    n_in: usize,
}

#[derive(Clone, Debug)]
enum Network {
    Mlp(Vec<Dense>),
    Lstm {
        layers: Vec<LstmLayer>,
        head: Dense,
        hidden: usize,
    },
}

/// One trained model with its normalisation.
#[derive(Clone, Debug)]
pub struct TorqueModel {
    pub kind: ModelKind,
    /// n, steps of history.
    pub history: usize,
    /// Features per step (3 per joint: q, q̇, τ̃).
    pub features: usize,
    pub outputs: usize,
    in_mean: Vec<f32>,
    in_std: Vec<f32>,
    out_mean: Vec<f32>,
    out_std: Vec<f32>,
    network: Network,
}

fn model_err(file: &str, reason: impl Into<String>) -> Error {
    Error::Model {
        file: file.to_owned(),
        reason: reason.into(),
    }
}

fn tensor_f32(st: &SafeTensors<'_>, name: &str, shape: &[usize], file: &str) -> Result<Vec<f32>> {
    let t = st
        .tensor(name)
        .map_err(|_| model_err(file, format!("tensor '{name}' is missing")))?;
    if t.dtype() != Dtype::F32 {
        return Err(model_err(
            file,
            format!("tensor '{name}' is {:?}, expected F32", t.dtype()),
        ));
    }
    if t.shape() != shape {
        return Err(model_err(
            file,
            format!(
                "tensor '{name}' has shape {:?}, expected {shape:?}",
                t.shape()
            ),
        ));
    }
    Ok(t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn matrix(rows: usize, cols: usize, row_major: &[f32]) -> DMatrix<f32> {
    DMatrix::from_row_slice(rows, cols, row_major)
}

impl TorqueModel {
    /// Loads a model from safetensors bytes; `file` names it in errors.
    pub fn from_safetensors(bytes: &[u8], file: &str) -> Result<Self> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| model_err(file, format!("not a safetensors file: {e}")))?;
        let (_, meta) =
            SafeTensors::read_metadata(bytes).map_err(|e| model_err(file, e.to_string()))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let get = |k: &str| -> Result<&String> {
            meta.get(k)
                .ok_or_else(|| model_err(file, format!("metadata '{k}' is missing")))
        };
        let num = |k: &str| -> Result<usize> {
            get(k)?
                .parse::<usize>()
                .map_err(|_| model_err(file, format!("metadata '{k}' is not a count")))
        };
        if get("format")? != FORMAT {
            return Err(model_err(
                file,
                format!("format '{}' is not {FORMAT}", get("format")?),
            ));
        }
        let version = num("version")?;
        if version != FORMAT_VERSION as usize {
            return Err(model_err(
                file,
                format!("format version {version}; this build reads version {FORMAT_VERSION}"),
            ));
        }
        let history = num("history")?;
        let features = num("features")?;
        let outputs = num("outputs")?;
        if history == 0
            || features == 0
            || outputs == 0
            || history > 200
            || features > 64
            || outputs > 8
        {
            return Err(model_err(file, "history, features or outputs out of range"));
        }
        let in_mean = tensor_f32(&st, "norm.in_mean", &[features], file)?;
        let in_std = tensor_f32(&st, "norm.in_std", &[features], file)?;
        let out_mean = tensor_f32(&st, "norm.out_mean", &[outputs], file)?;
        let out_std = tensor_f32(&st, "norm.out_std", &[outputs], file)?;
        if in_std
            .iter()
            .chain(&out_std)
            .any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(model_err(file, "normalisation std must be positive"));
        }
        let (kind, network) = match get("kind")?.as_str() {
            "mlp" => {
                let mut layers = Vec::new();
                let mut n_in = history * features;
                let mut k = 0;
                while st.tensor(&format!("mlp.{k}.weight")).is_ok() {
                    let shape = st
                        .tensor(&format!("mlp.{k}.weight"))
                        .map(|t| t.shape().to_vec())
                        .map_err(|e| model_err(file, e.to_string()))?;
                    let [n_out, got_in] = shape[..] else {
                        return Err(model_err(file, format!("mlp.{k}.weight is not 2-D")));
                    };
                    if got_in != n_in {
                        return Err(model_err(
                            file,
                            format!("mlp.{k}.weight takes {got_in} inputs, expected {n_in}"),
                        ));
                    }
                    let w = tensor_f32(&st, &format!("mlp.{k}.weight"), &[n_out, n_in], file)?;
                    let b = tensor_f32(&st, &format!("mlp.{k}.bias"), &[n_out], file)?;
                    layers.push(Dense {
                        w: matrix(n_out, n_in, &w),
                        b,
                    });
                    n_in = n_out;
                    k += 1;
                }
                if layers.is_empty() || n_in != outputs {
                    return Err(model_err(
                        file,
                        format!("MLP ends in {n_in} outputs, metadata says {outputs}"),
                    ));
                }
                (ModelKind::Mlp, Network::Mlp(layers))
            }
            "lstm" => {
                let hidden = num("hidden")?;
                let n_layers = num("layers")?;
                if hidden == 0 || hidden > 512 || n_layers == 0 || n_layers > 4 {
                    return Err(model_err(file, "hidden or layers out of range"));
                }
                let mut layers = Vec::new();
                for l in 0..n_layers {
                    let n_in = if l == 0 { features } else { hidden };
                    let w_ih = tensor_f32(
                        &st,
                        &format!("lstm.{l}.weight_ih"),
                        &[4 * hidden, n_in],
                        file,
                    )?;
                    let w_hh = tensor_f32(
                        &st,
                        &format!("lstm.{l}.weight_hh"),
                        &[4 * hidden, hidden],
                        file,
                    )?;
                    let b_ih = tensor_f32(&st, &format!("lstm.{l}.bias_ih"), &[4 * hidden], file)?;
                    let b_hh = tensor_f32(&st, &format!("lstm.{l}.bias_hh"), &[4 * hidden], file)?;
                    let mut w = DMatrix::zeros(4 * hidden, n_in + hidden);
                    for r in 0..4 * hidden {
                        for c in 0..n_in {
                            w[(r, c)] = w_ih[r * n_in + c];
                        }
                        for c in 0..hidden {
                            w[(r, n_in + c)] = w_hh[r * hidden + c];
                        }
                    }
                    let b = b_ih.iter().zip(&b_hh).map(|(a, b)| a + b).collect();
                    layers.push(LstmLayer { w, b, n_in });
                }
                let hw = tensor_f32(&st, "head.weight", &[outputs, hidden], file)?;
                let hb = tensor_f32(&st, "head.bias", &[outputs], file)?;
                (
                    ModelKind::Lstm,
                    Network::Lstm {
                        layers,
                        head: Dense {
                            w: matrix(outputs, hidden, &hw),
                            b: hb,
                        },
                        hidden,
                    },
                )
            }
            other => {
                return Err(model_err(
                    file,
                    format!("kind '{other}' is not mlp or lstm"),
                ));
            }
        };
        Ok(Self {
            kind,
            history,
            features,
            outputs,
            in_mean,
            in_std,
            out_mean,
            out_std,
            network,
        })
    }

    /// Parameter count (weights and biases).
    pub fn parameters(&self) -> usize {
        match &self.network {
            Network::Mlp(layers) => layers.iter().map(|d| d.w.len() + d.b.len()).sum(),
            Network::Lstm { layers, head, .. } => {
                // Two bias vectors per layer in the file format.
                layers
                    .iter()
                    .map(|l| l.w.len() + 2 * l.b.len())
                    .sum::<usize>()
                    + head.w.len()
                    + head.b.len()
            }
        }
    }
}

/// Builds a model file in memory; used by tests now and by the calibration
/// trainer later. Weights are row-major [out, in].
#[derive(Debug, Default)]
pub struct ModelWriter {
    tensors: Vec<(String, Vec<usize>, Vec<u8>)>,
    meta: HashMap<String, String>,
}

impl ModelWriter {
    pub fn new(kind: ModelKind, history: usize, features: usize, outputs: usize) -> Self {
        let mut meta = HashMap::new();
        meta.insert("format".into(), FORMAT.into());
        meta.insert("version".into(), FORMAT_VERSION.to_string());
        meta.insert(
            "kind".into(),
            if kind == ModelKind::Mlp {
                "mlp"
            } else {
                "lstm"
            }
            .into(),
        );
        meta.insert("history".into(), history.to_string());
        meta.insert("features".into(), features.to_string());
        meta.insert("outputs".into(), outputs.to_string());
        Self {
            tensors: Vec::new(),
            meta,
        }
    }

    pub fn meta(mut self, key: &str, value: impl ToString) -> Self {
        self.meta.insert(key.into(), value.to_string());
        self
    }

    pub fn tensor(mut self, name: &str, shape: &[usize], values: &[f32]) -> Self {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.tensors.push((name.into(), shape.to_vec(), bytes));
        self
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut views = Vec::new();
        for (name, shape, bytes) in &self.tensors {
            let v = TensorView::new(Dtype::F32, shape.clone(), bytes)
                .map_err(|e| model_err(name, e.to_string()))?;
            views.push((name.clone(), v));
        }
        safetensors::serialize(views, Some(self.meta.clone()))
            .map_err(|e| model_err("<memory>", e.to_string()))
    }
}

/// tanh, rational approximation (|error| < 2e-4, clamped beyond ±4.97).
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-4.97, 4.97);
    let x2 = x * x;
    let p = x * (135_135.0 + x2 * (17_325.0 + x2 * (378.0 + x2)));
    let q = 135_135.0 + x2 * (62_370.0 + x2 * (3_150.0 + x2 * 28.0));
    (p / q).clamp(-1.0, 1.0)
}

#[inline]
pub fn fast_sigmoid(x: f32) -> f32 {
    0.5 + 0.5 * fast_tanh(0.5 * x)
}

/// Scratch buffers for one model evaluated on a batch of `batch` queries.
#[derive(Clone, Debug)]
struct Scratch {
    /// Normalised inputs: [batch][history][features], flattened.
    input: Vec<f32>,
    /// LSTM: per layer [in + H × batch] stacked input, [4H × batch] gates,
    /// [H × batch] cell state. MLP: activations per layer.
    stacked: Vec<DMatrix<f32>>,
    gates: Vec<DMatrix<f32>>,
    cell: Vec<DMatrix<f32>>,
    output: DMatrix<f32>,
}

/// A pooled model and the joint sets it answers for.
#[derive(Clone, Debug)]
pub struct Group {
    pub name: String,
    pub model: TorqueModel,
    /// Each query: the dofs whose [q, q̇, τ̃] make its features, in order; its
    /// outputs are those dofs' torques.
    pub queries: Vec<Vec<usize>>,
    scratch: Scratch,
    /// Batch width (queries padded to keep the matrix product on the fast path).
    batch: usize,
}

impl Group {
    pub fn new(name: &str, model: TorqueModel, queries: Vec<Vec<usize>>) -> Result<Self> {
        for q in &queries {
            if q.len() * 3 != model.features || q.len() != model.outputs {
                return Err(Error::Model {
                    file: name.to_owned(),
                    reason: format!(
                        "a query of {} joints needs a model with {} features and {} outputs; this one has {} and {}",
                        q.len(),
                        q.len() * 3,
                        q.len(),
                        model.features,
                        model.outputs
                    ),
                });
            }
        }
        let batch = queries.len().max(6);
        let n = model.history;
        let f = model.features;
        let (stacked, gates, cell, output) = match &model.network {
            Network::Lstm { layers, hidden, .. } => (
                layers
                    .iter()
                    .map(|l| DMatrix::zeros(l.n_in + hidden, batch))
                    .collect(),
                layers
                    .iter()
                    .map(|_| DMatrix::zeros(4 * hidden, batch))
                    .collect(),
                layers
                    .iter()
                    .map(|_| DMatrix::zeros(*hidden, batch))
                    .collect(),
                DMatrix::zeros(model.outputs, batch),
            ),
            Network::Mlp(layers) => (
                std::iter::once(DMatrix::zeros(n * f, batch))
                    .chain(layers.iter().map(|d| DMatrix::zeros(d.w.nrows(), batch)))
                    .collect(),
                Vec::new(),
                Vec::new(),
                DMatrix::zeros(model.outputs, batch),
            ),
        };
        Ok(Self {
            name: name.to_owned(),
            scratch: Scratch {
                input: vec![0.0; batch * n * f],
                stacked,
                gates,
                cell,
                output,
            },
            model,
            queries,
            batch,
        })
    }

    /// Runs the network on the inputs already in `scratch.input`.
    fn run(&mut self) {
        let n = self.model.history;
        let f = self.model.features;
        let batch = self.batch;
        let s = &mut self.scratch;
        match &self.model.network {
            Network::Mlp(layers) => {
                for b in 0..batch {
                    for i in 0..n * f {
                        s.stacked[0][(i, b)] = s.input[b * n * f + i];
                    }
                }
                for (k, d) in layers.iter().enumerate() {
                    let (head, tail) = s.stacked.split_at_mut(k + 1);
                    let x = &head[k];
                    let y = &mut tail[0];
                    y.gemm(1.0, &d.w, x, 0.0);
                    let last = k + 1 == layers.len();
                    for b in 0..batch {
                        for r in 0..y.nrows() {
                            let v = y[(r, b)] + d.b[r];
                            y[(r, b)] = if last { v } else { v.max(0.0) };
                        }
                    }
                }
                if let Some(last) = s.stacked.last() {
                    s.output.copy_from(last);
                }
            }
            Network::Lstm {
                layers,
                head,
                hidden,
            } => {
                let h = *hidden;
                for st in &mut s.stacked {
                    st.fill(0.0);
                }
                for c in &mut s.cell {
                    c.fill(0.0);
                }
                for t in 0..n {
                    for (l, layer) in layers.iter().enumerate() {
                        // Input part of the stacked [x; h] column.
                        if l == 0 {
                            for b in 0..batch {
                                for i in 0..f {
                                    s.stacked[0][(i, b)] = s.input[(b * n + t) * f + i];
                                }
                            }
                        } else {
                            let (prev, cur) = s.stacked.split_at_mut(l);
                            let pn = layers[l - 1].n_in;
                            for b in 0..batch {
                                for i in 0..h {
                                    cur[0][(i, b)] = prev[l - 1][(pn + i, b)];
                                }
                            }
                        }
                        let g = &mut s.gates[l];
                        g.gemm(1.0, &layer.w, &s.stacked[l], 0.0);
                        let cell = &mut s.cell[l];
                        let st = &mut s.stacked[l];
                        for b in 0..batch {
                            for i in 0..h {
                                let ig = fast_sigmoid(g[(i, b)] + layer.b[i]);
                                let fg = fast_sigmoid(g[(h + i, b)] + layer.b[h + i]);
                                let gg = fast_tanh(g[(2 * h + i, b)] + layer.b[2 * h + i]);
                                let og = fast_sigmoid(g[(3 * h + i, b)] + layer.b[3 * h + i]);
                                let c = fg * cell[(i, b)] + ig * gg;
                                cell[(i, b)] = c;
                                // New h goes into this layer's stacked input
                                // (the recurrent half) for the next step.
                                st[(layer.n_in + i, b)] = og * fast_tanh(c);
                            }
                        }
                    }
                }
                let last = layers.len() - 1;
                let n_in = layers[last].n_in;
                for b in 0..batch {
                    for o in 0..self.model.outputs {
                        let mut acc = head.b[o];
                        for i in 0..h {
                            acc += head.w[(o, i)] * s.stacked[last][(n_in + i, b)];
                        }
                        s.output[(o, b)] = acc;
                    }
                }
            }
        }
    }
}

/// Per-dof history of [q, q̇, τ̃], newest last, fixed capacity.
#[derive(Clone, Debug)]
struct History {
    capacity: usize,
    /// [capacity][n_dofs][3], ring.
    data: Vec<f64>,
    head: usize,
    len: usize,
    n_dofs: usize,
}

impl History {
    fn new(capacity: usize, n_dofs: usize) -> Self {
        Self {
            capacity,
            data: vec![0.0; capacity * n_dofs * 3],
            head: 0,
            len: 0,
            n_dofs,
        }
    }

    fn push(&mut self, q: &[f64], qd: &[f64], proxy: &[f64]) {
        let base = self.head * self.n_dofs * 3;
        for d in 0..self.n_dofs {
            self.data[base + 3 * d] = q[d];
            self.data[base + 3 * d + 1] = qd[d];
            self.data[base + 3 * d + 2] = proxy[d];
        }
        self.head = (self.head + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Sample `age` steps back (0 = newest), feature `k` of `dof`; before
    /// the buffer is full the oldest sample repeats.
    fn get(&self, age: usize, dof: usize, k: usize) -> f64 {
        let age = age.min(self.len.saturating_sub(1));
        let slot = (self.head + self.capacity - 1 - age) % self.capacity;
        self.data[slot * self.n_dofs * 3 + 3 * dof + k]
    }
}

/// G_h for one hand: its groups and the shared history.
#[derive(Clone, Debug)]
pub struct TorquePredictor {
    pub groups: Vec<Group>,
    history: History,
    n_dofs: usize,
}

impl TorquePredictor {
    pub fn new(groups: Vec<Group>, n_dofs: usize) -> Result<Self> {
        let capacity = groups.iter().map(|g| g.model.history).max().unwrap_or(1);
        for g in &groups {
            if let Some(&d) = g.queries.iter().flatten().find(|&&d| d >= n_dofs) {
                return Err(Error::Dimension {
                    what: "predictor dof index bound",
                    expected: n_dofs,
                    got: d,
                });
            }
        }
        Ok(Self {
            history: History::new(capacity, n_dofs),
            groups,
            n_dofs,
        })
    }

    /// Appends one sample of joint position (rad), velocity (rad/s) and the
    /// raw effort proxy.
    pub fn push(&mut self, q: &[f64], qd: &[f64], proxy: &[f64]) -> Result<()> {
        for (what, v) in [("q", q), ("q_dot", qd), ("effort proxy", proxy)] {
            if v.len() != self.n_dofs {
                return Err(Error::Dimension {
                    what,
                    expected: self.n_dofs,
                    got: v.len(),
                });
            }
        }
        self.history.push(q, qd, proxy);
        Ok(())
    }

    /// Predicted joint torque (N·m) for every dof a group covers; others 0.
    pub fn predict(&mut self, tau_nm: &mut [f64]) {
        tau_nm.fill(0.0);
        for g in &mut self.groups {
            let n = g.model.history;
            let f = g.model.features;
            for (b, query) in g.queries.iter().enumerate() {
                for t in 0..n {
                    let age = n - 1 - t;
                    for (qi, &dof) in query.iter().enumerate() {
                        for k in 0..3 {
                            let i = 3 * qi + k;
                            let raw = self.history.get(age, dof, k) as f32;
                            g.scratch.input[(b * n + t) * f + i] =
                                (raw - g.model.in_mean[i]) / g.model.in_std[i];
                        }
                    }
                }
            }
            g.run();
            for (b, query) in g.queries.iter().enumerate() {
                for (o, &dof) in query.iter().enumerate() {
                    let y = g.scratch.output[(o, b)] * g.model.out_std[o] + g.model.out_mean[o];
                    tau_nm[dof] = if y.is_finite() { f64::from(y) } else { 0.0 };
                }
            }
        }
    }
}
