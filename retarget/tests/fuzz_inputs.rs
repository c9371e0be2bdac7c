//! Fuzzing the hand inputs (issue 25): real URDFs (bundled and vendor) and
//! finger mappings, mutated at random — bytes deleted, duplicated and
//! flipped, numbers swapped for NaN, inf, huge or negative values, elements
//! duplicated or nested deep, files truncated — must give a clear error
//! naming the file or a hand that is sound: finite limits, fingers of real
//! length, finite kinematics. Nothing may panic, abort or run away.
//!
//! Seeded and reproducible: each case prints nothing unless it fails, then
//! names its seed. `FUZZ_CASES=N` (default 200 per harness) runs longer;
//! `FUZZ_SEED=S` replays from one seed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use retarget::{FingerMapping, Hand, HandModel, bundled};

const FILE: &str = "fuzzed.urdf";
const MAP: &str = "fuzzed.toml";

fn cases() -> u64 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200)
}

fn first_seed() -> u64 {
    std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_2025)
}

/// xorshift64*: no dependency, the same sequence everywhere.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const HOSTILE_NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "-1",
    "0",
    "1e-300",
    "",
    "1e",
    "0x10",
    "99999999999999999999",
    "-0",
];

/// Every URDF the project ships plus the vendor ones that are present.
fn corpus() -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = bundled::HANDS
        .iter()
        .map(|h| (h.urdf_path.to_owned(), h.urdf.to_owned()))
        .collect();
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/hands");
    if let Ok(dirs) = std::fs::read_dir(&shared) {
        let mut paths: Vec<PathBuf> = dirs
            .flatten()
            .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "urdf"))
            .collect();
        paths.sort();
        for p in paths {
            if let Ok(text) = std::fs::read_to_string(&p) {
                out.push((p.display().to_string(), text));
            }
        }
    }
    out
}

/// Positions of numbers in attribute values (digits, sign, dot, exponent).
fn number_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) {
            let start = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            let mut end = i;
            while end < b.len() && (b[end].is_ascii_digit() || b"+-.eE".contains(&b[end])) {
                end += 1;
            }
            spans.push((start, end));
            i = end;
        } else {
            i += 1;
        }
    }
    spans
}

/// One to four random edits of one kind or another.
fn mutate(rng: &mut Rng, text: &str) -> Vec<u8> {
    let mut b = text.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        if b.is_empty() {
            break;
        }
        let at = rng.below(b.len());
        match rng.below(9) {
            0 => {
                let n = 1 + rng.below(64);
                b.drain(at..(at + n).min(b.len()));
            }
            1 => {
                // Duplicate a range (often a whole element or more).
                let n = 1 + rng.below(2000);
                let chunk = b[at..(at + n).min(b.len())].to_vec();
                let to = rng.below(b.len());
                b.splice(to..to, chunk);
            }
            2 => b[at] ^= 1 << rng.below(8),
            3 => b[at] = b"<>/\"'=&;!?- \n\0"[rng.below(14)],
            4 | 5 => {
                // A number becomes something hostile.
                let spans = number_spans(&b);
                if spans.is_empty() {
                    continue;
                }
                let (start, end) = spans[rng.below(spans.len())];
                let with = HOSTILE_NUMBERS[rng.below(HOSTILE_NUMBERS.len())];
                b.splice(start..end, with.bytes());
            }
            6 => b.truncate(at),
            7 => {
                // Nest deep at a random place.
                let depth = rng.below(200);
                let deep = format!("{}{}", "<n>".repeat(depth), "</n>".repeat(depth));
                b.splice(at..at, deep.into_bytes());
            }
            _ => {
                // Rename something: a link or joint name loses a character.
                let pat = b"name=\"";
                if let Some(p) = b[at..].windows(pat.len()).position(|w| w == pat) {
                    let q = at + p + pat.len();
                    if q < b.len() {
                        b.remove(q);
                    }
                }
            }
        }
    }
    b
}

/// What a loaded model and hand must satisfy.
fn check_hand(text: &str) -> Result<(), String> {
    let model = match HandModel::from_urdf_str(text, Path::new(FILE)) {
        Ok(m) => m,
        Err(e) => {
            let msg = e.to_string();
            return if msg.contains(FILE) {
                Ok(())
            } else {
                Err(format!("error without the file name: {msg}"))
            };
        }
    };
    for d in &model.dofs {
        if !(d.lower.is_finite() && d.upper.is_finite() && d.lower <= d.upper) {
            return Err(format!(
                "dof {} has bounds [{}, {}]",
                d.name, d.lower, d.upper
            ));
        }
        if !(d.effort_limit.is_finite() && d.effort_limit >= 0.0) {
            return Err(format!("dof {} effort {}", d.name, d.effort_limit));
        }
    }
    for l in &model.links {
        if let Some(i) = &l.inertial
            && !(i.mass_kg.is_finite() && i.mass_kg > 0.0)
        {
            return Err(format!("link {} mass {}", l.name, i.mass_kg));
        }
    }
    let hand = match Hand::new(model, None, Path::new(FILE)) {
        Ok(h) => h,
        Err(e) => {
            let msg = e.to_string();
            return if msg.contains(FILE) {
                Ok(())
            } else {
                Err(format!("hand error without the file name: {msg}"))
            };
        }
    };
    if !(hand.human_to_robot_scale.is_finite() && hand.human_to_robot_scale > 0.0) {
        return Err(format!("scale {}", hand.human_to_robot_scale));
    }
    let mut poses = retarget::LinkPoses::new(&hand.model);
    for q in [
        hand.model.rest_configuration(),
        hand.model.mid_configuration(),
    ] {
        hand.model
            .forward(&q, &mut poses)
            .map_err(|e| e.to_string())?;
        if poses
            .root_from_link
            .iter()
            .any(|t| !t.translation.iter().all(|v| v.is_finite()))
        {
            return Err("non-finite link pose".into());
        }
    }
    for f in &hand.fingers {
        let len = hand.chain_length_m(f);
        if !(len.is_finite() && len >= retarget::fingers::MIN_FINGER_LENGTH_M) {
            return Err(format!("finger {} is {len} m long", f.name.as_str()));
        }
    }
    // What `hands` shows, `retarget` can drive.
    retarget::solver::Retargeter::new(hand, retarget::solver::RetargetConfig::default())
        .map_err(|e| format!("hand loads but the retargeter refuses it: {e}"))?;
    Ok(())
}

#[test]
fn mutated_urdfs_give_an_error_or_a_sound_hand() {
    let corpus = corpus();
    assert!(corpus.len() >= 4);
    let start = first_seed();
    for seed in start..start + cases() {
        let mut rng = Rng::new(seed);
        let (name, text) = &corpus[rng.below(corpus.len())];
        let bytes = mutate(&mut rng, text);
        let fuzzed = String::from_utf8_lossy(&bytes);
        let result = std::panic::catch_unwind(|| check_hand(&fuzzed));
        match result {
            Ok(Ok(())) => {}
            Ok(Err(why)) => panic!("seed {seed} ({name}): {why}"),
            Err(_) => panic!("seed {seed} ({name}): panicked (FUZZ_SEED={seed} FUZZ_CASES=1)"),
        }
    }
}

/// Hostile whole-file shapes, each once: bombs and degenerate documents.
#[test]
fn hostile_urdf_shapes_are_errors() {
    let cases = [
        String::new(),
        "\0\0\0".into(),
        "<robot".into(),
        "<robot name=\"r\"/>".into(),
        format!("<robot name=\"r\">{}</robot>", "<link name=\"a\"/>".repeat(2)),
        format!("<robot name=\"r\">{}", "<link>".repeat(100_000)),
        format!(
            "<robot name=\"r\"><link name=\"a\">{}{}</link></robot>",
            "<collision>".repeat(70),
            "</collision>".repeat(70)
        ),
        // Entity expansion ("billion laughs").
        r#"<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;"><!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;"><!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;"><!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;"><!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">]><robot name="&f;"><link name="a"/></robot>"#.into(),
        format!("<robot name=\"{}\"><link name=\"a\"/></robot>", "x".repeat(1 << 20)),
    ];
    for text in &cases {
        let shown: String = text.chars().take(60).collect();
        match HandModel::from_urdf_str(text, Path::new(FILE)) {
            Err(e) => assert!(e.to_string().contains(FILE), "{shown}: {e}"),
            Ok(m) => {
                let e = Hand::new(m, None, Path::new(FILE)).expect_err(&shown);
                assert!(e.to_string().contains(FILE), "{shown}: {e}");
            }
        }
    }
}

/// Hostile whole-mapping shapes, each once: deep arrays and tables, huge
/// files, many fingers.
#[test]
fn hostile_mapping_shapes_are_errors() {
    let cases = [
        format!(
            "wrist_rpy = {}0{}\n",
            "[".repeat(100_000),
            "]".repeat(100_000)
        ),
        format!(
            "palm_link = {}1{}\n",
            "{a=".repeat(100_000),
            "}".repeat(100_000)
        ),
        format!("{}\n", "[a.".repeat(10_000)),
        "[[finger]]\nname = \"thumb\"\ntip_link = \"thumb_tip\"\n".repeat(20_000),
        "\0\u{feff}[[".into(),
        format!("palm_link = \"{}\"\n", "p".repeat(2 << 20)),
    ];
    for text in &cases {
        let shown: String = text.chars().take(40).collect();
        match FingerMapping::from_toml_str(text, Path::new(MAP)) {
            Err(e) => assert!(e.to_string().starts_with(MAP), "{shown}: {e}"),
            Ok(m) => {
                let model = bundled::find("wuji").expect("wuji").model().expect("model");
                let e = Hand::new(model, Some(&m), Path::new(MAP)).expect_err(&shown);
                assert!(e.to_string().contains(MAP), "{shown}: {e}");
            }
        }
    }
}

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        Just("1e300".to_owned()),
        Just("-1e300".to_owned()),
        Just("0.0".to_owned()),
        Just("\"x\"".to_owned()),
        Just("[]".to_owned()),
        (-10.0f64..10.0).prop_map(|v| format!("{v:.4}")),
    ]
}

fn link_name() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("thumb_tip".to_owned()),
        Just("index_tip".to_owned()),
        Just("middle_tip".to_owned()),
        Just("palm".to_owned()),
        Just("index_link2".to_owned()),
        Just("nope".to_owned()),
        Just(String::new()),
    ]
}

fn finger() -> impl Strategy<Value = String> {
    (
        prop_oneof![
            Just("thumb"),
            Just("index"),
            Just("middle"),
            Just("ring"),
            Just("pinky"),
            Just("sixth")
        ],
        link_name(),
        proptest::option::of((value(), value(), value())),
        proptest::option::of(link_name()),
    )
        .prop_map(|(name, tip, offset, pip)| {
            let mut s = format!("[[finger]]\nname = \"{name}\"\ntip_link = \"{tip}\"\n");
            if let Some((x, y, z)) = offset {
                s.push_str(&format!("tip_in_link = [{x}, {y}, {z}]\n"));
            }
            if let Some(p) = pip {
                s.push_str(&format!("pip_link = \"{p}\"\n"));
            }
            s
        })
}

fn mapping_text() -> impl Strategy<Value = String> {
    (
        proptest::option::of(link_name()),
        proptest::option::of(value()),
        proptest::option::of((value(), value(), value())),
        proptest::collection::vec(finger(), 0..6),
    )
        .prop_map(|(palm, scale, rpy, fingers)| {
            let mut s = String::new();
            if let Some(p) = palm {
                s.push_str(&format!("palm_link = \"{p}\"\n"));
            }
            if let Some(v) = scale {
                s.push_str(&format!("human_to_robot_scale = {v}\n"));
            }
            if let Some((r, p, y)) = rpy {
                s.push_str(&format!("wrist_rpy = [{r}, {p}, {y}]\n"));
            }
            for f in fingers {
                s.push_str(&f);
            }
            s
        })
}

fn check_mapping(text: &str) -> Result<(), TestCaseError> {
    let m = match FingerMapping::from_toml_str(text, Path::new(MAP)) {
        Ok(m) => m,
        Err(e) => {
            prop_assert!(e.to_string().starts_with(MAP), "{}", e);
            return Ok(());
        }
    };
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    match Hand::new(model, Some(&m), Path::new(MAP)) {
        Err(e) => prop_assert!(
            e.to_string().contains(MAP) || e.to_string().contains("wuji"),
            "{}",
            e
        ),
        Ok(hand) => {
            prop_assert!(hand.human_to_robot_scale.is_finite() && hand.human_to_robot_scale > 0.0);
            prop_assert!(hand.wrist_from_root.rotation.iter().all(|v| v.is_finite()));
            for f in &hand.fingers {
                prop_assert!(f.tip_in_link.iter().all(|v| v.is_finite()));
                prop_assert!(hand.chain_length_m(f) >= retarget::fingers::MIN_FINGER_LENGTH_M);
            }
            // What `hands` accepts, the retargeter can drive.
            let r = retarget::solver::Retargeter::new(
                hand,
                retarget::solver::RetargetConfig::default(),
            );
            prop_assert!(r.is_ok(), "{:?}", r.err());
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases() as u32))]

    /// Generated mappings (hostile numbers, unknown links, duplicate and
    /// unknown fingers) are errors naming the mapping, or hands the
    /// retargeter accepts.
    #[test]
    fn generated_mappings_are_errors_or_drivable_hands(text in mapping_text()) {
        check_mapping(&text)?;
    }

    /// The bundled mappings with random bytes changed.
    #[test]
    fn mutated_mappings_never_panic(which in 0usize..4, seed in any::<u64>()) {
        let mut rng = Rng::new(seed);
        let bytes = mutate(&mut rng, bundled::HANDS[which].mapping);
        check_mapping(&String::from_utf8_lossy(&bytes))?;
    }
}
