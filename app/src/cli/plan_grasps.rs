//! `dexstudio plan-grasps`: plans the scripted operator's grasp aim for a
//! hand and each object through the session — the shipped G_h, the
//! compliant controller, the latent, the limit guard — on randomised
//! training scenes with seeded operators, and writes the aims TOML
//! (`assets/sim/grasp_aims.toml` for the bundled hands).
//!
//! The search: candidates in the operator's order
//! (`devices::sim::aims::candidate_aims`), each with the hand family's
//! f_d and with object-class alternatives. A candidate is screened on a few
//! training scenes in turn and dropped at its first failure (a trial stops
//! as soon as the judge calls it hopeless); one that passes the screen runs
//! on every confirmation scene. The first confirmed on at least `--accept`
//! of them is the aim; else, after `--max-confirmed` confirmations or the
//! candidates, the best (confirmed successes, then screened). A re-plan
//! starts from the incumbent — the hand's aim for the object in `--out`
//! (else the shipped one) —, which runs on every screening and confirmation
//! scene first: after a change to the pipeline (the latent, R_h, G_h) an aim
//! that still works is kept unless a candidate confirms better. A candidate
//! that would replace the incumbent must then win a play-off against it on
//! `--playoff-scenes` fresh scenes: chosen as the best of many on the same
//! twelve confirmation scenes, its confirmed share is biased upward (the
//! winner's curse), and on fresh scenes it is not. Training
//! scenes are drawn from their own seed range, apart from the scenes
//! `demo-check` measures on.

use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use devices::sim::{GraspAim, ObjectKind, SceneSpec};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use crate::session::SessionConfig;
use crate::session::scripted::run_scripted;
use crate::session::sim::{Cameras, InputSource, SimSetup, SimTask, object_named};

/// First scene seed of the planner's training scenes (`demo-check` measures
/// on seeds from 0).
pub const TRAIN_SCENE_SEED: u64 = 1_000_000;
/// First operator seed of the training trials.
pub const TRAIN_OPERATOR_SEED: u64 = 500;
/// The largest `--scene-offset` (its scenes stay far from overflowing).
pub const MAX_SCENE_OFFSET: usize = 1_000_000_000;

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// A bundled hand, or a URDF file.
    #[arg(long, default_value = retarget::bundled::DEFAULT_HAND)]
    pub hand: String,
    /// Comma-separated objects (default: all ten).
    #[arg(long, value_delimiter = ',')]
    pub objects: Vec<String>,
    /// Screening scenes (and seeded operators): a candidate is dropped at
    /// its first failure on them.
    #[arg(long, default_value_t = 3)]
    pub scenes: usize,
    /// Confirmation scenes, run for each candidate that passes the screen
    /// (0: take the first that passes).
    #[arg(long, default_value_t = 12)]
    pub confirm_scenes: usize,
    /// Share of the confirmation scenes an aim must succeed on to be taken
    /// at once; else the best confirmed one after `--max-confirmed`.
    #[arg(long, default_value_t = 0.9)]
    pub accept: f64,
    /// Candidates confirmed before the search settles for the best.
    #[arg(long, default_value_t = 8)]
    pub max_confirmed: usize,
    /// Give up on an object after this many candidates (the best so far is
    /// kept).
    #[arg(long, default_value_t = 400)]
    pub max_candidates: usize,
    /// Fresh scenes a candidate that would replace the incumbent plays off
    /// against it on (0: no play-off); the winner's planned success is its
    /// play-off share.
    #[arg(long, default_value_t = 12)]
    pub playoff_scenes: usize,
    /// Start after this many candidates (a second pass over the rest).
    #[arg(long, default_value_t = 0)]
    pub skip_candidates: usize,
    /// Shift every training scene (and its operator) by this many: a
    /// re-plan on scenes the incumbents were not chosen on.
    #[arg(long, default_value_t = 0)]
    pub scene_offset: usize,
    /// Draw the candidates from the wider space `task plan-aims` searches
    /// (`devices::sim::aims::search_space`: rolls to ±30°, the part's
    /// centre 4 cm behind to 2 cm past the pinch point and up to 3 cm
    /// across, squeezes 0.8–1.3, f_d 2 / 3.5 / 6 N, in a seeded order)
    /// instead of the operator's own order, less the aims that order has.
    /// Its squeezes and forces are the same for every object: firm for a
    /// fragile one (the egg's screen drops most of them).
    #[arg(long)]
    pub wide: bool,
    /// Replace an aim in `--out` even when its planned success was higher.
    #[arg(long)]
    pub replace: bool,
    /// Control rate of the session, Hz.
    #[arg(long, default_value_t = 20.0)]
    pub rate_hz: f64,
    /// Worker threads (one trial each at a time).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Merge the planned aims into this TOML file (other hands' and objects'
    /// aims in it are kept); without it the TOML goes to stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// The plan of one object.
#[derive(Clone, Debug, Serialize)]
pub struct PlannedObject {
    pub object: String,
    pub gesture: String,
    pub roll_deg: f64,
    pub offset_m: [f64; 3],
    pub squeeze: f64,
    pub force_n: Option<f64>,
    /// Screening scenes passed (the search stops a candidate at its first
    /// failure) of `scenes`.
    pub screened: usize,
    pub scenes: usize,
    /// Confirmation scenes succeeded of `confirm_scenes` (run only for
    /// candidates that passed the screen).
    pub confirmed: usize,
    pub confirm_scenes: usize,
    /// The incumbent (the aim the file or the shipped table had) was kept.
    pub incumbent: bool,
    /// Play-off successes (candidate, incumbent) of `playoff_scenes`, when a
    /// candidate confirmed better than the incumbent.
    pub playoff: Option<(usize, usize)>,
    pub playoff_scenes: usize,
    /// The `--scene-offset` its training scenes were shifted by.
    pub scene_offset: usize,
    /// Candidates tried besides the incumbent.
    pub candidates_tried: usize,
    /// Trial episodes run (incl. those stopped early).
    pub trials: usize,
    pub wall_s: f64,
    #[serde(skip)]
    pub aim: GraspAim,
}

/// The f_d alternatives tried beside the family's default: lighter for a
/// fragile object, firmer for the rest, N.
fn force_options(object: ObjectKind) -> Vec<Option<f64>> {
    if object.spec().crush_force_n.is_some() {
        vec![None, Some(1.2)]
    } else {
        vec![Some(3.5), Some(6.0), None]
    }
}

/// One trial: the aim on training scene `k`; whether it succeeded.
fn trial(hand: &str, object: ObjectKind, aim: GraspAim, k: usize, rate_hz: f64) -> Result<bool> {
    let task = SimTask {
        hand: hand.to_owned(),
        object,
        seed: TRAIN_OPERATOR_SEED + k as u64,
        scene: Some(SceneSpec::draw(object, TRAIN_SCENE_SEED + k as u64)),
        aim: Some(aim),
        ..SimTask::default()
    };
    let setup = SimSetup::build(&task)?;
    let devices = setup.devices(&InputSource::Scripted, Cameras::None)?;
    let mut session = setup.session(
        devices,
        false,
        SessionConfig {
            rate_hz,
            ..SessionConfig::default()
        },
    )?;
    let run = run_scripted(&setup, &mut session, |_, judge| {
        if judge.hopeless() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    Ok(run.verdict.success)
}

/// Successes of `aim` on the training scenes, stopping at the first
/// failure; and the trials run.
fn score(
    hand: &str,
    object: ObjectKind,
    aim: GraspAim,
    scenes: std::ops::Range<usize>,
    rate_hz: f64,
) -> Result<(usize, usize)> {
    let mut won = 0;
    let mut ran = 0;
    for k in scenes {
        ran += 1;
        if !trial(hand, object, aim, k, rate_hz)? {
            break;
        }
        won += 1;
    }
    Ok((won, ran))
}

/// `f` of every item, one thread each, in order.
fn parallel<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> Result<R> + Sync) -> Vec<Result<R>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = items.iter().map(|x| s.spawn(|| f(x))).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a planning trial panicked")))
            })
            .collect()
    })
}

/// The candidates `plan_object` tries for `object`, in order: each aim with
/// each f_d option, after `--skip-candidates`, at most `--max-candidates`.
fn candidates(args: &PlanArgs, object: ObjectKind) -> Vec<GraspAim> {
    let forces = force_options(object);
    let ordered: Vec<GraspAim> = devices::sim::aims::candidate_aims(object)
        .into_iter()
        .flat_map(|aim| {
            forces.iter().map(move |&force| GraspAim {
                force_target_n: force,
                ..aim
            })
        })
        .collect();
    let all = if args.wide {
        // Both spaces build their aims from the same literals: equal aims
        // compare equal.
        devices::sim::aims::search_space(WIDE_SEED)
            .into_iter()
            .filter(|a| !ordered.contains(a))
            .collect()
    } else {
        ordered
    };
    all.into_iter()
        .skip(args.skip_candidates)
        .take(args.max_candidates.max(1))
        .collect()
}

/// The order `--wide` draws its candidates in (`task plan-aims`' default).
const WIDE_SEED: u64 = 7;

/// Plans the aim of `hand` for `object`, starting from `incumbent`.
pub fn plan_object(
    args: &PlanArgs,
    object: ObjectKind,
    incumbent: Option<GraspAim>,
    bar: &ProgressBar,
) -> Result<PlannedObject> {
    let started = std::time::Instant::now();
    let candidates = candidates(args, object);
    let threads = args.threads.max(1);
    // Best so far: (confirmation successes, screening successes, index, aim);
    // index `None` is the incumbent.
    let mut best: Option<(usize, usize, Option<usize>, GraspAim)> = None;
    let mut trials = 0;
    let mut tried = 0;
    let mut confirmed = 0;
    let accept = (args.accept * args.confirm_scenes as f64).ceil() as usize;
    let o = args.scene_offset;
    if o > MAX_SCENE_OFFSET {
        bail!("--scene-offset {o} is past {MAX_SCENE_OFFSET}");
    }
    let mut search = true;
    let mut incumbent_scores = (0, 0);
    if let Some(aim) = incumbent {
        // Every scene, whatever the screen gives: the incumbent is measured,
        // not searched for.
        let scenes: Vec<usize> = (o..o + args.scenes + args.confirm_scenes).collect();
        let results = parallel(&scenes, |k| {
            trial(&args.hand, object, aim, *k, args.rate_hz)
        });
        trials += scenes.len();
        let mut won = 0;
        let mut held_up = 0;
        for (k, r) in scenes.iter().zip(results) {
            let ok = usize::from(r?);
            if *k < o + args.scenes {
                won += ok;
            } else {
                held_up += ok;
            }
        }
        best = Some((held_up, won, None, aim));
        incumbent_scores = (held_up, won);
        search = if args.confirm_scenes == 0 {
            won < args.scenes
        } else {
            held_up < accept
        };
    }
    'search: for batch in candidates.chunks(threads).take_while(|_| search) {
        let scores: Vec<Result<(usize, usize)>> = parallel(batch, |aim| {
            score(&args.hand, object, *aim, o..o + args.scenes, args.rate_hz)
        });
        for (i, (aim, scored)) in batch.iter().zip(scores).enumerate() {
            let (won, ran) = scored?;
            trials += ran;
            let index = Some(args.skip_candidates + tried + i);
            let mut held_up = 0;
            if won == args.scenes && args.confirm_scenes > 0 {
                // Passed the screen: every confirmation scene, in parallel.
                let first = o + args.scenes;
                let scenes: Vec<usize> = (first..first + args.confirm_scenes).collect();
                let results = parallel(&scenes, |k| {
                    trial(&args.hand, object, *aim, *k, args.rate_hz)
                });
                trials += scenes.len();
                for r in results {
                    held_up += usize::from(r?);
                }
                confirmed += 1;
            }
            if best.is_none_or(|(c, w, _, _)| (held_up, won) > (c, w)) {
                best = Some((held_up, won, index, *aim));
            }
        }
        tried += batch.len();
        bar.inc(batch.len() as u64);
        let done = match best {
            Some((_, w, _, _)) if args.confirm_scenes == 0 => w == args.scenes,
            Some((c, _, _, _)) => c >= accept,
            None => false,
        };
        if done || confirmed >= args.max_confirmed {
            break 'search;
        }
    }
    let (mut held_up, mut won, mut index, mut aim) = best.context("no candidate aims")?;
    aim.planned_success = if args.confirm_scenes > 0 {
        held_up as f64 / args.confirm_scenes as f64
    } else {
        won as f64 / args.scenes as f64
    };
    let mut playoff = None;
    if let (Some(old), Some(_)) = (incumbent, index)
        && args.playoff_scenes > 0
    {
        // Fresh scenes, after the screening and confirmation ones: both
        // aims on each, the candidate kept only if it wins more.
        let first = o + args.scenes + args.confirm_scenes;
        let scenes: Vec<usize> = (first..first + args.playoff_scenes).collect();
        let pairs: Vec<(usize, GraspAim)> =
            scenes.iter().flat_map(|&k| [(k, aim), (k, old)]).collect();
        let results = parallel(&pairs, |(k, a)| {
            trial(&args.hand, object, *a, *k, args.rate_hz)
        });
        trials += pairs.len();
        let (mut new_won, mut old_won) = (0, 0);
        for (i, r) in results.into_iter().enumerate() {
            let ok = usize::from(r?);
            if i % 2 == 0 {
                new_won += ok;
            } else {
                old_won += ok;
            }
        }
        playoff = Some((new_won, old_won));
        let n = args.playoff_scenes as f64;
        if new_won > old_won {
            aim.planned_success = new_won as f64 / n;
        } else {
            aim = GraspAim {
                planned_success: old_won as f64 / n,
                ..old
            };
            index = None;
            (held_up, won) = incumbent_scores;
        }
    }
    let v = aim.offset_in_root_m;
    Ok(PlannedObject {
        object: object.name().to_owned(),
        gesture: format!("{:?}", aim.gesture),
        roll_deg: aim.roll_rad.to_degrees(),
        offset_m: [v.x, v.y, v.z],
        squeeze: aim.squeeze,
        force_n: aim.force_target_n,
        screened: won,
        scenes: args.scenes,
        confirmed: held_up,
        confirm_scenes: args.confirm_scenes,
        incumbent: index.is_none(),
        playoff,
        playoff_scenes: args.playoff_scenes,
        scene_offset: o,
        candidates_tried: tried,
        trials,
        wall_s: started.elapsed().as_secs_f64(),
        aim,
    })
}

/// `dexstudio plan-grasps`.
pub fn run(args: &PlanArgs) -> Result<()> {
    if args.scenes == 0 {
        bail!("--scenes must be at least 1");
    }
    let objects: Vec<ObjectKind> = if args.objects.is_empty() {
        ObjectKind::ALL.to_vec()
    } else {
        args.objects
            .iter()
            .map(|o| object_named(o))
            .collect::<Result<_>>()?
    };
    // The file to merge into is checked before the (long) planning.
    let old = match &args.out {
        Some(path) => {
            let old = match std::fs::read_to_string(path) {
                Ok(s) => s,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
                Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
            };
            devices::sim::aims::merge_aims_toml(&old, &[], true)
                .with_context(|| format!("{} is not an aims file", path.display()))?;
            Some(old)
        }
        None => None,
    };
    let hand_name = SimTask {
        hand: args.hand.clone(),
        ..SimTask::default()
    };
    // Fails early, naming the hands, when the hand does not load.
    hand_name.load_hand()?;
    let hand_name = hand_name.hand_name();
    let counts: Vec<usize> = objects.iter().map(|&o| candidates(args, o).len()).collect();
    let bar = ProgressBar::new(counts.iter().sum::<usize>() as u64).with_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} candidates (at most) · {msg} · {elapsed}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut planned = Vec::new();
    for (i, &object) in objects.iter().enumerate() {
        bar.set_message(format!("{} ({}/{})", object.name(), i + 1, objects.len()));
        bar.set_position(counts[..i].iter().sum::<usize>() as u64);
        let incumbent = match &old {
            Some(old) => devices::sim::aims::aim_in(old, &hand_name, object),
            None => devices::sim::aims::shipped_aim(&hand_name, object),
        };
        let p = plan_object(args, object, incumbent, &bar)
            .with_context(|| format!("planning {} for the {}", hand_name, object.name()))?;
        bar.suspend(|| {
            eprintln!(
                "{} · {}: screen {}/{}, confirmed {}/{} with {}{} after {} candidates{} ({} trials, \
                 {:.0} s)",
                hand_name,
                p.object,
                p.screened,
                p.scenes,
                p.confirmed,
                p.confirm_scenes,
                if p.incumbent { "the incumbent " } else { "" },
                crate::cli::aim_text(&p.gesture, p.roll_deg, p.offset_m, p.squeeze, p.force_n),
                p.candidates_tried,
                p.playoff.map_or_else(String::new, |(c, i)| format!(
                    ", play-off {c} vs the incumbent's {i} of {}",
                    p.playoff_scenes
                )),
                p.trials,
                p.wall_s
            );
        });
        planned.push(p);
    }
    bar.finish_and_clear();
    let aims: Vec<(String, ObjectKind, GraspAim)> = objects
        .iter()
        .zip(&planned)
        .map(|(o, p)| (hand_name.clone(), *o, p.aim))
        .collect();
    match (&args.out, &old) {
        (Some(path), Some(old)) => {
            let merged = devices::sim::aims::merge_aims_toml(old, &aims, !args.replace)
                .with_context(|| format!("{} is not an aims file", path.display()))?;
            std::fs::write(path, merged).with_context(|| format!("writing {}", path.display()))?;
        }
        _ if !args.json => print!("{}", devices::sim::aims::aims_to_toml(&aims)),
        _ => {}
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&planned)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn args(out: Option<PathBuf>) -> PlanArgs {
        PlanArgs {
            hand: "inspire".into(),
            objects: vec!["guava".into()],
            scenes: 1,
            confirm_scenes: 2,
            accept: 0.9,
            max_confirmed: 2,
            max_candidates: 4,
            skip_candidates: 0,
            scene_offset: 0,
            wide: false,
            playoff_scenes: 0,
            replace: true,
            rate_hz: 20.0,
            threads: 2,
            out,
            json: true,
        }
    }

    /// A small real plan through the session: the chosen aim is one of the
    /// candidates, its score is what the session gives it again, and the
    /// merged file keeps the other entries.
    #[test]
    fn plans_through_the_session_and_merges_into_the_aims_file() {
        let bar = ProgressBar::hidden();
        let a = args(None);
        let p = plan_object(&a, ObjectKind::Guava, None, &bar).unwrap();
        assert!(!p.incumbent);
        assert!(p.candidates_tried >= 1 && p.candidates_tried <= 4);
        assert!(p.trials >= 1 && p.screened <= 1 && p.confirmed <= 2);
        let again = score("inspire", ObjectKind::Guava, p.aim, 0..1, 20.0).unwrap();
        assert_eq!(again.0, p.screened, "a trial repeats");
        if p.screened == 1 {
            let confirmed = (1..3)
                .filter(|k| trial("inspire", ObjectKind::Guava, p.aim, *k, 20.0).unwrap())
                .count();
            assert_eq!(confirmed, p.confirmed);
        }
        // `--scene-offset` measures the incumbent on shifted scenes.
        let shifted = PlanArgs {
            scene_offset: 40,
            max_candidates: 1,
            ..args(None)
        };
        let q = plan_object(&shifted, ObjectKind::Guava, Some(p.aim), &bar).unwrap();
        let on =
            |k: usize| usize::from(trial("inspire", ObjectKind::Guava, p.aim, k, 20.0).unwrap());
        assert_eq!(q.scene_offset, 40);
        if q.incumbent {
            assert_eq!((q.screened, q.confirmed), (on(40), on(41) + on(42)));
        }

        let dir = std::env::temp_dir().join(format!("dexstudio-plan-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("aims.toml");
        let shipped = include_str!("../../../assets/sim/grasp_aims.toml");
        std::fs::write(&file, shipped).unwrap();
        run(&args(Some(file.clone()))).unwrap();
        let merged = std::fs::read_to_string(&file).unwrap();
        // The shipped guava aim is the incumbent: measured on every scene
        // and kept unless a candidate confirmed on more of them.
        let incumbent = devices::sim::aims::shipped_aim("inspire", ObjectKind::Guava).unwrap();
        let planned = devices::sim::aims::aim_in(&merged, "inspire", ObjectKind::Guava).unwrap();
        let incumbent_held = (1..3)
            .filter(|k| trial("inspire", ObjectKind::Guava, incumbent, *k, 20.0).unwrap())
            .count();
        if incumbent_held == 2 {
            assert_eq!(
                (planned.gesture, planned.offset_in_root_m),
                (incumbent.gesture, incumbent.offset_in_root_m)
            );
            assert_eq!(planned.planned_success, 1.0);
        }
        let n = |s: &str| s.matches("[[aim]]").count();
        assert_eq!(n(&merged), n(shipped), "one entry replaced, none added");
        assert!(merged.contains("hand = \"wuji\""), "other hands kept");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A candidate that confirms better than the incumbent must then beat
    /// it on fresh scenes; the aim kept carries its play-off share.
    #[test]
    fn a_candidate_replaces_the_incumbent_only_by_winning_a_playoff() {
        let bar = ProgressBar::hidden();
        let mut a = args(None);
        a.playoff_scenes = 2;
        a.max_candidates = 40;
        let good = devices::sim::aims::shipped_aim("inspire", ObjectKind::Guava).unwrap();
        // An incumbent that cannot grasp: aimed 15 cm beside the object.
        let bad = GraspAim {
            offset_in_root_m: good.offset_in_root_m + nalgebra::Vector3::new(0.15, 0.0, 0.0),
            ..good
        };
        let p = plan_object(&a, ObjectKind::Guava, Some(bad), &bar).unwrap();
        // The play-off scenes follow the screening and confirmation ones.
        let wins = |aim: GraspAim| {
            (3..5)
                .filter(|k| trial("inspire", ObjectKind::Guava, aim, *k, 20.0).unwrap())
                .count()
        };
        // Some candidate in the first 40 confirms better than an aim that
        // misses the object: the play-off runs.
        let (candidate, incumbent) = p.playoff.expect("a play-off");
        assert_eq!(incumbent, wins(bad));
        assert_eq!(p.incumbent, candidate <= incumbent);
        if !p.incumbent {
            assert_eq!(candidate, wins(p.aim));
        }
        let kept = if p.incumbent { incumbent } else { candidate };
        assert_eq!(p.aim.planned_success, kept as f64 / 2.0);
    }

    /// `--wide` draws from the wider space, none of them an aim of the
    /// operator's own order, and honours the skip and the cap.
    #[test]
    fn the_wide_space_adds_aims_the_ordered_one_lacks() {
        let ordered = candidates(
            &PlanArgs {
                max_candidates: 100_000,
                ..args(None)
            },
            ObjectKind::Marker,
        );
        let wide = PlanArgs {
            wide: true,
            max_candidates: 50,
            skip_candidates: 10,
            ..args(None)
        };
        let w = candidates(&wide, ObjectKind::Marker);
        assert_eq!(w.len(), 50);
        assert!(w.iter().all(|a| !ordered.contains(a)));
        let all = devices::sim::aims::search_space(WIDE_SEED);
        assert!(w.iter().all(|a| all.contains(a)));
    }

    #[test]
    fn bad_input_is_named() {
        let mut a = args(None);
        a.scenes = 0;
        assert!(run(&a).unwrap_err().to_string().contains("--scenes"));
        let mut a = args(None);
        a.objects = vec!["pineapple".into()];
        let e = run(&a).unwrap_err().to_string();
        assert!(e.contains("pineapple") && e.contains("egg"), "{e}");
        let mut a = args(None);
        a.hand = "nohand".into();
        assert!(format!("{:#}", run(&a).unwrap_err()).contains("nohand"));
        let dir = std::env::temp_dir().join(format!("dexstudio-plan-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("bad.toml");
        std::fs::write(&file, "this is = not [an aims file").unwrap();
        let e = format!("{:#}", run(&args(Some(file))).unwrap_err());
        assert!(e.contains("bad.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
