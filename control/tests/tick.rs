//! The composed tick: τ = Jᵀ F comes back out as the tip force, bad input
//! holds the last safe command, commands stay inside the limits, and a tick
//! allocates nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)]
// A counting global allocator needs `unsafe impl GlobalAlloc`; nothing else
// in the project does.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use control::params::ControlParams;
use control::predictor::motor_groups;
use control::predictor::{Group, ModelKind, ModelWriter, TorqueModel, TorquePredictor};
use control::tick::{ContactTick, synthetic_predictor};
use nalgebra::{Matrix3xX, Vector3};
use proptest::prelude::*;
use retarget::{LinkPoses, bundled};

struct Counting;
// Counted per thread: the other tests of this binary run beside this one
// and allocate freely.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// G_h that returns τ̃ itself (history 1, one linear layer picking τ̃).
fn identity_predictor(hand: &retarget::Hand) -> TorquePredictor {
    let mut groups = Vec::new();
    for (g, queries) in motor_groups(hand) {
        if queries.is_empty() {
            continue;
        }
        let joints = queries[0].len();
        let mut w = vec![0.0f32; joints * 3 * joints];
        for o in 0..joints {
            w[o * 3 * joints + 3 * o + 2] = 1.0;
        }
        let bytes = ModelWriter::new(ModelKind::Mlp, 1, 3 * joints, joints)
            .tensor("norm.in_mean", &[3 * joints], &vec![0.0; 3 * joints])
            .tensor("norm.in_std", &[3 * joints], &vec![1.0; 3 * joints])
            .tensor("norm.out_mean", &[joints], &vec![0.0; joints])
            .tensor("norm.out_std", &[joints], &vec![1.0; joints])
            .tensor("mlp.0.weight", &[joints, 3 * joints], &w)
            .tensor("mlp.0.bias", &[joints], &vec![0.0; joints])
            .to_bytes()
            .unwrap();
        groups.push(
            Group::new(
                g,
                TorqueModel::from_safetensors(&bytes, g).unwrap(),
                queries,
            )
            .unwrap(),
        );
    }
    TorquePredictor::new(groups, hand.model.dof_count()).unwrap()
}

fn tick(name: &str, identity: bool) -> ContactTick {
    let hand = bundled::find(name).unwrap().load().unwrap();
    let predictor = if identity {
        identity_predictor(&hand)
    } else {
        synthetic_predictor(&hand, 1).unwrap()
    };
    let params = ControlParams::for_family(hand.family).unwrap();
    ContactTick::new(hand, params, predictor).unwrap()
}

#[test]
fn tip_force_comes_back_through_the_whole_tick() {
    let mut t = tick("wuji", true);
    let hand = t.hand().clone();
    let m = &hand.model;
    let q = m.mid_configuration();
    let mut poses = LinkPoses::new(m);
    m.forward(&q, &mut poses).unwrap();
    let mut jac = Matrix3xX::zeros(m.dof_count());
    let force = Vector3::new(0.3, -0.2, 1.5);
    let mut proxy = vec![0.0; m.dof_count()];
    for f in &hand.fingers {
        let tip = poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
        m.point_jacobian_root(&poses, f.tip_link, &tip, &mut jac);
        for &d in &f.dofs {
            proxy[d] = jac.column(d).dot(&force);
        }
    }
    let qd = vec![0.0; q.len()];
    t.step(&q, &qd, &proxy, &q, 0.05).unwrap();
    let out = t.output();
    for s in &out.fingers {
        assert!(!s.tip.rank_deficient);
        assert!(
            (s.tip.force_n - force).norm() < 1e-3,
            "{:?}: {}",
            s.name,
            s.tip.force_n
        );
        assert!(s.descriptors.rho >= 1.0 - 1e-3);
    }
    assert!(out.tau_des_nm.iter().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn bad_input_holds_the_last_safe_command() {
    let mut t = tick("inspire", false);
    let m = t.hand().model.clone();
    let q = m.mid_configuration();
    let zeros = vec![0.0; q.len()];
    let good = t.step(&q, &zeros, &zeros, &q, 0.05).unwrap().to_vec();
    let mut bad_q = q.clone();
    bad_q[2] = f64::NAN;
    let other_ref = m.rest_configuration();
    assert_eq!(
        t.step(&bad_q, &zeros, &zeros, &other_ref, 0.05).unwrap(),
        good.as_slice()
    );
    assert!(t.output().fault.q && t.output().fault.any());
    let mut bad_proxy = zeros.clone();
    bad_proxy[0] = f64::INFINITY;
    assert_eq!(
        t.step(&q, &zeros, &bad_proxy, &other_ref, 0.05).unwrap(),
        good.as_slice()
    );
    assert!(t.output().fault.effort_proxy);
    // Recovers on the next good sample.
    t.step(&q, &zeros, &zeros, &q, 0.05).unwrap();
    assert!(!t.output().fault.any());
    // Wrong sizes are errors, not panics.
    assert!(t.step(&q[..2], &zeros, &zeros, &q, 0.05).is_err());
    // The same with a given torque (ideal sensor / simulator ground truth).
    let good = t.step_with_torque(&q, &zeros, &q, 0.05).unwrap().to_vec();
    let mut bad_tau = zeros.clone();
    bad_tau[1] = f64::NAN;
    assert_eq!(
        t.step_with_torque(&q, &bad_tau, &other_ref, 0.05).unwrap(),
        good.as_slice()
    );
    assert!(t.output().fault.effort_proxy);
    assert!(t.step_with_torque(&q, &zeros[..1], &q, 0.05).is_err());
    assert_eq!(
        t.step_with_torque(&q, &zeros, &q, f64::NAN).unwrap(),
        good.as_slice()
    );
}

#[test]
fn live_gain_changes_are_validated() {
    let mut t = tick("wuji", false);
    let mut p = t.params().compliant;
    p.o_max_rad = 5.0;
    let e = t.set_compliant(p).unwrap_err().to_string();
    assert!(e.contains("compliant.o_max_rad"), "{e}");
    p.o_max_rad = 0.1;
    t.set_compliant(p).unwrap();
    assert_eq!(t.params().compliant.o_max_rad, 0.1);
}

#[test]
fn a_tick_allocates_nothing() {
    for name in ["wuji", "inspire"] {
        let mut t = tick(name, false);
        let m = t.hand().model.clone();
        let q = m.mid_configuration();
        let qd = vec![0.01; q.len()];
        let proxy = vec![0.05; q.len()];
        // Warm up (fills the history), then count.
        for _ in 0..30 {
            t.step(&q, &qd, &proxy, &q, 0.05).unwrap();
        }
        ALLOCS.store(0, Ordering::Relaxed);
        COUNTING.with(|c| c.set(true));
        for _ in 0..20 {
            t.step(&q, &qd, &proxy, &q, 0.05).unwrap();
        }
        COUNTING.with(|c| c.set(false));
        assert_eq!(
            ALLOCS.load(Ordering::Relaxed),
            0,
            "{name}: the tick allocated"
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Whatever q_ref and loads arrive, the command is inside the limits and
    /// never closes past a (clamped) reference; a lateral joint, which
    /// yields away from its load either way, stays within o_max of it.
    #[test]
    fn commands_stay_inside_joint_limits(hand in 0usize..4, refs in proptest::collection::vec(-5.0f64..5.0, 20), loads in proptest::collection::vec(-3.0f64..3.0, 20)) {
        let name = bundled::HANDS[hand].name;
        let mut t = tick(name, true);
        let m = t.hand().model.clone();
        let n = m.dof_count();
        let q = m.mid_configuration();
        let q_ref: Vec<f64> = refs[..n].to_vec();
        let proxy: Vec<f64> = loads[..n].to_vec();
        let qd = vec![0.0; n];
        for _ in 0..5 {
            let cmd = t.step(&q, &qd, &proxy, &q_ref, 0.05).unwrap().to_vec();
            for (j, d) in m.dofs.iter().enumerate() {
                prop_assert!(cmd[j] >= d.lower && cmd[j] <= d.upper);
                let r = q_ref[j].clamp(d.lower, d.upper);
                if t.is_lateral(j) {
                    prop_assert!((cmd[j] - r).abs() <= t.params().compliant.o_max_rad + 1e-12);
                } else {
                    prop_assert!(cmd[j] <= r + 1e-12);
                }
            }
        }
    }
}
