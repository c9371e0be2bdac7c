//! `dexstudio hands`: the bundled hands, or what dexstudio sees in any URDF.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use nalgebra::Rotation3;
use retarget::{Hand, LinkPoses, bundled};
use serde::Serialize;

use crate::hands::{HandSource, load};

#[derive(Debug, Args)]
pub struct HandsArgs {
    /// Describe this URDF instead of listing the bundled hands.
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Finger mapping (TOML) that overrides the automatic guess.
    #[arg(long, requires = "urdf")]
    pub mapping: Option<PathBuf>,
    /// Describe a bundled hand by name.
    #[arg(long, conflicts_with = "urdf")]
    pub hand: Option<String>,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct HandSummary {
    name: String,
    fingers: usize,
    joints: usize,
    moving_joints: usize,
    independent_dofs: usize,
    file: String,
    description: String,
}

#[derive(Debug, Serialize)]
struct FingerReport {
    name: &'static str,
    joints: Vec<String>,
    independent_dofs: Vec<String>,
    pip_link: String,
    dip_link: String,
    tip_link: String,
    tip_in_link_m: [f64; 3],
    tip_estimated: bool,
    length_mm: f64,
}

#[derive(Debug, Serialize)]
struct JointReport {
    name: String,
    kind: retarget::JointKind,
    lower: Option<f64>,
    upper: Option<f64>,
    mimics: Option<String>,
    /// q = multiplier * dof + offset
    dof: Option<String>,
    multiplier: Option<f64>,
    offset: Option<f64>,
}

#[derive(Debug, Serialize)]
struct DofReport {
    name: String,
    lower: f64,
    upper: f64,
    effort_limit: f64,
    velocity_limit: f64,
}

#[derive(Debug, Serialize)]
struct HandReport {
    name: String,
    file: String,
    palm_link: String,
    links: usize,
    human_to_robot_scale: f64,
    /// root_from_wrist as roll, pitch, yaw (rad)
    wrist_rpy_rad: [f64; 3],
    fingers: Vec<FingerReport>,
    dofs: Vec<DofReport>,
    joints: Vec<JointReport>,
}

pub fn run(args: &HandsArgs, out: &mut dyn Write) -> Result<()> {
    let source = match (&args.urdf, &args.hand) {
        (Some(urdf), _) => Some(HandSource::Urdf {
            urdf,
            mapping: args.mapping.as_deref(),
        }),
        (None, Some(name)) => Some(HandSource::Bundled(name)),
        (None, None) => None,
    };
    match source {
        None => list(args.json, out),
        Some(source) => {
            let hand = load(&source)?;
            let report = describe(&hand);
            if args.json {
                serde_json::to_writer_pretty(&mut *out, &report)?;
                writeln!(out)?;
            } else {
                print_report(&report, out)?;
            }
            Ok(())
        }
    }
}

fn list(json: bool, out: &mut dyn Write) -> Result<()> {
    let mut rows = Vec::new();
    for b in bundled::HANDS {
        let hand = load(&HandSource::Bundled(b.name))?;
        rows.push(HandSummary {
            name: b.name.to_owned(),
            fingers: hand.fingers.len(),
            joints: hand.model.joints.len(),
            moving_joints: hand
                .model
                .joints
                .iter()
                .filter(|j| j.kind.is_moving())
                .count(),
            independent_dofs: hand.model.dof_count(),
            file: b.urdf_path.to_owned(),
            description: b.description.to_owned(),
        });
    }
    if json {
        serde_json::to_writer_pretty(&mut *out, &rows)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "{:<9} {:>7} {:>6} {:>6} {:>4}  {:<26} description",
        "hand", "fingers", "joints", "moving", "dof", "file"
    )?;
    for r in rows {
        writeln!(
            out,
            "{:<9} {:>7} {:>6} {:>6} {:>4}  {:<26} {}",
            r.name, r.fingers, r.joints, r.moving_joints, r.independent_dofs, r.file, r.description
        )?;
    }
    writeln!(out, "\n(default: {})", bundled::DEFAULT_HAND)?;
    Ok(())
}

fn describe(hand: &Hand) -> HandReport {
    let m = &hand.model;
    let mut poses = LinkPoses::new(m);
    m.forward_unchecked(&m.rest_configuration(), &mut poses);
    let link = |i: usize| m.links[i].name.clone();
    let fingers = hand
        .fingers
        .iter()
        .map(|f| FingerReport {
            name: f.name.as_str(),
            joints: f.joints.iter().map(|&j| m.joints[j].name.clone()).collect(),
            independent_dofs: f.dofs.iter().map(|&d| m.dofs[d].name.clone()).collect(),
            pip_link: link(f.pip_link),
            dip_link: link(f.dip_link),
            tip_link: link(f.tip_link),
            tip_in_link_m: f.tip_in_link,
            tip_estimated: f.tip_estimated,
            length_mm: hand.chain_length_m(f) * 1000.0,
        })
        .collect();
    let root_from_wrist =
        Rotation3::from_matrix_unchecked(hand.wrist_from_root.rotation.transpose());
    let (r, p, y) = root_from_wrist.euler_angles();
    HandReport {
        name: m.name.clone(),
        file: m.source.display().to_string(),
        palm_link: link(hand.palm_link),
        links: m.links.len(),
        human_to_robot_scale: hand.human_to_robot_scale,
        wrist_rpy_rad: [r, p, y],
        fingers,
        dofs: m
            .dofs
            .iter()
            .map(|d| DofReport {
                name: d.name.clone(),
                lower: d.lower,
                upper: d.upper,
                effort_limit: d.effort_limit,
                velocity_limit: d.velocity_limit,
            })
            .collect(),
        joints: m
            .joints
            .iter()
            .map(|j| JointReport {
                name: j.name.clone(),
                kind: j.kind,
                lower: j.limits.map(|l| l.lower),
                upper: j.limits.map(|l| l.upper),
                mimics: j.mimics.clone(),
                dof: j.coupling.map(|c| m.dofs[c.dof].name.clone()),
                multiplier: j.coupling.map(|c| c.multiplier),
                offset: j.coupling.map(|c| c.offset),
            })
            .collect(),
    }
}

fn print_report(r: &HandReport, out: &mut dyn Write) -> Result<()> {
    writeln!(out, "hand {}  ({})", r.name, r.file)?;
    writeln!(
        out,
        "  palm link {}, {} links, {} independent dofs, human→robot scale {:.3}",
        r.palm_link,
        r.links,
        r.dofs.len(),
        r.human_to_robot_scale
    )?;
    writeln!(
        out,
        "  wrist frame (root_from_wrist rpy, deg): {:.1} {:.1} {:.1}",
        r.wrist_rpy_rad[0].to_degrees(),
        r.wrist_rpy_rad[1].to_degrees(),
        r.wrist_rpy_rad[2].to_degrees()
    )?;
    writeln!(out, "\nfingers ({}):", r.fingers.len())?;
    for f in &r.fingers {
        writeln!(
            out,
            "  {:<7} {} joints ({} dof), {:.1} mm  pip {}  dip {}  tip {}{}",
            f.name,
            f.joints.len(),
            f.independent_dofs.len(),
            f.length_mm,
            f.pip_link,
            f.dip_link,
            f.tip_link,
            if f.tip_estimated {
                " (tip estimated: no tip frame in the URDF)"
            } else {
                ""
            }
        )?;
        writeln!(out, "          chain: {}", f.joints.join(" → "))?;
    }
    writeln!(out, "\nindependent joints:")?;
    for d in &r.dofs {
        writeln!(
            out,
            "  {:<32} [{:>8.4}, {:>8.4}] rad  effort {:.3}  velocity {:.3}",
            d.name, d.lower, d.upper, d.effort_limit, d.velocity_limit
        )?;
    }
    let mimic: Vec<&JointReport> = r.joints.iter().filter(|j| j.mimics.is_some()).collect();
    if !mimic.is_empty() {
        writeln!(out, "\nmimic joints:")?;
        for j in mimic {
            writeln!(
                out,
                "  {:<32} = {:.4} × {} + {:.4}   (mimics {})",
                j.name,
                j.multiplier.unwrap_or(0.0),
                j.dof.as_deref().unwrap_or("?"),
                j.offset.unwrap_or(0.0),
                j.mimics.as_deref().unwrap_or("?")
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_to_string(args: &HandsArgs) -> String {
        let mut buf = Vec::new();
        run(args, &mut buf).expect("run");
        String::from_utf8(buf).expect("utf8")
    }

    #[test]
    fn lists_the_bundled_hands() {
        let args = HandsArgs {
            urdf: None,
            mapping: None,
            hand: None,
            json: true,
        };
        let rows: serde_json::Value = serde_json::from_str(&run_to_string(&args)).expect("json");
        let rows = rows.as_array().expect("array");
        let dofs: Vec<(String, u64)> = rows
            .iter()
            .map(|r| {
                (
                    r["name"].as_str().unwrap_or("").to_owned(),
                    r["independent_dofs"].as_u64().unwrap_or(0),
                )
            })
            .collect();
        assert_eq!(
            dofs,
            vec![
                ("wuji".into(), 20),
                ("wuji12".into(), 12),
                ("wuji15".into(), 15),
                ("inspire".into(), 6)
            ]
        );
        let text = run_to_string(&HandsArgs {
            urdf: None,
            mapping: None,
            hand: None,
            json: false,
        });
        assert!(text.contains("inspire") && text.contains("assets/hands/wuji.urdf"));
    }

    #[test]
    fn describes_a_vendor_urdf() {
        let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/hands/inspire_unitree/FTP_right_hand.urdf");
        let text = run_to_string(&HandsArgs {
            urdf: Some(urdf),
            mapping: None,
            hand: None,
            json: false,
        });
        assert!(text.contains("fingers (5)"), "{text}");
        assert!(text.contains("right_thumb_4_joint"), "{text}");
        assert!(text.contains("mimic joints"), "{text}");
    }

    #[test]
    fn a_missing_file_is_a_clear_error() {
        let args = HandsArgs {
            urdf: Some("/nope/hand.urdf".into()),
            mapping: None,
            hand: None,
            json: false,
        };
        let e = run(&args, &mut Vec::new()).expect_err("missing");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("/nope/hand.urdf") && msg.contains("cannot read"),
            "{msg}"
        );
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dexstudio-hands-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir.join(name)
    }

    /// D2 and D21 through the CLI: a deeply nested URDF is a clear error
    /// (it aborted), and a mapping the retargeter cannot drive (two fingers
    /// on one dof) is refused by `hands` as by `retarget`.
    #[test]
    fn hostile_urdfs_and_mappings_are_clear_errors() {
        let deep = temp("deep.urdf");
        std::fs::write(
            &deep,
            format!(
                "<robot name=\"x\">{}{}</robot>",
                "<a>".repeat(25_000),
                "</a>".repeat(25_000)
            ),
        )
        .expect("write");
        let e = run(
            &HandsArgs {
                urdf: Some(deep),
                mapping: None,
                hand: None,
                json: false,
            },
            &mut Vec::new(),
        )
        .expect_err("deep");
        assert!(
            format!("{e:#}").contains("nested more than 64 deep"),
            "{e:#}"
        );

        let urdf = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/hands/wuji.urdf");
        let mapping = temp("shared.toml");
        std::fs::write(
            &mapping,
            "palm_link = \"palm\"\n[[finger]]\nname = \"index\"\ntip_link = \"index_tip\"\n\
             [[finger]]\nname = \"middle\"\ntip_link = \"index_link4\"\n",
        )
        .expect("write");
        let e = run(
            &HandsArgs {
                urdf: Some(urdf),
                mapping: Some(mapping),
                hand: None,
                json: false,
            },
            &mut Vec::new(),
        )
        .expect_err("shared dof");
        assert!(
            format!("{e:#}").contains("shares dof 'index_joint1'"),
            "{e:#}"
        );
    }
}
