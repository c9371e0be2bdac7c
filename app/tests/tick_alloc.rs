//! The session's control tick allocates nothing, whatever its source: 40
//! ticks of `wuji` and `inspire` on the simulated world (devices included),
//! recording every stream, for teleoperation (the scripted operator's
//! glove, tracker and pedal), a replayed recording, a latent ψ source, a
//! joint-target source and a policy (`PolicySource`: an untrained tiny
//! network on its inference thread, steps and chunks passing every few
//! ticks), counted by a global allocator that counts only
//! this thread (the recorder's writer thread allocates as it encodes, off
//! the tick).

#![allow(clippy::unwrap_used, clippy::expect_used)]
// A counting global allocator needs `unsafe impl GlobalAlloc`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use dexstudio::session::source::{Constant, JointTargets};
use dexstudio::session::{ArmIntent, HandIntent, Session, SessionConfig, Source};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static HERE: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if HERE.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if HERE.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

enum Kind<'a> {
    Teleop,
    Replay(&'a Path),
    Latent,
    Joints,
    Policy,
}

impl Kind<'_> {
    fn name(&self) -> &'static str {
        match self {
            Kind::Teleop => "teleop",
            Kind::Replay(_) => "replay",
            Kind::Latent => "latent",
            Kind::Joints => "joints",
            Kind::Policy => "policy",
        }
    }
}

fn setup(hand: &str) -> SimSetup {
    SimSetup::build(&SimTask {
        hand: hand.into(),
        object: devices::sim::ObjectKind::Guava,
        ..SimTask::default()
    })
    .unwrap()
}

/// An untrained tiny policy (horizon 8, 7 executed) as a source, not in
/// lockstep: chunks arrive whenever the thread has them.
fn policy_source(hand: &str) -> dexstudio::policy::rollout::PolicySource {
    use control::policy::spec::{ACTION_DIM, STEP_DIM};
    use control::policy::{Checkpoint, Demo, Image, Policy, PolicyConfig, PolicyDataset, Stream};
    let mut c = PolicyConfig::cpu();
    (c.resize_h, c.resize_w, c.crop_h, c.crop_w, c.template_size) = (20, 20, 16, 16, 16);
    c.widths = [4, 8, 8, 8];
    c.blocks = [1, 1, 1, 1];
    (c.gn_groups, c.keypoints, c.d_model, c.heads, c.depth) = (2, 2, 64, 2, 2);
    (c.horizon, c.executed, c.action_patch) = (8, 7, 2);
    let mut d = Demo {
        id: "d".into(),
        hand: hand.into(),
        ..Demo::default()
    };
    for t in 0..4 {
        let mut s = [0f32; STEP_DIM];
        s[0] = t as f32;
        d.states.push(s);
        d.actions.push([0.01 * t as f32; ACTION_DIM]);
    }
    for s in Stream::ALL {
        let n = if s == Stream::Template { 16 } else { 20 };
        d.frames[s.index()].push(if s.is_depth() {
            Image::depth_mm(n, n, vec![500; n * n]).unwrap()
        } else {
            Image::rgb8(n, n, vec![90; n * n * 3]).unwrap()
        });
        d.frame_at[s.index()] = vec![0; 4];
    }
    let data = PolicyDataset::new(vec![d]).unwrap();
    let t = control::policy::train::Trainer::new(
        c.clone(),
        control::policy::Variant::Marc,
        data,
        Vec::new(),
        1,
    )
    .unwrap();
    let ckpt = Checkpoint {
        meta: t.meta(vec![hand.into()], Vec::new(), "test", 0.0, None),
        tensors: t.tensors().unwrap(),
    };
    let policy = Policy::from_checkpoint(ckpt, Path::new("tiny")).unwrap();
    dexstudio::policy::rollout::PolicySource::start(
        "tiny",
        policy,
        dexstudio::policy::rollout::RolloutConfig {
            rate_hz: 20.0,
            horizon: c.horizon,
            executed: c.executed,
            cameras_off: Vec::new(),
            lockstep: false,
            initial_psi: [0.0; 15],
            seed: 0,
            latency_guess_s: 0.0,
        },
        None,
    )
    .unwrap()
}

/// A session of `kind` on a fresh world, recording into `out`.
fn session(hand: &str, kind: &Kind<'_>, out: &Path) -> (SimSetup, Session) {
    let setup = setup(hand);
    let mut devices = setup
        .devices(&InputSource::Scripted, Cameras::None)
        .unwrap();
    if let Kind::Replay(path) = kind {
        dexstudio::gui::replay_input::attach(&mut devices, path, &setup.sim).unwrap();
    }
    let mut s = setup
        .session(devices, false, SessionConfig::default())
        .unwrap();
    let n = s.hand().model.dof_count();
    let source: Option<Box<dyn Source>> = match kind {
        Kind::Teleop | Kind::Replay(_) => None,
        Kind::Latent => {
            let mut psi = [0.0; retarget::latent::DEFAULT_DIM];
            psi[0] = 0.5;
            Some(Box::new(Constant::new(
                Some(HandIntent::Latent(psi)),
                Some(ArmIntent::Hold),
            )))
        }
        Kind::Policy => Some(Box::new(policy_source(s.hand_name()))),
        Kind::Joints => {
            s.step().unwrap();
            let ee = s.arm_state().unwrap().ee_in_world;
            Some(Box::new(Constant::new(
                Some(HandIntent::Joints(
                    JointTargets::from_slice(&vec![0.3; n]).unwrap(),
                )),
                Some(ArmIntent::EePose(ee)),
            )))
        }
    };
    if let Some(source) = source {
        s.set_source(source);
    }
    s.start_recording(out, recorder::EpisodeMeta::default())
        .unwrap();
    (setup, s)
}

/// The most allocations of one tick, over 40 ticks after a warm-up.
fn worst_tick(setup: &SimSetup, s: &mut Session) -> usize {
    // Warm up (buffers reach their sizes), into the grasp.
    for _ in 0..60 {
        s.step().unwrap();
    }
    let mut worst = 0;
    for _ in 0..40 {
        setup.sim.advance(0.05);
        ALLOCS.store(0, Ordering::Relaxed);
        HERE.with(|h| h.set(true));
        s.tick_once().unwrap();
        HERE.with(|h| h.set(false));
        worst = worst.max(ALLOCS.load(Ordering::Relaxed));
    }
    worst
}

#[test]
fn a_recorded_tick_allocates_nothing_from_any_source() {
    // The counter sees this thread's allocations.
    HERE.with(|h| h.set(true));
    let v = std::hint::black_box(vec![1u8; 64]);
    HERE.with(|h| h.set(false));
    assert!(ALLOCS.load(Ordering::Relaxed) >= 1 && v.len() == 64);
    let mut failures = Vec::new();
    for hand in ["wuji", "inspire"] {
        let dir =
            std::env::temp_dir().join(format!("dexstudio-alloc-{}-{hand}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let teleop = dir.join("teleop.mcap");
        for kind in [
            Kind::Teleop,
            Kind::Replay(&teleop),
            Kind::Latent,
            Kind::Joints,
            Kind::Policy,
        ] {
            let out = dir.join(format!("{}-out.mcap", kind.name()));
            let out = if matches!(kind, Kind::Teleop) {
                teleop.clone()
            } else {
                out
            };
            let (setup, mut s) = session(hand, &kind, &out);
            let worst = worst_tick(&setup, &mut s);
            // The source drove the hand on every tick.
            assert!(
                s.stats().glove.samples >= 100,
                "{hand} {}: {} hand intents",
                kind.name(),
                s.stats().glove.samples
            );
            let r = s.take_recording().unwrap();
            r.finish(recorder::Outcome::Unlabelled, None).unwrap();
            if worst > 0 {
                failures.push(format!("{hand} {}: {worst}", kind.name()));
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(
        failures.is_empty(),
        "a tick allocated (hand source: most per tick) {failures:?}"
    );
}
