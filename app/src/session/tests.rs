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
