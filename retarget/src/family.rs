//! Hand families: the make of servo and finger a hand is built from. A
//! family picks the effort proxy a hand reports, its controller defaults,
//! its motor groups and which torque calibrations transfer to it.

use serde::{Deserialize, Serialize};

/// The make of a hand, from its name (`inspire*`, `wuji*`) or its mapping
/// file's `family`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum HandFamily {
    /// Non-backdrivable servos; the effort proxy τ̃ is motor current (A):
    /// strongly dynamic and hysteretic.
    Wuji,
    /// Linear actuators with a force sensor; τ̃ is raw counts: nearly static.
    Inspire,
    /// Neither: simulated with Wuji's servos and controller defaults; no
    /// calibration of another hand transfers to it.
    Other,
}

impl HandFamily {
    /// The family a hand's name says (`inspire*` → Inspire, `wuji*` → Wuji,
    /// else Other).
    pub fn from_hand_name(name: &str) -> Self {
        if name.starts_with("inspire") {
            Self::Inspire
        } else if name.starts_with("wuji") {
            Self::Wuji
        } else {
            Self::Other
        }
    }

    /// The name as written in mapping files and episode metadata.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Wuji => "wuji",
            Self::Inspire => "inspire",
            Self::Other => "other",
        }
    }

    /// The unit of the effort proxy τ̃ the family's hands report.
    pub fn effort_unit(self) -> &'static str {
        match self {
            Self::Wuji | Self::Other => "A",
            Self::Inspire => "counts",
        }
    }
}

impl std::fmt::Display for HandFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_from_name() {
        assert_eq!(HandFamily::from_hand_name("wuji15"), HandFamily::Wuji);
        assert_eq!(HandFamily::from_hand_name("inspire"), HandFamily::Inspire);
        assert_eq!(HandFamily::from_hand_name("shadow"), HandFamily::Other);
    }

    /// A loaded hand carries its name; a mapping's `family` outlives a new
    /// name, a family from the name follows it.
    #[test]
    fn loaded_hands_carry_name_and_family() {
        let b = crate::bundled::find("inspire").expect("bundled");
        let hand = b.load().expect("load");
        assert_eq!(
            (hand.name.as_str(), hand.family),
            ("inspire", HandFamily::Inspire)
        );
        assert_eq!(hand.clone().with_name("shadow").family, HandFamily::Other);
        let mut mapping =
            crate::FingerMapping::from_toml_str(b.mapping, std::path::Path::new(b.mapping_path))
                .expect("mapping");
        mapping.family = Some(HandFamily::Wuji);
        let mapped = crate::Hand::new(
            b.model().expect("model"),
            Some(&mapping),
            b.mapping_path.as_ref(),
        )
        .expect("hand")
        .with_name("shadow");
        assert_eq!(
            (mapped.name.as_str(), mapped.family),
            ("shadow", HandFamily::Wuji)
        );
    }
}
