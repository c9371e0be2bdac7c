//! Forward kinematics of every link and translational Jacobians of points on
//! links, with respect to the independent joints (mimic columns folded in).
//!
//! All poses are `root_from_link`: in the frame of the URDF root link.
//! Nothing here allocates once a [`LinkPoses`] and a Jacobian buffer exist.

use nalgebra::{Matrix3xX, Vector3};

use crate::error::{Error, Result};
use crate::model::{HandModel, JointKind};
use crate::transform::{Transform3, axis_angle};

/// The pose of every link, filled by [`HandModel::forward`].
///
/// Forward kinematics recomputes only the links whose own joint value or an
/// ancestor's changed since the last call on these poses (the simulator's
/// calibration rig moves one joint at a time, the retargeter one finger):
/// write `root_from_link` only through `forward`, or call
/// [`Self::invalidate`] after writing it, and keep one `LinkPoses` per model.
#[derive(Clone, Debug)]
pub struct LinkPoses {
    /// `root_from_link[i]` for link `i` in model order.
    pub root_from_link: Vec<Transform3>,
    /// The joint value (after coupling) each link was last posed at; NaN:
    /// not posed yet.
    posed_at: Vec<f64>,
    /// Scratch: which links changed in this call.
    changed: Vec<bool>,
}

impl LinkPoses {
    pub fn new(model: &HandModel) -> Self {
        let n = model.links.len();
        Self {
            root_from_link: vec![Transform3::identity(); n],
            posed_at: vec![f64::NAN; n],
            changed: vec![true; n],
        }
    }

    /// Forget the cached joint values: the next forward pass recomputes
    /// every link.
    pub fn invalidate(&mut self) {
        self.posed_at.fill(f64::NAN);
    }

    /// A point given in `link`'s frame, expressed in the root frame.
    #[inline]
    pub fn point_in_root(&self, link: usize, point_in_link: &Vector3<f64>) -> Vector3<f64> {
        self.root_from_link[link].transform_point(point_in_link)
    }
}

impl HandModel {
    /// Forward kinematics of all links from the independent dofs `q`.
    pub fn forward(&self, q: &[f64], poses: &mut LinkPoses) -> Result<()> {
        self.check_dofs(q)?;
        if poses.root_from_link.len() != self.links.len() {
            return Err(Error::Dimension {
                what: "link poses",
                expected: self.links.len(),
                got: poses.root_from_link.len(),
            });
        }
        self.forward_unchecked(q, poses);
        Ok(())
    }

    /// [`Self::forward`] without the size checks, for hot loops that sized
    /// their buffers from this model.
    #[inline]
    pub fn forward_unchecked(&self, q: &[f64], poses: &mut LinkPoses) {
        let n = self.links.len();
        if poses.posed_at.len() != n || poses.changed.len() != n {
            poses.posed_at = vec![f64::NAN; n];
            poses.changed = vec![true; n];
        }
        let LinkPoses {
            root_from_link: out,
            posed_at,
            changed,
        } = poses;
        out[0] = Transform3::identity();
        changed[0] = posed_at[0].is_nan();
        posed_at[0] = 0.0;
        for i in 1..n {
            let link = &self.links[i];
            let (Some(ji), Some(p)) = (link.parent_joint, link.parent_link) else {
                changed[i] = false;
                continue;
            };
            // Links are in breadth-first order (the URDF loader's): the
            // parent's pose and change flag are this pass's.
            debug_assert!(p < i, "link {i} before its parent {p}");
            let joint = &self.joints[ji];
            // The link's own joint value (0 for a fixed joint).
            let value = match (joint.kind, joint.coupling) {
                (JointKind::Revolute | JointKind::Continuous | JointKind::Prismatic, Some(c)) => {
                    c.multiplier * q[c.dof] + c.offset
                }
                _ => 0.0,
            };
            // NaN never equals itself: a NaN joint value is always recomputed.
            if !changed[p] && posed_at[i] == value {
                changed[i] = false;
                continue;
            }
            changed[i] = true;
            posed_at[i] = value;
            let parent = out[p];
            let at_zero = parent.compose(&joint.parent_from_joint);
            out[i] = match (joint.kind, joint.coupling) {
                (JointKind::Revolute | JointKind::Continuous, Some(_)) => Transform3 {
                    rotation: at_zero.rotation * axis_angle(&joint.axis, value),
                    translation: at_zero.translation,
                },
                (JointKind::Prismatic, Some(_)) => Transform3 {
                    rotation: at_zero.rotation,
                    translation: at_zero.translation + at_zero.rotation * (joint.axis * value),
                },
                _ => at_zero,
            };
        }
    }

    /// Translational Jacobian (3 × dofs, root frame) of a point fixed in
    /// `link` (given in the link frame), at the poses from the last
    /// [`Self::forward`]. `jac` must be 3 × `dof_count()`; it is overwritten.
    pub fn point_jacobian(
        &self,
        poses: &LinkPoses,
        link: usize,
        point_in_link: &Vector3<f64>,
        jac: &mut Matrix3xX<f64>,
    ) -> Result<()> {
        if jac.ncols() != self.dofs.len() {
            return Err(Error::Dimension {
                what: "Jacobian columns",
                expected: self.dofs.len(),
                got: jac.ncols(),
            });
        }
        if link >= self.links.len() {
            return Err(Error::Dimension {
                what: "link index bound",
                expected: self.links.len(),
                got: link,
            });
        }
        let p = poses.point_in_root(link, point_in_link);
        self.point_jacobian_root(poses, link, &p, jac);
        Ok(())
    }

    /// Like [`Self::point_jacobian`], with the point already in the root frame
    /// and no checks.
    #[inline]
    pub fn point_jacobian_root(
        &self,
        poses: &LinkPoses,
        link: usize,
        point_in_root: &Vector3<f64>,
        jac: &mut Matrix3xX<f64>,
    ) {
        let data = jac.as_mut_slice();
        data.fill(0.0);
        for ji in self.moving_ancestors(link) {
            let joint = &self.joints[ji];
            let Some(c) = joint.coupling else { continue };
            let frame = &poses.root_from_link[joint.child_link];
            let axis = frame.rotation * joint.axis;
            let col = match joint.kind {
                JointKind::Prismatic => axis,
                _ => axis.cross(&(point_in_root - frame.translation)),
            } * c.multiplier;
            // Column-major 3 × n: column `dof` is data[3 dof .. 3 dof + 3].
            if let Some(dst) = data.get_mut(3 * c.dof..3 * c.dof + 3) {
                dst[0] += col.x;
                dst[1] += col.y;
                dst[2] += col.z;
            }
        }
    }
}
