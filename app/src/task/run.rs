//! One task episode through the session: the scene drawn, the world built,
//! a session on it that holds everything still until the grounding has
//! answered ([`TaskEpisode::prepare`]); the answer turned into keypoints and
//! checked, every phase's primitive built and the machine set as the
//! session's source ([`TaskEpisode::grounded`]) — or, when the grounding
//! failed or its answer is refused, the task held with the reason; after
//! every step the person watches the world and the judge reads its truth
//! ([`TaskEpisode::after_step`]). The episode ends half a second after the
//! machine finishes (done or failed), when every phase's timeout has passed,
//! or a second after it was held. [`run_episode_with`] runs one flat out
//! (the CLI); the GUI steps the same episode on its paced loop.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context, Result};
use control::params::ControlParams;
use devices::RgbdFrame;
use devices::sim::handles::SimShared;
use devices::sim::{CameraConfig, PersonTaker, SimCamera, SyncSimCamera};
use nalgebra::Isometry3;

use super::build::{ReachPlan, build_phases, force_target_n, replan_reach};
use super::ground::{TaskGrounding, blank_scene_frame, render_scene_frame, task_keypoints};
pub use super::hold::HELD;
use super::hold::Holding;
use super::judge::{PhaseVerdict, TaskJudge};
use super::machine::{
    Machine, MachineState, REFITTED, Refit, START, SharedStatus, Transition, intern,
};
use super::policy::PolicyFactory;
pub use super::report::{TaskRun, TransitionReport};
use super::scene::{Keypoints, TaskScene, TaskWorld};
use super::spec::{PrimitiveKind, TaskSpec};
use crate::grounding::{Answer, GroundingError};
use crate::policy::rollout::RolloutSync;
use crate::session::sim::{Cameras, TEMPLATE_SIZE_PX};
use crate::session::{Session, SessionConfig, SessionDevices, SimClock};

/// Simulated time after the machine finishes before the verdict, s.
pub const SETTLE_S: f64 = 0.5;
/// Simulated time a held task is run (and recorded) still, s.
pub const HOLD_S: f64 = 1.0;
/// The MCAP metadata record holding what grounded the episode: `provider`,
/// `model`, `answer` (the [`Answer`] as JSON: the raw text as received and
/// the keypoints) or `error` (why the task held).
pub const GROUNDING_RECORD: &str = "dexstudio.grounding";

/// How to run one episode.
pub struct EpisodeConfig<'a> {
    pub scene_seed: u64,
    /// Seeds the world's noise and the operator's variation.
    pub seed: u64,
    /// The first reach-and-lift by a policy instead of the operator.
    pub policy: Option<PolicyFactory<'a>>,
    pub record: Option<&'a std::path::Path>,
    pub rate_hz: f64,
    /// Controller parameters instead of the hand family's (the session's
    /// compliant controller, the steady grasp and the handover).
    pub control: Option<ControlParams>,
    /// A simulated lab whose devices the episode runs with: without its
    /// wrist F/T or cameras when it has none (`task run --lab`; its hand is
    /// the caller's to pick).
    pub lab: Option<&'a devices::lab::Lab>,
}

impl EpisodeConfig<'_> {
    /// A scripted episode on scene `scene_seed` (which seeds the noise
    /// too): no policy, no recording, the family's controllers, the plain
    /// simulated world.
    pub fn scripted(scene_seed: u64, rate_hz: f64) -> Self {
        Self {
            scene_seed,
            seed: scene_seed,
            policy: None,
            record: None,
            rate_hz,
            control: None,
            lab: None,
        }
    }
}

impl std::fmt::Debug for EpisodeConfig<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeConfig")
            .field("scene_seed", &self.scene_seed)
            .field("seed", &self.seed)
            .field("policy", &self.policy.is_some())
            .field("record", &self.record)
            .field("control", &self.control.is_some())
            .field("lab", &self.lab.map(|l| l.path.display().to_string()))
            .finish()
    }
}

/// How an episode's session runs, besides [`EpisodeConfig`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SessionOptions {
    /// The scene and wrist cameras (a policy reach needs them; the GUI
    /// shows them).
    pub cameras: Cameras,
    /// Follow the wall clock (the GUI) or run flat out.
    pub paced: bool,
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            cameras: Cameras::None,
            paced: false,
        }
    }
}

/// The machine running, and what watches it.
struct Running {
    judge: TaskJudge,
    person: Option<PersonTaker>,
    status: SharedStatus,
    sync: Option<RolloutSync>,
    keypoints: Keypoints,
    end_ns: u64,
    finished_at: Option<u64>,
    max_beta: f64,
    refit: Refit,
    /// Per phase: its scripted reach, taken when the phase begins.
    reaches: Vec<Option<ReachPlan>>,
    /// The phases whose reach was planned again, and how far the part had
    /// moved, m.
    replanned: Vec<(String, f64)>,
}

enum Stage {
    /// Holding until the grounding answers.
    Waiting,
    /// Held for good: the grounding failed (the reason is `TaskEpisode::held`).
    Held {
        since_ns: u64,
    },
    Running(Box<Running>),
}

/// One episode of a task (see the module docs).
pub struct TaskEpisode {
    spec: TaskSpec,
    world: TaskWorld,
    scene_seed: u64,
    seed: u64,
    paced: bool,
    grounding: String,
    stage: Stage,
    answer: Option<Answer>,
    held: Option<String>,
    reach_by_policy: bool,
    start_ee: Option<Isometry3<f64>>,
    ee_travel_m: f64,
    max_grip_n: f64,
    objects: Vec<usize>,
    t0_ns: u64,
    started: Instant,
}

impl std::fmt::Debug for TaskEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskEpisode")
            .field("task", &self.spec.name)
            .field("scene_seed", &self.scene_seed)
            .field("held", &self.held)
            .finish()
    }
}

/// The scene and wrist cameras of a task world (the template cut around
/// `object`).
fn task_cameras(
    world: &TaskWorld,
    object: usize,
    cameras: Cameras,
) -> Result<Vec<Box<dyn devices::RgbdCamera>>> {
    let sim = &world.sim;
    let configs = [CameraConfig::scene(Some(object)), CameraConfig::wrist()];
    let mut cams: Vec<Box<dyn devices::RgbdCamera>> = Vec::new();
    match cameras {
        Cameras::None => return Ok(cams),
        Cameras::Threaded => {
            for c in configs {
                cams.push(Box::new(
                    SimCamera::start(sim, c).context("starting a simulated camera")?,
                ));
            }
        }
        Cameras::Synchronous => cams.extend(
            SyncSimCamera::batch(sim, configs.into())
                .context("creating the simulated cameras")?
                .into_iter()
                .map(|c| Box::new(c) as Box<dyn devices::RgbdCamera>),
        ),
    }
    let scene = cams.remove(0);
    let (scene, template) = devices::sim::with_template(scene, sim, object, TEMPLATE_SIZE_PX);
    cams.insert(0, Box::new(scene));
    cams.insert(1, Box::new(template));
    Ok(cams)
}

impl TaskEpisode {
    /// The world of `config.scene_seed` for `hand` and a session on it
    /// that holds still until [`Self::grounded`] (recording from the start
    /// when `config.record` names a file).
    pub fn prepare(
        spec: &TaskSpec,
        hand: &retarget::Hand,
        config: &EpisodeConfig<'_>,
        options: SessionOptions,
    ) -> Result<(Self, Session)> {
        let scene = TaskScene::draw(spec, config.scene_seed)?;
        let world = TaskWorld::build(hand, &scene, config.seed)?;
        let first = spec.phases.first().context("the task has no phases")?;
        let first_object = world
            .body(first.object.get_ref(), first.part)
            .with_context(|| format!("phase {}: no such body", first.name))?;
        let sim = world.sim.clone();
        let (torque_sim, pose_sim) = (sim.clone(), sim.clone());
        let cameras = if config.lab.is_none_or(|l| l.cameras.is_some()) {
            options.cameras
        } else {
            Cameras::None
        };
        let devices = SessionDevices {
            glove: Box::new(sim.glove()),
            tracker: Box::new(sim.tracker()),
            pedal: None,
            hand: Box::new(sim.hand()),
            arm: Box::new(sim.arm()),
            wrist_ft: config
                .lab
                .is_none_or(|l| l.wrist_ft.is_some())
                .then(|| Box::new(sim.wrist_ft()) as Box<dyn devices::WristFt>),
            cameras: task_cameras(&world, first_object, cameras)?,
            phase: None,
            true_torque: Some(Box::new(move |out: &mut [f64]| {
                torque_sim.with_world(|w| out.copy_from_slice(w.true_torque_nm()));
            })),
            object_pose: Some(
                Box::new(move || pose_sim.with_world(|w| w.object_pose(first_object)))
                    as crate::session::ObjectPoseFn,
            ),
        };
        let clock: Box<dyn crate::session::Clock> = if options.paced {
            Box::new(SimClock::paced(sim.clone()))
        } else {
            Box::new(SimClock::fast(sim.clone()))
        };
        let mut session = Session::new(
            hand.clone(),
            devices,
            clock,
            SessionConfig {
                rate_hz: config.rate_hz,
                retarget: devices::sim::operator::deterministic_retarget_config(),
                force_target_n: force_target_n(spec, hand)?,
                control: config.control,
                ..SessionConfig::default()
            },
        )?
        .with_source(Box::new(Holding::new(None)));
        if let Some(path) = config.record {
            let meta = recorder::EpisodeMeta {
                hand: hand.name.clone(),
                task: spec.name.clone(),
                object: spec
                    .objects
                    .first()
                    .map(|o| o.id.clone())
                    .unwrap_or_default(),
                operator: if config.policy.is_some() {
                    "task machine + policy"
                } else {
                    "task machine"
                }
                .into(),
                wall_start_unix_ns: recorder::meta::unix_now_ns(),
                software_version: env!("CARGO_PKG_VERSION").into(),
                seed: Some(config.seed),
                ..Default::default()
            };
            session.start_recording(path, meta)?;
        }
        let objects: Vec<usize> = world.bodies.values().flatten().copied().collect();
        let episode = Self {
            spec: spec.clone(),
            world,
            scene_seed: config.scene_seed,
            seed: config.seed,
            paced: options.paced,
            grounding: String::new(),
            stage: Stage::Waiting,
            answer: None,
            held: None,
            reach_by_policy: false,
            start_ee: None,
            ee_travel_m: 0.0,
            max_grip_n: 0.0,
            objects,
            t0_ns: session.now_ns(),
            started: Instant::now(),
        };
        Ok((episode, session))
    }

    /// The drawn scene's world (what the grounding looks at).
    pub fn world(&self) -> &TaskWorld {
        &self.world
    }

    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    pub fn scene_seed(&self) -> u64 {
        self.scene_seed
    }

    /// The answer the task runs on, once grounded.
    pub fn answer(&self) -> Option<&Answer> {
        self.answer.as_ref()
    }

    /// Why the task holds, if it does.
    pub fn held(&self) -> Option<&str> {
        self.held.as_deref()
    }

    /// Whether it still waits for the grounding.
    pub fn waiting(&self) -> bool {
        matches!(self.stage, Stage::Waiting)
    }

    /// The machine's status while it runs.
    pub fn status(&self) -> Option<SharedStatus> {
        match &self.stage {
            Stage::Running(r) => Some(r.status.clone()),
            _ => None,
        }
    }

    /// Session time the machine (or the hold) began, ns.
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// Takes the grounding's outcome from `provider`: the keypoints checked,
    /// every phase's primitive built, the machine set as `session`'s source.
    /// A failed grounding, a refused answer or phases that cannot be built
    /// from it hold the task with the reason; nothing moves.
    pub fn grounded(
        &mut self,
        session: &mut Session,
        provider: &str,
        grounded: Result<Answer, GroundingError>,
        config: &EpisodeConfig<'_>,
    ) -> Result<()> {
        self.grounding = provider.to_owned();
        self.t0_ns = session.now_ns();
        let checked = grounded.and_then(|a| {
            let k = task_keypoints(&self.spec, &a);
            self.answer = Some(a);
            k
        });
        let built = match checked {
            Ok(keypoints) => build_phases(&self.spec, &self.world, &keypoints, config)
                .map(|b| (b, keypoints))
                .map_err(|e| format!("{e:#}")),
            Err(e) => Err(format!("grounding ({provider}): {e}")),
        };
        match built {
            Ok((b, keypoints)) => {
                let machine = Machine::new(b.slots);
                let status = machine.status();
                let refit = machine.refit();
                let mut reaches = b.reaches;
                // The first phase's operator before the first tick.
                if let Some(plan) = reaches.first_mut().and_then(Option::take) {
                    session.calibrate_operator(&plan.open_hand)?;
                }
                session.set_source(Box::new(machine));
                self.reach_by_policy = config.policy.is_some()
                    && self
                        .spec
                        .phases
                        .iter()
                        .any(|p| p.primitive == PrimitiveKind::ReachLift);
                let max_s: f64 = self
                    .spec
                    .phases
                    .iter()
                    .map(|p| *p.timeout_s.get_ref())
                    .sum::<f64>()
                    + 2.0;
                self.stage = Stage::Running(Box::new(Running {
                    judge: TaskJudge::new(b.judges),
                    person: b.person,
                    status,
                    sync: b.sync,
                    keypoints,
                    end_ns: self.t0_ns + (max_s * 1e9) as u64,
                    finished_at: None,
                    max_beta: 0.0,
                    refit,
                    reaches,
                    replanned: Vec::new(),
                }));
            }
            Err(reason) => {
                session.set_source(Box::new(Holding::new(Some(intern(&reason)))));
                self.held = Some(reason);
                self.stage = Stage::Held {
                    since_ns: self.t0_ns,
                };
            }
        }
        Ok(())
    }

    /// After a session step: waits for a policy chunk in flight (flat-out
    /// runs), re-plans a later scripted reach whose phase has just begun
    /// (from the hand and the part where they are: [`replan_reach`]) and
    /// scales the session to its operator's hand (each reach's scripted
    /// operator is a hand of its own size), lets the person act, feeds the
    /// judge. True when the episode is over.
    pub fn after_step(&mut self, session: &mut Session) -> bool {
        let now = session.now_ns();
        if let Some(a) = session.arm_state() {
            let start = *self.start_ee.get_or_insert(a.ee_in_world);
            let d = (a.ee_in_world.translation.vector - start.translation.vector).norm();
            self.ee_travel_m = self.ee_travel_m.max(d);
        }
        let (objects, max_grip) = (&self.objects, &mut self.max_grip_n);
        match &mut self.stage {
            Stage::Waiting => false,
            Stage::Held { since_ns } => now >= *since_ns + (HOLD_S * 1e9) as u64,
            Stage::Running(r) => {
                if !self.paced
                    && let Some(s) = &r.sync
                {
                    s.wait_in_flight();
                }
                let (state, beta) = r
                    .status
                    .lock()
                    .map(|s| (s.state, s.beta))
                    .unwrap_or((MachineState::Idle, 0.0));
                r.max_beta = r.max_beta.max(beta);
                let active = match state {
                    MachineState::Running(i) => Some(i),
                    _ => None,
                };
                if let Some(i) = active {
                    Self::begin_reach(&self.spec, &self.world, r, i, session);
                }
                let (person, judge) = (&mut r.person, &mut r.judge);
                self.world.sim.with_shared(|s: &mut SimShared| {
                    if let Some(p) = person.as_mut() {
                        p.update(&mut s.world);
                    }
                    judge.observe(active, &s.world);
                    for &o in objects {
                        *max_grip = max_grip.max(s.world.grip_force_n(o));
                    }
                });
                if matches!(state, MachineState::Done | MachineState::Failed { .. }) {
                    let at = *r.finished_at.get_or_insert(now);
                    if now >= at + (SETTLE_S * 1e9) as u64 {
                        return true;
                    }
                }
                now >= r.end_ns
            }
        }
    }

    /// Drops what the machine handed back from a swap; when phase `i` has
    /// a scripted reach not yet begun, scales the session to its
    /// operator's hand and, for a later reach, hands the machine the reach
    /// planned again (a plan that fails keeps the grounded one).
    fn begin_reach(
        spec: &TaskSpec,
        world: &TaskWorld,
        r: &mut Running,
        i: usize,
        session: &mut Session,
    ) {
        let Ok(mut slot) = r.refit.lock() else {
            return;
        };
        if slot.as_ref().is_some_and(|(j, _)| *j == REFITTED) {
            *slot = None;
        }
        let Some(plan) = r.reaches.get_mut(i).and_then(Option::take) else {
            return;
        };
        // Each reach's scripted operator is a hand of its own size.
        let _ = session.calibrate_operator(&plan.open_hand);
        if !plan.replan {
            return;
        }
        let Some(arm) = session.arm_state() else {
            // No arm state yet: planned again at the next step.
            r.reaches[i] = Some(plan);
            return;
        };
        if let Ok(Some((reach, moved_m))) = replan_reach(world, &plan, arm.ee_in_world) {
            *slot = Some((i, Box::new(reach)));
            r.replanned.push((spec.phases[i].name.clone(), moved_m));
        }
    }

    /// The episode's report; the recording (if any) finished with the
    /// verdict and what grounded it.
    pub fn finish(self, session: &mut Session) -> Result<TaskRun> {
        let sim = self.world.sim.clone();
        let to_s = |t: u64| t.saturating_sub(self.t0_ns) as f64 * 1e-9;
        let mut replanned = Vec::new();
        let (phases, state, transitions, keypoints, max_beta) = match self.stage {
            Stage::Running(mut r) => {
                replanned = std::mem::take(&mut r.replanned);
                let phases = sim.with_world(|w| r.judge.finish(w));
                let (state, transitions) = r
                    .status
                    .lock()
                    .map(|s| (s.state, s.transitions.clone()))
                    .unwrap_or((MachineState::Idle, Vec::new()));
                (phases, Some(state), transitions, r.keypoints, r.max_beta)
            }
            Stage::Waiting | Stage::Held { .. } => {
                let reason = match &self.held {
                    Some(h) => format!("held: {h}"),
                    None => "stopped before the grounding answered".to_owned(),
                };
                let phases = self
                    .spec
                    .phases
                    .iter()
                    .map(|p| PhaseVerdict {
                        phase: p.name.clone(),
                        success: false,
                        reason: reason.clone(),
                        slip_m: 0.0,
                        measured: Default::default(),
                    })
                    .collect();
                let transitions = self
                    .held
                    .as_ref()
                    .map(|h| Transition {
                        t_ns: self.t0_ns,
                        from: START,
                        to: HELD,
                        primitive: "",
                        cause: intern(h),
                        beta: 0.0,
                    })
                    .into_iter()
                    .collect();
                (phases, None, transitions, Keypoints::new(), 0.0)
            }
        };
        let crushed = sim.with_world(|w| !w.crush_events().is_empty());
        let bodies_final_m = sim.with_world(|w| {
            let w: &devices::sim::SimWorld = w;
            self.world
                .bodies
                .iter()
                .flat_map(|(id, parts)| {
                    parts.iter().enumerate().filter_map(move |(k, &b)| {
                        let c = w.object_pose(b)?.translation.vector;
                        Some((format!("{id}#{k}"), [c.x, c.y, c.z]))
                    })
                })
                .collect()
        });
        let success =
            state == Some(MachineState::Done) && phases.iter().all(|p: &PhaseVerdict| p.success);
        let machine = match (state, &self.held) {
            (Some(MachineState::Done), _) => "done".to_owned(),
            (Some(MachineState::Failed { phase, cause }), _) => {
                format!("failed in {phase}: {cause}")
            }
            (Some(MachineState::Running(i)), _) => {
                format!("still in phase {} at the end", self.spec.phases[i].name)
            }
            (Some(MachineState::Idle), _) => "never started".to_owned(),
            (None, Some(h)) => format!("held: {h}"),
            (None, None) => "stopped before the grounding answered".to_owned(),
        };
        if let Some(r) = session.take_recording() {
            let mut m = BTreeMap::new();
            m.insert("provider".to_owned(), self.grounding.clone());
            if let Some(a) = &self.answer {
                if let Some(model) = &a.model {
                    m.insert("model".to_owned(), model.clone());
                }
                m.insert("answer".to_owned(), a.to_json()?);
            }
            if let Some(h) = &self.held {
                m.insert("error".to_owned(), h.clone());
            }
            r.write_metadata(GROUNDING_RECORD, m)
                .context("recording the grounding")?;
            let outcome = if success {
                recorder::Outcome::Success
            } else {
                recorder::Outcome::Failure
            };
            let reason = phases
                .iter()
                .map(|p| format!("{}: {}", p.phase, p.reason))
                .collect::<Vec<_>>()
                .join("; ");
            r.finish_judged(
                outcome,
                None,
                Some(recorder::VerdictMeta { success, reason }),
            )
            .context("finishing the recording")?;
        }
        Ok(TaskRun {
            scene_seed: self.scene_seed,
            success,
            phases,
            machine,
            transitions: transitions
                .iter()
                .map(|t| TransitionReport {
                    t_s: to_s(t.t_ns),
                    from: t.from.to_owned(),
                    to: t.to.to_owned(),
                    cause: t.cause.to_owned(),
                    beta: t.beta,
                })
                .collect(),
            keypoints: keypoints
                .iter()
                .map(|(k, v)| (k.clone(), [v.x, v.y, v.z]))
                .collect(),
            grounding: self.grounding,
            answer: self.answer,
            held: self.held,
            reach_by_policy: self.reach_by_policy,
            replanned,
            ee_travel_m: self.ee_travel_m,
            max_grip_n: self.max_grip_n,
            max_beta,
            crushed,
            bodies_final_m,
            simulated_s: to_s(session.now_ns()),
            wall_s: self.started.elapsed().as_secs_f64(),
        })
    }

    /// The seed of the world's noise and the operator's variation.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

/// The scene frame `provider` is handed: rendered when it looks at the
/// image (a failure to render is then a grounding failure: the task holds),
/// else blank.
pub fn frame_for(provider: &TaskGrounding, world: &TaskWorld) -> Result<RgbdFrame, GroundingError> {
    if provider.looks_at_the_image() {
        render_scene_frame(world).map_err(|e| GroundingError::Scene {
            reason: format!("rendering the scene camera: {e}"),
        })
    } else {
        Ok(blank_scene_frame())
    }
}

/// Runs one episode of `spec` for `hand`, grounded by world truth.
pub fn run_episode(
    spec: &TaskSpec,
    hand: &retarget::Hand,
    config: &EpisodeConfig<'_>,
) -> Result<TaskRun> {
    run_episode_with(
        spec,
        hand,
        config,
        &mut TaskGrounding::sim(),
        SessionOptions::default(),
    )
}

/// Runs one episode flat out, grounded by `provider` (called once, before
/// anything moves).
pub fn run_episode_with(
    spec: &TaskSpec,
    hand: &retarget::Hand,
    config: &EpisodeConfig<'_>,
    provider: &mut TaskGrounding,
    options: SessionOptions,
) -> Result<TaskRun> {
    let (mut episode, mut session) = TaskEpisode::prepare(spec, hand, config, options)?;
    let grounded = frame_for(provider, episode.world())
        .and_then(|frame| provider.ground(spec, episode.world(), &frame));
    episode.grounded(&mut session, provider.name(), grounded, config)?;
    loop {
        session.step()?;
        if episode.after_step(&mut session) {
            break;
        }
    }
    episode.finish(&mut session)
}
