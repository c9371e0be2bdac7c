#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use control::tick::FingerState;
use devices::ArmState;
use nalgebra::Isometry3;
use retarget::FingerName;

use super::*;
use crate::session::stats::DeviceStatus;

/// A stand-in policy: each chunk's step i is ψ₀ = seed-independent marker
/// `value + i`, after `delay` (the "network") and, with a gate, not before
/// the test opens it.
struct Fake {
    delay: Duration,
    horizon: usize,
    value: f32,
    gate: Option<Gate>,
}

/// Holds the "network" until the test says (no assumption about how fast
/// the test's own ticks run).
#[derive(Clone, Default)]
struct Gate(std::sync::Arc<(std::sync::Mutex<bool>, std::sync::Condvar)>);

impl Gate {
    fn open(&self) {
        *self.0.0.lock().unwrap() = true;
        self.0.1.notify_all();
    }

    /// Until opened, or 10 s (so that a test failing before it opens the
    /// gate fails instead of hanging on the inference thread's join).
    fn wait(&self) {
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        let mut open = self.0.0.lock().unwrap();
        while !*open {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return;
            }
            open = self.0.1.wait_timeout(open, left).unwrap().0;
        }
    }
}

impl ChunkModel for Fake {
    type Encoded = f32;

    fn encode(&self, step: &ObservationStep, _: &[Camera]) -> Result<f32, PolicyError> {
        Ok(step.state[0])
    }

    fn chunk(&self, _: &f32, _: &f32, _: u64) -> Result<Chunk, PolicyError> {
        if let Some(g) = &self.gate {
            g.wait();
        }
        std::thread::sleep(self.delay);
        Ok(Chunk {
            steps: (0..self.horizon)
                .map(|i| {
                    let mut a = [0f32; ACTION_DIM];
                    a[0] = self.value + i as f32;
                    // A valid end-effector target: the identity rotation.
                    a[LATENT_DIM + 3] = 1.0;
                    a[LATENT_DIM + 7] = 1.0;
                    a
                })
                .collect(),
        })
    }
}

fn config(lockstep: bool) -> RolloutConfig {
    RolloutConfig {
        rate_hz: 20.0,
        horizon: 8,
        executed: 7,
        cameras_off: Vec::new(),
        lockstep,
        initial_psi: [0.25; LATENT_DIM],
        seed: 3,
        latency_guess_s: 0.0,
    }
}

struct World {
    arm: ArmState,
    contact: Vec<FingerState>,
    hand: devices::HandState,
    cameras: Vec<Option<Arc<RgbdFrame>>>,
    status: [DeviceStatus; 3],
}

impl World {
    fn new() -> Self {
        Self {
            arm: ArmState {
                t_ns: 0,
                ee_in_world: Isometry3::identity(),
                linear_velocity_m_s: Vector3::zeros(),
                angular_velocity_rad_s: Vector3::zeros(),
                target_in_world: Isometry3::identity(),
            },
            contact: FingerName::ALL
                .iter()
                .map(|n| FingerState {
                    name: Some(*n),
                    ..FingerState::default()
                })
                .collect(),
            hand: devices::HandState::zeros(0),
            cameras: vec![None, None],
            status: Default::default(),
        }
    }

    /// One poll at tick `i`; how long it took.
    fn poll(
        &mut self,
        s: &mut PolicySource,
        i: u64,
    ) -> (Result<(), SourceFault>, Intent, Duration) {
        let cx = PollContext {
            arm: Some(&self.arm),
            contact: &self.contact,
            cameras: &self.cameras,
            ..PollContext::idle(i * 50_000_000, &self.hand)
        };
        let [g, t, p] = &mut self.status;
        let mut status = InputStatus {
            glove: g,
            tracker: t,
            pedal: p,
        };
        let mut out = Intent::default();
        let t0 = Instant::now();
        let r = s.poll(&cx, &mut status, &mut out);
        (r, out, t0.elapsed())
    }
}

#[test]
fn the_tick_never_waits_for_a_slow_policy_and_holds_until_a_chunk_arrives() {
    let gate = Gate::default();
    let model = Fake {
        delay: Duration::ZERO,
        horizon: 8,
        value: 10.0,
        gate: Some(gate.clone()),
    };
    let mut s = PolicySource::start("fake", model, config(false), None).unwrap();
    let mut w = World::new();
    let mut slowest = Duration::ZERO;
    // 20 ticks while the "network" is held: no chunk can be there.
    for i in 0..20 {
        let (r, out, took) = w.poll(&mut s, i);
        r.unwrap();
        slowest = slowest.max(took);
        assert_eq!(out.arm, Some(ArmIntent::Hold), "tick {i}");
        assert_eq!(out.hand, Some(HandIntent::Latent([0.25; LATENT_DIM])));
        std::thread::sleep(Duration::from_millis(5));
    }
    // How long a poll took while the model was busy (a figure, not a check:
    // the poll only looks at a slot).
    eprintln!("slowest poll while the model was busy: {slowest:?}");
    assert!(s.sync().stats().late_ticks >= 20);
    // Once it has arrived, its steps are executed.
    gate.open();
    s.sync().wait_in_flight();
    let (r, out, _) = w.poll(&mut s, 20);
    r.unwrap();
    let Some(HandIntent::Latent(psi)) = out.hand else {
        panic!("no ψ: {out:?}");
    };
    // Requested at tick 1 (prepared at 0): tick 20 is past its 7 steps.
    assert_eq!(psi, [0.25; LATENT_DIM], "an expired chunk is not executed");
    assert_eq!(out.arm, Some(ArmIntent::Hold));
    assert_eq!(s.sync().stats().chunks, 1);
}

#[test]
fn a_lockstep_rollout_executes_chunk_after_chunk_without_holding() {
    let model = Fake {
        delay: Duration::from_millis(20),
        horizon: 8,
        value: 1.0,
        gate: None,
    };
    let mut s = PolicySource::start("fake", model, config(true), None).unwrap();
    let sync = s.sync();
    let mut w = World::new();
    let mut executed = Vec::new();
    for i in 0..40 {
        let (r, out, _) = w.poll(&mut s, i);
        r.unwrap();
        sync.wait_in_flight();
        if let Some(ArmIntent::EePose(_)) = out.arm {
            let Some(HandIntent::Latent(psi)) = out.hand else {
                panic!()
            };
            executed.push((i, psi[0]));
        }
    }
    let stats = sync.stats();
    assert!(stats.chunks >= 5, "{stats:?}");
    // Holding only until the first chunk: the later ones came early.
    let first = executed[0].0;
    assert_eq!(executed.len() as u64, 40 - first, "{executed:?}");
    assert_eq!(stats.late_ticks, first);
    // Step i of a chunk at tick i after its observation: never step 0.
    assert!(
        executed.iter().all(|(_, v)| *v >= 2.0 && *v <= 7.0),
        "{executed:?}"
    );
}

#[test]
fn a_non_finite_observation_is_a_fault_and_nothing_is_commanded() {
    let model = Fake {
        delay: Duration::ZERO,
        horizon: 8,
        value: 1.0,
        gate: None,
    };
    let mut s = PolicySource::start("fake", model, config(true), None).unwrap();
    let mut w = World::new();
    w.contact[2].tip.force_n.y = f64::NAN;
    let (r, out, _) = w.poll(&mut s, 0);
    assert_eq!(r, Err(SourceFault("non-finite policy observation")));
    assert_eq!(out.arm, None);
    assert_eq!(out.hand, None);
}

#[test]
fn fingers_map_as_the_dataset_maps_them() {
    assert_eq!(finger_slot("pinky"), Some(4));
    assert_eq!(finger_slot("little"), Some(4));
    assert_eq!(finger_slot("thumb"), Some(0));
    assert_eq!(finger_slot("palm"), None);
}
