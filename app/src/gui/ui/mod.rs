//! Panels: each draws from a read-only scene and returns [`UiCommand`]s.

pub mod hand_panel;
pub mod hand_view;

/// What a panel asks the app to do.
#[derive(Clone, Debug, PartialEq)]
pub enum UiCommand {
    SelectHand(String),
    SetJoint { dof: usize, angle_rad: f64 },
    Curl(f64),
    ResetPose,
}
