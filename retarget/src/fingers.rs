//! Finger chains of a hand: found automatically from the kinematic tree, or
//! named in a small TOML mapping file that overrides the guess.
//!
//! Automatic detection:
//! - the palm is the deepest link that is an ancestor of every fingertip;
//! - each branch leaving the palm that carries at least one moving joint is a
//!   finger; its tip is the branch's leaf with the most moving joints above it
//!   (ties: the farthest from the palm at the rest pose);
//! - the DIP link is the child of the finger's last moving joint, the PIP link
//!   the child of the one before (for a thumb these play the roles of the IP
//!   and MCP joints); when the tip leaf *is* the DIP link (no tip frame in the
//!   URDF) the tip point is extrapolated one PIP→DIP segment beyond the DIP
//!   joint and reported as estimated;
//! - the thumb is the finger whose name says so, else the finger whose base is
//!   farthest from its nearest neighbour; the others are ordered index →
//!   pinky along the row of their bases, starting at the end nearer the thumb,
//!   unless their names say otherwise.
//!
//! The wrist frame (dexstudio's keypoint convention: z wrist → middle MCP,
//! y pinky → index, x = y × z) is derived from the finger bases and snapped to
//! the nearest axis-aligned rotation of the root when within 30°.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Location, Result};
use crate::family::HandFamily;
use crate::human::HumanHand;
use crate::keypoints::FingerName;
use crate::kinematics::LinkPoses;
use crate::model::HandModel;
use crate::transform::Transform3;

/// The finger a link or joint name says it belongs to, if any.
fn finger_name_hint(text: &str) -> Option<FingerName> {
    let t = text.to_ascii_lowercase();
    if t.contains("thumb") {
        Some(FingerName::Thumb)
    } else if t.contains("index") {
        Some(FingerName::Index)
    } else if t.contains("middle") {
        Some(FingerName::Middle)
    } else if t.contains("ring") {
        Some(FingerName::Ring)
    } else if t.contains("pinky") || t.contains("little") {
        Some(FingerName::Pinky)
    } else {
        None
    }
}

/// One finger of a robot hand.
#[derive(Clone, Debug, Serialize)]
pub struct Finger {
    pub name: FingerName,
    /// Moving joints from palm to tip (mimic ones included).
    pub joints: Vec<usize>,
    /// Independent dofs that move this finger, in chain order, deduplicated.
    pub dofs: Vec<usize>,
    /// First link after the palm on this finger.
    pub base_link: usize,
    pub pip_link: usize,
    pub dip_link: usize,
    pub tip_link: usize,
    /// The fingertip point in `tip_link`'s frame.
    pub tip_in_link: [f64; 3],
    /// True when the tip point was extrapolated (URDF has no tip frame).
    pub tip_estimated: bool,
}

impl Finger {
    /// The abduction (sideways) dof of a finger with four or more: its
    /// second (the MCP's spread); fewer dofs have none — a two-joint thumb
    /// swings across the palm with its first.
    pub fn abduction_dof(&self) -> Option<usize> {
        (self.dofs.len() >= 4).then(|| self.dofs[1])
    }
}

/// A hand: its kinematic model plus what the fingers are.
#[derive(Clone, Debug)]
pub struct Hand {
    /// What the hand is called: a bundled hand's name, a URDF's file stem
    /// ([`with_name`](Self::with_name)); the URDF's robot name until then.
    pub name: String,
    /// Its make: the mapping file's `family`, else what the name says.
    pub family: HandFamily,
    /// The family the mapping file named, which a new name does not change.
    mapped_family: Option<HandFamily>,
    pub model: HandModel,
    pub palm_link: usize,
    /// Fingers in keypoint order (thumb first if present).
    pub fingers: Vec<Finger>,
    /// `wrist_from_root`: the keypoint-convention wrist frame.
    pub wrist_from_root: Transform3,
    /// Multiply human lengths by this to get robot lengths.
    pub human_to_robot_scale: f64,
}

/// Optional mapping file: names the fingers' links where the guess is wrong.
///
/// ```toml
/// family = "wuji"                # optional: else from the hand's name
/// palm_link = "palm"              # optional
/// human_to_robot_scale = 1.05     # optional
/// wrist_rpy = [0.0, 0.0, 1.5708]  # optional: root_from_wrist rotation
/// [[finger]]
/// name = "thumb"
/// tip_link = "thumb_tip"
/// tip_in_link = [0.0, 0.0, 0.02]  # optional
/// pip_link = "thumb_link2"        # optional
/// dip_link = "thumb_link3"        # optional
/// ```
/// Bounds on a mapping's numbers: a robot hand between a twentieth and
/// twenty times a human one; angles within two turns; a tip offset within a
/// metre of its link.
pub const MIN_SCALE: f64 = 0.05;
pub const MAX_SCALE: f64 = 20.0;
pub const MAX_ANGLE_RAD: f64 = 4.0 * std::f64::consts::PI;
pub const MAX_TIP_OFFSET_M: f64 = 1.0;
/// Largest mapping file accepted, bytes (real ones are under 1 KB).
pub const MAX_MAPPING_BYTES: usize = 1024 * 1024;

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FingerMapping {
    /// The hand's family where its name does not say it.
    pub family: Option<HandFamily>,
    pub palm_link: Option<String>,
    pub human_to_robot_scale: Option<f64>,
    pub wrist_rpy: Option<[f64; 3]>,
    #[serde(default, rename = "finger")]
    pub fingers: Vec<FingerMappingEntry>,
}

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FingerMappingEntry {
    pub name: FingerName,
    pub tip_link: String,
    pub tip_in_link: Option<[f64; 3]>,
    pub pip_link: Option<String>,
    pub dip_link: Option<String>,
}

impl FingerMapping {
    /// Parses and [validates](Self::validate) a mapping (at most
    /// [`MAX_MAPPING_BYTES`]).
    pub fn from_toml_str(text: &str, source: &Path) -> Result<Self> {
        let at = |line| Location {
            file: source.to_path_buf(),
            line,
        };
        if text.len() > MAX_MAPPING_BYTES {
            return Err(Error::Mapping {
                at: at(None),
                reason: format!(
                    "{} bytes is larger than the {MAX_MAPPING_BYTES}-byte limit for a mapping",
                    text.len()
                ),
            });
        }
        let m: Self = toml::from_str(text).map_err(|e| Error::Mapping {
            at: Location {
                file: source.to_path_buf(),
                line: e
                    .span()
                    .map(|s| text[..s.start.min(text.len())].lines().count().max(1) as u32),
            },
            reason: e.message().to_owned(),
        })?;
        m.validate().map_err(|reason| Error::Mapping {
            at: at(None),
            reason,
        })?;
        Ok(m)
    }

    /// Checks every number in the mapping: finite and in a sane range,
    /// naming the field. [`Self::from_toml_str`] and [`Hand::new`] call it.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if let Some(s) = self.human_to_robot_scale
            && !(s.is_finite() && (MIN_SCALE..=MAX_SCALE).contains(&s))
        {
            return Err(format!(
                "human_to_robot_scale {s} must be between {MIN_SCALE} and {MAX_SCALE}"
            ));
        }
        if let Some(rpy) = self.wrist_rpy {
            for (axis, v) in ["roll", "pitch", "yaw"].iter().zip(rpy) {
                if !(v.is_finite() && v.abs() <= MAX_ANGLE_RAD) {
                    return Err(format!(
                        "wrist_rpy {axis} {v} rad must be finite and within ±{MAX_ANGLE_RAD} rad"
                    ));
                }
            }
        }
        for (i, f) in self.fingers.iter().enumerate() {
            if let Some(t) = f.tip_in_link {
                for (axis, v) in ["x", "y", "z"].iter().zip(t) {
                    if !(v.is_finite() && v.abs() <= MAX_TIP_OFFSET_M) {
                        return Err(format!(
                            "finger {} ({}): tip_in_link {axis} {v} m must be finite and within \
                             ±{MAX_TIP_OFFSET_M} m",
                            i + 1,
                            f.name.as_str()
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    pub fn from_toml_file(path: &Path) -> Result<Self> {
        use std::io::Read;
        let io = |source| Error::Io {
            file: path.to_path_buf(),
            source,
        };
        // Read at most one byte past the cap; from_toml_str refuses it.
        let mut text = String::new();
        std::fs::File::open(path)
            .map_err(io)?
            .take(MAX_MAPPING_BYTES as u64 + 1)
            .read_to_string(&mut text)
            .map_err(io)?;
        Self::from_toml_str(&text, path)
    }
}

impl Hand {
    /// Finds the fingers of `model`, honouring `mapping` where given.
    pub fn new(
        model: HandModel,
        mapping: Option<&FingerMapping>,
        mapping_source: &Path,
    ) -> Result<Self> {
        let map_err = |reason: String| Error::Mapping {
            at: Location {
                file: mapping_source.to_path_buf(),
                line: None,
            },
            reason,
        };
        let mut poses = LinkPoses::new(&model);
        let rest = model.rest_configuration();
        model.forward(&rest, &mut poses)?;

        if let Some(m) = mapping {
            m.validate().map_err(map_err)?;
        }
        let mapped = mapping.filter(|m| !m.fingers.is_empty());
        let (palm_link, mut fingers) = if let Some(m) = mapped {
            let mut tips = Vec::new();
            for e in &m.fingers {
                let tip = model.link(&e.tip_link).ok_or_else(|| {
                    map_err(format!(
                        "{}: tip link '{}' is not in the URDF",
                        e.name.as_str(),
                        e.tip_link
                    ))
                })?;
                tips.push(tip);
            }
            let palm_given = m.palm_link.is_some();
            let palm = match m.palm_link.as_deref() {
                Some(name) => model
                    .link(name)
                    .ok_or_else(|| map_err(format!("palm link '{name}' is not in the URDF")))?,
                None => guess_palm(&model, &tips),
            };
            let mut fingers = Vec::new();
            for (e, &tip) in m.fingers.iter().zip(&tips) {
                let mut f =
                    finger_from_tip(&model, &poses, palm, tip, e.name).ok_or_else(|| {
                        let palm_name = &model.links[palm].name;
                        let finger = e.name.as_str();
                        let tip_name = &e.tip_link;
                        map_err(if !is_ancestor(&model, palm, tip) {
                            format!(
                                "{finger}: tip link '{tip_name}' is not below the palm link \
                                 '{palm_name}'"
                            )
                        } else if palm_given {
                            format!(
                                "{finger}: no moving joint between palm link '{palm_name}' \
                                 and tip link '{tip_name}'"
                            )
                        } else {
                            // The palm is a guess: say so, it is the likelier culprit.
                            format!(
                                "{finger}: no moving joint between the guessed palm link \
                                 '{palm_name}' (the deepest link above every mapped tip) and \
                                 tip link '{tip_name}'; set palm_link in the mapping"
                            )
                        })
                    })?;
                if let Some(name) = &e.pip_link {
                    f.pip_link = model
                        .link(name)
                        .ok_or_else(|| map_err(format!("pip link '{name}' is not in the URDF")))?;
                }
                if let Some(name) = &e.dip_link {
                    f.dip_link = model
                        .link(name)
                        .ok_or_else(|| map_err(format!("dip link '{name}' is not in the URDF")))?;
                }
                if let Some(t) = e.tip_in_link {
                    f.tip_in_link = t;
                    f.tip_estimated = false;
                }
                fingers.push(f);
            }
            (palm, fingers)
        } else {
            detect(
                &model,
                &poses,
                mapping.and_then(|m| m.palm_link.as_deref()),
                &map_err,
            )?
        };
        fingers.sort_by_key(|f| f.name);
        for w in fingers.windows(2) {
            if w[0].name == w[1].name {
                return Err(map_err(format!(
                    "finger '{}' appears twice",
                    w[0].name.as_str()
                )));
            }
        }
        // One validation for every consumer (`hands`, `retarget`, the GUI):
        // what the retargeter cannot drive is refused here, at load.
        check_fingers(&model, &poses, &fingers).map_err(|reason| {
            if mapped.is_some() {
                map_err(reason)
            } else {
                Error::NoFingers {
                    at: model.at(),
                    reason,
                }
            }
        })?;

        let wrist_from_root = match mapping.and_then(|m| m.wrist_rpy) {
            Some([r, p, y]) => Transform3 {
                rotation: Rotation3::from_euler_angles(r, p, y).matrix().transpose(),
                translation: Vector3::zeros(),
            },
            None => detect_wrist_frame(&model, &poses, &fingers),
        };
        let scale = match mapping.and_then(|m| m.human_to_robot_scale) {
            Some(s) if s.is_finite() && s > 0.0 => s,
            Some(s) => {
                return Err(map_err(format!(
                    "human_to_robot_scale {s} must be positive"
                )));
            }
            None => estimate_scale(&model, &poses, &fingers),
        };
        let mapped_family = mapping.and_then(|m| m.family);
        Ok(Hand {
            name: model.name.clone(),
            family: mapped_family.unwrap_or_else(|| HandFamily::from_hand_name(&model.name)),
            mapped_family,
            model,
            palm_link,
            fingers,
            wrist_from_root,
            human_to_robot_scale: scale,
        })
    }

    /// The hand called `name`; its family follows the name unless the
    /// mapping file named one.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self.family = self
            .mapped_family
            .unwrap_or_else(|| HandFamily::from_hand_name(&self.name));
        self
    }

    pub fn finger(&self, name: FingerName) -> Option<&Finger> {
        self.fingers.iter().find(|f| f.name == name)
    }

    /// The robot's length of a finger at the rest pose: base joint → PIP →
    /// DIP → tip, metres.
    pub fn chain_length_m(&self, finger: &Finger) -> f64 {
        let mut poses = LinkPoses::new(&self.model);
        let rest = self.model.rest_configuration();
        self.model.forward_unchecked(&rest, &mut poses);
        finger_length(&self.model, &poses, finger)
    }
}

/// Shortest finger accepted, metres (base joint → tip at rest): a chain
/// shorter than this is a wrist or an arm's last joint, not a finger.
pub const MIN_FINGER_LENGTH_M: f64 = 0.005;

/// Largest number of independent dofs one finger may have (the retargeter's
/// per-finger buffers are this size).
pub const MAX_FINGER_DOFS: usize = 8;

/// What every hand must satisfy, detected or mapped: a finger is at least
/// [`MIN_FINGER_LENGTH_M`] long, has at most
/// [`MAX_FINGER_DOFS`] independent dofs and shares none with
/// another finger; an automatically found hand has at least two fingers.
fn check_fingers(
    model: &HandModel,
    poses: &LinkPoses,
    fingers: &[Finger],
) -> std::result::Result<(), String> {
    let max_dofs = MAX_FINGER_DOFS;
    let mut owner: Vec<Option<FingerName>> = vec![None; model.dofs.len()];
    for f in fingers {
        let name = f.name.as_str();
        let tip = &model.links[f.tip_link].name;
        let length_m = finger_length(model, poses, f);
        if !(length_m.is_finite() && length_m >= MIN_FINGER_LENGTH_M) {
            return Err(format!(
                "finger '{name}' (tip link '{tip}') is {:.1} mm long at rest; a finger needs \
                 at least {:.0} mm between its first joint and its tip",
                length_m * 1000.0,
                MIN_FINGER_LENGTH_M * 1000.0
            ));
        }
        if f.dofs.len() > max_dofs {
            return Err(format!(
                "finger '{name}' (tip link '{tip}') has {} independent dofs; at most {max_dofs} \
                 are supported",
                f.dofs.len()
            ));
        }
        for &d in &f.dofs {
            if let Some(other) = owner[d] {
                return Err(format!(
                    "finger '{name}' shares dof '{}' with the {} finger",
                    model.dofs[d].name,
                    other.as_str()
                ));
            }
            owner[d] = Some(f.name);
        }
    }
    Ok(())
}

/// True when `ancestor` is on the path root → `link` (or is `link`).
fn is_ancestor(model: &HandModel, ancestor: usize, mut link: usize) -> bool {
    loop {
        if link == ancestor {
            return true;
        }
        match model.links[link].parent_link {
            Some(p) => link = p,
            None => return false,
        }
    }
}

/// The palm of mapped fingers with no `palm_link`: the deepest common
/// ancestor of several tips; for a single tip, the nearest link above it
/// where the tree branches (a palm carries several fingers), else the root.
fn guess_palm(model: &HandModel, tips: &[usize]) -> usize {
    if let [tip] = tips {
        let mut l = *tip;
        while let Some(p) = model.links[l].parent_link {
            if model.links[p].child_links.len() > 1 {
                return p;
            }
            l = p;
        }
        return 0;
    }
    common_ancestor(model, tips)
}

fn common_ancestor(model: &HandModel, links: &[usize]) -> usize {
    let path = |mut l: usize| {
        let mut p = vec![l];
        while let Some(parent) = model.links[l].parent_link {
            p.push(parent);
            l = parent;
        }
        p.reverse();
        p
    };
    let paths: Vec<Vec<usize>> = links.iter().map(|&l| path(l)).collect();
    let Some(first) = paths.first() else { return 0 };
    let mut deepest = 0;
    for (depth, &l) in first.iter().enumerate() {
        if paths.iter().all(|p| p.get(depth) == Some(&l)) {
            deepest = l;
        } else {
            break;
        }
    }
    // A tip cannot be its own palm: step up if the common ancestor is a tip.
    if links.contains(&deepest) {
        model.links[deepest].parent_link.unwrap_or(0)
    } else {
        deepest
    }
}

/// Builds a finger from the palm down to `tip`; `None` if no joint moves it.
fn finger_from_tip(
    model: &HandModel,
    poses: &LinkPoses,
    palm: usize,
    tip: usize,
    name: FingerName,
) -> Option<Finger> {
    // Links from tip up to (not including) palm.
    let mut chain = Vec::new();
    let mut l = tip;
    while l != palm {
        chain.push(l);
        l = model.links[l].parent_link?;
    }
    chain.reverse();
    let base_link = *chain.first()?;
    let joints: Vec<usize> = chain
        .iter()
        .filter_map(|&l| model.links[l].parent_joint)
        .filter(|&j| model.joints[j].kind.is_moving())
        .collect();
    let last = *joints.last()?;
    let dip_link = model.joints[last].child_link;
    let pip_link = if joints.len() >= 2 {
        model.joints[joints[joints.len() - 2]].child_link
    } else {
        dip_link
    };
    let mut dofs = Vec::new();
    let mut seen = vec![false; model.dofs.len()];
    for &j in &joints {
        if let Some(c) = model.joints[j].coupling
            && !std::mem::replace(&mut seen[c.dof], true)
        {
            dofs.push(c.dof);
        }
    }
    let (tip_in_link, tip_estimated) = if tip == dip_link {
        // No tip frame: extrapolate one PIP→DIP segment beyond the DIP joint.
        let pip = poses.root_from_link[pip_link].translation;
        let dip = &poses.root_from_link[dip_link];
        let seg = dip.translation - pip;
        let v = dip.rotation.transpose() * seg;
        ([v.x, v.y, v.z], true)
    } else {
        ([0.0; 3], false)
    };
    Some(Finger {
        name,
        joints,
        dofs,
        base_link,
        pip_link,
        dip_link,
        tip_link: tip,
        tip_in_link,
        tip_estimated,
    })
}

fn moving_depth(model: &HandModel, link: usize) -> usize {
    model.links[link].moving_depth
}

/// Leaves of the subtree under `link`, depth first; iterative, so a long
/// chain cannot overflow the stack.
fn leaves_under(model: &HandModel, link: usize, out: &mut Vec<usize>) {
    let mut stack = vec![link];
    while let Some(l) = stack.pop() {
        let children = &model.links[l].child_links;
        if children.is_empty() {
            out.push(l);
        }
        stack.extend(children.iter().rev());
    }
}

type Detected = (usize, Vec<Finger>);

fn detect(
    model: &HandModel,
    poses: &LinkPoses,
    palm_override: Option<&str>,
    map_err: &dyn Fn(String) -> Error,
) -> Result<Detected> {
    let no_fingers = |reason: &str| Error::NoFingers {
        at: model.at(),
        reason: reason.to_owned(),
    };
    // Candidate tips: leaves with at least one moving joint above them.
    let mut leaves = Vec::new();
    leaves_under(model, 0, &mut leaves);
    let moving_leaves: Vec<usize> = leaves
        .into_iter()
        .filter(|&l| moving_depth(model, l) > 0)
        .collect();
    if moving_leaves.is_empty() {
        return Err(no_fingers("no link is moved by any joint"));
    }
    let palm = match palm_override {
        Some(name) => model
            .link(name)
            .ok_or_else(|| map_err(format!("palm link '{name}' is not in the URDF")))?,
        None => {
            // The deepest common ancestor of the moving leaves, but never
            // below a moving joint shared by all of them (a wrist joint
            // above the palm is fine, a single finger is not a palm).
            common_ancestor(model, &moving_leaves)
        }
    };
    // Group by branch off the palm.
    let palm_depth = moving_depth(model, palm);
    let mut fingers: Vec<(usize, usize)> = Vec::new(); // (base_link, tip)
    for &branch in &model.links[palm].child_links {
        let mut leaves = Vec::new();
        leaves_under(model, branch, &mut leaves);
        let palm_pos = poses.root_from_link[palm].translation;
        let best = leaves
            .into_iter()
            .filter(|&l| moving_depth(model, l) > palm_depth)
            .max_by(|&a, &b| {
                let da = moving_depth(model, a);
                let db = moving_depth(model, b);
                da.cmp(&db).then_with(|| {
                    let ra = (poses.root_from_link[a].translation - palm_pos).norm();
                    let rb = (poses.root_from_link[b].translation - palm_pos).norm();
                    ra.total_cmp(&rb)
                })
            });
        if let Some(tip) = best {
            fingers.push((branch, tip));
        }
    }
    if fingers.is_empty() {
        return Err(no_fingers("no branch of the palm carries a moving joint"));
    }
    if fingers.len() > 5 {
        return Err(no_fingers(&format!(
            "{} branches with moving joints leave the palm '{}'; name the fingers in a mapping file",
            fingers.len(),
            model.links[palm].name
        )));
    }
    let base_pos = |(base, _): (usize, usize)| -> Vector3<f64> {
        // The first moving joint of the finger locates its base.
        let tip = fingers_tip_first_joint(model, base);
        poses.root_from_link[tip].translation
    };
    let bases: Vec<Vector3<f64>> = fingers.iter().map(|&f| base_pos(f)).collect();
    let hint = |(base, tip): (usize, usize)| -> Option<FingerName> {
        // Names along the chain, tip first (tips are most often named).
        let mut l = tip;
        loop {
            if let Some(n) = finger_name_hint(&model.links[l].name) {
                return Some(n);
            }
            if let Some(j) = model.links[l].parent_joint
                && let Some(n) = finger_name_hint(&model.joints[j].name)
            {
                return Some(n);
            }
            if l == base {
                return None;
            }
            l = model.links[l].parent_link?;
        }
    };
    let hints: Vec<Option<FingerName>> = fingers.iter().map(|&f| hint(f)).collect();
    let mut names: Vec<Option<FingerName>> = vec![None; fingers.len()];
    // Thumb.
    let thumb = hints
        .iter()
        .position(|h| *h == Some(FingerName::Thumb))
        .or_else(|| {
            if fingers.len() < 2 {
                return None;
            }
            (0..bases.len()).max_by(|&a, &b| nearest(&bases, a).total_cmp(&nearest(&bases, b)))
        });
    if let Some(t) = thumb {
        names[t] = Some(FingerName::Thumb);
    }
    let others: Vec<usize> = (0..fingers.len()).filter(|&i| Some(i) != thumb).collect();
    let other_hints: Vec<Option<FingerName>> = others.iter().map(|&i| hints[i]).collect();
    let hints_usable = other_hints
        .iter()
        .all(|h| matches!(h, Some(n) if *n != FingerName::Thumb))
        && {
            let mut h: Vec<_> = other_hints.iter().flatten().collect();
            h.sort();
            h.dedup();
            h.len() == others.len()
        };
    if hints_usable {
        for (&i, h) in others.iter().zip(&other_hints) {
            names[i] = *h;
        }
    } else {
        let ordered = order_along_row(&bases, &others, thumb.map(|t| bases[t]));
        let seq = [
            FingerName::Index,
            FingerName::Middle,
            FingerName::Ring,
            FingerName::Pinky,
        ];
        for (k, &i) in ordered.iter().enumerate() {
            names[i] = seq.get(k).copied();
        }
    }
    let mut out = Vec::new();
    for (&(_, tip), name) in fingers.iter().zip(names) {
        let Some(name) = name else { continue };
        if let Some(f) = finger_from_tip(model, poses, palm, tip, name) {
            out.push(f);
        }
    }
    if out.len() < 2 {
        // A single moving branch is an arm or a gripper jaw, not a hand;
        // a one-finger robot can still be named in a mapping file.
        return Err(no_fingers(&format!(
            "only {} finger-like branch leaves the palm guess '{}' (a hand needs at least \
             two; is this an arm?); name the fingers in a mapping file if it is a hand",
            out.len(),
            model.links[palm].name
        )));
    }
    Ok((palm, out))
}

/// The child link of the first moving joint at or below `base`.
fn fingers_tip_first_joint(model: &HandModel, base: usize) -> usize {
    let mut l = base;
    loop {
        if let Some(j) = model.links[l].parent_joint
            && model.joints[j].kind.is_moving()
        {
            return l;
        }
        match model.links[l].child_links.first() {
            Some(&c) => l = c,
            None => return base,
        }
    }
}

fn nearest(points: &[Vector3<f64>], i: usize) -> f64 {
    points
        .iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, p)| (p - points[i]).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Orders the finger bases along the line through the two farthest apart,
/// starting at the end nearer the thumb.
fn order_along_row(
    bases: &[Vector3<f64>],
    idx: &[usize],
    thumb: Option<Vector3<f64>>,
) -> Vec<usize> {
    if idx.len() < 2 {
        return idx.to_vec();
    }
    let (mut a, mut b, mut best) = (idx[0], idx[1], -1.0);
    for &i in idx {
        for &j in idx {
            let d = (bases[i] - bases[j]).norm();
            if d > best {
                (a, b, best) = (i, j, d);
            }
        }
    }
    let dir = (bases[b] - bases[a]).normalize();
    let mut sorted = idx.to_vec();
    sorted.sort_by(|&i, &j| bases[i].dot(&dir).total_cmp(&bases[j].dot(&dir)));
    if let Some(t) = thumb {
        let first = bases[sorted[0]];
        let last = bases[sorted[sorted.len() - 1]];
        if (last - t).norm() < (first - t).norm() {
            sorted.reverse();
        }
    }
    sorted
}

fn detect_wrist_frame(model: &HandModel, poses: &LinkPoses, fingers: &[Finger]) -> Transform3 {
    let base =
        |f: &Finger| poses.root_from_link[fingers_tip_first_joint(model, f.base_link)].translation;
    let non_thumb: Vec<&Finger> = fingers
        .iter()
        .filter(|f| f.name != FingerName::Thumb)
        .collect();
    let thumb = fingers.iter().find(|f| f.name == FingerName::Thumb);
    let z_target = match non_thumb.iter().find(|f| f.name == FingerName::Middle) {
        Some(m) => base(m),
        None if !non_thumb.is_empty() => {
            non_thumb.iter().map(|f| base(f)).sum::<Vector3<f64>>() / non_thumb.len() as f64
        }
        None => return Transform3::identity(),
    };
    let z = z_target.normalize();
    let y_raw = match (non_thumb.first(), non_thumb.last(), thumb) {
        (Some(first), Some(last), _) if non_thumb.len() >= 2 => base(first) - base(last),
        (Some(only), _, Some(t)) => base(t) - base(only),
        _ => return Transform3::identity(),
    };
    let y = y_raw - z * z.dot(&y_raw);
    if y.norm() < 1e-9 || !z.iter().all(|v| v.is_finite()) {
        return Transform3::identity();
    }
    let y = y.normalize();
    let x = y.cross(&z);
    // Columns are the wrist axes in the root frame: root_from_wrist.
    let root_from_wrist = Matrix3::from_columns(&[x, y, z]);
    let snapped = snap_to_axes(&root_from_wrist).unwrap_or(root_from_wrist);
    Transform3 {
        rotation: snapped.transpose(),
        translation: Vector3::zeros(),
    }
}

/// The nearest signed-permutation rotation if it is within 30°.
fn snap_to_axes(r: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let mut m = Matrix3::zeros();
    let mut used = [false; 3];
    for c in 0..3 {
        let col = r.column(c);
        let (mut best, mut k) = (-1.0, 0);
        for i in 0..3 {
            if !used[i] && col[i].abs() > best {
                best = col[i].abs();
                k = i;
            }
        }
        used[k] = true;
        m[(k, c)] = col[k].signum();
    }
    if m.determinant() < 0.0 {
        return None;
    }
    let cos = ((m.transpose() * r).trace() - 1.0) / 2.0;
    (cos >= (30f64).to_radians().cos()).then_some(m)
}

fn finger_length(model: &HandModel, poses: &LinkPoses, f: &Finger) -> f64 {
    let p = |l: usize| poses.root_from_link[l].translation;
    let base = p(fingers_tip_first_joint(model, f.base_link));
    let tip = poses.point_in_root(f.tip_link, &Vector3::from(f.tip_in_link));
    let pip = p(f.pip_link);
    let dip = p(f.dip_link);
    (pip - base).norm() + (dip - pip).norm() + (tip - dip).norm()
}

/// Robot wrist→tip path length at rest over the reference human's open-hand
/// wrist→tip path length (wrist → base → PIP → DIP → tip), averaged over the
/// non-thumb fingers: the scale that makes "robot wrist→tip vs scaled human
/// wrist→tip" comparable.
fn estimate_scale(model: &HandModel, poses: &LinkPoses, fingers: &[Finger]) -> f64 {
    let human_hand = HumanHand::reference();
    let use_thumb = fingers.iter().all(|f| f.name == FingerName::Thumb);
    let ratios: Vec<f64> = fingers
        .iter()
        .filter(|f| use_thumb || f.name != FingerName::Thumb)
        .map(|f| {
            let base =
                poses.root_from_link[fingers_tip_first_joint(model, f.base_link)].translation;
            let robot = base.norm() + finger_length(model, poses, f);
            let pts = human_hand.finger_points(f.name, &[0.0; 4]);
            let human = pts[0].norm()
                + (pts[1] - pts[0]).norm()
                + (pts[2] - pts[1]).norm()
                + (pts[3] - pts[2]).norm();
            robot / human
        })
        .filter(|r| r.is_finite() && *r > 0.0)
        .collect();
    if ratios.is_empty() {
        1.0
    } else {
        ratios.iter().sum::<f64>() / ratios.len() as f64
    }
}
