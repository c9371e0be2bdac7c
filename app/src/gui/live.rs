//! The live session behind the GUI: a [`Session`] on its own thread, paced
//! to the wall clock on the simulated world, or on a lab file's devices
//! (`--lab`: a simulated lab's swapped in on the world, a real lab's
//! drivers on the host clock). The GUI never calls a device:
//! it sends [`LiveCommand`]s over a channel (drained between ticks) and
//! draws the [`Snapshot`] the thread publishes after each tick (with
//! `try_lock`, so the loop never waits for the GUI).

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Context, Result, bail};
use devices::lab::Lab;
use recorder::Outcome;

use super::latent_fit::{FitCommand, LiveFit};
use super::rollout::{LiveRollout, RolloutCommand, RolloutSettings};
use super::task::{LiveTask, TaskCommand};
use crate::session::manual::ManualInput;
use crate::session::sim::{SimSetup, SimTask};
use crate::session::workflow::{RecCommand, RecState, Saved, Workflow, finish_recorder};
use crate::session::{Session, SessionCommand};

mod build;
mod snapshot;
pub use snapshot::{DeviceRow, FingerView, HistoryRow, RecordingView, Snapshot};

/// Which input drives the session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    Scripted,
    Manual,
    Replay,
    /// A trained policy rolled out on randomised scenes ([`super::rollout`]).
    Policy,
    /// A long-horizon task through the task machine ([`super::task`]).
    Task,
}

impl InputKind {
    pub const ALL: [InputKind; 5] = [
        InputKind::Scripted,
        InputKind::Manual,
        InputKind::Replay,
        InputKind::Policy,
        InputKind::Task,
    ];

    pub fn name(self) -> &'static str {
        match self {
            InputKind::Scripted => "scripted operator",
            InputKind::Manual => "manual (keys / sliders)",
            InputKind::Replay => "replayed recording",
            InputKind::Policy => "policy (checkpoint)",
            InputKind::Task => "task (long-horizon)",
        }
    }
}

/// What the GUI asks of the live session.
#[derive(Clone, Debug)]
pub enum LiveCommand {
    Session(SessionCommand),
    Record(RecCommand),
    /// Rebuild the world and session (hand, task, object, seed, input).
    Restart {
        task: Box<SimTask>,
        input: InputKind,
        /// The recording a replayed input plays.
        replay: Option<PathBuf>,
        cameras: bool,
    },
    /// Restart the scripted task from the beginning (same settings).
    Reset,
    Pause(bool),
    /// Pauses and runs one tick.
    StepOnce,
    /// Starts, stops or steers a policy rollout series.
    Rollout(RolloutCommand),
    /// Starts or stops a task series.
    Task(TaskCommand),
    /// Fits the latent to the operator ([`super::latent_fit`]).
    LatentFit(FitCommand),
    Speed(f64),
    SetQuota(usize),
    SetResetPeriod(f64),
    Stop,
}

/// The GUI's end of the live session.
#[derive(Debug)]
pub struct LiveHandle {
    tx: Sender<LiveCommand>,
    shared: Arc<Mutex<Snapshot>>,
    thread: Option<JoinHandle<()>>,
}

impl LiveHandle {
    /// Builds the world and the session, then starts the loop's thread.
    /// With `rollout`, the session starts as that policy series.
    pub fn start(
        task: SimTask,
        out_dir: PathBuf,
        cameras: bool,
        rollout: Option<RolloutSettings>,
        live_view: crate::cli::live_view::LiveViewArgs,
        lab: Option<Lab>,
    ) -> Result<Self> {
        let (tx, rx) = channel();
        let shared = Arc::new(Mutex::new(Snapshot::default()));
        let mut live = match lab {
            Some(lab) => Live::on_lab(lab, task, cameras, out_dir, true)?,
            None => Live::new(task, InputKind::Scripted, None, cameras, out_dir, true)?,
        };
        live.set_live_view(live_view);
        if let Some(r) = rollout {
            live.start_rollout(r, None)
                .context("starting the policy rollout")?;
        }
        live.publish_into(&shared, true);
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name("session".into())
            .spawn(move || live.run(rx, s))?;
        Ok(Self {
            tx,
            shared,
            thread: Some(thread),
        })
    }

    pub fn send(&self, command: LiveCommand) {
        let _ = self.tx.send(command);
    }

    /// A copy of the newest snapshot.
    pub fn snapshot_into(&self, out: &mut Snapshot) {
        let g = self
            .shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        out.clone_from(&g);
    }
}

impl Drop for LiveHandle {
    fn drop(&mut self) {
        let _ = self.tx.send(LiveCommand::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The session thread's state.
pub struct Live {
    setup: SimSetup,
    session: Session,
    workflow: Workflow,
    input: InputKind,
    replay: Option<PathBuf>,
    manual: Option<ManualInput>,
    cameras: bool,
    paced: bool,
    paused: bool,
    speed: f64,
    history: VecDeque<HistoryRow>,
    messages: Vec<String>,
    finishing: Vec<std::thread::JoinHandle<Result<Saved>>>,
    stopped: bool,
    /// Clutch edges for the pedal's double tap (start / save recording).
    clutch_was: bool,
    last_tap_ns: Option<u64>,
    rollout: Option<LiveRollout>,
    task_run: Option<LiveTask>,
    /// `--rerun`: every session gets a live view; why the last one failed.
    live_view: crate::cli::live_view::LiveViewArgs,
    live_view_error: Option<String>,
    live_views: usize,
    /// `--lab`: the devices every session of this GUI runs on.
    lab: Option<Lab>,
    /// The operator's latent fit, and the latent it keeps.
    latent_fit: LiveFit,
}

/// Two clutch presses closer than this start a recording, or save the
/// running one unlabelled (a single foot switch's recording control).
pub const DOUBLE_TAP_NS: u64 = 400_000_000;

impl std::fmt::Debug for Live {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Live")
            .field("hand", &self.setup.hand_name)
            .finish()
    }
}

impl Live {
    /// Streams every session from now on to a rerun viewer (`--rerun`).
    pub fn set_live_view(&mut self, args: crate::cli::live_view::LiveViewArgs) {
        self.live_view = args;
        self.live_view_error = None;
    }

    /// A session without its live view (a new one) gets one; a viewer that
    /// is not there is said once, and not tried again.
    fn keep_live_view(&mut self) {
        if !self.live_view.enabled()
            || self.live_view_error.is_some()
            || self.session.has_live_view()
        {
            return;
        }
        let name = format!(
            "{} {} session {}",
            self.setup.hand_name,
            self.setup.task.object.name(),
            self.live_views
        );
        // No world truth on a real lab: no object in the view.
        let object = self
            .real_lab()
            .is_none()
            .then(|| self.setup.task.object.spec());
        let n = self.live_views;
        // Saved views: one file per session.
        match self
            .live_view
            .attach(&mut self.session, object.as_ref(), &name, n, usize::MAX)
        {
            Ok(()) => self.live_views += 1,
            Err(e) => {
                let why = format!("{e:#}");
                self.note(format!("rerun live view off: {why}"));
                self.live_view_error = Some(why);
            }
        }
    }

    pub fn session(&self) -> &Session {
        &self.session
    }

    /// The running policy rollout's counters, if there is one.
    pub fn rollout_stats(&self) -> Option<crate::policy::rollout::RolloutStats> {
        self.rollout.as_ref().map(LiveRollout::stats)
    }

    fn note(&mut self, message: String) {
        self.messages.push(message);
        if self.messages.len() > 6 {
            self.messages.remove(0);
        }
    }

    /// Applies one command (between ticks).
    pub fn handle(&mut self, command: LiveCommand) {
        let result: Result<()> = match command {
            LiveCommand::Session(c) => self.session.apply(&c),
            LiveCommand::Record(RecCommand::Save(outcome)) => {
                self.save(outcome).and_then(|()| self.next_episode())
            }
            LiveCommand::Record(RecCommand::Discard) => self
                .workflow
                .apply(&mut self.session, RecCommand::Discard)
                .and_then(|_| self.next_episode()),
            LiveCommand::Record(c) => self.workflow.apply(&mut self.session, c).map(|_| ()),
            LiveCommand::Restart {
                task,
                input,
                replay,
                cameras,
            } => self.restart(*task, input, replay, cameras),
            LiveCommand::Reset if self.rollout.is_some() => {
                let settings = self.rollout.as_ref().map(|r| r.settings().clone());
                settings.map_or(Ok(()), |s| self.start_rollout(s, None))
            }
            LiveCommand::Reset if self.task_run.is_some() => {
                let s = self.task_run.as_ref().map(|t| t.settings().clone());
                let hand = self.setup.task.hand.clone();
                s.map_or(Ok(()), |s| self.start_task(s, &hand, self.cameras))
            }
            LiveCommand::Reset => {
                let (task, input, replay, cameras) = (
                    self.setup.task.clone(),
                    self.input,
                    self.replay.clone(),
                    self.cameras,
                );
                self.restart(task, input, replay, cameras)
            }
            LiveCommand::Pause(p) => {
                self.paused = p;
                Ok(())
            }
            LiveCommand::StepOnce => {
                self.paused = true;
                self.step()
            }
            LiveCommand::Rollout(RolloutCommand::Start { settings, task }) => {
                self.start_rollout(settings, task.map(|t| *t))
            }
            LiveCommand::Task(TaskCommand::Start {
                settings,
                hand,
                cameras,
            }) => self.start_task(settings, &hand, cameras),
            LiveCommand::Task(c) => {
                if let Some(t) = &mut self.task_run {
                    t.apply(&c);
                }
                Ok(())
            }
            LiveCommand::Rollout(c) => {
                if let Some(r) = &mut self.rollout {
                    r.apply(&c);
                }
                Ok(())
            }
            LiveCommand::LatentFit(c) => {
                let rate = self.session.config().rate_hz;
                self.latent_fit.handle(&c, rate)
            }
            LiveCommand::Speed(s) => {
                self.speed = s.clamp(0.1, 4.0);
                Ok(())
            }
            LiveCommand::SetQuota(q) => {
                self.workflow.quota = q.max(1);
                self.workflow.recount()
            }
            LiveCommand::SetResetPeriod(s) => {
                self.workflow.reset_s = s.clamp(0.0, 60.0);
                Ok(())
            }
            LiveCommand::Stop => {
                self.stopped = true;
                Ok(())
            }
        };
        if let Err(e) = result {
            self.note(crate::cli::error_line(&e));
        }
    }

    /// Stop-and-save: the file is finished on a helper thread so the loop
    /// keeps its rate.
    fn save(&mut self, outcome: Outcome) -> Result<()> {
        let Some(recorder) = self.workflow.stop(&mut self.session)? else {
            anyhow::bail!("not recording");
        };
        if self.paced {
            self.finishing.push(std::thread::spawn(move || {
                finish_recorder(recorder, outcome)
            }));
        } else {
            let saved = finish_recorder(recorder, outcome)?;
            self.workflow.note_saved(saved);
        }
        Ok(())
    }

    /// With the scripted operator, the next episode is the same task with
    /// the next seed, from the start (after the reset period).
    fn next_episode(&mut self) -> Result<()> {
        // A real lab's operator goes on teleoperating on the same drivers.
        if self.input != InputKind::Scripted || self.real_lab().is_some() {
            return Ok(());
        }
        let task = SimTask {
            seed: self.setup.task.seed.checked_add(1).with_context(|| {
                format!("no seed after {}: choose a smaller first seed", u64::MAX)
            })?,
            ..self.setup.task.clone()
        };
        let (input, replay, cameras) = (self.input, self.replay.clone(), self.cameras);
        self.restart(task, input, replay, cameras)
    }

    fn collect_finished(&mut self) {
        let mut i = 0;
        while i < self.finishing.len() {
            if self.finishing[i].is_finished() {
                let h = self.finishing.remove(i);
                match h.join() {
                    Ok(Ok(saved)) => {
                        let msg =
                            format!("saved {} [{}]", saved.path.display(), saved.outcome.name());
                        self.workflow.note_saved(saved);
                        self.note(msg);
                    }
                    Ok(Err(e)) => self.note(crate::cli::error_line(&e)),
                    Err(_) => self.note("the episode writer panicked".into()),
                }
            } else {
                i += 1;
            }
        }
    }

    fn restart(
        &mut self,
        task: SimTask,
        input: InputKind,
        replay: Option<PathBuf>,
        cameras: bool,
    ) -> Result<()> {
        if self.session.is_recording() {
            anyhow::bail!("stop the recording before changing the hand, task or input");
        }
        if let Some(lab) = self.real_lab() {
            // Its drivers stay connected for the whole GUI session: a new
            // session would bind the bridges' ports and reach the hand again.
            bail!(
                "on the real lab {} the drivers stay connected: to change the hand, task or \
                 input, start `dexstudio --lab` again",
                lab.path.display()
            );
        }
        if input == InputKind::Policy {
            anyhow::bail!("a policy input starts from the rollout settings (choose a checkpoint)");
        }
        if input == InputKind::Task {
            anyhow::bail!("a task input starts from the task settings (\"start task\")");
        }
        let (setup, manual, session) = build::build_world(
            &task,
            input,
            replay.as_ref(),
            cameras,
            self.paced,
            self.lab.as_ref(),
        )?;
        self.adopt(setup, session, input)?;
        self.replay = replay;
        self.manual = manual;
        self.cameras = cameras;
        self.rollout = None;
        self.task_run = None;
        Ok(())
    }

    /// Starts a task series on `hand` (see [`super::task`]).
    pub fn start_task(
        &mut self,
        settings: super::task::TaskSettings,
        hand: &str,
        cameras: bool,
    ) -> Result<()> {
        if self.session.is_recording() {
            anyhow::bail!("stop the recording before starting a task");
        }
        if let Some(lab) = &self.lab {
            bail!(
                "tasks run on the simulated world, not on the lab {}: \
                 `dexstudio task run` (the GUI started with --lab drives teleoperation)",
                lab.path.display()
            );
        }
        let (series, setup, session) = LiveTask::start(settings, hand, self.paced, cameras)?;
        self.adopt(setup, session, InputKind::Task)?;
        self.replay = None;
        self.manual = None;
        self.cameras = cameras;
        self.rollout = None;
        self.task_run = Some(series);
        self.paused = false;
        Ok(())
    }

    /// A task episode that is over hands over to the next scene of its
    /// series; the last one pauses the session.
    fn advance_task(&mut self) -> Result<()> {
        let Some(t) = self.task_run.as_mut() else {
            return Ok(());
        };
        if !t.has_episode() {
            return Ok(());
        }
        if !t.after_step(&mut self.session)? {
            return Ok(());
        }
        let next = t.next(&mut self.session);
        let (ok, of) = t.tally();
        match next? {
            Some((setup, session)) => {
                self.setup = setup;
                self.session = session;
                self.history.clear();
            }
            None => {
                self.paused = true;
                self.note(format!("task series done: {ok}/{of} succeeded"));
            }
        }
        Ok(())
    }

    /// Starts a policy rollout series on the current hand and object.
    /// On `task`'s hand and object (None: the current ones).
    pub fn start_rollout(
        &mut self,
        settings: RolloutSettings,
        task: Option<SimTask>,
    ) -> Result<()> {
        if self.session.is_recording() {
            anyhow::bail!("stop the recording before starting a rollout");
        }
        if let Some(lab) = &self.lab {
            bail!(
                "the GUI rolls policies out on the simulated world, not on the lab {}: \
                 `dexstudio rollout --policy P --lab {}`",
                lab.path.display(),
                lab.path.display()
            );
        }
        let task = task.unwrap_or_else(|| self.setup.task.clone());
        let (series, setup, session) = LiveRollout::start(settings, &task, self.paced)?;
        self.adopt(setup, session, InputKind::Policy)?;
        self.replay = None;
        self.manual = None;
        self.cameras = true;
        self.rollout = Some(series);
        self.task_run = None;
        self.paused = false;
        Ok(())
    }

    /// Takes a new world and session (the recording workflow follows the
    /// hand, task and object).
    fn adopt(&mut self, setup: SimSetup, session: Session, input: InputKind) -> Result<()> {
        let task = &setup.task;
        let same = setup.hand_name == self.workflow.hand
            && task.task.name() == self.workflow.task
            && task.object.name() == self.workflow.object;
        if !same {
            let mut workflow = Workflow::new(
                &self.workflow.out_dir,
                &setup.hand_name,
                task.task.name(),
                task.object.name(),
                self.workflow.quota,
            )?;
            workflow.reset_s = self.workflow.reset_s;
            workflow.operator = std::mem::take(&mut self.workflow.operator);
            self.workflow = workflow;
        }
        // The new world starts at t = 0: the reset period starts again.
        self.workflow.state = if self.workflow.reset_s > 0.0 && same {
            RecState::Resetting {
                until_ns: (self.workflow.reset_s * 1e9) as u64,
            }
        } else {
            RecState::Idle
        };
        self.workflow.seed = self.real_lab().is_none().then_some(task.seed);
        self.setup = setup;
        self.session = session;
        self.input = input;
        self.history.clear();
        Ok(())
    }

    /// A rollout whose time is up hands over to the next scene of its
    /// series; the last one pauses the session.
    fn advance_rollout(&mut self) -> Result<()> {
        let Some(r) = self.rollout.as_mut() else {
            return Ok(());
        };
        if r.finished() || !r.after_step(&self.setup, &self.session) {
            return Ok(());
        }
        match r.next(&self.setup, &self.session, self.paced)? {
            Some((setup, session)) => {
                self.setup = setup;
                self.session = session;
                self.history.clear();
            }
            None => {
                let v = r.view(&self.session);
                self.paused = true;
                self.note(format!(
                    "rollout series done: {}/{} succeeded",
                    v.successes(),
                    v.episodes
                ));
            }
        }
        Ok(())
    }

    /// One loop iteration: a tick and its history row.
    pub fn step(&mut self) -> Result<()> {
        self.keep_live_view();
        self.latent_fit.apply(&mut self.session, self.input)?;
        self.session.step()?;
        self.latent_fit.after_step(&self.session);
        self.stop_on_recording_fault();
        self.advance_rollout()?;
        self.advance_task()?;
        let s = &self.session;
        let out = s.output();
        let cap = (s.config().rate_hz * 10.0).round() as usize;
        let mut row = if self.history.len() >= cap.max(2) {
            self.history.pop_front().unwrap_or_default()
        } else {
            HistoryRow::default()
        };
        row.t_s = s.now_ns() as f64 * 1e-9;
        row.tau_nm.clone_from(&out.tau_nm);
        row.q_ref_rad.clone_from(&out.q_ref_rad);
        row.q_cmd_rad.clear();
        row.q_cmd_rad.extend_from_slice(s.q_cmd());
        row.force_n.clear();
        row.c.clear();
        row.rho.clear();
        row.lateral.clear();
        for f in &out.fingers {
            row.force_n.push(f.tip.force_n.norm());
            row.c.push(f.descriptors.c);
            row.rho.push(f.descriptors.rho);
            row.lateral.push(f.descriptors.lateral);
        }
        self.history.push_back(row);
        self.pedal_taps();
        Ok(())
    }

    /// The operator's latent fit (tests set its training and its model).
    #[cfg(test)]
    pub(crate) fn latent_fit_mut(&mut self) -> &mut LiveFit {
        &mut self.latent_fit
    }

    /// A finished latent fit: what it kept is told.
    pub fn poll_latent_fit(&mut self) {
        if let Some(m) = self.latent_fit.poll(&self.workflow.out_dir) {
            self.note(m);
        }
    }

    /// A writer that stopped (a full disk) ends its episode at once: the
    /// operator is told, and the file keeps what was flushed before.
    fn stop_on_recording_fault(&mut self) {
        let Some(fault) = self.session.recording_fault() else {
            return;
        };
        if !matches!(self.workflow.state, RecState::Recording { .. }) {
            return;
        }
        let message = match self.session.recording_path() {
            Some(p) => format!(
                "recording stopped: {fault}; {} keeps what was flushed before \
                 (free space, then `dexstudio repair` it)",
                p.display()
            ),
            None => format!("recording stopped: {fault}"),
        };
        if let Ok(Some(recorder)) = self.workflow.stop(&mut self.session) {
            // Its writer has stopped; collecting the thread stays off the loop.
            drop(std::thread::spawn(move || {
                drop(recorder.finish(Outcome::Unlabelled, None));
            }));
        }
        self.note(message);
    }

    /// A double tap of the clutch (pedal or Space) toggles recording.
    fn pedal_taps(&mut self) {
        let clutch = self.session.safety().clutch;
        let now = self.session.now_ns();
        if clutch && !self.clutch_was {
            match self.last_tap_ns {
                Some(t) if now.saturating_sub(t) <= DOUBLE_TAP_NS => {
                    self.last_tap_ns = None;
                    let c = if self.session.is_recording() {
                        RecCommand::Save(Outcome::Unlabelled)
                    } else {
                        RecCommand::Start
                    };
                    self.handle(LiveCommand::Record(c));
                }
                _ => self.last_tap_ns = Some(now),
            }
        }
        self.clutch_was = clutch;
    }

    fn run(mut self, rx: Receiver<LiveCommand>, shared: Arc<Mutex<Snapshot>>) {
        let mut last_full = std::time::Instant::now();
        while !self.stopped {
            loop {
                match rx.try_recv() {
                    Ok(c) => self.handle(c),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return,
                }
            }
            self.collect_finished();
            self.poll_latent_fit();
            if self.paused {
                std::thread::sleep(std::time::Duration::from_millis(20));
            } else if let Err(e) = self.step() {
                self.note(crate::cli::error_line(&e));
                self.paused = true;
            }
            // Summaries (sorting the rings) a few times a second.
            let full = last_full.elapsed().as_millis() > 250;
            if full {
                last_full = std::time::Instant::now();
            }
            self.publish_into(&shared, full);
        }
        for h in self.finishing.drain(..) {
            let _ = h.join();
        }
        if let Some(r) = self.session.take_recording() {
            let _ = r.finish(Outcome::Unlabelled, None);
        }
    }
}
