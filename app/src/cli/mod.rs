//! Headless subcommands.

pub mod dataset;
pub mod hands;
pub mod keypoints_csv;
pub mod latent;
pub mod motion;
pub mod retarget;
pub mod sim;
