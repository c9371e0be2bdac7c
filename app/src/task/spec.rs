//! A long-horizon task as a file (`assets/tasks/*.toml`): its objects and
//! where a scene may put them, the goals grounded relative to other
//! keypoints, the prompt card a vision-language model is sent, and the
//! phases with their primitive, target, timeout and success rule.
//!
//! Typed (`deny_unknown_fields`) and validated at load: an unknown body or
//! object, a phase aimed at a label the card does not ask for, a card
//! without labels, an area or goal off the table or beyond the arm's reach
//! are refused with the file and line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use devices::sim::aims::gesture_from_name;
use devices::sim::world::{ARM_BASE_IN_WORLD_M, ARM_REACH_M, TABLE_HALF_M};
use devices::sim::{GraspAim, TaskBody};
use retarget::FingerName;
use retarget::human::Gesture;
use serde::Deserialize;
use toml::Spanned;

use crate::grounding::{LabelKind, PromptCard};

/// Refused task files.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("{path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Invalid {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// A range a scene draws from uniformly: [lo, hi].
pub type Range = [f64; 2];

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// The name phases refer to it by.
    pub id: String,
    /// What it is (`devices::sim::TaskBody`: starfruit, basket, plate, bun,
    /// cup_pile).
    pub body: Spanned<String>,
    /// Where its centre may be drawn on the table, world, m.
    pub x_m: Spanned<Range>,
    pub y_m: Spanned<Range>,
    /// Its turn about world z, degrees.
    #[serde(default)]
    pub yaw_deg: Range,
    /// The card label that grounds it (its box's centre).
    pub label: Spanned<String>,
}

/// A keypoint grounded relative to another (the pyramid's displacements):
/// `label` = `from` + `offset_m`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RelativeSpec {
    pub label: Spanned<String>,
    pub from: Spanned<String>,
    /// World frame (x forward, y left, z up), m.
    pub offset_m: [f64; 3],
}

/// Which primitive runs a phase.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PrimitiveKind {
    /// Reach, grasp and lift (the scripted operator, or MARC).
    ReachLift,
    /// Carry to above the goal (steady grasp; the arm by a pose target).
    Transport,
    /// Lower to the goal, open, retreat.
    Place,
    /// β-admittance: release to a person pulling, the arm yielding.
    Handover,
}

impl PrimitiveKind {
    pub fn name(self) -> &'static str {
        match self {
            Self::ReachLift => "reach_lift",
            Self::Transport => "transport",
            Self::Place => "place",
            Self::Handover => "handover",
        }
    }
}

/// A phase's success rule, judged from world truth.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "rule", rename_all = "snake_case", deny_unknown_fields)]
pub enum SuccessRule {
    /// At the phase's end the object is at least `min_m` above where it
    /// started.
    Lifted { min_m: f64 },
    /// Through the phase it never falls back toward its start (a drop), and
    /// it ends within `tolerance_m` of the goal.
    Carried { tolerance_m: f64 },
    /// At the episode's end it rests inside the basket `object`.
    Inside { object: String },
    /// At the episode's end its bottom is within `tolerance_m` of the goal.
    AtGoal { tolerance_m: f64 },
    /// At the episode's end the person holds it, the hand has let go, and
    /// it never fell on the way.
    Received { tolerance_m: f64 },
}

#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PhaseSpec {
    pub name: String,
    pub primitive: PrimitiveKind,
    /// The object it handles (an object id).
    pub object: Spanned<String>,
    /// Which of the object's bodies, bottom first (default: the top one).
    #[serde(default)]
    pub part: Option<usize>,
    /// The keypoint it aims at (a card label) ...
    pub at: Spanned<String>,
    /// ... displaced by this, world, m.
    #[serde(default)]
    pub offset_m: [f64; 3],
    /// How far the end effector may be from its target to count as there.
    #[serde(default = "default_tolerance_m")]
    pub tolerance_m: f64,
    pub timeout_s: Spanned<f64>,
    pub success: SuccessRule,
    /// The grasp aims this reach plans per hand (the part it picks may not
    /// grasp like the whole object the shipped aims were planned on: a
    /// bun's top half, a cup taken off a pile); a hand without one uses
    /// its shipped aim for the body's grasp kind.
    #[serde(default)]
    pub aim: Vec<AimSpec>,
}

/// One hand's grasp aim (`devices::sim::GraspAim`) in a task file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AimSpec {
    /// The bundled hand's name.
    pub hand: Spanned<String>,
    /// tripod, power, pinch_index, pinch_middle.
    pub gesture: Spanned<String>,
    /// The roll about the finger axis, degrees (0: palm down).
    pub roll_deg: f64,
    /// The part's centre relative to the gesture's pinch point, hand-root
    /// frame, m.
    pub offset_m: [f64; 3],
    /// How far the operator closes (1: the gesture's pose, up to 2: a fist).
    pub squeeze: f64,
    /// The fingertip force target f_d, N (absent: the family's default).
    #[serde(default)]
    pub force_n: Option<f64>,
    /// The scripted reach starts lifting halfway through the grasp's
    /// closing and is this much higher by the time it has closed, m (a part
    /// on a pile leaves the one below before the closing fingers drag it
    /// along); 0: it lifts after the grasp, as on the table.
    #[serde(default)]
    pub lift_while_closing_m: f64,
}

impl AimSpec {
    /// The gesture, if it is one a task file may name (the error in
    /// `validate` lists them).
    fn gesture(&self) -> Option<Gesture> {
        let g = gesture_from_name(self.gesture.get_ref())?;
        matches!(
            g,
            Gesture::Tripod
                | Gesture::PowerGrasp
                | Gesture::Pinch(FingerName::Index | FingerName::Middle)
        )
        .then_some(g)
    }

    /// The aim (validated at load).
    pub fn grasp_aim(&self) -> Option<GraspAim> {
        Some(GraspAim {
            gesture: self.gesture()?,
            roll_rad: self.roll_deg.to_radians(),
            offset_in_root_m: nalgebra::Vector3::from(self.offset_m),
            squeeze: self.squeeze,
            force_target_n: self.force_n,
            planned_success: 0.0,
        })
    }

    fn validate(&self) -> Result<(), (std::ops::Range<usize>, String)> {
        if self.gesture().is_none() {
            return Err((
                self.gesture.span(),
                format!(
                    "unknown gesture {:?}; one of tripod, power, pinch_index, pinch_middle",
                    self.gesture.get_ref()
                ),
            ));
        }
        let offsets_ok = self
            .offset_m
            .iter()
            .all(|v| v.is_finite() && v.abs() <= 0.1);
        let squeeze_ok = self.squeeze.is_finite() && self.squeeze > 0.0 && self.squeeze <= 2.0;
        let force_ok = self
            .force_n
            .is_none_or(|f| f.is_finite() && f > 0.0 && f <= 10.0);
        let early_ok = self.lift_while_closing_m.is_finite()
            && (0.0..=MAX_LIFT_WHILE_CLOSING_M).contains(&self.lift_while_closing_m);
        if !(offsets_ok && squeeze_ok && force_ok && early_ok && self.roll_deg.is_finite()) {
            return Err((
                self.hand.span(),
                format!(
                    "aim for {}: offsets within ±0.1 m, squeeze in (0, 2], force_n in (0, 10] N, \
                     lift_while_closing_m in [0, {MAX_LIFT_WHILE_CLOSING_M}] m",
                    self.hand.get_ref()
                ),
            ));
        }
        Ok(())
    }
}

impl PhaseSpec {
    /// The task's own aim for `hand`, if it plans one.
    pub fn aim_for(&self, hand: &str) -> Option<GraspAim> {
        self.aim_spec_for(hand).and_then(AimSpec::grasp_aim)
    }

    /// How far `hand`'s scripted reach lifts while its grasp closes, m (0
    /// without a task-file aim for it).
    pub fn lift_while_closing_m(&self, hand: &str) -> f64 {
        self.aim_spec_for(hand)
            .map_or(0.0, |a| a.lift_while_closing_m)
    }

    /// The task file's aim block for `hand`, if it has one.
    fn aim_spec_for(&self, hand: &str) -> Option<&AimSpec> {
        self.aim.iter().find(|a| a.hand.get_ref() == hand)
    }
}

/// The most a reach may lift while its grasp closes, m.
pub const MAX_LIFT_WHILE_CLOSING_M: f64 = 0.05;

fn default_tolerance_m() -> f64 {
    0.02
}

/// A task file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    pub name: String,
    pub summary: String,
    /// The prompt card (paper, App. "VLM Prompt Templates"): the prompt
    /// text and the labels the answer must carry (`grounding::PromptCard`).
    pub card: Spanned<PromptCard>,
    #[serde(rename = "object")]
    pub objects: Vec<ObjectSpec>,
    #[serde(default, rename = "relative")]
    pub relatives: Vec<RelativeSpec>,
    #[serde(rename = "phase")]
    pub phases: Vec<PhaseSpec>,
}

/// The bundled tasks, by name.
pub const BUNDLED: [(&str, &str); 3] = [
    (
        "starfruit-basket",
        include_str!("../../../assets/tasks/starfruit-basket.toml"),
    ),
    (
        "bun-handover",
        include_str!("../../../assets/tasks/bun-handover.toml"),
    ),
    (
        "cup-pyramid",
        include_str!("../../../assets/tasks/cup-pyramid.toml"),
    ),
];

/// Bodies this close to the table's edge are off it, m.
const EDGE_MARGIN_M: f64 = 0.0;

impl TaskSpec {
    /// A bundled task by name, or a task file by path.
    pub fn load(name_or_path: &str) -> Result<Self, SpecError> {
        if let Some((n, text)) = BUNDLED.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, Path::new(&format!("assets/tasks/{n}.toml")));
        }
        let path = Path::new(name_or_path);
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates a task file's text (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, SpecError> {
        let invalid = |span: Option<std::ops::Range<usize>>, message: String| SpecError::Invalid {
            path: path.to_owned(),
            line: span.map_or(1, |s| line_of(text, s.start)),
            message,
        };
        let spec: Self = toml::from_str(text).map_err(|e| invalid(e.span(), e.message().into()))?;
        spec.validate()
            .map_err(|(span, message)| invalid(Some(span), message))?;
        Ok(spec)
    }

    /// The object with this id.
    pub fn object(&self, id: &str) -> Option<&ObjectSpec> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The body of an object (validated at load).
    pub fn body_of(&self, id: &str) -> Option<TaskBody> {
        self.object(id)
            .and_then(|o| TaskBody::from_name(o.body.get_ref()))
    }

    fn validate(&self) -> Result<(), (std::ops::Range<usize>, String)> {
        let card = self.card.get_ref();
        card.validate()
            .map_err(|e| (self.card.span(), e.to_string()))?;
        let labels: Vec<String> = card.labels.iter().map(|l| l.label.clone()).collect();
        let known = |l: &Spanned<String>, what: &str| {
            if labels.iter().any(|x| x == l.get_ref()) {
                Ok(())
            } else {
                Err((
                    l.span(),
                    format!(
                        "{what} {:?} is not a label of the prompt card ({})",
                        l.get_ref(),
                        labels.join(", ")
                    ),
                ))
            }
        };
        let mut grounded: BTreeMap<&str, [f64; 2]> = BTreeMap::new();
        for o in &self.objects {
            let Some(body) = TaskBody::from_name(o.body.get_ref()) else {
                let names: Vec<_> = TaskBody::ALL.iter().map(|b| b.name()).collect();
                return Err((
                    o.body.span(),
                    format!(
                        "unknown body {:?}; one of {}",
                        o.body.get_ref(),
                        names.join(", ")
                    ),
                ));
            };
            known(&o.label, "the object's label")?;
            let r = body.footprint_radius_m();
            for (range, axis, edge) in [
                (&o.x_m, 'x', TABLE_HALF_M[0]),
                (&o.y_m, 'y', TABLE_HALF_M[1]),
            ] {
                let [lo, hi] = *range.get_ref();
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err((
                        range.span(),
                        format!("{axis} range [{lo}, {hi}] is not a range"),
                    ));
                }
                if lo.abs().max(hi.abs()) + r > edge - EDGE_MARGIN_M {
                    return Err((
                        range.span(),
                        format!(
                            "the {} ({}) would be off the table: {axis} up to {:.3} m with its \
                             {:.3} m footprint, the table ends at ±{edge} m",
                            o.id,
                            body.name(),
                            lo.abs().max(hi.abs()),
                            r
                        ),
                    ));
                }
            }
            let [x0, x1] = *o.x_m.get_ref();
            let [y0, y1] = *o.y_m.get_ref();
            for (x, y) in [(x0, y0), (x0, y1), (x1, y0), (x1, y1)] {
                check_reach(x, y, 0.0).map_err(|m| (o.x_m.span(), format!("the {}: {m}", o.id)))?;
            }
            grounded.insert(o.label.get_ref(), [(x0 + x1) / 2.0, (y0 + y1) / 2.0]);
        }
        for rel in &self.relatives {
            known(&rel.label, "the relative keypoint's label")?;
            known(&rel.from, "the keypoint it is relative to")?;
            match card.label(rel.label.get_ref()).map(|l| &l.kind) {
                Some(LabelKind::Displacement { base }) if base == rel.from.get_ref() => {}
                _ => {
                    return Err((
                        rel.label.span(),
                        format!(
                            "the card's label {:?} is not a displacement from {:?}",
                            rel.label.get_ref(),
                            rel.from.get_ref()
                        ),
                    ));
                }
            }
            let Some(&[x, y]) = grounded.get(rel.from.get_ref().as_str()) else {
                return Err((
                    rel.from.span(),
                    format!(
                        "{:?} is not an object's label (relative keypoints start from one)",
                        rel.from.get_ref()
                    ),
                ));
            };
            let [dx, dy, _] = rel.offset_m;
            let (gx, gy) = (x + dx, y + dy);
            if gx.abs() > TABLE_HALF_M[0] || gy.abs() > TABLE_HALF_M[1] {
                return Err((
                    rel.label.span(),
                    format!(
                        "goal {:?} is off the table: ({gx:.3}, {gy:.3}) m, the table ends at \
                         (±{}, ±{}) m",
                        rel.label.get_ref(),
                        TABLE_HALF_M[0],
                        TABLE_HALF_M[1]
                    ),
                ));
            }
            check_reach(gx, gy, 0.0).map_err(|m| (rel.label.span(), m))?;
            grounded.insert(rel.label.get_ref(), [gx, gy]);
        }
        for l in &labels {
            if !grounded.contains_key(l.as_str()) {
                return Err((
                    self.card.span(),
                    format!("label {l:?} grounds no object and no relative keypoint"),
                ));
            }
        }
        if self.phases.is_empty() {
            return Err((0..0, "the task has no phases".into()));
        }
        for p in &self.phases {
            let Some(o) = self.object(p.object.get_ref()) else {
                return Err((
                    p.object.span(),
                    format!(
                        "phase {:?}: unknown object {:?}",
                        p.name,
                        p.object.get_ref()
                    ),
                ));
            };
            known(&p.at, "the phase's target")?;
            for a in &p.aim {
                if p.primitive != PrimitiveKind::ReachLift {
                    return Err((
                        a.hand.span(),
                        format!("phase {:?}: only a reach_lift phase has aims", p.name),
                    ));
                }
                a.validate()?;
            }
            let t = *p.timeout_s.get_ref();
            if !(t.is_finite() && t > 0.0 && t <= 120.0) {
                return Err((
                    p.timeout_s.span(),
                    format!("timeout {t} s must be in (0, 120]"),
                ));
            }
            if !(p.tolerance_m.is_finite() && p.tolerance_m > 0.0 && p.tolerance_m < 0.2) {
                return Err((
                    p.at.span(),
                    format!("tolerance {} m must be in (0, 0.2)", p.tolerance_m),
                ));
            }

            let parts =
                TaskBody::from_name(o.body.get_ref()).map_or(1, |b| b.rest_heights_m().len());
            if let Some(k) = p.part
                && k >= parts
            {
                return Err((
                    p.object.span(),
                    format!("the {} has {parts} bodies; part {k} is not one", o.id),
                ));
            }
            if let SuccessRule::Inside { object } = &p.success {
                match self.body_of(object) {
                    Some(TaskBody::Basket) => {}
                    _ => {
                        return Err((
                            p.at.span(),
                            format!(
                                "phase {:?}: {object:?} is not a basket of this task",
                                p.name
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Whether the arm can put the hand root over (x, y, z) (with the hand
/// root some 10 cm above what it grasps).
fn check_reach(x: f64, y: f64, z: f64) -> Result<(), String> {
    let base = nalgebra::Vector3::from(ARM_BASE_IN_WORLD_M);
    let d = (nalgebra::Vector3::new(x, y, z + 0.1) - base).norm();
    if d > ARM_REACH_M {
        Err(format!(
            "({x:.3}, {y:.3}) m is out of the arm's reach ({d:.3} m from its base, at most \
             {ARM_REACH_M} m)"
        ))
    } else {
        Ok(())
    }
}

/// The 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn every_bundled_task_loads() {
        for (name, _) in BUNDLED {
            let t = TaskSpec::load(name).unwrap();
            assert_eq!(t.name, name);
            assert!(!t.phases.is_empty());
        }
    }

    fn refused(edit: impl Fn(String) -> String) -> String {
        let text = edit(BUNDLED[0].1.to_owned());
        TaskSpec::parse(&text, Path::new("t.toml"))
            .unwrap_err()
            .to_string()
    }

    fn line_with(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn bad_files_are_refused_with_the_file_and_line() {
        let text = BUNDLED[0].1;
        let e = refused(|t| t.replacen("body = \"starfruit\"", "body = \"teapot\"", 1));
        let line = line_with(text, "body = \"starfruit\"");
        assert!(
            e.starts_with(&format!("t.toml:{line}: unknown body \"teapot\"")),
            "{e}"
        );
        let e = refused(|t| {
            t.replacen("x_m = [", "x_m = [0.5, ", 1)
                .replacen(", 0.5, ", ", ", 0)
        });
        assert!(e.contains("t.toml:"), "{e}");
        let e = refused(|t| {
            let i = t.find("x_m = [").unwrap();
            let j = i + t[i..].find(']').unwrap();
            format!("{}x_m = [0.50, 0.55{}", &t[..i], &t[j..])
        });
        assert!(e.contains("off the table"), "{e}");
        let no_labels = |t: String| {
            let i = t.find("labels = [").unwrap();
            let j = i + t[i..].find("\n]").unwrap() + 2;
            format!("{}labels = []{}", &t[..i], &t[j..])
        };
        let e = refused(no_labels);
        let line = line_with(text, "[card]");
        assert!(
            e.starts_with(&format!("t.toml:{line}: prompt card: no labels")),
            "{e}"
        );
        let e = refused(|t| t.replacen("{ label = \"1\", kind = \"bounding_box\" },", "", 1));
        assert!(e.contains("is not a label of the prompt card"), "{e}");
        let e = refused(|t| t.replacen("[card]", "[card]\ncolour = \"red\"", 1));
        assert!(e.contains("unknown field `colour`"), "{e}");
        let e = refused(|t| t.replacen("object = \"fruit\"", "object = \"melon\"", 1));
        assert!(e.contains("unknown object \"melon\""), "{e}");
    }

    #[test]
    fn aims_are_read_per_hand_and_bad_ones_refused_with_the_line() {
        let t = TaskSpec::load("starfruit-basket").unwrap();
        let aim = t.phases[0].aim_for("wuji").expect("the wuji aim");
        assert_eq!(aim.gesture, Gesture::Tripod);
        assert!((aim.roll_rad.to_degrees() - 15.0).abs() < 1e-9);
        assert_eq!(aim.force_target_n, Some(3.5));
        assert!(t.phases[0].aim_for("inspire").is_none());
        let text = BUNDLED[0].1;
        let e = refused(|t| t.replacen("gesture = \"tripod\"", "gesture = \"fist\"", 1));
        let line = line_with(text, "gesture = \"tripod\"");
        assert!(
            e.starts_with(&format!("t.toml:{line}: unknown gesture \"fist\"")),
            "{e}"
        );
        let e = refused(|t| t.replacen("squeeze = 1.0", "squeeze = 3.0", 1));
        assert!(e.contains("squeeze in (0, 2]"), "{e}");
        let e = refused(|t| {
            t.replacen(
                "squeeze = 1.0",
                "squeeze = 1.0\nlift_while_closing_m = 0.2",
                1,
            )
        });
        assert!(e.contains("lift_while_closing_m in [0, 0.05]"), "{e}");
        // The pyramid's wuji reaches lift while they close; inspire's do not.
        let pyramid = TaskSpec::load("cup-pyramid").unwrap();
        assert_eq!(pyramid.phases[0].lift_while_closing_m("wuji"), 0.03);
        assert_eq!(pyramid.phases[0].lift_while_closing_m("inspire"), 0.0);
        assert_eq!(pyramid.phases[1].lift_while_closing_m("wuji"), 0.0);
        let moved = |t: String| {
            let i = t.find("[[phase.aim]]").unwrap();
            let block = t[i..].find("\n\n").map_or(t.len(), |j| i + j);
            let aim = t[i..block].to_owned();
            format!("{}{}\n{aim}\n", &t[..i], &t[block..])
        };
        let e = refused(moved);
        assert!(e.contains("only a reach_lift phase has aims"), "{e}");
    }

    #[test]
    fn a_relative_goal_off_the_table_is_refused() {
        let good = BUNDLED[2].1;
        let text = good.replacen("offset_m = [0.0, 0.10", "offset_m = [0.0, 0.60", 1);
        assert_ne!(text, good, "the test edits the pyramid's first placement");
        let e = TaskSpec::parse(&text, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("p.toml:") && e.contains("off the table"),
            "{e}"
        );
    }
}
