//! The recording workflow operators repeat ~50 times per hand: start,
//! stop-and-save (labelled success / failure, or unlabelled), discard and
//! redo, an optional reset period between episodes, and the quota per hand
//! and task counted from what is on disk.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use recorder::writer::FinishedEpisode;
use recorder::{EpisodeMeta, Outcome, Recorder};

use super::{EpisodeSink, Session};

/// Where the workflow is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecState {
    Idle,
    Recording {
        started_ns: u64,
    },
    /// Waiting `until_ns` (session time) before the next episode may start.
    Resetting {
        until_ns: u64,
    },
}

/// What the operator asks of the workflow (keys, pedal, buttons).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecCommand {
    Start,
    /// Stop and keep the episode with this label.
    Save(Outcome),
    /// Stop and delete it (redo).
    Discard,
}

/// One saved episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Saved {
    pub path: PathBuf,
    pub outcome: Outcome,
    pub messages: u64,
    pub dropped: u64,
}

/// The workflow for one hand and task into one directory.
#[derive(Debug)]
pub struct Workflow {
    pub out_dir: PathBuf,
    pub hand: String,
    pub task: String,
    pub object: String,
    pub operator: String,
    pub seed: Option<u64>,
    /// The scene of the next episode (simulated), into its metadata.
    pub scene: Option<recorder::SceneMeta>,
    pub quota: usize,
    /// Pause after each saved or discarded episode, s.
    pub reset_s: f64,
    pub state: RecState,
    /// Successful episodes of this hand and task in `out_dir` (incl. this
    /// session's).
    pub successes: usize,
    pub saved: Vec<Saved>,
    pub discarded: usize,
}

impl Workflow {
    /// A workflow into `out_dir` (created if missing); counts what is there.
    pub fn new(out_dir: &Path, hand: &str, task: &str, object: &str, quota: usize) -> Result<Self> {
        std::fs::create_dir_all(out_dir)
            .with_context(|| format!("creating the dataset directory {}", out_dir.display()))?;
        let mut w = Self {
            out_dir: out_dir.to_path_buf(),
            hand: hand.to_owned(),
            task: task.to_owned(),
            object: object.to_owned(),
            operator: "operator".into(),
            seed: None,
            scene: None,
            quota,
            reset_s: 0.0,
            state: RecState::Idle,
            successes: 0,
            saved: Vec::new(),
            discarded: 0,
        };
        w.recount()?;
        Ok(w)
    }

    /// Re-reads the quota from the directory.
    pub fn recount(&mut self) -> Result<()> {
        let catalog = recorder::catalog::Catalog::scan(&self.out_dir, |_, _| {})
            .with_context(|| format!("scanning {}", self.out_dir.display()))?;
        self.successes = catalog
            .quota(self.quota)
            .iter()
            .find(|r| r.hand == self.hand && r.task == self.task)
            .map_or(0, |r| r.success);
        Ok(())
    }

    /// "23 / 50 inspire · pick_place".
    pub fn quota_label(&self) -> String {
        format!(
            "{} / {} {} · {}",
            self.successes, self.quota, self.hand, self.task
        )
    }

    /// The next unused file name.
    pub fn next_path(&self) -> PathBuf {
        let stem = format!("{}_{}_{}", self.hand, self.task, self.object);
        (0..)
            .map(|i| self.out_dir.join(format!("{stem}_{i:04}.mcap")))
            .find(|p| !p.exists())
            .unwrap_or_else(|| self.out_dir.join(format!("{stem}.mcap")))
    }

    fn meta(&self) -> EpisodeMeta {
        EpisodeMeta {
            hand: self.hand.clone(),
            task: self.task.clone(),
            object: self.object.clone(),
            operator: self.operator.clone(),
            wall_start_unix_ns: recorder::meta::unix_now_ns(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            seed: self.seed,
            scene: self.scene.clone(),
            ..Default::default()
        }
    }

    /// Whether a reset period is still running at `now_ns`.
    pub fn resetting(&mut self, now_ns: u64) -> bool {
        if let RecState::Resetting { until_ns } = self.state {
            if now_ns < until_ns {
                return true;
            }
            self.state = RecState::Idle;
        }
        false
    }

    /// Applies a command. Finishing a recording waits for its writer:
    /// `finish` runs on the caller's thread, so a live GUI calls this from
    /// a helper thread via [`Workflow::stop`] + [`finish_recorder`].
    pub fn apply(&mut self, session: &mut Session, command: RecCommand) -> Result<Option<Saved>> {
        let now = session.now_ns();
        match command {
            RecCommand::Start => {
                let path = self.ready_path(now)?;
                session.start_recording(&path, self.meta())?;
                self.state = RecState::Recording { started_ns: now };
                Ok(None)
            }
            RecCommand::Save(outcome) => {
                let Some(recorder) = self.stop(session)? else {
                    bail!("not recording");
                };
                let saved = finish_recorder(recorder, outcome)?;
                self.note_saved(saved.clone());
                Ok(Some(saved))
            }
            RecCommand::Discard => {
                let Some(recorder) = self.stop(session)? else {
                    bail!("not recording");
                };
                recorder.discard().context("discarding the episode")?;
                self.discarded += 1;
                Ok(None)
            }
        }
    }

    /// Starts the next episode on the sink `open` makes for its path (a
    /// test's failing disk); returns the path.
    pub fn start_on<W: EpisodeSink + 'static>(
        &mut self,
        session: &mut Session,
        open: impl FnOnce(&Path) -> std::io::Result<W>,
    ) -> Result<PathBuf> {
        let now = session.now_ns();
        let path = self.ready_path(now)?;
        let sink = open(&path).with_context(|| format!("opening {}", path.display()))?;
        session.start_recording_on(sink, &path, self.meta())?;
        self.state = RecState::Recording { started_ns: now };
        Ok(path)
    }

    fn ready_path(&mut self, now_ns: u64) -> Result<PathBuf> {
        if self.resetting(now_ns) {
            bail!("resetting the scene: wait for the reset period to end");
        }
        if matches!(self.state, RecState::Recording { .. }) {
            bail!("already recording");
        }
        Ok(self.next_path())
    }

    /// Takes the recorder out of the session and starts the reset period.
    pub fn stop(&mut self, session: &mut Session) -> Result<Option<Recorder>> {
        if !matches!(self.state, RecState::Recording { .. }) {
            return Ok(None);
        }
        let now = session.now_ns();
        self.state = if self.reset_s > 0.0 {
            RecState::Resetting {
                until_ns: now + (self.reset_s * 1e9) as u64,
            }
        } else {
            RecState::Idle
        };
        Ok(session.take_recording())
    }

    /// Counts a finished episode.
    pub fn note_saved(&mut self, saved: Saved) {
        if saved.outcome == Outcome::Success {
            self.successes += 1;
        }
        self.saved.push(saved);
    }
}

/// Finishes a recorder (blocking until its file is complete).
pub fn finish_recorder(recorder: Recorder, outcome: Outcome) -> Result<Saved> {
    let path = recorder.path().to_path_buf();
    let done: FinishedEpisode = recorder
        .finish(outcome, None)
        .with_context(|| format!("finishing {}", path.display()))?;
    Ok(Saved {
        path: done.path,
        outcome,
        messages: done.messages,
        dropped: done.stats.dropped(),
    })
}
