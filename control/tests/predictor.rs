//! G_h inference against a plain f64 reference implementation, and bad
//! model files.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use control::predictor::{Group, ModelKind, ModelWriter, TorqueModel, TorquePredictor, fast_tanh};
use control::tick::{synthetic_lstm, synthetic_mlp};
use retarget::rng::Rng;
use safetensors::SafeTensors;

fn read(bytes: &[u8], name: &str) -> (Vec<usize>, Vec<f64>) {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let t = st.tensor(name).unwrap();
    let v = t
        .data()
        .chunks_exact(4)
        .map(|b| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])))
        .collect();
    (t.shape().to_vec(), v)
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Straightforward LSTM (PyTorch semantics) in f64.
fn reference_lstm(bytes: &[u8], layers: usize, hidden: usize, seq: &[Vec<f64>]) -> Vec<f64> {
    let (_, in_mean) = read(bytes, "norm.in_mean");
    let (_, in_std) = read(bytes, "norm.in_std");
    let (_, out_mean) = read(bytes, "norm.out_mean");
    let (_, out_std) = read(bytes, "norm.out_std");
    let mut xs: Vec<Vec<f64>> = seq
        .iter()
        .map(|x| {
            x.iter()
                .enumerate()
                .map(|(i, v)| (v - in_mean[i]) / in_std[i])
                .collect()
        })
        .collect();
    for l in 0..layers {
        let (s, wih) = read(bytes, &format!("lstm.{l}.weight_ih"));
        let (_, whh) = read(bytes, &format!("lstm.{l}.weight_hh"));
        let (_, bih) = read(bytes, &format!("lstm.{l}.bias_ih"));
        let (_, bhh) = read(bytes, &format!("lstm.{l}.bias_hh"));
        let n_in = s[1];
        let mut h = vec![0.0; hidden];
        let mut c = vec![0.0; hidden];
        let mut out = Vec::new();
        for x in &xs {
            let mut g = vec![0.0; 4 * hidden];
            for r in 0..4 * hidden {
                g[r] = bih[r] + bhh[r];
                for i in 0..n_in {
                    g[r] += wih[r * n_in + i] * x[i];
                }
                for i in 0..hidden {
                    g[r] += whh[r * hidden + i] * h[i];
                }
            }
            for i in 0..hidden {
                let (ig, fg, gg, og) = (
                    sigmoid(g[i]),
                    sigmoid(g[hidden + i]),
                    g[2 * hidden + i].tanh(),
                    sigmoid(g[3 * hidden + i]),
                );
                c[i] = fg * c[i] + ig * gg;
                h[i] = og * c[i].tanh();
            }
            out.push(h.clone());
        }
        xs = out;
    }
    let (s, hw) = read(bytes, "head.weight");
    let (_, hb) = read(bytes, "head.bias");
    let h = xs.last().unwrap();
    (0..s[0])
        .map(|o| {
            (hb[o] + (0..hidden).map(|i| hw[o * hidden + i] * h[i]).sum::<f64>()) * out_std[o]
                + out_mean[o]
        })
        .collect()
}

fn history(rng: &mut Rng, n: usize, dofs: usize) -> Vec<[Vec<f64>; 3]> {
    (0..n)
        .map(|_| {
            [
                (0..dofs).map(|_| rng.normal()).collect(),
                (0..dofs).map(|_| rng.normal()).collect(),
                (0..dofs).map(|_| rng.normal()).collect(),
            ]
        })
        .collect()
}

#[test]
fn lstm_matches_the_reference() {
    let mut rng = Rng::new(5);
    let bytes = synthetic_lstm(&mut rng, 25, 6, 2, 64, 2).unwrap();
    let model = TorqueModel::from_safetensors(&bytes, "lstm").unwrap();
    assert_eq!(model.kind, ModelKind::Lstm);
    // Two queries over dofs (0, 1) and (2, 3) of a 4-dof hand.
    let mut p = TorquePredictor::new(
        vec![Group::new("j1j2", model, vec![vec![0, 1], vec![2, 3]]).unwrap()],
        4,
    )
    .unwrap();
    let h = history(&mut rng, 30, 4);
    for s in &h {
        p.push(&s[0], &s[1], &s[2]).unwrap();
    }
    let mut tau = vec![0.0; 4];
    p.predict(&mut tau);
    for (qi, dofs) in [[0usize, 1], [2, 3]].iter().enumerate() {
        // The last 25 samples, features [q, q̇, τ̃] of each dof in order.
        let seq: Vec<Vec<f64>> = h[5..]
            .iter()
            .map(|s| {
                dofs.iter()
                    .flat_map(|&d| [s[0][d], s[1][d], s[2][d]])
                    .collect()
            })
            .collect();
        let want = reference_lstm(&bytes, 2, 64, &seq);
        for (o, w) in want.iter().enumerate() {
            let got = tau[dofs[o]];
            assert!(
                (got - w).abs() < 2e-3 * (1.0 + w.abs()),
                "query {qi} out {o}: {got} vs {w}"
            );
        }
    }
}

#[test]
fn mlp_matches_the_reference_and_pads_a_short_history() {
    let mut rng = Rng::new(6);
    let bytes = synthetic_mlp(&mut rng, 7, 3, 1, &[64, 32]).unwrap();
    let model = TorqueModel::from_safetensors(&bytes, "mlp").unwrap();
    assert_eq!(model.parameters(), 21 * 64 + 64 + 64 * 32 + 32 + 32 + 1);
    let mut p = TorquePredictor::new(
        vec![Group::new("non_thumb", model, vec![vec![0], vec![1]]).unwrap()],
        2,
    )
    .unwrap();
    // Only 3 samples: the oldest repeats to fill n = 7.
    let h = history(&mut rng, 3, 2);
    for s in &h {
        p.push(&s[0], &s[1], &s[2]).unwrap();
    }
    let mut tau = vec![0.0; 2];
    p.predict(&mut tau);
    let (_, in_mean) = read(&bytes, "norm.in_mean");
    let (_, out_std) = read(&bytes, "norm.out_std");
    for dof in 0..2 {
        let steps: Vec<&[Vec<f64>; 3]> = std::iter::repeat_n(&h[0], 4).chain(h.iter()).collect();
        let mut x: Vec<f64> = steps
            .iter()
            .flat_map(|s| (0..3).map(|k| s[k][dof] - in_mean[k]))
            .collect();
        for k in 0..3 {
            let (s, w) = read(&bytes, &format!("mlp.{k}.weight"));
            let (_, b) = read(&bytes, &format!("mlp.{k}.bias"));
            x = (0..s[0])
                .map(|o| {
                    let v = b[o] + (0..s[1]).map(|i| w[o * s[1] + i] * x[i]).sum::<f64>();
                    if k < 2 { v.max(0.0) } else { v }
                })
                .collect();
        }
        let want = x[0] * out_std[0];
        assert!(
            (tau[dof] - want).abs() < 1e-4 * (1.0 + want.abs()),
            "{} vs {want}",
            tau[dof]
        );
    }
}

#[test]
fn bad_files_are_clear_errors() {
    let mut rng = Rng::new(7);
    let good = synthetic_mlp(&mut rng, 7, 3, 1, &[8]).unwrap();
    assert!(TorqueModel::from_safetensors(&good, "m").is_ok());
    let e = TorqueModel::from_safetensors(&good[..good.len() / 2], "trunc.safetensors")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("trunc.safetensors") && e.contains("not a safetensors file"),
        "{e}"
    );
    // Wrong version.
    let w = ModelWriter::new(ModelKind::Mlp, 7, 3, 1)
        .meta("version", 99)
        .tensor("norm.in_mean", &[3], &[0.0; 3]);
    let e = TorqueModel::from_safetensors(&w.to_bytes().unwrap(), "v.safetensors")
        .unwrap_err()
        .to_string();
    assert!(e.contains("format version 99"), "{e}");
    // Wrong shape: the first layer takes 20 inputs, the history gives 21.
    let w = ModelWriter::new(ModelKind::Mlp, 7, 3, 1)
        .tensor("norm.in_mean", &[3], &[0.0; 3])
        .tensor("norm.in_std", &[3], &[1.0; 3])
        .tensor("norm.out_mean", &[1], &[0.0])
        .tensor("norm.out_std", &[1], &[1.0])
        .tensor("mlp.0.weight", &[1, 20], &[0.0; 20])
        .tensor("mlp.0.bias", &[1], &[0.0]);
    let e = TorqueModel::from_safetensors(&w.to_bytes().unwrap(), "shape.safetensors")
        .unwrap_err()
        .to_string();
    assert!(e.contains("takes 20 inputs, expected 21"), "{e}");
    // A model of the wrong width for its group.
    let model = TorqueModel::from_safetensors(&good, "m").unwrap();
    let e = Group::new("thumb", model, vec![vec![0, 1]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs a model with 6 features"), "{e}");
}

#[test]
fn fast_activations_are_close() {
    let mut x = -8.0f32;
    while x < 8.0 {
        assert!((fast_tanh(x) - x.tanh()).abs() < 2e-4, "{x}");
        x += 0.01;
    }
}
