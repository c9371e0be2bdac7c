//! One trained network with its normalisation ([`TorqueModel`], read from
//! and written to the `dexstudio-torque-model` safetensors format); its
//! inference is `infer`.

use std::collections::HashMap;

use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use super::kernels::transpose;
use crate::error::{Error, Result};

pub const FORMAT: &str = "dexstudio-torque-model";
pub const FORMAT_VERSION: u32 = 1;

/// Normalised inputs are clipped to ±`INPUT_CLIP` (as in training).
pub const INPUT_CLIP: f32 = 8.0;

/// Which network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    Mlp,
    Lstm,
}

#[derive(Clone, Debug)]
pub(super) struct Dense {
    /// Column-major [out × in] (Wᵀ row-major).
    pub(super) wt: Vec<f32>,
    pub(super) b: Vec<f32>,
    pub(super) n_in: usize,
    pub(super) n_out: usize,
}

#[derive(Clone, Debug)]
pub(super) struct LstmLayer {
    /// Column-major [4H × (in + H)]: W_ih and W_hh side by side, so one
    /// product per step.
    pub(super) wt: Vec<f32>,
    /// b_ih + b_hh
    pub(super) b: Vec<f32>,
    pub(super) n_in: usize,
}

#[derive(Clone, Debug)]
pub(super) enum Network {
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
    pub(super) in_mean: Vec<f32>,
    pub(super) in_std: Vec<f32>,
    pub(super) out_mean: Vec<f32>,
    pub(super) out_std: Vec<f32>,
    pub(super) network: Network,
}

pub(super) fn model_err(file: &str, reason: impl Into<String>) -> Error {
    Error::Model {
        file: file.to_owned(),
        reason: reason.into(),
    }
}

/// MLP layer width and hidden layers a model file may have (the trainer's
/// `calibration::train::limits`).
pub const MAX_MLP_WIDTH: usize = 1024;
pub const MAX_MLP_LAYERS: usize = 8;

/// A NaN or inf weight would make every torque of its group NaN.
fn finite(a: &[f32], b: &[f32], what: &str, file: &str) -> Result<()> {
    if a.iter().chain(b).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(model_err(
            file,
            format!("{what} has a NaN or infinite value"),
        ))
    }
}

fn tensor_f32(st: &SafeTensors<'_>, name: &str, shape: &[usize], file: &str) -> Result<Vec<f32>> {
    retarget::latent::tensor_f32(st, name, shape).map_err(|reason| model_err(file, reason))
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
        if in_mean.iter().chain(&out_mean).any(|m| !m.is_finite()) {
            return Err(model_err(file, "normalisation mean must be finite"));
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
                    // The trainer's caps (`calibration::train::limits`):
                    // inference sizes its buffers by them.
                    if n_out == 0 || n_out > MAX_MLP_WIDTH {
                        return Err(model_err(
                            file,
                            format!("mlp.{k}.weight has {n_out} units; at most {MAX_MLP_WIDTH}"),
                        ));
                    }
                    if k > MAX_MLP_LAYERS {
                        return Err(model_err(
                            file,
                            format!("more than {} MLP layers", MAX_MLP_LAYERS + 1),
                        ));
                    }
                    let w = tensor_f32(&st, &format!("mlp.{k}.weight"), &[n_out, n_in], file)?;
                    let b = tensor_f32(&st, &format!("mlp.{k}.bias"), &[n_out], file)?;
                    finite(&w, &b, &format!("mlp.{k}"), file)?;
                    layers.push(Dense {
                        wt: transpose(&w, n_out, n_in),
                        b,
                        n_in,
                        n_out,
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
                    finite(&w_ih, &w_hh, &format!("lstm.{l}.weight"), file)?;
                    finite(&b_ih, &b_hh, &format!("lstm.{l}.bias"), file)?;
                    let k = n_in + hidden;
                    let mut w = vec![0.0; 4 * hidden * k];
                    for r in 0..4 * hidden {
                        w[r * k..r * k + n_in].copy_from_slice(&w_ih[r * n_in..(r + 1) * n_in]);
                        w[r * k + n_in..(r + 1) * k]
                            .copy_from_slice(&w_hh[r * hidden..(r + 1) * hidden]);
                    }
                    let b = b_ih.iter().zip(&b_hh).map(|(a, b)| a + b).collect();
                    layers.push(LstmLayer {
                        wt: transpose(&w, 4 * hidden, k),
                        b,
                        n_in,
                    });
                }
                let hw = tensor_f32(&st, "head.weight", &[outputs, hidden], file)?;
                let hb = tensor_f32(&st, "head.bias", &[outputs], file)?;
                finite(&hw, &hb, "head", file)?;
                (
                    ModelKind::Lstm,
                    Network::Lstm {
                        layers,
                        head: Dense {
                            wt: transpose(&hw, outputs, hidden),
                            b: hb,
                            n_in: hidden,
                            n_out: outputs,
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
            Network::Mlp(layers) => layers.iter().map(|d| d.wt.len() + d.b.len()).sum(),
            Network::Lstm { layers, head, .. } => {
                // Two bias vectors per layer in the file format.
                layers
                    .iter()
                    .map(|l| l.wt.len() + 2 * l.b.len())
                    .sum::<usize>()
                    + head.wt.len()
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
        retarget::tensor_file::serialize(views, self.meta.clone())
            .map_err(|e| model_err("<memory>", e))
    }
}
