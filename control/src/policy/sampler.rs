//! The chunk sampler's DiT for one observation in plain Rust: the 16 Euler
//! steps run the same blocks as [`Marc::velocity_kv`] on the batched
//! AVX2+FMA product G_h already uses (`predictor::kernels`), on buffers
//! allocated once per chunk. At batch 1 candle spends most of a chunk on
//! per-op overhead and on splitting ~30-row products across threads; this
//! path does the same arithmetic without either. What stays in candle is
//! computed once a chunk: the visual tokens, their cross-attention keys and
//! values, the state embedding and the 16 flow-time embeddings.

use candle_core::Tensor;
use candle_nn::Linear;

use super::error::Result;
use super::net::{LN_EPS, Marc};
use super::spec::ACTION_DIM;
use crate::predictor::kernels::{matmul_batch, transpose};

/// One linear layer: Wᵀ (column-major W, the kernel's layout) and bias.
#[derive(Debug)]
struct Lin {
    wt: Vec<f32>,
    bias: Vec<f32>,
    rows: usize,
    cols: usize,
}

impl Lin {
    fn from(l: &Linear) -> Result<Self> {
        let w = l.weight();
        let (rows, cols) = w.dims2()?;
        let w: Vec<f32> = w.flatten_all()?.to_vec1()?;
        let bias = match l.bias() {
            Some(b) => b.to_vec1()?,
            None => vec![0.0; rows],
        };
        Ok(Self {
            wt: transpose(&w, rows, cols),
            bias,
            rows,
            cols,
        })
    }

    /// y[b] = W x[b] + bias for `batch` rows of x.
    #[inline(always)]
    fn apply<const FMA: bool>(&self, x: &[f32], batch: usize, y: &mut [f32]) {
        matmul_batch::<FMA>(&self.wt, self.rows, self.cols, x, batch, y);
        for row in y[..batch * self.rows].chunks_exact_mut(self.rows) {
            for (v, b) in row.iter_mut().zip(&self.bias) {
                *v += b;
            }
        }
    }
}

#[derive(Debug)]
struct Block {
    adaln: Lin,
    qkv: Lin,
    attn_proj: Lin,
    cross_q: Lin,
    cross_proj: Lin,
    fc1: Lin,
    fc2: Lin,
}

/// The DiT's weights, copied out of a [`Marc`] once at load.
#[derive(Debug)]
pub struct FastDit {
    d: usize,
    heads: usize,
    tokens: usize,
    patch: usize,
    action_in: Lin,
    action_pos: Vec<f32>,
    blocks: Vec<Block>,
    final_adaln: Lin,
    final_linear: Lin,
}

/// Per-chunk inputs computed in candle: every block's cross-attention keys
/// and values `[N, d]`, the state embedding `[d]`, the flow-time
/// embeddings of the Euler steps `[steps, d]`.
#[derive(Debug)]
pub struct ChunkInputs {
    pub kv: Vec<(Vec<f32>, Vec<f32>)>,
    pub visual_tokens: usize,
    pub state_embedding: Vec<f32>,
    pub time_embeddings: Vec<f32>,
}

impl ChunkInputs {
    /// From the network: `vis` `[1, N, d]`, `state` `[1, 2·STEP_DIM]`
    /// normalised, `steps` Euler steps.
    pub fn new(net: &Marc, vis: &Tensor, state: &Tensor, steps: usize) -> Result<Self> {
        let kv = net
            .cross_kv(vis)?
            .into_iter()
            .map(|(k, v)| -> Result<_> {
                Ok((k.flatten_all()?.to_vec1()?, v.flatten_all()?.to_vec1()?))
            })
            .collect::<Result<Vec<_>>>()?;
        let visual_tokens = vis.dim(1)?;
        let state_embedding = net.state_embedding(state)?.flatten_all()?.to_vec1()?;
        let dt = 1.0 / steps as f64;
        let us: Vec<f32> = (0..steps).map(|k| (k as f64 * dt) as f32).collect();
        let u = Tensor::from_vec(us, steps, vis.device())?;
        let time_embeddings = net.time_embedding(&u)?.flatten_all()?.to_vec1()?;
        Ok(Self {
            kv,
            visual_tokens,
            state_embedding,
            time_embeddings,
        })
    }
}

impl FastDit {
    pub fn new(net: &Marc) -> Result<Self> {
        let p = net.dit_parts();
        let lin = |l: &Linear| Lin::from(l);
        Ok(Self {
            d: net.cfg.d_model,
            heads: net.cfg.heads,
            tokens: net.cfg.action_tokens(),
            patch: net.cfg.action_patch.max(1),
            action_in: lin(p.action_in)?,
            action_pos: p.action_pos.flatten_all()?.to_vec1()?,
            blocks: p
                .blocks
                .iter()
                .map(|b| -> Result<Block> {
                    Ok(Block {
                        adaln: lin(b[0])?,
                        qkv: lin(b[1])?,
                        attn_proj: lin(b[2])?,
                        cross_q: lin(b[3])?,
                        cross_proj: lin(b[4])?,
                        fc1: lin(b[5])?,
                        fc2: lin(b[6])?,
                    })
                })
                .collect::<Result<Vec<_>>>()?,
            final_adaln: lin(p.final_adaln)?,
            final_linear: lin(p.final_linear)?,
        })
    }

    /// Integrates `a` (normalised, `[H · 24]`, the noise on entry) from
    /// u = 0 to 1 in `steps` Euler steps and clamps it to [−1, 1], as
    /// [`super::flow::sample_chunk`] does.
    pub fn sample(&self, inputs: &ChunkInputs, steps: usize, a: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                #[allow(unsafe_code)]
                // SAFETY: `sample_fma` only needs AVX2 and FMA, just detected
                // on this CPU; its body is safe Rust.
                unsafe {
                    self.sample_fma(inputs, steps, a)
                };
                return;
            }
        }
        self.sample_impl::<false>(inputs, steps, a);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn sample_fma(&self, inputs: &ChunkInputs, steps: usize, a: &mut [f32]) {
        self.sample_impl::<true>(inputs, steps, a);
    }

    #[inline(always)]
    fn sample_impl<const FMA: bool>(&self, inputs: &ChunkInputs, steps: usize, a: &mut [f32]) {
        let (d, t) = (self.d, self.tokens);
        let n = inputs.visual_tokens;
        let tok_in = ACTION_DIM * self.patch;
        let nb = self.blocks.len();
        // SiLU(time + state) per Euler step, then every block's and the final
        // layer's modulation for all steps in one product each.
        let mut cond = vec![0f32; steps * d];
        for k in 0..steps {
            for i in 0..d {
                cond[k * d + i] =
                    silu(inputs.time_embeddings[k * d + i] + inputs.state_embedding[i]);
            }
        }
        let mut mods = vec![0f32; nb * steps * 9 * d];
        for (bi, b) in self.blocks.iter().enumerate() {
            let m = &mut mods[bi * steps * 9 * d..(bi + 1) * steps * 9 * d];
            b.adaln.apply::<FMA>(&cond, steps, m);
        }
        let mut final_mods = vec![0f32; steps * 2 * d];
        self.final_adaln.apply::<FMA>(&cond, steps, &mut final_mods);

        let mut x = vec![0f32; t * d];
        let mut h = vec![0f32; t * d];
        let mut qkv = vec![0f32; t * 3 * d];
        let mut q = vec![0f32; t * d];
        let mut att = vec![0f32; t * d];
        let mut out = vec![0f32; t * d];
        let mut hidden = vec![0f32; t * 4 * d];
        let mut scores = vec![0f32; n.max(t)];
        let mut v = vec![0f32; t * tok_in];
        let dt = 1.0 / steps as f32;
        for k in 0..steps {
            self.action_in.apply::<FMA>(a, t, &mut x);
            for (xv, pv) in x.iter_mut().zip(&self.action_pos) {
                *xv += pv;
            }
            for (bi, b) in self.blocks.iter().enumerate() {
                let m = &mods[(bi * steps + k) * 9 * d..(bi * steps + k + 1) * 9 * d];
                let part = |i: usize| &m[i * d..(i + 1) * d];
                // Self-attention.
                modulate(&x, part(0), part(1), d, &mut h);
                b.qkv.apply::<FMA>(&h, t, &mut qkv);
                attention(
                    Rows::new(&qkv, 3 * d, 0),
                    Rows::new(&qkv, 3 * d, d),
                    Rows::new(&qkv, 3 * d, 2 * d),
                    (t, t, d, self.heads),
                    &mut scores,
                    &mut att,
                );
                b.attn_proj.apply::<FMA>(&att, t, &mut out);
                gated_add(&mut x, part(2), &out, d);
                // Cross-attention to the visual tokens.
                modulate(&x, part(3), part(4), d, &mut h);
                b.cross_q.apply::<FMA>(&h, t, &mut q);
                let (kk, vv) = &inputs.kv[bi];
                attention(
                    Rows::new(&q, d, 0),
                    Rows::new(kk, d, 0),
                    Rows::new(vv, d, 0),
                    (t, n, d, self.heads),
                    &mut scores,
                    &mut att,
                );
                b.cross_proj.apply::<FMA>(&att, t, &mut out);
                gated_add(&mut x, part(5), &out, d);
                // MLP.
                modulate(&x, part(6), part(7), d, &mut h);
                b.fc1.apply::<FMA>(&h, t, &mut hidden);
                for hv in hidden.iter_mut() {
                    *hv = gelu(*hv);
                }
                b.fc2.apply::<FMA>(&hidden, t, &mut out);
                gated_add(&mut x, part(8), &out, d);
            }
            let fm = &final_mods[k * 2 * d..(k + 1) * 2 * d];
            modulate(&x, &fm[..d], &fm[d..], d, &mut h);
            self.final_linear.apply::<FMA>(&h, t, &mut v);
            for (av, vv) in a.iter_mut().zip(&v) {
                *av += vv * dt;
            }
        }
        for av in a.iter_mut() {
            *av = av.clamp(-1.0, 1.0);
        }
    }
}

#[inline(always)]
fn silu(x: f32) -> f32 {
    x / (1.0 + (-x).exp())
}

/// candle's `gelu` (the tanh approximation), tanh written through one
/// `exp` (libm's `tanhf` costs as much as the MLP's products here).
#[inline(always)]
fn gelu(x: f32) -> f32 {
    const C: f32 = 0.797_884_6; // √(2/π)
    let y = (C * (x + 0.044_715 * x * x * x)).clamp(-15.0, 15.0);
    let tanh = 1.0 - 2.0 / ((2.0 * y).exp() + 1.0);
    0.5 * x * (1.0 + tanh)
}

/// Σ a_i b_i in eight independent lanes, so that it vectorises.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// LayerNorm without affine parameters, then `· (1 + scale) + shift`, per
/// row of `d`.
#[inline(always)]
fn modulate(x: &[f32], shift: &[f32], scale: &[f32], d: usize, out: &mut [f32]) {
    for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
        let mean = row.iter().sum::<f32>() / d as f32;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
        let inv = 1.0 / (var + LN_EPS as f32).sqrt();
        for i in 0..d {
            o[i] = (row[i] - mean) * inv * (1.0 + scale[i]) + shift[i];
        }
    }
}

/// x += gate ⊙ y, per row of `d`.
#[inline(always)]
fn gated_add(x: &mut [f32], gate: &[f32], y: &[f32], d: usize) {
    for (row, yr) in x.chunks_exact_mut(d).zip(y.chunks_exact(d)) {
        for i in 0..d {
            row[i] += gate[i] * yr[i];
        }
    }
}

/// Rows of a row-major matrix seen from column `off`: row i of a head
/// starts at `data[i·stride + off + c0]`.
#[derive(Clone, Copy)]
struct Rows<'a> {
    data: &'a [f32],
    stride: usize,
    off: usize,
}

impl<'a> Rows<'a> {
    fn new(data: &'a [f32], stride: usize, off: usize) -> Self {
        Self { data, stride, off }
    }

    fn head(&self, i: usize, c0: usize, hd: usize) -> &'a [f32] {
        let s = i * self.stride + self.off + c0;
        &self.data[s..s + hd]
    }
}

/// Multi-head scaled dot-product attention of `t` queries over `n` keys,
/// `d` wide in `heads` heads → `out` `[t, d]`.
#[inline(always)]
fn attention(
    q: Rows,
    k: Rows,
    v: Rows,
    (t, n, d, heads): (usize, usize, usize, usize),
    scores: &mut [f32],
    out: &mut [f32],
) {
    let hd = d / heads;
    let scale = 1.0 / (hd as f32).sqrt();
    for hh in 0..heads {
        let c0 = hh * hd;
        for i in 0..t {
            let qi = q.head(i, c0, hd);
            let mut max = f32::NEG_INFINITY;
            for (j, s) in scores[..n].iter_mut().enumerate() {
                *s = dot(qi, k.head(j, c0, hd)) * scale;
                max = max.max(*s);
            }
            let mut sum = 0.0;
            for s in scores[..n].iter_mut() {
                *s = (*s - max).exp();
                sum += *s;
            }
            let o = &mut out[i * d + c0..i * d + c0 + hd];
            o.fill(0.0);
            for (j, s) in scores[..n].iter().enumerate() {
                let p = s / sum;
                for (ov, vv) in o.iter_mut().zip(v.head(j, c0, hd)) {
                    *ov += p * vv;
                }
            }
        }
    }
}

/// The chunk of [`super::flow::sample_chunk`] for one observation, through
/// [`FastDit`]: `noise` `[1, H, 24]` → `[1, H, 24]`.
pub fn sample_chunk(
    net: &Marc,
    dit: &FastDit,
    vis: &Tensor,
    state: &Tensor,
    noise: &Tensor,
) -> Result<Tensor> {
    let steps = net.cfg.euler_steps;
    let inputs = ChunkInputs::new(net, vis, state, steps)?;
    let mut a: Vec<f32> = noise.flatten_all()?.to_vec1()?;
    dit.sample(&inputs, steps, &mut a);
    Ok(Tensor::from_vec(a, noise.shape(), noise.device())?)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    use super::*;
    use crate::policy::config::PolicyConfig;
    use crate::policy::flow;
    use crate::policy::spec::{N_STREAMS, OBS_STEPS, STEP_DIM};

    /// A tiny network with every parameter random (the adaLN-Zero layers
    /// start at zero, which would hide a wrong modulation).
    fn random_net(patch: usize) -> Marc {
        let dev = Device::Cpu;
        let mut cfg = PolicyConfig::tiny();
        cfg.d_model = 32;
        cfg.heads = 4;
        cfg.horizon = 12;
        cfg.action_patch = patch;
        cfg.euler_steps = 5;
        let vm = VarMap::new();
        let net = Marc::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        for v in vm.all_vars() {
            v.set(&Tensor::randn(0f32, 0.1, v.shape(), &dev).unwrap())
                .unwrap();
        }
        net
    }

    #[test]
    fn the_plain_sampler_gives_candles_chunk() {
        let dev = Device::Cpu;
        for patch in [1, 3] {
            let net = random_net(patch);
            let cfg = net.cfg.clone();
            let n = OBS_STEPS * N_STREAMS * cfg.keypoints;
            let vis = Tensor::randn(0f32, 1.0, (1, n, cfg.d_model), &dev).unwrap();
            let state = Tensor::randn(0f32, 1.0, (1, OBS_STEPS * STEP_DIM), &dev).unwrap();
            let noise = Tensor::randn(0f32, 1.0, (1, cfg.horizon, ACTION_DIM), &dev).unwrap();
            let want = flow::sample_chunk(&net, &vis, &state, &noise).unwrap();
            let dit = FastDit::new(&net).unwrap();
            let got = sample_chunk(&net, &dit, &vis, &state, &noise).unwrap();
            let diff = |t: &Tensor| {
                (t - &want)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .max(0)
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            };
            assert!(diff(&got) < 1e-4, "dispatched: {}", diff(&got));
            // The portable kernel too (the dispatched one is AVX2 here).
            let inputs = ChunkInputs::new(&net, &vis, &state, cfg.euler_steps).unwrap();
            let mut a: Vec<f32> = noise.flatten_all().unwrap().to_vec1().unwrap();
            dit.sample_impl::<false>(&inputs, cfg.euler_steps, &mut a);
            let portable = Tensor::from_vec(a, noise.shape(), &dev).unwrap();
            assert!(diff(&portable) < 1e-4, "portable: {}", diff(&portable));
            // Not a trivially equal pair: the chunk moved away from the noise
            // and most of it is not at the clamp.
            assert!(diff(&noise) > 0.1);
            let v: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
            let inside = v.iter().filter(|x| x.abs() < 0.999).count();
            assert!(
                inside * 2 > v.len(),
                "{inside} of {} inside the clamp",
                v.len()
            );
        }
    }
}
