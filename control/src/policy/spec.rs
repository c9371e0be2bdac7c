//! The observation and action layout: which image streams, where each
//! value of the state and the action sits (docs/policy.md).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The image streams, in the order of the network's tokens and parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stream {
    SceneRgb,
    SceneDepth,
    WristRgb,
    WristDepth,
    Template,
}

pub const N_STREAMS: usize = 5;

impl Stream {
    pub const ALL: [Stream; N_STREAMS] = [
        Stream::SceneRgb,
        Stream::SceneDepth,
        Stream::WristRgb,
        Stream::WristDepth,
        Stream::Template,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stream::SceneRgb => "scene_rgb",
            Stream::SceneDepth => "scene_depth",
            Stream::WristRgb => "wrist_rgb",
            Stream::WristDepth => "wrist_depth",
            Stream::Template => "template",
        }
    }

    pub fn index(self) -> usize {
        self as usize
    }

    /// Input channels: 3 for colour, 1 for depth.
    pub fn channels(self) -> usize {
        if self.is_depth() { 1 } else { 3 }
    }

    pub fn is_depth(self) -> bool {
        matches!(self, Stream::SceneDepth | Stream::WristDepth)
    }

    /// The camera a stream comes from (the template is cropped from the
    /// scene camera, so it fails with it).
    pub fn camera(self) -> Camera {
        match self {
            Stream::SceneRgb | Stream::SceneDepth | Stream::Template => Camera::Scene,
            Stream::WristRgb | Stream::WristDepth => Camera::Wrist,
        }
    }
}

/// The two cameras of the simulated world (and of the lab).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Camera {
    Scene,
    Wrist,
}

impl Camera {
    pub const ALL: [Camera; 2] = [Camera::Scene, Camera::Wrist];

    pub fn name(self) -> &'static str {
        match self {
            Camera::Scene => "scene",
            Camera::Wrist => "wrist",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    pub fn index(self) -> usize {
        self as usize
    }
}

/// Fingers in the state's order.
pub const FINGERS: [&str; 5] = ["thumb", "index", "middle", "ring", "little"];
pub const N_FINGERS: usize = 5;

/// The state's slot of a finger name as the hands and recordings spell it
/// (`pinky` is the little finger); None for anything else.
pub fn finger_slot(name: &str) -> Option<usize> {
    let name = if name == "pinky" { "little" } else { name };
    FINGERS.iter().position(|f| *f == name)
}
/// The latent's dimension (ψ).
pub const LATENT_DIM: usize = 15;
/// The paper's s_t: x (9), p (15), f (15), γ (15), ψ_{t−1} (15).
pub const STATE_DIM: usize = 69;
/// s_t plus one presence flag per finger.
pub const STEP_DIM: usize = STATE_DIM + N_FINGERS;
/// Observation steps (t − 1 and t).
pub const OBS_STEPS: usize = 2;
/// ψ (15) + end-effector pose target (9).
pub const ACTION_DIM: usize = LATENT_DIM + 9;

/// Offsets of the state's blocks.
pub mod offset {
    pub const EE_POSE: usize = 0;
    pub const TIP_POSITION: usize = 9;
    pub const TIP_FORCE: usize = 24;
    pub const DESCRIPTOR: usize = 39;
    pub const PREV_LATENT: usize = 54;
    pub const PRESENCE: usize = 69;
}

/// One observation step's proprioceptive and contact state, in SI units
/// and the frames docs/policy.md names.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateInput {
    pub ee_in_world: Isometry3<f64>,
    /// Decoded from ψ_{t−1} by the latent decoder, wrist frame, m.
    pub tip_in_wrist_m: [[f64; 3]; N_FINGERS],
    pub tip_force_in_root_n: [[f64; 3]; N_FINGERS],
    /// (c, ρ, ℓ) per finger.
    pub descriptors: [[f64; 3]; N_FINGERS],
    pub prev_latent: [f64; LATENT_DIM],
    pub present: [bool; N_FINGERS],
}

impl StateInput {
    /// The 74 network inputs. A finger that is absent reads zero force and
    /// descriptors whatever was measured.
    pub fn to_vector(&self) -> [f32; STEP_DIM] {
        let mut v = [0f32; STEP_DIM];
        v[..9].copy_from_slice(&pose_to_9(&self.ee_in_world));
        for f in 0..N_FINGERS {
            for k in 0..3 {
                v[offset::TIP_POSITION + 3 * f + k] = self.tip_in_wrist_m[f][k] as f32;
                if self.present[f] {
                    v[offset::TIP_FORCE + 3 * f + k] = self.tip_force_in_root_n[f][k] as f32;
                    v[offset::DESCRIPTOR + 3 * f + k] = self.descriptors[f][k] as f32;
                }
            }
            v[offset::PRESENCE + f] = if self.present[f] { 1.0 } else { 0.0 };
        }
        for (d, s) in v[offset::PREV_LATENT..offset::PREV_LATENT + LATENT_DIM]
            .iter_mut()
            .zip(&self.prev_latent)
        {
            *d = *s as f32;
        }
        v
    }
}

/// The names of the 9 pose values [`pose_to_9`] writes, after `prefix`.
fn pose_names(prefix: &str) -> impl Iterator<Item = String> + '_ {
    ["x", "y", "z", "r00", "r10", "r20", "r01", "r11", "r21"]
        .into_iter()
        .map(move |n| format!("{prefix}{n}"))
}

/// One name per value of [`StateInput::to_vector`], in its order (units and
/// frames as its fields say): `ee.x … ee.r21`, `tip.<finger>.x`,
/// `force.<finger>.x`, `descriptor.<finger>.c|rho|lateral`, `prev_psi.<i>`,
/// `present.<finger>`.
pub fn state_names() -> Vec<String> {
    let per_finger = |what: &str, parts: [&str; 3]| {
        FINGERS
            .iter()
            .flat_map(move |f| parts.map(|p| format!("{what}.{f}.{p}")))
            .collect::<Vec<_>>()
    };
    let mut names: Vec<String> = pose_names("ee.").collect();
    names.extend(per_finger("tip", ["x", "y", "z"]));
    names.extend(per_finger("force", ["x", "y", "z"]));
    names.extend(per_finger("descriptor", ["c", "rho", "lateral"]));
    names.extend((0..LATENT_DIM).map(|i| format!("prev_psi.{i}")));
    names.extend(FINGERS.iter().map(|f| format!("present.{f}")));
    names
}

/// One name per value of [`action_vector`]: `psi.<i>`, then the
/// end-effector target `target.x … target.r21`.
pub fn action_names() -> Vec<String> {
    let mut names: Vec<String> = (0..LATENT_DIM).map(|i| format!("psi.{i}")).collect();
    names.extend(pose_names("target."));
    names
}

/// One action step: ψ and the end-effector target.
pub fn action_vector(
    psi: &[f64; LATENT_DIM],
    target_in_world: &Isometry3<f64>,
) -> [f32; ACTION_DIM] {
    let mut a = [0f32; ACTION_DIM];
    for (d, s) in a.iter_mut().zip(psi) {
        *d = *s as f32;
    }
    a[LATENT_DIM..].copy_from_slice(&pose_to_9(target_in_world));
    a
}

/// Splits an action step back into ψ and the end-effector target.
pub fn split_action(a: &[f32; ACTION_DIM]) -> ([f64; LATENT_DIM], Isometry3<f64>) {
    let mut psi = [0.0; LATENT_DIM];
    for (d, s) in psi.iter_mut().zip(a) {
        *d = f64::from(*s);
    }
    let mut p = [0f32; 9];
    p.copy_from_slice(&a[LATENT_DIM..]);
    (psi, pose_from_9(&p))
}

/// Position and the first two columns of the rotation matrix (Zhou et al.'s
/// continuous 6-D rotation).
pub fn pose_to_9(pose: &Isometry3<f64>) -> [f32; 9] {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = pose.translation.vector;
    [
        t.x as f32,
        t.y as f32,
        t.z as f32,
        m[(0, 0)] as f32,
        m[(1, 0)] as f32,
        m[(2, 0)] as f32,
        m[(0, 1)] as f32,
        m[(1, 1)] as f32,
        m[(2, 1)] as f32,
    ]
}

/// The inverse of [`pose_to_9`]: Gram–Schmidt on the two columns, so any
/// predicted 6-D value gives a proper rotation. Degenerate columns give the
/// identity rotation.
pub fn pose_from_9(p: &[f32; 9]) -> Isometry3<f64> {
    let t = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let a = Vector3::new(f64::from(p[3]), f64::from(p[4]), f64::from(p[5]));
    let b = Vector3::new(f64::from(p[6]), f64::from(p[7]), f64::from(p[8]));
    let rotation = (|| {
        let x = a.try_normalize(1e-9)?;
        let y = (b - x * x.dot(&b)).try_normalize(1e-9)?;
        let z = x.cross(&y);
        Some(UnitQuaternion::from_rotation_matrix(
            &Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])),
        ))
    })()
    .unwrap_or_else(UnitQuaternion::identity);
    Isometry3::from_parts(Translation3::from(t), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trips_through_9_values() {
        let pose = Isometry3::new(Vector3::new(0.3, -0.1, 0.25), Vector3::new(0.4, -1.2, 2.0));
        let back = pose_from_9(&pose_to_9(&pose));
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-5);
    }

    #[test]
    fn every_state_and_action_value_has_one_name() {
        let s = state_names();
        assert_eq!(s.len(), STEP_DIM);
        assert_eq!(s[offset::TIP_FORCE], "force.thumb.x");
        assert_eq!(s[offset::DESCRIPTOR + 4], "descriptor.index.rho");
        assert_eq!(s[offset::PRESENCE + 4], "present.little");
        let a = action_names();
        assert_eq!(a.len(), ACTION_DIM);
        assert_eq!(a[LATENT_DIM], "target.x");
        let unique: std::collections::HashSet<_> = s.iter().chain(&a).collect();
        assert_eq!(unique.len(), STEP_DIM + ACTION_DIM);
    }

    #[test]
    fn a_degenerate_rotation_gives_the_identity() {
        let back = pose_from_9(&[0.0; 9]);
        assert_eq!(back.rotation, UnitQuaternion::identity());
    }

    #[test]
    fn an_absent_finger_reads_no_force() {
        let s = StateInput {
            ee_in_world: Isometry3::identity(),
            tip_in_wrist_m: [[0.1; 3]; 5],
            tip_force_in_root_n: [[2.0; 3]; 5],
            descriptors: [[0.5; 3]; 5],
            prev_latent: [0.3; 15],
            present: [true, true, true, false, false],
        };
        let v = s.to_vector();
        assert_eq!(v[offset::TIP_FORCE + 9], 0.0);
        assert_eq!(v[offset::TIP_FORCE + 6], 2.0);
        assert_eq!(v[offset::DESCRIPTOR + 14], 0.0);
        assert_eq!(&v[offset::PRESENCE..], &[1.0, 1.0, 1.0, 0.0, 0.0]);
        assert_eq!(v[offset::TIP_POSITION + 14], 0.1);
        let a = action_vector(&[0.5; 15], &Isometry3::identity());
        let (psi, pose) = split_action(&a);
        assert_eq!(psi[3], 0.5);
        assert_eq!(pose, Isometry3::identity());
    }
}
