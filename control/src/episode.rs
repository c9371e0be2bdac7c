//! A headless teleoperation episode on the simulated world: the scripted
//! operator's glove → retargeting → controller → simulated hand, its tracker
//! (through the clutch) → arm, all on one thread at a fixed control rate with
//! the world stepping at 1 kHz in between. The app's session loop adds the
//! latent, G_h, recording and the GUI; this is what tests, benchmarks and
//! `dexstudio sim` run.

use crate::params::ControlParams;
use crate::tick::TickOutput;
use crate::tick::{ContactTick, synthetic_predictor};
use devices::sim::{
    ObjectKind, OperatorConfig, OperatorSample, Phase, ScriptedOperator, SimWorld, WorldConfig,
};
use devices::{ClutchRelay, DeviceError};
use nalgebra::Vector3;
use retarget::solver::Retargeter;

/// How the hand command is made from q_ref.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Controller {
    /// q_cmd = q_ref: what an operator without force feedback commands.
    Position,
    /// The compliant controller of Eqs. 4–5 on the true joint torque
    /// (an ideal calibration), force target f_d per fingertip.
    Compliant { force_target_n: f64 },
}

/// One recorded instant of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub t_s: f64,
    pub phase: Phase,
    pub object_in_world: Vector3<f64>,
    pub grip_force_n: f64,
    pub q_rad: Vec<f64>,
    /// The wrist F/T force (untared: hand weight included), world axes.
    pub wrist_force_in_world_n: Vector3<f64>,
    /// The true joint torque, N·m.
    pub tau_nm: Vec<f64>,
    /// The controller's torque targets and retreats (empty under position
    /// control).
    pub tau_des_nm: Vec<f64>,
    pub retreat_rad: Vec<f64>,
}

/// The outcome of a headless episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub frames: Vec<Frame>,
    pub crushed: bool,
    /// The hand link that crushed it, by name.
    pub crushed_by: Option<String>,
    pub realtime_factor: f64,
    /// Wall time of one 1 ms physics step: median, 99th percentile and
    /// worst (the worst includes the OS preempting the thread), µs.
    pub step_median_us: f64,
    pub step_p99_us: f64,
    pub step_max_us: f64,
}

impl Episode {
    /// Highest object z during a phase (NaN when the phase never ran).
    pub fn max_height_in(&self, phase: Phase) -> f64 {
        self.frames
            .iter()
            .filter(|f| f.phase == phase)
            .map(|f| f.object_in_world.z)
            .fold(f64::NAN, f64::max)
    }

    /// Object z at the last frame of a phase.
    pub fn last_height_in(&self, phase: Phase) -> f64 {
        self.frames
            .iter()
            .rev()
            .find(|f| f.phase == phase)
            .map_or(f64::NAN, |f| f.object_in_world.z)
    }
}

/// What can stop an episode.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error(transparent)]
    Control(#[from] crate::Error),
    #[error(transparent)]
    Hand(#[from] retarget::Error),
    #[error("no bundled hand named {0}")]
    UnknownHand(String),
}

/// Runs one scripted episode at `control_hz` with the world at 1 kHz.
pub fn run_episode(
    hand_name: &str,
    operator: OperatorConfig,
    controller: Controller,
    control_hz: f64,
    world_config: WorldConfig,
) -> Result<Episode, EpisodeError> {
    run_episode_observed(
        hand_name,
        operator,
        controller,
        control_hz,
        world_config,
        &mut |_| {},
    )
}

/// What one control tick of an episode saw and did, handed to an observer
/// (the recorder) after the world has stepped.
#[derive(Debug)]
pub struct TickView<'a> {
    /// World time at the end of the tick, ns.
    pub t_ns: u64,
    /// World time when the glove and tracker were sampled, ns.
    pub sampled_ns: u64,
    pub operator: &'a OperatorSample,
    /// The retargeter accepted the glove frame.
    pub glove_valid: bool,
    pub q_ref_rad: &'a [f64],
    /// The command the hand applied.
    pub q_cmd_rad: &'a [f64],
    /// The compliant tick's output (None under position control).
    pub tick: Option<&'a TickOutput>,
    pub world: &'a SimWorld,
    /// Index of the task object in the world.
    pub object: usize,
}

/// [`run_episode`], calling `on_tick` after every control tick.
pub fn run_episode_observed(
    hand_name: &str,
    operator: OperatorConfig,
    controller: Controller,
    control_hz: f64,
    world_config: WorldConfig,
    on_tick: &mut dyn FnMut(&TickView<'_>),
) -> Result<Episode, EpisodeError> {
    let bundled = retarget::bundled::find(hand_name)
        .ok_or_else(|| EpisodeError::UnknownHand(hand_name.to_string()))?;
    let hand = bundled.load()?;
    let mut world = SimWorld::new(hand.clone(), world_config)?;
    // Turned as the operator turns its grasp (a scene's yaw; a round
    // object's own turn does not change its shape).
    let obj = world.add_object_turned(
        operator.object,
        operator.object_xy_m[0],
        operator.object_xy_m[1],
        operator.object_yaw_rad,
    );
    let mut op = ScriptedOperator::new(&hand, operator)?;
    let mut retarget = Retargeter::new(
        hand.clone(),
        devices::sim::operator::deterministic_retarget_config(),
    )?;
    let mut params = ControlParams::for_family(hand.family)?;
    if let Controller::Compliant { force_target_n } = controller {
        params.compliant.force_target_n = force_target_n;
    }
    let predictor = synthetic_predictor(&hand, 0)?;
    let mut tick = ContactTick::new(hand.clone(), params, predictor)?;
    let mut relay = ClutchRelay::new();
    let dt = 1.0 / control_hz;
    let steps_per_tick = (dt / world.config().dt_s).round().max(1.0) as usize;
    let mut frames = Vec::new();
    let start = std::time::Instant::now();
    let end_s = op.duration_s() + 0.5;
    let mut q_ref = world.q_rad().to_vec();
    let mut person = false;
    let mut step_us: Vec<f64> = Vec::with_capacity((end_s * 1000.0) as usize + 16);
    while world.time_s() < end_s {
        if !person && let Some(pull) = op.person_pull(world.time_s(), obj) {
            world.start_person_pull(pull);
            person = true;
        }
        let sampled_ns = world.time_ns();
        let s = op.sample(world.time_s());
        let glove_valid = matches!(
            retarget.solve(&s.keypoints),
            retarget::solver::Outcome::Solved(_)
        );
        q_ref.copy_from_slice(retarget.q());
        let q = world.q_rad().to_vec();
        let q_cmd = match controller {
            Controller::Position => q_ref.clone(),
            Controller::Compliant { .. } => {
                let tau = world.true_torque_nm().to_vec();
                tick.step_with_torque(&q, &tau, &q_ref, dt)?.to_vec()
            }
        };
        let applied = world.command_hand(&q_cmd)?.to_vec();
        let target = relay.update(&s.wrist_in_tracker, s.clutch);
        world.command_arm(&target);
        for _ in 0..steps_per_tick {
            let t0 = std::time::Instant::now();
            world.step();
            step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        }
        let p = world
            .object_pose(obj)
            .map_or(Vector3::zeros(), |p| p.translation.vector);
        on_tick(&TickView {
            t_ns: world.time_ns(),
            sampled_ns,
            operator: &s,
            glove_valid,
            q_ref_rad: &q_ref,
            q_cmd_rad: &applied,
            tick: (controller != Controller::Position).then(|| tick.output()),
            world: &world,
            object: obj,
        });
        frames.push(Frame {
            t_s: world.time_s(),
            phase: s.phase,
            object_in_world: p,
            grip_force_n: world.grip_force_n(obj),
            q_rad: world.q_rad().to_vec(),
            wrist_force_in_world_n: world.root_in_world().rotation
                * world.wrist_wrench_raw().force_n,
            tau_nm: world.true_torque_nm().to_vec(),
            tau_des_nm: if controller == Controller::Position {
                Vec::new()
            } else {
                tick.output().tau_des_nm.clone()
            },
            retreat_rad: if controller == Controller::Position {
                Vec::new()
            } else {
                tick.output().retreat_rad.clone()
            },
        });
    }
    let wall = start.elapsed().as_secs_f64();
    step_us.sort_by(f64::total_cmp);
    Ok(Episode {
        frames,
        crushed: world.crush_events().iter().any(|c| c.object == obj),
        crushed_by: world
            .crush_events()
            .iter()
            .find(|c| c.object == obj)
            .map(|c| hand.model.links[c.link].name.clone()),
        realtime_factor: world.time_s() / wall.max(1e-9),
        step_median_us: step_us.get(step_us.len() / 2).copied().unwrap_or(0.0),
        step_p99_us: step_us
            .get(step_us.len() * 99 / 100)
            .copied()
            .unwrap_or(0.0),
        step_max_us: step_us.last().copied().unwrap_or(0.0),
    })
}

/// The default operator script for an object.
pub fn operator_for(object: ObjectKind, seed: u64, squeeze: f64) -> OperatorConfig {
    OperatorConfig {
        object,
        seed,
        squeeze,
        ..OperatorConfig::default()
    }
}
