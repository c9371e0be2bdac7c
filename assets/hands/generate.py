#!/usr/bin/env python3
"""Generates dexstudio's own hand models (URDF + finger mapping TOML).

These hands are authored for dexstudio (not copied from any vendor): human-sized
kinematics with a collision primitive, mass and inertia on every link, in the
keypoint convention (root = palm at the wrist; x out of the palm, y pinky ->
index, z wrist -> middle finger). Flexion is about +y of each finger frame and
positive closes the finger.

    python3 assets/hands/generate.py      # rewrites assets/hands/*.urdf, *.toml

A test (retarget/tests/bundled.rs) checks the committed files load and have the
structure described here; rerun this script after changing it.
"""
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
FINGERS = ["thumb", "index", "middle", "ring", "pinky"]


def fmt(v):
    return " ".join(f"{x:.6g}" for x in v)


def rpy_from_matrix(m):
    # m: rows; URDF rpy = Rz(y) Ry(p) Rx(r)
    p = math.asin(max(-1.0, min(1.0, -m[2][0])))
    r = math.atan2(m[2][1], m[2][2])
    y = math.atan2(m[1][0], m[0][0])
    return (r, p, y)


def normalize(v):
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def frame_rpy(z_dir, x_hint):
    """rpy of a frame whose z is z_dir and whose x is x_hint made orthogonal."""
    z = normalize(z_dir)
    d = sum(a * b for a, b in zip(x_hint, z))
    x = normalize([a - d * b for a, b in zip(x_hint, z)])
    y = cross(z, x)
    m = [[x[i], y[i], z[i]] for i in range(3)]
    return rpy_from_matrix(m)


def inertia_box(mass, sx, sy, sz):
    return (mass * (sy * sy + sz * sz) / 12, mass * (sx * sx + sz * sz) / 12, mass * (sx * sx + sy * sy) / 12)


def inertia_capsule_z(mass, r, length):
    # solid cylinder of the full length approximates the capsule
    full = length + 2 * r
    ixx = mass * (3 * r * r + full * full) / 12
    return (ixx, ixx, mass * r * r / 2)


class Urdf:
    def __init__(self, name, comment):
        self.out = [f'<?xml version="1.0"?>', f"<!-- {comment} -->", f'<robot name="{name}">']

    def link(self, name, mass, shape, origin=(0, 0, 0)):
        kind = shape[0]
        if kind == "box":
            geom = f'<box size="{fmt(shape[1])}"/>'
            ix = inertia_box(mass, *shape[1])
        else:
            r, length = shape[1], shape[2]
            geom = f'<capsule radius="{r:.6g}" length="{length:.6g}"/>'
            ix = inertia_capsule_z(mass, r, length)
        self.out += [
            f'  <link name="{name}">',
            "    <inertial>",
            f'      <origin xyz="{fmt(origin)}" rpy="0 0 0"/>',
            f'      <mass value="{mass:.6g}"/>',
            f'      <inertia ixx="{ix[0]:.6g}" ixy="0" ixz="0" iyy="{ix[1]:.6g}" iyz="0" izz="{ix[2]:.6g}"/>',
            "    </inertial>",
            "    <collision>",
            f'      <origin xyz="{fmt(origin)}" rpy="0 0 0"/>',
            f"      <geometry>{geom}</geometry>",
            "    </collision>",
            "  </link>",
        ]

    def joint(self, name, kind, parent, child, xyz, rpy=(0, 0, 0), axis=None, limit=None, mimic=None):
        self.out.append(f'  <joint name="{name}" type="{kind}">')
        self.out.append(f'    <parent link="{parent}"/>')
        self.out.append(f'    <child link="{child}"/>')
        self.out.append(f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>')
        if axis is not None:
            self.out.append(f'    <axis xyz="{fmt(axis)}"/>')
        if limit is not None:
            lo, hi, effort, vel = limit
            self.out.append(f'    <limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{effort:.6g}" velocity="{vel:.6g}"/>')
        if mimic is not None:
            self.out.append(f'    <mimic joint="{mimic[0]}" multiplier="{mimic[1]:.6g}" offset="0"/>')
        self.out.append("  </joint>")

    def text(self):
        return "\n".join(self.out + ["</robot>", ""])


# ---------------------------------------------------------------- wuji family
R_FINGER = 0.0085
WUJI_BASES = {
    # MCP position in the palm frame, finger direction (z) at rest
    "index": ((0.0, 0.026, 0.094), (0.0, 0.08, 1.0)),
    "middle": ((0.0, 0.006, 0.098), (0.0, 0.0, 1.0)),
    "ring": ((0.0, -0.013, 0.093), (0.0, -0.06, 1.0)),
    "pinky": ((0.0, -0.031, 0.084), (0.0, -0.14, 1.0)),
}
WUJI_SEG = (0.044, 0.030, 0.027)  # proximal, middle, distal (to the tip)
THUMB_BASE = (0.012, 0.024, 0.028)
THUMB_DIR = (0.45, 0.7, 0.55)
THUMB_FLEX_TOWARD = (0.6, -0.55, 0.45)  # the thumb curls across the palm toward the fingertips (opposition)
THUMB_SEG = (0.042, 0.032, 0.028)  # metacarpal, proximal, distal
EFFORT_WUJI = 0.6  # N*m, servo stall torque (assumed)
VEL_WUJI = 6.0  # rad/s

# folded pose of a disabled finger (wuji12): MCP, PIP, DIP flexion
FOLDED = (1.45, 1.55, 1.2)


def wuji(variant):
    comments = {
        "wuji": "dexstudio wuji: 5 fingers x 4 joints (MCP flexion, abduction, PIP, DIP) = 20 DoF, human-sized, non-backdrivable servos. Generated by generate.py.",
        "wuji12": "dexstudio wuji12: the wuji hand with ring and pinky disabled (joints fixed, folded) = 12 DoF. Generated by generate.py.",
        "wuji15": "dexstudio wuji15: the wuji hand with each finger's abduction locked at 0 = 15 DoF (the paper's unseen hand). Generated by generate.py.",
    }
    u = Urdf(variant, comments[variant])
    u.link("palm", 0.35, ("box", (0.022, 0.085, 0.094)), origin=(0, 0, 0.047))
    for f in FINGERS:
        disabled = variant == "wuji12" and f in ("ring", "pinky")
        abd_locked = variant == "wuji15"
        if f == "thumb":
            base, direction, flex_toward, seg = THUMB_BASE, THUMB_DIR, THUMB_FLEX_TOWARD, THUMB_SEG
            limits = [(0.0, 1.6), (-0.6, 0.6), (-0.2, 1.2), (-0.2, 1.5)]
        else:
            base, direction = WUJI_BASES[f]
            flex_toward, seg = (1.0, 0.0, 0.0), WUJI_SEG
            limits = [(-0.2, 1.6), (-0.35, 0.35), (-0.1, 1.65), (-0.1, 1.5)]
        rpy = frame_rpy(direction, flex_toward)
        # link1: after MCP flexion (short knuckle), link2 proximal, link3 middle, link4 distal
        u.link(f"{f}_link1", 0.010, ("box", (0.012, 0.012, 0.010)))
        u.link(f"{f}_link2", 0.022, ("capsule", R_FINGER, seg[0] - R_FINGER), origin=(0, 0, seg[0] / 2))
        u.link(f"{f}_link3", 0.015, ("capsule", R_FINGER * 0.95, seg[1] - R_FINGER), origin=(0, 0, seg[1] / 2))
        tip_r = R_FINGER * 0.9
        u.link(f"{f}_link4", 0.011, ("capsule", tip_r, seg[2] - 2 * tip_r), origin=(0, 0, seg[2] / 2 - tip_r / 2))
        u.link(f"{f}_tip", 0.001, ("box", (0.004, 0.004, 0.004)))
        names = [f"{f}_joint{i}" for i in range(1, 5)]
        axes = [(0, 1, 0), (-1, 0, 0), (0, 1, 0), (0, 1, 0)]
        parents = ["palm", f"{f}_link1", f"{f}_link2", f"{f}_link3"]
        children = [f"{f}_link1", f"{f}_link2", f"{f}_link3", f"{f}_link4"]
        xyzs = [base, (0, 0, 0), (0, 0, seg[0]), (0, 0, seg[1])]
        for i in range(4):
            lo, hi = limits[i]
            origin_rpy = rpy if i == 0 else (0, 0, 0)
            fixed = disabled or (abd_locked and i == 1)
            if fixed:
                if disabled and i != 1:
                    angle = FOLDED[[0, 0, 1, 2][i]]
                    if i == 0:
                        # fold about the base frame's y: compose with the base rotation
                        origin_rpy = frame_rpy(rotate_y_dir(direction, flex_toward, angle), rotate_y_x(direction, flex_toward, angle))
                    else:
                        origin_rpy = (0, angle, 0)
                u.joint(names[i], "fixed", parents[i], children[i], xyzs[i], origin_rpy)
            else:
                u.joint(names[i], "revolute", parents[i], children[i], xyzs[i], origin_rpy, axes[i], (lo, hi, EFFORT_WUJI, VEL_WUJI))
        u.joint(f"{f}_tip_fixed", "fixed", f"{f}_link4", f"{f}_tip", (0, 0, seg[2]))
    return u.text()


def rotate_y_dir(z_dir, x_hint, angle):
    """The finger direction after flexing by angle about the base frame's y."""
    z = normalize(z_dir)
    d = sum(a * b for a, b in zip(x_hint, z))
    x = normalize([a - d * b for a, b in zip(x_hint, z)])
    c, s = math.cos(angle), math.sin(angle)
    return [c * zi + s * xi for zi, xi in zip(z, x)]


def rotate_y_x(z_dir, x_hint, angle):
    z = normalize(z_dir)
    d = sum(a * b for a, b in zip(x_hint, z))
    x = normalize([a - d * b for a, b in zip(x_hint, z)])
    c, s = math.cos(angle), math.sin(angle)
    return [c * xi - s * zi for zi, xi in zip(z, x)]


def wuji_mapping(variant):
    fingers = FINGERS if variant != "wuji12" else ["thumb", "index", "middle"]
    lines = [f"# Finger mapping for the dexstudio {variant} hand (generated by generate.py).", ""]
    for f in fingers:
        lines += ["[[finger]]", f'name = "{f}"', f'tip_link = "{f}_tip"', f'pip_link = "{f}_link3"', f'dip_link = "{f}_link4"', ""]
    return "\n".join(lines)


# ---------------------------------------------------------------- inspire
INSPIRE_BASES = {
    "index": (0.0, 0.029, 0.108),
    "middle": (0.0, 0.010, 0.111),
    "ring": (0.0, -0.009, 0.108),
    "pinky": (0.0, -0.028, 0.102),
}
INSPIRE_PROX = 0.033
INSPIRE_INTER = 0.050  # PIP to tip (middle and distal phalanx are one rigid piece)
INSPIRE_DIP = 0.024  # where the (coupled) distal phalanx starts on the intermediate link
INSPIRE_EFFORT = 1.2
INSPIRE_VEL = 3.0
FINGER_MIMIC = 1.08
THUMB_INTER_MIMIC = 1.6
THUMB_DISTAL_MIMIC = 0.8


def inspire():
    u = Urdf("inspire", "dexstudio inspire: 5 fingers, 12 joints, 6 actuators (one per finger plus thumb rotation); the intermediate joints mimic the proximal ones, and the thumb's distal joint mimics its intermediate joint (a chained mimic). Generated by generate.py.")
    u.link("palm", 0.45, ("box", (0.030, 0.085, 0.100)), origin=(0, 0, 0.05))
    for f in FINGERS:
        if f == "thumb":
            continue
        rpy = frame_rpy((0, 0, 1), (1, 0, 0))
        u.link(f"{f}_proximal", 0.020, ("capsule", 0.008, INSPIRE_PROX - 0.008), origin=(0, 0, INSPIRE_PROX / 2))
        u.link(f"{f}_intermediate", 0.022, ("capsule", 0.0075, INSPIRE_INTER - 0.015), origin=(0, 0, INSPIRE_INTER / 2 - 0.004))
        u.link(f"{f}_dip", 0.001, ("box", (0.004, 0.004, 0.004)))
        u.link(f"{f}_tip", 0.001, ("box", (0.004, 0.004, 0.004)))
        u.joint(f"{f}_proximal_joint", "revolute", "palm", f"{f}_proximal", INSPIRE_BASES[f], rpy, (0, 1, 0), (0.0, 1.7, INSPIRE_EFFORT, INSPIRE_VEL))
        u.joint(f"{f}_intermediate_joint", "revolute", f"{f}_proximal", f"{f}_intermediate", (0, 0, INSPIRE_PROX), (0, 0, 0), (0, 1, 0), (0.0, 1.7 * FINGER_MIMIC, INSPIRE_EFFORT, INSPIRE_VEL), (f"{f}_proximal_joint", FINGER_MIMIC))
        u.joint(f"{f}_dip_fixed", "fixed", f"{f}_intermediate", f"{f}_dip", (0, 0, INSPIRE_DIP), (0, 0.25, 0))
        u.joint(f"{f}_tip_fixed", "fixed", f"{f}_intermediate", f"{f}_tip", (0.004, 0, INSPIRE_INTER))
    # thumb: yaw (rotation toward the palm) then pitch, intermediate, distal
    u.link("thumb_base", 0.015, ("box", (0.016, 0.016, 0.012)))
    u.link("thumb_proximal", 0.025, ("capsule", 0.009, 0.036), origin=(0, 0, 0.023))
    u.link("thumb_intermediate", 0.015, ("capsule", 0.0085, 0.012), origin=(0, 0, 0.011))
    u.link("thumb_distal", 0.012, ("capsule", 0.008, 0.014), origin=(0, 0, 0.013))
    u.link("thumb_tip", 0.001, ("box", (0.004, 0.004, 0.004)))
    yaw_rpy = frame_rpy((0.15, 0.8, 0.55), (0.8, -0.5, 0.0))
    u.joint("thumb_yaw_joint", "revolute", "palm", "thumb_base", (0.012, 0.022, 0.035), yaw_rpy, (0, 0, 1), (0.0, 1.3, INSPIRE_EFFORT, INSPIRE_VEL))
    u.joint("thumb_pitch_joint", "revolute", "thumb_base", "thumb_proximal", (0, 0, 0.008), (0, 0, 0), (0, 1, 0), (0.0, 0.6, INSPIRE_EFFORT, INSPIRE_VEL))
    u.joint("thumb_intermediate_joint", "revolute", "thumb_proximal", "thumb_intermediate", (0, 0, 0.046), (0, 0, 0), (0, 1, 0), (0.0, 0.6 * THUMB_INTER_MIMIC, INSPIRE_EFFORT, INSPIRE_VEL), ("thumb_pitch_joint", THUMB_INTER_MIMIC))
    u.joint("thumb_distal_joint", "revolute", "thumb_intermediate", "thumb_distal", (0, 0, 0.022), (0, 0, 0), (0, 1, 0), (0.0, 0.6 * THUMB_INTER_MIMIC * THUMB_DISTAL_MIMIC, INSPIRE_EFFORT, INSPIRE_VEL), ("thumb_intermediate_joint", THUMB_DISTAL_MIMIC))
    u.joint("thumb_tip_fixed", "fixed", "thumb_distal", "thumb_tip", (0, 0, 0.027))
    return u.text()


def inspire_mapping():
    lines = ["# Finger mapping for the dexstudio inspire hand (generated by generate.py).",
             "# Two-joint fingers: PIP keypoint = the intermediate joint, DIP keypoint = where", "# the rigidly coupled distal phalanx begins.", ""]
    lines += ["[[finger]]", 'name = "thumb"', 'tip_link = "thumb_tip"', 'pip_link = "thumb_intermediate"', 'dip_link = "thumb_distal"', ""]
    for f in FINGERS[1:]:
        lines += ["[[finger]]", f'name = "{f}"', f'tip_link = "{f}_tip"', f'pip_link = "{f}_intermediate"', f'dip_link = "{f}_dip"', ""]
    return "\n".join(lines)


def main():
    files = {
        "wuji.urdf": wuji("wuji"),
        "wuji12.urdf": wuji("wuji12"),
        "wuji15.urdf": wuji("wuji15"),
        "inspire.urdf": inspire(),
        "wuji.toml": wuji_mapping("wuji"),
        "wuji12.toml": wuji_mapping("wuji12"),
        "wuji15.toml": wuji_mapping("wuji15"),
        "inspire.toml": inspire_mapping(),
    }
    for name, text in files.items():
        with open(os.path.join(HERE, name), "w") as fh:
            fh.write(text)


if __name__ == "__main__":
    main()
