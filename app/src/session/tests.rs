#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use devices::{GloveSample, TrackerSample};
use proptest::prelude::*;

use super::sim::{Cameras, InputSource, SimSetup, SimTask};
use super::workflow::{RecCommand, RecState, Workflow};
use super::*;

const PASS: u8 = 0;
const SILENT: u8 = 1;
const NAN: u8 = 2;

/// A glove or tracker that can be silenced or made to send NaN.
struct Faulty<D> {
    inner: D,
    mode: Arc<AtomicU8>,
}

impl<G: Glove> Glove for Faulty<G> {
    fn name(&self) -> &str {
        "faulty glove"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        let s = self.inner.poll()?;
        Ok(match self.mode.load(Ordering::SeqCst) {
            SILENT => None,
            NAN => s.map(|mut s| {
                s.keypoints_in_wrist[7].y = f64::NAN;
                s
            }),
            _ => s,
        })
    }
}

impl<T: Tracker> Tracker for Faulty<T> {
    fn name(&self) -> &str {
        "faulty tracker"
    }
    fn poll(&mut self) -> devices::Result<Option<TrackerSample>> {
        let s = self.inner.poll()?;
        Ok(match self.mode.load(Ordering::SeqCst) {
            SILENT => None,
            _ => s,
        })
    }
}

struct Rig {
    session: Session,
    glove: Arc<AtomicU8>,
    tracker: Arc<AtomicU8>,
    setup: SimSetup,
}

fn rig(hand: &str) -> Rig {
    let setup = SimSetup::build(&SimTask {
        hand: hand.into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    })
    .unwrap();
    let mut devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    let glove = Arc::new(AtomicU8::new(PASS));
    let tracker = Arc::new(AtomicU8::new(PASS));
    devices.glove = Box::new(Faulty {
        inner: devices.glove,
        mode: glove.clone(),
    });
    devices.tracker = Box::new(Faulty {
        inner: devices.tracker,
        mode: tracker.clone(),
    });
    let session = setup
        .session(devices, false, SessionConfig::default())
        .unwrap();
    Rig {
        session,
        glove,
        tracker,
        setup,
    }
}

fn run_s(s: &mut Session, seconds: f64) {
    let end = s.now_ns() + (seconds * 1e9) as u64;
    s.run_until(end, |_| {}).unwrap();
}

fn in_limits(hand: &retarget::Hand, q: &[f64]) -> bool {
    q.iter()
        .zip(&hand.model.dofs)
        .all(|(v, d)| v.is_finite() && *v >= d.lower - 1e-9 && *v <= d.upper + 1e-9)
}

#[test]
fn a_silent_glove_holds_the_last_safe_command_and_recovers() {
    let mut r = rig("inspire");
    run_s(&mut r.session, 3.0);
    assert!(!r.session.safety().glove_timeout);
    let held = r.session.q_ref().to_vec();
    r.glove.store(SILENT, Ordering::SeqCst);
    run_s(&mut r.session, 0.05);
    assert!(
        !r.session.safety().glove_timeout,
        "50 ms is inside the watchdog"
    );
    run_s(&mut r.session, 0.5);
    assert!(r.session.safety().glove_timeout);
    assert_eq!(r.session.q_ref(), held.as_slice());
    assert!(in_limits(r.session.hand(), r.session.q_cmd()));
    assert_eq!(r.session.stats().glove.timeouts, 1);
    r.glove.store(PASS, Ordering::SeqCst);
    run_s(&mut r.session, 0.3);
    assert!(!r.session.safety().glove_timeout);
    assert_ne!(
        r.session.q_ref(),
        held.as_slice(),
        "the glove drives the hand again"
    );
}

#[test]
fn nan_keypoints_are_refused_counted_and_never_reach_the_hand() {
    let mut r = rig("inspire");
    run_s(&mut r.session, 2.0);
    let held = r.session.q_ref().to_vec();
    let faults = r.session.stats().glove.faults;
    r.glove.store(NAN, Ordering::SeqCst);
    for _ in 0..10 {
        r.session.step().unwrap();
        assert_eq!(r.session.q_ref(), held.as_slice());
        assert!(in_limits(r.session.hand(), r.session.q_cmd()));
    }
    assert!(r.session.stats().glove.faults >= faults + 10);
    assert_eq!(
        r.session.stats().glove.last_error,
        Some("non-finite keypoints")
    );
}

#[test]
fn a_silent_tracker_holds_the_arm_and_it_resumes_without_a_jump() {
    let mut r = rig("inspire");
    run_s(&mut r.session, 1.0);
    r.tracker.store(SILENT, Ordering::SeqCst);
    run_s(&mut r.session, 0.3);
    assert!(r.session.safety().tracker_timeout);
    let held = r.session.arm_state().unwrap().ee_in_world;
    run_s(&mut r.session, 0.5);
    let still = r.session.arm_state().unwrap().ee_in_world;
    assert!((held.translation.vector - still.translation.vector).norm() < 1e-3);
    r.tracker.store(PASS, Ordering::SeqCst);
    r.session.step().unwrap();
    let target = r.session.arm_state().unwrap().target_in_world;
    // The operator kept moving while the tracker was out; the arm continues
    // from where it held, not from the operator's new place.
    assert!((target.translation.vector - still.translation.vector).norm() < 0.01);
    assert!(!r.session.safety().tracker_timeout);
}

#[test]
fn e_stop_opens_the_hand_and_stops_the_arm_until_released() {
    let mut r = rig("inspire");
    run_s(&mut r.session, 4.0); // grasping
    r.session.apply(&SessionCommand::EStop).unwrap();
    run_s(&mut r.session, 1.5);
    let rest = r.session.hand().model.rest_configuration();
    for (q, q0) in r.session.hand_state().q_rad.iter().zip(&rest) {
        assert!((q - q0).abs() < 0.05, "open: {q} vs {q0}");
    }
    assert_eq!(r.session.q_cmd(), rest.as_slice());
    let a = r.session.arm_state().unwrap().ee_in_world;
    run_s(&mut r.session, 0.5);
    let b = r.session.arm_state().unwrap().ee_in_world;
    assert!((a.translation.vector - b.translation.vector).norm() < 1e-4);
    assert!(r.session.safety().estop);
    r.session.apply(&SessionCommand::ReleaseEStop).unwrap();
    r.session.step().unwrap();
    let c = r.session.arm_state().unwrap().target_in_world;
    assert!(
        (c.translation.vector - b.translation.vector).norm() < 0.01,
        "no jump"
    );
    assert!(!r.session.safety().estop);
}

#[test]
fn the_keyboard_clutch_holds_the_arm_and_release_does_not_jump() {
    let mut r = rig("inspire");
    run_s(&mut r.session, 1.0);
    r.session.apply(&SessionCommand::Clutch(true)).unwrap();
    r.session.step().unwrap();
    let held = r.session.arm_state().unwrap().target_in_world;
    run_s(&mut r.session, 1.0);
    let t = r.session.arm_state().unwrap().target_in_world;
    assert_eq!(held.translation.vector, t.translation.vector);
    assert!(r.session.safety().clutch);
    r.session.apply(&SessionCommand::Clutch(false)).unwrap();
    r.session.step().unwrap();
    let after = r.session.arm_state().unwrap().target_in_world;
    assert!((after.translation.vector - held.translation.vector).norm() < 0.005);
}

#[test]
fn live_settings_outside_the_validated_ranges_are_refused() {
    let mut r = rig("inspire");
    let before = r.session.compliant_params();
    let e = r
        .session
        .apply(&SessionCommand::SetForceTarget(50.0))
        .unwrap_err();
    assert!(format!("{e:#}").contains("[0, 20] N"), "{e:#}");
    assert_eq!(r.session.compliant_params(), before);
    r.session
        .apply(&SessionCommand::SetForceTarget(3.5))
        .unwrap();
    assert_eq!(r.session.compliant_params().force_target_n, 3.5);
    let e = r
        .session
        .apply(&SessionCommand::SetGains {
            kp_rad_per_nm: f64::NAN,
            ki_rad_per_nm_s: 1.0,
            kd_rad_s_per_nm: 0.0,
        })
        .unwrap_err();
    assert!(format!("{e:#}").contains("kp"), "{e:#}");
    // Gains inside the ranges but unstable at the session's rate (the gains
    // shipped before: k_p 0.05, k_i 1.0 limit-cycle at 20 Hz) are refused.
    let e = r
        .session
        .apply(&SessionCommand::SetGains {
            kp_rad_per_nm: 0.05,
            ki_rad_per_nm_s: 1.0,
            kd_rad_s_per_nm: 0.0,
        })
        .unwrap_err();
    assert!(format!("{e:#}").contains("stability condition"), "{e:#}");
    // A bad rate is refused at construction.
    let setup = &r.setup;
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    let e = Session::new(
        setup.hand.clone(),
        devices,
        Box::new(SimClock::fast(setup.sim.clone())),
        SessionConfig {
            rate_hz: 900.0,
            ..SessionConfig::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("[1, 500]"), "{e}");
}

#[test]
fn every_stage_is_timed_and_the_glove_latency_is_measured() {
    let mut r = rig("wuji");
    run_s(&mut r.session, 1.0);
    let st = r.session.stats();
    assert_eq!(st.ticks, 20);
    for k in Stage::ALL {
        assert_eq!(st.stage_us[k as usize].count(), st.ticks, "{}", k.name());
    }
    assert!(st.glove_to_command_us.count() >= 20);
    assert!(st.glove_to_command_us.summary().unwrap().p99 > 0.0);
    assert_eq!(st.overruns, 0, "a simulated clock never overruns");
    let id = r.session.calibration_id();
    assert!(id.starts_with("wuji") && id != UNCALIBRATED, "{id}");
}

#[test]
fn the_workflow_saves_discards_counts_and_waits_for_the_reset() {
    let dir = std::env::temp_dir().join(format!("dexstudio-wf-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut r = rig("inspire");
    let mut w = Workflow::new(&dir, "inspire", "pick_place", "guava", 50).unwrap();
    assert_eq!(w.quota_label(), "0 / 50 inspire · pick_place");
    w.apply(&mut r.session, RecCommand::Start).unwrap();
    assert!(w.apply(&mut r.session, RecCommand::Start).is_err());
    run_s(&mut r.session, 1.0);
    let saved = w
        .apply(&mut r.session, RecCommand::Save(recorder::Outcome::Success))
        .unwrap()
        .unwrap();
    assert!(saved.path.exists() && saved.messages > 200, "{saved:?}");
    assert_eq!(saved.dropped, 0);
    assert_eq!(w.quota_label(), "1 / 50 inspire · pick_place");
    w.reset_s = 2.0;
    w.apply(&mut r.session, RecCommand::Start).unwrap();
    run_s(&mut r.session, 0.5);
    let discarded = r.session.recording_path().unwrap().to_path_buf();
    w.apply(&mut r.session, RecCommand::Discard).unwrap();
    assert!(!discarded.exists());
    assert!(matches!(w.state, RecState::Resetting { .. }));
    let e = w.apply(&mut r.session, RecCommand::Start).unwrap_err();
    assert!(e.to_string().contains("reset"), "{e}");
    run_s(&mut r.session, 2.1);
    w.apply(&mut r.session, RecCommand::Start).unwrap();
    w.apply(&mut r.session, RecCommand::Save(recorder::Outcome::Failure))
        .unwrap();
    // Counted again from disk: one success, one failure.
    let mut again = Workflow::new(&dir, "inspire", "pick_place", "guava", 50).unwrap();
    again.recount().unwrap();
    assert_eq!(again.successes, 1);
    let episodes = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        })
        .count();
    assert_eq!(episodes, 2);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A glove that replays arbitrary frames.
struct Frames {
    frames: Vec<retarget::keypoints::Keypoints>,
    i: usize,
}

impl Glove for Frames {
    fn name(&self) -> &str {
        "frames"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        let f = self.frames.get(self.i).copied();
        self.i += 1;
        Ok(f.map(|k| GloveSample {
            t_ns: self.i as u64,
            keypoints_in_wrist: k,
        }))
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// Whatever the glove sends (garbage, huge values, NaN), the command
    /// the hand gets is finite and inside its joint limits.
    #[test]
    fn commands_stay_inside_the_joint_limits(
        values in proptest::collection::vec(
            prop_oneof![-2.0f64..2.0, Just(f64::NAN), Just(f64::INFINITY), Just(1e9)],
            63 * 6,
        ),
    ) {
        let setup = SimSetup::build(&SimTask {
            hand: "inspire".into(),
            ..SimTask::default()
        })
        .unwrap();
        let mut devices = setup.devices(&InputSource::Scripted, Cameras::None).unwrap();
        let frames = values
            .chunks(63)
            .map(|c| {
                let mut k = [nalgebra::Vector3::zeros(); retarget::keypoints::N_KEYPOINTS];
                for (i, p) in k.iter_mut().enumerate() {
                    *p = nalgebra::Vector3::new(c[3 * i], c[3 * i + 1], c[3 * i + 2]) * 0.1;
                }
                k
            })
            .collect();
        devices.glove = Box::new(Frames { frames, i: 0 });
        let mut s = Session::new(
            setup.hand.clone(),
            devices,
            Box::new(SimClock::fast(setup.sim.clone())),
            SessionConfig::default(),
        )
        .unwrap();
        for _ in 0..6 {
            s.step().unwrap();
            prop_assert!(in_limits(s.hand(), s.q_cmd()));
            prop_assert!(in_limits(s.hand(), s.q_ref()));
        }
    }
}

/// A hand with no shipped calibration runs position control (τ reads 0, the
/// controller never retreats, the episode says so) unless the session asks
/// for the synthetic G_h with `uncalibrated`; either way it is not
/// reported as calibrated.
#[test]
fn a_hand_without_calibration_needs_uncalibrated_to_run_the_controller() {
    let setup = SimSetup::build(&SimTask {
        hand: "wuji".into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    })
    .unwrap();
    for (uncalibrated, id) in [(false, NO_CALIBRATION), (true, UNCALIBRATED)] {
        let devices = setup
            .devices(&InputSource::Scripted, Cameras::None)
            .unwrap();
        // The wuji model under a name no calibration is shipped for.
        let mut s = Session::new(
            setup.hand.clone().with_name("my_new_hand"),
            devices,
            Box::new(SimClock::fast(setup.sim.clone())),
            SessionConfig {
                uncalibrated,
                ..SessionConfig::default()
            },
        )
        .unwrap();
        assert_eq!(s.calibration_id(), id);
        assert!(!s.is_calibrated());
        // Into the grasp: with position control nothing reads as load.
        run_s(&mut s, 5.0);
        if !uncalibrated {
            assert!(s.output().tau_nm.iter().all(|t| *t == 0.0));
            assert!(s.output().retreat_rad.iter().all(|r| *r == 0.0));
        }
    }
    // The shipped hand is calibrated.
    assert!(rig("wuji").session.is_calibrated());
}

/// A glove that sends the same keypoints every tick.
struct Repeat(retarget::keypoints::Keypoints, u64);

impl Glove for Repeat {
    fn name(&self) -> &str {
        "repeat"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        self.1 += 1;
        Ok(Some(GloveSample {
            t_ns: self.1,
            keypoints_in_wrist: self.0,
        }))
    }
}

/// A tracker that never sends (the arm is held).
struct Silent;

impl Tracker for Silent {
    fn name(&self) -> &str {
        "silent"
    }
    fn poll(&mut self) -> devices::Result<Option<TrackerSample>> {
        Ok(None)
    }
}

fn guava_setup(hand: &str) -> SimSetup {
    SimSetup::build(&SimTask {
        hand: hand.into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    })
    .unwrap()
}

/// A session on a fresh guava world driven by `source`.
fn on_source(hand: &str, source: Box<dyn Source>) -> (SimSetup, Session) {
    let setup = guava_setup(hand);
    let devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    let s = setup
        .session(devices, false, SessionConfig::default())
        .unwrap()
        .with_source(source);
    (setup, s)
}

/// A session on a fresh guava world whose glove sends `k` every tick (the
/// tracker silent, no pedal).
fn on_repeating_glove(hand: &str, k: retarget::keypoints::Keypoints) -> Session {
    let setup = guava_setup(hand);
    let mut devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    devices.glove = Box::new(Repeat(k, 0));
    devices.tracker = Box::new(Silent);
    devices.pedal = None;
    setup
        .session(devices, false, SessionConfig::default())
        .unwrap()
}

/// The scripted operator's glove keypoints `at_s` into its script.
fn operator_keypoints(hand: &str, at_s: f64) -> retarget::keypoints::Keypoints {
    let setup = guava_setup(hand);
    setup.sim.advance(at_s);
    setup
        .sim
        .glove()
        .poll()
        .unwrap()
        .expect("the operator's glove sends")
        .keypoints_in_wrist
}

/// A ψ from a policy goes D → R_h → compliant controller exactly as the
/// glove's does: the ψ that E gives for some keypoints, sent as a latent
/// intent, makes the same q_ref and the same hand command as the glove
/// sending those keypoints.
#[test]
fn a_latent_intent_drives_the_hand_exactly_as_the_glove_does() {
    for hand in ["inspire", "wuji"] {
        let k = operator_keypoints(hand, 4.0);
        let mut psi = [0.0; retarget::latent::DEFAULT_DIM];
        LatentModel::default_model()
            .unwrap()
            .encode(&k, &mut psi)
            .unwrap();
        let mut by_glove = on_repeating_glove(hand, k);
        let (_latent_setup, mut by_latent) = on_source(
            hand,
            Box::new(source::Constant::new(
                Some(HandIntent::Latent(psi)),
                Some(ArmIntent::Hold),
            )),
        );
        let rest = by_glove.q_ref().to_vec();
        for _ in 0..10 {
            by_glove.step().unwrap();
            by_latent.step().unwrap();
            assert_eq!(by_latent.psi(), by_glove.psi(), "{hand}");
            assert_eq!(by_latent.q_ref(), by_glove.q_ref(), "{hand}: q_ref");
            assert_eq!(by_latent.q_cmd(), by_glove.q_cmd(), "{hand}: q_cmd");
            assert_eq!(
                by_latent.output().tau_nm,
                by_glove.output().tau_nm,
                "{hand}: τ"
            );
        }
        assert_ne!(by_latent.q_ref(), rest.as_slice(), "{hand}: the ψ moved it");
        assert_eq!(by_latent.stats().glove.faults, 0);
    }
}

/// Joint targets bypass R_h (q_ref is the target as given) but the
/// command still goes through the controller and the limits: a target
/// past every joint's limit is clamped into them.
#[test]
fn a_joint_intent_bypasses_the_retargeter_and_is_clamped_into_the_limits() {
    let hand = guava_setup("inspire").hand;
    let past: Vec<f64> = hand.model.dofs.iter().map(|d| d.upper + 0.5).collect();
    let target = source::JointTargets::from_slice(&past).unwrap();
    let (_setup, mut s) = on_source(
        "inspire",
        Box::new(source::Constant::new(
            Some(HandIntent::Joints(target)),
            Some(ArmIntent::Hold),
        )),
    );
    let rejected = s.stats().retarget_rejected;
    run_s(&mut s, 1.0);
    assert_eq!(s.q_ref(), past.as_slice(), "R_h bypassed");
    assert!(in_limits(s.hand(), s.q_cmd()), "{:?}", s.q_cmd());
    for (q, d) in s.q_cmd().iter().zip(&s.hand().model.dofs) {
        assert!(
            (q - d.upper).abs() < 0.05,
            "clamped to the limit: {q} vs {}",
            d.upper
        );
    }
    assert!(in_limits(s.hand(), &s.hand_state().q_rad));
    assert_eq!(s.stats().retarget_rejected, rejected);
    assert_eq!(s.stats().glove.faults, 0);
}

/// Joint targets of the wrong length or not finite, and a non-finite ψ,
/// are refused and counted; the hand holds its command.
#[test]
fn bad_joint_targets_and_a_bad_latent_are_refused_and_counted() {
    let n = guava_setup("inspire").hand.model.dof_count();
    let short = source::JointTargets::from_slice(&vec![0.1; n - 1]).unwrap();
    let mut nan = vec![0.1; n];
    nan[0] = f64::NAN;
    let nan = source::JointTargets::from_slice(&nan).unwrap();
    let bad_psi = [f64::NAN; retarget::latent::DEFAULT_DIM];
    assert!(source::JointTargets::from_slice(&[0.0; 40]).is_none());
    for (intent, why) in [
        (HandIntent::Joints(short), "wrong joint count"),
        (HandIntent::Joints(nan), "non-finite joint targets"),
        (HandIntent::Latent(bad_psi), "undecodable ψ"),
    ] {
        let (_setup, mut s) = on_source(
            "inspire",
            Box::new(source::Constant::new(Some(intent), None)),
        );
        let held = s.q_ref().to_vec();
        for _ in 0..5 {
            s.step().unwrap();
            assert_eq!(s.q_ref(), held.as_slice(), "{why}");
            assert!(in_limits(s.hand(), s.q_cmd()), "{why}");
        }
        assert_eq!(s.stats().glove.faults, 5, "{why}");
        assert_eq!(s.stats().glove.last_error, Some(why));
    }
}

/// An end-effector pose target moves the arm there; the e-stop holds it
/// whatever the source asks.
#[test]
fn a_pose_intent_moves_the_arm_and_the_e_stop_holds_it() {
    let (_setup, mut s) = on_source("inspire", Box::new(source::Constant::new(None, None)));
    s.step().unwrap();
    let start = s.arm_state().unwrap().ee_in_world;
    let mut target = start;
    target.translation.vector += nalgebra::Vector3::new(0.05, 0.0, 0.03);
    let old = s.set_source(Box::new(source::Constant::new(
        None,
        Some(ArmIntent::EePose(target)),
    )));
    let mut names = Vec::new();
    old.device_names(&mut names);
    assert_eq!(names[0].0, "source");
    run_s(&mut s, 2.0);
    let a = *s.arm_state().unwrap();
    assert_eq!(a.target_in_world, target);
    assert!(
        (a.ee_in_world.translation.vector - target.translation.vector).norm() < 0.01,
        "{:?}",
        a.ee_in_world.translation
    );
    let mut further = target;
    further.translation.vector.z += 0.05;
    s.set_source(Box::new(source::Constant::new(
        None,
        Some(ArmIntent::EePose(further)),
    )));
    s.apply(&SessionCommand::EStop).unwrap();
    run_s(&mut s, 1.0);
    let held = s.arm_state().unwrap().ee_in_world;
    assert!((held.translation.vector - target.translation.vector).norm() < 0.01);
}

/// `CalibrateOperator` scales the operator's hand to the reference from the
/// glove's frame: an open hand 10 % smaller gets × 1/0.9; without a glove
/// frame it is refused and the scale stays.
#[test]
fn an_open_hand_calibrates_the_operator_scale() {
    let reference = retarget::human::HumanHand::reference();
    let open = reference.keypoints(&reference.open_pose());
    let mut s = on_repeating_glove("inspire", open.map(|p| p * 0.9));
    assert_eq!(s.operator_scale(), 1.0);
    let e = s.apply(&SessionCommand::CalibrateOperator).unwrap_err();
    assert!(format!("{e:#}").contains("no glove frame"), "{e:#}");
    s.step().unwrap();
    s.apply(&SessionCommand::CalibrateOperator).unwrap();
    assert!(
        (s.operator_scale() - 1.0 / 0.9).abs() < 1e-9,
        "{}",
        s.operator_scale()
    );
    assert!(s.set_operator_scale(7.0).is_err());
    assert!((s.operator_scale() - 1.0 / 0.9).abs() < 1e-9);
}
