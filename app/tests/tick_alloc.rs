//! The session's control tick allocates nothing: 40 ticks of `wuji` on the
//! simulated world (devices included), recording every stream, counted by
//! a global allocator that counts only this thread (the recorder's writer
//! thread allocates as it encodes, off the tick).

#![allow(clippy::unwrap_used, clippy::expect_used)]
// A counting global allocator needs `unsafe impl GlobalAlloc`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use dexstudio::session::SessionConfig;
use dexstudio::session::sim::{Cameras, InputSource, SimSetup, SimTask};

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

#[test]
fn a_recorded_tick_allocates_nothing() {
    // The counter sees this thread's allocations.
    HERE.with(|h| h.set(true));
    let v = std::hint::black_box(vec![1u8; 64]);
    HERE.with(|h| h.set(false));
    assert!(ALLOCS.load(Ordering::Relaxed) >= 1 && v.len() == 64);
    for hand in ["wuji", "inspire"] {
        let setup = SimSetup::build(&SimTask {
            hand: hand.into(),
            object: devices::sim::ObjectKind::Guava,
            ..SimTask::default()
        })
        .unwrap();
        let devices = setup
            .devices(&InputSource::Scripted, Cameras::None)
            .unwrap();
        let mut s = setup
            .session(devices, false, SessionConfig::default())
            .unwrap();
        let dir =
            std::env::temp_dir().join(format!("dexstudio-alloc-{}-{hand}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        s.start_recording(&dir.join("e.mcap"), recorder::EpisodeMeta::default())
            .unwrap();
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
        assert_eq!(worst, 0, "{hand}: a tick allocated {worst} times");
        let r = s.take_recording().unwrap();
        r.finish(recorder::Outcome::Unlabelled, None).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
