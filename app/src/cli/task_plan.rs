//! `dexstudio task plan-aims`: a reach-and-lift phase's grasp aim for one
//! hand, searched over candidate aims by running the whole task on
//! training scenes (scene seeds of their own, apart from the ones a report
//! measures on). Each candidate is ranked by the episodes it completes,
//! then by the phases passed over all its episodes, then by how little the
//! phase knocked the other objects (`others_moved_m`, median): a cup taken
//! off a pile must leave the pile standing. The best few of that ranking
//! then run on validation scenes of their own (`--validate-episodes`): a
//! ranking among many candidates on one set of scenes favours the ones
//! those scenes happen to suit, so the aim printed is the finalist that
//! completes the most validation episodes (ties by the training rank).
//! Prints the ranking and that aim as the task file's `[[phase.aim]]`
//! block.

use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use clap::Args;
use devices::sim::GraspAim;
use devices::sim::aims::gesture_name;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use toml::Spanned;

use crate::task::spec::{AimSpec, PrimitiveKind};
use crate::task::{EpisodeConfig, TaskSpec, run_episode};

#[derive(Debug, Args)]
pub struct PlanAimsArgs {
    /// A bundled task or a task file.
    #[arg(long)]
    pub task: String,
    /// A bundled hand, or a URDF file.
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND)]
    pub hand: String,
    /// The reach_lift phase to plan the aim of (by name).
    #[arg(long)]
    pub phase: String,
    /// Candidate aims to try (drawn from the search space in a seeded
    /// order; the phase's present aim for the hand, if any, comes first).
    #[arg(long, default_value_t = 40)]
    pub candidates: usize,
    /// Training episodes per candidate.
    #[arg(long, default_value_t = 8)]
    pub episodes: usize,
    /// Scene seed of the first training episode (keep it apart from the
    /// scenes you report on: `task run` defaults to 0–9).
    #[arg(long, default_value_t = 100)]
    pub scene_seed: u64,
    /// Seeds the candidates' order.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// The best this many of the training ranking run on the validation
    /// scenes.
    #[arg(long, default_value_t = 4)]
    pub finalists: usize,
    /// Validation episodes per finalist (0: no validation, the training
    /// ranking's first is the best).
    #[arg(long, default_value_t = 40)]
    pub validate_episodes: usize,
    /// Scene seed of the first validation episode (refused if the range
    /// overlaps the training scenes; keep it apart from the reported 0–9
    /// too).
    #[arg(long, default_value_t = 200_000)]
    pub validate_seed: u64,
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    /// Worker threads (one candidate each at a time).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    #[arg(long)]
    pub json: bool,
}

/// One candidate's training record.
#[derive(Clone, Debug, Serialize)]
pub struct CandidateScore {
    pub gesture: &'static str,
    pub roll_deg: f64,
    pub offset_m: [f64; 3],
    pub squeeze: f64,
    pub force_n: Option<f64>,
    /// The phase's lift while closing for the hand (kept from the task
    /// file; not searched), m.
    pub lift_while_closing_m: f64,
    /// Episodes every phase of which succeeded.
    pub successes: usize,
    /// Per phase: successes.
    pub phase_successes: Vec<usize>,
    /// The planned phase's median `others_moved_m`, m.
    pub knocked_m: f64,
    /// Episodes completed on the validation scenes (finalists only).
    pub validated: Option<usize>,
}

impl CandidateScore {
    fn rank_key(&self) -> (usize, usize, i64) {
        (
            self.successes,
            self.phase_successes.iter().sum(),
            -((self.knocked_m * 1e6).round() as i64),
        )
    }

    /// The task file's block for this aim.
    pub fn toml_block(&self, hand: &str) -> String {
        let force = self
            .force_n
            .map_or_else(String::new, |f| format!("force_n = {f:?}\n"));
        let early = if self.lift_while_closing_m > 0.0 {
            format!("lift_while_closing_m = {:?}\n", self.lift_while_closing_m)
        } else {
            String::new()
        };
        format!(
            "[[phase.aim]]\nhand = \"{hand}\"\ngesture = \"{}\"\nroll_deg = {:?}\n\
             offset_m = [{:?}, {:?}, {:?}]\nsqueeze = {:?}\n{force}{early}",
            self.gesture,
            self.roll_deg,
            self.offset_m[0],
            self.offset_m[1],
            self.offset_m[2],
            self.squeeze,
        )
    }
}

/// The search, best first.
#[derive(Clone, Debug, Serialize)]
pub struct PlanAimsReport {
    pub task: String,
    pub hand: String,
    pub phase: String,
    pub phases: Vec<String>,
    pub scene_seeds: [u64; 2],
    /// The validation scenes (none without validation).
    pub validate_seeds: Option<[u64; 2]>,
    /// Training ranking, best first.
    pub ranked: Vec<CandidateScore>,
    /// The aim to ship: the finalist best on the validation scenes (the
    /// training ranking's first without validation).
    pub best: Option<CandidateScore>,
}

fn aim_spec(hand: &str, aim: &GraspAim, lift_while_closing_m: f64) -> AimSpec {
    let v = aim.offset_in_root_m;
    AimSpec {
        hand: Spanned::new(0..0, hand.to_owned()),
        gesture: Spanned::new(0..0, gesture_name(aim.gesture).to_owned()),
        roll_deg: aim.roll_rad.to_degrees(),
        offset_m: [v.x, v.y, v.z],
        squeeze: aim.squeeze,
        force_n: aim.force_target_n,
        lift_while_closing_m,
    }
}

/// Runs the search.
pub fn plan_aims(args: &PlanAimsArgs, bar: &ProgressBar) -> Result<PlanAimsReport> {
    if args.candidates == 0 || args.episodes == 0 || args.threads == 0 {
        bail!("--candidates, --episodes and --threads must be at least 1");
    }
    let spec =
        TaskSpec::load(&args.task).with_context(|| format!("loading the task {}", args.task))?;
    let index = spec
        .phases
        .iter()
        .position(|p| p.name == args.phase)
        .with_context(|| {
            let names: Vec<&str> = spec.phases.iter().map(|p| p.name.as_str()).collect();
            format!(
                "no phase {:?} in {} (phases: {})",
                args.phase,
                spec.name,
                names.join(", ")
            )
        })?;
    if spec.phases[index].primitive != PrimitiveKind::ReachLift {
        bail!(
            "phase {:?} is not a reach_lift: only a reach plans an aim",
            args.phase
        );
    }
    let hand = crate::session::sim::SimTask {
        hand: args.hand.clone(),
        ..Default::default()
    }
    .load_hand()?;
    let mut aims = Vec::with_capacity(args.candidates);
    if let Some(present) = spec.phases[index].aim_for(&hand.name) {
        aims.push(present);
    }
    aims.extend(devices::sim::aims::search_space(args.seed));
    aims.truncate(args.candidates);
    let seeds = crate::cli::seed_range(args.scene_seed, args.episodes)?;
    let validate_seeds = (args.validate_episodes > 0 && args.finalists > 0)
        .then(|| crate::cli::seed_range(args.validate_seed, args.validate_episodes))
        .transpose()?;
    if let Some(v) = &validate_seeds
        && v.start() <= seeds.end()
        && seeds.start() <= v.end()
    {
        bail!(
            "the validation scenes {}–{} overlap the training scenes {}–{}",
            v.start(),
            v.end(),
            seeds.start(),
            seeds.end()
        );
    }
    let finalists = if validate_seeds.is_some() {
        args.finalists.min(aims.len())
    } else {
        0
    };
    bar.set_length((aims.len() + finalists) as u64);
    let lift = spec.phases[index].lift_while_closing_m(&hand.name);
    let run_one =
        |aim: &GraspAim, seeds: &std::ops::RangeInclusive<u64>| -> Result<CandidateScore> {
            let mut s = spec.clone();
            let phase = &mut s.phases[index];
            phase.aim.retain(|a| a.hand.get_ref() != &hand.name);
            phase.aim.push(aim_spec(&hand.name, aim, lift));
            let mut score = CandidateScore {
                gesture: gesture_name(aim.gesture),
                // Degrees back from radians, to the µ° a file writes.
                roll_deg: (aim.roll_rad.to_degrees() * 1e6).round() / 1e6,
                offset_m: aim.offset_in_root_m.into(),
                squeeze: aim.squeeze,
                force_n: aim.force_target_n,
                lift_while_closing_m: lift,
                successes: 0,
                phase_successes: vec![0; s.phases.len()],
                knocked_m: 0.0,
                validated: None,
            };
            let mut knocked = Vec::with_capacity(seeds.clone().count());
            for scene_seed in seeds.clone() {
                let config = EpisodeConfig::scripted(scene_seed, args.rate_hz);
                let run = run_episode(&s, &hand, &config)
                    .with_context(|| format!("{} on scene {scene_seed}", s.name))?;
                score.successes += usize::from(run.success);
                for (k, p) in run.phases.iter().enumerate() {
                    score.phase_successes[k] += usize::from(p.success);
                }
                knocked.push(run.phases[index].measured.others_moved_m);
            }
            knocked.sort_by(f64::total_cmp);
            score.knocked_m = knocked.get(knocked.len() / 2).copied().unwrap_or(0.0);
            Ok(score)
        };
    let all: Vec<usize> = (0..aims.len()).collect();
    let mut scored = score_in_parallel(args.threads, &all, bar, |i| run_one(&aims[i], &seeds))?;
    // Best first; ties in candidate order.
    scored.sort_by(|(i, a), (j, b)| b.rank_key().cmp(&a.rank_key()).then(i.cmp(j)));
    let best = match &validate_seeds {
        Some(v) => {
            let top: Vec<usize> = scored.iter().take(finalists).map(|(i, _)| *i).collect();
            let checked = score_in_parallel(args.threads, &top, bar, |i| run_one(&aims[i], v))?;
            for (i, c) in checked {
                if let Some((_, s)) = scored.iter_mut().find(|(j, _)| *j == i) {
                    s.validated = Some(c.successes);
                }
            }
            // The most validation episodes; ties by the training rank
            // (the first of the finalists in `scored` order wins).
            let mut best: Option<&CandidateScore> = None;
            for (_, s) in scored.iter().take(finalists) {
                if best.is_none_or(|b| s.validated > b.validated) {
                    best = Some(s);
                }
            }
            best.cloned()
        }
        None => scored.first().map(|(_, s)| s.clone()),
    };
    Ok(PlanAimsReport {
        task: spec.name.clone(),
        hand: hand.name.clone(),
        phase: args.phase.clone(),
        phases: spec.phases.iter().map(|p| p.name.clone()).collect(),
        scene_seeds: [*seeds.start(), *seeds.end()],
        validate_seeds: validate_seeds.map(|v| [*v.start(), *v.end()]),
        ranked: scored.into_iter().map(|(_, s)| s).collect(),
        best,
    })
}

/// `score` for each of `items` on `threads` workers, one item each at a
/// time; each result with its item, in no particular order.
fn score_in_parallel(
    threads: usize,
    items: &[usize],
    bar: &ProgressBar,
    score: impl Fn(usize) -> Result<CandidateScore> + Sync,
) -> Result<Vec<(usize, CandidateScore)>> {
    let next = AtomicUsize::new(0);
    let results: Vec<Result<(usize, CandidateScore)>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.min(items.len()))
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&i) = items.get(k) else { break };
                        mine.push(score(i).map(|s| (i, s)));
                        bar.inc(1);
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    let mut scored = Vec::with_capacity(results.len());
    for r in results {
        scored.push(r?);
    }
    if scored.len() != items.len() {
        bail!("a worker thread panicked");
    }
    Ok(scored)
}

pub fn run(args: &PlanAimsArgs) -> Result<()> {
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0)
    };
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} candidates, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{} · {} · {}", args.task, args.hand, args.phase));
    let report = plan_aims(args, &bar)?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{} · {} · {}: {} candidates on training scenes {}–{} (phases: {})",
        report.task,
        report.hand,
        report.phase,
        report.ranked.len(),
        report.scene_seeds[0],
        report.scene_seeds[1],
        report.phases.join(", ")
    );
    let valid_head = match report.validate_seeds {
        Some([a, b]) => {
            let n = report
                .ranked
                .iter()
                .filter(|c| c.validated.is_some())
                .count();
            println!(
                "validation: the first {n} on scenes {a}–{b} ({} each)",
                b.saturating_sub(a).saturating_add(1)
            );
            "  valid"
        }
        None => "",
    };
    println!("rank  done  per phase               knocked{valid_head}  aim");
    for (k, c) in report.ranked.iter().take(8).enumerate() {
        let valid = match (report.validate_seeds, c.validated) {
            (None, _) => String::new(),
            (Some(_), Some(v)) => format!("  {v:>5}"),
            (Some(_), None) => "      –".to_owned(),
        };
        println!(
            "{:>4}  {:>4}  {:<22}  {:>5.0} mm{valid}  {}",
            k + 1,
            c.successes,
            format!("{:?}", c.phase_successes),
            c.knocked_m * 1e3,
            crate::cli::aim_text(c.gesture, c.roll_deg, c.offset_m, c.squeeze, c.force_n)
        );
    }
    if let Some(best) = &report.best {
        let why = if report.validate_seeds.is_some() {
            "the finalist best on the validation scenes"
        } else {
            "the training ranking's first"
        };
        println!(
            "\nthe best ({why}), for the phase {:?} in the task file:\n{}",
            report.phase,
            best.toml_block(&report.hand)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use devices::sim::aims::gesture_from_name;

    use super::*;

    fn args() -> PlanAimsArgs {
        PlanAimsArgs {
            task: "starfruit-basket".into(),
            hand: "inspire".into(),
            phase: "reach_lift".into(),
            candidates: 3,
            episodes: 1,
            scene_seed: 100,
            seed: 7,
            finalists: 2,
            validate_episodes: 1,
            validate_seed: 200_000,
            rate_hz: 20.0,
            threads: 2,
            json: false,
        }
    }

    /// Each candidate is scored by running the task with it, the present
    /// aim first; the ranking is the scores' order; the best's block reads
    /// back as the aim it scored.
    #[test]
    fn candidates_are_scored_by_running_the_task_and_ranked() {
        let a = args();
        let r = plan_aims(&a, &ProgressBar::hidden()).unwrap();
        assert_eq!(r.ranked.len(), 3);
        assert_eq!(r.phases, ["reach_lift", "transport", "place"]);
        for w in r.ranked.windows(2) {
            assert!(w[0].rank_key() >= w[1].rank_key());
        }
        // The two finalists ran on the validation scene, the third did
        // not; the best is the finalist that completed most there.
        assert_eq!(r.validate_seeds, Some([200_000, 200_000]));
        let validated: Vec<Option<usize>> = r.ranked.iter().map(|c| c.validated).collect();
        assert!(validated[0].is_some() && validated[1].is_some() && validated[2].is_none());
        let best = r.best.as_ref().unwrap();
        assert_eq!(best.validated, validated.iter().copied().max().flatten());
        // Re-run the best through `task run`'s path: the same verdicts.
        let best = &r.ranked[0];
        let mut spec = TaskSpec::load(&a.task).unwrap();
        let block = best.toml_block("inspire");
        assert!(
            block.starts_with("[[phase.aim]]\nhand = \"inspire\""),
            "{block}"
        );
        let aim = GraspAim {
            gesture: gesture_from_name(best.gesture).unwrap(),
            roll_rad: best.roll_deg.to_radians(),
            offset_in_root_m: best.offset_m.into(),
            squeeze: best.squeeze,
            force_target_n: best.force_n,
            planned_success: 0.0,
        };
        spec.phases[0].aim = vec![aim_spec("inspire", &aim, best.lift_while_closing_m)];
        let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
        let run = run_episode(&spec, &hand, &EpisodeConfig::scripted(100, 20.0)).unwrap();
        let per_phase: Vec<usize> = run.phases.iter().map(|p| usize::from(p.success)).collect();
        assert_eq!(per_phase, best.phase_successes);
    }

    #[test]
    fn validation_scenes_must_be_apart_from_the_training_ones() {
        let mut a = args();
        a.episodes = 4;
        a.validate_seed = 103;
        let e = plan_aims(&a, &ProgressBar::hidden())
            .unwrap_err()
            .to_string();
        assert!(e.contains("overlap the training scenes 100–103"), "{e}");
    }

    #[test]
    fn a_phase_that_is_not_a_reach_or_not_there_is_refused() {
        let mut a = args();
        a.phase = "transport".into();
        let e = plan_aims(&a, &ProgressBar::hidden())
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a reach_lift"), "{e}");
        a.phase = "nope".into();
        let e = plan_aims(&a, &ProgressBar::hidden())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no phase \"nope\"") && e.contains("reach_lift, transport, place"),
            "{e}"
        );
    }
}
