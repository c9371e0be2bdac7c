//! A trained policy answering observations with action chunks. Runs on the
//! rollout's inference thread, never on the control tick. Each observation
//! step's image features are computed once ([`Policy::encode_step`]), so a
//! rollout that encodes every tick's step as it arrives pays for one step's
//! streams per chunk, not two.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use retarget::rng::Rng;

use super::checkpoint::{Checkpoint, CheckpointMeta};
use super::config::PolicyConfig;
use super::data::{Image, stream_frame};
use super::error::{PolicyError, Result};
use super::flow;
use super::net::Marc;
use super::sampler::{self, FastDit};
use super::spec::{ACTION_DIM, Camera, N_STREAMS, OBS_STEPS, STEP_DIM, Stream};
use super::train::{input_size, normalized_state};

/// One observation step as the rollout gathers it: the 74 state values (see
/// [`super::spec::StateInput::to_vector`]) and the latest image of each
/// stream, None where a camera gave none.
#[derive(Clone, Debug)]
pub struct ObservationStep {
    pub state: [f32; STEP_DIM],
    pub images: [Option<Image>; N_STREAMS],
}

/// Two observation steps, t − 1 then t.
#[derive(Clone, Debug)]
pub struct Observation {
    pub steps: [ObservationStep; OBS_STEPS],
}

/// One observation step after its image encoders.
#[derive(Clone, Debug)]
pub struct EncodedStep {
    /// Per stream `[1, K, d]`; zeros where the stream is masked.
    tokens: Vec<Tensor>,
    masked: [bool; N_STREAMS],
    state: [f32; STEP_DIM],
}

impl EncodedStep {
    /// Streams replaced by their mask embedding (missing or masked camera).
    pub fn masked(&self) -> [bool; N_STREAMS] {
        self.masked
    }
}

/// An action chunk in physical units: H steps of (ψ, end-effector target).
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    pub steps: Vec<[f32; ACTION_DIM]>,
}

/// A loaded policy.
#[derive(Debug)]
pub struct Policy {
    net: Marc,
    /// The DiT's weights for the plain-Rust sampler.
    dit: FastDit,
    meta: CheckpointMeta,
    device: Device,
}

impl Policy {
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_checkpoint(Checkpoint::load(path)?, path)
    }

    pub fn from_checkpoint(ckpt: Checkpoint, path: &Path) -> Result<Self> {
        let device = Device::Cpu;
        let mut tensors = HashMap::new();
        for (name, (shape, values)) in ckpt.tensors {
            tensors.insert(name, Tensor::from_vec(values, shape.as_slice(), &device)?);
        }
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &device);
        let net = Marc::new(&ckpt.meta.config, vb).map_err(|e| PolicyError::Checkpoint {
            path: path.into(),
            reason: format!("its parameters do not build the network its config describes: {e}"),
        })?;
        let dit = FastDit::new(&net)?;
        Ok(Self {
            net,
            dit,
            meta: ckpt.meta,
            device,
        })
    }

    pub fn meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.meta.config
    }

    pub fn net(&self) -> &Marc {
        &self.net
    }

    /// Encodes one observation step's images; the streams of a camera in
    /// `cameras_off` (a failed or deliberately masked camera) and streams with
    /// no image use the mask embedding, as in training.
    pub fn encode_step(
        &self,
        step: &ObservationStep,
        cameras_off: &[Camera],
    ) -> Result<EncodedStep> {
        if let Some(i) = step.state.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::Observation(format!(
                "state value {i} is {}",
                step.state[i]
            )));
        }
        let cfg = &self.meta.config;
        let mut tokens = Vec::with_capacity(N_STREAMS);
        let mut masked = [false; N_STREAMS];
        for (s_idx, s) in Stream::ALL.iter().enumerate() {
            let off = cameras_off.contains(&s.camera());
            let image = step.images[s_idx].as_ref().filter(|_| !off);
            match image {
                Some(img) => {
                    if img.is_depth() != s.is_depth() {
                        return Err(PolicyError::Observation(format!(
                            "stream {} got a {} image",
                            s.name(),
                            if img.is_depth() { "depth" } else { "colour" }
                        )));
                    }
                    let (h, w) = input_size(cfg, *s);
                    let resized = stream_frame(cfg, *s, img);
                    let (rw, rh) = (resized.width, resized.height);
                    let mut input = vec![0f32; s.channels() * h * w];
                    resized.write_input(
                        (rw - w) / 2,
                        (rh - h) / 2,
                        w,
                        h,
                        cfg.depth_max_m,
                        &mut input,
                    );
                    let x = Tensor::from_vec(input, (1, s.channels(), h, w), &self.device)?;
                    tokens.push(self.net.encode(*s, &x)?);
                }
                None => {
                    masked[s_idx] = true;
                    tokens.push(Tensor::zeros(
                        (1, cfg.keypoints, cfg.d_model),
                        DType::F32,
                        &self.device,
                    )?);
                }
            }
        }
        Ok(EncodedStep {
            tokens,
            masked,
            state: step.state,
        })
    }

    /// The action chunk for steps (t − 1, t), from noise drawn with `seed`.
    pub fn chunk(&self, prev: &EncodedStep, now: &EncodedStep, seed: u64) -> Result<Chunk> {
        let cfg = &self.meta.config;
        let k = cfg.keypoints;
        let mut mask = vec![0f32; OBS_STEPS * N_STREAMS * k];
        let mut state = vec![0f32; OBS_STEPS * STEP_DIM];
        for (j, step) in [prev, now].iter().enumerate() {
            for s in 0..N_STREAMS {
                if step.masked[s] {
                    let m0 = (j * N_STREAMS + s) * k;
                    mask[m0..m0 + k].fill(1.0);
                }
            }
            normalized_state(
                cfg,
                &self.meta.norm,
                &step.state,
                &mut state[j * STEP_DIM..(j + 1) * STEP_DIM],
            );
        }
        let mask = Tensor::from_vec(mask, (1, OBS_STEPS, N_STREAMS, k), &self.device)?;
        let state = Tensor::from_vec(state, (1, OBS_STEPS * STEP_DIM), &self.device)?;
        let raw = vec![prev.tokens.clone(), now.tokens.clone()];
        let vis = self.net.visual_tokens(&raw, &mask)?;
        let mut rng = Rng::new(seed);
        let noise = flow::noise(&mut rng, &[1, cfg.horizon, ACTION_DIM], &self.device)?;
        let a = sampler::sample_chunk(&self.net, &self.dit, &vis, &state, &noise)?;
        let a: Vec<Vec<f32>> = a.squeeze(0)?.to_vec2()?;
        let mut steps = Vec::with_capacity(a.len());
        for row in a {
            let mut out = [0f32; ACTION_DIM];
            self.meta.norm.action.denormalize(&row, &mut out);
            steps.push(out);
        }
        Ok(Chunk { steps })
    }

    /// Both steps encoded and the chunk sampled.
    pub fn infer(&self, obs: &Observation, cameras_off: &[Camera], seed: u64) -> Result<Chunk> {
        let prev = self.encode_step(&obs.steps[0], cameras_off)?;
        let now = self.encode_step(&obs.steps[1], cameras_off)?;
        self.chunk(&prev, &now, seed)
    }
}
