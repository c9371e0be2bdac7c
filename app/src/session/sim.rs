//! The simulated world as a session's devices: a scripted task (hand, task,
//! object, seed), the operator's glove / tracker / pedal or manual input,
//! the hand, the arm, the wrist F/T and the cameras — all through the device
//! traits, exactly as real drivers would be wired.

use std::sync::Arc;

use anyhow::{Context, Result};
use devices::sim::{
    CameraConfig, GraspAim, ObjectKind, OperatorConfig, SceneSpec, ScriptedOperator, Sim,
    SimCamera, SimWorld, SyncSimCamera, TaskKind, WorldConfig,
};

use super::SessionDevices;
use super::manual::{ManualInput, ManualState};
use crate::hands::{HandSource, load};

/// An object by name, or an error listing the ten.
pub fn object_named(name: &str) -> Result<ObjectKind> {
    ObjectKind::from_name(name).with_context(|| {
        let names: Vec<_> = ObjectKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown object {name:?}; one of {}", names.join(", "))
    })
}

/// A simulated task.
#[derive(Clone, Debug, PartialEq)]
pub struct SimTask {
    /// A bundled hand name, or a URDF path (with an optional mapping).
    pub hand: String,
    pub mapping: Option<std::path::PathBuf>,
    pub task: TaskKind,
    pub object: ObjectKind,
    pub seed: u64,
    pub squeeze: f64,
    /// A hand with no calibration runs the compliant controller on a
    /// synthetic G_h (`--uncalibrated`) instead of position control.
    pub uncalibrated: bool,
    /// Where the object rests and the hand starts; `None`: the nominal
    /// scene of `object` ([`SceneSpec::nominal`]).
    pub scene: Option<SceneSpec>,
    /// Share of the grip the operator keeps while transporting (1 = as
    /// grasped; below 1 a weak grip the object can slip from).
    pub transport_grip: f64,
    /// The operator closes further on a grip too weak to carry the object
    /// (`OperatorConfig::watches_grip`); off: the script's grip, open loop.
    pub watches_grip: bool,
    /// The operator's grasp aim; `None`: the shipped one for the hand
    /// ([`devices::sim::operator::plan_grasp`]).
    pub aim: Option<GraspAim>,
}

impl Default for SimTask {
    fn default() -> Self {
        Self {
            hand: retarget::bundled::DEFAULT_HAND.to_owned(),
            mapping: None,
            task: TaskKind::PickPlace,
            object: ObjectKind::Mango,
            seed: 0,
            squeeze: 1.0,
            uncalibrated: false,
            scene: None,
            transport_grip: 1.0,
            watches_grip: true,
            aim: None,
        }
    }
}

impl SimTask {
    /// The hand's name in records: the bundled name or the URDF's stem.
    pub fn hand_name(&self) -> String {
        if retarget::bundled::find(&self.hand).is_some() {
            self.hand.clone()
        } else {
            std::path::Path::new(&self.hand)
                .file_stem()
                .map_or_else(|| self.hand.clone(), |s| s.to_string_lossy().into_owned())
        }
    }

    /// The task label of the dataset quota ("pick_place · mango").
    pub fn label(&self) -> String {
        format!("{} · {}", self.task.name(), self.object.name())
    }

    pub fn load_hand(&self) -> Result<retarget::Hand> {
        if retarget::bundled::find(&self.hand).is_some() {
            load(&HandSource::Bundled(&self.hand))
        } else if self.hand.ends_with(".urdf") {
            load(&HandSource::Urdf {
                urdf: std::path::Path::new(&self.hand),
                mapping: self.mapping.as_deref(),
            })
        } else {
            load(&HandSource::Bundled(&self.hand))
        }
    }

    /// The episode's scene: the one it carries, or the nominal one.
    pub fn scene(&self) -> SceneSpec {
        self.scene
            .clone()
            .unwrap_or_else(|| SceneSpec::nominal(self.object))
    }

    /// The scene as episode metadata.
    pub fn scene_meta(&self) -> recorder::SceneMeta {
        let s = self.scene();
        let p = s.start_root_in_world.translation.vector;
        recorder::SceneMeta {
            seed: s.seed,
            object_xy_m: s.object_xy_m,
            object_yaw_rad: s.object_yaw_rad,
            start_root_xyz_m: [p.x, p.y, p.z],
            start_yaw_rad: s.start_yaw_rad(),
        }
    }

    pub fn operator_config(&self) -> OperatorConfig {
        let mut config = OperatorConfig {
            task: self.task,
            object: self.object,
            squeeze: self.squeeze,
            seed: self.seed,
            transport_grip: self.transport_grip,
            watches_grip: self.watches_grip,
            ..OperatorConfig::default()
        };
        self.scene().apply_to(&mut config);
        config
    }
}

/// A built simulated world with its scripted operator.
#[derive(Clone, Debug)]
pub struct SimSetup {
    pub task: SimTask,
    pub hand_name: String,
    pub hand: retarget::Hand,
    pub sim: Sim,
    /// The task object's index in the world.
    pub object: usize,
    /// How long the operator's script runs, s.
    pub duration_s: f64,
    /// The grasp aim the operator uses.
    pub aim: GraspAim,
}

/// Where the session's glove, tracker and pedal come from.
#[derive(Clone, Debug)]
pub enum InputSource {
    /// The scripted operator.
    Scripted,
    /// Keys, mouse and sliders.
    Manual(ManualInput),
}

/// The template crop's side, px (docs/policy.md: `paper` resizes from it).
pub const TEMPLATE_SIZE_PX: u32 = 96;

/// Which cameras and how they run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cameras {
    None,
    /// Rendered on their own threads at wall speed (live).
    Threaded,
    /// Rendered on the loop's thread when due (headless: every frame).
    Synchronous,
}

impl SimSetup {
    /// Builds the world of a task; a scene off the table or out of the
    /// arm's reach is refused with the reason before anything runs.
    pub fn build(task: &SimTask) -> Result<Self> {
        let scene = task.scene();
        if scene.object != task.object {
            anyhow::bail!(
                "the scene is drawn for the {} but the task's object is the {}",
                scene.object.name(),
                task.object.name()
            );
        }
        scene.validate().context("refusing the episode's scene")?;
        let hand_name = task.hand_name();
        let hand = task.load_hand()?;
        let mut world = SimWorld::new(
            hand.clone(),
            WorldConfig {
                seed: task.seed,
                ..WorldConfig::default()
            },
        )
        .with_context(|| format!("building the simulated world for {hand_name}"))?;
        let config = task.operator_config();
        let object = world.add_object_turned(
            config.object,
            scene.object_xy_m[0],
            scene.object_xy_m[1],
            scene.object_yaw_rad,
        );
        let aim = match task.aim {
            Some(a) => a,
            None => devices::sim::operator::plan_grasp(&hand, config.object)
                .with_context(|| format!("the grasp aim of {hand_name}"))?,
        };
        let operator = ScriptedOperator::with_aim(&hand, config.clone(), aim)
            .with_context(|| format!("planning the scripted operator for {hand_name}"))?;
        world.teleport_arm(&config.start_root_in_world);
        let duration_s = operator.duration_s();
        let sim = Sim::new(world, Some(operator), Some(object));
        Ok(Self {
            task: task.clone(),
            hand_name,
            hand,
            sim,
            object,
            duration_s,
            aim,
        })
    }

    /// The devices of this world for a session.
    pub fn devices(&self, input: &InputSource, cameras: Cameras) -> Result<SessionDevices> {
        let sim = &self.sim;
        type Inputs = (
            Box<dyn devices::Glove>,
            Box<dyn devices::Tracker>,
            Option<Box<dyn devices::Pedal>>,
        );
        let (glove, tracker, pedal): Inputs = match input {
            InputSource::Scripted => (
                Box::new(sim.glove()),
                Box::new(sim.tracker()),
                Some(Box::new(sim.pedal())),
            ),
            InputSource::Manual(m) => {
                let s = sim.clone();
                let now: Arc<dyn Fn() -> u64 + Send + Sync> = Arc::new(move || s.time_ns());
                // A USB foot pedal when one is plugged in; the keyboard's
                // Space is the clutch either way.
                let pedal = devices::gamepad::GamepadPedal::open(Default::default())
                    .ok()
                    .map(|p| Box::new(p) as Box<dyn devices::Pedal>);
                (
                    Box::new(m.glove(now.clone())),
                    Box::new(m.tracker(now)),
                    pedal,
                )
            }
        };
        let mut cams: Vec<Box<dyn devices::RgbdCamera>> = Vec::new();
        let configs = [
            CameraConfig::scene(Some(self.object)),
            CameraConfig::wrist(),
        ];
        match cameras {
            Cameras::None => {}
            Cameras::Threaded => {
                for c in configs {
                    cams.push(Box::new(
                        SimCamera::start(sim, c).context("starting a simulated camera")?,
                    ));
                }
            }
            // One renderer, one submission for both cameras per frame.
            Cameras::Synchronous => cams.extend(
                SyncSimCamera::batch(sim, configs.into())
                    .context("creating the simulated cameras")?
                    .into_iter()
                    .map(|c| Box::new(c) as Box<dyn devices::RgbdCamera>),
            ),
        }
        // The object-template stream cropped from the scene camera (the
        // policy's third image stream), polled right after it.
        if !cams.is_empty() {
            let scene = cams.remove(0);
            let (scene, template) =
                devices::sim::with_template(scene, sim, self.object, TEMPLATE_SIZE_PX);
            cams.insert(0, Box::new(scene));
            cams.insert(1, Box::new(template));
        }
        let phase_sim = sim.clone();
        let torque_sim = sim.clone();
        let pose_sim = sim.clone();
        let object = self.object;
        Ok(SessionDevices {
            glove,
            tracker,
            pedal,
            hand: Box::new(sim.hand()),
            arm: Box::new(sim.arm()),
            wrist_ft: Some(Box::new(sim.wrist_ft())),
            cameras: cams,
            phase: matches!(input, InputSource::Scripted).then(|| {
                Box::new(move || {
                    phase_sim.with_shared(|s| {
                        let t = s.world.time_s();
                        s.operator.as_ref().map(|o| o.phase(t).name())
                    })
                }) as super::PhaseFn
            }),
            true_torque: Some(Box::new(move |out: &mut [f64]| {
                torque_sim.with_world(|w| out.copy_from_slice(w.true_torque_nm()));
            })),
            object_pose: Some(Box::new(move || {
                pose_sim.with_world(|w| w.object_pose(object))
            })),
        })
    }

    /// A session on this world with the scripted operator's retargeting
    /// settings, on its simulated clock (`paced` to the wall clock, or flat
    /// out).
    pub fn session(
        &self,
        devices: SessionDevices,
        paced: bool,
        config: super::SessionConfig,
    ) -> Result<super::Session> {
        let clock: Box<dyn super::Clock> = if paced {
            Box::new(super::SimClock::paced(self.sim.clone()))
        } else {
            Box::new(super::SimClock::fast(self.sim.clone()))
        };
        super::Session::new(
            self.hand.clone(),
            devices,
            clock,
            super::SessionConfig {
                retarget: devices::sim::operator::deterministic_retarget_config(),
                uncalibrated: config.uncalibrated || self.task.uncalibrated,
                // The operator's f_d for this object unless the run sets one.
                force_target_n: config.force_target_n.or(self.aim.force_target_n),
                ..config
            },
        )
    }

    /// Calibrates `session`'s operator scale from the scripted operator's
    /// open hand (an operator's hand of its own size scaled to the
    /// reference, as a glove's operator is at the start); no-op without a
    /// scripted operator. Returns the scale.
    pub fn calibrate_operator(&self, session: &mut super::Session) -> Result<Option<f64>> {
        let open = self
            .sim
            .with_shared(|s| s.operator.as_ref().map(|o| o.keypoints_for_grip(0.0)));
        open.map(|k| session.calibrate_operator(&k)).transpose()
    }

    /// Manual input starting where the scripted operator would start.
    pub fn manual_input(&self) -> ManualInput {
        ManualInput::new(ManualState::at(
            self.task.operator_config().start_root_in_world,
        ))
    }
}
