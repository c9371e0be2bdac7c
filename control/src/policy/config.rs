//! The policy's settings: the network's shape, the image sizes, masking and
//! training, as the `paper` and `cpu` presets or a TOML file, and the
//! variants of the paper's ablation table.

use serde::{Deserialize, Serialize};

use super::error::{PolicyError, Result};

/// Every setting of one policy. Serialised into the checkpoint, so a loaded
/// policy rebuilds exactly the network it was trained as.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Camera images are resized to this, then cropped.
    pub resize_h: usize,
    pub resize_w: usize,
    pub crop_h: usize,
    pub crop_w: usize,
    /// The part of the scene camera's image (both its streams) the network
    /// sees, as fractions of the frame: x0, y0, width, height. Applied
    /// before the resize, so a small network can afford the pixels where
    /// the object and the hand are. `[0, 0, 1, 1]` is the whole frame.
    #[serde(default = "whole_frame")]
    pub scene_roi: [f32; 4],
    /// The template crop's side after resizing.
    pub template_size: usize,
    /// Depth beyond this reads as the far end of the range, m.
    pub depth_max_m: f32,
    /// Backbone channels per stage and BasicBlocks per stage.
    pub widths: [usize; 4],
    pub blocks: [usize; 4],
    pub gn_groups: usize,
    /// SpatialSoftmax keypoints (tokens) per stream.
    pub keypoints: usize,
    pub d_model: usize,
    pub heads: usize,
    /// DiT blocks.
    pub depth: usize,
    /// Action chunk length H and the steps executed of each.
    pub horizon: usize,
    pub executed: usize,
    /// Consecutive action steps per action token.
    pub action_patch: usize,
    pub euler_steps: usize,
    /// MARC's masking (0 and 0 is sDiT).
    pub patch_mask_p: f64,
    pub camera_mask_p: f64,
    /// Ablations: the fingertip force and descriptors, the fingertip
    /// positions read as zero.
    pub use_force: bool,
    pub use_tip_position: bool,
    pub batch: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub steps: usize,
    /// Checkpoint and validation every this many steps.
    pub checkpoint_every: usize,
}

/// [`PolicyConfig::scene_roi`] of the whole frame (checkpoints and files
/// written before the field existed).
pub fn whole_frame() -> [f32; 4] {
    [0.0, 0.0, 1.0, 1.0]
}

/// The variants of the paper's comparisons (Table 2, the ablation table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Marc,
    Sdit,
    NoForce,
    NoTipPosition,
    H48,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Marc => "marc",
            Variant::Sdit => "sdit",
            Variant::NoForce => "no-force",
            Variant::NoTipPosition => "no-tip-position",
            Variant::H48 => "h48",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        [
            Variant::Marc,
            Variant::Sdit,
            Variant::NoForce,
            Variant::NoTipPosition,
            Variant::H48,
        ]
        .into_iter()
        .find(|v| v.name() == name)
    }
}

impl PolicyConfig {
    /// Exactly the paper's values (App. S3) where it gives them; the DiT's
    /// width and depth, which it does not give, are ours (docs/policy.md).
    pub fn paper() -> Self {
        Self {
            resize_h: 240,
            resize_w: 320,
            crop_h: 216,
            crop_w: 288,
            scene_roi: whole_frame(),
            template_size: 96,
            depth_max_m: 1.5,
            widths: [64, 128, 256, 512],
            blocks: [2, 2, 2, 2],
            gn_groups: 32,
            keypoints: 32,
            d_model: 256,
            heads: 8,
            depth: 6,
            horizon: 150,
            executed: 149,
            action_patch: 1,
            euler_steps: 16,
            patch_mask_p: 0.1,
            camera_mask_p: 0.05,
            use_force: true,
            use_tip_position: true,
            batch: 64,
            lr: 1.4e-4,
            weight_decay: 1e-4,
            steps: 60_000,
            checkpoint_every: 1_000,
        }
    }

    /// Scaled to train on 50 demonstrations on a 2-core laptop in about
    /// half an hour (every difference from `paper` is in docs/policy.md).
    pub fn cpu() -> Self {
        Self {
            resize_h: 48,
            resize_w: 48,
            crop_h: 44,
            crop_w: 44,
            // The table's middle (the object's ±6 cm box, the approach and the
            // lift): 128 × 128 of the 320 × 240 scene frame, so the object
            // spans ~5 px at 48 px instead of ~2.
            scene_roi: [0.275, 0.2333, 0.4, 0.5333],
            template_size: 24,
            widths: [16, 32, 64, 128],
            // Stages 3 and 4 left out: at 44 px they would leave the
            // SpatialSoftmax a 2 × 2 map; after stage 2 it reads 6 × 6.
            blocks: [2, 2, 0, 0],
            gn_groups: 8,
            keypoints: 8,
            d_model: 128,
            heads: 4,
            depth: 4,
            action_patch: 5,
            batch: 16,
            lr: 3e-4,
            steps: 2_000,
            checkpoint_every: 250,
            ..Self::paper()
        }
    }

    /// A network small enough to train in seconds (16 px images, d = 64,
    /// H = 8), for tests and examples; it learns nothing useful.
    pub fn tiny() -> Self {
        let mut c = Self::cpu();
        (c.resize_h, c.resize_w, c.crop_h, c.crop_w, c.template_size) = (20, 20, 16, 16, 16);
        c.widths = [4, 8, 8, 8];
        c.blocks = [1, 1, 1, 1];
        c.gn_groups = 2;
        c.keypoints = 2;
        c.d_model = 64;
        c.heads = 2;
        c.depth = 2;
        c.horizon = 8;
        c.executed = 7;
        c.action_patch = 2;
        c.batch = 8;
        c.lr = 2e-3;
        c.steps = 400;
        c
    }

    /// `paper`, `cpu` or a TOML file (all fields, as `to_toml` writes them).
    pub fn named_or_file(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "cpu" => Ok(Self::cpu()),
            path => {
                let text = std::fs::read_to_string(path).map_err(|source| PolicyError::Io {
                    path: path.into(),
                    source,
                })?;
                Self::from_toml(&text)
            }
        }
    }

    pub fn from_toml(text: &str) -> Result<Self> {
        let c: Self = toml::from_str(text).map_err(|e| PolicyError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The config a variant trains: masking off for sDiT, inputs off for
    /// the modality ablations, H = 48 (47 executed) for `h48`.
    pub fn with_variant(mut self, variant: Variant) -> Self {
        match variant {
            Variant::Marc => {}
            Variant::Sdit => {
                self.patch_mask_p = 0.0;
                self.camera_mask_p = 0.0;
            }
            Variant::NoForce => self.use_force = false,
            Variant::NoTipPosition => self.use_tip_position = false,
            Variant::H48 => {
                self.horizon = 48;
                self.executed = 47;
                if 48 % self.action_patch != 0 {
                    self.action_patch = 1;
                }
            }
        }
        self
    }

    /// Action tokens per chunk.
    pub fn action_tokens(&self) -> usize {
        self.horizon / self.action_patch.max(1)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(PolicyError::Config(m));
        if self.crop_h > self.resize_h
            || self.crop_w > self.resize_w
            || self.crop_h < 8
            || self.crop_w < 8
        {
            return bad(format!(
                "crop {}×{} must fit inside resize {}×{} and be at least 8×8",
                self.crop_h, self.crop_w, self.resize_h, self.resize_w
            ));
        }
        let [x0, y0, w, h] = self.scene_roi;
        if !(self.scene_roi.iter().all(|v| v.is_finite())
            && x0 >= 0.0
            && y0 >= 0.0
            && w > 0.0
            && h > 0.0
            && x0 + w <= 1.0 + 1e-6
            && y0 + h <= 1.0 + 1e-6)
        {
            return bad(format!(
                "scene_roi {:?} must be x0, y0, width, height inside the frame (fractions 0–1)",
                self.scene_roi
            ));
        }
        if self.template_size < 8 {
            return bad(format!(
                "template_size {} must be at least 8",
                self.template_size
            ));
        }
        // A stage with no blocks is left out (the SpatialSoftmax then reads
        // the last stage that has blocks).
        if self.widths.contains(&0) || self.blocks.iter().all(|b| *b == 0) || self.gn_groups == 0 {
            return bad(
                "widths and gn_groups must be positive, and some stage must have blocks".into(),
            );
        }
        for w in self.widths {
            if w % self.gn_groups.min(w) != 0 {
                return bad(format!(
                    "width {w} is not divisible by its {} GroupNorm groups",
                    self.gn_groups.min(w)
                ));
            }
        }
        if self.keypoints == 0
            || self.d_model == 0
            || self.heads == 0
            || !self.d_model.is_multiple_of(self.heads)
        {
            return bad(format!(
                "keypoints {} and d_model {} must be positive, d_model divisible by heads {}",
                self.keypoints, self.d_model, self.heads
            ));
        }
        if self.depth == 0 {
            return bad("depth (DiT blocks) must be positive".into());
        }
        if self.action_patch == 0
            || self.horizon == 0
            || !self.horizon.is_multiple_of(self.action_patch)
        {
            return bad(format!(
                "horizon {} must be a positive multiple of action_patch {}",
                self.horizon, self.action_patch
            ));
        }
        if self.executed == 0 || self.executed > self.horizon {
            return bad(format!(
                "executed {} must be in 1..={}",
                self.executed, self.horizon
            ));
        }
        if self.euler_steps == 0 {
            return bad("euler_steps must be positive".into());
        }
        for (name, p) in [
            ("patch_mask_p", self.patch_mask_p),
            ("camera_mask_p", self.camera_mask_p),
        ] {
            if !(0.0..1.0).contains(&p) {
                return bad(format!("{name} {p} must be in [0, 1)"));
            }
        }
        if !(self.depth_max_m.is_finite() && self.depth_max_m > 0.0) {
            return bad(format!("depth_max_m {} must be positive", self.depth_max_m));
        }
        if self.batch == 0 || self.steps == 0 || self.checkpoint_every == 0 {
            return bad("batch, steps and checkpoint_every must be positive".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.weight_decay >= 0.0) {
            return bad(format!(
                "lr {} must be positive, weight_decay {} not negative",
                self.lr, self.weight_decay
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_round_trip_through_toml() {
        for c in [PolicyConfig::paper(), PolicyConfig::cpu()] {
            c.validate().unwrap();
            assert_eq!(PolicyConfig::from_toml(&c.to_toml()).unwrap(), c);
        }
        assert_eq!(PolicyConfig::cpu().action_tokens(), 30);
    }

    #[test]
    fn variants_change_what_the_paper_says() {
        let sdit = PolicyConfig::paper().with_variant(Variant::Sdit);
        assert_eq!((sdit.patch_mask_p, sdit.camera_mask_p), (0.0, 0.0));
        let h48 = PolicyConfig::cpu().with_variant(Variant::H48);
        assert_eq!((h48.horizon, h48.executed), (48, 47));
        h48.validate().unwrap();
        assert!(!PolicyConfig::cpu().with_variant(Variant::NoForce).use_force);
        assert_eq!(
            Variant::from_name("no-tip-position"),
            Some(Variant::NoTipPosition)
        );
    }

    #[test]
    fn a_bad_file_says_what_is_wrong() {
        let mut c = PolicyConfig::cpu();
        c.horizon = 151;
        let e = PolicyConfig::from_toml(&c.to_toml())
            .unwrap_err()
            .to_string();
        assert!(e.contains("multiple of action_patch"), "{e}");
        assert!(PolicyConfig::from_toml("horizon = 3").is_err());
    }
}
