#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The simulated world's physics: the calibration tether, non-backdrivable
//! servos, the wrist F/T, determinism and the device handles.

use devices::sim::{ObjectKind, ObjectSpec, Part, Primitive, Sim, SimWorld, WorldConfig};
use devices::{Arm, Hand, HandState, LoadCell, WristFt};
use nalgebra::{Isometry3, Matrix3, Matrix3xX, Rotation3, Translation3, UnitQuaternion, Vector3};
use retarget::FingerName;

fn palm_down_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    let (ax, az) = (-Vector3::z(), Vector3::x());
    let m = Matrix3::from_columns(&[ax, az.cross(&ax), az]);
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

fn world(hand_name: &str, noise: bool) -> SimWorld {
    let hand = retarget::bundled::find(hand_name).unwrap().load().unwrap();
    SimWorld::new(
        hand,
        WorldConfig {
            noise,
            ..WorldConfig::default()
        },
    )
    .unwrap()
}

fn flexion_dofs(w: &SimWorld, finger: FingerName) -> Vec<usize> {
    let f = w.hand().finger(finger).unwrap();
    f.dofs
        .iter()
        .enumerate()
        .filter(|(k, _)| !(f.dofs.len() >= 4 && *k == 1))
        .map(|(_, &d)| d)
        .collect()
}

#[test]
fn tethered_fingertip_torque_is_j_transpose_of_the_load_cell_force() {
    for hand_name in ["wuji", "inspire"] {
        let mut w = world(hand_name, false);
        w.teleport_arm(&palm_down_at(0.0, 0.0, 0.35));
        let mut q = w.q_rad().to_vec();
        let flex = flexion_dofs(&w, FingerName::Index);
        for &d in &flex {
            q[d] = 0.3_f64.clamp(w.info().lower_rad[d], w.info().upper_rad[d]);
        }
        w.teleport_hand(&q).unwrap();
        let tether = w
            .tether_behind(FingerName::Index, 0.12, &devices::TetherSetup::string(0.0))
            .unwrap();
        w.attach_tether(tether).unwrap();
        // Close further: the string goes taut and the servos stall on it.
        let mut cmd = q.clone();
        for &d in &flex {
            cmd[d] = w.info().upper_rad[d];
        }
        w.command_hand(&cmd).unwrap();
        w.advance(1.5);
        let tension = w.tether_tension_n();
        assert!(tension > 1.0, "{hand_name}: tension {tension} N");
        // Independent check from the hand's kinematics at the measured q.
        let hand = w.hand().clone();
        let f = hand.finger(FingerName::Index).unwrap();
        let mut poses = retarget::LinkPoses::new(&hand.model);
        hand.model.forward(w.q_rad(), &mut poses).unwrap();
        let tip = Vector3::from(f.tip_in_link);
        let mut jac = Matrix3xX::zeros(hand.model.dof_count());
        hand.model
            .point_jacobian(&poses, f.tip_link, &tip, &mut jac)
            .unwrap();
        let force_world = w.load_cell_true().force_n;
        assert!((force_world.norm() - tension).abs() < 1e-9);
        let force_root = w.root_in_world().rotation.inverse() * force_world;
        let tau_check = jac.transpose() * force_root;
        for d in 0..hand.model.dof_count() {
            let truth = w.true_torque_nm()[d];
            assert!(
                (truth - tau_check[d]).abs() < 1e-9 + 1e-6 * truth.abs(),
                "{hand_name} dof {d}: sim {truth} vs J^T F {}",
                tau_check[d]
            );
        }
        // The string stopped the finger: every flexion servo short of its
        // command is stalled — it pulls with at least its rated torque (a
        // non-backdrivable joint that stalled first goes on holding more as
        // the others pull).
        for &d in &flex {
            let short = w.q_rad()[d] < cmd[d] - 1e-3;
            let ratio = w.true_torque_nm()[d].abs() / w.info().torque_limit_nm[d];
            assert!(
                !short || ratio > 0.9,
                "{hand_name} dof {d}: short of command at {ratio} of its limit"
            );
        }
        assert!(flex.iter().any(|&d| w.q_rad()[d] < cmd[d] - 0.05));
    }
}

#[test]
fn a_blocked_finger_stops_loads_its_joints_and_is_not_pushed_back() {
    let mut w = world("wuji", false);
    w.teleport_arm(&palm_down_at(0.0, 0.0, 0.35));
    let q0 = w.q_rad().to_vec();
    // A fixed block 12 mm ahead of the index tip along its closing direction.
    let tether = w
        .tether_behind(FingerName::Index, 0.1, &devices::TetherSetup::string(0.0))
        .unwrap();
    let tip = w.tip_in_world(FingerName::Index).unwrap();
    let closing = (tip - tether.anchor_in_world).normalize();
    let half = 0.015;
    let centre = tip + closing * (0.012 + 0.0085 + half);
    let block = ObjectSpec {
        parts: vec![Part {
            primitive: Primitive::Cuboid {
                half_m: [half, half, half],
            },
            part_in_object: Isometry3::identity(),
        }],
        stiffness_n_per_m: None,
        crush_force_n: None,
        ..ObjectKind::Guava.spec()
    };
    let b = w.add_body(block, Isometry3::translation(centre.x, centre.y, centre.z));
    w.fix_body(b);
    let flex = flexion_dofs(&w, FingerName::Index);
    let mut cmd = q0.clone();
    for &d in &flex {
        cmd[d] = 1.2;
    }
    w.command_hand(&cmd).unwrap();
    w.advance(1.5);
    let q_blocked = w.q_rad().to_vec();
    assert!(
        flex.iter().all(|&d| q_blocked[d] < 1.0),
        "the block did not stop the finger: {q_blocked:?}"
    );
    let loaded = flex
        .iter()
        .map(|&d| w.true_torque_nm()[d] / w.info().torque_limit_nm[d])
        .fold(0.0, f64::max);
    assert!(loaded > 0.9, "joint load {loaded} of the limit");
    // Push the hand toward the block: the load rises past the servo's
    // limit, but the gear does not yield.
    let mut pushed = w.root_in_world();
    pushed.translation.vector += closing * 0.004;
    w.command_arm(&pushed);
    w.advance(0.5);
    for &d in &flex {
        assert!(
            w.q_rad()[d] >= q_blocked[d] - 1e-12,
            "dof {d} was pushed back"
        );
    }
    let after = flex
        .iter()
        .map(|&d| w.true_torque_nm()[d] / w.info().torque_limit_nm[d])
        .fold(0.0, f64::max);
    assert!(after > loaded, "{after} vs {loaded}");
}

#[test]
fn the_wrist_ft_reads_the_hand_weight_and_tares_it_away() {
    let mut w = world("wuji", false);
    w.teleport_arm(&palm_down_at(0.0, 0.0, 0.3));
    w.advance(0.01);
    let raw = w.wrist_wrench_raw();
    let world_force = w.root_in_world().rotation * raw.force_n;
    // The wuji hand's links weigh 0.35 kg (palm) + 5 fingers.
    let mass: f64 = w
        .hand()
        .model
        .links
        .iter()
        .filter_map(|l| l.inertial.as_ref().map(|i| i.mass_kg))
        .sum();
    assert!(
        (world_force.z + mass * 9.81).abs() < 1e-6,
        "{world_force:?}"
    );
    assert!(world_force.x.abs() < 1e-9 && world_force.y.abs() < 1e-9);
    w.tare_wrist_ft();
    let tared = w.wrist_ft_reading();
    assert!(tared.force_n.norm() < 1e-9);
}

#[test]
fn same_seed_same_trajectory_and_the_seed_matters() {
    let run = |seed: u64| {
        let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
        let mut w = SimWorld::new(
            hand,
            WorldConfig {
                seed,
                ..WorldConfig::default()
            },
        )
        .unwrap();
        w.add_object(ObjectKind::StackedCups, 0.0, 0.0);
        w.teleport_arm(&palm_down_at(-0.1, 0.0, 0.2));
        let mut cmd = w.q_rad().to_vec();
        for c in cmd.iter_mut() {
            *c += 0.4;
        }
        w.command_hand(&cmd).unwrap();
        w.command_arm(&palm_down_at(0.0, 0.0, 0.12));
        let mut trace = Vec::new();
        for _ in 0..40 {
            w.advance(0.05);
            trace.extend_from_slice(w.q_rad());
            trace.extend_from_slice(w.effort_proxy());
            for o in 0..3 {
                trace.extend(w.object_pose(o).unwrap().translation.vector.iter());
            }
            trace.extend(w.wrist_ft_reading().force_n.iter());
        }
        trace
    };
    let a = run(3);
    assert_eq!(a, run(3));
    assert_ne!(a, run(4));
}

#[test]
fn device_handles_speak_the_traits() {
    let w = world("inspire", true);
    let sim = Sim::new(w, None, None);
    let mut hand = sim.hand();
    let mut arm = sim.arm();
    let mut ft = sim.wrist_ft();
    let mut cell = sim.load_cell();
    let n = hand.info().dof_count();
    // Commands outside the limits are clamped, NaN holds the joint.
    let mut cmd = vec![10.0; n];
    cmd[0] = f64::NAN;
    let applied = hand.send(&cmd).unwrap().to_vec();
    for j in 1..n {
        assert_eq!(applied[j], hand.info().upper_rad[j]);
    }
    assert!(applied[0].is_finite());
    assert!(hand.send(&[0.0]).is_err());
    arm.command(&palm_down_at(0.0, 0.0, 0.3)).unwrap();
    let bad = Isometry3::translation(f64::NAN, 0.0, 0.0);
    assert!(arm.command(&bad).is_err());
    sim.advance(0.5);
    let mut state = HandState::default();
    hand.read(&mut state).unwrap();
    assert_eq!(state.q_rad.len(), n);
    assert_eq!(state.t_ns, 500_000_000);
    assert!(ft.poll().unwrap().is_some());
    assert!(
        ft.poll().unwrap().is_none(),
        "no new F/T sample within one step"
    );
    // No string attached: the load cell says so.
    assert!(cell.poll().is_err());
    let s = arm.read().unwrap();
    assert!((s.ee_in_world.translation.vector - Vector3::new(0.0, 0.0, 0.3)).norm() < 0.2);
}

#[test]
fn stacked_cups_topple_when_pushed_unevenly() {
    let mut w = world("wuji", false);
    let first = w.add_object(ObjectKind::StackedCups, 0.0, 0.0);
    let top = first + 2;
    let top_z = w.object_pose(top).unwrap().translation.z;
    // The side of the hand meets the top cup above its centre of mass (a
    // one-sided load on the stack) and keeps going.
    let z = top_z + 0.018;
    w.teleport_arm(&palm_down_at(-0.06, -0.16, z));
    w.advance(0.1);
    w.command_arm(&palm_down_at(-0.06, -0.02, z));
    w.advance(1.5);
    let pose = w.object_pose(top).unwrap();
    let tilt = pose
        .rotation
        .angle_to(&UnitQuaternion::identity())
        .to_degrees();
    let below = w.object_pose(first).unwrap();
    assert!(
        tilt > 45.0 || pose.translation.z < top_z - 0.05,
        "the top cup stayed up: tilt {tilt}°"
    );
    // The bottom cup was not touched and stays where it was.
    assert!(below.translation.vector.xy().norm() < 0.01);
}

#[test]
fn the_scripted_operator_drives_glove_tracker_and_pedal_through_the_traits() {
    use devices::sim::{OperatorConfig, ScriptedOperator};
    use devices::{Glove, Pedal, Tracker};
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let mut w = SimWorld::new(hand.clone(), WorldConfig::default()).unwrap();
    let obj = w.add_object(ObjectKind::Guava, 0.0, 0.0);
    let op = ScriptedOperator::new(
        &hand,
        OperatorConfig {
            object: ObjectKind::Guava,
            ..Default::default()
        },
    )
    .unwrap();
    let duration = op.duration_s();
    let sim = Sim::new(w, Some(op), Some(obj));
    let (mut glove, mut tracker, mut pedal) = (sim.glove(), sim.tracker(), sim.pedal());
    let (mut frames, mut poses, mut pressed, mut released_after_press) = (0, 0, false, false);
    let mut last_t = None;
    while (sim.time_ns() as f64) * 1e-9 < duration {
        sim.advance(0.01);
        if let Some(g) = glove.poll().unwrap() {
            assert_eq!(retarget::keypoints::validate(&g.keypoints_in_wrist), Ok(()));
            assert!(
                last_t.is_none_or(|t| g.t_ns > t),
                "glove times must increase"
            );
            last_t = Some(g.t_ns);
            frames += 1;
        }
        if tracker.poll().unwrap().is_some() {
            poses += 1;
        }
        if let Some(p) = pedal.poll().unwrap() {
            released_after_press |= pressed && !p.clutch;
            pressed |= p.clutch;
        }
    }
    // 60 Hz glove and 100 Hz tracker over the script.
    let expect_glove = (duration * 60.0) as usize;
    assert!(
        frames + 2 >= expect_glove && frames <= expect_glove + 2,
        "{frames} glove frames in {duration} s"
    );
    assert!(poses >= (duration * 95.0) as usize);
    assert!(
        pressed && released_after_press,
        "the operator should clutch once"
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

    /// Whatever is sent, the hand behind the guard only sees commands inside
    /// its joint limits.
    #[test]
    fn the_joint_limit_guard_never_lets_a_command_out_of_the_limits(
        cmds in proptest::collection::vec(proptest::collection::vec(proptest::prelude::prop_oneof![
            -10.0f64..10.0,
            proptest::prelude::Just(f64::NAN),
            proptest::prelude::Just(f64::INFINITY),
        ], 6), 1..20)
    ) {
        let sim = Sim::new(world("inspire", false), None, None);
        let mut guard = devices::JointLimitGuard::new(sim.hand());
        let info = guard.info().clone();
        for c in &cmds {
            let applied = guard.send(c).unwrap().to_vec();
            let seen = sim.with_world(|w| w.q_cmd_rad().to_vec());
            for j in 0..info.dof_count() {
                proptest::prop_assert!(applied[j] >= info.lower_rad[j] && applied[j] <= info.upper_rad[j]);
                proptest::prop_assert!(seen[j] >= info.lower_rad[j] && seen[j] <= info.upper_rad[j]);
            }
        }
    }
}

/// The rig's spring and pull direction: a soft spring lets the finger close
/// further under a load that builds up, and a pull turned sideways loads the
/// abduction joint (grasps load it; a straight pull barely does).
#[test]
fn the_tether_spring_and_a_sideways_pull_shape_the_load() {
    let run = |setup: devices::TetherSetup| {
        let mut w = world("wuji", false);
        w.teleport_arm(&palm_down_at(0.0, 0.0, 0.35));
        let mut q = w.q_rad().to_vec();
        let flex = flexion_dofs(&w, FingerName::Index);
        for &d in &flex {
            q[d] = 0.3;
        }
        w.teleport_hand(&q).unwrap();
        let tether = w.tether_behind(FingerName::Index, 0.12, &setup).unwrap();
        w.attach_tether(tether).unwrap();
        let mut cmd = q.clone();
        for &d in &flex {
            cmd[d] = 0.5;
        }
        w.command_hand(&cmd).unwrap();
        w.advance(1.5);
        let abduction = w.hand().finger(FingerName::Index).unwrap().dofs[1];
        let closed: f64 = flex.iter().map(|&d| w.q_rad()[d] - 0.3).sum();
        (
            closed,
            w.true_torque_nm()[abduction],
            w.true_torque_nm()[flex[0]],
            w.tether_tension_n(),
        )
    };
    let string = run(devices::TetherSetup::string(0.0));
    let spring = run(devices::TetherSetup {
        spring_n_per_m: 300.0,
        ..devices::TetherSetup::string(0.0)
    });
    let sideways = run(devices::TetherSetup {
        lateral_rad: 0.6,
        ..devices::TetherSetup::string(0.0)
    });
    eprintln!("string {string:?}\nspring {spring:?}\nsideways {sideways:?}");
    assert!(
        spring.0 > string.0 + 0.1,
        "closed {} vs {}",
        spring.0,
        string.0
    );
    assert!(spring.3 > 1.0, "the spring carries no load: {} N", spring.3);
    assert!(
        sideways.1.abs() > 0.3 * sideways.2.abs(),
        "abduction {} vs flexion {} N·m",
        sideways.1,
        sideways.2
    );
    assert!(string.1.abs() < 0.1 * string.2.abs());
    let bad = devices::TetherSetup {
        spring_n_per_m: -1.0,
        ..devices::TetherSetup::string(0.0)
    };
    assert!(
        world("wuji", false)
            .tether_behind(FingerName::Index, 0.12, &bad)
            .is_err()
    );
}

/// A watching operator closes further on a grip too weak to carry the
/// object (and only while holding it); a strong grip, a blind operator or
/// the release are left to the script.
#[test]
fn a_watching_operator_closes_further_on_a_weak_grip_only() {
    use devices::sim::{OperatorConfig, Phase, ScriptedOperator};
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let config = |watches_grip| OperatorConfig {
        object: ObjectKind::Mango,
        watches_grip,
        glove_noise_mm: 0.0,
        ..Default::default()
    };
    let lift_s = |op: &ScriptedOperator| op.phase_start_s(Phase::Lift).unwrap();
    // Watches a grip of `grip_n` from the start of the lift for 0.5 s; the
    // grip it then commands, and at the end of the script.
    let run = |watches: bool, grip_n: f64| {
        let mut op = ScriptedOperator::new(&hand, config(watches)).unwrap();
        let t0 = lift_s(&op);
        for i in 0..=50 {
            op.observe(t0 + f64::from(i) * 0.01, grip_n);
        }
        let after = op.sample(t0 + 0.5).grip;
        let end = op.duration_s() - 0.01;
        op.observe(end, 0.0);
        (after, op.sample(end).grip)
    };
    let (blind, _) = run(false, 0.0);
    let (strong, _) = run(true, 50.0);
    let (weak, released) = run(true, 0.0);
    assert!((strong - blind).abs() < 1e-12, "{strong} vs {blind}");
    assert!(
        weak > blind + 0.3 && weak <= 2.0,
        "weak grip: {weak} vs the script's {blind}"
    );
    assert!(released.abs() < 1e-9, "the release opens: {released}");
    // Before the hand has closed nothing changes, however weak the grip.
    let mut op = ScriptedOperator::new(&hand, config(true)).unwrap();
    let reach = op.phase_start_s(Phase::Approach).unwrap();
    let before = op.sample(reach + 0.1).grip;
    for i in 0..=50 {
        op.observe(f64::from(i) * 0.01, 0.0);
    }
    assert!((op.sample(reach + 0.1).grip - before).abs() < 1e-12);
}
