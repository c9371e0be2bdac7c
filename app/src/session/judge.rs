//! The judge: whether a simulated episode succeeded, from the world's
//! truth (the object's true pose and the crush events), in one place for
//! `dexstudio record`, `dexstudio sim` and the rollouts to come.
//!
//! The rule (defaults in [`Criteria::default`]): the object must be
//! - lifted: at least [`Criteria::lift_min_m`] above its rest height,
//!   continuously for at least [`Criteria::hold_min_s`] while the operator
//!   lifts and carries it (lift, transport, reposition);
//! - carried, not dropped: once lifted it stays that high until the carry
//!   ends (falling back below the mark before the place / handover phase is
//!   a drop);
//! - placed (pick-and-place): at the end it rests on the table (its height
//!   within [`Criteria::rest_tolerance_m`] of its rest height) within
//!   [`Criteria::place_tolerance_m`] of the place spot; or handed over
//!   (handover): at the end it is off the table, within
//!   [`Criteria::handover_tolerance_m`] of the person's grip;
//! - not crushed: no crush event on it, ever.
//!
//! A policy rollout is judged by the same rule with the goal
//! [`Goal::ReachLift`] (the paper's reach-and-lift, Sec. 4.4): there is no
//! operator and no phase, the whole rollout counts as lifting; lifted for
//! [`Criteria::hold_min_s`], not dropped (falling back below the mark after
//! a lift that long), still lifted at the end of the rollout, never crushed.
//!
//! The first rule broken, in that order of precedence (crushed first), is
//! the reason given.

use devices::sim::{ObjectKind, OperatorConfig, Phase, TaskKind};
use nalgebra::Vector3;

/// The thresholds of the rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Criteria {
    /// How far above its rest height the object counts as lifted, m.
    pub lift_min_m: f64,
    /// How long it must stay lifted, s.
    pub hold_min_s: f64,
    /// How far from the place spot (horizontally) it may end, m. Wide on
    /// purpose: the scripted operator presses the clutch mid-transport and
    /// does not correct for the re-anchoring afterwards, so a good episode
    /// sets the object down 6–18 cm from the spot (measured, inspire ·
    /// guava, seeds 0–9).
    pub place_tolerance_m: f64,
    /// How far from its rest height a placed object may end, m.
    pub rest_tolerance_m: f64,
    /// How far from the person's grip a handed-over object may end, m.
    pub handover_tolerance_m: f64,
}

impl Default for Criteria {
    fn default() -> Self {
        Self {
            lift_min_m: 0.02,
            hold_min_s: 0.5,
            place_tolerance_m: 0.20,
            rest_tolerance_m: 0.015,
            handover_tolerance_m: 0.10,
        }
    }
}

/// What the judge decided and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub success: bool,
    /// One line: what was seen ("lifted 92 mm for 2.4 s, carried, placed
    /// 12 mm from the spot") or the rule broken ("dropped at 5.2 s in
    /// transport, 1.1 s after lifting").
    pub reason: String,
    /// Highest height above rest while lifting or carrying, m.
    pub max_lift_m: f64,
    /// Longest continuous time lifted, s.
    pub lifted_s: f64,
    /// Height above rest at the end of the carry, m.
    pub carried_m: f64,
    pub crushed: bool,
}

impl Verdict {
    /// The verdict as episode metadata.
    pub fn to_meta(&self) -> recorder::VerdictMeta {
        recorder::VerdictMeta {
            success: self.success,
            reason: self.reason.clone(),
        }
    }
}

/// What the episode had to achieve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Goal {
    /// The scripted operator's task: lift and carry during its phases, then
    /// place or hand over.
    Task(TaskKind),
    /// A policy rollout: lift and keep it lifted to the end.
    ReachLift,
}

fn carrying(phase: Phase) -> bool {
    matches!(phase, Phase::Lift | Phase::Transport | Phase::Reposition)
}

/// Watches one episode sample by sample (no allocation) and gives the
/// verdict at the end.
#[derive(Clone, Debug)]
pub struct Judge {
    criteria: Criteria,
    goal: Goal,
    rest_height_m: f64,
    place_xy_m: [f64; 2],
    person_grip_m: Vector3<f64>,
    max_lift_m: f64,
    /// When the current lifted span began.
    lifted_since_s: Option<f64>,
    longest_lift_s: f64,
    dropped_at: Option<(f64, Phase, f64)>,
    crushed_at_s: Option<f64>,
    carried_m: f64,
    last: Option<Vector3<f64>>,
    /// The phase of the last observation.
    phase: Option<Phase>,
}

impl Judge {
    /// A judge for the task and object of an operator's script.
    pub fn new(config: &OperatorConfig, criteria: Criteria) -> Self {
        let h = config.handover_point_m;
        Self {
            criteria,
            goal: Goal::Task(config.task),
            rest_height_m: config.object.spec().rest_height_m,
            place_xy_m: config.place_xy_m,
            // Where the simulated person holds what it takes (see
            // `ScriptedOperator::person_pull`).
            person_grip_m: Vector3::new(h[0], h[1] + 0.25, h[2]),
            max_lift_m: 0.0,
            lifted_since_s: None,
            longest_lift_s: 0.0,
            dropped_at: None,
            crushed_at_s: None,
            carried_m: 0.0,
            last: None,
            phase: None,
        }
    }

    /// A judge of a reach-and-lift rollout of `object` (no operator).
    pub fn reach_and_lift(object: ObjectKind, criteria: Criteria) -> Self {
        Self {
            goal: Goal::ReachLift,
            ..Self::new(
                &OperatorConfig {
                    object,
                    ..OperatorConfig::default()
                },
                criteria,
            )
        }
    }

    pub fn goal(&self) -> Goal {
        self.goal
    }

    /// One instant of a reach-and-lift rollout: time, the object's true
    /// centre (world), whether it has been crushed by now.
    pub fn observe_rollout(&mut self, t_s: f64, object_m: Vector3<f64>, crushed: bool) {
        self.observe(t_s, Phase::Lift, object_m, crushed);
    }

    /// One instant: time, the operator's phase, the object's true centre
    /// (world) and whether it has been crushed by now.
    pub fn observe(&mut self, t_s: f64, phase: Phase, object_m: Vector3<f64>, crushed: bool) {
        if crushed && self.crushed_at_s.is_none() {
            self.crushed_at_s = Some(t_s);
        }
        self.last = Some(object_m);
        self.phase = Some(phase);
        let lift = object_m.z - self.rest_height_m;
        let reach_lift = self.goal == Goal::ReachLift;
        if !reach_lift && !carrying(phase) {
            if let Some(since) = self.lifted_since_s.take() {
                self.longest_lift_s = self.longest_lift_s.max(t_s - since);
            }
            return;
        }
        self.max_lift_m = self.max_lift_m.max(lift);
        self.carried_m = lift.max(0.0);
        if lift >= self.criteria.lift_min_m {
            let since = *self.lifted_since_s.get_or_insert(t_s);
            self.longest_lift_s = self.longest_lift_s.max(t_s - since);
        } else if let Some(since) = self.lifted_since_s.take() {
            // Fell back below the mark while still being carried (in a
            // rollout: after it had been held up long enough to count).
            let drop = if reach_lift {
                t_s - since >= self.criteria.hold_min_s
            } else {
                phase != Phase::Lift
            };
            if self.dropped_at.is_none() && drop {
                self.dropped_at = Some((t_s, phase, t_s - since));
            }
        }
    }

    /// Whether the episode has already failed for good (crushed, dropped, or
    /// the lift is over without the object rising): a planner stops such a
    /// trial there.
    pub fn hopeless(&self) -> bool {
        let past_lift = self
            .phase
            .is_some_and(|p| carrying(p) && p != Phase::Lift || p == Phase::Place);
        self.crushed_at_s.is_some()
            || self.dropped_at.is_some()
            || (past_lift && self.max_lift_m < self.criteria.lift_min_m)
    }

    /// A judge of a simulated episode (its operator's task and object).
    pub fn for_setup(setup: &super::sim::SimSetup) -> Self {
        Self::new(&setup.task.operator_config(), Criteria::default())
    }

    pub fn verdict(&self) -> Verdict {
        let c = &self.criteria;
        let fail = |reason: String| (false, reason);
        let (success, reason) = if let Some(t) = self.crushed_at_s {
            fail(format!("crushed at {t:.1} s"))
        } else if self.max_lift_m < c.lift_min_m {
            fail(format!(
                "never lifted: at most {:.0} mm above its rest (needs {:.0} mm)",
                self.max_lift_m.max(0.0) * 1e3,
                c.lift_min_m * 1e3
            ))
        } else if let Some((t, phase, after_s)) = self.dropped_at {
            fail(format!(
                "dropped at {t:.1} s in {}, {after_s:.1} s after lifting",
                phase.name()
            ))
        } else if self.longest_lift_s < c.hold_min_s {
            fail(format!(
                "lifted {:.0} mm but only for {:.2} s (needs {:.1} s)",
                self.max_lift_m * 1e3,
                self.longest_lift_s,
                c.hold_min_s
            ))
        } else if self.goal == Goal::ReachLift && self.carried_m < c.lift_min_m {
            fail(format!(
                "lifted {:.0} mm for {:.1} s, but {:.0} mm above its rest at the end",
                self.max_lift_m * 1e3,
                self.longest_lift_s,
                self.carried_m * 1e3
            ))
        } else if self.carried_m < c.lift_min_m {
            fail(format!(
                "not carried: {:.0} mm above its rest when the carry ended",
                self.carried_m * 1e3
            ))
        } else {
            let lifted = format!(
                "lifted {:.0} mm for {:.1} s, carried",
                self.max_lift_m * 1e3,
                self.longest_lift_s
            );
            let end = self.last.unwrap_or_else(Vector3::zeros);
            match self.goal {
                Goal::ReachLift => (
                    true,
                    format!(
                        "lifted {:.0} mm for {:.1} s, {:.0} mm up at the end",
                        self.max_lift_m * 1e3,
                        self.longest_lift_s,
                        self.carried_m * 1e3
                    ),
                ),
                Goal::Task(TaskKind::PickPlace) => {
                    let off = (end.x - self.place_xy_m[0]).hypot(end.y - self.place_xy_m[1]);
                    let dz = end.z - self.rest_height_m;
                    if dz.abs() > c.rest_tolerance_m {
                        fail(format!(
                            "{lifted}, not placed: it ended {:.0} mm from its rest height",
                            dz * 1e3
                        ))
                    } else if off > c.place_tolerance_m {
                        fail(format!(
                            "{lifted}, placed {:.0} mm from the spot (at most {:.0} mm)",
                            off * 1e3,
                            c.place_tolerance_m * 1e3
                        ))
                    } else {
                        (
                            true,
                            format!("{lifted}, placed {:.0} mm from the spot", off * 1e3),
                        )
                    }
                }
                Goal::Task(TaskKind::Handover) => {
                    let off = (end - self.person_grip_m).norm();
                    let up = end.z - self.rest_height_m;
                    if up < c.lift_min_m || off > c.handover_tolerance_m {
                        fail(format!(
                            "{lifted}, not handed over: it ended {:.0} mm from the person's grip",
                            off * 1e3
                        ))
                    } else {
                        (
                            true,
                            format!("{lifted}, handed over ({:.0} mm from the grip)", off * 1e3),
                        )
                    }
                }
            }
        };
        Verdict {
            success,
            reason,
            max_lift_m: self.max_lift_m.max(0.0),
            lifted_s: self.longest_lift_s,
            carried_m: self.carried_m,
            crushed: self.crushed_at_s.is_some(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use devices::sim::ObjectKind;

    /// A synthetic pick-and-place trace at 100 Hz: rest until 2 s, lift to
    /// `height(t)` while carrying from 2 s to 6 s, then place at `end`.
    fn judge(height: impl Fn(f64) -> f64, end: [f64; 3], crushed_at_s: Option<f64>) -> Verdict {
        let config = OperatorConfig {
            object: ObjectKind::Guava,
            ..OperatorConfig::default()
        };
        let rest = config.object.spec().rest_height_m;
        let mut j = Judge::new(&config, Criteria::default());
        for i in 0..800 {
            let t = f64::from(i) * 0.01;
            let phase = match t {
                t if t < 2.0 => Phase::Grasp,
                t if t < 3.0 => Phase::Lift,
                t if t < 6.0 => Phase::Transport,
                t if t < 7.0 => Phase::Place,
                _ => Phase::Retreat,
            };
            let p = if t < 6.0 {
                Vector3::new(
                    0.0,
                    0.18 * ((t - 2.0) / 4.0).clamp(0.0, 1.0),
                    rest + height(t),
                )
            } else {
                Vector3::from(end)
            };
            j.observe(t, phase, p, crushed_at_s.is_some_and(|c| t >= c));
        }
        j.verdict()
    }

    fn lift(t: f64) -> f64 {
        if t < 2.0 {
            0.0
        } else {
            (0.1 * (t - 2.0)).min(0.08)
        }
    }

    #[test]
    fn lifted_carried_and_placed_succeeds() {
        let rest = ObjectKind::Guava.spec().rest_height_m;
        let v = judge(lift, [0.01, 0.18, rest], None);
        assert!(v.success, "{}", v.reason);
        assert!(v.reason.contains("placed 10 mm"), "{}", v.reason);
        assert!((v.max_lift_m - 0.08).abs() < 1e-9);
        assert!(v.lifted_s > 3.0);
    }

    #[test]
    fn lifted_then_dropped_fails_saying_when() {
        let rest = ObjectKind::Guava.spec().rest_height_m;
        let v = judge(
            |t| if t < 4.0 { lift(t) } else { 0.0 },
            [0.0, 0.1, rest],
            None,
        );
        assert!(!v.success);
        assert!(
            v.reason.starts_with("dropped at 4.0 s in transport"),
            "{}",
            v.reason
        );
    }

    #[test]
    fn crushed_fails_even_when_carried() {
        let rest = ObjectKind::Guava.spec().rest_height_m;
        let v = judge(lift, [0.0, 0.18, rest], Some(2.5));
        assert!(!v.success && v.crushed);
        assert_eq!(v.reason, "crushed at 2.5 s");
    }

    #[test]
    fn never_lifted_fails() {
        let rest = ObjectKind::Guava.spec().rest_height_m;
        let v = judge(
            |t| if t > 2.0 { 0.005 } else { 0.0 },
            [0.0, 0.0, rest],
            None,
        );
        assert!(!v.success);
        assert!(
            v.reason.starts_with("never lifted: at most 5 mm"),
            "{}",
            v.reason
        );
    }

    /// A reach-and-lift rollout at 100 Hz over 6 s with the object at
    /// `height(t)` above its rest.
    fn rollout(height: impl Fn(f64) -> f64) -> Verdict {
        let rest = ObjectKind::Egg.spec().rest_height_m;
        let mut j = Judge::reach_and_lift(ObjectKind::Egg, Criteria::default());
        for i in 0..600 {
            let t = f64::from(i) * 0.01;
            j.observe_rollout(t, Vector3::new(0.0, 0.0, rest + height(t)), false);
        }
        j.verdict()
    }

    #[test]
    fn a_rollout_succeeds_when_still_lifted_at_the_end() {
        let v = rollout(|t| (0.05 * (t - 2.0)).clamp(0.0, 0.06));
        assert!(v.success, "{}", v.reason);
        assert!(v.reason.contains("60 mm up at the end"), "{}", v.reason);
        // Lifted long enough, then let go: a drop.
        let v = rollout(|t| if (2.0..4.0).contains(&t) { 0.05 } else { 0.0 });
        assert!(
            !v.success && v.reason.starts_with("dropped at 4.0 s"),
            "{}",
            v.reason
        );
        // A twitch above the mark, then lifted to the end: a success.
        let v = rollout(|t| match t {
            t if (1.0..1.2).contains(&t) => 0.03,
            t if t >= 3.0 => 0.04,
            _ => 0.0,
        });
        assert!(v.success, "{}", v.reason);
        // Lifted too briefly, never at the end.
        let v = rollout(|t| if (5.0..5.3).contains(&t) { 0.05 } else { 0.0 });
        assert!(
            !v.success && v.reason.contains("but only for"),
            "{}",
            v.reason
        );
        assert!(!rollout(|_| 0.0).success);
    }

    #[test]
    fn a_brief_lift_or_a_bad_placement_fails() {
        let rest = ObjectKind::Guava.spec().rest_height_m;
        // Above the mark for 0.3 s, in the lift phase only.
        let v = judge(
            |t| if (2.2..2.5).contains(&t) { 0.03 } else { 0.0 },
            [0.0, 0.0, rest],
            None,
        );
        assert!(!v.success);
        assert!(v.reason.contains("but only for 0.2"), "{}", v.reason);
        let v = judge(lift, [0.0, 0.45, rest], None);
        assert!(
            !v.success && v.reason.contains("placed 270 mm"),
            "{}",
            v.reason
        );
        let v = judge(lift, [0.0, 0.18, rest + 0.05], None);
        assert!(
            !v.success && v.reason.contains("not placed"),
            "{}",
            v.reason
        );
    }
}
