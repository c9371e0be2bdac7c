//! Clutch re-anchoring: while the pedal is pressed the arm target holds
//! still and the operator can move freely; on release, the tracker is
//! re-anchored so the target continues from where it held — no jump.

use nalgebra::Isometry3;

/// Turns tracker poses and the clutch state into an arm target.
#[derive(Clone, Copy, Debug)]
pub struct ClutchRelay {
    /// target = offset · tracker while the clutch is released.
    offset: Isometry3<f64>,
    target: Option<Isometry3<f64>>,
    pressed: bool,
}

impl Default for ClutchRelay {
    fn default() -> Self {
        Self::new()
    }
}

impl ClutchRelay {
    /// Identity calibration: the tracker pose is the target.
    pub fn new() -> Self {
        Self {
            offset: Isometry3::identity(),
            target: None,
            pressed: false,
        }
    }

    /// Anchors the relay so that `tracker` maps onto `target` now.
    pub fn anchor(&mut self, tracker: &Isometry3<f64>, target: &Isometry3<f64>) {
        self.offset = target * tracker.inverse();
        self.target = Some(*target);
    }

    pub fn is_pressed(&self) -> bool {
        self.pressed
    }

    /// The arm target for this tracker reading and clutch state.
    pub fn update(&mut self, tracker: &Isometry3<f64>, clutch: bool) -> Isometry3<f64> {
        if clutch {
            self.pressed = true;
            let held = self.target.unwrap_or(self.offset * tracker);
            self.target = Some(held);
            return held;
        }
        if self.pressed {
            // Released: re-anchor so the target continues from the hold.
            self.pressed = false;
            let held = self.target.unwrap_or(self.offset * tracker);
            self.offset = held * tracker.inverse();
        }
        let t = self.offset * tracker;
        self.target = Some(t);
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn at(x: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity())
    }

    #[test]
    fn clutch_holds_then_continues_without_a_jump() {
        let mut c = ClutchRelay::new();
        assert_eq!(c.update(&at(0.1), false), at(0.1));
        // Pressed: the operator moves back 10 cm; the target holds.
        assert_eq!(c.update(&at(0.05), true), at(0.1));
        assert_eq!(c.update(&at(0.0), true), at(0.1));
        // Released at 0.0: still 0.1, then follows relative motion.
        let t = c.update(&at(0.0), false);
        assert!((t.translation.x - 0.1).abs() < 1e-12);
        let t = c.update(&at(0.02), false);
        assert!((t.translation.x - 0.12).abs() < 1e-12);
    }
}
