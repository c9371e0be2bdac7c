"""Writes control/tests/fixtures/marc_small.safetensors: the `tiny` MARC
network's weights (docs/policy.md names), inputs, its float32 output and
intermediates, for the Rust network to reproduce within 1e-4.

Run from the repository root:  /tmp/torch-venv/bin/python python/make_marc_fixture.py
"""

from __future__ import annotations

import json
import os
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from marc_reference import STREAM_CHANNELS, STREAMS, STATE_DIM, ACTION_DIM, TINY, Marc, spatial_softmax  # noqa: E402

OUT = "control/tests/fixtures/marc_small.safetensors"
B = 2


def randomise(model: Marc, gen: torch.Generator) -> None:
    """Every parameter ~ N(0, 0.2); norm weights (GroupNorm, vis_norm) 1 + N(0, 0.1)."""
    norm_weights = set()
    for name, mod in model.named_modules():
        if isinstance(mod, (torch.nn.GroupNorm, torch.nn.LayerNorm)):
            norm_weights.add(f"{name}.weight")
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name in norm_weights:
                p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=gen))
            else:
                p.copy_(0.2 * torch.randn(p.shape, generator=gen))


def make_inputs(cfg, gen):
    images = {}
    for s in STREAMS:
        h, w = (cfg.template_size, cfg.template_size) if s == "template" else (cfg.crop_h, cfg.crop_w)
        images[s] = torch.rand((B, 2, STREAM_CHANNELS[s], h, w), generator=gen) * 2 - 1
    state = torch.rand((B, STATE_DIM), generator=gen) * 2 - 1
    a_u = torch.randn((B, cfg.horizon, ACTION_DIM), generator=gen)
    u = torch.tensor([0.1, 0.7])
    mask = torch.zeros((B, 2, len(STREAMS), cfg.keypoints), dtype=torch.bool)
    mask[0, 0, 0, 1] = True  # sample 0, step t-1, scene_rgb, keypoint 1
    mask[0, 1, 3, 0] = True  # sample 0, step t, wrist_depth, keypoint 0
    mask[1, :, 2, :] = True  # sample 1, the whole wrist_rgb stream, both steps
    mask[1, 1, 4, 1] = True  # sample 1, step t, template, keypoint 1
    return images, state, a_u, u, mask


def main():
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    cfg = TINY
    model = Marc(cfg).float().eval()
    randomise(model, gen)
    images, state, a_u, u, mask = make_inputs(cfg, gen)

    with torch.no_grad():
        v, dbg = model(images, state, a_u, u, mask, return_debug=True)
        # The same in float64, to check the float32 output is well conditioned.
        m64 = Marc(cfg).double().eval()
        m64.load_state_dict({k: t.double() for k, t in model.state_dict().items()})
        v64 = m64({k: t.double() for k, t in images.items()}, state.double(), a_u.double(), u.double(), mask)
        # Per-stream encoder tokens (before masking / embeddings), [B, 2, K, d].
        raw = {
            s: model.encoders[s](images[s].flatten(0, 1)).reshape(B, 2, cfg.keypoints, cfg.d_model)
            for s in STREAMS
        }
        # The tiny backbone ends in 1x1 maps (16 -> 1), where the expected
        # coordinates are 0; check SpatialSoftmax on a non-square 3x4 map with
        # scene_rgb's keypoints and proj as well.
        c = cfg.widths[-1]
        ssm_in = torch.randn((B, c, 3, 4), generator=gen)
        ssm_expect = spatial_softmax(ssm_in, model.encoders["scene_rgb"].keypoints)  # [B, K, 2 + C]
        ssm_tok = model.encoders["scene_rgb"].proj(ssm_expect)  # [B, K, d]

    n_vis = 2 * len(STREAMS) * cfg.keypoints
    assert v.shape == (B, cfg.horizon, ACTION_DIM), v.shape
    assert dbg["tokens"].shape == (B, n_vis, cfg.d_model)
    assert dbg["cond"].shape == (B, cfg.d_model)
    assert torch.isfinite(v).all()
    assert v.abs().max() > 1e-2 and v.std() > 1e-2, "output trivially ~0"
    diff64 = (v.double() - v64).abs().max().item()
    assert diff64 < 1e-5, diff64
    # The mask matters: unmasking changes the output.
    with torch.no_grad():
        v_nomask = model(images, state, a_u, u, torch.zeros_like(mask))
    assert (v_nomask - v).abs().max() > 1e-4

    tensors = {k: t.detach().clone().contiguous().float() for k, t in model.state_dict().items()}
    for s in STREAMS:
        tensors[f"input.images.{s}"] = images[s]
    tensors["input.state"] = state
    tensors["input.a_u"] = a_u
    tensors["input.u"] = u
    tensors["input.token_mask"] = mask.float()
    tensors["output.v"] = v
    tensors["debug.tokens"] = dbg["tokens"]
    tensors["debug.cond"] = dbg["cond"]
    for s in STREAMS:
        tensors[f"debug.stream_tokens.{s}"] = raw[s]
    tensors["debug.ssm.features"] = ssm_in
    tensors["debug.ssm.expect"] = ssm_expect
    tensors["debug.ssm.tokens"] = ssm_tok
    tensors = {k: t.contiguous() for k, t in tensors.items()}

    meta = {
        "config": json.dumps(cfg.to_json_dict()),
        "generator": "python/make_marc_fixture.py",
        "batch": str(B),
    }
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    save_file(tensors, OUT, metadata=meta)
    size = os.path.getsize(OUT)
    n_params = sum(t.numel() for k, t in model.state_dict().items())
    print(f"wrote {OUT}: {len(tensors)} tensors, {n_params} parameters, {size} bytes")
    print(f"max |v| {v.abs().max():.4f}, std {v.std():.4f}, float32 vs float64 max diff {diff64:.2e}")
    assert size < 1_000_000


if __name__ == "__main__":
    main()
