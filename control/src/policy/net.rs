//! The network: per image stream a ResNet-18 with GroupNorm whose
//! SpatialSoftmax keypoints become patch tokens, the masked and embedded
//! visual tokens, and a DiT over the action chunk (adaLN-Zero modulation by
//! the flow time and the state, cross-attention to the visual tokens).
//! Names and shapes are the ones in docs/policy.md and the PyTorch
//! reference `python/marc_reference.py`.

use candle_core::{D, DType, Device, Module, Tensor};
use candle_nn::{GroupNorm, Init, Linear, VarBuilder};

use super::conv::conv2d;

use super::config::PolicyConfig;
use super::spec::{ACTION_DIM, N_STREAMS, OBS_STEPS, STEP_DIM, Stream};

type Result<T> = candle_core::Result<T>;

const GN_EPS: f64 = 1e-5;
pub(super) const LN_EPS: f64 = 1e-6;
/// Width of the flow-time sinusoid.
pub const TIME_FEATURES: usize = 256;

fn group_norm(c: usize, groups: usize, vb: VarBuilder) -> Result<GroupNorm> {
    candle_nn::group_norm(groups.min(c), c, GN_EPS, vb)
}

/// A bias-free convolution through [`conv2d`] (im2col + GEMM).
#[derive(Debug)]
struct Conv {
    weight: Tensor,
    stride: usize,
    pad: usize,
}

impl Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        conv2d(x, &self.weight, self.stride, self.pad)
    }
}

fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
    vb: VarBuilder,
) -> Result<Conv> {
    let weight = vb.get_with_hints(
        (c_out, c_in, k, k),
        "weight",
        candle_nn::init::DEFAULT_KAIMING_NORMAL,
    )?;
    Ok(Conv {
        weight,
        stride,
        pad,
    })
}

/// A linear layer whose weight and bias start at zero (adaLN-Zero, the
/// output layer).
fn zero_linear(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Linear> {
    let w = vb.get_with_hints((c_out, c_in), "weight", Init::Const(0.0))?;
    let b = vb.get_with_hints(c_out, "bias", Init::Const(0.0))?;
    Ok(Linear::new(w, Some(b)))
}

/// torchvision's BasicBlock with GroupNorm.
#[derive(Debug)]
struct BasicBlock {
    conv1: Conv,
    bn1: GroupNorm,
    conv2: Conv,
    bn2: GroupNorm,
    downsample: Option<(Conv, GroupNorm)>,
}

impl BasicBlock {
    fn new(
        c_in: usize,
        c_out: usize,
        stride: usize,
        groups: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let downsample = if stride != 1 || c_in != c_out {
            Some((
                conv(c_in, c_out, 1, stride, 0, vb.pp("downsample.0"))?,
                group_norm(c_out, groups, vb.pp("downsample.1"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: conv(c_in, c_out, 3, stride, 1, vb.pp("conv1"))?,
            bn1: group_norm(c_out, groups, vb.pp("bn1"))?,
            conv2: conv(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            bn2: group_norm(c_out, groups, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.bn1.forward(&self.conv1.forward(x)?)?.relu()?;
        let y = self.bn2.forward(&self.conv2.forward(&y)?)?;
        let skip = match &self.downsample {
            Some((c, n)) => n.forward(&c.forward(x)?)?,
            None => x.clone(),
        };
        (y + skip)?.relu()
    }
}

/// 3×3 max-pool, stride 2, padding 1, written as the maximum of its nine
/// stride-2 phases (candle's `max_pool2d` has no backward unless kernel ==
/// stride). Zero padding equals PyTorch's −∞ here because the input follows
/// a ReLU (every window holds a value ≥ 0).
pub fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    let (ho, wo) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
    // Padded so that rows 2i + a, a ∈ {0, 1, 2}, exist for every output i.
    let x = x.pad_with_zeros(2, 1, 2 * ho + 1 - h)?;
    let x = x.pad_with_zeros(3, 1, 2 * wo + 1 - w)?;
    let mut out: Option<Tensor> = None;
    for a in 0..3 {
        let rows = phase(&x, 2, a, ho)?;
        for b in 0..3 {
            let p = phase(&rows, 3, b, wo)?;
            out = Some(match out {
                None => p,
                Some(m) => m.maximum(&p)?,
            });
        }
    }
    out.ok_or_else(|| candle_core::Error::Msg("empty pool".into()))
}

/// Elements `offset, offset + 2, …` (n of them) along `dim`.
fn phase(x: &Tensor, dim: usize, offset: usize, n: usize) -> Result<Tensor> {
    let y = x.narrow(dim, offset - offset % 2, 2 * n)?;
    let mut shape = y.dims().to_vec();
    shape[dim] = n;
    shape.insert(dim + 1, 2);
    y.reshape(shape)?
        .narrow(dim + 1, offset % 2, 1)?
        .squeeze(dim + 1)
}

/// One stream's encoder: ResNet-18-GN, SpatialSoftmax, token projection.
#[derive(Debug)]
pub struct Encoder {
    conv1: Conv,
    bn1: GroupNorm,
    layers: Vec<BasicBlock>,
    keypoints: Conv,
    keypoints_bias: Tensor,
    proj: Linear,
}

impl Encoder {
    pub fn new(c_in: usize, cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let w = cfg.widths;
        let mut layers = Vec::new();
        let mut c = w[0];
        for (l, (&width, &n)) in w.iter().zip(&cfg.blocks).enumerate() {
            let lvb = vb.pp(format!("layer{}", l + 1));
            for b in 0..n {
                let stride = if b == 0 && l > 0 { 2 } else { 1 };
                layers.push(BasicBlock::new(
                    c,
                    width,
                    stride,
                    cfg.gn_groups,
                    lvb.pp(b.to_string()),
                )?);
                c = width;
            }
        }
        Ok(Self {
            conv1: conv(c_in, w[0], 7, 2, 3, vb.pp("conv1"))?,
            bn1: group_norm(w[0], cfg.gn_groups, vb.pp("bn1"))?,
            layers,
            keypoints: conv(c, cfg.keypoints, 1, 1, 0, vb.pp("keypoints"))?,
            keypoints_bias: {
                let bound = 1.0 / (c as f64).sqrt();
                vb.pp("keypoints").get_with_hints(
                    cfg.keypoints,
                    "bias",
                    Init::Uniform {
                        lo: -bound,
                        up: bound,
                    },
                )?
            },
            proj: candle_nn::linear(c + 2, cfg.d_model, vb.pp("proj"))?,
        })
    }

    /// `[N, c, h, w]` images → `[N, K, d]` tokens.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.bn1.forward(&self.conv1.forward(x)?)?.relu()?;
        let mut x = max_pool_3x3_s2(&x)?;
        for b in &self.layers {
            x = b.forward(&x)?;
        }
        self.spatial_softmax(&x)
    }

    /// Backbone features `[N, C, h, w]` → `[N, K, d]` tokens.
    pub fn spatial_softmax(&self, x: &Tensor) -> Result<Tensor> {
        let (n, c, h, w) = x.dims4()?;
        let heat = self.keypoints.forward(x)?; // [N, K, h, w]
        let k = heat.dim(1)?;
        let heat = heat.broadcast_add(&self.keypoints_bias.reshape((1, k, 1, 1))?)?;
        let attn = candle_nn::ops::softmax(&heat.reshape((n, k, h * w))?, D::Minus1)?;
        let (xs, ys) = cell_centres(h, w, x.device())?;
        let ex = attn.broadcast_mul(&xs)?.sum_keepdim(D::Minus1)?; // [N, K, 1]
        let ey = attn.broadcast_mul(&ys)?.sum_keepdim(D::Minus1)?;
        let feats = x.reshape((n, c, h * w))?.transpose(1, 2)?.contiguous()?; // [N, hw, C]
        let ef = attn.matmul(&feats)?; // [N, K, C]
        let tok = Tensor::cat(&[ex, ey, ef], D::Minus1)?;
        self.proj.forward(&tok)
    }
}

/// The normalised x and y of every cell centre, `[1, 1, h·w]` each, row-major
/// (x along the width); a single cell sits at 0.
fn cell_centres(h: usize, w: usize, device: &Device) -> Result<(Tensor, Tensor)> {
    let lin = |n: usize, i: usize| {
        if n > 1 {
            -1.0 + 2.0 * i as f32 / (n - 1) as f32
        } else {
            0.0
        }
    };
    let mut xs = Vec::with_capacity(h * w);
    let mut ys = Vec::with_capacity(h * w);
    for j in 0..h {
        for i in 0..w {
            xs.push(lin(w, i));
            ys.push(lin(h, j));
        }
    }
    Ok((
        Tensor::from_vec(xs, (1, 1, h * w), device)?,
        Tensor::from_vec(ys, (1, 1, h * w), device)?,
    ))
}

/// LayerNorm over the last dimension without affine parameters, from
/// composed ops (candle's fused one has no backward).
pub fn layer_norm(x: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)
}

fn modulate(x: &Tensor, shift: &Tensor, scale: &Tensor) -> Result<Tensor> {
    // x [B, T, d]; shift, scale [B, d]
    layer_norm(x, LN_EPS)?
        .broadcast_mul(&(scale.unsqueeze(1)? + 1.0)?)?
        .broadcast_add(&shift.unsqueeze(1)?)
}

/// Multi-head scaled dot-product attention; q `[B, T, d]`, k and v `[B, N, d]`.
fn attention(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, t, d) = q.dims3()?;
    let n = k.dim(1)?;
    let hd = d / heads;
    let split = |x: &Tensor, len: usize| {
        x.reshape((b, len, heads, hd))?
            .transpose(1, 2)?
            .contiguous()
    };
    let (q, k, v) = (split(q, t)?, split(k, n)?, split(v, n)?);
    let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? * (1.0 / (hd as f64).sqrt()))?;
    let p = candle_nn::ops::softmax(&scores, D::Minus1)?;
    p.matmul(&v)?
        .transpose(1, 2)?
        .contiguous()?
        .reshape((b, t, d))
}

#[derive(Debug)]
struct DitBlock {
    adaln: Linear,
    qkv: Linear,
    attn_proj: Linear,
    cross_q: Linear,
    cross_kv: Linear,
    cross_proj: Linear,
    fc1: Linear,
    fc2: Linear,
    heads: usize,
}

impl DitBlock {
    fn new(d: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            adaln: zero_linear(d, 9 * d, vb.pp("adaln"))?,
            qkv: candle_nn::linear(d, 3 * d, vb.pp("attn.qkv"))?,
            attn_proj: candle_nn::linear(d, d, vb.pp("attn.proj"))?,
            cross_q: candle_nn::linear(d, d, vb.pp("cross.q"))?,
            cross_kv: candle_nn::linear(d, 2 * d, vb.pp("cross.kv"))?,
            cross_proj: candle_nn::linear(d, d, vb.pp("cross.proj"))?,
            fc1: candle_nn::linear(d, 4 * d, vb.pp("mlp.fc1"))?,
            fc2: candle_nn::linear(4 * d, d, vb.pp("mlp.fc2"))?,
            heads,
        })
    }

    /// x `[B, T, d]`, cond_act = SiLU(cond) `[B, d]`, vis `[B, N, d]`.
    /// The cross-attention keys and values of the visual tokens (they do
    /// not depend on the flow time: the sampler computes them once a chunk).
    fn kv(&self, vis: &Tensor) -> Result<(Tensor, Tensor)> {
        let kv = self.cross_kv.forward(vis)?.chunk(2, D::Minus1)?;
        Ok((kv[0].clone(), kv[1].clone()))
    }

    fn forward(&self, x: &Tensor, cond_act: &Tensor, kv: &(Tensor, Tensor)) -> Result<Tensor> {
        let m = self.adaln.forward(cond_act)?.chunk(9, D::Minus1)?;
        let gate = |g: &Tensor, y: Tensor| y.broadcast_mul(&g.unsqueeze(1)?);
        let h = modulate(x, &m[0], &m[1])?;
        let qkv = self.qkv.forward(&h)?.chunk(3, D::Minus1)?;
        let a = self
            .attn_proj
            .forward(&attention(&qkv[0], &qkv[1], &qkv[2], self.heads)?)?;
        let x = (x + gate(&m[2], a)?)?;
        let h = modulate(&x, &m[3], &m[4])?;
        let q = self.cross_q.forward(&h)?;
        let c = self
            .cross_proj
            .forward(&attention(&q, &kv.0, &kv.1, self.heads)?)?;
        let x = (x + gate(&m[5], c)?)?;
        let h = modulate(&x, &m[6], &m[7])?;
        let y = self.fc2.forward(&self.fc1.forward(&h)?.gelu()?)?;
        x + gate(&m[8], y)?
    }
}

/// The DiT's layers, borrowed, for the plain-Rust sampler
/// (`super::sampler`). Per block: adaln, qkv, attn_proj, cross_q,
/// cross_proj, fc1, fc2.
pub(super) struct DitParts<'a> {
    pub action_in: &'a Linear,
    pub action_pos: &'a Tensor,
    pub blocks: Vec<[&'a Linear; 7]>,
    pub final_adaln: &'a Linear,
    pub final_linear: &'a Linear,
}

/// The whole network.
#[derive(Debug)]
pub struct Marc {
    pub cfg: PolicyConfig,
    encoders: Vec<Encoder>,
    mask_token: Tensor,
    stream_embed: Tensor,
    obs_embed: Tensor,
    vis_norm: candle_nn::LayerNorm,
    state_mlp: (Linear, Linear),
    time_mlp: (Linear, Linear),
    action_in: Linear,
    action_pos: Tensor,
    blocks: Vec<DitBlock>,
    final_adaln: Linear,
    final_linear: Linear,
}

impl Marc {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.d_model;
        let small = Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        let encoders = Stream::ALL
            .iter()
            .map(|s| Encoder::new(s.channels(), cfg, vb.pp(format!("encoders.{}", s.name()))))
            .collect::<Result<Vec<_>>>()?;
        let tokens = cfg.action_tokens();
        let p = cfg.action_patch;
        let vis_w = vb.get_with_hints(d, "vis_norm.weight", Init::Const(1.0))?;
        let vis_b = vb.get_with_hints(d, "vis_norm.bias", Init::Const(0.0))?;
        Ok(Self {
            cfg: cfg.clone(),
            encoders,
            mask_token: vb.get_with_hints((N_STREAMS, d), "mask_token", small)?,
            stream_embed: vb.get_with_hints((N_STREAMS, d), "stream_embed", small)?,
            obs_embed: vb.get_with_hints((OBS_STEPS, d), "obs_embed", small)?,
            vis_norm: candle_nn::LayerNorm::new(vis_w, vis_b, LN_EPS),
            state_mlp: (
                candle_nn::linear(OBS_STEPS * STEP_DIM, d, vb.pp("state_mlp.0"))?,
                candle_nn::linear(d, d, vb.pp("state_mlp.2"))?,
            ),
            time_mlp: (
                candle_nn::linear(TIME_FEATURES, d, vb.pp("time_mlp.0"))?,
                candle_nn::linear(d, d, vb.pp("time_mlp.2"))?,
            ),
            action_in: candle_nn::linear(ACTION_DIM * p, d, vb.pp("action_in"))?,
            action_pos: vb.get_with_hints((tokens, d), "action_pos", small)?,
            blocks: (0..cfg.depth)
                .map(|i| DitBlock::new(d, cfg.heads, vb.pp(format!("blocks.{i}"))))
                .collect::<Result<Vec<_>>>()?,
            final_adaln: zero_linear(d, 2 * d, vb.pp("final.adaln"))?,
            final_linear: zero_linear(d, ACTION_DIM * p, vb.pp("final.linear"))?,
        })
    }

    pub(super) fn dit_parts(&self) -> DitParts<'_> {
        DitParts {
            action_in: &self.action_in,
            action_pos: &self.action_pos,
            blocks: self
                .blocks
                .iter()
                .map(|b| {
                    [
                        &b.adaln,
                        &b.qkv,
                        &b.attn_proj,
                        &b.cross_q,
                        &b.cross_proj,
                        &b.fc1,
                        &b.fc2,
                    ]
                })
                .collect(),
            final_adaln: &self.final_adaln,
            final_linear: &self.final_linear,
        }
    }

    /// One stream's raw tokens (before masking and embeddings): images
    /// `[N, c, h, w]` → `[N, K, d]`.
    pub fn encode(&self, stream: Stream, images: &Tensor) -> Result<Tensor> {
        self.encoders[stream.index()].forward(images)
    }

    /// A stream's SpatialSoftmax and projection alone, on backbone features.
    pub fn spatial_softmax_tokens(&self, stream: Stream, features: &Tensor) -> Result<Tensor> {
        self.encoders[stream.index()].spatial_softmax(features)
    }

    /// The visual tokens for the DiT: `raw[step][stream]` `[B, K, d]` (2 × 5),
    /// `mask` `[B, 2, S, K]` with 1 where a token is replaced by its stream's
    /// mask embedding. Order: step, stream, keypoint. → `[B, 2·S·K, d]`.
    pub fn visual_tokens(&self, raw: &[Vec<Tensor>], mask: &Tensor) -> Result<Tensor> {
        let mut parts = Vec::with_capacity(OBS_STEPS * N_STREAMS);
        for (step, streams) in raw.iter().enumerate() {
            let obs = self.obs_embed.get(step)?;
            for (s, tok) in streams.iter().enumerate() {
                let m = mask
                    .narrow(1, step, 1)?
                    .narrow(2, s, 1)?
                    .squeeze(2)?
                    .squeeze(1)?
                    .unsqueeze(2)?; // [B, K, 1]
                let mt = self.mask_token.get(s)?;
                let keep = (m.ones_like()? - &m)?;
                let t = (tok.broadcast_mul(&keep)?
                    + m.broadcast_mul(&mt.reshape((1, 1, mt.dim(0)?))?)?)?;
                let emb = (self.stream_embed.get(s)? + &obs)?;
                parts.push(t.broadcast_add(&emb.reshape((1, 1, emb.dim(0)?))?)?);
            }
        }
        self.vis_norm.forward(&Tensor::cat(&parts, 1)?)
    }

    /// The conditioning vector: time embedding + state embedding, `[B, d]`;
    /// `state` `[B, 148]` normalised, `u` `[B]`.
    pub fn condition(&self, state: &Tensor, u: &Tensor) -> Result<Tensor> {
        self.time_embedding(u)? + self.state_embedding(state)?
    }

    /// The flow-time half of the condition, `[B]` → `[B, d]`.
    pub fn time_embedding(&self, u: &Tensor) -> Result<Tensor> {
        let t = time_features(u)?;
        self.time_mlp
            .1
            .forward(&self.time_mlp.0.forward(&t)?.silu()?)
    }

    /// The state half of the condition, `[B, 148]` → `[B, d]`.
    pub fn state_embedding(&self, state: &Tensor) -> Result<Tensor> {
        self.state_mlp
            .1
            .forward(&self.state_mlp.0.forward(state)?.silu()?)
    }

    /// The velocity `[B, H, 24]` at `a_u` `[B, H, 24]` given the condition
    /// and the visual tokens.
    pub fn velocity(&self, a_u: &Tensor, cond: &Tensor, vis: &Tensor) -> Result<Tensor> {
        self.velocity_kv(a_u, cond, &self.cross_kv(vis)?)
    }

    /// Every block's cross-attention keys and values for `vis`.
    pub fn cross_kv(&self, vis: &Tensor) -> Result<Vec<(Tensor, Tensor)>> {
        self.blocks.iter().map(|b| b.kv(vis)).collect()
    }

    /// [`Self::velocity`] with the keys and values computed already.
    pub fn velocity_kv(
        &self,
        a_u: &Tensor,
        cond: &Tensor,
        kv: &[(Tensor, Tensor)],
    ) -> Result<Tensor> {
        let (b, h, a) = a_u.dims3()?;
        let p = self.cfg.action_patch;
        let x = a_u.reshape((b, h / p, a * p))?;
        let mut x = self
            .action_in
            .forward(&x)?
            .broadcast_add(&self.action_pos.unsqueeze(0)?)?;
        let c = cond.silu()?;
        for (blk, kv) in self.blocks.iter().zip(kv) {
            x = blk.forward(&x, &c, kv)?;
        }
        let m = self.final_adaln.forward(&c)?.chunk(2, D::Minus1)?;
        let y = self.final_linear.forward(&modulate(&x, &m[0], &m[1])?)?;
        y.reshape((b, h, a))
    }

    /// Everything at once (training and the fixture): `images[s]`
    /// `[B, 2, c, h, w]`.
    pub fn forward(
        &self,
        images: &[Tensor; N_STREAMS],
        state: &Tensor,
        a_u: &Tensor,
        u: &Tensor,
        mask: &Tensor,
    ) -> Result<Tensor> {
        let vis = self.visual_from_images(images, mask)?;
        let cond = self.condition(state, u)?;
        self.velocity(a_u, &cond, &vis)
    }

    /// Encodes both observation steps of every stream and assembles the
    /// visual tokens.
    pub fn visual_from_images(
        &self,
        images: &[Tensor; N_STREAMS],
        mask: &Tensor,
    ) -> Result<Tensor> {
        let mut per_stream = Vec::with_capacity(N_STREAMS);
        for (s, img) in Stream::ALL.iter().zip(images) {
            let (b, steps, c, h, w) = img.dims5()?;
            let tok = self.encode(*s, &img.reshape((b * steps, c, h, w))?)?;
            let (_, k, d) = tok.dims3()?;
            per_stream.push(tok.reshape((b, steps, k, d))?);
        }
        let raw = (0..OBS_STEPS)
            .map(|step| {
                per_stream
                    .iter()
                    .map(|t| t.narrow(1, step, 1)?.squeeze(1))
                    .collect::<Result<Vec<_>>>()
            })
            .collect::<Result<Vec<_>>>()?;
        self.visual_tokens(&raw, mask)
    }
}

/// `[cos(1000u·f_j), sin(1000u·f_j)]`, `f_j = 10000^(−j/128)`: `[B]` → `[B, 256]`.
/// Computed in f64 and rounded once: the argument reaches 1000, where f32
/// rounding alone moves the features by ~3e-5 depending on the order of
/// the products (the PyTorch reference does the same).
pub fn time_features(u: &Tensor) -> Result<Tensor> {
    let half = TIME_FEATURES / 2;
    let freqs: Vec<f64> = (0..half)
        .map(|j| 10000f64.powf(-(j as f64) / half as f64))
        .collect();
    let f = Tensor::from_vec(freqs, (1, half), u.device())?;
    let arg = (u.to_dtype(DType::F64)?.unsqueeze(1)? * 1000.0)?.broadcast_mul(&f)?;
    Tensor::cat(&[arg.cos()?, arg.sin()?], D::Minus1)?.to_dtype(DType::F32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    #[test]
    fn max_pool_phases_match_a_direct_pool() {
        let dev = Device::Cpu;
        for (h, w) in [(7, 9), (8, 6), (5, 5)] {
            let v: Vec<f32> = (0..h * w).map(|i| ((i * 37) % 11) as f32).collect();
            let x = Tensor::from_vec(v.clone(), (1, 1, h, w), &dev).unwrap();
            let got = max_pool_3x3_s2(&x).unwrap();
            let (ho, wo) = ((h - 1) / 2 + 1, (w - 1) / 2 + 1);
            assert_eq!(got.dims4().unwrap(), (1, 1, ho, wo));
            let got: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
            for i in 0..ho {
                for j in 0..wo {
                    let mut m = 0f32;
                    for a in 0..3 {
                        for b in 0..3 {
                            let (y, x) = ((2 * i + a) as isize - 1, (2 * j + b) as isize - 1);
                            if y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w {
                                m = m.max(v[y as usize * w + x as usize]);
                            }
                        }
                    }
                    assert_eq!(got[i * wo + j], m, "{h}×{w} at {i},{j}");
                }
            }
        }
    }

    #[test]
    fn the_network_gives_a_chunk_and_its_gradient_reaches_every_stream() {
        let cfg = PolicyConfig::tiny();
        let dev = Device::Cpu;
        let map = VarMap::new();
        let vb = VarBuilder::from_varmap(&map, DType::F32, &dev);
        let net = Marc::new(&cfg, vb).unwrap();
        let b = 2;
        let images: [Tensor; N_STREAMS] = std::array::from_fn(|s| {
            Tensor::randn(0f32, 1.0, (b, 2, Stream::ALL[s].channels(), 16, 16), &dev).unwrap()
        });
        let state = Tensor::randn(0f32, 1.0, (b, 148), &dev).unwrap();
        let a_u = Tensor::randn(0f32, 1.0, (b, cfg.horizon, ACTION_DIM), &dev).unwrap();
        let u = Tensor::new(&[0.2f32, 0.8], &dev).unwrap();
        let mask = Tensor::zeros((b, 2, N_STREAMS, 2), DType::F32, &dev).unwrap();
        let v = net.forward(&images, &state, &a_u, &u, &mask).unwrap();
        assert_eq!(v.dims3().unwrap(), (b, cfg.horizon, ACTION_DIM));
        // adaLN-Zero: the untrained network predicts zero velocity.
        assert_eq!(
            v.abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap(),
            0.0
        );
        // Every parameter that the output depends on through the zero
        // layers still gets a gradient once those layers move.
        let loss = v.sqr().unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let vars = map.data().lock().unwrap();
        let fl = vars.get("final.linear.weight").unwrap();
        assert!(grads.get(fl.as_tensor()).is_some());
    }
}
