//! One scripted episode through the session: steps the session until the
//! operator's script ends (plus half a second to settle), watches the
//! world's truth after every step (the judge, the phases, the grip) and
//! gives the verdict. `dexstudio sim`, `record`, `demo-check`, the grasp
//! planner and the scenario tests all run their episodes through it.

use std::ops::ControlFlow;
use std::time::Instant;

use anyhow::Result;

use super::Session;
use super::judge::{Judge, Verdict};
use super::sim::SimSetup;

/// Simulated time after the script ends before the verdict, s.
pub const SETTLE_S: f64 = 0.5;

/// What one scripted episode did.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedRun {
    pub verdict: Verdict,
    /// Simulated time the episode ran, s.
    pub simulated_s: f64,
    pub wall_s: f64,
    /// Each phase and the time it began, s from the episode's start.
    pub phases: Vec<(&'static str, f64)>,
    /// The largest total normal force of the hand on the object, N.
    pub max_grip_n: f64,
    /// The hand link that crushed the object, by name.
    pub crushed_by: Option<String>,
    /// Whether the observer stopped it before the script ended.
    pub stopped_early: bool,
}

impl ScriptedRun {
    /// Simulated seconds per wall second.
    pub fn realtime_factor(&self) -> f64 {
        self.simulated_s / self.wall_s.max(1e-9)
    }
}

/// The hand link of the first crush event on the task's object, if any.
pub fn crushing_link(setup: &SimSetup) -> Option<String> {
    setup.sim.with_world(|w| {
        w.crush_events()
            .iter()
            .find(|c| c.object == setup.object)
            .and_then(|c| setup.hand.model.links.get(c.link))
            .map(|l| l.name.clone())
    })
}

/// How long the scripted episode of `setup` runs, s.
pub fn episode_s(setup: &SimSetup) -> f64 {
    setup.duration_s + SETTLE_S
}

/// Runs the scripted episode of `setup` on `session` (built on it), calling
/// `each` after every step with the session and the judge so far; `each`
/// returning `Break` ends the episode there.
pub fn run_scripted(
    setup: &SimSetup,
    session: &mut Session,
    mut each: impl FnMut(&Session, &Judge) -> ControlFlow<()>,
) -> Result<ScriptedRun> {
    setup.calibrate_operator(session)?;
    let mut judge = Judge::for_setup(setup);
    let t0 = session.now_ns();
    let end = t0 + (episode_s(setup) * 1e9) as u64;
    let started = Instant::now();
    let mut phases: Vec<(&'static str, f64)> = Vec::with_capacity(16);
    let mut max_grip_n = 0.0_f64;
    let mut stopped_early = false;
    let obj = setup.object;
    while session.now_ns() < end {
        session.step()?;
        setup.sim.with_shared(|s| {
            let t = s.world.time_s();
            let phase = s.operator.as_ref().map(|o| o.phase(t));
            let crushed = s.world.crush_events().iter().any(|c| c.object == obj);
            max_grip_n = max_grip_n.max(s.world.grip_force_n(obj));
            if let (Some(phase), Some(p)) = (phase, s.world.object_pose(obj)) {
                judge.observe(t, phase, p.translation.vector, crushed);
                if phases.last().is_none_or(|(name, _)| *name != phase.name()) {
                    phases.push((phase.name(), (s.world.time_ns() - t0) as f64 * 1e-9));
                }
            }
        });
        if each(session, &judge).is_break() {
            stopped_early = true;
            break;
        }
    }
    let crushed_by = crushing_link(setup);
    Ok(ScriptedRun {
        verdict: judge.verdict(),
        simulated_s: session.now_ns().saturating_sub(t0) as f64 * 1e-9,
        wall_s: started.elapsed().as_secs_f64(),
        phases,
        max_grip_n,
        crushed_by,
        stopped_early,
    })
}
