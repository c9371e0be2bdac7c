//! `dexstudio record`: collects N demonstrations headless with the scripted
//! operator through the full session loop (glove → E → D → R_h → G_h →
//! controller → hand, tracker → clutch → arm, cameras, recorder), labels
//! each by what the physics shows, and prints where the files are.
//!
//! What can go wrong costs this much, and `record` says so and exits
//! non-zero, after listing the episodes it saved:
//! - a write error (a full disk) is seen within a few steps of simulated time
//!   (`session::RECORDER_LAG_STEPS`):
//!   that episode stops, its file keeps the chunks flushed before the error
//!   (≤ 1 s lost; `dexstudio repair` makes it whole) and no other starts;
//! - the first SIGINT / SIGTERM finishes the episode in progress, complete
//!   and labelled interrupted (unlabelled, with a note), and exits 130 /
//!   143; a second exits at once (the file then needs `repair`);
//! - a headless run waits for the recorder, so it drops nothing; a drop
//!   all the same (a writer stuck for seconds) fails the run.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use devices::sim::SceneSpec;
use indicatif::{ProgressBar, ProgressStyle};
use recorder::{Annotations, Outcome};
use serde::Serialize;

use crate::cli::sim::Task;
use crate::cli::{Failure, seed_range};
use crate::session::scripted::{episode_s, run_scripted};
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask, object_named};
use crate::session::workflow::{RecCommand, Saved, Workflow};
use crate::session::{EpisodeSink, Session, SessionConfig, TorqueSource};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CameraMode {
    /// No cameras.
    None,
    /// Scene and wrist RGB-D cameras at 30 Hz, every frame rendered.
    Sync,
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// A bundled hand, or a URDF file.
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND)]
    pub hand: String,
    #[arg(long, value_enum, default_value_t = Task::PickPlace)]
    pub task: Task,
    /// The task object (see `dexstudio sim --help`).
    #[arg(long, default_value = "guava")]
    pub object: String,
    #[arg(long, default_value_t = 1)]
    pub episodes: usize,
    /// Dataset directory (created if missing; episodes are added to it).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the first episode; episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the first episode's scene; episode i draws its scene from
    /// scene-seed + i (default: --seed). A scene puts the object anywhere in
    /// ±6 cm × ±6 cm around the nominal spot, turned (any yaw if round,
    /// ±30° if not), and jitters the hand's start by ±3 cm, ±8°
    /// (`devices::sim::SceneSpec`).
    #[arg(long)]
    pub scene_seed: Option<u64>,
    /// Every episode at the nominal spot (no drawn scene).
    #[arg(long, conflicts_with = "scene_seed")]
    pub nominal_scene: bool,
    /// Control rate, Hz (1–500).
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    #[arg(long, value_enum, default_value_t = CameraMode::Sync)]
    pub cameras: CameraMode,
    /// τ from the shipped calibration (G_h) or the simulator's truth.
    #[arg(long)]
    pub ideal_torque: bool,
    /// For a hand with no calibration: run the compliant controller on a
    /// synthetic G_h anyway (the episodes say `uncalibrated-synthetic`);
    /// without it such a hand records under position control.
    #[arg(long)]
    pub uncalibrated: bool,
    /// Fingertip force target f_d of the compliant controller, N (default:
    /// the hand family's, `assets/control/`).
    #[arg(long)]
    pub force_n: Option<f64>,
    /// Retarget the glove keypoints directly, not through the latent E → D.
    #[arg(long)]
    pub raw_keypoints: bool,
    /// Successful episodes wanted per hand and task (shown as progress).
    #[arg(long, default_value_t = 50)]
    pub quota: usize,
    /// After the episodes, one line: how many succeeded and why the others
    /// failed, grouped (text output only).
    #[arg(long)]
    pub summary: bool,
    #[arg(long)]
    pub json: bool,
    /// A lab file (`assets/labs/`): each device's backend. A simulated lab
    /// runs the scripted episodes with its replayed or absent devices
    /// swapped in (its `hand` replaces --hand); a real lab records
    /// teleoperation through its drivers on the host clock for --seconds
    /// per episode, unlabelled (no world truth to judge by).
    #[arg(long)]
    pub lab: Option<PathBuf>,
    /// With a real lab: seconds per episode.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    #[command(flatten)]
    pub live_view: super::live_view::LiveViewArgs,
}

impl RecordArgs {
    /// `episodes` scripted pick-and-place episodes of `hand` with the guava
    /// into `out`, no cameras, JSON (for tests).
    pub fn test_args(hand: &str, out: PathBuf, episodes: usize) -> Self {
        Self {
            hand: hand.into(),
            task: Task::PickPlace,
            object: "guava".into(),
            episodes,
            out,
            seed: 0,
            scene_seed: None,
            nominal_scene: false,
            rate_hz: 20.0,
            cameras: CameraMode::None,
            ideal_torque: false,
            uncalibrated: false,
            force_n: None,
            raw_keypoints: false,
            quota: 50,
            summary: false,
            json: true,
            lab: None,
            seconds: 30.0,
            live_view: Default::default(),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct RecordedEpisode {
    pub path: PathBuf,
    /// `success` / `failure` (what the physics shows), `interrupted` (a
    /// signal: the file is complete, unlabelled, with a note saying so) or
    /// `write_failed` (the file holds what was flushed before the error).
    pub outcome: String,
    /// The file has its summary and opens as is (else `repair` it).
    pub complete: bool,
    pub seed: u64,
    /// Simulated time recorded, s.
    pub recorded_s: f64,
    /// Messages in the file (records written before the error when the
    /// write failed).
    pub messages: u64,
    pub dropped: u64,
    pub carried_m: f64,
    pub crushed: bool,
    /// The judge's reason for the outcome (world truth).
    pub verdict: String,
    /// The scene seed (`None`: the nominal scene).
    pub scene_seed: Option<u64>,
}

/// Why a run ended before its last episode was recorded whole.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Stopped {
    /// The writer failed (a full disk, a vanished file): that episode
    /// stopped `at_s` into it and no other started.
    WriteFailed {
        episode: usize,
        path: PathBuf,
        error: String,
        at_s: f64,
    },
    /// SIGINT or SIGTERM: the episode in progress (if any) was finished as
    /// interrupted and no other started.
    Signal {
        signal: i32,
        name: &'static str,
        episode: Option<usize>,
    },
}

#[derive(Debug, Serialize)]
pub struct RecordReport {
    /// The episodes this run wrote, saved or not (see their outcome).
    pub episodes: Vec<RecordedEpisode>,
    pub quota: String,
    /// Glove sample → hand command inside the tick, µs (all episodes).
    pub glove_to_command_p99_us: f32,
    pub glove_to_command_median_us: f32,
    pub tick_p99_us: f32,
    /// Records the recorder dropped, all episodes (0 unless its writer fell
    /// behind or failed).
    pub recorder_dropped: u64,
    pub wall_s: f64,
    pub stopped: Option<Stopped>,
}

impl RecordReport {
    /// Ok when every episode was recorded whole with nothing dropped; else
    /// what went wrong and the exit status it asks for.
    pub fn verdict(&self) -> Result<(), Failure> {
        let saved = match self.episodes.iter().filter(|e| e.complete).count() {
            0 => "no episode saved".to_owned(),
            n => format!("{n} episode(s) saved (listed above)"),
        };
        let fail = |exit_code: u8, message: String| Err(Failure { exit_code, message });
        match &self.stopped {
            Some(Stopped::WriteFailed {
                episode,
                path,
                error,
                at_s,
            }) => fail(
                1,
                format!(
                    "episode {} stopped {at_s:.1} s in: writing it failed ({error}); {} keeps \
                     what was flushed before the error: free some space, then `dexstudio \
                     repair {}`; {saved} before it",
                    episode + 1,
                    path.display(),
                    path.display()
                ),
            ),
            Some(Stopped::Signal {
                signal,
                name,
                episode,
            }) => fail(
                u8::try_from(128 + signal).unwrap_or(1),
                match episode {
                    Some(i) => format!(
                        "interrupted by {name}: episode {} was finished early and labelled \
                         interrupted; {saved}",
                        i + 1
                    ),
                    None => format!("interrupted by {name}: {saved}"),
                },
            ),
            None if self.recorder_dropped > 0 => fail(
                1,
                format!(
                    "the recorder dropped {} records (its writer fell behind): the episodes \
                     above are missing them",
                    self.recorder_dropped
                ),
            ),
            None => Ok(()),
        }
    }
}

/// Factory of episode sinks: episode index, path → where to write it.
pub type SinkFn = Box<dyn FnMut(usize, &Path) -> std::io::Result<Box<dyn EpisodeSink>>>;
/// Adjusts an episode's session settings.
pub type ConfigFn = Box<dyn Fn(&mut SessionConfig)>;
/// Sees the session after each step (episode index, session).
pub type ProgressFn = Box<dyn FnMut(usize, &Session)>;

/// What a test (or another front end) changes about a run.
#[derive(Default)]
pub struct Hooks {
    /// Adjusts each episode's session settings (the recorder's queue, how
    /// long a step waits for it).
    pub config: Option<ConfigFn>,
    /// Opens the sink of episode `i` at its path instead of a new file.
    pub sink: Option<SinkFn>,
    /// Called after every step with the episode's index and the session.
    pub progress: Option<ProgressFn>,
    /// A signal's number once one arrived, 0 until then: the episode in
    /// progress is finished as interrupted and the run stops.
    pub signal: Arc<AtomicUsize>,
}

impl std::fmt::Debug for Hooks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hooks")
            .field("config", &self.config.is_some())
            .field("sink", &self.sink.is_some())
            .field("progress", &self.progress.is_some())
            .field("signal", &self.signal)
            .finish()
    }
}

/// What a run of episodes adds up to: the episodes, the loop's timings,
/// the records lost and why the run stopped. `collect` and the real lab's
/// collector (`record_lab`) fill it the same way.
#[derive(Debug, Default)]
pub(crate) struct Tally {
    episodes: Vec<RecordedEpisode>,
    latency_us: Vec<f32>,
    tick_us: Vec<f32>,
    dropped: u64,
    stopped: Option<Stopped>,
}

/// How one episode ended, for [`Tally::finish`].
pub(crate) struct EpisodeEnd {
    pub index: usize,
    pub path: PathBuf,
    pub at_s: f64,
    pub outcome: Outcome,
    pub annotations: Option<Annotations>,
    pub judged: Option<recorder::VerdictMeta>,
    /// The recording's write fault, if the writer stopped.
    pub fault: Option<String>,
    /// The signal that cut the episode short.
    pub signal: Option<i32>,
}

impl Tally {
    /// True (and the run marked stopped) when a signal came before the
    /// next episode started.
    pub fn signalled(&mut self, hooks: &Hooks) -> bool {
        let Some(signal) = signal_now(&hooks.signal) else {
            return false;
        };
        self.stopped = Some(Stopped::Signal {
            signal,
            name: signal_name(signal),
            episode: None,
        });
        true
    }

    /// The session's timings of the episode just run.
    pub fn timings(&mut self, session: &Session) {
        let stats = session.stats();
        self.latency_us
            .extend_from_slice(stats.glove_to_command_us.values());
        self.tick_us.extend_from_slice(stats.tick_us.values());
    }

    /// Finishes the episode's file and notes it; false when the run must
    /// stop (the writer failed, or a signal cut the episode short).
    /// `episode(outcome, complete, messages, dropped)` makes its report row.
    pub fn finish(
        &mut self,
        workflow: &mut Workflow,
        recorder: recorder::Recorder,
        end: EpisodeEnd,
        episode: impl Fn(&str, bool, u64, u64) -> RecordedEpisode,
    ) -> bool {
        let before = recorder.stats();
        let EpisodeEnd {
            index,
            path,
            at_s,
            outcome,
            annotations,
            judged,
            fault,
            signal,
        } = end;
        match recorder.finish_judged(outcome, annotations, judged) {
            Ok(done) if fault.is_none() => {
                let lost = done.stats.dropped();
                self.dropped += lost;
                let name = if signal.is_some() {
                    "interrupted"
                } else {
                    outcome.name()
                };
                self.episodes.push(episode(name, true, done.messages, lost));
                workflow.note_saved(Saved {
                    path: done.path,
                    outcome,
                    messages: done.messages,
                    dropped: lost,
                });
            }
            finished => {
                // The writer stopped during the episode, or finishing it
                // failed: the file keeps what was flushed before.
                let error = match (fault, finished) {
                    (Some(f), _) => f,
                    (None, Err(e)) => e.to_string(),
                    (None, Ok(_)) => "the writer stopped".into(),
                };
                self.dropped += before.dropped();
                self.episodes.push(episode(
                    "write_failed",
                    false,
                    before.written,
                    before.dropped(),
                ));
                self.stopped = Some(Stopped::WriteFailed {
                    episode: index,
                    path,
                    error,
                    at_s,
                });
                return false;
            }
        }
        if let Some(signal) = signal {
            self.stopped = Some(Stopped::Signal {
                signal,
                name: signal_name(signal),
                episode: Some(index),
            });
            return false;
        }
        true
    }

    /// The run's report: the episodes, the loop's latency and tick
    /// percentiles over every episode, the drops, why it stopped.
    pub fn report(mut self, workflow: &Workflow, started: std::time::Instant) -> RecordReport {
        let pct = |v: &mut Vec<f32>, q: f64| {
            v.sort_by(f32::total_cmp);
            v.get(((v.len().max(1) - 1) as f64 * q).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        RecordReport {
            quota: workflow.quota_label(),
            glove_to_command_p99_us: pct(&mut self.latency_us, 0.99),
            glove_to_command_median_us: pct(&mut self.latency_us, 0.5),
            tick_p99_us: pct(&mut self.tick_us, 0.99),
            recorder_dropped: self.dropped,
            wall_s: started.elapsed().as_secs_f64(),
            episodes: self.episodes,
            stopped: self.stopped,
        }
    }
}

/// `dexstudio record`: records, prints what was saved, and fails (exit
/// status 1, or 128 + the signal) when anything was lost or cut short.
pub fn run(args: &RecordArgs) -> Result<RecordReport> {
    let hooks = Hooks {
        signal: on_signals().context("installing the SIGINT / SIGTERM handlers")?,
        ..Hooks::default()
    };
    let report = collect(args, hooks)?;
    print(args, &report)?;
    report.verdict()?;
    Ok(report)
}

/// The first SIGINT or SIGTERM sets the returned flag to its number; a
/// second one exits at once with 128 + its number.
pub(crate) fn on_signals() -> std::io::Result<Arc<AtomicUsize>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let seen = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    for sig in [SIGINT, SIGTERM] {
        // Registered before the flag: it acts only on a second signal.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&seen))?;
        signal_hook::flag::register(sig, Arc::clone(&seen))?;
        signal_hook::flag::register_usize(sig, Arc::clone(&which), sig as usize)?;
    }
    Ok(which)
}

pub(crate) fn signal_name(signal: i32) -> &'static str {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT (Ctrl-C)",
        signal_hook::consts::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

pub(crate) fn signal_now(flag: &AtomicUsize) -> Option<i32> {
    match flag.load(Ordering::Relaxed) {
        0 => None,
        s => Some(i32::try_from(s).unwrap_or(i32::MAX)),
    }
}

/// Records the episodes; prints only the progress bar (and, on a signal,
/// a line saying the episode is being finished).
pub fn collect(args: &RecordArgs, mut hooks: Hooks) -> Result<RecordReport> {
    let object = object_named(&args.object)?;
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let seeds = seed_range(args.seed, args.episodes)?;
    if args.out.exists() && !args.out.is_dir() {
        bail!(
            "--out {}: that is a file, and `record` writes a dataset directory (one MCAP file \
             per episode): give a directory, new or existing",
            args.out.display()
        );
    }
    let lab = args
        .lab
        .as_deref()
        .map(crate::session::lab::load)
        .transpose()?;
    if let Some(lab) = lab.as_ref().filter(|l| !l.needs_world()) {
        return crate::cli::record_lab::collect(args, lab, hooks);
    }
    // Scene seeds are hashed, so wrapping past the largest is harmless.
    let scene_first = args.scene_seed.unwrap_or(args.seed);
    let scene_of = |i: usize| {
        (!args.nominal_scene).then(|| SceneSpec::draw(object, scene_first.wrapping_add(i as u64)))
    };
    let base = SimTask {
        hand: lab
            .as_ref()
            .map_or_else(|| args.hand.clone(), |l| l.hand.clone()),
        task: args.task.kind(),
        object,
        seed: args.seed,
        scene: scene_of(0),
        ..SimTask::default()
    };
    let first = SimSetup::build(&base)?;
    let mut workflow = Workflow::new(
        &args.out,
        &first.hand_name,
        base.task.name(),
        object.name(),
        args.quota,
    )?;
    workflow.operator = "scripted".into();
    let per_episode_s = episode_s(&first);
    let bar = ProgressBar::new((per_episode_s * args.episodes as f64).ceil() as u64).with_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} simulated s · episode {msg} · eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let started = std::time::Instant::now();
    let mut tally = Tally::default();
    let mut setup = Some(first);
    for (i, seed) in seeds.enumerate() {
        if tally.signalled(&hooks) {
            break;
        }
        bar.set_message(format!("{}/{}", i + 1, args.episodes));
        let task = SimTask {
            seed,
            scene: scene_of(i),
            ..base.clone()
        };
        let setup = match setup.take() {
            Some(s) => s,
            None => SimSetup::build(&task)?,
        };
        let cameras = match args.cameras {
            CameraMode::None => Cameras::None,
            CameraMode::Sync => Cameras::Synchronous,
        };
        let devices = match &lab {
            Some(lab) => {
                crate::session::lab::sim_devices(lab, &setup, &InputSource::Scripted, cameras)?
            }
            None => setup.devices(&InputSource::Scripted, cameras)?,
        };
        let mut config = SessionConfig {
            rate_hz: args.rate_hz,
            torque: if args.ideal_torque {
                TorqueSource::Ideal
            } else {
                TorqueSource::Calibrated
            },
            latent: !args.raw_keypoints,
            force_target_n: args.force_n,
            uncalibrated: args.uncalibrated,
            ..SessionConfig::default()
        };
        if let Some(adjust) = &hooks.config {
            adjust(&mut config);
        }
        let mut session = setup.session(devices, false, config)?;
        let name = format!("{} {} episode {}", setup.hand_name, task.object.name(), i);
        if let Err(e) = args.live_view.attach(
            &mut session,
            Some(&task.object.spec()),
            &name,
            i,
            args.episodes,
        ) {
            bar.suspend(|| eprintln!("dexstudio: {e:#}; recording without the live view"));
        }
        workflow.seed = Some(seed);
        workflow.scene = Some(task.scene_meta());
        let path = match hooks.sink.as_mut() {
            Some(open) => workflow.start_on(&mut session, |p| open(i, p))?,
            None => {
                workflow.apply(&mut session, RecCommand::Start)?;
                session
                    .recording_path()
                    .map(Path::to_path_buf)
                    .context("the recording did not start")?
            }
        };
        let done_before = i as f64 * per_episode_s;
        let mut signal = None;
        let run = run_scripted(&setup, &mut session, |session, _| {
            bar.set_position((done_before + session.stats().ticks as f64 / args.rate_hz) as u64);
            if let Some(progress) = hooks.progress.as_mut() {
                progress(i, session);
            }
            if session.recording_fault().is_some() {
                return ControlFlow::Break(());
            }
            if let Some(s) = signal_now(&hooks.signal) {
                bar.suspend(|| {
                    eprintln!(
                        "dexstudio: {}: finishing episode {} as interrupted (a second signal \
                         quits at once)",
                        signal_name(s),
                        i + 1
                    );
                });
                signal = Some(s);
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        })?;
        let at_s = run.simulated_s;
        let verdict = run.verdict;
        let (carried_m, crushed) = (verdict.carried_m, verdict.crushed);
        tally.timings(&session);
        let fault = session.recording_fault().map(str::to_owned);
        if let Some(line) = session.live_view_status() {
            bar.suspend(|| eprintln!("dexstudio: {line}"));
        }
        drop(session.take_live_view());
        let recorder = workflow
            .stop(&mut session)?
            .context("the episode was not recording")?;
        let (outcome, annotations) = match signal {
            _ if fault.is_some() => (Outcome::Unlabelled, None),
            Some(s) => (
                Outcome::Unlabelled,
                Some(Annotations {
                    outcome: Outcome::Unlabelled,
                    note: format!(
                        "interrupted by {} {at_s:.1} s into a {per_episode_s:.1} s episode",
                        signal_name(s)
                    ),
                    ..Annotations::default()
                }),
            ),
            None if verdict.success => (Outcome::Success, None),
            None => (Outcome::Failure, None),
        };
        let episode =
            |outcome: &str, complete: bool, messages: u64, dropped: u64| RecordedEpisode {
                path: path.clone(),
                outcome: outcome.into(),
                complete,
                seed,
                recorded_s: at_s,
                messages,
                dropped,
                carried_m,
                crushed,
                verdict: verdict.reason.clone(),
                scene_seed: task.scene.as_ref().and_then(|s| s.seed),
            };
        let judged = (fault.is_none() && signal.is_none()).then(|| verdict.to_meta());
        let end = EpisodeEnd {
            index: i,
            path: path.clone(),
            at_s,
            outcome,
            annotations,
            judged,
            fault,
            signal,
        };
        if !tally.finish(&mut workflow, recorder, end, episode) {
            break;
        }
    }
    bar.finish_and_clear();
    Ok(tally.report(&workflow, started))
}

/// The report on stdout: JSON, or one line per episode and a summary.
pub fn print(args: &RecordArgs, report: &RecordReport) -> Result<()> {
    if args.json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(());
    }
    for e in &report.episodes {
        if e.complete {
            println!(
                "{} [{}] {} messages: {}{}",
                e.path.display(),
                e.outcome,
                e.messages,
                e.verdict,
                if e.dropped > 0 {
                    format!(", {} dropped", e.dropped)
                } else {
                    String::new()
                }
            );
        } else {
            println!(
                "{} [incomplete: writing failed {:.1} s in] needs `dexstudio repair`",
                e.path.display(),
                e.recorded_s
            );
        }
    }
    if args.summary {
        println!("{}", summary(&report.episodes));
    }
    println!(
        "{} · glove → command median {:.0} µs, p99 {:.0} µs · tick p99 {:.0} µs · {} dropped · {:.0} s",
        report.quota,
        report.glove_to_command_median_us,
        report.glove_to_command_p99_us,
        report.tick_p99_us,
        report.recorder_dropped,
        report.wall_s
    );
    Ok(())
}

/// "k/n succeeded", then the failures' reasons grouped as `demo-check`
/// groups them ("never lifted ×2, crushed ×1").
pub fn summary(episodes: &[RecordedEpisode]) -> String {
    let successes = episodes.iter().filter(|e| e.outcome == "success").count();
    let failures = episodes
        .iter()
        .filter(|e| e.outcome == "failure")
        .map(|e| e.verdict.as_str());
    let reasons: Vec<String> = crate::cli::demo_check::histogram(failures)
        .iter()
        .map(|r| format!("{} ×{}", r.reason, r.count))
        .collect();
    let mut line = format!("{successes}/{} succeeded", episodes.len());
    if !reasons.is_empty() {
        line.push_str(": ");
        line.push_str(&reasons.join(", "));
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_counts_successes_and_groups_the_failures() {
        let episode = |outcome: &str, verdict: &str| RecordedEpisode {
            path: PathBuf::from("e.mcap"),
            outcome: outcome.into(),
            complete: true,
            seed: 0,
            recorded_s: 10.0,
            messages: 1,
            dropped: 0,
            carried_m: 0.0,
            crushed: false,
            verdict: verdict.into(),
            scene_seed: None,
        };
        let episodes = [
            episode(
                "success",
                "lifted 80 mm for 2.0 s, carried, placed 50 mm from the spot",
            ),
            episode(
                "failure",
                "never lifted: at most 2 mm above its rest (needs 20 mm)",
            ),
            episode("failure", "crushed at 3.0 s"),
            episode(
                "failure",
                "never lifted: at most 5 mm above its rest (needs 20 mm)",
            ),
        ];
        assert_eq!(
            summary(&episodes),
            "1/4 succeeded: never lifted ×2, crushed ×1"
        );
        assert_eq!(summary(&episodes[..1]), "1/1 succeeded");
    }
}
