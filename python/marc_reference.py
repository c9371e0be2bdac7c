"""PyTorch reference of the MARC policy network (docs/policy.md).

`Marc(cfg).state_dict()` has exactly the parameter names of docs/policy.md,
which are the safetensors keys the Rust (candle) network in
`control::policy::net` reads. Linear weights are [out, in] as torch stores
them; every Linear has a bias; convolutions have no bias except `keypoints`.

Inputs of `Marc.forward(images, state, a_u, u, token_mask)`:
  images      dict stream -> [B, 2, c, h, w] (obs step 0 = t-1, 1 = t),
              c = 3 for rgb and template, 1 for depth, already normalised
  state       [B, 148] (both steps, normalised to [-1, 1])
  a_u         [B, H, 24] the noisy action chunk
  u           [B] the flow time (0 = noise)
  token_mask  bool [B, 2, S, K]; True = the token is replaced by mask_token[s]
Output: the velocity v [B, H, 24].
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F

STREAMS = ["scene_rgb", "scene_depth", "wrist_rgb", "wrist_depth", "template"]
STREAM_CHANNELS = {"scene_rgb": 3, "scene_depth": 1, "wrist_rgb": 3, "wrist_depth": 1, "template": 3}
OBS_STEPS = 2
STATE_DIM = 148  # (69 + 5 presence flags) x 2 observation steps
ACTION_DIM = 24  # psi 15 + end-effector pose target 9
TIME_DIM = 256


@dataclass
class MarcConfig:
    """The network's shape; the field names are those of the fixture's
    `config` metadata (JSON)."""

    resize_h: int
    resize_w: int
    crop_h: int
    crop_w: int
    template_size: int
    widths: list = field(default_factory=lambda: [64, 128, 256, 512])
    blocks: list = field(default_factory=lambda: [2, 2, 2, 2])
    gn_groups: int = 32
    keypoints: int = 32
    d_model: int = 256
    heads: int = 8
    depth: int = 6
    horizon: int = 150
    action_patch: int = 1

    def to_json_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TrainConfig:
    """Training / inference settings of the table in docs/policy.md (not
    part of the network)."""

    executed: int
    batch: int
    lr: float
    steps: int
    euler_steps: int = 16
    patch_mask_p: float = 0.1
    camera_mask_p: float = 0.05


PAPER = MarcConfig(
    resize_h=240, resize_w=320, crop_h=216, crop_w=288, template_size=96,
    widths=[64, 128, 256, 512], blocks=[2, 2, 2, 2], gn_groups=32, keypoints=32,
    d_model=256, heads=8, depth=6, horizon=150, action_patch=1,
)
PAPER_TRAIN = TrainConfig(executed=149, batch=64, lr=1.4e-4, steps=60_000)

CPU = MarcConfig(
    resize_h=48, resize_w=48, crop_h=44, crop_w=44, template_size=24,
    widths=[16, 32, 64, 128], blocks=[2, 2, 0, 0], gn_groups=8, keypoints=8,
    d_model=128, heads=4, depth=4, horizon=150, action_patch=5,
)
CPU_TRAIN = TrainConfig(executed=149, batch=16, lr=3e-4, steps=2_000)

# The fixture's network (resize is not used by the network: images arrive cropped).
TINY = MarcConfig(
    resize_h=20, resize_w=20, crop_h=16, crop_w=16, template_size=16,
    widths=[4, 8, 8, 8], blocks=[1, 1, 1, 1], gn_groups=2, keypoints=2,
    d_model=16, heads=2, depth=2, horizon=10, action_patch=2,
)

CONFIGS = {"paper": PAPER, "cpu": CPU, "tiny": TINY}


def gn(c: int, groups: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(groups, c), c, eps=1e-5, affine=True)


class BasicBlock(nn.Module):
    """torchvision's BasicBlock with GroupNorm in place of BatchNorm."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.bn1 = gn(c_out, groups)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, stride=1, padding=1, bias=False)
        self.bn2 = gn(c_out, groups)
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), gn(c_out, groups)
            )
        else:
            self.downsample = None

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + identity)


def spatial_softmax(features: torch.Tensor, keypoints: nn.Conv2d) -> torch.Tensor:
    """features [N, C, H', W'] -> [N, K, 2 + C]: per heat map k, the expected
    x, y (cell centres, linspace(-1, 1); 0 when that side is 1 cell) and the
    expected feature vector. Cells are flattened row-major (h, then w)."""
    n, c, h, w = features.shape
    logits = keypoints(features).flatten(2)  # [N, K, H'W']
    attn = torch.softmax(logits, dim=-1)
    dt, dev = features.dtype, features.device
    xs = torch.linspace(-1.0, 1.0, w, dtype=dt, device=dev) if w > 1 else torch.zeros(1, dtype=dt, device=dev)
    ys = torch.linspace(-1.0, 1.0, h, dtype=dt, device=dev) if h > 1 else torch.zeros(1, dtype=dt, device=dev)
    grid_x = xs.view(1, w).expand(h, w).reshape(-1)  # x varies along width
    grid_y = ys.view(h, 1).expand(h, w).reshape(-1)  # y varies along height
    ex = (attn * grid_x).sum(-1, keepdim=True)  # [N, K, 1]
    ey = (attn * grid_y).sum(-1, keepdim=True)
    ef = torch.einsum("nkp,ncp->nkc", attn, features.flatten(2))  # [N, K, C]
    return torch.cat([ex, ey, ef], dim=-1)


class Encoder(nn.Module):
    """ResNet-18-style backbone with GroupNorm + SpatialSoftmax -> K tokens."""

    def __init__(self, c_in: int, cfg: MarcConfig):
        super().__init__()
        w, g = cfg.widths, cfg.gn_groups
        self.conv1 = nn.Conv2d(c_in, w[0], 7, stride=2, padding=3, bias=False)
        self.bn1 = gn(w[0], g)
        c = w[0]
        for li in range(4):
            blocks = []
            for b in range(cfg.blocks[li]):
                stride = 2 if (b == 0 and li > 0) else 1
                blocks.append(BasicBlock(c, w[li], stride, g))
                c = w[li]
            setattr(self, f"layer{li + 1}", nn.Sequential(*blocks))
        self.keypoints = nn.Conv2d(c, cfg.keypoints, 1, bias=True)
        self.proj = nn.Linear(c + 2, cfg.d_model)

    def backbone(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.max_pool2d(x, kernel_size=3, stride=2, padding=1)
        for li in range(4):
            x = getattr(self, f"layer{li + 1}")(x)
        return x

    def forward(self, x):
        """x [N, c, h, w] -> tokens [N, K, d]."""
        return self.proj(spatial_softmax(self.backbone(x), self.keypoints))


def layer_norm(x, eps=1e-6):
    return F.layer_norm(x, (x.shape[-1],), eps=eps)


def modulate(x, shift, scale):
    """LN(x) (no affine, eps 1e-6) * (1 + scale) + shift; shift/scale [B, d]."""
    return layer_norm(x) * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


def mha(q, k, v, heads):
    """q [B, N, d], k/v [B, M, d]; heads are contiguous d/heads slices."""
    b, n, d = q.shape
    m = k.shape[1]
    hd = d // heads
    q = q.reshape(b, n, heads, hd).transpose(1, 2)  # [B, h, N, hd]
    k = k.reshape(b, m, heads, hd).transpose(1, 2)
    v = v.reshape(b, m, heads, hd).transpose(1, 2)
    att = torch.softmax(q @ k.transpose(-2, -1) / math.sqrt(hd), dim=-1)
    return (att @ v).transpose(1, 2).reshape(b, n, d)


class SelfAttn(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)

    def forward(self, x):
        q, k, v = self.qkv(x).chunk(3, dim=-1)  # [q | k | v]
        return self.proj(mha(q, k, v, self.heads))


class CrossAttn(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.proj = nn.Linear(d, d)

    def forward(self, x, vis):
        k, v = self.kv(vis).chunk(2, dim=-1)  # [k | v]
        return self.proj(mha(self.q(x), k, v, self.heads))


class Mlp(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.fc1 = nn.Linear(d, 4 * d)
        self.fc2 = nn.Linear(4 * d, d)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x), approximate="tanh"))


class DitBlock(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.adaln = nn.Linear(d, 9 * d)
        self.attn = SelfAttn(d, heads)
        self.cross = CrossAttn(d, heads)
        self.mlp = Mlp(d)

    def forward(self, x, cond, vis):
        (sh1, sc1, g1, sh2, sc2, g2, sh3, sc3, g3) = self.adaln(F.silu(cond)).chunk(9, dim=-1)
        x = x + g1.unsqueeze(1) * self.attn(modulate(x, sh1, sc1))
        x = x + g2.unsqueeze(1) * self.cross(modulate(x, sh2, sc2), vis)
        x = x + g3.unsqueeze(1) * self.mlp(modulate(x, sh3, sc3))
        return x


class FinalLayer(nn.Module):
    def __init__(self, d, out):
        super().__init__()
        self.adaln = nn.Linear(d, 2 * d)
        self.linear = nn.Linear(d, out)

    def forward(self, x, cond):
        shift, scale = self.adaln(F.silu(cond)).chunk(2, dim=-1)
        return self.linear(modulate(x, shift, scale))


def timestep_embedding(u: torch.Tensor) -> torch.Tensor:
    """u [B] -> [B, 256]: [cos(1000u f_j) j<128, sin(1000u f_j) j<128],
    f_j = 10000^(-j/128).

    Computed in float64 and then cast to u's dtype: in float32 the argument
    (up to 1000) carries ~6e-5 of rounding that differs with the order of
    the products, which is most of the 1e-4 budget of the fixture. The Rust
    side computes this host-side in f64 too."""
    half = TIME_DIM // 2
    u64 = u.detach().to(torch.float64)
    j = torch.arange(half, dtype=torch.float64, device=u.device)
    freqs = torch.pow(torch.tensor(10000.0, dtype=torch.float64, device=u.device), -j / half)
    args = (1000.0 * u64).unsqueeze(-1) * freqs.unsqueeze(0)
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1).to(u.dtype)


class Marc(nn.Module):
    def __init__(self, cfg: MarcConfig):
        super().__init__()
        assert cfg.horizon % cfg.action_patch == 0
        assert cfg.d_model % cfg.heads == 0
        self.cfg = cfg
        d, s, k = cfg.d_model, len(STREAMS), cfg.keypoints
        self.encoders = nn.ModuleDict({name: Encoder(STREAM_CHANNELS[name], cfg) for name in STREAMS})
        self.mask_token = nn.Parameter(torch.zeros(s, d))
        self.stream_embed = nn.Parameter(torch.zeros(s, d))
        self.obs_embed = nn.Parameter(torch.zeros(OBS_STEPS, d))
        self.vis_norm = nn.LayerNorm(d, eps=1e-6)
        self.state_mlp = nn.Sequential(nn.Linear(STATE_DIM, d), nn.SiLU(), nn.Linear(d, d))
        self.time_mlp = nn.Sequential(nn.Linear(TIME_DIM, d), nn.SiLU(), nn.Linear(d, d))
        n_act = cfg.horizon // cfg.action_patch
        self.action_in = nn.Linear(ACTION_DIM * cfg.action_patch, d)
        self.action_pos = nn.Parameter(torch.zeros(n_act, d))
        self.blocks = nn.ModuleList([DitBlock(d, cfg.heads) for _ in range(cfg.depth)])
        self.final = FinalLayer(d, ACTION_DIM * cfg.action_patch)
        self._default_init()

    def _default_init(self):
        """Training initialisation: small normal embeddings, adaLN-Zero."""
        for p in (self.mask_token, self.stream_embed, self.obs_embed, self.action_pos):
            nn.init.normal_(p, std=0.02)
        for blk in self.blocks:
            nn.init.zeros_(blk.adaln.weight)
            nn.init.zeros_(blk.adaln.bias)
        for lin in (self.final.adaln, self.final.linear):
            nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)

    def visual_tokens(self, images: dict, token_mask: torch.Tensor) -> torch.Tensor:
        """-> [B, 2*S*K, d], order step-major, then stream, then keypoint,
        after masking, stream/step embeddings and vis_norm."""
        per_stream = []
        for si, name in enumerate(STREAMS):
            img = images[name]
            b, t = img.shape[:2]
            tok = self.encoders[name](img.flatten(0, 1)).reshape(b, t, self.cfg.keypoints, -1)  # [B, 2, K, d]
            m = token_mask[:, :, si, :].unsqueeze(-1)  # [B, 2, K, 1]
            tok = torch.where(m, self.mask_token[si].view(1, 1, 1, -1).to(tok.dtype), tok)
            tok = tok + self.stream_embed[si].view(1, 1, 1, -1)
            per_stream.append(tok)
        tok = torch.stack(per_stream, dim=2)  # [B, 2, S, K, d]
        tok = tok + self.obs_embed.view(1, OBS_STEPS, 1, 1, -1)
        tok = tok.flatten(1, 3)  # [B, 2*S*K, d]
        return self.vis_norm(tok)

    def condition(self, state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.time_mlp(timestep_embedding(u)) + self.state_mlp(state)

    def velocity(self, a_u, cond, vis):
        """The DiT alone, given the condition and the visual tokens (the
        sampler encodes the images once per chunk)."""
        cfg = self.cfg
        b = a_u.shape[0]
        p = cfg.action_patch
        x = self.action_in(a_u.reshape(b, cfg.horizon // p, ACTION_DIM * p)) + self.action_pos.unsqueeze(0)
        for blk in self.blocks:
            x = blk(x, cond, vis)
        return self.final(x, cond).reshape(b, cfg.horizon, ACTION_DIM)

    def forward(self, images, state, a_u, u, token_mask, return_debug: bool = False):
        cfg = self.cfg
        b = a_u.shape[0]
        p = cfg.action_patch
        vis = self.visual_tokens(images, token_mask)
        cond = self.condition(state, u)
        v = self.velocity(a_u, cond, vis)
        if return_debug:
            return v, {"tokens": vis, "cond": cond}
        return v
