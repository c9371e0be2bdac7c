//! The hand-pose latent (paper Sec. 4.1): a nonlinear autoencoder
//! E: 63 → d (15) and D: d → 63 over keypoints in dexstudio's layout, and
//! the PCA-d baseline it must beat.
//!
//! Inference is plain Rust (no candle): a few small dense layers with tanh,
//! allocation-free once a [`LatentModel`] exists. Training lives in
//! [`crate::latent_train`] (feature `train`).
//!
//! File format: safetensors, metadata `format` = [`FORMAT`], `version` =
//! [`FORMAT_VERSION`], `dim` (latent size), `encoder_layers`,
//! `decoder_layers`; tensors (f32) `norm.mean`, `norm.std` [63],
//! `encoder.{k}.weight` [out, in], `encoder.{k}.bias` [out], likewise
//! `decoder.{k}.*`; tanh between layers, linear last layers. Inputs are
//! standardised per coordinate; decoder outputs are de-standardised.

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector, Vector3};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

use crate::keypoints::{Keypoints, N_KEYPOINTS, N_VALUES, Rejection, to_flat, validate};

pub const FORMAT: &str = "dexstudio-hand-latent";
pub const FORMAT_VERSION: u32 = 1;
/// The paper's latent size.
pub const DEFAULT_DIM: usize = 15;
/// Largest hidden layer inference supports.
pub const MAX_WIDTH: usize = 512;
/// Most layers of the encoder or of the decoder a file may have.
pub const MAX_LAYERS: usize = 16;

/// The shipped default model, trained on generated human-like motion (see
/// README "Hand-pose latent" for the command that reproduces it).
pub const DEFAULT_MODEL: &[u8] = include_bytes!("../../assets/latent/hand_latent_15.safetensors");

/// A latent's identity: `ae{dim}-` and the FNV-1a 64 hash of its file's
/// bytes. Episodes and policy checkpoints carry it, because ψ values mean
/// something only to the autoencoder that made them.
pub fn latent_id(dim: usize, bytes: &[u8]) -> String {
    format!("ae{dim}-{:016x}", crate::tensor_file::content_hash(bytes))
}

/// The shipped latent's [`latent_id`].
pub fn shipped_latent_id() -> &'static str {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| latent_id(DEFAULT_DIM, DEFAULT_MODEL))
}

/// Why a latent file cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{file}: latent model: {reason}")]
pub struct LatentError {
    pub file: String,
    pub reason: String,
}

fn err(file: &str, reason: impl Into<String>) -> LatentError {
    LatentError {
        file: file.to_owned(),
        reason: reason.into(),
    }
}

#[derive(Clone, Debug)]
struct Dense {
    /// Row-major [out × in].
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

impl Dense {
    /// y = act(W x + b); tanh between layers. Eight accumulators per dot
    /// product map onto one AVX register in the AVX2+FMA build.
    #[inline(always)]
    fn apply<const FMA: bool>(&self, x: &[f32], y: &mut [f32], tanh: bool) {
        #[inline(always)]
        fn madd<const FMA: bool>(w: f32, x: f32, acc: f32) -> f32 {
            if FMA { w.mul_add(x, acc) } else { acc + w * x }
        }
        #[inline(always)]
        fn hsum(a: &[f32; 8]) -> f32 {
            ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
        }
        let n = self.n_in;
        let (xc, xt) = x[..n].as_chunks::<8>();
        let act = |s: f32| if tanh { fast_tanh(s) } else { s };
        let mut o = 0;
        // Four rows per pass share every load of x.
        while o + 4 <= self.n_out {
            let rows = [
                self.w[o * n..(o + 1) * n].as_chunks::<8>(),
                self.w[(o + 1) * n..(o + 2) * n].as_chunks::<8>(),
                self.w[(o + 2) * n..(o + 3) * n].as_chunks::<8>(),
                self.w[(o + 3) * n..(o + 4) * n].as_chunks::<8>(),
            ];
            let mut acc = [[0.0f32; 8]; 4];
            for (i, x8) in xc.iter().enumerate() {
                for (r, row) in rows.iter().enumerate() {
                    let w8 = &row.0[i];
                    for k in 0..8 {
                        acc[r][k] = madd::<FMA>(w8[k], x8[k], acc[r][k]);
                    }
                }
            }
            for (r, row) in rows.iter().enumerate() {
                let mut s = self.b[o + r] + hsum(&acc[r]);
                for (w, v) in row.1.iter().zip(xt) {
                    s += w * v;
                }
                y[o + r] = act(s);
            }
            o += 4;
        }
        while o < self.n_out {
            let (wc, wt) = self.w[o * n..(o + 1) * n].as_chunks::<8>();
            let mut acc = [0.0f32; 8];
            for (w8, x8) in wc.iter().zip(xc) {
                for k in 0..8 {
                    acc[k] = madd::<FMA>(w8[k], x8[k], acc[k]);
                }
            }
            let mut s = self.b[o] + hsum(&acc);
            for (w, v) in wt.iter().zip(xt) {
                s += w * v;
            }
            y[o] = act(s);
            o += 1;
        }
    }
}

/// tanh, rational approximation (|error| < 2e-4, clamped beyond ±4.97):
/// several times cheaper than libm's and vectorisable. Shared with the
/// torque predictor in `control`.
#[inline]
pub fn fast_tanh(x: f32) -> f32 {
    let x = x.clamp(-4.97, 4.97);
    let x2 = x * x;
    let p = x * (135_135.0 + x2 * (17_325.0 + x2 * (378.0 + x2)));
    let q = 135_135.0 + x2 * (62_370.0 + x2 * (3_150.0 + x2 * 28.0));
    (p / q).clamp(-1.0, 1.0)
}

/// Encoder + decoder with their normalisation.
#[derive(Clone, Debug)]
pub struct LatentModel {
    pub dim: usize,
    /// [`latent_id`] of the file it was read from.
    id: String,
    mean: Vec<f32>,
    std: Vec<f32>,
    encoder: Vec<Dense>,
    decoder: Vec<Dense>,
    buf_a: Vec<f32>,
    buf_b: Vec<f32>,
}

/// Reads an f32 tensor of exactly `shape` from a safetensors file; the
/// error says what is wrong with it. Shared by every model loader.
pub fn tensor_f32(st: &SafeTensors<'_>, name: &str, shape: &[usize]) -> Result<Vec<f32>, String> {
    let t = st
        .tensor(name)
        .map_err(|_| format!("tensor '{name}' is missing"))?;
    if t.dtype() != Dtype::F32 {
        return Err(format!("tensor '{name}' is {:?}, expected F32", t.dtype()));
    }
    if t.shape() != shape {
        return Err(format!(
            "tensor '{name}' has shape {:?}, expected {shape:?}",
            t.shape()
        ));
    }
    Ok(t.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

fn read_f32(
    st: &SafeTensors<'_>,
    name: &str,
    shape: &[usize],
    file: &str,
) -> Result<Vec<f32>, LatentError> {
    tensor_f32(st, name, shape).map_err(|reason| err(file, reason))
}

impl LatentModel {
    /// Widths of the encoder's hidden layers (the decoder mirrors them).
    pub fn encoder_widths(&self) -> Vec<usize> {
        let hidden = self.encoder.len().saturating_sub(1);
        self.encoder[..hidden].iter().map(|l| l.n_out).collect()
    }

    /// The dimension of ψ.
    pub fn dim(&self) -> usize {
        self.encoder.last().map_or(0, |l| l.n_out)
    }

    /// Which latent this is ([`latent_id`]).
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The shipped default (latent size 15).
    pub fn default_model() -> Result<Self, LatentError> {
        Self::from_safetensors(DEFAULT_MODEL, "assets/latent/hand_latent_15.safetensors")
    }

    pub fn from_safetensors(bytes: &[u8], file: &str) -> Result<Self, LatentError> {
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| err(file, format!("not a safetensors file: {e}")))?;
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| err(file, e.to_string()))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let get = |k: &str| {
            meta.get(k)
                .ok_or_else(|| err(file, format!("metadata '{k}' is missing")))
        };
        if get("format")? != FORMAT {
            return Err(err(
                file,
                format!("format '{}' is not {FORMAT}", get("format")?),
            ));
        }
        let version: u32 = get("version")?
            .parse()
            .map_err(|_| err(file, "version is not a number"))?;
        if version != FORMAT_VERSION {
            return Err(err(
                file,
                format!("format version {version}; this build reads version {FORMAT_VERSION}"),
            ));
        }
        let dim: usize = get("dim")?
            .parse()
            .map_err(|_| err(file, "dim is not a number"))?;
        if dim == 0 || dim >= N_VALUES {
            return Err(err(
                file,
                format!("latent dim {dim} must be in 1..{N_VALUES}"),
            ));
        }
        let mean = read_f32(&st, "norm.mean", &[N_VALUES], file)?;
        let std = read_f32(&st, "norm.std", &[N_VALUES], file)?;
        if std.iter().any(|s| !(s.is_finite() && *s > 0.0)) || mean.iter().any(|m| !m.is_finite()) {
            return Err(err(file, "normalisation must be finite with positive std"));
        }
        let load = |prefix: &str, n_in: usize, n_out: usize| -> Result<Vec<Dense>, LatentError> {
            let mut layers = Vec::new();
            let mut width = n_in;
            let mut k = 0;
            while let Ok(t) = st.tensor(&format!("{prefix}.{k}.weight")) {
                let shape = t.shape().to_vec();
                let [o, i] = shape[..] else {
                    return Err(err(file, format!("{prefix}.{k}.weight is not 2-D")));
                };
                if i != width {
                    return Err(err(
                        file,
                        format!("{prefix}.{k}.weight takes {i} inputs, expected {width}"),
                    ));
                }
                if o > MAX_WIDTH {
                    return Err(err(
                        file,
                        format!("{prefix}.{k} has {o} units; at most {MAX_WIDTH}"),
                    ));
                }
                if k >= MAX_LAYERS {
                    return Err(err(
                        file,
                        format!("{prefix} has more than {MAX_LAYERS} layers"),
                    ));
                }
                let w = read_f32(&st, &format!("{prefix}.{k}.weight"), &[o, i], file)?;
                let b = read_f32(&st, &format!("{prefix}.{k}.bias"), &[o], file)?;
                // A NaN weight would turn every frame into a rejection.
                if w.iter().chain(&b).any(|v| !v.is_finite()) {
                    return Err(err(
                        file,
                        format!("{prefix}.{k} has a NaN or infinite weight"),
                    ));
                }
                layers.push(Dense {
                    w,
                    b,
                    n_in: i,
                    n_out: o,
                });
                width = o;
                k += 1;
            }
            if layers.is_empty() || width != n_out {
                return Err(err(
                    file,
                    format!("{prefix} ends in {width} outputs, expected {n_out}"),
                ));
            }
            Ok(layers)
        };
        let encoder = load("encoder", N_VALUES, dim)?;
        let decoder = load("decoder", dim, N_VALUES)?;
        Ok(Self {
            dim,
            id: latent_id(dim, bytes),
            mean,
            std,
            encoder,
            decoder,
            buf_a: vec![0.0; MAX_WIDTH.max(N_VALUES)],
            buf_b: vec![0.0; MAX_WIDTH.max(N_VALUES)],
        })
    }

    fn run(layers: &[Dense], a: &mut Vec<f32>, b: &mut Vec<f32>) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                #[allow(unsafe_code)]
                // SAFETY: `run_fma` only needs AVX2 and FMA, just detected on
                // this CPU; its body is safe Rust.
                unsafe {
                    Self::run_fma(layers, a, b)
                };
                return;
            }
        }
        Self::run_impl::<false>(layers, a, b);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn run_fma(layers: &[Dense], a: &mut Vec<f32>, b: &mut Vec<f32>) {
        Self::run_impl::<true>(layers, a, b);
    }

    #[inline(always)]
    fn run_impl<const FMA: bool>(layers: &[Dense], a: &mut Vec<f32>, b: &mut Vec<f32>) {
        let last = layers.len() - 1;
        for (k, l) in layers.iter().enumerate() {
            l.apply::<FMA>(&a[..l.n_in], &mut b[..l.n_out], k != last);
            std::mem::swap(a, b);
        }
    }

    /// ψ = E(θ). NaN/inf, all-zero or impossible frames are rejected.
    pub fn encode(&mut self, k: &Keypoints, psi: &mut [f64]) -> Result<(), Rejection> {
        validate(k)?;
        let mut flat = [0.0; N_VALUES];
        to_flat(k, &mut flat);
        for i in 0..N_VALUES {
            self.buf_a[i] = (flat[i] as f32 - self.mean[i]) / self.std[i];
        }
        let (mut a, mut b) = (
            std::mem::take(&mut self.buf_a),
            std::mem::take(&mut self.buf_b),
        );
        Self::run(&self.encoder, &mut a, &mut b);
        for (p, v) in psi.iter_mut().zip(&a[..self.dim]) {
            *p = f64::from(*v);
        }
        self.buf_a = a;
        self.buf_b = b;
        Ok(())
    }

    /// θ̂ = D(ψ). A non-finite ψ is rejected.
    pub fn decode(&mut self, psi: &[f64], out: &mut Keypoints) -> Result<(), Rejection> {
        if psi.len() != self.dim || psi.iter().any(|v| !v.is_finite()) {
            return Err(Rejection::NotFinite);
        }
        for (a, p) in self.buf_a.iter_mut().zip(psi) {
            *a = *p as f32;
        }
        let (mut a, mut b) = (
            std::mem::take(&mut self.buf_a),
            std::mem::take(&mut self.buf_b),
        );
        Self::run(&self.decoder, &mut a, &mut b);
        for (i, p) in out.iter_mut().enumerate() {
            let v = |c: usize| f64::from(a[3 * i + c] * self.std[3 * i + c] + self.mean[3 * i + c]);
            *p = Vector3::new(v(0), v(1), v(2));
        }
        self.buf_a = a;
        self.buf_b = b;
        Ok(())
    }

    /// D(E(θ)): what the teleoperation session retargets from.
    pub fn reconstruct(&mut self, k: &Keypoints, out: &mut Keypoints) -> Result<(), Rejection> {
        let mut psi = [0.0; 64];
        let d = self.dim.min(64);
        self.encode(k, &mut psi[..d])?;
        self.decode(&psi[..d], out)
    }

    /// The decoded fingertip positions (thumb … pinky), wrist frame, metres:
    /// part of the policy state.
    pub fn fingertips(&mut self, psi: &[f64]) -> Result<[Vector3<f64>; 5], Rejection> {
        let mut k = [Vector3::zeros(); N_KEYPOINTS];
        self.decode(psi, &mut k)?;
        Ok([k[4], k[8], k[12], k[16], k[20]])
    }
}

/// PCA-d: the linear baseline.
#[derive(Clone, Debug)]
pub struct Pca {
    pub dim: usize,
    mean: DVector<f64>,
    /// [dim × 63], orthonormal rows.
    components: DMatrix<f64>,
}

impl Pca {
    /// Fits on frames (each 63 values).
    pub fn fit(frames: &[[f64; N_VALUES]], dim: usize) -> Option<Self> {
        if frames.len() < 2 || dim == 0 || dim > N_VALUES {
            return None;
        }
        let n = frames.len() as f64;
        let mut mean = DVector::zeros(N_VALUES);
        for f in frames {
            mean += DVector::from_column_slice(f);
        }
        mean /= n;
        let mut cov = DMatrix::zeros(N_VALUES, N_VALUES);
        for f in frames {
            let d = DVector::from_column_slice(f) - &mean;
            cov += &d * d.transpose();
        }
        cov /= n - 1.0;
        let eig = cov.symmetric_eigen();
        let mut order: Vec<usize> = (0..N_VALUES).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut components = DMatrix::zeros(dim, N_VALUES);
        for (r, &i) in order.iter().take(dim).enumerate() {
            components.set_row(r, &eig.eigenvectors.column(i).transpose());
        }
        Some(Self {
            dim,
            mean,
            components,
        })
    }

    pub fn reconstruct(&self, frame: &[f64; N_VALUES]) -> [f64; N_VALUES] {
        let d = DVector::from_column_slice(frame) - &self.mean;
        let z = &self.components * d;
        let back = self.components.transpose() * z + &self.mean;
        let mut out = [0.0; N_VALUES];
        out.copy_from_slice(back.as_slice());
        out
    }
}

/// Reconstruction error per keypoint, millimetres.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KeypointErrors {
    /// Per keypoint (21): mean and 95th percentile.
    pub mean_mm: Vec<f64>,
    pub p95_mm: Vec<f64>,
    /// Over all keypoints but the wrist (always 0).
    pub overall_mean_mm: f64,
    pub overall_p95_mm: f64,
}

/// Errors of `reconstructed` against `frames`, per keypoint.
pub fn keypoint_errors(
    frames: &[[f64; N_VALUES]],
    reconstructed: &[[f64; N_VALUES]],
) -> KeypointErrors {
    let mut per: Vec<Vec<f64>> = (0..N_KEYPOINTS)
        .map(|_| Vec::with_capacity(frames.len()))
        .collect();
    for (f, r) in frames.iter().zip(reconstructed) {
        for (k, errs) in per.iter_mut().enumerate() {
            let d = Vector3::new(
                f[3 * k] - r[3 * k],
                f[3 * k + 1] - r[3 * k + 1],
                f[3 * k + 2] - r[3 * k + 2],
            );
            errs.push(d.norm() * 1000.0);
        }
    }
    let p95 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 - 1.0) * 0.95).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let mean_mm: Vec<f64> = per.iter().map(|v| mean(v)).collect();
    let mut all: Vec<f64> = per.iter().skip(1).flatten().copied().collect();
    let overall_mean_mm = mean(&all);
    let overall_p95_mm = p95(&mut all);
    let p95_mm = per.iter_mut().map(p95).collect();
    KeypointErrors {
        mean_mm,
        p95_mm,
        overall_mean_mm,
        overall_p95_mm,
    }
}

/// One dense layer as stored: row-major weight [out × in], bias, in, out.
pub type LayerWeights = (Vec<f32>, Vec<f32>, usize, usize);

/// Writes a model in the file format above.
pub fn to_safetensors(
    dim: usize,
    mean: &[f32],
    std: &[f32],
    encoder: &[LayerWeights],
    decoder: &[LayerWeights],
    extra_meta: &[(&str, String)],
) -> Result<Vec<u8>, LatentError> {
    let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = vec![
        ("norm.mean".into(), vec![N_VALUES], bytes(mean)),
        ("norm.std".into(), vec![N_VALUES], bytes(std)),
    ];
    for (prefix, layers) in [("encoder", encoder), ("decoder", decoder)] {
        for (k, (w, b, n_in, n_out)) in layers.iter().enumerate() {
            owned.push((
                format!("{prefix}.{k}.weight"),
                vec![*n_out, *n_in],
                bytes(w),
            ));
            owned.push((format!("{prefix}.{k}.bias"), vec![*n_out], bytes(b)));
        }
    }
    let mut meta = HashMap::new();
    meta.insert("format".to_owned(), FORMAT.to_owned());
    meta.insert("version".to_owned(), FORMAT_VERSION.to_string());
    meta.insert("dim".to_owned(), dim.to_string());
    for (k, v) in extra_meta {
        meta.insert((*k).to_owned(), v.clone());
    }
    let mut views = Vec::new();
    for (name, shape, data) in &owned {
        let v = TensorView::new(Dtype::F32, shape.clone(), data)
            .map_err(|e| err(name, e.to_string()))?;
        views.push((name.clone(), v));
    }
    crate::tensor_file::serialize(views, meta).map_err(|e| err("<memory>", e))
}
