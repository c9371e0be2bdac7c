//! One full contact + control tick (G_h → τ → f, γ → compliant controller)
//! on one core. Issue 5 targets: `wuji` (20 dofs, 2-layer LSTM h64 n=25 for
//! every motor group: 5 j1+j2 pair queries and 10 pooled j3/j4 queries)
//! ≤ 1 ms; `inspire` (MLP n=7: 5 non-thumb queries and a thumb pair) ≤ 50 µs.
//! Weights are seeded random in the Table S3 shapes (cost does not depend
//! on their values). `predict_only` isolates G_h; `shipped_predict` is the
//! shipped calibration bundle (what a session runs: for Wuji the Table S3
//! LSTMs, which validated better than the MLPs trained beside them);
//! `shipped_predict_100hz` the same in a 100 Hz loop (the 20 Hz history read
//! back at its own spacing, interpolated).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use control::params::ControlParams;
use control::tick::{ContactTick, synthetic_predictor};
use criterion::{Criterion, criterion_group, criterion_main};
use retarget::bundled;
use std::hint::black_box;

fn ticks(c: &mut Criterion) {
    for name in ["wuji", "inspire"] {
        let hand = bundled::find(name).unwrap().load().unwrap();
        let mut predictor = synthetic_predictor(&hand, 1).unwrap();
        let mut t = ContactTick::new(
            hand.clone(),
            ControlParams::for_family(retarget::HandFamily::from_hand_name(name)).unwrap(),
            synthetic_predictor(&hand, 1).unwrap(),
        )
        .unwrap();
        let q = hand.model.mid_configuration();
        let qd = vec![0.05; q.len()];
        let proxy = vec![0.08; q.len()];
        for _ in 0..30 {
            t.step(&q, &qd, &proxy, &q, 0.05).unwrap();
            predictor.push(&q, &qd, &proxy).unwrap();
        }
        c.bench_function(&format!("{name}/full_tick"), |b| {
            b.iter(|| black_box(t.step(black_box(&q), &qd, &proxy, &q, 0.05).unwrap()[0]))
        });
        let mut tau = vec![0.0; q.len()];
        c.bench_function(&format!("{name}/predict_only"), |b| {
            b.iter(|| {
                predictor.predict(&mut tau);
                black_box(tau[0])
            })
        });
        let (mut shipped, _) = control::calibration::shipped_predictor(&hand)
            .unwrap()
            .unwrap();
        for _ in 0..30 {
            shipped.push(&q, &qd, &proxy).unwrap();
        }
        c.bench_function(&format!("{name}/shipped_predict"), |b| {
            b.iter(|| {
                shipped.predict(&mut tau);
                black_box(tau[0])
            })
        });
        // The shipped bundle in a 100 Hz loop: its 20 Hz history read every
        // fifth tick back (what a session at 100 Hz runs each tick).
        shipped.set_sample_rates(100.0, 20.0).unwrap();
        for _ in 0..150 {
            shipped.push(&q, &qd, &proxy).unwrap();
        }
        c.bench_function(&format!("{name}/shipped_predict_100hz"), |b| {
            b.iter(|| {
                shipped.predict(&mut tau);
                black_box(tau[0])
            })
        });
    }
}

criterion_group!(benches, ticks);
criterion_main!(benches);
