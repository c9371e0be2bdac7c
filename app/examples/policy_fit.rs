//! How well a policy reproduces a recorded demonstration offline: its chunk
//! on the episode's own observations (ticks 1, 30, 60, 80; two noise seeds)
//! against the episode's actions, as the end-effector target error and the
//! ψ error at horizon steps 0–80. Separates fitting (large errors here) from
//! rollout problems (small errors here, failures in `dexstudio rollout`).
//!
//! `cargo run -p dexstudio --example policy_fit -- P.safetensors EPISODE.mcap`

use std::path::PathBuf;

use anyhow::{Context, Result};
use control::policy::data::NO_FRAME;
use control::policy::{Observation, ObservationStep, Policy};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(policy), Some(episode)) = (args.get(1), args.get(2)) else {
        anyhow::bail!("usage: policy_fit P.safetensors EPISODE.mcap");
    };
    let policy = Policy::load(&PathBuf::from(policy)).context("loading the policy")?;
    let loaded = dexstudio::policy::dataset::load_demos(
        &[PathBuf::from(episode)],
        policy.config(),
        &mut |_, _| {},
    )?;
    let d = loaded
        .demos
        .first()
        .context("the episode is not a demonstration")?;
    println!("{}: {} ticks", d.id, d.len());
    for t in [1usize, 30, 60, 80].into_iter().filter(|t| *t < d.len()) {
        let step = |k: usize| ObservationStep {
            state: d.states[k],
            images: std::array::from_fn(|s| {
                let f = d.frame_at[s][k];
                (f != NO_FRAME).then(|| d.frames[s][f as usize].clone())
            }),
        };
        for seed in [1u64, 2] {
            let c = policy.infer(
                &Observation {
                    steps: [step(t - 1), step(t)],
                },
                &[],
                seed,
            )?;
            let mut line = format!("tick {t:3} seed {seed}:");
            for h in [0usize, 10, 20, 40, 60, 80] {
                let a = &d.actions[(t + h).min(d.len() - 1)];
                let p = &c.steps[h];
                let dpsi = (0..15).map(|i| (a[i] - p[i]).powi(2)).sum::<f32>().sqrt();
                let dpos_mm = 1000.0 * (15..18).map(|i| (a[i] - p[i]).powi(2)).sum::<f32>().sqrt();
                line += &format!(" h{h} |Δψ| {dpsi:.2} |Δx| {dpos_mm:.0} mm;");
            }
            println!("{line}");
            if std::env::var_os("POLICY_FIT_RAW").is_some() {
                for h in [0usize, 20, 40] {
                    let a = &d.actions[(t + h).min(d.len() - 1)];
                    let p = &c.steps[h];
                    println!(
                        "  h{h} demo x {:+.3} {:+.3} {:+.3} ψ0..3 {:+.2} {:+.2} {:+.2} | policy x {:+.3} {:+.3} {:+.3} ψ0..3 {:+.2} {:+.2} {:+.2}",
                        a[15],
                        a[16],
                        a[17],
                        a[0],
                        a[1],
                        a[2],
                        p[15],
                        p[16],
                        p[17],
                        p[0],
                        p[1],
                        p[2]
                    );
                }
            }
        }
    }
    // Timing-free: where the chunk from tick 1 bottoms out (its lowest
    // end-effector target, the grasp) against where the demonstration does.
    // The scripted operator varies every segment's duration by ±20 %, so a
    // sample can be a right trajectory at another pace; its grasp point
    // cannot be elsewhere.
    let lowest = |steps: &[[f32; control::policy::ACTION_DIM]]| {
        steps
            .iter()
            .min_by(|a, b| a[17].total_cmp(&b[17]))
            .map(|a| [a[15], a[16], a[17]])
            .unwrap_or_default()
    };
    let demo_low = lowest(&d.actions);
    let step = |k: usize| ObservationStep {
        state: d.states[k],
        images: std::array::from_fn(|s| {
            let f = d.frame_at[s][k];
            (f != NO_FRAME).then(|| d.frames[s][f as usize].clone())
        }),
    };
    for seed in 1u64..=4 {
        let c = policy.infer(
            &Observation {
                steps: [step(0), step(1)],
            },
            &[],
            seed,
        )?;
        let p = lowest(&c.steps);
        let dxy = ((p[0] - demo_low[0]).powi(2) + (p[1] - demo_low[1]).powi(2)).sqrt();
        println!(
            "grasp point seed {seed}: |Δxy| {:.0} mm, Δz {:+.0} mm (demo at {:+.3} {:+.3} {:+.3})",
            1000.0 * dxy,
            1000.0 * (p[2] - demo_low[2]),
            demo_low[0],
            demo_low[1],
            demo_low[2]
        );
    }
    Ok(())
}
