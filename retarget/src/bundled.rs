//! The project's own hand models, embedded from `assets/hands/` so that the
//! binary works from any directory.

use std::path::Path;

use crate::error::Result;
use crate::fingers::{FingerMapping, Hand};
use crate::model::HandModel;

/// A hand shipped with dexstudio.
#[derive(Clone, Copy, Debug)]
pub struct BundledHand {
    pub name: &'static str,
    pub description: &'static str,
    /// Path relative to the repository root, for display.
    pub urdf_path: &'static str,
    pub urdf: &'static str,
    pub mapping_path: &'static str,
    pub mapping: &'static str,
}

macro_rules! hand {
    ($name:literal, $desc:literal) => {
        BundledHand {
            name: $name,
            description: $desc,
            urdf_path: concat!("assets/hands/", $name, ".urdf"),
            urdf: include_str!(concat!("../../assets/hands/", $name, ".urdf")),
            mapping_path: concat!("assets/hands/", $name, ".toml"),
            mapping: include_str!(concat!("../../assets/hands/", $name, ".toml")),
        }
    };
}

/// Every bundled hand; the first is the default.
pub const HANDS: &[BundledHand] = &[
    hand!(
        "wuji",
        "5 fingers x 4 joints, human-sized, non-backdrivable"
    ),
    hand!("wuji12", "wuji with ring and pinky disabled"),
    hand!(
        "wuji15",
        "wuji with abduction locked at 0 (the unseen hand)"
    ),
    hand!(
        "inspire",
        "5 fingers, 12 joints, 6 actuators (mimic couplings)"
    ),
];

/// The hand the app opens with.
pub const DEFAULT_HAND: &str = "wuji";

pub fn find(name: &str) -> Option<&'static BundledHand> {
    HANDS.iter().find(|h| h.name == name)
}

impl BundledHand {
    pub fn model(&self) -> Result<HandModel> {
        HandModel::from_urdf_str(self.urdf, Path::new(self.urdf_path))
    }

    pub fn load(&self) -> Result<Hand> {
        let mapping_source = Path::new(self.mapping_path);
        let mapping = FingerMapping::from_toml_str(self.mapping, mapping_source)?;
        Ok(Hand::new(self.model()?, Some(&mapping), mapping_source)?.with_name(self.name))
    }
}
