//! Building the live session: on the simulated world, or on a lab file's
//! devices (a simulated lab's swapped into the world, a real lab's drivers
//! on the host clock), and the `Live` around it.

use std::collections::VecDeque;
use std::path::PathBuf;

use anyhow::{Result, bail};
use devices::lab::Lab;

use super::{InputKind, Live};
use crate::session::manual::ManualInput;
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask};
use crate::session::workflow::Workflow;
use crate::session::{Session, SessionConfig};

pub(super) fn build_session(
    setup: &SimSetup,
    input: InputKind,
    replay: Option<&PathBuf>,
    manual: Option<&ManualInput>,
    cameras: bool,
    paced: bool,
    lab: Option<&Lab>,
) -> Result<Session> {
    if let Some(lab) = lab.filter(|l| !l.needs_world()) {
        // A real lab: its drivers on the host clock; the world (kept for the
        // hand model) is never stepped.
        if input != InputKind::Scripted {
            bail!(
                "the real lab {} is driven by its glove and tracker: the {} input \
                 needs the simulated world",
                lab.path.display(),
                input.name()
            );
        }
        let config = SessionConfig {
            uncalibrated: setup.task.uncalibrated,
            ..SessionConfig::default()
        };
        return crate::session::lab::host_session(lab, &setup.hand, config);
    }
    let source = match (input, manual) {
        (InputKind::Manual, Some(m)) => InputSource::Manual(m.clone()),
        _ => InputSource::Scripted,
    };
    let cams = match (cameras, paced) {
        (false, _) => Cameras::None,
        (true, true) => Cameras::Threaded,
        (true, false) => Cameras::Synchronous,
    };
    if let Some(lab) = lab
        && matches!(input, InputKind::Manual | InputKind::Replay)
        && (matches!(lab.glove.backend, devices::lab::GloveBackend::Replay(_))
            || matches!(lab.tracker.backend, devices::lab::TrackerBackend::Replay(_)))
    {
        bail!(
            "the lab {} replays its glove or tracker: the {} input would be replaced by it",
            lab.path.display(),
            input.name()
        );
    }
    let mut devices = match lab {
        Some(lab) => crate::session::lab::sim_devices(lab, setup, &source, cams)?,
        None => setup.devices(&source, cams)?,
    };
    let mut recorded_scale = None;
    if input == InputKind::Replay {
        let path = replay.ok_or_else(|| anyhow::anyhow!("choose a recording to replay"))?;
        recorded_scale = crate::gui::replay_input::attach(&mut devices, path, &setup.sim)?;
    }
    let mut session = setup.session(devices, paced, SessionConfig::default())?;
    match input {
        // The scripted operator's hand, scaled as a glove's operator is.
        InputKind::Scripted if lab.is_none() => {
            setup.calibrate_operator(&mut session)?;
        }
        // The glove stream again, through the scale it was recorded with.
        InputKind::Replay => {
            if let Some(s) = recorded_scale {
                session.set_operator_scale(s)?;
            }
        }
        _ => {}
    }
    Ok(session)
}

/// The world of `task`, the manual input (when that is the input) and a
/// session on them.
pub(super) fn build_world(
    task: &SimTask,
    input: InputKind,
    replay: Option<&PathBuf>,
    cameras: bool,
    paced: bool,
    lab: Option<&Lab>,
) -> Result<(SimSetup, Option<ManualInput>, Session)> {
    if let Some(lab) = lab
        && task.hand != lab.hand
    {
        bail!(
            "the lab {} has the hand {}: a session on it cannot be on {}",
            lab.path.display(),
            lab.hand,
            task.hand
        );
    }
    let setup = SimSetup::build(task)?;
    let manual = (input == InputKind::Manual).then(|| setup.manual_input());
    let session = build_session(&setup, input, replay, manual.as_ref(), cameras, paced, lab)?;
    Ok((setup, manual, session))
}

impl Live {
    /// `paced`: follow the wall clock (the GUI) or run flat out (tests).
    pub fn new(
        task: SimTask,
        input: InputKind,
        replay: Option<PathBuf>,
        cameras: bool,
        out_dir: PathBuf,
        paced: bool,
    ) -> Result<Self> {
        Self::build(task, input, replay, cameras, out_dir, paced, None)
    }

    /// A live session on `lab`'s devices (its hand replaces `task`'s): a
    /// simulated lab's swapped into the world, a real lab's drivers on the
    /// host clock, teleoperated by the lab's glove and tracker and recorded
    /// unlabelled unless the operator labels it.
    pub fn on_lab(
        lab: Lab,
        task: SimTask,
        cameras: bool,
        out_dir: PathBuf,
        paced: bool,
    ) -> Result<Self> {
        let task = SimTask {
            hand: lab.hand.clone(),
            ..task
        };
        let mut live = Self::build(
            task,
            InputKind::Scripted,
            None,
            cameras,
            out_dir,
            paced,
            Some(lab),
        )?;
        if let Some(lab) = &live.lab {
            live.workflow.operator = format!("lab: {}", lab.name);
            if !lab.needs_world() {
                live.workflow.seed = None;
            }
        }
        Ok(live)
    }

    /// The lab this GUI runs on (`--lab`).
    pub fn lab(&self) -> Option<&Lab> {
        self.lab.as_ref()
    }

    /// On a real lab: no simulated world stands behind the session.
    pub(super) fn real_lab(&self) -> Option<&Lab> {
        self.lab.as_ref().filter(|l| !l.needs_world())
    }

    fn build(
        task: SimTask,
        input: InputKind,
        replay: Option<PathBuf>,
        cameras: bool,
        out_dir: PathBuf,
        paced: bool,
        lab: Option<Lab>,
    ) -> Result<Self> {
        let (setup, manual, session) =
            build_world(&task, input, replay.as_ref(), cameras, paced, lab.as_ref())?;
        let mut workflow = Workflow::new(
            &out_dir,
            &setup.hand_name,
            task.task.name(),
            task.object.name(),
            50,
        )?;
        workflow.seed = Some(task.seed);
        Ok(Self {
            setup,
            session,
            workflow,
            input,
            replay,
            manual,
            cameras,
            paced,
            paused: false,
            speed: 1.0,
            history: VecDeque::new(),
            messages: Vec::new(),
            finishing: Vec::new(),
            stopped: false,
            clutch_was: false,
            last_tap_ns: None,
            rollout: None,
            task_run: None,
            live_view: Default::default(),
            live_view_error: None,
            live_views: 0,
            lab,
            latent_fit: Default::default(),
        })
    }
}
