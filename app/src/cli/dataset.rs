//! `dexstudio inspect`, `dexstudio dataset` and `dexstudio repair`: the
//! recorded episodes, headless.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use recorder::catalog::{Catalog, DEFAULT_QUOTA};
use recorder::inspect::inspect;
use recorder::repair::{repair, repair_in_place};

fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len).with_style(
        ProgressStyle::with_template(&format!("{{bar:40}} {{pos}}/{{len}} {what} eta {{eta}}"))
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    bar
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// An episode file (.mcap).
    pub file: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run_inspect(args: &InspectArgs, out: &mut impl Write) -> Result<()> {
    let progress = bar(0, "messages");
    let i = inspect(&args.file, |done, total| {
        progress.set_length(total);
        progress.set_position(done);
    })
    .with_context(|| format!("inspecting {}", args.file.display()))?;
    progress.finish_and_clear();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&i)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "{}: {:.1} MiB, {} messages in {} chunks ({}), {:.2} s",
        i.path.display(),
        i.size_bytes as f64 / (1 << 20) as f64,
        i.messages,
        i.chunks,
        i.compression.join(", "),
        i.duration_s
    )?;
    if let Some(ep) = i.metadata.get(recorder::meta::EPISODE_RECORD) {
        let get = |k: &str| ep.get(k).map(String::as_str).unwrap_or("?");
        writeln!(
            out,
            "episode: hand {} · task {} · object {} · operator {} · outcome {} · seed {} · calibration {} · dexstudio {}",
            get("hand"),
            get("task"),
            get("object"),
            get("operator"),
            get("outcome"),
            get("seed"),
            get("calibration_id"),
            get("software_version"),
        )?;
    }
    if let Some(a) = i.metadata.get(recorder::meta::ANNOTATIONS_RECORD) {
        let parts: Vec<String> = a.iter().map(|(k, v)| format!("{k}={v}")).collect();
        writeln!(out, "annotations: {}", parts.join(" · "))?;
    }
    writeln!(
        out,
        "{:<30} {:<30} {:>7} {:>9} {:>9} {:>9} {:>5}",
        "topic", "schema", "count", "rate Hz", "KiB", "max gap s", "gaps"
    )?;
    for c in &i.channels {
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
        writeln!(
            out,
            "{:<30} {:<30} {:>7} {:>9} {:>9.1} {:>9} {:>5}",
            c.topic,
            c.schema,
            c.messages,
            opt(c.rate_hz, 1),
            c.bytes as f64 / 1024.0,
            opt(c.max_gap_s, 3),
            c.gaps
        )?;
    }
    let other: Vec<&String> = i
        .metadata
        .keys()
        .filter(|k| {
            k.as_str() != recorder::meta::EPISODE_RECORD
                && k.as_str() != recorder::meta::ANNOTATIONS_RECORD
        })
        .collect();
    if !other.is_empty() {
        let names: Vec<&str> = other.iter().map(|s| s.as_str()).collect();
        writeln!(out, "other metadata: {}", names.join(", "))?;
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// A directory of episode files (searched recursively).
    pub dir: PathBuf,
    /// Successful episodes wanted per hand and task.
    #[arg(long, default_value_t = DEFAULT_QUOTA)]
    pub quota: usize,
    #[arg(long)]
    pub json: bool,
}

pub fn run_dataset(args: &DatasetArgs, out: &mut impl Write) -> Result<()> {
    if !args.dir.is_dir() {
        bail!("{} is not a directory", args.dir.display());
    }
    if args.quota == 0 {
        bail!("--quota must be at least 1");
    }
    let progress = bar(0, "files");
    let c = Catalog::scan(&args.dir, |done, total| {
        progress.set_length(total as u64);
        progress.set_position(done as u64);
    })
    .with_context(|| format!("scanning {}", args.dir.display()))?;
    progress.finish_and_clear();
    let groups = c.groups();
    let quota = c.quota(args.quota);
    if args.json {
        let v = serde_json::json!({
            "dir": c.dir,
            "episodes": c.episodes,
            "groups": groups,
            "quota": quota,
            "problems": c.problems,
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
        return Ok(());
    }
    let total_s: f64 = c.episodes.iter().map(|e| e.duration_s).sum();
    writeln!(
        out,
        "{}: {} episodes, {:.1} min recorded",
        c.dir.display(),
        c.episodes.len(),
        total_s / 60.0
    )?;
    writeln!(
        out,
        "{:<12} {:<12} {:<16} {:>8} {:>8} {:>10} {:>8}",
        "hand", "task", "object", "success", "failure", "unlabelled", "min"
    )?;
    for g in &groups {
        writeln!(
            out,
            "{:<12} {:<12} {:<16} {:>8} {:>8} {:>10} {:>8.1}",
            g.hand,
            g.task,
            g.object,
            g.success,
            g.failure,
            g.unlabelled,
            g.duration_s / 60.0
        )?;
    }
    writeln!(out, "quota (successful episodes per hand and task):")?;
    for q in &quota {
        let filled = (q.success * 20 / q.quota.max(1)).min(20);
        let pending = if q.unlabelled > 0 {
            format!(" (+{} unlabelled)", q.unlabelled)
        } else {
            String::new()
        };
        writeln!(
            out,
            "  [{}{}] {}{pending}",
            "#".repeat(filled),
            ".".repeat(20 - filled),
            q.label()
        )?;
    }
    for p in &c.problems {
        writeln!(out, "problem: {}", p.error)?;
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct RepairArgs {
    /// A truncated episode file (a recording that was interrupted).
    pub file: PathBuf,
    /// Write the recovered episode here instead of in place (in place keeps
    /// the original as FILE.truncated).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

pub fn run_repair(args: &RepairArgs, out: &mut impl Write) -> Result<()> {
    let report = match &args.out {
        Some(o) => repair(&args.file, o),
        None => repair_in_place(&args.file),
    }
    .with_context(|| format!("repairing {}", args.file.display()))?;
    if args.json {
        let v = serde_json::json!({
            "input": report.input,
            "output": report.output,
            "already_complete": report.already_complete,
            "messages": report.messages,
            "chunks_kept": report.chunks_kept,
            "chunks_dropped": report.chunks_dropped,
            "bytes_dropped": report.bytes_dropped,
            "last_log_time_s": report.last_log_time_ns.map(|t| t as f64 * 1e-9),
        });
        writeln!(out, "{}", serde_json::to_string_pretty(&v)?)?;
    } else if report.already_complete {
        writeln!(
            out,
            "{} is complete: nothing to repair",
            args.file.display()
        )?;
    } else {
        writeln!(
            out,
            "recovered {} messages in {} chunks up to {:.3} s → {}; dropped {} incomplete chunk(s), {} bytes; original kept as {}",
            report.messages,
            report.chunks_kept,
            report.last_log_time_ns.map_or(0.0, |t| t as f64 * 1e-9),
            report.output.display(),
            report.chunks_dropped,
            report.bytes_dropped,
            report.input.display()
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::cli::sim::{ControllerKind, SimArgs, test_args};

    #[test]
    fn record_a_sim_episode_then_inspect_catalog_and_repair_it() {
        let dir = std::env::temp_dir().join(format!("dexstudio-cli-ds-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("ep.mcap");
        crate::cli::sim::run(&SimArgs {
            record: Some(file.clone()),
            ..test_args("guava")
        })
        .unwrap();

        let mut out = Vec::new();
        run_inspect(
            &InspectArgs {
                file: file.clone(),
                json: false,
            },
            &mut out,
        )
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.contains("/hand/joints") && text.contains("dexstudio.v1.HandJointState"),
            "{text}"
        );
        assert!(
            text.contains("object guava") && text.contains("operator scripted"),
            "{text}"
        );
        let mut out = Vec::new();
        run_inspect(
            &InspectArgs {
                file: file.clone(),
                json: true,
            },
            &mut out,
        )
        .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        let joints = v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == "/hand/joints")
            .unwrap();
        assert!((joints["rate_hz"].as_f64().unwrap() - 50.0).abs() < 0.5);
        assert_eq!(joints["gaps"], 0);

        // Cut it as a crash would, see it flagged, repair it.
        let bytes = std::fs::read(&file).unwrap();
        let cut = dir.join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let mut out = Vec::new();
        run_dataset(
            &DatasetArgs {
                dir: dir.clone(),
                quota: 50,
                json: false,
            },
            &mut out,
        )
        .unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(
            text.contains("1 episodes") && text.contains("inspire · pick_place"),
            "{text}"
        );
        assert!(
            text.contains("problem:") && text.contains("dexstudio repair"),
            "{text}"
        );
        let mut out = Vec::new();
        run_repair(
            &RepairArgs {
                file: cut.clone(),
                out: None,
                json: true,
            },
            &mut out,
        )
        .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert!(v["messages"].as_u64().unwrap() > 100, "{v}");
        let mut out = Vec::new();
        run_dataset(
            &DatasetArgs {
                dir: dir.clone(),
                quota: 50,
                json: true,
            },
            &mut out,
        )
        .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["episodes"].as_array().unwrap().len(), 2);
        assert!(v["problems"].as_array().unwrap().is_empty());

        // Clear errors on bad input.
        let e = run_inspect(
            &InspectArgs {
                file: dir.join("none.mcap"),
                json: false,
            },
            &mut Vec::new(),
        )
        .unwrap_err();
        assert!(format!("{e:#}").contains("none.mcap"));
        let e = run_dataset(
            &DatasetArgs {
                dir: dir.join("nope"),
                quota: 50,
                json: false,
            },
            &mut Vec::new(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("not a directory"));
        let e = crate::cli::sim::run(&SimArgs {
            controller: ControllerKind::Position,
            record: Some(file.clone()),
            ..test_args("guava")
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("ep.mcap"), "{e:#}");
    }
}
