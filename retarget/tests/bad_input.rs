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

/// D2: 25 000 nested elements used to overflow the stack (SIGABRT) in the
/// recursive XML layer; a flat pre-scan refuses them with the line.
#[test]
fn deep_nesting_is_refused_before_parsing() {
    let text = format!(
        "<robot name=\"x\">{}{}</robot>",
        "<a>".repeat(25_000),
        "</a>".repeat(25_000)
    );
    let e = err(&text);
    assert!(
        e.starts_with("broken.urdf:1:") && e.contains("nested more than 64 deep"),
        "{e}"
    );
    // Inside a link, on line 3, with `<` in comments and attribute values
    // that must not count.
    let deep = format!(
        "<robot name=\"x\">\n<!-- <a><a><a> -->\n<link name=\"l\" note=\"<b>\">{}{}</link></robot>",
        "<visual>".repeat(100),
        "</visual>".repeat(100)
    );
    let e = err(&deep);
    assert!(e.starts_with("broken.urdf:3:"), "{e}");
    // Self-closing elements, comments and CDATA do not nest: 64 levels load.
    let ok = format!(
        "<robot name=\"x\"><link name=\"a\"/><!-- {} --><![CDATA[{}]]>{}{}</robot>",
        "<x>".repeat(100),
        "<y>".repeat(100),
        "<e>".repeat(63),
        "</e>".repeat(63),
    );
    HandModel::from_urdf_str(&ok, Path::new(FILE)).expect("64 levels are fine");
}

/// D10: a URDF over the size cap is refused before it is read whole or
/// parsed, naming its size and the cap.
#[test]
fn oversized_urdf_is_refused_with_size_and_cap() {
    use retarget::model::MAX_URDF_BYTES;
    let cap = MAX_URDF_BYTES as usize;
    let text = robot(&" ".repeat(cap));
    let e = err(&text);
    assert!(
        e.contains(&format!(
            "{} bytes is larger than the {cap}-byte limit",
            text.len()
        )),
        "{e}"
    );
    // A 100 MB file (sparse) is refused from its length alone.
    let path = std::env::temp_dir().join(format!("dexstudio-huge-{}.urdf", std::process::id()));
    let f = std::fs::File::create(&path).unwrap();
    f.set_len(100_000_000).unwrap();
    let e = HandModel::from_urdf_file(&path).expect_err("huge");
    std::fs::remove_file(&path).unwrap();
    assert!(
        matches!(
            e,
            Error::TooLarge {
                bytes: 100_000_000,
                ..
            }
        ),
        "{e}"
    );
    // A stream that never ends (its length says 0) is cut off at the cap.
    let e = HandModel::from_urdf_file(Path::new("/dev/zero")).expect_err("endless");
    assert!(matches!(e, Error::TooLarge { .. }), "{e}");
}

fn link_with(inertial: &str, collision: &str) -> String {
    robot(&format!(
        r#"<link name="a"><inertial><mass value="{inertial}"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial><collision><geometry>{collision}</geometry></collision></link>
<link name="b"/>
{}"#,
        joint("j1", "a", "b", "")
    ))
}

/// D15: NaN or negative physical values are refused at load, naming the
/// link or joint (they used to reach episode metadata).
#[test]
fn non_physical_values_are_refused_with_the_element() {
    let capsule = r#"<capsule radius="0.01" length="0.02"/>"#;
    for mass in ["NaN", "-0.1", "inf"] {
        let e = err(&link_with(mass, capsule));
        assert!(
            e.contains("link 'a'") && e.contains("mass") && e.contains("must be finite"),
            "{mass}: {e}"
        );
    }
    for geometry in [
        r#"<capsule radius="-0.01" length="0.02"/>"#,
        r#"<capsule radius="NaN" length="0.02"/>"#,
        r#"<sphere radius="-1"/>"#,
        r#"<cylinder radius="0.01" length="1e300"/>"#,
        r#"<box size="0.1 -0.1 0.1"/>"#,
    ] {
        let e = err(&link_with("0.1", geometry));
        assert!(
            e.contains("link 'a'") && e.contains(" m must be finite"),
            "{geometry}: {e}"
        );
    }
    let e = err(&robot(&format!(
        r#"<link name="a"><inertial><mass value="1"/><inertia ixx="-1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link><link name="b"/>{}"#,
        joint("j1", "a", "b", "")
    )));
    assert!(
        e.contains("link 'a'") && e.contains("inertia diagonal"),
        "{e}"
    );
    for (attr, what) in [
        ("effort=\"NaN\"", "effort"),
        ("velocity=\"-2\"", "velocity"),
    ] {
        let text = robot(&format!(
            r#"{LINKS}
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1" {attr}/></joint>"#
        )
        .replace(&format!("{what}=\"1\" "), ""));
        let e = err(&text);
        assert!(
            e.contains("joint 'j1'") && e.contains(&format!("limit {what}")),
            "{e}"
        );
    }
    let text = robot(&format!(
        "{LINKS}\n{}",
        joint("j1", "a", "b", r#"<origin xyz="1e300 0 0"/>"#)
    ));
    assert!(err(&text).contains("joint 'j1'"), "{}", err(&text));
}

/// D16: a two-joint arm is not a hand (it used to load with one 0.0 mm
/// "index" finger).
#[test]
fn an_arm_is_not_a_hand() {
    let text = robot(&format!(
        "{LINKS}\n{}\n{}",
        joint("j1", "a", "b", r#"<origin xyz="0 0 0.3"/>"#),
        joint("j2", "b", "c", r#"<origin xyz="0 0 0.3"/>"#)
    ));
    let model = HandModel::from_urdf_str(&text, Path::new(FILE)).expect("a valid URDF");
    let e = Hand::new(model, None, Path::new(FILE)).expect_err("an arm");
    let msg = e.to_string();
    assert!(
        matches!(e, Error::NoFingers { .. }) && msg.contains("is this an arm?"),
        "{msg}"
    );
    // Named as a finger in a mapping, the zero-length chain is still refused.
    let model = HandModel::from_urdf_str(&text, Path::new(FILE)).expect("a valid URDF");
    let m = retarget::FingerMapping::from_toml_str(
        "palm_link = \"b\"\n[[finger]]\nname = \"index\"\ntip_link = \"c\"\n",
        Path::new("arm.toml"),
    )
    .expect("mapping");
    let e = Hand::new(model, Some(&m), Path::new("arm.toml")).expect_err("zero length");
    assert!(e.to_string().contains("is 0.0 mm long"), "{e}");
}

/// D14: NaN, inf and absurd mapping values are refused with the field.
#[test]
fn mapping_values_are_validated_by_field() {
    let src = Path::new("map.toml");
    let cases = [
        ("human_to_robot_scale = nan\n", "human_to_robot_scale NaN"),
        ("human_to_robot_scale = 1e300\n", "human_to_robot_scale"),
        ("human_to_robot_scale = 0.0\n", "human_to_robot_scale 0"),
        ("wrist_rpy = [0.0, inf, 0.0]\n", "wrist_rpy pitch inf"),
        ("wrist_rpy = [1e300, 0.0, 0.0]\n", "wrist_rpy roll"),
        (
            "[[finger]]\nname = \"thumb\"\ntip_link = \"thumb_tip\"\ntip_in_link = [0.0, 0.0, nan]\n",
            "finger 1 (thumb): tip_in_link z NaN",
        ),
        (
            "[[finger]]\nname = \"thumb\"\ntip_link = \"thumb_tip\"\ntip_in_link = [1e300, 0.0, 0.0]\n",
            "tip_in_link x",
        ),
    ];
    for (text, expected) in cases {
        let e = retarget::FingerMapping::from_toml_str(text, src).expect_err(text);
        let msg = e.to_string();
        assert!(
            msg.starts_with("map.toml: finger mapping:") && msg.contains(expected),
            "{text}: {msg}"
        );
    }
    // An endless mapping file is read only up to the cap.
    let e = retarget::FingerMapping::from_toml_file(Path::new("/dev/zero")).expect_err("zero");
    assert!(e.to_string().contains("-byte limit for a mapping"), "{e}");
    // A mapping built in code goes through the same check in Hand::new.
    let m = retarget::FingerMapping {
        human_to_robot_scale: Some(f64::NAN),
        ..Default::default()
    };
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    let e = Hand::new(model, Some(&m), src).expect_err("NaN scale");
    assert!(e.to_string().contains("human_to_robot_scale NaN"), "{e}");
}

/// D21: a thumb-only mapping loads (the palm is guessed where the tree
/// branches, not at the tip's parent), and when the guess cannot work the
/// error names the guessed palm and says to set palm_link.
#[test]
fn single_finger_mappings_blame_the_palm_guess() {
    let src = Path::new("thumb.toml");
    let m = retarget::FingerMapping::from_toml_str(
        "[[finger]]\nname = \"thumb\"\ntip_link = \"thumb_tip\"\n",
        src,
    )
    .expect("mapping");
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    let hand = Hand::new(model, Some(&m), src).expect("thumb-only hand");
    assert_eq!(hand.model.links[hand.palm_link].name, "palm");
    assert_eq!(hand.fingers.len(), 1);
    assert_eq!(hand.fingers[0].joints.len(), 4);
    // Tip 't' hangs off 'b' by a fixed joint, beside the moving 'c'.
    let text = robot(&format!(
        r#"{LINKS}
<link name="t"/>
{}
{}
<joint name="jt" type="fixed"><parent link="b"/><child link="t"/><origin xyz="0 0 0.02"/></joint>"#,
        joint("j1", "a", "b", ""),
        joint("j2", "b", "c", ""),
    ));
    let model = HandModel::from_urdf_str(&text, Path::new(FILE)).expect("model");
    let m = retarget::FingerMapping::from_toml_str(
        "[[finger]]\nname = \"thumb\"\ntip_link = \"t\"\n",
        src,
    )
    .expect("mapping");
    let e = Hand::new(model, Some(&m), src).expect_err("no joint");
    let msg = e.to_string();
    assert!(
        msg.contains("guessed palm link 'b'") && msg.contains("set palm_link"),
        "{msg}"
    );
}

/// D21: `hands` and `retarget` share one validation: two fingers that move
/// the same dof are refused by `Hand::new` (the retargeter used to be the
/// first to notice).
#[test]
fn hand_refuses_what_the_retargeter_cannot_drive() {
    let src = Path::new("shared.toml");
    let m = retarget::FingerMapping::from_toml_str(
        "palm_link = \"palm\"\n[[finger]]\nname = \"index\"\ntip_link = \"index_tip\"\n\
         [[finger]]\nname = \"middle\"\ntip_link = \"index_link4\"\n",
        src,
    )
    .expect("mapping");
    let model = bundled::find("wuji").expect("wuji").model().expect("model");
    let e = Hand::new(model, Some(&m), src).expect_err("shared dofs");
    let msg = e.to_string();
    assert!(
        msg.starts_with("shared.toml") && msg.contains("shares dof 'index_joint1'"),
        "{msg}"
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
