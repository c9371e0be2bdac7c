"""Reads dexstudio episode files with the third-party Python `mcap` reader.

    python read_episode.py FILE.mcap [...]

Decodes every message with `mcap-protobuf-support` (which builds the
message classes from the FileDescriptorSet embedded in each schema record,
not from dexstudio code), checks a few invariants of each schema, and prints
one JSON object per file: message counts per topic, schema names, metadata
names, and the checks that ran. Exits non-zero on any failure.
"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def check(topic, schema, msg, log_time):
    """Schema-specific invariants; returns the name of the check made."""
    name = schema.name
    if hasattr(msg, "t_ns"):
        assert msg.t_ns == log_time, (topic, msg.t_ns, log_time)
    if name == "dexstudio.v1.GloveKeypoints":
        assert len(msg.keypoints_m) == 63, len(msg.keypoints_m)
    elif name == "dexstudio.v1.HandJointState":
        n = len(msg.names)
        assert n > 0
        for field in ("q_rad", "q_dot_rad_s", "effort_proxy", "q_ref_rad", "q_cmd_rad"):
            assert len(getattr(msg, field)) == n, (field, n)
    elif name == "dexstudio.v1.Latent":
        assert len(msg.psi) == 15
    elif name == "dexstudio.v1.Contact":
        for f in msg.fingers:
            assert f.finger, "finger without a name"
            assert f.rho >= 0.0
    elif name == "dexstudio.v1.CalibrationSample":
        n = len(msg.q_rad)
        assert n > 0 and len(msg.tau_nm) == n and len(msg.effort_proxy) == n
    elif name == "foxglove.CompressedImage":
        assert msg.format == "png" and msg.data[:8] == b"\x89PNG\r\n\x1a\n"
    elif name == "foxglove.RawImage":
        assert msg.encoding == "16UC1"
        assert len(msg.data) == msg.step * msg.height == 2 * msg.width * msg.height
    elif name == "foxglove.CameraCalibration":
        assert len(msg.K) == 9 and len(msg.P) == 12
    elif name == "foxglove.FrameTransforms":
        for t in msg.transforms:
            assert t.parent_frame_id and t.child_frame_id
            q = t.rotation
            norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w
            assert abs(norm - 1.0) < 1e-6, norm
    return name


def read(path):
    counts = {}
    schemas = {}
    checks = set()
    last_time = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary"
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert decoded is not None, channel.topic
            checks.add(check(channel.topic, schema, decoded, message.log_time))
            prev = last_time.get(channel.topic)
            assert prev is None or prev <= message.log_time, ("not monotonic", channel.topic)
            last_time[channel.topic] = message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
        metadata = sorted({m.name for m in reader.iter_metadata()})
        stats = summary.statistics.message_count
    assert sum(counts.values()) == stats, (sum(counts.values()), stats)
    return {
        "path": path,
        "messages": stats,
        "counts": counts,
        "schemas": schemas,
        "metadata": metadata,
        "checks": sorted(checks),
    }


def main():
    for path in sys.argv[1:]:
        print(json.dumps(read(path)))


if __name__ == "__main__":
    main()
