//! What one task episode did, as `dexstudio task run` prints it (the
//! table, `--json`) and the GUI's task panel lists it.

use serde::Serialize;

use super::judge::PhaseVerdict;
use crate::grounding::Answer;

/// A transition as reported.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransitionReport {
    pub t_s: f64,
    pub from: String,
    pub to: String,
    pub cause: String,
    pub beta: f64,
}

/// What one episode did.
#[derive(Clone, Debug, Serialize)]
pub struct TaskRun {
    pub scene_seed: u64,
    pub phases: Vec<PhaseVerdict>,
    /// Every phase succeeded by its rule and the machine reached its end.
    pub success: bool,
    /// How the machine ended: "done" or "failed in PHASE: CAUSE".
    pub machine: String,
    pub transitions: Vec<TransitionReport>,
    pub keypoints: Vec<(String, [f64; 3])>,
    /// The provider that grounded it (`sim`, `file`, `vlm`).
    pub grounding: String,
    /// The answer used (the raw text as received and the keypoints); also
    /// recorded with the episode ([`super::run::GROUNDING_RECORD`]). `None` when the
    /// grounding failed.
    pub answer: Option<Answer>,
    /// Why the task held without moving (the grounding failed, or its
    /// answer was refused).
    pub held: Option<String>,
    /// The first reach-and-lift was the policy's (`--policy`).
    pub reach_by_policy: bool,
    /// The later scripted reaches planned again when their phase began,
    /// and how far their part lay from where it was grounded, m.
    pub replanned: Vec<(String, f64)>,
    /// How far the end effector got from where it started, m (0 for a held
    /// task: nothing moved).
    pub ee_travel_m: f64,
    /// The largest grip force on any task body, N.
    pub max_grip_n: f64,
    pub max_beta: f64,
    pub crushed: bool,
    /// Where every task body's centre ended (`object#part`), m.
    pub bodies_final_m: Vec<(String, [f64; 3])>,
    pub simulated_s: f64,
    pub wall_s: f64,
}
