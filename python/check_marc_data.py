"""Checks marc_data (the PyTorch trainer's reader of a LeRobot export)
against the Rust loader: the kept ticks, the states and actions, and every
prepared frame (scene region, area / nearest resize) of each episode, read
from the Rust demonstration cache (`DIR/.policy-cache/`, written by
`dexstudio train policy`, app/src/policy/dataset/cache.rs) of the same
episodes. Depth must be equal to the millimetre (the export is lossless);
colour differs by the H.264 round trip (reported).

    python python/check_marc_data.py LEROBOT_DIR EPISODE_DIR [cpu|paper|tiny]

Also runs the Rust unit tests' oracles of stream_frame (no dataset needed):

    python python/check_marc_data.py --self-test
"""

import glob
import os
import struct
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import marc_data as md  # noqa: E402


def parse_cache(path):
    b = open(path, "rb").read()
    assert b[:8] == b"DXPOLDM\0", path
    o = 12

    def u32():
        nonlocal o
        v = struct.unpack_from("<I", b, o)[0]
        o += 4
        return v

    def u64():
        nonlocal o
        v = struct.unpack_from("<Q", b, o)[0]
        o += 8
        return v

    def s():
        nonlocal o
        n = u32()
        v = b[o:o + n].decode()
        o += n
        return v

    eid, hand, ticks = s(), s(), None
    ticks = u64()
    states = np.frombuffer(b, "<f4", ticks * md.STEP_DIM, o).reshape(ticks, md.STEP_DIM)
    o += ticks * md.STEP_DIM * 4
    actions = np.frombuffer(b, "<f4", ticks * md.ACTION_DIM, o).reshape(ticks, md.ACTION_DIM)
    o += ticks * md.ACTION_DIM * 4
    streams = []
    for _ in md.STREAMS:
        n = u32()
        at = np.frombuffer(b, "<u4", ticks, o)
        o += ticks * 4
        frames = []
        for _ in range(n):
            w, h = u32(), u32()
            kind = b[o]
            o += 1
            if kind == 0:
                frames.append(np.frombuffer(b, np.uint8, w * h * 3, o).reshape(h, w, 3))
                o += w * h * 3
            else:
                frames.append(np.frombuffer(b, "<u2", w * h, o).reshape(h, w))
                o += w * h * 2
        streams.append((at, frames))
    return eid, states, actions, streams


def self_test():
    # control::policy::data tests: area_resize_averages_and_depth_resize_picks,
    # the_scene_roi_cuts_the_scene_streams_only.
    rgb = np.array([0 if (i // 3) % 2 == 0 else 200 for i in range(4 * 2 * 3)], np.uint8).reshape(2, 4, 3)
    assert (md.resized(rgb, 2, 1, False) == 100).all()
    d = np.arange(16, dtype=np.uint16).reshape(4, 4)
    cfg = dict(resize_w=2, resize_h=2, template_size=2, scene_roi=[0.5, 0.25, 0.5, 0.5])
    assert md.stream_frame(cfg, "scene_depth", d).ravel().tolist() == [6, 7, 10, 11]
    assert md.stream_frame(cfg, "wrist_depth", d).ravel().tolist() == [5, 7, 13, 15]
    cfg["scene_roi"] = [0.0, 0.0, 1.0, 1.0]
    assert md.stream_frame(cfg, "scene_depth", d).ravel().tolist() == [5, 7, 13, 15]
    # The held-out split: the same ids for the same seed, one of two.
    tr, va = md.split(["b", "a", "c"], 0.1, 0)
    assert len(va) == 1 and sorted(tr + va) == ["a", "b", "c"]
    print("ok: stream_frame and split oracles")


def main():
    if sys.argv[1:] == ["--self-test"]:
        self_test()
        return
    root, episodes_dir = sys.argv[1], sys.argv[2]
    import train_marc
    cfg = train_marc.load_config(sys.argv[3] if len(sys.argv) > 3 else "cpu")
    loaded, frames = md.load_export(root, cfg)
    worst_rgb, sum_rgb, n_rgb = 0, 0.0, 0
    for d in loaded.demos:
        stem = os.path.splitext(d.id)[0]
        caches = glob.glob(os.path.join(episodes_dir, ".policy-cache", f"{stem}-*.bin"))
        if not caches:
            print(f"{d.id}: no Rust cache to compare with")
            continue
        _, st, ac, streams = parse_cache(max(caches, key=os.path.getmtime))
        # The export starts once every stream has a message, the Rust loader
        # at the first end-effector and contact message: align on the actions.
        lag = next(k for k in range(len(ac)) if np.array_equal(ac[k], d.actions[0]))
        n = min(len(ac) - lag, len(d))
        assert len(ac) - lag == len(d), f"{d.id}: Rust keeps {len(ac) - lag} ticks after the export's first, Python {len(d)}"
        assert np.array_equal(ac[lag:lag + n], d.actions[:n]), d.id
        # Row 0's ψ_{t-1} (and the tips decoded from it) is the previous tick's
        # in the export, ψ_t at Rust's first tick; from row 1 on they agree.
        first = 0 if lag == 0 else 1
        assert np.array_equal(st[lag + first:lag + n], d.states[first:n]), d.id
        for si, s in enumerate(md.STREAMS):
            at, fr = streams[si]
            for i in range(n):
                rust = fr[at[lag + i]]
                py = frames[s][d.offset + i]
                assert rust.shape == py.shape, (d.id, s, rust.shape, py.shape)
                if md.STREAM_DEPTH[s]:
                    assert np.array_equal(rust, py), f"{d.id} {s} tick {i}: depth differs"
                else:
                    diff = np.abs(rust.astype(int) - py.astype(int))
                    worst_rgb = max(worst_rgb, int(diff.max()))
                    sum_rgb, n_rgb = sum_rgb + float(diff.sum()), n_rgb + diff.size
        print(f"{d.id}: {n} ticks (Rust's from its tick {lag}), states, actions and depth equal")
    mean = sum_rgb / max(n_rgb, 1)
    assert mean < 4.0, f"colour mean |Δ| {mean:.2f} of 255: more than H.264 at CRF 20 explains"
    print(f"ok: {len(loaded.demos)} episodes; colour mean |Δ| {mean:.2f}, max {worst_rgb} of 255 (H.264)")


if __name__ == "__main__":
    main()
