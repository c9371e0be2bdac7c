//! Human-like glove motion: a parametric adult human hand driven through
//! open, close, power grasp, pinch with each finger, tripod, point and idle
//! poses, with minimum-jerk transitions, finger synergies (DIP follows PIP),
//! physiological tremor, seeded human variation and optional sensor noise.
//! Emits keypoints in dexstudio's layout ([`crate::keypoints`]).

use nalgebra::{Matrix3, Vector3};

use crate::fingers::{FingerName, human};
use crate::keypoints::{Keypoints, N_KEYPOINTS, finger_keypoints};
use crate::transform::axis_angle;

/// A small deterministic generator (SplitMix64), so seeds give the same
/// motion on every platform without a dependency.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// Joint angles of a human hand, radians. Per finger (thumb first):
/// fingers `[mcp_flex, mcp_abd, pip, dip]`, thumb `[cmc_flex, cmc_abd, mcp, ip]`.
pub type HandPose = [[f64; 4]; 5];

/// A parametric adult human hand in the wrist frame.
#[derive(Clone, Debug)]
pub struct HumanHand {
    /// Per finger: the base joint (MCP; CMC for the thumb) in the wrist frame.
    pub base_in_wrist: [Vector3<f64>; 5],
    /// Per finger: `wrist_from_finger_base` rotation at zero angles (z along
    /// the finger, x the direction it flexes toward).
    pub base_rotation: [Matrix3<f64>; 5],
    /// Per finger: the three bone lengths, metres.
    pub segments_m: [[f64; 3]; 5],
}

fn frame(z_dir: Vector3<f64>, x_hint: Vector3<f64>) -> Matrix3<f64> {
    let z = z_dir.normalize();
    let x = (x_hint - z * z.dot(&x_hint)).normalize();
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

/// Joint ranges of the human hand used by the generator (rad).
pub const FINGER_RANGE: [(f64, f64); 4] = [(-0.3, 1.6), (-0.35, 0.35), (0.0, 1.75), (0.0, 1.4)];
pub const THUMB_RANGE: [(f64, f64); 4] = [(-0.2, 1.5), (-0.6, 0.6), (-0.2, 1.1), (-0.3, 1.4)];

impl HumanHand {
    /// The reference adult hand ([`human::segments_m`]).
    pub fn reference() -> Self {
        let base_in_wrist = [
            Vector3::new(0.014, 0.024, 0.030),
            Vector3::new(0.0, 0.020, 0.092),
            Vector3::new(0.0, 0.0, 0.095),
            Vector3::new(0.0, -0.018, 0.090),
            Vector3::new(0.0, -0.035, 0.082),
        ];
        let base_rotation = [
            frame(Vector3::new(0.25, 0.75, 0.6), Vector3::new(0.75, -0.6, 0.0)),
            frame(Vector3::new(0.0, 0.08, 1.0), Vector3::x()),
            frame(Vector3::new(0.0, 0.0, 1.0), Vector3::x()),
            frame(Vector3::new(0.0, -0.06, 1.0), Vector3::x()),
            frame(Vector3::new(0.0, -0.14, 1.0), Vector3::x()),
        ];
        let segments_m = FingerName::ALL.map(human::segments_m);
        Self {
            base_in_wrist,
            base_rotation,
            segments_m,
        }
    }

    /// A seeded variation of the reference, with the correlations real
    /// hands have: overall size (σ 6 %), palm breadth (σ 4 %, spreads the
    /// MCPs sideways) and a length factor per finger (σ 3 %, all its bones).
    pub fn sampled(rng: &mut Rng) -> Self {
        let mut h = Self::reference();
        let size = (1.0 + 0.06 * rng.normal()).clamp(0.86, 1.14);
        let breadth = (1.0 + 0.04 * rng.normal()).clamp(0.9, 1.1);
        for f in 0..5 {
            let length = (1.0 + 0.03 * rng.normal()).clamp(0.92, 1.08);
            for s in &mut h.segments_m[f] {
                *s *= size * length;
            }
            // Non-thumb MCPs stay in the x = 0 plane and the middle MCP on
            // the z axis, so the keypoints stay in the wrist frame.
            let b = &mut h.base_in_wrist[f];
            *b *= size;
            b.y *= breadth;
        }
        h
    }

    pub fn open_pose(&self) -> HandPose {
        [
            [0.1, 0.0, 0.1, 0.1],
            [0.05, 0.08, 0.05, 0.03],
            [0.05, 0.0, 0.05, 0.03],
            [0.05, -0.06, 0.05, 0.03],
            [0.05, -0.12, 0.05, 0.03],
        ]
    }

    /// Keypoints of a pose, wrist frame.
    pub fn keypoints(&self, pose: &HandPose) -> Keypoints {
        let mut k = [Vector3::zeros(); N_KEYPOINTS];
        for f in FingerName::ALL {
            let pts = self.finger_points(f, &pose[f.index()]);
            for (slot, p) in finger_keypoints(f).iter().zip(pts) {
                k[*slot] = p;
            }
        }
        k
    }

    /// Base, then the three joints/tip along the finger.
    pub fn finger_points(&self, f: FingerName, a: &[f64; 4]) -> [Vector3<f64>; 4] {
        let i = f.index();
        let seg = self.segments_m[i];
        let base = self.base_in_wrist[i];
        let r0 = self.base_rotation[i];
        // Flexion about the finger frame's y, abduction about its x.
        let r1 = r0 * axis_angle(&Vector3::y(), a[0]) * axis_angle(&(-Vector3::x()), a[1]);
        let p1 = base + r1.column(2) * seg[0];
        let r2 = r1 * axis_angle(&Vector3::y(), a[2]);
        let p2 = p1 + r2.column(2) * seg[1];
        let r3 = r2 * axis_angle(&Vector3::y(), a[3]);
        let p3 = p2 + r3.column(2) * seg[2];
        [base, p1, p2, p3]
    }

    fn tip(&self, f: FingerName, a: &[f64; 4]) -> Vector3<f64> {
        self.finger_points(f, a)[3]
    }

    /// Thumb (and finger) angles that bring the thumb tip to the tip of
    /// `fingers` (their mean for a tripod), by coordinate descent.
    fn pinch(&self, fingers: &[FingerName], rng: &mut Rng) -> HandPose {
        let mut pose = self.open_pose();
        // Pinching fingers flex moderately; the rest relax or curl.
        for f in [
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ] {
            pose[f.index()] = if fingers.contains(&f) {
                let depth = 0.55 + 0.15 * f.index() as f64;
                [depth, 0.0, 0.7, 0.45]
            } else {
                let c = rng.range(0.2, 1.2);
                [c, 0.0, c, 0.6 * c]
            };
        }
        pose[0] = [0.9, 0.0, 0.3, 0.3];
        let target = |p: &HandPose, h: &HumanHand| -> Vector3<f64> {
            fingers
                .iter()
                .map(|&f| h.tip(f, &p[f.index()]))
                .sum::<Vector3<f64>>()
                / fingers.len() as f64
        };
        let cost = |p: &HandPose, h: &HumanHand| -> f64 {
            // Tip to tip, with a gap left for the finger pads (≈ 12 mm).
            let d = (h.tip(FingerName::Thumb, &p[0]) - target(p, h)).norm();
            (d - 0.012).powi(2)
        };
        let mut step = 0.2;
        while step > 1e-3 {
            let mut improved = false;
            // Thumb joints and the pinching fingers' MCP and PIP.
            let mut vars: Vec<(usize, usize)> = (0..4).map(|j| (0, j)).collect();
            for f in fingers {
                vars.push((f.index(), 0));
                vars.push((f.index(), 2));
            }
            for &(fi, j) in &vars {
                let range = if fi == 0 {
                    THUMB_RANGE[j]
                } else {
                    FINGER_RANGE[j]
                };
                for dir in [-1.0, 1.0] {
                    let mut trial = pose;
                    trial[fi][j] = (trial[fi][j] + dir * step).clamp(range.0, range.1);
                    if fi != 0 && j == 2 {
                        trial[fi][3] = 0.67 * trial[fi][2];
                    }
                    if cost(&trial, self) < cost(&pose, self) {
                        pose = trial;
                        improved = true;
                    }
                }
            }
            if !improved {
                step *= 0.5;
            }
        }
        pose
    }

    /// The library of target poses the generator moves between.
    pub fn pose_library(&self, rng: &mut Rng) -> Vec<(Gesture, HandPose)> {
        let fist = [
            [0.7, 0.25, 0.85, 0.75],
            [1.45, 0.0, 1.55, 1.0],
            [1.45, 0.0, 1.6, 1.0],
            [1.45, 0.0, 1.6, 1.0],
            [1.45, 0.0, 1.5, 1.0],
        ];
        let power = [
            [0.9, -0.2, 0.35, 0.3],
            [0.85, 0.02, 1.0, 0.6],
            [0.9, 0.0, 1.05, 0.65],
            [0.9, -0.02, 1.05, 0.65],
            [0.95, -0.05, 1.0, 0.6],
        ];
        let mut point = fist;
        point[1] = [0.05, 0.0, 0.05, 0.03];
        let idle = [
            [0.4, 0.0, 0.25, 0.2],
            [0.3, 0.05, 0.4, 0.25],
            [0.35, 0.0, 0.45, 0.3],
            [0.4, -0.04, 0.5, 0.3],
            [0.45, -0.08, 0.5, 0.3],
        ];
        let mut lib = vec![
            (Gesture::Open, self.open_pose()),
            (Gesture::Close, fist),
            (Gesture::PowerGrasp, power),
            (Gesture::Point, point),
            (Gesture::Idle, idle),
        ];
        for f in [
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ] {
            lib.push((Gesture::Pinch(f), self.pinch(&[f], rng)));
        }
        lib.push((
            Gesture::Tripod,
            self.pinch(&[FingerName::Index, FingerName::Middle], rng),
        ));
        lib
    }
}

/// What the hand is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Gesture {
    Open,
    Close,
    PowerGrasp,
    Pinch(FingerName),
    Tripod,
    Point,
    Idle,
}

/// Which gestures the generator favours.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MotionMix {
    /// Every gesture equally often.
    #[default]
    Balanced,
    /// Mostly power grasps, closes and idle (3× weight).
    Grasping,
    /// Mostly pinches and tripods (3× weight).
    Pinching,
}

impl std::str::FromStr for MotionMix {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "balanced" => Ok(Self::Balanced),
            "grasping" => Ok(Self::Grasping),
            "pinching" => Ok(Self::Pinching),
            other => Err(format!(
                "unknown motion mix '{other}' (balanced, grasping, pinching)"
            )),
        }
    }
}

fn mix_weight(mix: MotionMix, g: Gesture) -> f64 {
    match (mix, g) {
        (MotionMix::Balanced, _) => 1.0,
        (MotionMix::Grasping, Gesture::PowerGrasp | Gesture::Close | Gesture::Idle) => 3.0,
        (MotionMix::Pinching, Gesture::Pinch(_) | Gesture::Tripod) => 3.0,
        _ => 1.0,
    }
}

/// Settings of the generator.
#[derive(Clone, Debug)]
pub struct MotionConfig {
    pub rate_hz: f64,
    pub seed: u64,
    /// σ of Gaussian noise added to every keypoint coordinate, millimetres.
    pub noise_mm: f64,
    /// Physiological tremor amplitude, radians.
    pub tremor_rad: f64,
    pub mix: MotionMix,
    /// Switch to a newly sampled operator (hand size, bone lengths) every
    /// this many seconds; `None` keeps one operator.
    pub operator_every_s: Option<f64>,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            seed: 0,
            noise_mm: 0.0,
            tremor_rad: 0.004,
            mix: MotionMix::Balanced,
            operator_every_s: None,
        }
    }
}

/// An endless stream of human-like keypoint frames.
#[derive(Clone, Debug)]
pub struct MotionGenerator {
    pub hand: HumanHand,
    config: MotionConfig,
    rng: Rng,
    library: Vec<(Gesture, HandPose)>,
    from: HandPose,
    to: HandPose,
    gesture: Gesture,
    t_s: f64,
    move_s: f64,
    hold_s: f64,
    tremor_phase: [f64; 5],
    tremor_hz: f64,
    frame: u64,
}

fn min_jerk(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
}

impl MotionGenerator {
    pub fn new(config: MotionConfig) -> Self {
        let mut rng = Rng::new(config.seed);
        let hand = HumanHand::sampled(&mut rng);
        let library = hand.pose_library(&mut rng);
        let open = hand.open_pose();
        let tremor_phase = [0.0; 5].map(|_: f64| rng.range(0.0, std::f64::consts::TAU));
        let tremor_hz = rng.range(8.0, 12.0);
        let mut g = Self {
            hand,
            config,
            rng,
            library,
            from: open,
            to: open,
            gesture: Gesture::Open,
            t_s: 0.0,
            move_s: 0.5,
            hold_s: 0.5,
            tremor_phase,
            tremor_hz,
            frame: 0,
        };
        g.pick_next();
        g
    }

    fn pick_next(&mut self) {
        self.from = self.to;
        let total: f64 = self
            .library
            .iter()
            .map(|(g, _)| mix_weight(self.config.mix, *g))
            .sum();
        let mut pick = self.rng.uniform() * total;
        let mut i = 0;
        for (k, (g, _)) in self.library.iter().enumerate() {
            pick -= mix_weight(self.config.mix, *g);
            i = k;
            if pick <= 0.0 {
                break;
            }
        }
        let (gesture, mut pose) = self.library[i];
        // Human variation around the library pose, along synergies as real
        // hands vary (joints move together, not independently): a common
        // curl of every finger, a smaller curl per finger, a common spread,
        // and the thumb's opposition and flexion. Pinches keep their contact.
        let k = if matches!(gesture, Gesture::Pinch(_) | Gesture::Tripod) {
            0.25
        } else {
            1.0
        };
        let common_curl = 0.12 * k * self.rng.normal();
        let spread = 0.05 * k * self.rng.normal();
        for (f, a) in pose.iter_mut().enumerate() {
            let range = if f == 0 { THUMB_RANGE } else { FINGER_RANGE };
            if f == 0 {
                a[0] += 0.08 * k * self.rng.normal();
                a[2] += 0.6 * common_curl + 0.05 * k * self.rng.normal();
                a[3] += 0.6 * common_curl;
            } else {
                let curl = common_curl + 0.04 * k * self.rng.normal();
                a[0] += curl;
                a[1] += spread * (2.5 - f as f64) / 1.5;
                a[2] += curl;
                // Synergy: the DIP follows the PIP.
                a[3] = 0.67 * a[2] + 0.02 * self.rng.normal();
            }
            for j in 0..4 {
                a[j] = a[j].clamp(range[j].0, range[j].1);
            }
        }
        self.to = pose;
        self.gesture = gesture;
        self.t_s = 0.0;
        self.move_s = self.rng.range(0.5, 1.2);
        self.hold_s = self.rng.range(0.3, 1.0);
    }

    /// The gesture being moved to or held.
    pub fn gesture(&self) -> Gesture {
        self.gesture
    }

    /// The current joint angles (no noise).
    pub fn pose(&self) -> HandPose {
        let u = min_jerk(self.t_s / self.move_s);
        let mut p = self.from;
        let time = self.frame as f64 / self.config.rate_hz;
        for f in 0..5 {
            let tremor = self.config.tremor_rad
                * (std::f64::consts::TAU * self.tremor_hz * time + self.tremor_phase[f]).sin();
            for j in 0..4 {
                p[f][j] += u * (self.to[f][j] - self.from[f][j]);
                if j != 1 {
                    p[f][j] += tremor;
                }
            }
        }
        p
    }

    /// The next frame: keypoints in the wrist frame, metres.
    pub fn next_frame(&mut self) -> Keypoints {
        let mut k = self.hand.keypoints(&self.pose());
        if self.config.noise_mm > 0.0 {
            let s = self.config.noise_mm * 1e-3;
            for p in k.iter_mut().skip(1) {
                *p += Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal()) * s;
            }
        }
        self.frame += 1;
        self.t_s += 1.0 / self.config.rate_hz;
        if let Some(every) = self.config.operator_every_s {
            let per = (every * self.config.rate_hz).round().max(1.0) as u64;
            if self.frame.is_multiple_of(per) {
                self.hand = HumanHand::sampled(&mut self.rng);
                self.library = self.hand.pose_library(&mut self.rng);
            }
        }
        if self.t_s > self.move_s + self.hold_s {
            self.pick_next();
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::keypoints::validate;

    #[test]
    fn frames_are_valid_human_hands_and_seeded() {
        let mut a = MotionGenerator::new(MotionConfig {
            seed: 7,
            ..Default::default()
        });
        let mut b = MotionGenerator::new(MotionConfig {
            seed: 7,
            ..Default::default()
        });
        let mut c = MotionGenerator::new(MotionConfig {
            seed: 8,
            ..Default::default()
        });
        let mut differs = false;
        for _ in 0..600 {
            let ka = a.next_frame();
            assert_eq!(ka, b.next_frame());
            differs |= ka != c.next_frame();
            assert_eq!(validate(&ka), Ok(()));
        }
        assert!(differs);
    }

    #[test]
    fn pinches_bring_the_thumb_to_the_finger() {
        let hand = HumanHand::reference();
        let mut rng = Rng::new(1);
        for (g, pose) in hand.pose_library(&mut rng) {
            if let Gesture::Pinch(f) = g {
                let k = hand.keypoints(&pose);
                let gap = (k[4] - k[finger_keypoints(f)[3]]).norm();
                assert!(gap < 0.02, "{f:?}: {gap}");
            }
        }
    }

    #[test]
    fn motion_is_smooth_without_noise() {
        let mut g = MotionGenerator::new(MotionConfig {
            seed: 3,
            tremor_rad: 0.0,
            ..Default::default()
        });
        let mut prev = g.next_frame();
        for _ in 0..900 {
            let k = g.next_frame();
            let step = (k[8] - prev[8]).norm();
            assert!(step < 0.02, "index tip jumped {step} m in one frame");
            prev = k;
        }
    }
}
