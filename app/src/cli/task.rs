//! `dexstudio task run`: a long-horizon task (`assets/tasks/*.toml`) on
//! randomised scenes through the session, grounded by a provider (`sim`,
//! `file`, `vlm`), the state machine dispatching its phases to the
//! primitives (the first reach-and-lift by a MARC policy with `--policy`);
//! success per phase and overall as a table, one line per episode while it
//! runs (`--json`: the whole report).

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use control::policy::Policy;
use serde::Serialize;

use crate::cli::seed_range;
use crate::grounding::{DEFAULT_API_KEY_ENV, VlmConfig};
use crate::session::MAX_RATE_HZ;
use crate::session::sim::Cameras;
use crate::task::policy::{PolicyReachSource, check_policy_hand, policy_reach};
use crate::task::{
    EpisodeConfig, SessionOptions, TaskGrounding, TaskRun, TaskSpec, run_episode_with,
};

#[derive(Debug, Subcommand)]
pub enum TaskCommand {
    /// Run a task on randomised scenes: success per phase and overall.
    Run(TaskRunArgs),
    /// Search a reach_lift phase's grasp aim for one hand on training
    /// scenes; prints the ranking and the best as a `[[phase.aim]]` block.
    PlanAims(crate::cli::task_plan::PlanAimsArgs),
}

/// Where the task keypoints come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum GroundingKind {
    /// The simulated world's truth.
    Sim,
    /// A saved answer (`--grounding-file`).
    File,
    /// An OpenAI-compatible vision-language model (`--vlm-url`,
    /// `--vlm-model`), sent the scene camera's image and the task's card.
    Vlm,
}

impl GroundingKind {
    pub const ALL: [GroundingKind; 3] = [Self::Sim, Self::File, Self::Vlm];

    pub fn name(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::File => "file",
            Self::Vlm => "vlm",
        }
    }
}

#[derive(Debug, Args)]
pub struct TaskRunArgs {
    /// A bundled task (starfruit-basket, bun-handover, cup-pyramid) or a
    /// task file.
    #[arg(long)]
    pub task: String,
    /// A bundled hand, or a URDF file (a lab names its own).
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND, conflicts_with = "lab")]
    pub hand: String,
    /// A policy checkpoint (`dexstudio train policy`) for the first
    /// reach-and-lift instead of the scripted operator; it must have been
    /// trained on `--hand`.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = GroundingKind::Sim)]
    pub grounding: GroundingKind,
    /// The saved answer `--grounding file` reads (an `Answer` as JSON: e.g.
    /// an episode's `dexstudio.grounding` record's `answer`).
    #[arg(long)]
    pub grounding_file: Option<PathBuf>,
    /// The VLM's OpenAI-compatible base URL (`--grounding vlm`), e.g.
    /// https://api.openai.com/v1 or http://127.0.0.1:8000/v1.
    #[arg(long)]
    pub vlm_url: Option<String>,
    /// The model name sent to the VLM.
    #[arg(long)]
    pub vlm_model: Option<String>,
    /// The environment variable holding the VLM's API key (unset: no
    /// Authorization header). The key is never printed or recorded.
    #[arg(long, default_value = DEFAULT_API_KEY_ENV)]
    pub vlm_key_env: String,
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Scene seed of the first episode; episode i uses scene-seed + i.
    #[arg(long, default_value_t = 0)]
    pub scene_seed: u64,
    /// Record each episode into this directory.
    #[arg(long)]
    pub record: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    /// Control rate of the session, Hz.
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    /// Controller parameters (a TOML of `assets/control/wuji.toml`'s form:
    /// the compliant controller, the steady grasp, the handover) instead of
    /// the hand family's shipped ones.
    #[arg(long)]
    pub control: Option<PathBuf>,
    /// A simulated lab file (`assets/labs/`): its hand replaces --hand, and
    /// the episodes run without the wrist F/T or cameras it does not have.
    /// A real lab is refused (a task needs the world's truth).
    #[arg(long)]
    pub lab: Option<PathBuf>,
}

/// The run, as `--json` prints it.
#[derive(Clone, Debug, Serialize)]
pub struct TaskReport {
    pub task: String,
    pub hand: String,
    pub grounding: String,
    /// The policy checkpoint of the reach-and-lift, if any.
    pub policy: Option<String>,
    pub phases: Vec<String>,
    /// Per phase (in `phases` order): successes.
    pub phase_successes: Vec<usize>,
    pub successes: usize,
    /// Episodes that held (grounding failed or refused).
    pub held: usize,
    pub episodes: Vec<TaskRun>,
}

pub fn run(cmd: &TaskCommand) -> Result<()> {
    match cmd {
        TaskCommand::Run(args) => {
            let bar = (!args.json).then(|| {
                let b = indicatif::ProgressBar::new(args.episodes as u64);
                b.set_style(
                    indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} episodes {msg}")
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                b
            });
            let report = run_tasks(args, |run| {
                if let Some(b) = &bar {
                    b.println(episode_line(run));
                    b.inc(1);
                }
            })?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            if args.json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", table(&report));
            }
            Ok(())
        }
        TaskCommand::PlanAims(args) => crate::cli::task_plan::run(args),
    }
}

/// The provider `args` ask for (its inputs checked before any episode).
pub fn grounding_of(args: &TaskRunArgs) -> Result<TaskGrounding> {
    grounding_from(
        args.grounding,
        args.grounding_file.as_deref(),
        args.vlm_url.as_deref(),
        args.vlm_model.as_deref(),
        &args.vlm_key_env,
    )
}

/// The provider of `kind` from its inputs (the CLI's flags, the GUI's
/// task settings): an input another provider needs is refused.
pub fn grounding_from(
    kind: GroundingKind,
    file: Option<&std::path::Path>,
    vlm_url: Option<&str>,
    vlm_model: Option<&str>,
    vlm_key_env: &str,
) -> Result<TaskGrounding> {
    let unused = |what: &str, set: bool| -> Result<()> {
        if set {
            bail!("{what} is for another --grounding than {}", kind.name());
        }
        Ok(())
    };
    match kind {
        GroundingKind::Sim => {
            unused("--grounding-file", file.is_some())?;
            unused("--vlm-url", vlm_url.is_some())?;
            Ok(TaskGrounding::sim())
        }
        GroundingKind::File => {
            unused("--vlm-url", vlm_url.is_some())?;
            let path =
                file.context("--grounding file needs --grounding-file F (a saved answer)")?;
            Ok(TaskGrounding::file(path))
        }
        GroundingKind::Vlm => {
            unused("--grounding-file", file.is_some())?;
            let url = vlm_url
                .context("--grounding vlm needs --vlm-url (an OpenAI-compatible base URL)")?;
            let model = vlm_model.context("--grounding vlm needs --vlm-model")?;
            let mut config = VlmConfig::new(url, model);
            vlm_key_env.clone_into(&mut config.api_key_env);
            TaskGrounding::vlm(config).context("configuring the VLM")
        }
    }
}

/// Runs every episode; `on_episode` sees each as it ends.
pub fn run_tasks(args: &TaskRunArgs, mut on_episode: impl FnMut(&TaskRun)) -> Result<TaskReport> {
    if !(args.rate_hz.is_finite() && (1.0..=MAX_RATE_HZ).contains(&args.rate_hz)) {
        bail!("--rate-hz must be in [1, {MAX_RATE_HZ}]");
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let spec =
        TaskSpec::load(&args.task).with_context(|| format!("loading the task {}", args.task))?;
    let lab = args
        .lab
        .as_deref()
        .map(crate::session::lab::load)
        .transpose()?;
    if let Some(lab) = &lab {
        task_lab(lab, &spec, args.policy.is_some())?;
    }
    let hand = match &lab {
        Some(l) => crate::session::lab::hand(l)?,
        None => crate::session::sim::SimTask {
            hand: args.hand.clone(),
            ..Default::default()
        }
        .load_hand()?,
    };
    let mut grounding = grounding_of(args)?;
    let control = args
        .control
        .as_deref()
        .map(control::params::ControlParams::load)
        .transpose()
        .context("--control")?;
    let policy = match &args.policy {
        Some(path) => {
            let p = Policy::load(path)
                .with_context(|| format!("loading the policy {}", path.display()))?;
            check_policy_hand(&p, &hand.name)
                .with_context(|| format!("the policy {}", path.display()))?;
            Some(Arc::new(p))
        }
        None => None,
    };
    if let Some(dir) = &args.record {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let seeds = seed_range(args.scene_seed, args.episodes)?;
    let phases: Vec<String> = spec.phases.iter().map(|p| p.name.clone()).collect();
    let mut report = TaskReport {
        task: spec.name.clone(),
        hand: hand.name.clone(),
        grounding: grounding.name().into(),
        policy: args.policy.as_ref().map(|p| p.display().to_string()),
        phase_successes: vec![0; phases.len()],
        phases,
        successes: 0,
        held: 0,
        episodes: Vec::new(),
    };
    let name = args
        .policy
        .as_ref()
        .and_then(|p| p.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let rate_hz = args.rate_hz;
    for scene_seed in seeds {
        let path = args.record.as_ref().map(|d| {
            d.join(format!(
                "{}-{}-scene{scene_seed}.mcap",
                spec.name, hand.name
            ))
        });
        let make =
            |world: &crate::task::scene::TaskWorld, object: usize| -> Result<PolicyReachSource> {
                let p = policy.as_ref().context("no policy")?;
                policy_reach(p, &name, world, object, rate_hz, true, scene_seed)
            };
        let config = EpisodeConfig {
            scene_seed,
            seed: scene_seed,
            policy: policy
                .is_some()
                .then_some(&make as crate::task::policy::PolicyFactory<'_>),
            record: path.as_deref(),
            rate_hz,
            control,
            lab: lab.as_ref(),
        };
        // A policy sees the scene and wrist cameras, as in its training.
        let options = SessionOptions {
            cameras: if policy.is_some() {
                Cameras::Synchronous
            } else {
                Cameras::None
            },
            paced: false,
        };
        let run = run_episode_with(&spec, &hand, &config, &mut grounding, options)
            .with_context(|| format!("{} with {} on scene {scene_seed}", spec.name, hand.name))?;
        for (k, p) in run.phases.iter().enumerate() {
            report.phase_successes[k] += usize::from(p.success);
        }
        report.successes += usize::from(run.success);
        report.held += usize::from(run.held.is_some());
        on_episode(&run);
        report.episodes.push(run);
    }
    Ok(report)
}

/// Whether `spec` can run on `lab`: a simulated lab whose arm and hand
/// are the world's (the task machine moves both), with the wrist F/T a
/// handover reads and the cameras a policy sees. Its glove, tracker and
/// pedal are not used: the machine is the session's source.
fn task_lab(lab: &devices::lab::Lab, spec: &TaskSpec, policy: bool) -> Result<()> {
    use devices::lab::{ArmBackend, HandBackend};
    let path = lab.path.display();
    if !lab.needs_world() {
        bail!(
            "{path}: a lab with no simulated device cannot run a task: its machine sequences \
             the phases on the objects' true poses and judges them by the simulated world. On \
             a real lab, drive the hand with `dexstudio rollout --lab` or the GUI \
             (`dexstudio --lab`)"
        );
    }
    let handover = spec
        .phases
        .iter()
        .any(|p| p.primitive == crate::task::spec::PrimitiveKind::Handover);
    if handover && lab.wrist_ft.is_none() {
        bail!(
            "{path}: {} hands the object over, which reads the wrist F/T, and this lab has none",
            spec.name
        );
    }
    if policy && lab.cameras.is_none() {
        bail!("{path}: --policy sees the scene and wrist cameras, and this lab has none");
    }
    if matches!(lab.arm.backend, ArmBackend::Fixed(_)) {
        bail!(
            "{path}:{}: the arm is fixed, and a task moves it (reach, transport, handover)",
            lab.arm.line
        );
    }
    if matches!(lab.hand_device.backend, HandBackend::Replay(_)) {
        bail!(
            "{path}:{}: the hand is replayed, and a task commands it",
            lab.hand_device.line
        );
    }
    Ok(())
}

/// One episode's line: scene, verdict, the first failed phase and why (a
/// held task: the grounding's reason).
pub fn episode_line(run: &TaskRun) -> String {
    let failed = run.phases.iter().find(|p| !p.success);
    let what = match (&run.held, failed) {
        (Some(h), _) => format!("held, nothing moved: {h}"),
        (None, None) => format!("success ({:.1} s simulated)", run.simulated_s),
        (None, Some(p)) => format!(
            "failed at {}: {} [machine {}]",
            p.phase, p.reason, run.machine
        ),
    };
    format!("scene {:>4}  {what}", run.scene_seed)
}

/// The table: one row per phase and the overall row, successes / episodes
/// (and how many held).
pub fn table(r: &TaskReport) -> String {
    let n = r.episodes.len();
    let width = r.phases.iter().map(String::len).max().unwrap_or(5).max(7);
    let reach = match &r.policy {
        Some(p) => format!(" · reach by {p}"),
        None => String::new(),
    };
    let mut s = format!(
        "{} · {} · grounding {}{reach} · {n} scenes\n{:<width$}  successes\n",
        r.task, r.hand, r.grounding, "phase"
    );
    for (p, k) in r.phases.iter().zip(&r.phase_successes) {
        s.push_str(&format!("{p:<width$}  {k}/{n}\n"));
    }
    s.push_str(&format!("{:<width$}  {}/{n}\n", "overall", r.successes));
    if r.held > 0 {
        s.push_str(&format!(
            "{:<width$}  {}/{n} (grounding failed: nothing moved)\n",
            "held", r.held
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn args(grounding: GroundingKind) -> TaskRunArgs {
        TaskRunArgs {
            task: "starfruit-basket".into(),
            hand: "inspire".into(),
            policy: None,
            grounding,
            grounding_file: None,
            vlm_url: None,
            vlm_model: None,
            vlm_key_env: DEFAULT_API_KEY_ENV.into(),
            episodes: 1,
            scene_seed: 0,
            record: None,
            json: true,
            rate_hz: 20.0,
            control: None,
            lab: None,
        }
    }

    #[test]
    fn each_provider_wants_its_own_inputs() {
        assert_eq!(
            grounding_of(&args(GroundingKind::Sim)).unwrap().name(),
            "sim"
        );
        let e = grounding_of(&args(GroundingKind::File)).unwrap_err();
        assert!(e.to_string().contains("--grounding-file"), "{e}");
        let e = grounding_of(&args(GroundingKind::Vlm)).unwrap_err();
        assert!(e.to_string().contains("--vlm-url"), "{e}");
        let mut a = args(GroundingKind::Vlm);
        a.vlm_url = Some("http://127.0.0.1:9/v1".into());
        let e = grounding_of(&a).unwrap_err();
        assert!(e.to_string().contains("--vlm-model"), "{e}");
        a.vlm_model = Some("m".into());
        assert_eq!(grounding_of(&a).unwrap().name(), "vlm");
        let mut a = args(GroundingKind::Sim);
        a.vlm_url = Some("http://x".into());
        assert!(grounding_of(&a).is_err());
        let mut a = args(GroundingKind::Vlm);
        a.vlm_url = Some("ftp://x".into());
        a.vlm_model = Some("m".into());
        let e = format!("{:#}", grounding_of(&a).unwrap_err());
        assert!(e.contains("http://"), "{e}");
    }

    fn labs() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/labs")
    }

    #[test]
    fn a_real_lab_or_one_with_a_fixed_arm_is_refused_before_any_episode() {
        let mut a = args(GroundingKind::Sim);
        a.lab = Some(labs().join("emulated.toml"));
        let mut episodes = 0;
        let e = format!("{:#}", run_tasks(&a, |_| episodes += 1).unwrap_err());
        assert!(
            e.contains("no simulated device cannot run a task") && e.contains("rollout --lab"),
            "{e}"
        );
        let dir = std::env::temp_dir().join(format!("dexstudio-task-lab-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = std::fs::read_to_string(labs().join("all-sim.toml")).unwrap();
        let fixed = dir.join("fixed.toml");
        std::fs::write(
            &fixed,
            text.replace(
                "[devices.arm]\nbackend = \"sim\"",
                "[devices.arm]\nbackend = \"fixed\"",
            ),
        )
        .unwrap();
        a.lab = Some(fixed);
        let e = format!("{:#}", run_tasks(&a, |_| episodes += 1).unwrap_err());
        assert!(
            e.contains("fixed.toml:") && e.contains("the arm is fixed"),
            "{e}"
        );
        let no_ft = dir.join("no-ft.toml");
        std::fs::write(
            &no_ft,
            text.replace("[devices.wrist_ft]\nbackend = \"sim\"\n", ""),
        )
        .unwrap();
        a.lab = Some(no_ft);
        a.task = "bun-handover".into();
        let e = format!("{:#}", run_tasks(&a, |_| episodes += 1).unwrap_err());
        assert!(e.contains("reads the wrist F/T"), "{e}");
        assert_eq!(episodes, 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A simulated lab's hand replaces --hand, and a device it does not
    /// have is not in the episode (no wrist F/T: no `/wrist/wrench`).
    #[test]
    fn a_simulated_lab_gives_the_task_its_hand_and_devices() {
        let dir =
            std::env::temp_dir().join(format!("dexstudio-task-simlab-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let text = std::fs::read_to_string(labs().join("all-sim.toml")).unwrap();
        let lab = dir.join("no-ft.toml");
        std::fs::write(
            &lab,
            text.replace("[devices.wrist_ft]\nbackend = \"sim\"\n", ""),
        )
        .unwrap();
        let mut a = args(GroundingKind::Sim);
        a.hand = "wuji".into();
        a.lab = Some(lab);
        a.record = Some(dir.join("rec"));
        let report = run_tasks(&a, |_| {}).unwrap();
        assert_eq!(report.hand, "inspire", "the lab's hand, not --hand");
        let file = std::fs::read_dir(dir.join("rec"))
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path();
        let r = recorder::EpisodeReader::open(&file).unwrap();
        let topics: Vec<String> = r.channels().iter().map(|c| c.topic.clone()).collect();
        assert!(
            topics
                .iter()
                .any(|t| t == recorder::schema::topic::HAND_JOINTS),
            "{topics:?}"
        );
        assert!(
            !topics
                .iter()
                .any(|t| t == recorder::schema::topic::WRIST_WRENCH),
            "{topics:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_bad_control_file_is_refused_before_any_episode() {
        let dir =
            std::env::temp_dir().join(format!("dexstudio-task-control-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        std::fs::write(&path, "[handover]\ngain_per_n2_s = -1.0\n").unwrap();
        let mut a = args(GroundingKind::Sim);
        a.control = Some(path);
        let mut episodes = 0;
        let e = format!("{:#}", run_tasks(&a, |_| episodes += 1).unwrap_err());
        assert!(e.contains("--control") && e.contains("bad.toml"), "{e}");
        assert_eq!(episodes, 0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
