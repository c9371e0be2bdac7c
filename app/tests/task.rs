#![allow(clippy::unwrap_used, clippy::expect_used)]
//! A long-horizon task end to end through the session: star fruit into the
//! basket with the inspire hand on one randomised scene, the machine's
//! transitions and their causes recorded on `/task/phase`, the phases
//! judged from world truth; the steady grasp holds the fruit through the
//! transport (slip measured relative to the hand, no crush).

use dexstudio::task::{EpisodeConfig, TaskSpec, run_episode};
use recorder::EpisodeReader;
use recorder::schema::{topic, v1};

#[test]
fn starfruit_into_the_basket_through_the_machine_recorded() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let dir = std::env::temp_dir().join(format!("dexstudio-task-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("starfruit.mcap");
    let _ = std::fs::remove_file(&path);
    let run = run_episode(
        &spec,
        &hand,
        &EpisodeConfig {
            record: Some(&path),
            ..EpisodeConfig::scripted(3, 20.0)
        },
    )
    .unwrap();
    assert!(run.success, "{run:#?}");
    assert_eq!(run.machine, "done");
    assert!(!run.crushed);
    // The steady grasp kept the fruit in the hand through transport (it
    // moved less than the judge's drop mark relative to the hand).
    let transport = &run.phases[1];
    assert!(
        transport.slip_m < dexstudio::task::judge::DROP_SLIP_M,
        "slip {} m",
        transport.slip_m
    );
    let mut r = EpisodeReader::open(&path).unwrap();
    let phases: Vec<(String, String, String)> = r
        .read_topic::<v1::TaskPhase>(topic::PHASE)
        .unwrap()
        .into_iter()
        .map(|(_, p)| (p.from, p.phase, p.cause))
        .collect();
    let names: Vec<&str> = phases.iter().map(|(_, to, _)| to.as_str()).collect();
    assert_eq!(
        names,
        ["reach_lift", "transport", "place", "done"],
        "{phases:?}"
    );
    assert_eq!(phases[1].0, "reach_lift");
    assert_eq!(phases[1].2, "grasp established, at the lift keypoint");
    assert_eq!(phases[2].2, "at the keypoint");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_same_scene_gives_the_same_episode() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let hand = retarget::bundled::find("inspire").unwrap().load().unwrap();
    let config = EpisodeConfig::scripted(5, 20.0);
    let a = run_episode(&spec, &hand, &config).unwrap();
    let b = run_episode(&spec, &hand, &config).unwrap();
    let times = |r: &dexstudio::task::TaskRun| {
        r.transitions
            .iter()
            .map(|t| (t.to.clone(), t.t_s))
            .collect::<Vec<_>>()
    };
    assert_eq!(times(&a), times(&b));
    assert_eq!(a.keypoints, b.keypoints);
}

/// The pyramid's middle reach is planned again when its phase begins: the
/// top cup's grasp drags the middle cup off where the grounding saw it
/// (wuji, scene 1: 1.4 cm), and the re-planned reach lifts it where it lies.
#[test]
fn a_later_reach_is_planned_again_from_where_its_part_lies() {
    let spec = TaskSpec::load("cup-pyramid").unwrap();
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let run = run_episode(&spec, &hand, &EpisodeConfig::scripted(1, 20.0)).unwrap();
    assert_eq!(run.replanned.len(), 1, "{:?}", run.replanned);
    let (phase, moved_m) = &run.replanned[0];
    assert_eq!(phase, "reach_lift_middle");
    assert!(*moved_m > 0.01, "the middle cup moved {moved_m} m");
    let middle = run
        .phases
        .iter()
        .find(|p| p.phase == "reach_lift_middle")
        .unwrap();
    assert!(middle.success, "{middle:?}");
    // The first reach is the grounding's: never re-planned.
    assert!(run.replanned.iter().all(|(p, _)| p != "reach_lift_top"));
    // Where every cup ended is reported.
    assert_eq!(run.bodies_final_m.len(), 3, "{:?}", run.bodies_final_m);
}

/// The bun handed to the person (wuji, scene 0): the person's pull slides
/// the bun out of the light grip before β leaves 0 (the pull stays under
/// F_d = 8 N), the hand reads the grasp clearing after the pull and ends
/// the phase as taken: it opens and retreats, and the judge finds the bun
/// in the person's hand.
#[test]
fn the_person_takes_the_bun_and_the_hand_lets_go() {
    let spec = TaskSpec::load("bun-handover").unwrap();
    let hand = retarget::bundled::find("wuji").unwrap().load().unwrap();
    let run = run_episode(&spec, &hand, &EpisodeConfig::scripted(0, 20.0)).unwrap();
    assert!(run.success, "{run:#?}");
    assert_eq!(run.machine, "done");
    let last = run.transitions.last().unwrap();
    assert_eq!(last.from, "handover");
    assert_eq!(last.cause, dexstudio::task::primitives::handover::TAKEN);
    let handover = run.phases.iter().find(|p| p.phase == "handover").unwrap();
    assert!(handover.reason.starts_with("received"), "{handover:?}");
    assert!(handover.measured.peak_pull_n > 1.0, "{handover:?}");
}
