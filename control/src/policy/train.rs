//! The trainer: minibatches of (two observation steps, the action chunk
//! that follows) drawn from in-memory demonstrations, MARC's masking, the
//! flow-matching loss, AdamW; validation on held-out demonstrations; the
//! parameters for a checkpoint (their exponential moving average).

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use retarget::rng::Rng;

use super::backbone::{BackboneLoad, load_backbone};
use super::checkpoint::{Checkpoint, CheckpointMeta, ObservationSpec, Tensors};
use super::config::{PolicyConfig, Variant};
use super::data::{Demo, NO_FRAME, Normalization, PolicyDataset};
use super::error::{PolicyError, Result};
use super::flow;
use super::net::Marc;
use super::spec::{ACTION_DIM, Camera, N_STREAMS, OBS_STEPS, STEP_DIM, Stream, offset};

/// One minibatch as the network takes it.
#[derive(Debug)]
pub struct Batch {
    /// Per stream `[B, 2, c, h, w]`.
    pub images: [Tensor; N_STREAMS],
    /// `[B, 148]`, normalised, ablated inputs zeroed.
    pub state: Tensor,
    /// The demonstrated chunk a₁, `[B, H, 24]`, normalised.
    pub actions: Tensor,
    /// `[B, 2, S, K]`, 1 = replaced by the mask embedding.
    pub mask: Tensor,
}

/// Writes one observation step's normalised network state; the ablations
/// read as zero.
pub fn normalized_state(
    cfg: &PolicyConfig,
    norm: &Normalization,
    raw: &[f32; STEP_DIM],
    out: &mut [f32],
) {
    norm.state.normalize(raw, out);
    if !cfg.use_force {
        out[offset::TIP_FORCE..offset::PREV_LATENT].fill(0.0);
    }
    if !cfg.use_tip_position {
        out[offset::TIP_POSITION..offset::TIP_FORCE].fill(0.0);
    }
}

/// The image size a stream enters the network at.
pub fn input_size(cfg: &PolicyConfig, s: Stream) -> (usize, usize) {
    if s == Stream::Template {
        (cfg.template_size, cfg.template_size)
    } else {
        (cfg.crop_h, cfg.crop_w)
    }
}

/// Builds a minibatch of `(demo, tick)` picks. Training draws random crops
/// and MARC's masks from `rng`; evaluation (`rng` None) crops the centre and
/// masks only streams with no frame yet.
pub fn make_batch(
    cfg: &PolicyConfig,
    norm: &Normalization,
    demos: &[Demo],
    picks: &[(usize, usize)],
    mut rng: Option<&mut Rng>,
    device: &Device,
) -> Result<Batch> {
    let b = picks.len();
    let k = cfg.keypoints;
    let h_act = cfg.horizon;
    let mut state = vec![0f32; b * OBS_STEPS * STEP_DIM];
    let mut actions = vec![0f32; b * h_act * ACTION_DIM];
    let mut mask = vec![0f32; b * OBS_STEPS * N_STREAMS * k];
    let mut images: Vec<Vec<f32>> = Stream::ALL
        .iter()
        .map(|s| {
            let (h, w) = input_size(cfg, *s);
            vec![0f32; b * OBS_STEPS * s.channels() * h * w]
        })
        .collect();
    for (i, &(d, t)) in picks.iter().enumerate() {
        let demo = demos
            .get(d)
            .ok_or_else(|| PolicyError::Dataset(format!("no demonstration {d}")))?;
        if t >= demo.len() {
            return Err(PolicyError::Dataset(format!(
                "{}: tick {t} past its {} ticks",
                demo.id,
                demo.len()
            )));
        }
        let steps = [t.saturating_sub(1), t];
        for (j, &st) in steps.iter().enumerate() {
            let o = (i * OBS_STEPS + j) * STEP_DIM;
            normalized_state(cfg, norm, &demo.states[st], &mut state[o..o + STEP_DIM]);
        }
        for h in 0..h_act {
            let a = &demo.actions[(t + h).min(demo.len() - 1)];
            let o = (i * h_act + h) * ACTION_DIM;
            norm.action.normalize(a, &mut actions[o..o + ACTION_DIM]);
        }
        let mut camera_off = [false; 2];
        if let Some(r) = rng.as_deref_mut() {
            for c in &mut camera_off {
                *c = r.uniform() < cfg.camera_mask_p;
            }
        }
        for (s_idx, s) in Stream::ALL.iter().enumerate() {
            let (h, w) = input_size(cfg, *s);
            let (x0, y0) = match (rng.as_deref_mut(), *s == Stream::Template) {
                (Some(r), false) => (
                    (r.uniform() * (cfg.resize_w - cfg.crop_w + 1) as f64) as usize,
                    (r.uniform() * (cfg.resize_h - cfg.crop_h + 1) as f64) as usize,
                ),
                (None, false) => (
                    (cfg.resize_w - cfg.crop_w) / 2,
                    (cfg.resize_h - cfg.crop_h) / 2,
                ),
                (_, true) => (0, 0),
            };
            let plane = s.channels() * h * w;
            for (j, &st) in steps.iter().enumerate() {
                let frame = demo.frame_at[s_idx][st];
                let m0 = ((i * OBS_STEPS + j) * N_STREAMS + s_idx) * k;
                if frame == NO_FRAME || camera_off[s.camera().index()] {
                    mask[m0..m0 + k].fill(1.0);
                    continue;
                }
                let img = &demo.frames[s_idx][frame as usize];
                let (need_w, need_h) = if *s == Stream::Template {
                    (w, h)
                } else {
                    (cfg.resize_w, cfg.resize_h)
                };
                if img.width != need_w || img.height != need_h || img.is_depth() != s.is_depth() {
                    return Err(PolicyError::Dataset(format!(
                        "{}: {} frame is {}×{}{}, the config needs {need_w}×{need_h}",
                        demo.id,
                        s.name(),
                        img.width,
                        img.height,
                        if img.is_depth() { " depth" } else { "" }
                    )));
                }
                let o = (i * OBS_STEPS + j) * plane;
                img.write_input(
                    x0,
                    y0,
                    w,
                    h,
                    cfg.depth_max_m,
                    &mut images[s_idx][o..o + plane],
                );
                if let Some(r) = rng.as_deref_mut() {
                    for m in &mut mask[m0..m0 + k] {
                        if r.uniform() < cfg.patch_mask_p {
                            *m = 1.0;
                        }
                    }
                }
            }
        }
    }
    let mut image_tensors = Vec::with_capacity(N_STREAMS);
    for (s, v) in Stream::ALL.iter().zip(images) {
        let (h, w) = input_size(cfg, *s);
        image_tensors.push(Tensor::from_vec(
            v,
            (b, OBS_STEPS, s.channels(), h, w),
            device,
        )?);
    }
    let images: [Tensor; N_STREAMS] = image_tensors
        .try_into()
        .map_err(|_| PolicyError::Dataset("stream count".into()))?;
    Ok(Batch {
        images,
        state: Tensor::from_vec(state, (b, OBS_STEPS * STEP_DIM), device)?,
        actions: Tensor::from_vec(actions, (b, h_act, ACTION_DIM), device)?,
        mask: Tensor::from_vec(mask, (b, OBS_STEPS, N_STREAMS, k), device)?,
    })
}

/// Draws `n` (demo, tick) picks uniformly over every tick.
fn draw_picks(demos: &[Demo], n: usize, rng: &mut Rng) -> Vec<(usize, usize)> {
    let total: usize = demos.iter().map(Demo::len).sum();
    (0..n)
        .map(|_| {
            let mut r = ((rng.uniform() * total as f64) as usize).min(total.saturating_sub(1));
            for (d, demo) in demos.iter().enumerate() {
                if r < demo.len() {
                    return (d, r);
                }
                r -= demo.len();
            }
            (0, 0)
        })
        .collect()
}

/// The flow-matching loss of the network on one batch, with noise and flow
/// times from `rng`.
pub fn batch_loss(net: &Marc, batch: &Batch, rng: &mut Rng) -> Result<Tensor> {
    let (b, h, a) = batch.actions.dims3()?;
    let a0 = flow::noise(rng, &[b, h, a], batch.actions.device())?;
    let u: Vec<f32> = (0..b).map(|_| flow::sample_u(rng)).collect();
    let u = Tensor::from_vec(u, b, batch.actions.device())?;
    let (a_u, target) = flow::interpolate(&a0, &batch.actions, &u)?;
    let v = net.forward(&batch.images, &batch.state, &a_u, &u, &batch.mask)?;
    Ok(flow::loss(&v, &target)?)
}

/// Warm-up over the first 100 steps, then cosine decay to a tenth.
pub fn learning_rate(cfg: &PolicyConfig, step: usize) -> f64 {
    let warm = 100.min(cfg.steps / 10).max(1);
    if step < warm {
        return cfg.lr * (step + 1) as f64 / warm as f64;
    }
    let p = (step - warm) as f64 / (cfg.steps - warm).max(1) as f64;
    cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p.min(1.0)).cos()))
}

/// Training state: the network, its optimiser, the data.
pub struct Trainer {
    pub cfg: PolicyConfig,
    pub variant: Variant,
    varmap: VarMap,
    net: Marc,
    opt: AdamW,
    data: PolicyDataset,
    val: Vec<Demo>,
    rng: Rng,
    seed: u64,
    /// Optimisation steps done.
    pub step: usize,
    device: Device,
    /// The exponential moving average of every parameter, by name (what a
    /// checkpoint stores and a rollout runs; Diffusion Policy's schedule).
    ema: Vec<(String, Var, Tensor)>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("variant", &self.variant)
            .field("step", &self.step)
            .field("demos", &self.data.demos.len())
            .field("val", &self.val.len())
            .finish()
    }
}

impl Trainer {
    /// A fresh network for `cfg` (already carrying its variant), seeded.
    /// `val` are held-out demonstrations, normalised with the training set's
    /// statistics.
    pub fn new(
        cfg: PolicyConfig,
        variant: Variant,
        data: PolicyDataset,
        val: Vec<Demo>,
        seed: u64,
    ) -> Result<Self> {
        cfg.validate()?;
        for d in &val {
            d.validate()?;
        }
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let net = Marc::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &device))?;
        let mut rng = Rng::new(seed);
        reseed(&varmap, &mut rng)?;
        let opt = AdamW::new(
            varmap.all_vars(),
            ParamsAdamW {
                lr: learning_rate(&cfg, 0),
                weight_decay: cfg.weight_decay,
                ..Default::default()
            },
        )?;
        let ema = ema_init(&varmap)?;
        Ok(Self {
            cfg,
            variant,
            varmap,
            net,
            opt,
            data,
            val,
            rng,
            seed,
            step: 0,
            device,
            ema,
        })
    }

    /// Continues from a checkpoint: its weights, its step count; the
    /// optimiser's moments start afresh (they are not stored).
    pub fn resume(ckpt: &Checkpoint, data: PolicyDataset, val: Vec<Demo>) -> Result<Self> {
        let m = &ckpt.meta;
        let mut t = Self::new(m.config.clone(), m.variant, data, val, m.seed)?;
        t.data.norm = m.norm.clone();
        set_weights(&t.varmap, ckpt)?;
        t.ema = ema_init(&t.varmap)?;
        t.step = m.steps;
        t.rng = Rng::new(m.seed ^ (m.steps as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        t.opt.set_learning_rate(learning_rate(&t.cfg, t.step));
        Ok(t)
    }

    /// Sets every stream's backbone from a torchvision ResNet-18 state dict
    /// ([`super::backbone`]); the weights' average restarts from them.
    pub fn load_backbone(&mut self, path: &std::path::Path) -> Result<BackboneLoad> {
        let loaded = {
            let data = self
                .varmap
                .data()
                .lock()
                .map_err(|_| PolicyError::Dataset("poisoned parameters".into()))?;
            load_backbone(&data, path)?
        };
        self.ema = ema_init(&self.varmap)?;
        Ok(loaded)
    }

    /// Every parameter by name (the backbone tests and tools).
    pub fn vars(&self) -> std::collections::HashMap<String, Var> {
        self.varmap
            .data()
            .lock()
            .map(|d| d.clone())
            .unwrap_or_default()
    }

    pub fn norm(&self) -> &Normalization {
        &self.data.norm
    }

    /// One optimisation step; the batch's loss.
    pub fn step(&mut self) -> Result<f32> {
        let picks = draw_picks(&self.data.demos, self.cfg.batch, &mut self.rng);
        let batch = make_batch(
            &self.cfg,
            &self.data.norm,
            &self.data.demos,
            &picks,
            Some(&mut self.rng),
            &self.device,
        )?;
        let loss = batch_loss(&self.net, &batch, &mut self.rng)?;
        let value = loss.to_scalar::<f32>()?;
        if !value.is_finite() {
            return Err(PolicyError::Dataset(format!(
                "the loss went non-finite at step {}",
                self.step
            )));
        }
        self.opt
            .set_learning_rate(learning_rate(&self.cfg, self.step));
        self.opt.backward_step(&loss)?;
        let decay = ema_decay(self.step);
        for (_, var, avg) in &mut self.ema {
            *avg = ((&*avg * decay)? + (var.as_tensor() * (1.0 - decay))?)?.detach();
        }
        self.step += 1;
        Ok(value)
    }

    /// The loss on the held-out demonstrations, with fixed picks, noise and
    /// flow times (so successive values compare); None without any.
    pub fn validate(&self) -> Result<Option<f32>> {
        if self.val.is_empty() {
            return Ok(None);
        }
        let mut rng = Rng::new(0x005E_ED0F_DA7A);
        let mut sum = 0.0;
        let n_batches = 4;
        for _ in 0..n_batches {
            let picks = draw_picks(&self.val, self.cfg.batch.min(32), &mut rng);
            let batch = make_batch(
                &self.cfg,
                &self.data.norm,
                &self.val,
                &picks,
                None,
                &self.device,
            )?;
            sum += batch_loss(&self.net, &batch, &mut rng)?.to_scalar::<f32>()?;
        }
        Ok(Some(sum / n_batches as f32))
    }

    /// Every parameter by name, as their moving average, for a checkpoint.
    pub fn tensors(&self) -> Result<Tensors> {
        let mut out = Tensors::new();
        for (name, _, t) in &self.ema {
            out.insert(
                name.clone(),
                (t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?),
            );
        }
        Ok(out)
    }

    /// The checkpoint's metadata for the current state.
    pub fn meta(
        &self,
        hands: Vec<String>,
        episodes: Vec<String>,
        software_version: &str,
        train_loss: f32,
        val_loss: Option<f32>,
    ) -> CheckpointMeta {
        CheckpointMeta {
            config: self.cfg.clone(),
            variant: self.variant,
            norm: self.data.norm.clone(),
            spec: ObservationSpec::current(),
            hands,
            episodes,
            software_version: software_version.into(),
            steps: self.step,
            seed: self.seed,
            train_loss,
            val_loss,
        }
    }

    pub fn net(&self) -> &Marc {
        &self.net
    }
}

/// The moving average starts at the parameters themselves.
fn ema_init(varmap: &VarMap) -> Result<Vec<(String, Var, Tensor)>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Dataset("poisoned parameters".into()))?;
    let mut v: Vec<(String, Var, Tensor)> = data
        .iter()
        .map(|(n, var)| Ok((n.clone(), var.clone(), var.as_tensor().copy()?.detach())))
        .collect::<Result<_>>()?;
    v.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(v)
}

/// Diffusion Policy's EMA schedule: decay 1 − (1 + step)^(−3/4), at most
/// 0.9999 (so the average follows the early steps and settles later).
pub fn ema_decay(step: usize) -> f64 {
    (1.0 - (1.0 + step as f64).powf(-0.75)).clamp(0.0, 0.9999)
}

/// Redraws every randomly initialised parameter from `rng` with the spread
/// candle's initialiser gave it (candle's CPU generator cannot be seeded),
/// so a seed fixes the whole run. Constant parameters (zeros, ones) stay.
fn reseed(varmap: &VarMap, rng: &mut Rng) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Dataset("poisoned parameters".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var: &Var = &data[name];
        let v = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
        let n = v.len() as f64;
        let mean = v.iter().map(|x| f64::from(*x)).sum::<f64>() / n;
        let std = (v
            .iter()
            .map(|x| (f64::from(*x) - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        if std < 1e-12 {
            continue;
        }
        let fresh: Vec<f32> = (0..v.len()).map(|_| (rng.normal() * std) as f32).collect();
        var.set(&Tensor::from_vec(
            fresh,
            var.as_tensor().dims(),
            var.as_tensor().device(),
        )?)?;
    }
    Ok(())
}

/// Loads a checkpoint's parameters into a VarMap, checking every name and
/// shape.
fn set_weights(varmap: &VarMap, ckpt: &Checkpoint) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Dataset("poisoned parameters".into()))?;
    for (name, var) in data.iter() {
        let (shape, values) = ckpt.tensors.get(name).ok_or_else(|| {
            PolicyError::Dataset(format!("the checkpoint has no parameter {name}"))
        })?;
        if shape.as_slice() != var.as_tensor().dims() {
            return Err(PolicyError::Dataset(format!(
                "{name}: shape {shape:?} in the checkpoint, {:?} in the network",
                var.as_tensor().dims()
            )));
        }
        var.set(&Tensor::from_vec(
            values.clone(),
            shape.as_slice(),
            var.as_tensor().device(),
        )?)?;
    }
    Ok(())
}

/// The names a camera's streams carry, for messages.
pub fn camera_streams(c: Camera) -> Vec<&'static str> {
    Stream::ALL
        .iter()
        .filter(|s| s.camera() == c)
        .map(|s| s.name())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::data::Image;
    use crate::policy::infer::{Observation, ObservationStep, Policy};
    use crate::policy::spec::ACTION_DIM;

    /// A demonstration whose action is a fixed function of its state, with
    /// images that carry the tick.
    fn demo(id: &str, ticks: usize, scale: f32) -> Demo {
        let mut d = Demo {
            id: id.into(),
            hand: "inspire".into(),
            ..Demo::default()
        };
        for t in 0..ticks {
            let x = t as f32 / ticks as f32;
            let mut s = [0f32; STEP_DIM];
            s[0] = x;
            s[offset::PRESENCE..].fill(1.0);
            d.states.push(s);
            let mut a = [0f32; ACTION_DIM];
            a[0] = scale * x;
            a[1] = -x;
            d.actions.push(a);
        }
        for (s_idx, s) in Stream::ALL.iter().enumerate() {
            let side = if *s == Stream::Template { 16 } else { 20 };
            for t in 0..ticks {
                let img = if s.is_depth() {
                    Image::depth_mm(side, side, vec![(t * 10) as u16; side * side]).unwrap()
                } else {
                    Image::rgb8(side, side, vec![(t * 5) as u8; side * side * 3]).unwrap()
                };
                d.frames[s_idx].push(img);
            }
            d.frame_at[s_idx] = (0..ticks as u32).collect();
        }
        d
    }

    #[test]
    fn training_lowers_the_loss_and_the_checkpoint_acts_like_the_trainer() {
        let data = PolicyDataset::new(vec![demo("a", 30, 1.0), demo("b", 30, 1.0)]).unwrap();
        let mut t = Trainer::new(
            PolicyConfig::tiny(),
            Variant::Marc,
            data,
            vec![demo("v", 20, 1.0)],
            5,
        )
        .unwrap();
        let first = t.validate().unwrap().unwrap();
        let mut last = 0.0;
        for _ in 0..400 {
            last = t.step().unwrap();
        }
        let after = t.validate().unwrap().unwrap();
        assert!(
            after < 0.5 * first,
            "validation loss {first} → {after} (last batch {last})"
        );
        // Save, load, infer: a chunk of H steps in physical units.
        let dir = std::env::temp_dir().join(format!("marc-train-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.safetensors");
        let meta = t.meta(
            vec!["inspire".into()],
            vec!["a".into(), "b".into()],
            "test",
            last,
            Some(after),
        );
        Checkpoint::save(&path, &meta, &t.tensors().unwrap()).unwrap();
        let policy = Policy::load(&path).unwrap();
        let d = demo("q", 30, 1.0);
        let step = |k: usize| ObservationStep {
            state: d.states[k],
            images: std::array::from_fn(|s| Some(d.frames[s][k].clone())),
        };
        let obs = Observation {
            steps: [step(14), step(15)],
        };
        let chunk = policy.infer(&obs, &[], 1).unwrap();
        assert_eq!(chunk.steps.len(), 8);
        // The demonstrated a[0] at tick 15 is 0.5; a trained policy is near.
        let a0: Vec<f32> = chunk.steps.iter().map(|a| a[0]).collect();
        println!("a[0] over the chunk: {a0:?}, val {first} → {after}");
        let err = (chunk.steps[0][0] - 0.5).abs();
        assert!(err < 0.2, "a[0] = {} (want ≈ 0.5)", chunk.steps[0][0]);
        // A masked camera still gives a chunk; NaN in the state does not.
        assert!(policy.infer(&obs, &[Camera::Wrist], 1).is_ok());
        let mut bad = obs.clone();
        bad.steps[1].state[3] = f32::NAN;
        assert!(policy.infer(&bad, &[], 1).is_err());
        // Resuming continues the step count with the same weights.
        let ckpt = Checkpoint::load(&path).unwrap();
        let r = Trainer::resume(
            &ckpt,
            PolicyDataset::new(vec![demo("a", 30, 1.0)]).unwrap(),
            vec![],
        )
        .unwrap();
        assert_eq!(r.step, 400);
        assert_eq!(r.tensors().unwrap(), t.tensors().unwrap());
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_same_seed_trains_the_same_network() {
        let run = || {
            let data = PolicyDataset::new(vec![demo("a", 12, 1.0)]).unwrap();
            let mut t = Trainer::new(PolicyConfig::tiny(), Variant::Marc, data, vec![], 9).unwrap();
            (0..3).map(|_| t.step().unwrap()).collect::<Vec<_>>()
        };
        let (a, b) = (run(), run());
        // Multi-threaded reductions are not bit-exact; the seed fixes the run.
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-3 * x.abs().max(1.0), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn masking_draws_whole_cameras_and_patches() {
        let mut cfg = PolicyConfig::tiny();
        cfg.camera_mask_p = 0.5;
        cfg.patch_mask_p = 0.0;
        let demos = vec![demo("a", 10, 1.0)];
        let data = PolicyDataset::new(demos.clone()).unwrap();
        let picks: Vec<(usize, usize)> = (0..64).map(|i| (0, i % 10)).collect();
        let mut rng = Rng::new(1);
        let b = make_batch(
            &cfg,
            &data.norm,
            &demos,
            &picks,
            Some(&mut rng),
            &Device::Cpu,
        )
        .unwrap();
        let m: Vec<Vec<Vec<Vec<f32>>>> =
            b.mask.to_vec3::<f32>().map(|_| vec![]).unwrap_or_else(|_| {
                let flat: Vec<f32> = b.mask.flatten_all().unwrap().to_vec1().unwrap();
                flat.chunks(2 * N_STREAMS * 2)
                    .map(|s| {
                        s.chunks(N_STREAMS * 2)
                            .map(|st| st.chunks(2).map(|k| k.to_vec()).collect())
                            .collect()
                    })
                    .collect()
            });
        let mut scene_off = 0;
        for sample in &m {
            // Both steps and all three scene streams agree.
            let off = sample[0][0][0];
            for step in sample {
                for s in [0, 1, 4] {
                    assert!(step[s].iter().all(|&v| v == off));
                }
            }
            scene_off += off as usize;
        }
        assert!(
            (16..=48).contains(&scene_off),
            "{scene_off} of 64 scene cameras masked"
        );
        // sDiT: evaluation batches mask nothing.
        let b = make_batch(&cfg, &data.norm, &demos, &picks, None, &Device::Cpu).unwrap();
        assert_eq!(b.mask.sum_all().unwrap().to_scalar::<f32>().unwrap(), 0.0);
    }
}
