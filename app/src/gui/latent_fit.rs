//! "Fit the latent to this operator" on the live session
//! ([`crate::operator_latent`]): the glove's frames collected after every
//! tick while the panel shows what to do, the autoencoder trained on a
//! helper thread (the loop keeps its rate), the comparison with the shipped
//! model and PCA on the operator's held-out motion, and the better model
//! kept: a fitted one is saved under the recording directory
//! (`latent/operator-UNIX.safetensors`) and drives every teleoperated
//! session from then on. Policy rollouts and tasks keep the shipped latent:
//! their checkpoints' ψ belong to it.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Context, Result};
use retarget::latent::LatentModel;
use retarget::latent_train::{EpochProgress, TrainConfig};

use super::live::InputKind;
use crate::operator_latent::{Collector, FitReport, default_config, fit};
use crate::session::Session;

/// What the panel asks of the fit.
#[derive(Clone, Debug, PartialEq)]
pub enum FitCommand {
    /// Collect this long, then fit.
    Start { seconds: f64 },
    /// Fit on what has been collected so far.
    FitNow,
    /// Drop the collection (or the result) and go back to the start.
    Cancel,
    /// Go back to the shipped latent.
    UseShipped,
}

/// What the panel shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum FitState {
    #[default]
    Idle,
    Collecting {
        elapsed_s: f64,
        target_s: f64,
        frames: usize,
        guidance: &'static str,
        can_fit: bool,
    },
    Training {
        frames: usize,
        epoch: usize,
        max_epochs: usize,
        validation_loss: f64,
    },
    Done {
        report: Box<FitReport>,
        saved: Option<PathBuf>,
    },
    Failed(String),
}

/// The fit's part of the snapshot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitView {
    pub state: FitState,
    /// The operator latent in use for teleoperation (its file), if any.
    pub kept: Option<PathBuf>,
    /// The session's latent id now.
    pub latent_id: String,
}

type Fitted = Result<(FitReport, Vec<u8>)>;

enum Stage {
    Idle,
    Collecting(Collector),
    Training {
        frames: usize,
        progress: Arc<Mutex<Option<EpochProgress>>>,
        thread: JoinHandle<Fitted>,
    },
    Done {
        report: Box<FitReport>,
        saved: Option<PathBuf>,
    },
    Failed(String),
}

/// See the module docs.
pub struct LiveFit {
    stage: Stage,
    config: TrainConfig,
    /// The operator's latent and its file.
    kept: Option<(LatentModel, PathBuf)>,
}

impl std::fmt::Debug for LiveFit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveFit")
            .field("kept", &self.kept.as_ref().map(|k| &k.1))
            .finish()
    }
}

impl Default for LiveFit {
    fn default() -> Self {
        Self::new(default_config())
    }
}

impl LiveFit {
    /// A fit that trains with `config`.
    pub fn new(config: TrainConfig) -> Self {
        Self {
            stage: Stage::Idle,
            config,
            kept: None,
        }
    }

    pub fn handle(&mut self, command: &FitCommand, rate_hz: f64) -> Result<()> {
        match command {
            FitCommand::Start { seconds } => {
                if matches!(self.stage, Stage::Training { .. }) {
                    anyhow::bail!("a latent is being trained: wait for it, or cancel");
                }
                if !(seconds.is_finite() && *seconds > 0.0) {
                    anyhow::bail!("the collection must last a positive time, not {seconds} s");
                }
                self.stage = Stage::Collecting(Collector::new(*seconds, rate_hz));
            }
            FitCommand::FitNow => {
                if let Stage::Collecting(c) = &self.stage {
                    if !c.can_fit() {
                        anyhow::bail!(
                            "{} frames in {:.0} s: move a little longer before fitting",
                            c.frames().len(),
                            c.elapsed_s()
                        );
                    }
                    self.train();
                }
            }
            // A training thread left behind finishes and is dropped.
            FitCommand::Cancel => self.stage = Stage::Idle,
            FitCommand::UseShipped => self.kept = None,
        }
        Ok(())
    }

    /// After a tick: the glove's frame into the collection; a collection
    /// whose time is up goes to training.
    pub fn after_step(&mut self, session: &Session) {
        if let Stage::Collecting(c) = &mut self.stage {
            c.push(session.now_ns(), session.glove_keypoints());
            if c.done() {
                self.train();
            }
        }
    }

    fn train(&mut self) {
        let Stage::Collecting(c) = std::mem::replace(&mut self.stage, Stage::Idle) else {
            return;
        };
        let frames = c.into_frames();
        let n = frames.len();
        let progress = Arc::new(Mutex::new(None));
        let p = progress.clone();
        let config = self.config.clone();
        let spawned = std::thread::Builder::new()
            .name("latent fit".into())
            .spawn(move || {
                let mut shipped = LatentModel::default_model()?;
                fit(&frames, &config, &mut shipped, &mut |e| {
                    if let Ok(mut g) = p.lock() {
                        *g = Some(e);
                    }
                })
            });
        self.stage = match spawned {
            Ok(thread) => Stage::Training {
                frames: n,
                progress,
                thread,
            },
            Err(e) => Stage::Failed(format!("starting the training thread: {e}")),
        };
    }

    /// Collects a finished training: the better model kept (a fitted one
    /// saved in `out_dir`). Returns what to tell the operator.
    pub fn poll(&mut self, out_dir: &Path) -> Option<String> {
        if !matches!(&self.stage, Stage::Training { thread, .. } if thread.is_finished()) {
            return None;
        }
        let Stage::Training { thread, .. } = std::mem::replace(&mut self.stage, Stage::Idle) else {
            return None;
        };
        let outcome = thread
            .join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("the training thread panicked")))
            .and_then(|(report, bytes)| {
                let saved = if report.keep_fitted {
                    let path = save(out_dir, &bytes)?;
                    let model = LatentModel::from_safetensors(&bytes, &path.display().to_string())?;
                    self.kept = Some((model, path.clone()));
                    Some(path)
                } else {
                    None
                };
                Ok((report, saved))
            });
        let (stage, message) = match outcome {
            Ok((report, saved)) => {
                let mut m = report.verdict();
                if let Some(p) = &saved {
                    m.push_str(&format!("; saved to {}", p.display()));
                }
                (
                    Stage::Done {
                        report: Box::new(report),
                        saved,
                    },
                    m,
                )
            }
            Err(e) => {
                let m = format!("fitting the latent: {e:#}");
                (Stage::Failed(m.clone()), m)
            }
        };
        self.stage = stage;
        Some(message)
    }

    /// Puts the operator's latent (or back the shipped one) into a
    /// teleoperated session that is not recording.
    pub fn apply(&self, session: &mut Session, input: InputKind) -> Result<()> {
        if !matches!(input, InputKind::Scripted | InputKind::Manual) || session.is_recording() {
            return Ok(());
        }
        match &self.kept {
            Some((model, _)) if session.latent_id() != model.id() => {
                session.set_latent(model.clone())
            }
            None if session.latent_id() != retarget::latent::shipped_latent_id() => {
                session.set_latent(LatentModel::default_model()?)
            }
            _ => Ok(()),
        }
    }

    /// Keeps `model` (saved at `path`) as the operator's latent.
    #[cfg(test)]
    pub(crate) fn keep(&mut self, model: LatentModel, path: PathBuf) {
        self.kept = Some((model, path));
    }

    pub fn view(&self, session: &Session) -> FitView {
        let state = match &self.stage {
            Stage::Idle => FitState::Idle,
            Stage::Collecting(c) => FitState::Collecting {
                elapsed_s: c.elapsed_s(),
                target_s: c.target_s(),
                frames: c.frames().len(),
                guidance: c.guidance(),
                can_fit: c.can_fit(),
            },
            Stage::Training {
                frames, progress, ..
            } => {
                let p = progress.lock().ok().and_then(|g| *g);
                FitState::Training {
                    frames: *frames,
                    epoch: p.map_or(0, |p| p.epoch),
                    max_epochs: p.map_or(self.config.max_epochs, |p| p.max_epochs),
                    validation_loss: p.map_or(f64::NAN, |p| p.validation_loss),
                }
            }
            Stage::Done { report, saved } => FitState::Done {
                report: report.clone(),
                saved: saved.clone(),
            },
            Stage::Failed(m) => FitState::Failed(m.clone()),
        };
        FitView {
            state,
            kept: self.kept.as_ref().map(|k| k.1.clone()),
            latent_id: session.latent_id().to_owned(),
        }
    }
}

/// Writes a fitted model as `out_dir/latent/operator-UNIX.safetensors`.
fn save(out_dir: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let dir = out_dir.join("latent");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let path = dir.join(format!("operator-{secs}.safetensors"));
    std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
