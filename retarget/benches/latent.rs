//! Encode + decode of the shipped hand-pose latent per frame, one core.
//! Issue 4 target: ≤ 20 µs per frame. (For comparison the DEPENDENCIES note
//! measured a candle forward of a similar AE at ~13 µs; inference here is
//! plain Rust.)

#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use retarget::keypoints::N_KEYPOINTS;
use retarget::latent::LatentModel;
use retarget::motion::{MotionConfig, MotionGenerator};
use std::hint::black_box;

fn encode_decode(c: &mut Criterion) {
    let mut ae = LatentModel::default_model().unwrap();
    let mut g = MotionGenerator::new(MotionConfig {
        seed: 9,
        ..Default::default()
    });
    let frames: Vec<_> = (0..1000).map(|_| g.next_frame()).collect();
    let mut out = [Vector3::zeros(); N_KEYPOINTS];
    let mut i = 0;
    c.bench_function("latent15/encode+decode", |b| {
        b.iter(|| {
            ae.reconstruct(black_box(&frames[i % frames.len()]), &mut out)
                .unwrap();
            i += 1;
            black_box(out[8])
        })
    });
}

criterion_group!(benches, encode_decode);
criterion_main!(benches);
