//! Manual input for someone trying the app without a glove: the wrist is
//! moved with the mouse and keys, the hand blends between open, power grasp,
//! pinch and tripod poses of the human-hand model (the motion generator's
//! pose library), and the result is served through the same `Glove` and
//! `Tracker` traits a real glove and tracker implement.

use std::sync::{Arc, Mutex};

use devices::{GloveSample, TrackerSample};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use retarget::human::{Gesture, HandPose, HumanHand};
use retarget::rng::Rng;

/// The poses the operator blends, in slider order.
pub const POSES: [&str; 4] = ["open", "power grasp", "pinch", "tripod"];

/// What the manual controls set.
#[derive(Clone, Debug, PartialEq)]
pub struct ManualState {
    pub wrist_in_world: Isometry3<f64>,
    /// Weights of power grasp, pinch and tripod in [0, 1]; open takes the
    /// rest.
    pub blend: [f64; 3],
}

impl ManualState {
    pub fn at(wrist_in_world: Isometry3<f64>) -> Self {
        Self {
            wrist_in_world,
            blend: [0.0; 3],
        }
    }

    /// Moves the wrist by `delta_m` (world axes), kept inside a box above
    /// the table.
    pub fn nudge(&mut self, delta_m: Vector3<f64>) {
        let p = &mut self.wrist_in_world.translation.vector;
        *p += delta_m;
        p.x = p.x.clamp(-0.5, 0.5);
        p.y = p.y.clamp(-0.5, 0.5);
        p.z = p.z.clamp(0.02, 0.6);
    }

    /// Turns the wrist about world z.
    pub fn yaw(&mut self, angle_rad: f64) {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle_rad);
        self.wrist_in_world = Isometry3::from_parts(
            Translation3::from(self.wrist_in_world.translation.vector),
            r * self.wrist_in_world.rotation,
        );
    }

    pub fn set_blend(&mut self, pose: usize, weight: f64) {
        if let Some(w) = self.blend.get_mut(pose) {
            *w = if weight.is_finite() {
                weight.clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
    }
}

/// The manual controls shared between the GUI and the devices.
#[derive(Clone, Debug)]
pub struct ManualInput {
    shared: Arc<Shared>,
}

#[derive(Debug)]
struct Shared {
    state: Mutex<ManualState>,
    human: HumanHand,
    poses: [HandPose; 4],
}

impl ManualInput {
    pub fn new(start: ManualState) -> Self {
        let human = HumanHand::reference();
        let lib = human.pose_library(&mut Rng::new(7));
        let find = |g: Gesture| {
            lib.iter()
                .find(|(x, _)| *x == g)
                .map_or(human.open_pose(), |(_, p)| *p)
        };
        let poses = [
            human.open_pose(),
            find(Gesture::PowerGrasp),
            find(Gesture::Pinch(retarget::FingerName::Index)),
            find(Gesture::Tripod),
        ];
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(start),
                human,
                poses,
            }),
        }
    }

    pub fn state(&self) -> ManualState {
        self.lock().clone()
    }

    pub fn update(&self, f: impl FnOnce(&mut ManualState)) {
        f(&mut self.lock());
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ManualState> {
        self.shared
            .state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The blended human pose's keypoints.
    pub fn keypoints(&self) -> retarget::keypoints::Keypoints {
        let blend = self.lock().blend;
        let others: f64 = blend.iter().sum();
        let scale = if others > 1.0 { 1.0 / others } else { 1.0 };
        let w = [
            (1.0 - others * scale).max(0.0),
            blend[0] * scale,
            blend[1] * scale,
            blend[2] * scale,
        ];
        let mut pose: HandPose = [[0.0; 4]; 5];
        for (p, wi) in self.shared.poses.iter().zip(w) {
            for f in 0..5 {
                for j in 0..4 {
                    pose[f][j] += wi * p[f][j];
                }
            }
        }
        self.shared.human.keypoints(&pose)
    }

    pub fn glove(&self, time_ns: Arc<dyn Fn() -> u64 + Send + Sync>) -> ManualGlove {
        ManualGlove {
            input: self.clone(),
            time_ns,
            last: None,
        }
    }

    pub fn tracker(&self, time_ns: Arc<dyn Fn() -> u64 + Send + Sync>) -> ManualTracker {
        ManualTracker {
            input: self.clone(),
            time_ns,
            last: None,
        }
    }
}

/// Manual input as a 60 Hz glove.
pub struct ManualGlove {
    input: ManualInput,
    time_ns: Arc<dyn Fn() -> u64 + Send + Sync>,
    last: Option<u64>,
}

impl std::fmt::Debug for ManualGlove {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ManualGlove")
    }
}

/// The newest due sample time at `rate`, if not yet returned.
fn due(last: &mut Option<u64>, now_ns: u64, rate_hz: f64) -> Option<u64> {
    let period = (1e9 / rate_hz) as u64;
    let k = now_ns / period;
    if *last == Some(k) {
        return None;
    }
    *last = Some(k);
    Some(k * period)
}

impl devices::Glove for ManualGlove {
    fn name(&self) -> &str {
        "manual (keys and sliders)"
    }
    fn poll(&mut self) -> devices::Result<Option<GloveSample>> {
        let Some(t_ns) = due(&mut self.last, (self.time_ns)(), 60.0) else {
            return Ok(None);
        };
        Ok(Some(GloveSample {
            t_ns,
            keypoints_in_wrist: self.input.keypoints(),
        }))
    }
}

/// Manual input as a 100 Hz wrist tracker (tracker frame = world).
pub struct ManualTracker {
    input: ManualInput,
    time_ns: Arc<dyn Fn() -> u64 + Send + Sync>,
    last: Option<u64>,
}

impl std::fmt::Debug for ManualTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ManualTracker")
    }
}

impl devices::Tracker for ManualTracker {
    fn name(&self) -> &str {
        "manual (mouse and keys)"
    }
    fn poll(&mut self) -> devices::Result<Option<TrackerSample>> {
        let Some(t_ns) = due(&mut self.last, (self.time_ns)(), 100.0) else {
            return Ok(None);
        };
        Ok(Some(TrackerSample {
            t_ns,
            wrist_in_tracker: self.input.state().wrist_in_world,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blends_stay_inside_the_pose_hull_and_bad_weights_are_refused() {
        let m = ManualInput::new(ManualState::at(Isometry3::identity()));
        let open = m.keypoints();
        m.update(|s| s.set_blend(0, 1.0));
        let power = m.keypoints();
        assert_ne!(open, power);
        m.update(|s| {
            s.set_blend(0, f64::NAN);
            s.set_blend(1, 7.0);
        });
        assert_eq!(m.state().blend, [0.0, 1.0, 0.0]);
        assert!(m.keypoints().iter().flatten().all(|v| v.is_finite()));
        m.update(|s| s.nudge(Vector3::new(0.0, 0.0, -5.0)));
        assert_eq!(m.state().wrist_in_world.translation.z, 0.02);
    }
}
