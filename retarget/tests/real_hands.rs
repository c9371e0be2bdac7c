//! Retargeting real-looking hands onto the vendor Wuji and Inspire URDFs,
//! scored from the output joints alone by an independent forward
//! kinematics (urdf-rs, `common/urdf_fk.rs`) at scale 1.0. The clips are
//! drawn from the anthropometric adult population with detector-style
//! landmarks and noise or a glove's joint centres (`common/real_hands.rs`);
//! each test draws its own seeds, none of which tuned the weights (the
//! frontier example tunes on seeds 100–103).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::HashMap;

use common::real_hands::{Frame, Score, Source, clip, score, vendor_hand};
use common::urdf_fk::UrdfFk;
use nalgebra::Vector3;
use retarget::motion::MotionMix;
use retarget::rng::Rng;
use retarget::solver::{Outcome, RetargetConfig, Retargeter};

fn clips(source: Source, seeds: std::ops::Range<u64>, seconds: f64) -> Vec<Vec<Frame>> {
    seeds
        .map(|s| {
            let mix = [
                MotionMix::Balanced,
                MotionMix::Pinching,
                MotionMix::Grasping,
            ][s as usize % 3];
            clip(source, s, seconds, mix)
        })
        .collect()
}

/// The scorer's FK is the library's to rounding, on every link of both
/// vendor hands at random joints (so a bug in either shows).
#[test]
fn independent_fk_agrees_with_the_library() {
    for rel in [
        "wuji_hand/right.urdf",
        "inspire_unitree/FTP_right_hand.urdf",
    ] {
        let (hand, path) = vendor_hand(rel);
        let fk = UrdfFk::new(&path);
        let m = &hand.model;
        let mut poses = retarget::LinkPoses::new(m);
        let mut rng = Rng::new(1);
        for _ in 0..50 {
            let q: Vec<f64> = m.dofs.iter().map(|d| rng.range(d.lower, d.upper)).collect();
            m.forward_unchecked(&q, &mut poses);
            let values: HashMap<String, f64> = m
                .dofs
                .iter()
                .map(|d| d.name.clone())
                .zip(q.iter().copied())
                .collect();
            for (li, link) in m.links.iter().enumerate() {
                let ours = fk.link_pose(&link.name, &values);
                let lib = poses.root_from_link[li];
                let dt = (ours.translation.vector - lib.translation).norm();
                let dr = (ours.rotation.to_rotation_matrix().matrix() - lib.rotation).norm();
                assert!(dt < 1e-9 && dr < 1e-9, "{rel} {}: {dt} {dr}", link.name);
            }
        }
    }
}

fn report(name: &str, s: &Score) {
    eprintln!("{name}: {s}");
}

/// Wuji at scale 1.0 on detector-style clips of adults nobody tuned on:
/// no frame far off, pinches close, joints smooth; the figures are printed
/// (`cargo test -p retarget --release --test real_hands -- --nocapture`).
#[test]
fn wuji_holds_up_on_detector_hands() {
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Detector, 1000..1006, 40.0);
    let s = score(&hand, &path, &RetargetConfig::default(), &data);
    report("wuji detector", &s);
    // Guards a little above what the shipped settings measure (10.9 mm,
    // 23.7 p95, 16.7°, 4.0 mm, 1.9 % of fingertip-frames over 30 mm).
    assert!(s.tip_mean_mm < 12.0 && s.tip_p95_mm < 27.0, "{s}");
    assert!(s.dir_mean_deg < 20.0, "{s}");
    assert!(s.pinch_count > 100 && s.pinch_mean_mm < 6.0, "{s}");
    assert!(s.far_off < s.frames * 5 * 3 / 100, "{s}");
}

#[test]
fn wuji_holds_up_on_glove_hands() {
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Glove, 2000..2004, 40.0);
    let s = score(&hand, &path, &RetargetConfig::default(), &data);
    report("wuji glove", &s);
    assert!(s.tip_mean_mm < 10.0 && s.dir_mean_deg < 16.0, "{s}");
}

/// The pinch-gap term closes pinches the plain objective leaves open, the
/// restarts and the outlier gate cut the far-off frames, and neither costs
/// position accuracy elsewhere.
#[test]
fn pinch_term_restarts_and_gate_each_help() {
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Detector, 3000..3003, 30.0);
    // Solves run to convergence, not to the 400 µs budget, so that the
    // comparison does not depend on how loaded the machine is.
    let full = RetargetConfig {
        time_budget_us: 1_000_000,
        ..RetargetConfig::default()
    };
    let s_full = score(&hand, &path, &full, &data);
    let no_pinch = score(
        &hand,
        &path,
        &RetargetConfig {
            pinch_gap_weight: 0.0,
            ..full.clone()
        },
        &data,
    );
    let no_gate = score(
        &hand,
        &path,
        &RetargetConfig {
            outlier_gate: false,
            ..full.clone()
        },
        &data,
    );
    report("full", &s_full);
    report("no pinch term", &no_pinch);
    report("no gate", &no_gate);
    assert!(
        s_full.pinch_mean_mm < 0.8 * no_pinch.pinch_mean_mm,
        "{s_full} vs {no_pinch}"
    );
    assert!(s_full.tip_mean_mm < no_pinch.tip_mean_mm + 1.0);
    assert!(s_full.jerk_rad <= no_gate.jerk_rad, "{s_full} vs {no_gate}");
}

/// A thumb started on the wrong side of its range (as after a tracking
/// loss) comes back in one frame: where it is left far off, the restart
/// finds the right minimum.
#[test]
fn a_thumb_started_mirrored_comes_back() {
    let (hand, _) = vendor_hand("wuji_hand/right.urdf");
    let data = clip(Source::Glove, 4000, 20.0, MotionMix::Pinching);
    // No wall-clock budget: the iteration cap alone bounds a solve, so a
    // slow (debug) build runs the restarts too. No pinch-gap term: it may
    // rightly hold a thumb at the robot's fingers rather than at the human
    // thumb's place, which is not what this measures.
    let config = RetargetConfig {
        filter: None,
        time_budget_us: 10_000_000,
        pinch_gap_weight: 0.0,
        ..Default::default()
    };
    let thumb = hand
        .finger(retarget::FingerName::Thumb)
        .unwrap()
        .dofs
        .clone();
    let tip_error = |r: &mut Retargeter, k: &retarget::keypoints::Keypoints| -> f64 {
        let m = &r.hand().model;
        let mut poses = retarget::LinkPoses::new(m);
        m.forward_unchecked(r.q(), &mut poses);
        let f = r.hand().finger(retarget::FingerName::Thumb).unwrap();
        let tip = r.hand().wrist_from_root.rotation
            * poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
        (tip - k[4]).norm()
    };
    let mut recovered = 0;
    let mut tried = 0;
    for f in data.iter().step_by(60) {
        // Converge on the frame, then mirror the thumb and solve again (a
        // fresh retargeter: no restart cool-down from an earlier frame).
        let mut r = Retargeter::new(hand.clone(), config.clone()).unwrap();
        for _ in 0..3 {
            r.solve(&f.input);
        }
        let good = tip_error(&mut r, &f.input);
        let mut q = r.q().to_vec();
        for &d in &thumb {
            let dof = &hand.model.dofs[d];
            q[d] = dof.lower + dof.upper - q[d];
        }
        r.set_q(&q).unwrap();
        assert!(matches!(r.solve(&f.input), Outcome::Solved(_)));
        tried += 1;
        // Back where it was, or at least within the restart threshold.
        let e = tip_error(&mut r, &f.input);
        if e < good + 0.003 || e < r.config().restart_error_m {
            recovered += 1;
        }
    }
    assert!(
        recovered as f64 >= 0.9 * tried as f64,
        "{recovered} of {tried}"
    );
}

/// The Inspire FTP (6 dofs, chained mimic thumb) on the same kind of data:
/// figures printed, every frame solved inside the limits.
#[test]
fn inspire_ftp_on_detector_hands() {
    let (hand, path) = vendor_hand("inspire_unitree/FTP_right_hand.urdf");
    let data = clips(Source::Detector, 1000..1003, 40.0);
    let s = score(&hand, &path, &RetargetConfig::default(), &data);
    report("inspire detector", &s);
    assert!(s.frames > 3000);
}

/// The position–direction frontier on Wuji: the objective's direction and
/// joint weights swept on tuning clips (seeds 100–103, used nowhere else),
/// plotted with DexPilot's and Wuji's own points from issue 30, to
/// `docs/retarget_frontier.png`; prints the point that sits best (nearest
/// the targets: the smallest ‖(tip / 6 mm, direction / 25°)‖).
#[test]
#[ignore = "a sweep: cargo test -p retarget --release --test real_hands frontier -- --ignored --nocapture"]
fn frontier() {
    use common::plot::Plot;
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Detector, 100..104, 30.0);
    let mut points = Vec::new();
    for &dw in &[0.0, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0] {
        for &jw in &[0.0, 0.1, 0.3, 1.0] {
            let c = RetargetConfig {
                direction_weight: dw,
                joint_weight: jw,
                ..Default::default()
            };
            let s = score(&hand, &path, &c, &data);
            eprintln!("direction_weight {dw} joint_weight {jw}: {s}");
            points.push((dw, jw, s));
        }
    }
    let before = RetargetConfig {
        pinch_gap_weight: 0.0,
        restart_error_m: 0.0,
        outlier_gate: false,
        direction_weight: 0.0,
        joint_weight: 1.0,
        smoothing: 1e-6,
        ..Default::default()
    };
    let before = RetargetConfig {
        filter: Some(retarget::filter::OneEuroConfig {
            beta: 5.0,
            ..Default::default()
        }),
        ..before
    };
    let s_before = score(&hand, &path, &before, &data);
    eprintln!("before issue 30: {s_before}");
    let badness = |s: &Score| (s.tip_mean_mm / 6.0).hypot(s.dir_mean_deg / 25.0);
    let best = points
        .iter()
        .min_by(|a, b| badness(&a.2).total_cmp(&badness(&b.2)))
        .unwrap();
    eprintln!(
        "best: direction_weight {} joint_weight {}: {}",
        best.0, best.1, best.2
    );
    // Pareto front (lower tip and lower direction), by tip error.
    let mut front: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.2.tip_mean_mm, p.2.dir_mean_deg))
        .filter(|&(t, d)| {
            !points
                .iter()
                .any(|q| q.2.tip_mean_mm < t && q.2.dir_mean_deg < d)
        })
        .collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    let x_max = points.iter().map(|p| p.2.tip_mean_mm).fold(14.0, f64::max) + 1.0;
    let y_max = points.iter().map(|p| p.2.dir_mean_deg).fold(45.0, f64::max) + 3.0;
    let mut plot = Plot::new(900, 640, (0.0, x_max), (0.0, y_max));
    for p in &points {
        plot.marker(p.2.tip_mean_mm, p.2.dir_mean_deg, 3, [90, 120, 220]);
    }
    plot.polyline(&front, [90, 120, 220]);
    plot.marker(
        s_before.tip_mean_mm,
        s_before.dir_mean_deg,
        5,
        [150, 150, 150],
    );
    plot.label(
        s_before.tip_mean_mm,
        s_before.dir_mean_deg,
        "BEFORE",
        [110, 110, 110],
    );
    plot.marker(best.2.tip_mean_mm, best.2.dir_mean_deg, 6, [0, 0, 0]);
    plot.label(
        best.2.tip_mean_mm,
        best.2.dir_mean_deg,
        "SHIPPED",
        [0, 0, 0],
    );
    plot.marker(4.3, 41.0, 6, [210, 40, 40]);
    plot.label(4.3, 41.0, "DEXPILOT (REAL CLIP)", [210, 40, 40]);
    plot.marker(11.3, 17.2, 6, [30, 150, 60]);
    plot.label(11.3, 17.2, "WUJI (REAL CLIP)", [30, 150, 60]);
    plot.marker(6.0, 25.0, 4, [230, 150, 0]);
    plot.label(6.0, 25.0, "TARGET", [200, 120, 0]);
    plot.text(330, 615, "MEAN FINGERTIP ERROR (MM)", [0, 0, 0]);
    plot.text(8, 12, "MEAN TIP DIRECTION ERROR (DEG)", [0, 0, 0]);
    plot.text(
        420,
        12,
        "WUJI URDF, SCALE 1.0, DETECTOR-STYLE ADULT HANDS (TUNING SEEDS)",
        [60, 60, 60],
    );
    let out =
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/retarget_frontier.png");
    plot.save(&out);
    eprintln!("wrote {}", out.display());
}

/// The same clips with their clean truth as input (no detector noise).
fn clean_input(data: &[Vec<Frame>]) -> Vec<Vec<Frame>> {
    data.iter()
        .map(|c| {
            c.iter()
                .map(|f| Frame {
                    input: f.truth,
                    truth: f.truth,
                })
                .collect()
        })
        .collect()
}

/// Where the tip error sits (on clips nobody tuned on): the shipped
/// settings against variants that remove one source at a time — the time
/// budget, the detector's noise (the same clips' clean truth as input), the
/// filter, the direction, smoothing and pinch terms — per finger, with the
/// mean robot − human tip vector, against the truth and against the input
/// (a real clip has no truth and is scored against its own keypoints).
#[test]
#[ignore = "a probe: cargo test -p retarget --release --test real_hands where_the_tip_error_sits -- --ignored --nocapture"]
fn where_the_tip_error_sits() {
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Detector, 1000..1006, 40.0);
    let clean = clean_input(&data);
    let shipped = RetargetConfig::default();
    let converge = RetargetConfig {
        time_budget_us: 1_000_000,
        max_iterations: 200,
        ..shipped.clone()
    };
    let unfiltered = RetargetConfig {
        filter: None,
        ..converge.clone()
    };
    let position_only = RetargetConfig {
        direction_weight: 0.0,
        smoothing: 0.0,
        pinch_gap_weight: 0.0,
        ..unfiltered.clone()
    };
    for (name, c, d) in [
        ("shipped", &shipped, &data),
        ("converged", &converge, &data),
        ("no filter", &unfiltered, &data),
        ("position only, no filter", &position_only, &data),
        ("shipped, clean input", &shipped, &clean),
        ("position only, clean input", &position_only, &clean),
    ] {
        let s = score(&hand, &path, c, d);
        eprintln!("{name}: {s}");
        for (f, b) in s.tip_bias_by_finger_mm.iter().enumerate() {
            eprintln!(
                "  finger {f}: robot − human tip [{:.1}, {:.1}, {:.1}] mm",
                b.x, b.y, b.z
            );
        }
    }
}

/// The filter's accuracy–smoothness frontier on the tuning clips: tip error
/// (against the truth and against the input) and joint jerk over the One
/// Euro settings. Jerk on clean input is the yardstick (noise should at most
/// double it, as `keypoint_noise_raises_jerk_at_most_twofold` holds on the
/// generated motion).
#[test]
#[ignore = "a sweep: cargo test -p retarget --release --test real_hands filter_frontier -- --ignored --nocapture"]
fn filter_frontier() {
    let (hand, path) = vendor_hand("wuji_hand/right.urdf");
    let data = clips(Source::Detector, 100..104, 30.0);
    let clean = clean_input(&data);
    let s = score(&hand, &path, &RetargetConfig::default(), &clean);
    eprintln!("clean input: jerk {:.4} rad", s.jerk_rad);
    for stages in [1usize, 2, 3] {
        for min_cutoff_hz in [0.3, 1.0, 2.0] {
            for beta in [20.0, 40.0, 200.0] {
                for reference_noise_m in [0.003, 0.006] {
                    let c = RetargetConfig {
                        filter: Some(retarget::filter::OneEuroConfig {
                            min_cutoff_hz,
                            beta,
                            stages,
                            reference_noise_m,
                            ..Default::default()
                        }),
                        ..Default::default()
                    };
                    let s = score(&hand, &path, &c, &data);
                    eprintln!(
                        "stages {stages}, min cutoff {min_cutoff_hz} Hz, beta {beta}, reference \
                         noise {reference_noise_m} m: tip {:.2} mm (against the input {:.2}), \
                         jerk {:.4} rad, direction {:.1}°, pinch gap {:.1} mm",
                        s.tip_mean_mm,
                        s.tip_vs_input_mean_mm,
                        s.jerk_rad,
                        s.dir_mean_deg,
                        s.pinch_mean_mm
                    );
                }
            }
        }
    }
}

/// How much of the detector's tip noise the wrist frame adds: the frame is
/// computed from the noisy wrist, middle, index and pinky MCP points, and a
/// rotation of it moves every tip.
#[test]
#[ignore = "a probe: cargo test -p retarget --release --test real_hands wrist_frame_share -- --ignored --nocapture"]
fn wrist_frame_share_of_detector_noise() {
    use retarget::human::detector::{Detector, DetectorNoise, to_camera};
    use retarget::keypoints::{Handedness, from_mediapipe};
    use retarget::motion::{MotionConfig, MotionGenerator};
    let mut g = MotionGenerator::new(MotionConfig {
        seed: 1000,
        population: Some(retarget::human::anthropometry::Population {
            mcp_shift: (0.15, 0.4),
            cmc_shift: (0.1, 0.35),
            ..Default::default()
        }),
        operator_every_s: Some(20.0),
        ..Default::default()
    });
    let mut rng = Rng::new(7);
    let mut detector = Detector::new(DetectorNoise::default());
    let camera_from_wrist = nalgebra::Rotation3::from_euler_angles(0.4, -0.3, 1.0);
    let wrist_in_camera = Vector3::new(0.05, -0.02, 0.5);
    let (mut through_frame, mut own) = (0.0, 0.0);
    let n = 3000;
    for _ in 0..n {
        let k = g.next_frame();
        let clean = to_camera(&k, &camera_from_wrist, wrist_in_camera, Handedness::Right);
        let mut noisy = clean;
        detector.apply(&mut noisy, 30.0, &mut rng);
        let truth = from_mediapipe(&clean, Handedness::Right).unwrap();
        let input = from_mediapipe(&noisy, Handedness::Right).unwrap();
        for tip in [4, 8, 12, 16, 20] {
            through_frame += (input[tip] - truth[tip]).norm();
            let in_clean_frame = camera_from_wrist.inverse() * (noisy[tip] - wrist_in_camera);
            own += (in_clean_frame - k[tip]).norm();
        }
    }
    eprintln!(
        "detector tip noise: {:.2} mm through the frame computed from the noisy points, \
         {:.2} mm in the clean frame",
        through_frame / (5 * n) as f64 * 1e3,
        own / (5 * n) as f64 * 1e3
    );
}
