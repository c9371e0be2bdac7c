//! Real-looking keypoint clips and a scorer that reads only the output
//! joints (through the independent FK of `urdf_fk`).
//!
//! Clips: adult hands drawn from the anthropometric population (each clip its
//! own seed, so its own operators), moved by the motion generator and then
//! - `Detector`: seen by a video detector — skin landmarks at the finger
//!   bases, a random camera pose, left or right hand, MediaPipe-style
//!   output with jitter, wander and outliers, brought back through
//!   `from_mediapipe` (the frame itself computed from noisy points);
//! - `Glove`: a glove's joint centres with 1 mm of noise, palm-plane frame.
//!
//! Every frame keeps its clean truth in the same convention, so errors are
//! against what the hand did, not against the noise.

#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use retarget::Hand;
use retarget::HandModel;
use retarget::human::anthropometry::Population;
use retarget::human::detector::{Detector, DetectorNoise, to_camera};
use retarget::keypoints::{FingerName, Handedness, Keypoints, finger_keypoints, from_mediapipe};
use retarget::motion::{MotionConfig, MotionGenerator, MotionMix};
use retarget::rng::Rng;
use retarget::solver::{Outcome, RetargetConfig, Retargeter};

use super::urdf_fk::UrdfFk;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    Detector,
    Glove,
}

pub struct Frame {
    pub input: Keypoints,
    pub truth: Keypoints,
}

/// One clip: `seconds` at 30 Hz, operators changing every 20 s.
pub fn clip(source: Source, seed: u64, seconds: f64, mix: MotionMix) -> Vec<Frame> {
    let population = match source {
        Source::Detector => Population {
            mcp_shift: (0.15, 0.4),
            cmc_shift: (0.1, 0.35),
            ..Population::default()
        },
        Source::Glove => Population::joint_centres(),
    };
    let mut g = MotionGenerator::new(MotionConfig {
        seed,
        mix,
        population: Some(population),
        operator_every_s: Some(20.0),
        ..Default::default()
    });
    let mut rng = Rng::new(seed ^ 0xC0FFEE);
    let mut detector = Detector::new(DetectorNoise::default());
    let n = (seconds * 30.0) as usize;
    let mut out = Vec::with_capacity(n);
    let mut camera = (Rotation3::identity(), Vector3::zeros(), Handedness::Right);
    for i in 0..n {
        if i % 600 == 0 {
            camera = (
                Rotation3::from_euler_angles(
                    rng.range(-3.0, 3.0),
                    rng.range(-1.2, 1.2),
                    rng.range(-3.0, 3.0),
                ),
                Vector3::new(
                    rng.range(-0.2, 0.2),
                    rng.range(-0.2, 0.2),
                    rng.range(0.35, 0.7),
                ),
                if rng.uniform() < 0.5 {
                    Handedness::Right
                } else {
                    Handedness::Left
                },
            );
        }
        let k = g.next_frame();
        let frame = match source {
            Source::Detector => {
                let clean = to_camera(&k, &camera.0, camera.1, camera.2);
                let mut noisy = clean;
                detector.apply(&mut noisy, 30.0, &mut rng);
                let truth = from_mediapipe(&clean, camera.2).expect("frame");
                match from_mediapipe(&noisy, camera.2) {
                    Some(input) => Frame { input, truth },
                    None => continue,
                }
            }
            Source::Glove => {
                let truth = k;
                let mut input = k;
                for p in input.iter_mut().skip(1) {
                    *p += Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 1e-3;
                }
                Frame { input, truth }
            }
        };
        out.push(frame);
    }
    out
}

pub fn shared_hands() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/hands")
}

/// A vendor hand at human-to-robot scale 1.0.
pub fn vendor_hand(rel: &str) -> (Hand, PathBuf) {
    let path = shared_hands().join(rel);
    let model = HandModel::from_urdf_file(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut hand = Hand::new(model, None, &path).unwrap_or_else(|e| panic!("{e}"));
    hand.human_to_robot_scale = 1.0;
    (hand, path)
}

#[derive(Clone, Debug, Default)]
pub struct Score {
    pub frames: usize,
    pub tip_mean_mm: f64,
    pub tip_p95_mm: f64,
    pub tip_max_mm: f64,
    pub dir_mean_deg: f64,
    pub pinch_mean_mm: f64,
    pub pinch_count: usize,
    pub at_limit_fraction: f64,
    /// Mean ‖q_t − 2q_{t−1} + q_{t−2}‖, rad.
    pub jerk_rad: f64,
    pub solve_median_us: f64,
    /// Fingertip-frames more than 30 mm off.
    pub far_off: usize,
    /// Mean tip error per finger (thumb first), mm; NaN for a finger the
    /// hand does not map.
    pub tip_by_finger_mm: [f64; 5],
    /// Mean tip error against the input keypoints (as a real clip, which has
    /// no clean truth, is scored), mm.
    pub tip_vs_input_mean_mm: f64,
    /// p95 of the same, mm.
    pub tip_vs_input_p95_mm: f64,
    /// Mean distance of the input's tips from the truth's, mm: the detector's
    /// share, which no retargeter can take back.
    pub input_tip_noise_mm: f64,
    /// Mean robot − human tip vector per finger, wrist frame, mm.
    pub tip_bias_by_finger_mm: [Vector3<f64>; 5],
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Retargets `frames` with a fresh retargeter on `hand` and scores every
/// frame from the joints alone through `fk`, at scale 1.0, against the
/// clean truth.
pub fn score(hand: &Hand, urdf: &Path, config: &RetargetConfig, clips: &[Vec<Frame>]) -> Score {
    let fk = UrdfFk::new(urdf);
    let names: Vec<String> = hand.model.dofs.iter().map(|d| d.name.clone()).collect();
    let w = hand.wrist_from_root;
    let (mut tips, mut dirs, mut pinches, mut times, mut jerks) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut at_limit, mut joint_frames, mut frames) = (0usize, 0usize, 0usize);
    let mut by_finger = [(0.0, 0usize); 5];
    let mut bias = [Vector3::zeros(); 5];
    let (mut vs_input, mut noise) = (Vec::new(), Vec::new());
    for clip in clips {
        let mut r = Retargeter::new(hand.clone(), config.clone()).expect("retargeter");
        let mut history: Vec<Vec<f64>> = Vec::new();
        for f in clip {
            let Outcome::Solved(report) = r.solve(&f.input) else {
                continue;
            };
            frames += 1;
            times.push(report.solve_time_us);
            let q = r.q().to_vec();
            for (v, d) in q.iter().zip(&hand.model.dofs) {
                joint_frames += 1;
                if *v <= d.lower + 1e-3 || *v >= d.upper - 1e-3 {
                    at_limit += 1;
                }
            }
            if history.len() == 2 {
                let j: f64 = (0..q.len())
                    .map(|i| (q[i] - 2.0 * history[1][i] + history[0][i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                jerks.push(j);
                history.remove(0);
            }
            history.push(q.clone());
            let values: HashMap<String, f64> = names.iter().cloned().zip(q).collect();
            let mut robot = [None; 5];
            for finger in &hand.fingers {
                let tip_link = &hand.model.links[finger.tip_link].name;
                let dip_link = &hand.model.links[finger.dip_link].name;
                let tip_pose = fk.link_pose(tip_link, &values);
                let tip_root = tip_pose * nalgebra::Point3::from(Vector3::from(finger.tip_in_link));
                let tip = w.transform_point(&tip_root.coords);
                let dip = w.transform_point(&fk.link_pose(dip_link, &values).translation.vector);
                let idx = finger_keypoints(finger.name);
                let h_tip = f.truth[idx[3]];
                let e = (tip - h_tip).norm() * 1e3;
                tips.push(e);
                by_finger[finger.name.index()].0 += e;
                by_finger[finger.name.index()].1 += 1;
                bias[finger.name.index()] += (tip - h_tip) * 1e3;
                vs_input.push((tip - f.input[idx[3]]).norm() * 1e3);
                noise.push((f.input[idx[3]] - h_tip).norm() * 1e3);
                let (dh, dr) = (h_tip - f.truth[idx[2]], tip - dip);
                let c = dh.normalize().dot(&dr.normalize()).clamp(-1.0, 1.0);
                dirs.push(c.acos().to_degrees());
                robot[finger.name.index()] = Some(tip);
            }
            if let Some(thumb) = robot[0] {
                for slot in 1..5 {
                    let Some(tip) = robot[slot] else { continue };
                    let human =
                        (f.truth[finger_keypoints(FingerName::ALL[slot])[3]] - f.truth[4]).norm();
                    if human < 0.030 {
                        pinches.push(((tip - thumb).norm() - human).abs() * 1e3);
                    }
                }
            }
        }
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let far_off = tips.iter().filter(|&&e| e > 30.0).count();
    Score {
        frames,
        tip_mean_mm: mean(&tips),
        tip_max_mm: tips.iter().copied().fold(0.0, f64::max),
        dir_mean_deg: mean(&dirs),
        pinch_mean_mm: mean(&pinches),
        pinch_count: pinches.len(),
        at_limit_fraction: at_limit as f64 / joint_frames.max(1) as f64,
        jerk_rad: mean(&jerks),
        solve_median_us: percentile(&mut times, 0.5),
        far_off,
        tip_vs_input_mean_mm: mean(&vs_input),
        tip_vs_input_p95_mm: percentile(&mut vs_input, 0.95),
        input_tip_noise_mm: mean(&noise),
        tip_bias_by_finger_mm: {
            let mut b = bias;
            for (v, (_, n)) in b.iter_mut().zip(&by_finger) {
                *v /= (*n).max(1) as f64;
            }
            b
        },
        tip_by_finger_mm: by_finger.map(|(s, n)| if n == 0 { f64::NAN } else { s / n as f64 }),
        tip_p95_mm: percentile(&mut tips, 0.95),
    }
}

impl std::fmt::Display for Score {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames: tip {:.1} mm mean, {:.1} p95, {:.1} max ({} > 30 mm); direction {:.1}°; \
             pinch gap {:.1} mm ({} pinch finger-frames); at a limit {:.1} %; jerk {:.4} rad; \
             solve median {:.1} µs; tip by finger {:.1?} mm; against the input {:.1} mm mean, \
             {:.1} p95 (input off the truth by {:.1} mm)",
            self.frames,
            self.tip_mean_mm,
            self.tip_p95_mm,
            self.tip_max_mm,
            self.far_off,
            self.dir_mean_deg,
            self.pinch_mean_mm,
            self.pinch_count,
            100.0 * self.at_limit_fraction,
            self.jerk_rad,
            self.solve_median_us,
            self.tip_by_finger_mm,
            self.tip_vs_input_mean_mm,
            self.tip_vs_input_p95_mm,
            self.input_tip_noise_mm
        )
    }
}
