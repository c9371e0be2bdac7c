//! `dexstudio demo-check`: do the scripted operator's demonstrations
//! succeed? Runs N randomised scenes per hand and object through the
//! session exactly as `dexstudio record --cameras none` does (nothing is
//! recorded), and prints successes per cell against the data engine's
//! targets (issue 23: ≥ 18/20 for inspire and wuji, ≥ 14/20 for wuji12)
//! with the most common reasons the cells below target fail.
//!
//! Episodes run on `--threads` workers, each building its own world and
//! session; every episode depends only on its seeds, so the results are
//! the same for any number of threads.

use std::ops::ControlFlow;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use devices::sim::{ObjectKind, SceneSpec};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cli::seed_range;
use crate::cli::sim::{ControllerKind, Task};
use crate::session::scripted::run_scripted;
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask, object_named};
use crate::session::{SessionConfig, TorqueSource};

#[derive(Debug, Args)]
pub struct DemoCheckArgs {
    /// Bundled hands, comma-separated (the columns).
    #[arg(long, value_delimiter = ',', default_value = "inspire,wuji,wuji12")]
    pub hands: Vec<String>,
    /// Objects, comma-separated (the rows; default: all ten).
    #[arg(long, value_delimiter = ',')]
    pub objects: Vec<String>,
    /// Randomised scenes per hand and object.
    #[arg(long, default_value_t = 20)]
    pub scenes: usize,
    /// Scene i of every cell is `SceneSpec::draw(object, scene-seed + i)`.
    #[arg(long, default_value_t = 0)]
    pub scene_seed: u64,
    /// Scene i runs the scripted operator seeded seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = Task::PickPlace)]
    pub task: Task,
    #[arg(long, value_enum, default_value_t = ControllerKind::Compliant)]
    pub controller: ControllerKind,
    /// τ from the simulator's true joint torque instead of the shipped G_h.
    #[arg(long)]
    pub ideal_torque: bool,
    /// Worker threads (the results do not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    #[arg(long)]
    pub json: bool,
}

impl DemoCheckArgs {
    /// The defaults with these hands, objects and scenes, JSON (for tests).
    pub fn test_args(hands: &[&str], objects: &[&str], scenes: usize) -> Self {
        Self {
            hands: hands.iter().map(|&h| h.to_owned()).collect(),
            objects: objects.iter().map(|&o| o.to_owned()).collect(),
            scenes,
            scene_seed: 0,
            seed: 0,
            task: Task::PickPlace,
            controller: ControllerKind::Compliant,
            ideal_torque: false,
            threads: 2,
            json: true,
        }
    }

    /// The session settings of `record` (20 Hz, latent, shipped G_h,
    /// compliant) with this run's controller and torque source.
    fn session_config(&self) -> SessionConfig {
        SessionConfig {
            torque: if self.ideal_torque {
                TorqueSource::Ideal
            } else {
                TorqueSource::Calibrated
            },
            position_control: self.controller == ControllerKind::Position,
            ..SessionConfig::default()
        }
    }
}

/// Successes wanted out of 20 scenes, by hand (issue 23); `None`: no target.
fn target_per_20(hand: &str) -> Option<usize> {
    match hand {
        "inspire" | "wuji" => Some(18),
        "wuji12" => Some(14),
        _ => None,
    }
}

/// The target of `hand` scaled to `scenes` scenes, rounded up.
pub fn target(hand: &str, scenes: usize) -> Option<usize> {
    target_per_20(hand).map(|t| (t * scenes).div_ceil(20))
}

/// One episode of the check.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub hand: String,
    pub object: ObjectKind,
    /// Operator seed.
    pub seed: u64,
    pub scene_seed: u64,
}

/// What one episode did.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    pub success: bool,
    /// The judge's reason.
    pub reason: String,
    pub simulated_s: f64,
}

/// Runs `episode` through a session of its own, as `record --cameras
/// none` would, without recording.
pub fn run_episode(args: &DemoCheckArgs, episode: &Episode) -> Result<EpisodeResult> {
    let task = SimTask {
        hand: episode.hand.clone(),
        task: args.task.kind(),
        object: episode.object,
        seed: episode.seed,
        scene: Some(SceneSpec::draw(episode.object, episode.scene_seed)),
        ..SimTask::default()
    };
    let setup = SimSetup::build(&task)?;
    let devices = setup.devices(&InputSource::Scripted, Cameras::None)?;
    let mut session = setup.session(devices, false, args.session_config())?;
    let run = run_scripted(&setup, &mut session, |_, _| ControlFlow::Continue(()))?;
    Ok(EpisodeResult {
        success: run.verdict.success,
        reason: run.verdict.reason,
        simulated_s: run.simulated_s,
    })
}

/// How often one group of failure reasons occurred.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReasonCount {
    /// The reasons' leading words ([`reason_group`]).
    pub reason: String,
    pub count: usize,
    /// The first full reason of the group.
    pub example: String,
}

/// A failed episode, with the seeds that rerun it in `dexstudio sim`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    pub seed: u64,
    pub scene_seed: u64,
    pub reason: String,
}

/// One hand on one object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Cell {
    pub hand: String,
    pub object: String,
    pub successes: usize,
    pub episodes: usize,
    /// Successes wanted (`None`: this hand has no target).
    pub target: Option<usize>,
    pub below_target: bool,
    /// Failure reasons grouped, most common first.
    pub reasons: Vec<ReasonCount>,
    pub failures: Vec<Failure>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HandTotal {
    pub hand: String,
    pub successes: usize,
    pub episodes: usize,
    pub cells_below_target: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct DemoReport {
    pub task: String,
    pub controller: String,
    /// `calibrated` (the shipped G_h) or `ideal` (the simulator's truth).
    pub torque: String,
    pub scenes: usize,
    pub seed: u64,
    pub scene_seed: u64,
    pub hands: Vec<String>,
    pub objects: Vec<String>,
    /// Row by row: every hand on the first object, then the next.
    pub cells: Vec<Cell>,
    pub totals: Vec<HandTotal>,
    pub successes: usize,
    pub episodes: usize,
    pub simulated_s: f64,
    pub wall_s: f64,
    pub episodes_per_s: f64,
    pub threads: usize,
}

impl DemoReport {
    pub fn cell(&self, hand: &str, object: &str) -> Option<&Cell> {
        self.cells
            .iter()
            .find(|c| c.hand == hand && c.object == object)
    }
}

/// The group of a judge's reason: its leading words, without the numbers
/// ("dropped at 5.2 s in transport, 1.1 s after lifting" → "dropped in
/// transport"), after the "lifted …, carried" a late failure starts with
/// ("lifted 80 mm for 2.1 s, carried, not placed: …" → "not placed"). A
/// number and its unit vanish with the preposition before them, else
/// become "…".
pub fn reason_group(reason: &str) -> String {
    const UNITS: [&str; 6] = ["mm", "cm", "m", "s", "N", "°"];
    const PREPOSITIONS: [&str; 5] = ["at", "for", "by", "in", "after"];
    let tail = reason.rsplit_once(", carried, ").map_or(reason, |(_, t)| t);
    let head = tail.split([':', ',', '(']).next().unwrap_or(tail);
    let is_number = |w: &str| {
        w.trim_start_matches(['-', '+', '−'])
            .starts_with(|c: char| c.is_ascii_digit())
    };
    let mut words: Vec<&str> = Vec::new();
    let mut tokens = head.split_whitespace().peekable();
    while let Some(w) = tokens.next() {
        if is_number(w) {
            if tokens.peek().is_some_and(|u| UNITS.contains(u)) {
                tokens.next();
            }
            if words.last().is_some_and(|p| PREPOSITIONS.contains(p)) {
                words.pop();
            } else if words.last() != Some(&"…") {
                words.push("…");
            }
        } else {
            words.push(w);
        }
    }
    while words
        .last()
        .is_some_and(|w| *w == "…" || PREPOSITIONS.contains(w))
    {
        words.pop();
    }
    if words.is_empty() {
        tail.trim().to_owned()
    } else {
        words.join(" ")
    }
}

/// The failure reasons grouped, most common first (ties: first seen).
pub fn histogram<'a>(reasons: impl IntoIterator<Item = &'a str>) -> Vec<ReasonCount> {
    let mut groups: Vec<ReasonCount> = Vec::new();
    for reason in reasons {
        let group = reason_group(reason);
        match groups.iter_mut().find(|g| g.reason == group) {
            Some(g) => g.count += 1,
            None => groups.push(ReasonCount {
                reason: group,
                count: 1,
                example: reason.to_owned(),
            }),
        }
    }
    // Stable: ties keep the order they were first seen in.
    groups.sort_by_key(|g| std::cmp::Reverse(g.count));
    groups
}

/// `names` checked against `valid`, duplicates dropped, order kept.
fn choose<T: Copy>(
    what: &str,
    names: &[String],
    find: impl Fn(&str) -> Result<T>,
) -> Result<Vec<(String, T)>> {
    let mut chosen: Vec<(String, T)> = Vec::new();
    for name in names {
        let name = name.trim();
        if chosen.iter().any(|(n, _)| n == name) {
            continue;
        }
        let value = find(name).with_context(|| format!("--{what}"))?;
        chosen.push((name.to_owned(), value));
    }
    Ok(chosen)
}

fn bundled_hand(name: &str) -> Result<()> {
    retarget::bundled::find(name).map(|_| ()).ok_or_else(|| {
        let names: Vec<_> = retarget::bundled::HANDS.iter().map(|h| h.name).collect();
        anyhow!("unknown hand {name:?}; one of {}", names.join(", "))
    })
}

/// Runs every episode and counts; prints only the progress bar (none with
/// `--json`).
pub fn collect(args: &DemoCheckArgs) -> Result<DemoReport> {
    if args.scenes == 0 {
        bail!("--scenes must be at least 1");
    }
    if args.threads == 0 {
        bail!("--threads must be at least 1");
    }
    let hands = choose("hands", &args.hands, bundled_hand)?;
    let objects = if args.objects.is_empty() {
        ObjectKind::ALL
            .iter()
            .map(|&k| (k.name().to_owned(), k))
            .collect()
    } else {
        choose("objects", &args.objects, object_named)?
    };
    let seeds = seed_range(args.seed, args.scenes)?;
    let mut jobs = Vec::with_capacity(objects.len() * hands.len() * args.scenes);
    for (_, object) in &objects {
        for (hand, ()) in &hands {
            for (i, seed) in seeds.clone().enumerate() {
                jobs.push(Episode {
                    hand: hand.clone(),
                    object: *object,
                    seed,
                    // Scene seeds are hashed: wrapping past the largest is
                    // harmless.
                    scene_seed: args.scene_seed.wrapping_add(i as u64),
                });
            }
        }
    }
    let bar = ProgressBar::new(jobs.len() as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} episodes · {msg} · eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if args.json {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    let started = Instant::now();
    let results = run_all(args, &jobs, &bar)?;
    bar.finish_and_clear();
    let wall_s = started.elapsed().as_secs_f64();

    let mut cells = Vec::with_capacity(objects.len() * hands.len());
    for (cell_jobs, cell_results) in jobs.chunks(args.scenes).zip(results.chunks(args.scenes)) {
        let Some(first) = cell_jobs.first() else {
            continue;
        };
        let successes = cell_results.iter().filter(|r| r.success).count();
        let target = target(&first.hand, args.scenes);
        let failed: Vec<(&Episode, &EpisodeResult)> = cell_jobs
            .iter()
            .zip(cell_results)
            .filter(|(_, r)| !r.success)
            .collect();
        cells.push(Cell {
            hand: first.hand.clone(),
            object: first.object.name().to_owned(),
            successes,
            episodes: cell_results.len(),
            target,
            below_target: target.is_some_and(|t| successes < t),
            reasons: histogram(failed.iter().map(|(_, r)| r.reason.as_str())),
            failures: failed
                .iter()
                .map(|(e, r)| Failure {
                    seed: e.seed,
                    scene_seed: e.scene_seed,
                    reason: r.reason.clone(),
                })
                .collect(),
        });
    }
    let totals = hands
        .iter()
        .map(|(hand, ())| {
            let mine = cells.iter().filter(|c| &c.hand == hand);
            HandTotal {
                hand: hand.clone(),
                successes: mine.clone().map(|c| c.successes).sum(),
                episodes: mine.clone().map(|c| c.episodes).sum(),
                cells_below_target: mine.filter(|c| c.below_target).count(),
            }
        })
        .collect();
    Ok(DemoReport {
        task: args.task.kind().name().to_owned(),
        controller: controller_name(args.controller).to_owned(),
        torque: if args.ideal_torque {
            "ideal"
        } else {
            "calibrated"
        }
        .to_owned(),
        scenes: args.scenes,
        seed: args.seed,
        scene_seed: args.scene_seed,
        hands: hands.into_iter().map(|(h, ())| h).collect(),
        objects: objects.into_iter().map(|(o, _)| o).collect(),
        successes: results.iter().filter(|r| r.success).count(),
        episodes: results.len(),
        simulated_s: results.iter().map(|r| r.simulated_s).sum(),
        episodes_per_s: results.len() as f64 / wall_s.max(1e-9),
        wall_s,
        threads: args.threads.min(jobs.len()),
        cells,
        totals,
    })
}

fn controller_name(c: ControllerKind) -> &'static str {
    match c {
        ControllerKind::Position => "position",
        ControllerKind::Compliant => "compliant",
    }
}

/// Runs `jobs` on `args.threads` workers that take the next job in turn;
/// the results in job order. The first failing episode (in job order)
/// stops the run with its error.
fn run_all(
    args: &DemoCheckArgs,
    jobs: &[Episode],
    bar: &ProgressBar,
) -> Result<Vec<EpisodeResult>> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Mutex<Vec<Option<Result<EpisodeResult>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let worker = || {
        while !failed.load(Ordering::Relaxed) {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(job) = jobs.get(i) else { break };
            let result = run_episode(args, job).with_context(|| {
                format!(
                    "{} · {} · seed {} · scene seed {}",
                    job.hand,
                    job.object.name(),
                    job.seed,
                    job.scene_seed
                )
            });
            if result.is_err() {
                failed.store(true, Ordering::Relaxed);
            }
            bar.set_message(format!("{} · {}", job.hand, job.object.name()));
            bar.inc(1);
            match slots.lock() {
                Ok(mut s) => s[i] = Some(result),
                Err(_) => failed.store(true, Ordering::Relaxed),
            }
        }
    };
    let panicked = std::thread::scope(|s| {
        let workers: Vec<_> = (0..args.threads.min(jobs.len()))
            .map(|_| s.spawn(worker))
            .collect();
        workers.into_iter().any(|w| w.join().is_err())
    });
    if panicked {
        bail!("a demo-check worker panicked");
    }
    let slots = slots
        .into_inner()
        .map_err(|_| anyhow!("a demo-check worker panicked"))?;
    // Slots left empty were skipped after a failure, whose error is
    // returned here.
    let mut results = Vec::with_capacity(jobs.len());
    for result in slots.into_iter().flatten() {
        results.push(result?);
    }
    if results.len() != jobs.len() {
        bail!("a demo-check episode failed without an error");
    }
    Ok(results)
}

/// The `dexstudio sim` command line that reruns a failed episode.
fn sim_command(args: &DemoCheckArgs, hand: &str, object: &str, f: &Failure) -> String {
    let mut line = format!(
        "dexstudio sim --hand {hand} --object {object} --seed {} --scene-seed {}",
        f.seed, f.scene_seed
    );
    if args.task == Task::Handover {
        line.push_str(" --task handover");
    }
    if args.controller == ControllerKind::Position {
        line.push_str(" --controller position");
    }
    if args.ideal_torque {
        line.push_str(" --ideal-torque");
    }
    line
}

/// The report as text: the table, why each cell below target fails, the
/// totals and the time.
pub fn table(args: &DemoCheckArgs, report: &DemoReport) -> String {
    let padded = table_padded(args, report);
    let mut out = String::with_capacity(padded.len());
    for line in padded.lines() {
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

fn table_padded(args: &DemoCheckArgs, report: &DemoReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let last_scene = |first: u64| first.wrapping_add(report.scenes as u64 - 1);
    let _ = writeln!(
        out,
        "{} · {} on the {} · {} scenes per cell (scene seeds {}–{}, operator seeds {}–{})",
        report.task,
        report.controller,
        if args.ideal_torque {
            "simulator's true torque"
        } else {
            "shipped G_h"
        },
        report.scenes,
        report.scene_seed,
        last_scene(report.scene_seed),
        report.seed,
        last_scene(report.seed),
    );
    let width = report
        .objects
        .iter()
        .map(String::len)
        .chain([6])
        .max()
        .unwrap_or(6)
        + 2;
    let col = report
        .hands
        .iter()
        .map(|h| h.len())
        .chain([format!("{0}/{0}*", report.scenes * report.objects.len()).len()])
        .max()
        .unwrap_or(8)
        + 2;
    let _ = write!(out, "{:width$}", "object");
    for hand in &report.hands {
        let _ = write!(out, "{hand:col$}");
    }
    out.push('\n');
    for object in &report.objects {
        let _ = write!(out, "{object:width$}");
        for hand in &report.hands {
            let text = report.cell(hand, object).map_or_else(String::new, |c| {
                format!(
                    "{}/{}{}",
                    c.successes,
                    c.episodes,
                    if c.below_target { "*" } else { "" }
                )
            });
            let _ = write!(out, "{text:col$}");
        }
        out.push('\n');
    }
    let _ = write!(out, "{:width$}", "total");
    for t in &report.totals {
        let _ = write!(out, "{:col$}", format!("{}/{}", t.successes, t.episodes));
    }
    out.push('\n');
    let targets: Vec<String> = report
        .hands
        .iter()
        .map(|h| match target(h, report.scenes) {
            Some(t) => format!("{h} ≥ {t}/{}", report.scenes),
            None => format!("{h} none"),
        })
        .collect();
    let _ = writeln!(out, "targets: {} (* below)", targets.join(", "));
    let below: Vec<&Cell> = report.cells.iter().filter(|c| c.below_target).collect();
    if !below.is_empty() {
        let _ = writeln!(out, "below target:");
    }
    for c in below {
        let reasons: Vec<String> = c
            .reasons
            .iter()
            .map(|r| format!("{} ×{}", r.reason, r.count))
            .collect();
        let _ = writeln!(
            out,
            "  {} · {} {}/{}: {}",
            c.object,
            c.hand,
            c.successes,
            c.episodes,
            reasons.join(", ")
        );
        if let Some(f) = c.failures.first() {
            let _ = writeln!(
                out,
                "    rerun one: {}",
                sim_command(args, &c.hand, &c.object, f)
            );
        }
    }
    let cells_below: usize = report.totals.iter().map(|t| t.cells_below_target).sum();
    let _ = writeln!(
        out,
        "{}/{} episodes succeeded · {} of {} cells below target · {:.1} s wall, {:.2} episodes/s \
         ({} threads, {:.0}× real time)",
        report.successes,
        report.episodes,
        cells_below,
        report.cells.len(),
        report.wall_s,
        report.episodes_per_s,
        report.threads,
        report.simulated_s / report.wall_s.max(1e-9),
    );
    out
}

/// `dexstudio demo-check`: a measurement, so cells below target do not
/// fail it; bad input does.
pub fn run(args: &DemoCheckArgs) -> Result<()> {
    let report = collect(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(args, &report));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_counts_what_the_scenes_give_one_by_one() {
        let args = DemoCheckArgs::test_args(&["inspire"], &["guava", "egg"], 2);
        let report = collect(&args).unwrap();
        assert_eq!(report.episodes, 4);
        assert_eq!(report.objects, ["guava", "egg"]);
        let text = table(&args, &report);
        for object in ["guava", "egg"] {
            let cell = report.cell("inspire", object).unwrap();
            let mut reasons = Vec::new();
            let mut successes = 0;
            for i in 0..2 {
                let one = run_episode(
                    &args,
                    &Episode {
                        hand: "inspire".into(),
                        object: object_named(object).unwrap(),
                        seed: i,
                        scene_seed: i,
                    },
                )
                .unwrap();
                if one.success {
                    successes += 1;
                } else {
                    reasons.push(one.reason);
                }
            }
            assert_eq!(cell.successes, successes, "{object}");
            assert_eq!(cell.episodes, 2);
            assert_eq!(
                cell.failures.iter().map(|f| &f.reason).collect::<Vec<_>>(),
                reasons.iter().collect::<Vec<_>>()
            );
            assert_eq!(cell.target, Some(2));
            assert_eq!(cell.below_target, successes < 2);
            let row = text
                .lines()
                .find(|l| l.starts_with(object))
                .unwrap_or_else(|| panic!("no {object} row in\n{text}"));
            let mark = if cell.below_target { "*" } else { "" };
            assert!(row.contains(&format!("{successes}/2{mark}")), "{row}");
            if cell.below_target {
                assert!(text.contains(&format!("  {object} · inspire {successes}/2: ")));
            }
        }
        assert!(text.contains("inspire ≥ 2/2"), "{text}");
    }

    #[test]
    fn bad_input_names_the_choices() {
        let err = |args: DemoCheckArgs| format!("{:#}", collect(&args).unwrap_err());
        let e = err(DemoCheckArgs::test_args(
            &["inspire", "nohand"],
            &["egg"],
            1,
        ));
        assert!(
            e.contains("nohand") && e.contains("wuji12") && e.contains("inspire"),
            "{e}"
        );
        let e = err(DemoCheckArgs::test_args(&["inspire"], &["pineapple"], 1));
        assert!(e.contains("pineapple") && e.contains("stacked_cups"), "{e}");
        let e = err(DemoCheckArgs::test_args(&["inspire"], &["egg"], 0));
        assert!(e.contains("--scenes"), "{e}");
        let mut a = DemoCheckArgs::test_args(&["inspire"], &["egg"], 1);
        a.threads = 0;
        assert!(err(a).contains("--threads"));
    }

    #[test]
    fn targets_scale_with_the_scenes() {
        assert_eq!(target("inspire", 20), Some(18));
        assert_eq!(target("wuji", 4), Some(4));
        assert_eq!(target("wuji12", 20), Some(14));
        assert_eq!(target("wuji12", 4), Some(3));
        assert_eq!(target("wuji15", 20), None);
    }

    #[test]
    fn reasons_group_by_their_leading_words() {
        let cases = [
            ("crushed at 3.1 s", "crushed"),
            (
                "never lifted: at most 4 mm above its rest (needs 20 mm)",
                "never lifted",
            ),
            (
                "dropped at 5.2 s in transport, 1.1 s after lifting",
                "dropped in transport",
            ),
            (
                "lifted 25 mm but only for 0.30 s (needs 0.5 s)",
                "lifted … but only",
            ),
            (
                "not carried: 3 mm above its rest when the carry ended",
                "not carried",
            ),
            (
                "lifted 80 mm for 2.1 s, carried, not placed: it ended 40 mm from its rest height",
                "not placed",
            ),
            (
                "lifted 80 mm for 2.1 s, carried, placed 230 mm from the spot (at most 200 mm)",
                "placed … from the spot",
            ),
        ];
        for (reason, group) in cases {
            assert_eq!(reason_group(reason), group, "{reason}");
        }
        let h = histogram(["crushed at 1.0 s", "never lifted: x", "crushed at 2.0 s"]);
        assert_eq!(h[0].reason, "crushed");
        assert_eq!(h[0].count, 2);
        assert_eq!(h[0].example, "crushed at 1.0 s");
        assert_eq!(h[1].reason, "never lifted");
    }
}
