//! A rigid transform as a rotation matrix and a translation: cheaper to
//! compose and apply than a quaternion isometry in the forward-kinematics
//! inner loop.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// `a_from_b`: maps coordinates in frame b to frame a.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform3 {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Default for Transform3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Transform3 {
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// `a_from_b * b_from_c = a_from_c`.
    #[inline]
    pub fn compose(&self, b_from_c: &Transform3) -> Transform3 {
        Transform3 {
            rotation: self.rotation * b_from_c.rotation,
            translation: self.translation + self.rotation * b_from_c.translation,
        }
    }

    #[inline]
    pub fn transform_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.translation + self.rotation * p
    }

    #[inline]
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * v
    }

    pub fn inverse(&self) -> Transform3 {
        let rt = self.rotation.transpose();
        Transform3 {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    pub fn to_isometry(&self) -> Isometry3<f64> {
        let rot =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(self.rotation));
        Isometry3::from_parts(Translation3::from(self.translation), rot)
    }

    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        Self {
            rotation: *iso.rotation.to_rotation_matrix().matrix(),
            translation: iso.translation.vector,
        }
    }

    pub fn origin(&self) -> Point3<f64> {
        Point3::from(self.translation)
    }
}

/// Rotation by `angle_rad` about the unit `axis` (Rodrigues).
#[inline]
pub fn axis_angle(axis: &Vector3<f64>, angle_rad: f64) -> Matrix3<f64> {
    let (s, c) = angle_rad.sin_cos();
    let t = 1.0 - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        t * x * x + c,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        t * y * y + c,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        t * z * z + c,
    )
}
