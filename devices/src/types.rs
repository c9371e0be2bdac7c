//! Plain, timestamped samples: what every device kind produces or accepts.
//!
//! Times are capture times in nanoseconds on the session's clock (the
//! simulated world's clock, or the system's monotonic clock for real
//! devices). Frames are in the names: `tip_in_world`, `ee_in_world`.

use nalgebra::{Isometry3, Vector3};
use retarget::keypoints::Keypoints;

/// Nanoseconds on the session clock.
pub type TimeNs = u64;

/// One glove frame: the 21 keypoints in the wrist frame (metres), in
/// dexstudio's layout (`retarget::keypoints`).
#[derive(Clone, Debug, PartialEq)]
pub struct GloveSample {
    pub t_ns: TimeNs,
    pub keypoints_in_wrist: Keypoints,
}

/// One wrist-tracker pose: the tracked wrist in the tracker's world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerSample {
    pub t_ns: TimeNs,
    pub wrist_in_tracker: Isometry3<f64>,
}

/// Pedal / clutch state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PedalSample {
    pub t_ns: TimeNs,
    /// Pressed: the arm holds still while the operator repositions.
    pub clutch: bool,
}

/// What a hand reports each read. Vectors are per independent joint (dof),
/// in the order of the hand's [`HandInfo::joint_names`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HandState {
    pub t_ns: TimeNs,
    pub q_rad: Vec<f64>,
    pub q_dot_rad_s: Vec<f64>,
    /// The raw effort proxy τ̃ in the hand's own units (motor current in A
    /// for the Wuji family, raw force counts for Inspire): what calibration
    /// (G_h) turns into joint torque.
    pub effort_proxy: Vec<f64>,
}

impl HandState {
    pub fn zeros(n: usize) -> Self {
        Self {
            t_ns: 0,
            q_rad: vec![0.0; n],
            q_dot_rad_s: vec![0.0; n],
            effort_proxy: vec![0.0; n],
        }
    }
}

/// Which effort proxy a hand family reports: `retarget`'s, which a loaded
/// hand carries.
pub use retarget::HandFamily;

/// Static description of a hand device.
#[derive(Clone, Debug, PartialEq)]
pub struct HandInfo {
    pub name: String,
    pub family: HandFamily,
    pub joint_names: Vec<String>,
    pub lower_rad: Vec<f64>,
    pub upper_rad: Vec<f64>,
    pub velocity_limit_rad_s: Vec<f64>,
    pub torque_limit_nm: Vec<f64>,
}

impl HandInfo {
    /// From a hand model's independent dofs.
    pub fn from_hand(hand: &retarget::Hand) -> Self {
        let dofs = &hand.model.dofs;
        Self {
            name: hand.name.clone(),
            family: hand.family,
            joint_names: dofs.iter().map(|d| d.name.clone()).collect(),
            lower_rad: dofs.iter().map(|d| d.lower).collect(),
            upper_rad: dofs.iter().map(|d| d.upper).collect(),
            velocity_limit_rad_s: dofs.iter().map(|d| d.velocity_limit).collect(),
            torque_limit_nm: dofs.iter().map(|d| d.effort_limit).collect(),
        }
    }

    pub fn dof_count(&self) -> usize {
        self.joint_names.len()
    }
}

/// A force/torque reading. `force_n` and `torque_nm` are what the world
/// exerts on the sensor's body, in the sensor frame, torque about the
/// sensor origin.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wrench {
    pub force_n: Vector3<f64>,
    pub torque_nm: Vector3<f64>,
}

impl Wrench {
    pub fn zero() -> Self {
        Self::default()
    }
}

/// How a calibration trial ties a fingertip to the load cell (paper Fig. S1:
/// string and spring to a six-axis load cell, the hand at a known pose).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TetherSetup {
    /// Slack of the string when it is tied, m.
    pub slack_m: f64,
    /// Rate of the spring in series with the string, N/m (`f64::INFINITY`:
    /// string only). A soft spring lets the finger move under a load that
    /// builds up gradually instead of stalling at once against the string.
    pub spring_n_per_m: f64,
    /// Direction of the pull: the angle from the finger's closing direction
    /// toward its sideways direction (abduction; a two-joint thumb's swing),
    /// rad; the arm's pose sets it on a real rig. 0 pulls straight against
    /// closing.
    pub lateral_rad: f64,
}

impl TetherSetup {
    /// String only, straight behind the fingertip.
    pub fn string(slack_m: f64) -> Self {
        Self {
            slack_m,
            spring_n_per_m: f64::INFINITY,
            lateral_rad: 0.0,
        }
    }
}

/// A timestamped wrench (wrist F/T sensor, load cell).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchSample {
    pub t_ns: TimeNs,
    pub wrench: Wrench,
}

/// The arm's end-effector (the hand's root link) state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmState {
    pub t_ns: TimeNs,
    pub ee_in_world: Isometry3<f64>,
    pub linear_velocity_m_s: Vector3<f64>,
    pub angular_velocity_rad_s: Vector3<f64>,
    /// The target the arm is moving to.
    pub target_in_world: Isometry3<f64>,
}

/// Pinhole intrinsics (pixels), OpenCV convention: pixel (i, j)'s centre is
/// at (u, v) = (i, j), u = fx x / z + cx with x right, y down, z forward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// A camera with a horizontal field of view, centred principal point.
    pub fn from_fov(width: u32, height: u32, horizontal_fov_rad: f64) -> Self {
        let fx = 0.5 * f64::from(width) / (0.5 * horizontal_fov_rad).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * (f64::from(width) - 1.0),
            cy: 0.5 * (f64::from(height) - 1.0),
        }
    }

    /// The 3-D point (camera frame: x right, y down, z forward) of pixel
    /// (u, v) at depth `z_m`.
    pub fn deproject(&self, u: f64, v: f64, z_m: f64) -> Vector3<f64> {
        Vector3::new(
            (u - self.cx) / self.fx * z_m,
            (v - self.cy) / self.fy * z_m,
            z_m,
        )
    }
}

/// One RGB-D frame. Rendering comes with the camera issue; the type is
/// fixed here so every layer above can rely on it.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    pub t_ns: TimeNs,
    pub camera: String,
    pub intrinsics: Intrinsics,
    /// Optical frame (x right, y down, z forward) in the world.
    pub camera_in_world: Isometry3<f64>,
    /// Row-major 8-bit RGB, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// Row-major depth in millimetres, `width * height`; 0 = no return.
    pub depth_mm: Vec<u16>,
}
