//! Long chains and long mimic chains load in linear memory (issue 25 D11:
//! a 20 000-link chain took 3.3 GB, every link kept its whole ancestor
//! path), and finding fingers on them neither recurses per link nor
//! rescans per joint.

#![allow(clippy::unwrap_used, clippy::expect_used)]
// A peak-tracking global allocator needs `unsafe impl GlobalAlloc`.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use retarget::{Hand, HandModel};

struct Peak;
static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

/// `n` links in one chain of revolute joints; with `mimic`, every joint
/// after the first mimics the one before it.
fn chain(n: usize, mimic: bool) -> String {
    let mut s = String::from("<robot name=\"chain\">\n<link name=\"l0\"/>\n");
    for i in 1..n {
        let m = if mimic && i > 1 {
            format!(
                "<mimic joint=\"j{}\" multiplier=\"1\" offset=\"0\"/>",
                i - 1
            )
        } else {
            String::new()
        };
        writeln!(
            s,
            "<link name=\"l{i}\"/><joint name=\"j{i}\" type=\"revolute\"><parent link=\"l{}\"/>\
             <child link=\"l{i}\"/><origin xyz=\"0 0 0.01\"/><axis xyz=\"0 1 0\"/>\
             <limit lower=\"-1\" upper=\"1\" effort=\"1\" velocity=\"1\"/>{m}</joint>",
            i - 1
        )
        .unwrap();
    }
    s.push_str("</robot>\n");
    s
}

/// One test (the allocator's peak is process-wide): both chains, in turn.
#[test]
fn twenty_thousand_link_chains_load_in_linear_memory() {
    const N: usize = 20_000;
    for mimic in [false, true] {
        let text = chain(N, mimic);
        let base = CURRENT.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let model = HandModel::from_urdf_str(&text, Path::new("chain.urdf")).expect("loads");
        let peak = PEAK.load(Ordering::Relaxed) - base;
        // The XML layer holds ~45 bytes per byte of text (≈ 190 MB here);
        // one ancestor list per link would add n²/2 indices (1.6 GB).
        assert!(
            peak < 80 * text.len(),
            "mimic {mimic}: peak {peak} bytes for {} bytes of URDF",
            text.len()
        );
        assert_eq!(model.links.len(), N);
        let last = N - 1;
        assert_eq!(model.links[last].moving_depth, N - 1);
        assert_eq!(model.moving_ancestors(last).count(), N - 1);
        if mimic {
            // Every joint folds onto the first one's dof.
            assert_eq!(model.dof_count(), 1);
            let c = model.joints[N - 2].coupling.expect("coupled");
            assert_eq!((c.dof, c.multiplier, c.offset), (0, 1.0, 0.0));
        } else {
            assert_eq!(model.dof_count(), N - 1);
        }
        // A chain is not a hand: refused with a reason, in a test thread's
        // small stack (leaf search used to recurse once per link).
        let e = Hand::new(model, None, Path::new("chain.urdf")).expect_err("not a hand");
        assert!(e.to_string().contains("is this an arm?"), "{e}");
    }
}
