//! Where a policy's conditioning comes from: the flow-matching loss on
//! recorded episodes (centre crops, no masks, fixed noise and flow times)
//! with the true inputs, with the state rolled across the batch (another
//! tick's state), with every camera replaced by its mask embedding, and with
//! both — split into ψ, end-effector position and rotation. A policy that
//! uses an input loses when it is taken away.
//!
//! `cargo run --release -p dexstudio --example policy_probe -- P.safetensors EPISODE.mcap…`

use std::path::PathBuf;

use anyhow::{Context, Result};
use candle_core::Tensor;
use control::policy::train::{Batch, make_batch};
use control::policy::{Policy, flow};
use retarget::rng::Rng;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let policy = args
        .get(1)
        .context("usage: policy_probe P.safetensors EPISODE.mcap…")?;
    let episodes: Vec<PathBuf> = args[2..].iter().map(PathBuf::from).collect();
    let policy = Policy::load(&PathBuf::from(policy)).context("loading the policy")?;
    let cfg = policy.config().clone();
    let loaded = dexstudio::policy::dataset::load_demos(&episodes, &cfg, &mut |_, _| {})?;
    let demos = loaded.demos;
    anyhow::ensure!(!demos.is_empty(), "no demonstrations");
    let mut rng = Rng::new(7);
    // Every 5th tick of every episode.
    let picks: Vec<(usize, usize)> = demos
        .iter()
        .enumerate()
        .flat_map(|(i, d)| (1..d.len()).step_by(5).map(move |t| (i, t)))
        .collect();
    let dev = candle_core::Device::Cpu;
    let mut sums = [[0f64; 3]; 4];
    let mut n = 0usize;
    for chunk in picks.chunks(16) {
        let batch = make_batch(&cfg, &policy.meta().norm, &demos, chunk, None, &dev)?;
        let b = chunk.len();
        let (h, a) = (cfg.horizon, control::policy::ACTION_DIM);
        let a0 = flow::noise(&mut rng, &[b, h, a], &dev)?;
        let u: Vec<f32> = (0..b).map(|_| flow::sample_u(&mut rng)).collect();
        let u = Tensor::from_vec(u, b, &dev)?;
        let (a_u, target) = flow::interpolate(&a0, &batch.actions, &u)?;
        let rolled = Tensor::cat(
            &[
                batch.state.narrow(0, 1, b - 1)?,
                batch.state.narrow(0, 0, 1)?,
            ],
            0,
        )?;
        let masked = batch.mask.ones_like()?;
        for (k, (state, mask)) in [
            (&batch.state, &batch.mask),
            (&rolled, &batch.mask),
            (&batch.state, &masked),
            (&rolled, &masked),
        ]
        .into_iter()
        .enumerate()
        {
            let probe = Batch {
                images: batch.images.clone(),
                state: state.clone(),
                actions: batch.actions.clone(),
                mask: mask.clone(),
            };
            let v = policy
                .net()
                .forward(&probe.images, &probe.state, &a_u, &u, &probe.mask)?;
            let e = (v - &target)?.sqr()?.mean(0)?.mean(0)?; // [24]
            let e: Vec<f32> = e.to_vec1()?;
            let part = |r: std::ops::Range<usize>| {
                f64::from(e[r.clone()].iter().sum::<f32>()) / r.len() as f64
            };
            sums[k][0] += part(0..15) * b as f64;
            sums[k][1] += part(15..18) * b as f64;
            sums[k][2] += part(18..24) * b as f64;
        }
        n += b;
    }
    println!("{} samples from {} episodes", n, demos.len());
    println!(
        "{:<28} {:>8} {:>8} {:>8}",
        "inputs", "ψ", "EE pos", "EE rot"
    );
    for (k, name) in ["true", "state from another tick", "cameras masked", "both"]
        .iter()
        .enumerate()
    {
        println!(
            "{name:<28} {:>8.4} {:>8.4} {:>8.4}",
            sums[k][0] / n as f64,
            sums[k][1] / n as f64,
            sums[k][2] / n as f64
        );
    }
    Ok(())
}
