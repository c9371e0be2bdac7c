//! Headless subcommands.

pub mod calibrate;
pub mod dataset;
pub mod grasp_check;
pub mod hands;
pub mod keypoints_csv;
pub mod latent;
pub mod motion;
pub mod record;
pub mod retarget;
pub mod sim;
pub mod train_torque;
