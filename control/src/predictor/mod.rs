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
//!
//! Files: `model` (the network and its file format), `infer` ([`Group`]
//! and [`TorquePredictor`]), `kernels` (the batched matrix products, portable and
//! AVX2+FMA), `bundle` (calibration bundles: one hand's groups with what they
//! were calibrated on) and `groups` ([`motor_groups`], Table S3).

mod bundle;
mod groups;
mod infer;
pub(crate) mod kernels;
mod model;

pub use bundle::{
    BUNDLE_FORMAT, Bundle, BundleInfo, bundle_files, bundle_hand_and_id, predictor_from_bundle,
    read_bundle, versioned_calibration_id, write_bundle,
};
pub use groups::motor_groups;
pub use infer::{Group, TorquePredictor, fast_sigmoid, fast_tanh};
pub use model::{
    FORMAT, FORMAT_VERSION, INPUT_CLIP, MAX_MLP_LAYERS, MAX_MLP_WIDTH, ModelKind, ModelWriter,
    TorqueModel,
};
