"""PyTorch's CPU time for what `cargo bench -p control --features policy
--bench policy` measures on the Rust side: one action chunk (both
observation steps through every stream encoder, 16 Euler steps) for the
`paper` and `cpu` configs, and one `cpu`-config training step (batch 16,
forward, backward, AdamW). Two threads, like the 2-core machine
(`BENCH_THREADS=N` for another count).

    /tmp/torch-venv/bin/python python/bench_marc.py          # all
    /tmp/torch-venv/bin/python python/bench_marc.py train    # the training step only
"""

import os
import sys
import time

import torch

from marc_reference import CPU, CPU_TRAIN, PAPER, STREAMS, STREAM_CHANNELS, Marc

torch.set_num_threads(int(os.environ.get("BENCH_THREADS", "2")))
torch.manual_seed(0)


def images(cfg, b):
    out = {}
    for s in STREAMS:
        h, w = (cfg.template_size, cfg.template_size) if s == "template" else (cfg.crop_h, cfg.crop_w)
        out[s] = torch.randn(b, 2, STREAM_CHANNELS[s], h, w)
    return out


def timeit(f, n):
    """Mean seconds per call over n calls after one warm-up (the fastest
    call is printed too: on a loaded machine it is the better estimate)."""
    f()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    timeit.fastest = min(times)
    return sum(times) / n


def chunk(net, cfg, steps=16):
    with torch.no_grad():
        imgs = images(cfg, 1)
        state = torch.randn(1, 148)
        mask = torch.zeros(1, 2, len(STREAMS), cfg.keypoints, dtype=torch.bool)
        vis = net.visual_tokens(imgs, mask)
        a = torch.randn(1, cfg.horizon, 24)
        for k in range(steps):
            u = torch.full((1,), k / steps)
            cond = net.condition(state, u)
            v = net.velocity(a, cond, vis)
            a = a + v / steps
        return a


for name, cfg, n in [] if sys.argv[1:] == ["train"] else [("paper", PAPER, 3), ("cpu", CPU, 10)]:
    net = Marc(cfg).eval()
    print(f"chunk/{name}/both_steps: {timeit(lambda: chunk(net, cfg), n) * 1e3:.1f} ms")

net = Marc(CPU).train()
opt = torch.optim.AdamW(net.parameters(), lr=CPU_TRAIN.lr, weight_decay=1e-4)
b = CPU_TRAIN.batch
imgs = images(CPU, b)
state = torch.randn(b, 148)
a1 = torch.randn(b, CPU.horizon, 24)
mask = torch.rand(b, 2, len(STREAMS), CPU.keypoints) < 0.1


def step():
    a0 = torch.randn_like(a1)
    u = torch.rand(b)
    a_u = (1 - u)[:, None, None] * a0 + u[:, None, None] * a1
    v = net(imgs, state, a_u, u, mask)
    loss = ((v - (a1 - a0)) ** 2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()


print(f"train_step/cpu_b{b}: {timeit(step, 10) * 1e3:.1f} ms (fastest {timeit.fastest * 1e3:.1f} ms)")
