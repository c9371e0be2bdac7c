//! One AdamW step of the Table S3 Wuji LSTM (h 64, two layers, n = 25,
//! 3 features → 1, batches of 64 and 256, supervised after every step of the second
//! half) through the hand-fused trainer and through candle (the reference
//! it replaced). Steps per second bound how well a budget-bound LSTM trains.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use control::calibration::train::{LstmStepBench, ModelSpec};
use criterion::{Criterion, criterion_group, criterion_main};

fn steps(c: &mut Criterion) {
    let spec = ModelSpec::lstm(25, 64, 2);
    for (name, batch, candle) in [
        ("fused", 64, false),
        ("fused", 256, false),
        ("candle", 256, true),
    ] {
        let mut bench = LstmStepBench::new(&spec, 3, 1, batch, candle).unwrap();
        c.bench_function(&format!("lstm_step_b{batch}/{name}"), |b| {
            b.iter(|| bench.step().unwrap())
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = steps
}
criterion_main!(benches);
