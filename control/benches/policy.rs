//! MARC's speed: one action chunk (both observation steps through every
//! stream's encoder, then 16 Euler steps of the DiT) for the `paper` and
//! `cpu` configs, and the same with the previous step's features reused
//! (what a rollout pays per chunk); the DiT's Euler steps alone in candle
//! and in the plain-Rust sampler inference runs; one `cpu`-config training step (its
//! batch of 16, forward, backward, AdamW, the weights' moving average).
//! Untrained weights: the cost does not depend on them.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use candle_core::Tensor;
use control::policy::checkpoint::Checkpoint;
use control::policy::flow;
use control::policy::sampler::{self, FastDit};
use control::policy::spec::{ACTION_DIM, N_STREAMS, OBS_STEPS, STEP_DIM};
use control::policy::train::Trainer;
use control::policy::{
    Demo, Observation, ObservationStep, Policy, PolicyConfig, PolicyDataset, Variant,
};
use criterion::{Criterion, criterion_group, criterion_main};

fn setup(cfg: &PolicyConfig) -> (Trainer, Demo) {
    let demo = Demo::synthetic(cfg, "bench", 8, 1);
    let data = PolicyDataset::new(vec![demo.clone()]).unwrap();
    (
        Trainer::new(cfg.clone(), Variant::Marc, data, vec![], 0).unwrap(),
        demo,
    )
}

fn policy(trainer: &Trainer) -> Policy {
    let meta = trainer.meta(vec!["inspire".into()], vec![], "bench", 0.0, None);
    let ckpt = Checkpoint {
        meta,
        tensors: trainer.tensors().unwrap(),
    };
    Policy::from_checkpoint(ckpt, Path::new("bench")).unwrap()
}

fn obs(demo: &Demo) -> Observation {
    let step = |t: usize| ObservationStep {
        state: demo.states[t],
        images: std::array::from_fn(|s| Some(demo.frames[s][t].clone())),
    };
    Observation {
        steps: [step(3), step(4)],
    }
}

fn chunks(c: &mut Criterion) {
    for (name, cfg) in [
        ("paper", PolicyConfig::paper()),
        ("cpu", PolicyConfig::cpu()),
    ] {
        let (trainer, demo) = setup(&cfg);
        let p = policy(&trainer);
        let o = obs(&demo);
        c.bench_function(&format!("chunk/{name}/both_steps"), |b| {
            b.iter(|| p.infer(&o, &[], 1).unwrap())
        });
        // The DiT's 16 Euler steps alone, candle against the plain-Rust
        // sampler inference runs, on the same inputs.
        let net = p.net();
        let dev = candle_core::Device::Cpu;
        let n = OBS_STEPS * N_STREAMS * cfg.keypoints;
        let vis = Tensor::randn(0f32, 1.0, (1, n, cfg.d_model), &dev).unwrap();
        let state = Tensor::randn(0f32, 1.0, (1, OBS_STEPS * STEP_DIM), &dev).unwrap();
        let noise = Tensor::randn(0f32, 1.0, (1, cfg.horizon, ACTION_DIM), &dev).unwrap();
        c.bench_function(&format!("sampler/{name}/candle"), |b| {
            b.iter(|| flow::sample_chunk(net, &vis, &state, &noise).unwrap())
        });
        let dit = FastDit::new(net).unwrap();
        c.bench_function(&format!("sampler/{name}/plain"), |b| {
            b.iter(|| sampler::sample_chunk(net, &dit, &vis, &state, &noise).unwrap())
        });
        let prev = p.encode_step(&o.steps[0], &[]).unwrap();
        c.bench_function(&format!("chunk/{name}/reuse_previous_step"), |b| {
            b.iter(|| {
                let now = p.encode_step(&o.steps[1], &[]).unwrap();
                p.chunk(&prev, &now, 1).unwrap()
            })
        });
    }
}

fn train_step(c: &mut Criterion) {
    let cfg = PolicyConfig::cpu();
    let (mut trainer, _) = setup(&cfg);
    c.bench_function(&format!("train_step/cpu_b{}", cfg.batch), |b| {
        b.iter(|| trainer.step().unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = chunks, train_step
}
criterion_main!(benches);
