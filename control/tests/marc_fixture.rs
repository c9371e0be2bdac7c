//! The Rust MARC network against the PyTorch reference
//! (`python/marc_reference.py`): the same weights and inputs from
//! `tests/fixtures/marc_small.safetensors` (made by
//! `python/make_marc_fixture.py`) give the same velocity within 1e-4.
#![cfg(feature = "policy")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use control::policy::net::Marc;
use control::policy::{PolicyConfig, Stream};

const FIXTURE: &[u8] = include_bytes!("fixtures/marc_small.safetensors");

fn fixture() -> (PolicyConfig, HashMap<String, Tensor>) {
    let (_, header) = safetensors::SafeTensors::read_metadata(FIXTURE).unwrap();
    let meta = header.metadata().clone().unwrap();
    let c: serde_json::Value = serde_json::from_str(&meta["config"]).unwrap();
    let n = |k: &str| c[k].as_u64().unwrap() as usize;
    let four = |k: &str| -> [usize; 4] {
        let v: Vec<usize> = c[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        v.try_into().unwrap()
    };
    let mut cfg = PolicyConfig::cpu();
    cfg.resize_h = n("resize_h");
    cfg.resize_w = n("resize_w");
    cfg.crop_h = n("crop_h");
    cfg.crop_w = n("crop_w");
    cfg.template_size = n("template_size");
    cfg.widths = four("widths");
    cfg.blocks = four("blocks");
    cfg.gn_groups = n("gn_groups");
    cfg.keypoints = n("keypoints");
    cfg.d_model = n("d_model");
    cfg.heads = n("heads");
    cfg.depth = n("depth");
    cfg.horizon = n("horizon");
    cfg.action_patch = n("action_patch");
    cfg.executed = cfg.horizon - 1;
    let tensors = candle_core::safetensors::load_buffer(FIXTURE, &Device::Cpu).unwrap();
    (cfg, tensors)
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

#[test]
fn rust_network_matches_the_pytorch_reference() {
    let (cfg, t) = fixture();
    let net = Marc::new(
        &cfg,
        VarBuilder::from_tensors(t.clone(), DType::F32, &Device::Cpu),
    )
    .unwrap();
    let images: [Tensor; 5] =
        std::array::from_fn(|s| t[&format!("input.images.{}", Stream::ALL[s].name())].clone());
    let state = &t["input.state"];
    let u = &t["input.u"];
    let mask = &t["input.token_mask"];
    // The visual tokens and the condition first, so a failure says where.
    let vis = net.visual_from_images(&images, mask).unwrap();
    let d_tok = max_abs_diff(&vis, &t["debug.tokens"]);
    assert!(d_tok < 1e-4, "visual tokens differ by {d_tok}");
    let cond = net.condition(state, u).unwrap();
    let d_cond = max_abs_diff(&cond, &t["debug.cond"]);
    assert!(d_cond < 1e-4, "condition differs by {d_cond}");
    let v = net
        .forward(&images, state, &t["input.a_u"], u, mask)
        .unwrap();
    let d = max_abs_diff(&v, &t["output.v"]);
    assert!(d < 1e-4, "velocity differs from PyTorch by {d}");
    println!("max |Δ| tokens {d_tok:.2e}, cond {d_cond:.2e}, velocity {d:.2e}");
}

#[test]
fn spatial_softmax_matches_on_a_map_with_more_than_one_cell() {
    let (cfg, t) = fixture();
    let net = Marc::new(
        &cfg,
        VarBuilder::from_tensors(t.clone(), DType::F32, &Device::Cpu),
    )
    .unwrap();
    let got = net
        .spatial_softmax_tokens(Stream::SceneRgb, &t["debug.ssm.features"])
        .unwrap();
    let d = max_abs_diff(&got, &t["debug.ssm.tokens"]);
    assert!(d < 1e-4, "SpatialSoftmax tokens differ by {d}");
}
