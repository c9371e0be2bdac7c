//! Broken URDFs give an error that names the file, the element and the
//! reason — never a panic.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use proptest::prelude::*;
use retarget::{Error, Hand, HandModel, bundled};

const FILE: &str = "broken.urdf";

fn err(text: &str) -> String {
    match HandModel::from_urdf_str(text, Path::new(FILE)) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

fn robot(body: &str) -> String {
    format!("<?xml version=\"1.0\"?>\n<robot name=\"r\">\n{body}\n</robot>\n")
}

const LINKS: &str = r#"<link name="a"/>
<link name="b"/>
<link name="c"/>"#;

fn joint(name: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        r#"<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/>{extra}</joint>"#
    )
}

#[test]
fn malformed_xml_names_the_line() {
    let e = err("<robot name=\"r\">\n<link name=\"a\">\n</robot>");
    assert!(e.starts_with("broken.urdf:"), "{e}");
    assert!(e.contains("not a valid URDF"), "{e}");
}

#[test]
fn missing_link() {
    let text = robot(&format!("{LINKS}\n{}", joint("j1", "a", "ghost", "")));
    let e = err(&text);
    assert!(
        e.contains("broken.urdf:6")
            && e.contains("joint 'j1'")
            && e.contains("'ghost' does not exist"),
        "{e}"
    );
}

#[test]
fn cycle() {
    let text = robot(&format!(
        "{LINKS}\n{}\n{}\n{}",
        joint("j1", "a", "b", ""),
        joint("j2", "b", "c", ""),
        joint("j3", "c", "a", "")
    ));
    let e = err(&text);
    assert!(e.contains("cycle"), "{e}");
}

#[test]
fn link_with_two_parents() {
    let text = robot(&format!(
        "{LINKS}\n{}\n{}",
        joint("j1", "a", "c", ""),
        joint("j2", "b", "c", "")
    ));
    let e = err(&text);
    assert!(
        e.contains("joint 'j2'") && e.contains("already has parent joint 'j1'"),
        "{e}"
    );
}

#[test]
fn mimic_loop() {
    let text = robot(&format!(
        "{LINKS}\n{}\n{}",
        joint("j1", "a", "b", r#"<mimic joint="j2"/>"#),
        joint("j2", "b", "c", r#"<mimic joint="j1"/>"#)
    ));
    let e = err(&text);
    assert!(
        e.contains("mimic loop") && e.contains("j1 → j2 → j1"),
        "{e}"
    );
}

#[test]
fn mimic_of_missing_joint() {
    let text = robot(&format!(
        "{LINKS}\n{}\n{}",
        joint("j1", "a", "b", r#"<mimic joint="nope"/>"#),
        joint("j2", "b", "c", "")
    ));
    let e = err(&text);
    assert!(
        e.contains("joint 'j1'") && e.contains("'nope', which does not exist"),
        "{e}"
    );
}

#[test]
fn revolute_without_limits() {
    let text = robot(&format!(
        r#"{LINKS}
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint>"#
    ));
    let e = err(&text);
    assert!(
        e.contains("broken.urdf:6") && e.contains("joint 'j1'") && e.contains("no <limit>"),
        "{e}"
    );
}

#[test]
fn inverted_limits_and_zero_axis() {
    let text = robot(&format!(
        r#"{LINKS}
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/><limit lower="1" upper="0" effort="1" velocity="1"/></joint>"#
    ));
    assert!(err(&text).contains("lower 1 is above upper 0"));
    let text = robot(&format!(
        r#"{LINKS}
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>"#
    ));
    assert!(err(&text).contains("axis is zero"));
}

#[test]
fn unsupported_joint_type_and_two_roots() {
    let text = robot(&format!(
        r#"{LINKS}
<joint name="j1" type="floating"><parent link="a"/><child link="b"/></joint>"#
    ));
    assert!(err(&text).contains("not supported"));
    let text = robot(&format!("{LINKS}\n{}", joint("j1", "a", "b", "")));
    assert!(err(&text).contains("more than one root"));
}

#[test]
fn io_error_names_the_file() {
    let e = HandModel::from_urdf_file(Path::new("/nonexistent/hand.urdf")).expect_err("missing");
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/hand.urdf"));
}

#[test]
fn bad_mapping_files() {
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    let src = Path::new("map.toml");
    let e = retarget::FingerMapping::from_toml_str("[[finger]]\nname = \"thumb\"\ntip = 3\n", src)
        .expect_err("bad");
    assert!(e.to_string().starts_with("map.toml:"), "{e}");
    let m = retarget::FingerMapping::from_toml_str(
        "[[finger]]\nname = \"thumb\"\ntip_link = \"nope\"\n",
        src,
    )
    .expect("ok");
    let e = Hand::new(model, Some(&m), src).expect_err("bad tip");
    assert!(
        e.to_string().contains("map.toml") && e.to_string().contains("'nope'"),
        "{e}"
    );
}

fn mutate(text: &str, edits: &[(usize, u8)]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    for &(pos, kind) in edits {
        if bytes.is_empty() {
            break;
        }
        let at = pos % bytes.len();
        match kind % 4 {
            0 => {
                bytes.remove(at);
            }
            1 => bytes.insert(at, b"<>\"/ =0x-9"[usize::from(kind) % 10]),
            2 => {
                // Drop a whole line.
                let start = bytes[..at]
                    .iter()
                    .rposition(|&b| b == b'\n')
                    .map_or(0, |p| p + 1);
                let end = bytes[at..]
                    .iter()
                    .position(|&b| b == b'\n')
                    .map_or(bytes.len(), |p| at + p);
                bytes.drain(start..end);
            }
            _ => {
                // Swap a digit or a name character.
                bytes[at] = b"0123456789abz_"[usize::from(kind) % 14];
            }
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Mutated real URDFs either load or give an error with the file name;
    /// nothing panics, and whatever loads has finite limits.
    #[test]
    fn mutated_urdfs_never_panic(which in 0usize..4, edits in proptest::collection::vec((0usize..100_000, 0u8..=255), 1..6)) {
        let h = &bundled::HANDS[which];
        let text = mutate(h.urdf, &edits);
        match HandModel::from_urdf_str(&text, Path::new(FILE)) {
            Ok(model) => {
                for d in &model.dofs {
                    prop_assert!(d.lower.is_finite() && d.upper.is_finite() && d.lower <= d.upper);
                }
                let _ = Hand::new(model, None, Path::new(FILE));
            }
            Err(e) => prop_assert!(e.to_string().contains(FILE), "{}", e),
        }
    }
}
