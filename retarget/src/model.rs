//! URDF → kinematic tree: links, joints, mimic couplings resolved to the
//! independent degrees of freedom, collision primitives and inertia.
//!
//! The model keeps every URDF joint (fixed and mimic ones included) so that a
//! full joint vector can be written out; the solver and controllers work on
//! the independent joints only (`dofs`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::error::{Error, Location, Result};
use crate::transform::Transform3;

/// How a joint moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    Fixed,
    Revolute,
    Continuous,
    Prismatic,
}

impl JointKind {
    pub fn is_moving(self) -> bool {
        self != JointKind::Fixed
    }
}

/// URDF `<limit>` of a joint, radians or metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    /// N·m (revolute) or N (prismatic); 0 when the file does not say.
    pub effort: f64,
    /// rad/s or m/s; 0 when the file does not say.
    pub velocity: f64,
}

/// The position of a moving joint as an affine function of one independent
/// degree of freedom: `q_joint = multiplier * q[dof] + offset`. Mimic chains
/// (a follows b follows c) are folded into one coupling.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Coupling {
    pub dof: usize,
    pub multiplier: f64,
    pub offset: f64,
}

/// One URDF joint.
#[derive(Clone, Debug)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent_link: usize,
    pub child_link: usize,
    /// `parent_from_joint` at zero position (the URDF `<origin>`).
    pub parent_from_joint: Transform3,
    /// Unit axis in the joint frame (rotation axis or slide direction).
    pub axis: Vector3<f64>,
    /// The file's own limits (mimic joints keep theirs for reporting).
    pub limits: Option<JointLimits>,
    /// `Some` for every moving joint.
    pub coupling: Option<Coupling>,
    /// The joint this one mimics directly, if any.
    pub mimics: Option<String>,
}

/// An independent degree of freedom: a moving joint that mimics nothing.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Dof {
    /// The URDF joint name.
    pub name: String,
    pub joint: usize,
    pub kind: JointKind,
    /// Effective bounds: the joint's own limits intersected with what keeps
    /// every joint that mimics it inside its limits. Continuous joints get
    /// [-π, π].
    pub lower: f64,
    pub upper: f64,
    pub velocity_limit: f64,
    pub effort_limit: f64,
}

/// A collision or visual primitive in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    Box {
        size_m: Vector3<f64>,
    },
    Cylinder {
        radius_m: f64,
        length_m: f64,
    },
    /// Axis along z, `length_m` between the two sphere centres.
    Capsule {
        radius_m: f64,
        length_m: f64,
    },
    Sphere {
        radius_m: f64,
    },
    /// Referenced mesh; never loaded (vendor meshes are not shipped).
    Mesh {
        filename: String,
    },
}

#[derive(Clone, Debug)]
pub struct Collision {
    pub link_from_shape: Transform3,
    pub shape: Shape,
}

#[derive(Clone, Debug)]
pub struct Inertial {
    pub mass_kg: f64,
    pub link_from_com: Transform3,
    /// kg·m², in the COM frame.
    pub inertia: Matrix3<f64>,
}

/// One URDF link.
#[derive(Clone, Debug)]
pub struct Link {
    pub name: String,
    pub parent_joint: Option<usize>,
    pub parent_link: Option<usize>,
    pub child_links: Vec<usize>,
    pub collisions: Vec<Collision>,
    pub inertial: Option<Inertial>,
    /// Number of moving joints on the path root → this link.
    pub moving_depth: usize,
    /// The nearest moving joint on the path root → this link (its own parent
    /// joint when that moves). One index per link rather than the whole
    /// path, so a long chain costs linear memory; walk the path with
    /// [`HandModel::moving_ancestors`].
    pub nearest_moving_joint: Option<usize>,
}

/// The kinematic tree of a hand. Links are stored parent before child, link 0
/// is the root; forward kinematics is one pass over them.
#[derive(Clone, Debug)]
pub struct HandModel {
    pub name: String,
    pub source: PathBuf,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
    pub dofs: Vec<Dof>,
    link_index: HashMap<String, usize>,
    joint_index: HashMap<String, usize>,
}

/// Largest URDF accepted, in bytes: 8 MiB, 240 times the largest vendor hand
/// (35 KB). Parse time and memory are linear in the size, but urdf-rs holds
/// about 45 bytes per byte of text, so the cap bounds a hostile file to
/// roughly 400 MB and a second or two.
pub const MAX_URDF_BYTES: u64 = 8 * 1024 * 1024;

/// Deepest element nesting accepted. A URDF needs five levels
/// (robot/link/visual/geometry/mesh); the XML layer below recurses per level,
/// so a deeper file is refused by a flat pre-scan before it is parsed.
pub const MAX_URDF_DEPTH: usize = 64;

/// Largest magnitude accepted for a length (origins, shape sizes), metres:
/// anything beyond is a typo or an attack and would overflow kinematics.
const MAX_LENGTH_M: f64 = 1.0e3;

impl HandModel {
    /// Reads and loads a URDF file (at most [`MAX_URDF_BYTES`]).
    pub fn from_urdf_file(path: &Path) -> Result<Self> {
        use std::io::Read;
        let io = |source| Error::Io {
            file: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let too_large = |bytes: u64| Error::TooLarge {
            file: path.to_path_buf(),
            bytes,
            limit_bytes: MAX_URDF_BYTES,
        };
        let len = file.metadata().map_err(io)?.len();
        if len > MAX_URDF_BYTES {
            return Err(too_large(len));
        }
        // Read at most one byte past the cap: a file that grows meanwhile
        // (or a device that lies about its size) is still bounded.
        let mut text = String::new();
        file.take(MAX_URDF_BYTES + 1)
            .read_to_string(&mut text)
            .map_err(io)?;
        if text.len() as u64 > MAX_URDF_BYTES {
            return Err(too_large(text.len() as u64));
        }
        Self::from_urdf_str(&text, path)
    }

    /// Loads a URDF from text (at most [`MAX_URDF_BYTES`], nesting at most
    /// [`MAX_URDF_DEPTH`]); `source` names it in errors.
    pub fn from_urdf_str(text: &str, source: &Path) -> Result<Self> {
        if text.len() as u64 > MAX_URDF_BYTES {
            return Err(Error::TooLarge {
                file: source.to_path_buf(),
                bytes: text.len() as u64,
                limit_bytes: MAX_URDF_BYTES,
            });
        }
        check_nesting(text, source)?;
        let lines = LineFinder::new(text, source)?;
        let robot = urdf_rs::read_from_string(text).map_err(|e| Error::Parse {
            at: lines.at(None),
            reason: e.to_string(),
        })?;
        build(robot, &lines)
    }

    /// Moving joints on the path root → `link`, nearest first.
    pub fn moving_ancestors(&self, link: usize) -> impl Iterator<Item = usize> + '_ {
        std::iter::successors(self.links[link].nearest_moving_joint, |&j| {
            self.links[self.joints[j].parent_link].nearest_moving_joint
        })
    }

    pub fn link(&self, name: &str) -> Option<usize> {
        self.link_index.get(name).copied()
    }

    pub fn joint(&self, name: &str) -> Option<usize> {
        self.joint_index.get(name).copied()
    }

    pub fn dof_count(&self) -> usize {
        self.dofs.len()
    }

    pub fn dof_lower(&self) -> impl Iterator<Item = f64> + '_ {
        self.dofs.iter().map(|d| d.lower)
    }

    pub fn dof_upper(&self) -> impl Iterator<Item = f64> + '_ {
        self.dofs.iter().map(|d| d.upper)
    }

    /// Position of one joint given the independent dofs (0 for fixed joints).
    pub fn joint_position(&self, joint: usize, q: &[f64]) -> f64 {
        match self.joints[joint].coupling {
            Some(c) => c.multiplier * q[c.dof] + c.offset,
            None => 0.0,
        }
    }

    /// Every URDF joint's position (file order), from the independent dofs.
    pub fn full_joint_positions(&self, q: &[f64], out: &mut [f64]) -> Result<()> {
        self.check_dofs(q)?;
        if out.len() != self.joints.len() {
            return Err(Error::Dimension {
                what: "joint positions",
                expected: self.joints.len(),
                got: out.len(),
            });
        }
        for (j, o) in out.iter_mut().enumerate() {
            *o = self.joint_position(j, q);
        }
        Ok(())
    }

    /// Clamps independent dofs into their effective bounds; NaN becomes the
    /// nearer-to-zero bound so a command is always inside the limits.
    pub fn clamp_to_limits(&self, q: &mut [f64]) {
        for (v, d) in q.iter_mut().zip(&self.dofs) {
            *v = if v.is_nan() {
                0.0_f64.clamp(d.lower, d.upper)
            } else {
                v.clamp(d.lower, d.upper)
            };
        }
    }

    /// A configuration in the middle of every dof's range.
    pub fn mid_configuration(&self) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|d| 0.5 * (d.lower + d.upper))
            .collect()
    }

    /// Zero clamped into the limits: the rest pose.
    pub fn rest_configuration(&self) -> Vec<f64> {
        self.dofs
            .iter()
            .map(|d| 0.0_f64.clamp(d.lower, d.upper))
            .collect()
    }

    pub(crate) fn check_dofs(&self, q: &[f64]) -> Result<()> {
        if q.len() == self.dofs.len() {
            Ok(())
        } else {
            Err(Error::Dimension {
                what: "independent joint vector",
                expected: self.dofs.len(),
                got: q.len(),
            })
        }
    }

    /// The source label used in errors raised after loading.
    pub(crate) fn at(&self) -> Location {
        Location {
            file: self.source.clone(),
            line: None,
        }
    }
}

/// Refuses XML nested deeper than [`MAX_URDF_DEPTH`] with one flat pass
/// over the bytes (comments, CDATA, processing instructions, declarations and
/// quoted attribute values skipped), before any recursive parser sees it.
/// It only counts: malformed XML is left to the parser to report.
fn check_nesting(text: &str, source: &Path) -> Result<()> {
    let b = text.as_bytes();
    let newlines = |from: usize, to: usize| b[from..to].iter().filter(|&&c| c == b'\n').count();
    // Index just past the first `pat` at or after `from` (or the end).
    let past = |from: usize, pat: &[u8]| -> usize {
        b[from..]
            .windows(pat.len())
            .position(|w| w == pat)
            .map_or(b.len(), |p| from + p + pat.len())
    };
    // Index just past the `>` closing a tag or declaration opened at `from`,
    // outside quotes and (for DOCTYPE) outside `[...]`.
    let tag_end = |from: usize| -> usize {
        let (mut quote, mut brackets) = (None, 0usize);
        for (k, &c) in b.iter().enumerate().skip(from + 1) {
            match (quote, c) {
                (Some(q), _) if c == q => quote = None,
                (Some(_), _) => {}
                (None, b'"' | b'\'') => quote = Some(c),
                (None, b'[') => brackets += 1,
                (None, b']') => brackets = brackets.saturating_sub(1),
                (None, b'>') if brackets == 0 => return k + 1,
                _ => {}
            }
        }
        b.len()
    };
    let (mut i, mut line, mut depth) = (0usize, 1usize, 0usize);
    while i < b.len() {
        let Some(lt) = b[i..].iter().position(|&c| c == b'<').map(|p| i + p) else {
            break;
        };
        line += newlines(i, lt);
        let rest = &b[lt..];
        let end = if rest.starts_with(b"<!--") {
            past(lt + 4, b"-->")
        } else if rest.starts_with(b"<![CDATA[") {
            past(lt + 9, b"]]>")
        } else if rest.starts_with(b"<?") {
            past(lt + 2, b"?>")
        } else if rest.starts_with(b"<!") {
            tag_end(lt)
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            tag_end(lt)
        } else {
            let end = tag_end(lt);
            let self_closing = end >= 2 && b[end - 1] == b'>' && b[end - 2] == b'/';
            if !self_closing {
                depth += 1;
                if depth > MAX_URDF_DEPTH {
                    return Err(Error::Parse {
                        at: Location {
                            file: source.to_path_buf(),
                            line: Some(u32::try_from(line).unwrap_or(u32::MAX)),
                        },
                        reason: format!(
                            "elements are nested more than {MAX_URDF_DEPTH} deep \
                             (a URDF needs 5 levels)"
                        ),
                    });
                }
            }
            end
        };
        line += newlines(lt, end);
        i = end;
    }
    Ok(())
}

/// Finds the line of a named element in the raw XML, so errors can point at
/// it; urdf-rs does not keep positions.
struct LineFinder {
    source: PathBuf,
    /// (element tag, name attribute) → line
    lines: HashMap<(String, String), u32>,
    /// joints that have a `<limit>` child
    joints_with_limit: std::collections::HashSet<String>,
}

impl LineFinder {
    fn new(text: &str, source: &Path) -> Result<Self> {
        let doc = roxmltree::Document::parse(text).map_err(|e| {
            let pos = e.pos();
            Error::Parse {
                at: Location {
                    file: source.to_path_buf(),
                    line: Some(pos.row),
                },
                reason: e.to_string(),
            }
        })?;
        let mut lines = HashMap::new();
        let mut joints_with_limit = std::collections::HashSet::new();
        // Lines are counted incrementally: elements come in document order,
        // and `Document::text_pos_at` rescans from the start (quadratic).
        let bytes = text.as_bytes();
        let (mut counted_to, mut line) = (0usize, 1u32);
        for node in doc.descendants().filter(|n| n.is_element()) {
            let tag = node.tag_name().name();
            if let Some(name) = node.attribute("name") {
                let start = node.range().start.min(bytes.len());
                if start >= counted_to {
                    let newlines = bytes[counted_to..start]
                        .iter()
                        .filter(|&&b| b == b'\n')
                        .count();
                    line = line.saturating_add(u32::try_from(newlines).unwrap_or(u32::MAX));
                    counted_to = start;
                }
                lines
                    .entry((tag.to_owned(), name.to_owned()))
                    .or_insert(line);
                if tag == "joint" && node.children().any(|c| c.has_tag_name("limit")) {
                    joints_with_limit.insert(name.to_owned());
                }
            }
        }
        Ok(Self {
            source: source.to_path_buf(),
            lines,
            joints_with_limit,
        })
    }

    fn at(&self, element: Option<(&str, &str)>) -> Location {
        let line = element
            .and_then(|(tag, name)| self.lines.get(&(tag.to_owned(), name.to_owned())).copied());
        Location {
            file: self.source.clone(),
            line,
        }
    }

    fn invalid(&self, element: &'static str, name: &str, reason: impl Into<String>) -> Error {
        Error::Invalid {
            at: self.at(Some((element, name))),
            element,
            name: name.to_owned(),
            reason: reason.into(),
        }
    }
}

fn finite3(v: &urdf_rs::Vec3) -> bool {
    v.0.iter().all(|x| x.is_finite())
}

fn pose_to_transform(p: &urdf_rs::Pose) -> Transform3 {
    let [r, pi, y] = p.rpy.0;
    let [x, yy, z] = p.xyz.0;
    Transform3 {
        rotation: *Rotation3::from_euler_angles(r, pi, y).matrix(),
        translation: Vector3::new(x, yy, z),
    }
}

fn build(robot: urdf_rs::Robot, lines: &LineFinder) -> Result<HandModel> {
    // Links by name.
    let mut link_by_name: HashMap<String, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_by_name.insert(l.name.clone(), i).is_some() {
            return Err(lines.invalid("link", &l.name, "defined twice"));
        }
    }
    if robot.links.is_empty() {
        return Err(lines.invalid("robot", &robot.name, "has no links"));
    }
    // Joints: validate references and the shape of the tree.
    let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut joint_names: HashMap<String, usize> = HashMap::new();
    for (ji, j) in robot.joints.iter().enumerate() {
        if joint_names.insert(j.name.clone(), ji).is_some() {
            return Err(lines.invalid("joint", &j.name, "defined twice"));
        }
        let parent = *link_by_name.get(&j.parent.link).ok_or_else(|| {
            lines.invalid(
                "joint",
                &j.name,
                format!("parent link '{}' does not exist", j.parent.link),
            )
        })?;
        let child = *link_by_name.get(&j.child.link).ok_or_else(|| {
            lines.invalid(
                "joint",
                &j.name,
                format!("child link '{}' does not exist", j.child.link),
            )
        })?;
        if parent == child {
            return Err(lines.invalid("joint", &j.name, "parent and child are the same link"));
        }
        if let Some(other) = parent_of[child] {
            return Err(lines.invalid(
                "joint",
                &j.name,
                format!(
                    "link '{}' already has parent joint '{}' (a link may have one parent; \
                     a second one makes a loop)",
                    j.child.link, robot.joints[other].name
                ),
            ));
        }
        parent_of[child] = Some(ji);
    }
    // Joints.
    let mut joints = Vec::with_capacity(robot.joints.len());
    for j in &robot.joints {
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            ref other => {
                return Err(lines.invalid(
                    "joint",
                    &j.name,
                    format!("joint type {other:?} is not supported (use revolute, continuous, prismatic or fixed)"),
                ));
            }
        };
        check_pose(&j.origin, "origin").map_err(|why| lines.invalid("joint", &j.name, why))?;
        let axis = Vector3::from(j.axis.xyz.0);
        let norm = axis.norm();
        if kind.is_moving() && (!norm.is_finite() || norm < 1e-9) {
            return Err(lines.invalid("joint", &j.name, "axis is zero or not finite"));
        }
        let axis = if norm > 1e-9 && norm.is_finite() {
            axis / norm
        } else {
            Vector3::x()
        };
        let has_limit = lines.joints_with_limit.contains(&j.name);
        let limits = if has_limit {
            let l = &j.limit;
            if !(l.lower.is_finite() && l.upper.is_finite()) {
                return Err(lines.invalid("joint", &j.name, "limit is not finite"));
            }
            for (what, v) in [("effort", l.effort), ("velocity", l.velocity)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(lines.invalid(
                        "joint",
                        &j.name,
                        format!("limit {what} {v} must be finite and not negative"),
                    ));
                }
            }
            if kind != JointKind::Continuous && l.lower > l.upper {
                return Err(lines.invalid(
                    "joint",
                    &j.name,
                    format!("limit lower {} is above upper {}", l.lower, l.upper),
                ));
            }
            Some(JointLimits {
                lower: l.lower,
                upper: l.upper,
                effort: l.effort,
                velocity: l.velocity,
            })
        } else {
            None
        };
        if matches!(kind, JointKind::Revolute | JointKind::Prismatic) && limits.is_none() {
            return Err(lines.invalid(
                "joint",
                &j.name,
                format!("{kind:?} joint has no <limit> element (URDF requires lower and upper)")
                    .to_lowercase(),
            ));
        }
        joints.push(Joint {
            name: j.name.clone(),
            kind,
            parent_link: link_by_name[&j.parent.link],
            child_link: link_by_name[&j.child.link],
            parent_from_joint: pose_to_transform(&j.origin),
            axis,
            limits,
            coupling: None,
            mimics: j.mimic.as_ref().map(|m| m.joint.clone()),
        });
    }

    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&i| parent_of[i].is_none())
        .collect();
    let root = match roots.as_slice() {
        [r] => *r,
        [] => {
            return Err(lines.invalid(
                "robot",
                &robot.name,
                "every link has a parent: the joints form a cycle",
            ));
        }
        many => {
            let names: Vec<&str> = many.iter().map(|&i| robot.links[i].name.as_str()).collect();
            return Err(lines.invalid(
                "robot",
                &robot.name,
                format!(
                    "more than one root link (unconnected parts): {}",
                    names.join(", ")
                ),
            ));
        }
    };

    // Breadth-first order from the root: parent before child.
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (ji, j) in robot.joints.iter().enumerate() {
        children[link_by_name[&j.parent.link]].push(ji);
    }
    let mut order = vec![root];
    let mut k = 0;
    while k < order.len() {
        for &ji in &children[order[k]] {
            order.push(link_by_name[&robot.joints[ji].child.link]);
        }
        k += 1;
    }
    if order.len() != robot.links.len() {
        let mut reached = vec![false; robot.links.len()];
        for &i in &order {
            reached[i] = true;
        }
        let lost = (0..robot.links.len())
            .find(|&i| !reached[i])
            .map(|i| robot.links[i].name.clone())
            .unwrap_or_default();
        return Err(lines.invalid(
            "link",
            &lost,
            "not reachable from the root: its joints form a cycle",
        ));
    }
    let mut new_index = vec![0usize; robot.links.len()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new;
    }

    for j in &mut joints {
        j.parent_link = new_index[j.parent_link];
        j.child_link = new_index[j.child_link];
    }

    // Mimic couplings: follow each chain to an independent joint.
    let mut dofs: Vec<Dof> = Vec::new();
    let mut dof_of_joint: HashMap<usize, usize> = HashMap::new();
    for (ji, j) in joints.iter().enumerate() {
        if j.kind.is_moving() && j.mimics.is_none() {
            let (lower, upper) = match (j.kind, j.limits) {
                (JointKind::Continuous, _) => (-std::f64::consts::PI, std::f64::consts::PI),
                (_, Some(l)) => (l.lower, l.upper),
                (_, None) => (-std::f64::consts::PI, std::f64::consts::PI),
            };
            dof_of_joint.insert(ji, dofs.len());
            dofs.push(Dof {
                name: j.name.clone(),
                joint: ji,
                kind: j.kind,
                lower,
                upper,
                velocity_limit: j.limits.map_or(0.0, |l| l.velocity),
                effort_limit: j.limits.map_or(0.0, |l| l.effort),
            });
        }
    }
    // Each joint's coupling is its mimic composed with the coupling of the
    // joint it mimics; resolved once per joint (memoised), so a long mimic
    // chain costs linear time rather than one walk per joint.
    let mut couplings: Vec<Option<Coupling>> = vec![None; joints.len()];
    for (&ji, &dof) in &dof_of_joint {
        couplings[ji] = Some(Coupling {
            dof,
            multiplier: 1.0,
            offset: 0.0,
        });
    }
    let mut on_path = vec![false; joints.len()];
    let mut path: Vec<usize> = Vec::new();
    for (ji, j) in joints.iter().enumerate() {
        if !j.kind.is_moving() {
            if j.mimics.is_some() {
                return Err(lines.invalid("joint", &j.name, "a fixed joint cannot mimic"));
            }
            continue;
        }
        // Walk up the mimic chain until a joint whose coupling is known.
        path.clear();
        let mut current = ji;
        while couplings[current].is_none() {
            let cur = &robot.joints[current];
            let Some(m) = cur.mimic.as_ref() else {
                // Unreachable: moving joints without mimic are dofs.
                return Err(lines.invalid("joint", &cur.name, "internal: unresolved joint"));
            };
            let Some(&next) = joint_names.get(&m.joint) else {
                return Err(lines.invalid(
                    "joint",
                    &cur.name,
                    format!("mimics joint '{}', which does not exist", m.joint),
                ));
            };
            if !joints[next].kind.is_moving() {
                return Err(lines.invalid(
                    "joint",
                    &cur.name,
                    format!("mimics fixed joint '{}'", m.joint),
                ));
            }
            on_path[current] = true;
            path.push(current);
            if on_path[next] {
                let from = path.iter().position(|&p| p == next).unwrap_or(0);
                let chain: Vec<&str> = path[from..]
                    .iter()
                    .chain(std::iter::once(&next))
                    .map(|&i| joints[i].name.as_str())
                    .collect();
                return Err(lines.invalid(
                    "joint",
                    &j.name,
                    format!("mimic loop: {}", chain.join(" → ")),
                ));
            }
            current = next;
        }
        // Unwind: q_cur = mult * q_next + off and q_next = c.multiplier *
        // q_dof + c.offset.
        while let Some(cur_i) = path.pop() {
            on_path[cur_i] = false;
            let cur = &robot.joints[cur_i];
            let (mult, off) = cur.mimic.as_ref().map_or((1.0, 0.0), |m| {
                (m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0))
            });
            let next = cur
                .mimic
                .as_ref()
                .and_then(|m| joint_names.get(&m.joint))
                .copied()
                .unwrap_or(cur_i);
            let Some(c) = couplings[next] else {
                return Err(lines.invalid("joint", &cur.name, "internal: unresolved joint"));
            };
            let multiplier = mult * c.multiplier;
            let offset = mult * c.offset + off;
            if !(mult.is_finite() && off.is_finite()) {
                return Err(lines.invalid(
                    "joint",
                    &cur.name,
                    "mimic multiplier or offset is not finite",
                ));
            }
            if !(multiplier.is_finite() && offset.is_finite()) {
                return Err(lines.invalid(
                    "joint",
                    &cur.name,
                    "mimic chain multiplier or offset overflows",
                ));
            }
            couplings[cur_i] = Some(Coupling {
                dof: c.dof,
                multiplier,
                offset,
            });
        }
    }
    for (j, c) in joints.iter_mut().zip(couplings) {
        j.coupling = c;
    }

    // Tighten each dof so every joint that follows it stays in its limits.
    for j in &joints {
        let (Some(c), Some(l)) = (j.coupling, j.limits) else {
            continue;
        };
        if j.mimics.is_none() || c.multiplier.abs() < 1e-12 || j.kind == JointKind::Continuous {
            continue;
        }
        let a = (l.lower - c.offset) / c.multiplier;
        let b = (l.upper - c.offset) / c.multiplier;
        let d = &mut dofs[c.dof];
        d.lower = d.lower.max(a.min(b));
        d.upper = d.upper.min(a.max(b));
        if d.lower > d.upper {
            return Err(lines.invalid(
                "joint",
                &j.name,
                format!(
                    "its limits cannot be met for any position of '{}' it mimics",
                    d.name
                ),
            ));
        }
    }

    // Links, in tree order.
    let mut links: Vec<Link> = Vec::with_capacity(order.len());
    for &old in &order {
        let l = &robot.links[old];
        let invalid = |why: String| lines.invalid("link", &l.name, why);
        let parent_joint = parent_of[old];
        let mut collisions = Vec::with_capacity(l.collision.len());
        for c in &l.collision {
            check_pose(&c.origin, "collision origin").map_err(invalid)?;
            collisions.push(Collision {
                link_from_shape: pose_to_transform(&c.origin),
                shape: convert_geometry(&c.geometry).map_err(invalid)?,
            });
        }
        links.push(Link {
            name: l.name.clone(),
            parent_joint,
            parent_link: parent_joint.map(|ji| joints[ji].parent_link),
            child_links: Vec::new(),
            collisions,
            inertial: convert_inertial(&l.inertial).map_err(invalid)?,
            moving_depth: 0,
            nearest_moving_joint: None,
        });
    }
    for i in 1..links.len() {
        let (Some(p), Some(ji)) = (links[i].parent_link, links[i].parent_joint) else {
            continue;
        };
        links[p].child_links.push(i);
        // Parents come first (breadth-first order): theirs are final.
        let (depth, nearest) = (links[p].moving_depth, links[p].nearest_moving_joint);
        if joints[ji].kind.is_moving() {
            links[i].moving_depth = depth + 1;
            links[i].nearest_moving_joint = Some(ji);
        } else {
            links[i].moving_depth = depth;
            links[i].nearest_moving_joint = nearest;
        }
    }
    let link_index = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.clone(), i))
        .collect();
    let joint_index = joints
        .iter()
        .enumerate()
        .map(|(i, j)| (j.name.clone(), i))
        .collect();
    Ok(HandModel {
        name: robot.name,
        source: lines.source.clone(),
        links,
        joints,
        dofs,
        link_index,
        joint_index,
    })
}

/// A length that must be finite, not negative and below [`MAX_LENGTH_M`].
fn check_length(what: &str, v: f64) -> std::result::Result<f64, String> {
    if v.is_finite() && (0.0..=MAX_LENGTH_M).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{what} {v} m must be finite, not negative and at most {MAX_LENGTH_M} m"
        ))
    }
}

/// An `<origin>`: finite, translation within [`MAX_LENGTH_M`].
fn check_pose(p: &urdf_rs::Pose, what: &str) -> std::result::Result<(), String> {
    if !finite3(&p.xyz) || !finite3(&p.rpy) {
        return Err(format!("{what} has a non-finite value"));
    }
    if p.xyz.0.iter().any(|x| x.abs() > MAX_LENGTH_M) {
        return Err(format!(
            "{what} xyz {:?} is more than {MAX_LENGTH_M} m from the parent",
            p.xyz.0
        ));
    }
    Ok(())
}

fn convert_geometry(g: &urdf_rs::Geometry) -> std::result::Result<Shape, String> {
    Ok(match g {
        urdf_rs::Geometry::Box { size } => Shape::Box {
            size_m: Vector3::new(
                check_length("box size x", size.0[0])?,
                check_length("box size y", size.0[1])?,
                check_length("box size z", size.0[2])?,
            ),
        },
        urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
            radius_m: check_length("cylinder radius", *radius)?,
            length_m: check_length("cylinder length", *length)?,
        },
        urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
            radius_m: check_length("capsule radius", *radius)?,
            length_m: check_length("capsule length", *length)?,
        },
        urdf_rs::Geometry::Sphere { radius } => Shape::Sphere {
            radius_m: check_length("sphere radius", *radius)?,
        },
        urdf_rs::Geometry::Mesh { filename, .. } => Shape::Mesh {
            filename: filename.clone(),
        },
    })
}

/// `None` for a massless link (URDF's default when `<inertial>` is absent);
/// NaN, infinite or negative mass or inertia is an error.
fn convert_inertial(i: &urdf_rs::Inertial) -> std::result::Result<Option<Inertial>, String> {
    let mass = i.mass.value;
    if !(mass.is_finite() && mass >= 0.0) {
        return Err(format!("mass {mass} kg must be finite and not negative"));
    }
    let t = &i.inertia;
    let all = [t.ixx, t.ixy, t.ixz, t.iyy, t.iyz, t.izz];
    if all.iter().any(|v| !v.is_finite()) {
        return Err("inertia has a non-finite value".into());
    }
    if [t.ixx, t.iyy, t.izz].iter().any(|&v| v < 0.0) {
        return Err(format!(
            "inertia diagonal ({}, {}, {}) kg·m² has a negative value",
            t.ixx, t.iyy, t.izz
        ));
    }
    check_pose(&i.origin, "inertial origin")?;
    if mass == 0.0 {
        return Ok(None);
    }
    Ok(Some(Inertial {
        mass_kg: mass,
        link_from_com: pose_to_transform(&i.origin),
        inertia: Matrix3::new(
            t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
        ),
    }))
}
