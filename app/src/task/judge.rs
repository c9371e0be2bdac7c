//! Each phase judged from world truth by its rule (`spec::SuccessRule`):
//! lifted and carried at the phase's end, inside / at the goal / received
//! at the episode's end (a placed cup must still stand when the pyramid is
//! done). A crush while a phase runs fails it; a phase the machine never
//! reached fails as such. Transport also measures the steady grasp: how far
//! the object moved relative to the hand (slip).

use devices::sim::props::{BASKET_INNER_HALF_M, BASKET_WALL_HEIGHT_M, BASKET_WALL_M};
use devices::sim::{SimWorld, Touched};
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;

use super::spec::SuccessRule;

/// A carried object that moves this far relative to the hand has been
/// dropped, m.
pub const DROP_SLIP_M: f64 = 0.03;
/// An object whose centre is this far below the table top has fallen off
/// it (the world has no floor: it falls on), m.
pub const OFF_TABLE_Z_M: f64 = -0.05;

/// The verdict on an object that has fallen off the table.
fn off_table(centre: &Vector3<f64>) -> Option<(bool, String)> {
    (centre.z < OFF_TABLE_Z_M).then(|| (false, "fell off the table".to_owned()))
}

/// One phase's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PhaseVerdict {
    pub phase: String,
    pub success: bool,
    pub reason: String,
    /// The object's largest motion relative to the hand through the phase, m.
    pub slip_m: f64,
    /// What the phase measured from world truth.
    pub measured: PhaseMeasures,
}

/// World-truth measures of one phase (for the report; the verdict does not
/// use them beyond what its reason says).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PhaseMeasures {
    /// The largest normal force of one hand contact on the object, N (the
    /// crush threshold is per contact).
    pub peak_contact_n: f64,
    /// The largest sum of the hand's normal forces on the object, N.
    pub peak_grip_n: f64,
    /// The hand root's largest acceleration, m/s² (from its velocity
    /// between session ticks, as the steady grasp sees it).
    pub peak_accel_m_s2: f64,
    /// The person's largest pull on the object, N.
    pub peak_pull_n: f64,
    /// The largest change of the (noise-free) wrist force, in the world,
    /// from its value when the phase began, N.
    pub peak_wrist_delta_n: f64,
    /// The object's centre in the hand-root frame when the phase began, m.
    pub object_in_root_m: [f64; 3],
    /// The object's bottom centre less the goal at the phase's end, m.
    pub end_offset_m: [f64; 3],
    /// The largest motion of any other object from where it was when the
    /// phase began, m (what the phase knocked: a cup off the pile).
    pub others_moved_m: f64,
}

/// What the judge knows of one phase.
#[derive(Clone, Debug)]
pub struct PhaseJudge {
    pub name: String,
    pub rule: SuccessRule,
    /// The object's world index.
    pub object: usize,
    /// Where its bottom centre should end (transport, place), world, m.
    pub goal_bottom_m: Vector3<f64>,
    pub half_height_m: f64,
    /// For `Inside`: the basket's world index.
    pub container: Option<usize>,
    /// For `Received`: where the person holds what it takes.
    pub person_grip_m: Option<Vector3<f64>>,
    reached: bool,
    ended: bool,
    start_z: f64,
    in_root_at_start: Option<Vector3<f64>>,
    /// Every object's centre when the phase began.
    others_at_start: Vec<Vector3<f64>>,
    slip_m: f64,
    measured: PhaseMeasures,
    wrist_at_start_n: Option<Vector3<f64>>,
    last_velocity: Option<(f64, Vector3<f64>)>,
    min_z: f64,
    crushed_at_s: Option<f64>,
    end_verdict: Option<(bool, String)>,
}

impl PhaseJudge {
    pub fn new(
        name: &str,
        rule: SuccessRule,
        object: usize,
        goal_bottom_m: Vector3<f64>,
        half_height_m: f64,
    ) -> Self {
        Self {
            name: name.to_owned(),
            rule,
            object,
            goal_bottom_m,
            half_height_m,
            container: None,
            person_grip_m: None,
            reached: false,
            ended: false,
            start_z: 0.0,
            in_root_at_start: None,
            others_at_start: Vec::new(),
            slip_m: 0.0,
            measured: PhaseMeasures::default(),
            wrist_at_start_n: None,
            last_velocity: None,
            min_z: f64::INFINITY,
            crushed_at_s: None,
            end_verdict: None,
        }
    }

    fn bottom(&self, centre: &Vector3<f64>) -> Vector3<f64> {
        centre - Vector3::new(0.0, 0.0, self.half_height_m)
    }
}

/// The judge of one episode.
#[derive(Clone, Debug)]
pub struct TaskJudge {
    pub phases: Vec<PhaseJudge>,
    active: Option<usize>,
    crushes_seen: usize,
}

fn pose_of(w: &SimWorld, i: usize) -> Option<Isometry3<f64>> {
    w.object_pose(i)
}

/// The noise-free wrist force in the world frame, N.
fn wrist_in_world_n(w: &SimWorld) -> Vector3<f64> {
    w.root_in_world().rotation * w.wrist_wrench_raw().force_n
}

impl TaskJudge {
    pub fn new(phases: Vec<PhaseJudge>) -> Self {
        Self {
            phases,
            active: None,
            crushes_seen: 0,
        }
    }

    /// After each step: the machine's active phase (`None` once it has
    /// finished) and the world.
    pub fn observe(&mut self, active: Option<usize>, w: &SimWorld) {
        let t = w.time_s();
        if active != self.active {
            if let Some(i) = self.active {
                self.end_phase(i, w);
            }
            if let Some(i) = active
                && let Some(p) = self.phases.get_mut(i)
            {
                p.reached = true;
                if let Some(pose) = pose_of(w, p.object) {
                    p.start_z = pose.translation.vector.z;
                    let in_root = w
                        .root_in_world()
                        .inverse_transform_point(&pose.translation.vector.into())
                        .coords;
                    p.in_root_at_start = Some(in_root);
                    p.measured.object_in_root_m = [in_root.x, in_root.y, in_root.z];
                }
                p.wrist_at_start_n = Some(wrist_in_world_n(w));
                p.others_at_start.clear();
                p.others_at_start.extend(
                    (0..w.objects().len())
                        .map(|k| pose_of(w, k).map_or(Vector3::zeros(), |q| q.translation.vector)),
                );
            }
            self.active = active;
        }
        let crushes = w.crush_events().len();
        if crushes > self.crushes_seen {
            self.crushes_seen = crushes;
            if let Some(p) = self.active.and_then(|i| self.phases.get_mut(i)) {
                p.crushed_at_s.get_or_insert(t);
            }
        }
        if let Some(p) = self.active.and_then(|i| self.phases.get_mut(i))
            && let Some(pose) = pose_of(w, p.object)
        {
            let c = pose.translation.vector;
            p.min_z = p.min_z.min(c.z);
            if let Some(start) = p.in_root_at_start {
                let now = w.root_in_world().inverse_transform_point(&c.into()).coords;
                p.slip_m = p.slip_m.max((now - start).norm());
            }
            let m = &mut p.measured;
            for (k, start) in p.others_at_start.iter().enumerate() {
                if k != p.object
                    && let Some(q) = pose_of(w, k)
                {
                    m.others_moved_m = m.others_moved_m.max((q.translation.vector - start).norm());
                }
            }
            for k in w.contacts() {
                if k.touched == Touched::Object(p.object) {
                    m.peak_contact_n = m.peak_contact_n.max(k.normal_force_n);
                }
            }
            m.peak_grip_n = m.peak_grip_n.max(w.grip_force_n(p.object));
            m.peak_pull_n = m.peak_pull_n.max(w.person_force_n().norm());
            if let Some(f0) = p.wrist_at_start_n {
                m.peak_wrist_delta_n = m.peak_wrist_delta_n.max((wrist_in_world_n(w) - f0).norm());
            }
            let v = w.arm_velocity().0;
            if let Some((t0, v0)) = p.last_velocity
                && t > t0
            {
                m.peak_accel_m_s2 = m.peak_accel_m_s2.max((v - v0).norm() / (t - t0));
            }
            p.last_velocity = Some((t, v));
        }
    }

    fn end_phase(&mut self, i: usize, w: &SimWorld) {
        let Some(p) = self.phases.get_mut(i) else {
            return;
        };
        p.ended = true;
        let Some(pose) = pose_of(w, p.object) else {
            return;
        };
        let c = pose.translation.vector;
        let off = p.bottom(&c) - p.goal_bottom_m;
        p.measured.end_offset_m = [off.x, off.y, off.z];
        p.end_verdict = off_table(&c).or(match &p.rule {
            SuccessRule::Lifted { min_m } => {
                let up = c.z - p.start_z;
                Some(if up >= *min_m {
                    (true, format!("lifted {:.0} mm", up * 1e3))
                } else {
                    (
                        false,
                        format!("lifted {:.0} mm (needs {:.0} mm)", up * 1e3, min_m * 1e3),
                    )
                })
            }
            SuccessRule::Carried { tolerance_m } => {
                let off = (p.bottom(&c) - p.goal_bottom_m).norm();
                Some(if p.slip_m > DROP_SLIP_M {
                    (
                        false,
                        format!("dropped: it moved {:.0} mm in the hand", p.slip_m * 1e3),
                    )
                } else if off > *tolerance_m {
                    (
                        false,
                        format!(
                            "carried to {:.0} mm from the goal (dx {:.0}, dy {:.0}, dz {:.0} mm)",
                            off * 1e3,
                            p.measured.end_offset_m[0] * 1e3,
                            p.measured.end_offset_m[1] * 1e3,
                            p.measured.end_offset_m[2] * 1e3
                        ),
                    )
                } else {
                    (
                        true,
                        format!(
                            "carried to {:.0} mm from the goal, slip {:.1} mm",
                            off * 1e3,
                            p.slip_m * 1e3
                        ),
                    )
                })
            }
            _ => None,
        });
    }

    /// The verdicts, at the episode's end.
    pub fn finish(&mut self, w: &SimWorld) -> Vec<PhaseVerdict> {
        if let Some(i) = self.active.take() {
            self.end_phase(i, w);
        }
        self.phases
            .iter()
            .map(|p| {
                let (success, reason) = if !p.reached {
                    (false, "not reached".to_owned())
                } else if let Some(t) = p.crushed_at_s {
                    (false, format!("crushed at {t:.1} s"))
                } else if let Some(v) = &p.end_verdict {
                    v.clone()
                } else {
                    final_rule(p, w)
                };
                PhaseVerdict {
                    phase: p.name.clone(),
                    success,
                    reason,
                    slip_m: p.slip_m,
                    measured: p.measured,
                }
            })
            .collect()
    }
}

/// The rules judged on the episode's final state.
fn final_rule(p: &PhaseJudge, w: &SimWorld) -> (bool, String) {
    let Some(pose) = pose_of(w, p.object) else {
        return (false, "the object is gone".into());
    };
    let c = pose.translation.vector;
    if let Some(v) = off_table(&c) {
        return v;
    }
    let held = w
        .contacts()
        .iter()
        .any(|k| k.touched == Touched::Object(p.object));
    match &p.rule {
        SuccessRule::Inside { .. } => {
            let Some(b) = p.container.and_then(|i| pose_of(w, i)) else {
                return (false, "no basket".into());
            };
            let local = b.inverse_transform_point(&c.into());
            let [hx, hy] = BASKET_INNER_HALF_M;
            let inside = local.x.abs() <= hx && local.y.abs() <= hy;
            let low = local.z <= BASKET_WALL_HEIGHT_M + p.half_height_m && local.z >= BASKET_WALL_M;
            if held {
                (false, "still in the hand".into())
            } else if inside && low {
                (
                    true,
                    format!(
                        "in the basket ({:.0}, {:.0}) mm from its centre",
                        local.x * 1e3,
                        local.y * 1e3
                    ),
                )
            } else {
                (
                    false,
                    format!(
                        "not in the basket: ({:.0}, {:.0}, {:.0}) mm from its floor's centre",
                        local.x * 1e3,
                        local.y * 1e3,
                        (local.z - BASKET_WALL_M) * 1e3
                    ),
                )
            }
        }
        SuccessRule::AtGoal { tolerance_m } => {
            let off = p.bottom(&c) - p.goal_bottom_m;
            if held {
                (false, "still in the hand".into())
            } else if off.norm() <= *tolerance_m {
                (true, format!("at the goal ({:.0} mm)", off.norm() * 1e3))
            } else {
                (
                    false,
                    format!(
                        "{:.0} mm from the goal (dx {:.0}, dy {:.0}, dz {:.0} mm)",
                        off.norm() * 1e3,
                        off.x * 1e3,
                        off.y * 1e3,
                        off.z * 1e3
                    ),
                )
            }
        }
        SuccessRule::Received { tolerance_m } => {
            let Some(grip) = p.person_grip_m else {
                return (false, "no person".into());
            };
            let off = (c - grip).norm();
            // A drop: it fell well below where the handover began.
            let fell = p.start_z - p.min_z;
            if held {
                (
                    false,
                    format!("still in the hand ({:.0} mm from the person)", off * 1e3),
                )
            } else if fell > 0.05 {
                (false, format!("dropped: it fell {:.0} mm", fell * 1e3))
            } else if off > *tolerance_m {
                (false, format!("{:.0} mm from the person's grip", off * 1e3))
            } else {
                (
                    true,
                    format!("received ({:.0} mm from the person's grip)", off * 1e3),
                )
            }
        }
        SuccessRule::Lifted { .. } | SuccessRule::Carried { .. } => (false, "not judged".into()),
    }
}

#[cfg(test)]
mod tests {
    use devices::sim::{ObjectKind, SimWorld, WorldConfig};
    use nalgebra::{Isometry3, Vector3};

    use super::*;

    /// What a phase knocks: the largest motion of the other objects from
    /// where they were when it began, not its own object's.
    #[test]
    fn a_phase_measures_what_it_knocked() {
        let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
        let mut w = SimWorld::new(hand, WorldConfig::default()).unwrap();
        let resting = w.add_object(ObjectKind::Guava, 0.1, -0.1);
        // A cup 8 cm above the table: it falls while the phases run.
        let spec = ObjectKind::StackedCups.spec();
        let falling = w.add_body(
            spec.clone(),
            Isometry3::translation(0.1, 0.15, spec.rest_height_m + 0.08),
        );
        let lifted = SuccessRule::Lifted { min_m: 0.03 };
        let mut judge = TaskJudge::new(vec![
            PhaseJudge::new("still", lifted.clone(), resting, Vector3::zeros(), 0.03),
            PhaseJudge::new("fall", lifted, falling, Vector3::zeros(), 0.03),
        ]);
        judge.observe(Some(0), &w);
        let start = w.object_pose(falling).unwrap().translation.vector;
        w.advance(0.3);
        judge.observe(Some(0), &w);
        let moved = (w.object_pose(falling).unwrap().translation.vector - start).norm();
        judge.observe(Some(1), &w);
        w.advance(0.3);
        judge.observe(Some(1), &w);
        let v = judge.finish(&w);
        assert!(moved > 0.02, "the cup fell {moved} m");
        assert!((v[0].measured.others_moved_m - moved).abs() < 1e-9);
        // The guava lay still while the cup (the second phase's own object)
        // came to rest.
        assert!(
            v[1].measured.others_moved_m < 1e-3,
            "{}",
            v[1].measured.others_moved_m
        );
    }

    /// An object knocked off the table is said to be, not "lifted −250 m".
    #[test]
    fn an_object_off_the_table_is_named() {
        let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
        let mut w = SimWorld::new(hand, WorldConfig::default()).unwrap();
        let spec = ObjectKind::StackedCups.spec();
        // Beyond the table's edge (x ±0.6 m): it falls.
        let cup = w.add_body(spec, Isometry3::translation(0.7, 0.0, 0.05));
        let on = w.add_object(ObjectKind::Guava, 0.1, -0.1);
        let phase = |name: &str, rule: SuccessRule, object: usize| {
            PhaseJudge::new(name, rule, object, Vector3::zeros(), 0.03)
        };
        let mut judge = TaskJudge::new(vec![
            phase("lift", SuccessRule::Lifted { min_m: 0.03 }, cup),
            phase("place", SuccessRule::AtGoal { tolerance_m: 0.02 }, cup),
            phase("still", SuccessRule::Lifted { min_m: 0.03 }, on),
        ]);
        judge.observe(Some(0), &w);
        w.advance(0.5);
        judge.observe(Some(1), &w);
        judge.observe(Some(2), &w);
        let v = judge.finish(&w);
        assert_eq!(v[0].reason, "fell off the table");
        assert_eq!(v[1].reason, "fell off the table");
        assert!(v[2].reason.starts_with("lifted"), "{}", v[2].reason);
    }
}
