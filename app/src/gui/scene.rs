//! What the GUI shows: a hand, its joint positions and the link poses they
//! give. Until the simulated world exists this is the whole scene.

use anyhow::Result;
use retarget::{Hand, LinkPoses};

use crate::hands::{HandSource, load};

#[derive(Debug)]
pub struct HandScene {
    pub hand_name: String,
    pub hand: Hand,
    /// Independent joint positions, always inside the limits.
    pub q: Vec<f64>,
    pub poses: LinkPoses,
}

impl HandScene {
    pub fn bundled(name: &str) -> Result<Self> {
        let hand = load(&HandSource::Bundled(name))?;
        Ok(Self::new(hand))
    }

    pub fn new(hand: Hand) -> Self {
        let q = hand.model.rest_configuration();
        let poses = LinkPoses::new(&hand.model);
        let mut scene = Self {
            hand_name: hand.name.clone(),
            hand,
            q,
            poses,
        };
        scene.update();
        scene
    }

    /// Clamps q into the limits and recomputes the link poses.
    pub fn update(&mut self) {
        self.hand.model.clamp_to_limits(&mut self.q);
        self.hand.model.forward_unchecked(&self.q, &mut self.poses);
    }

    /// Every dof at `fraction` of its range (0 open … 1 closed).
    pub fn set_curl(&mut self, fraction: f64) {
        for (v, d) in self.q.iter_mut().zip(&self.hand.model.dofs) {
            *v = d.lower + fraction.clamp(0.0, 1.0) * (d.upper - d.lower);
        }
        self.update();
    }
}
