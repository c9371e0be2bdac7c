//! The dataset: a directory of episode files, grouped by hand / task /
//! object / outcome, with progress toward the quota operators work to (50
//! successful demonstrations per hand and task by default).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{IoContext, Result};
use crate::meta::Outcome;
use crate::reader::EpisodeReader;

/// The default quota per hand and task.
pub const DEFAULT_QUOTA: usize = 50;

/// One episode of the dataset.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct EpisodeEntry {
    pub path: PathBuf,
    pub hand: String,
    pub task: String,
    pub object: String,
    pub operator: String,
    pub outcome: &'static str,
    pub duration_s: f64,
    pub messages: u64,
    pub size_bytes: u64,
    pub seed: Option<u64>,
}

/// A file that could not be read as an episode, and why.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Problem {
    pub path: PathBuf,
    pub error: String,
    /// `dexstudio repair` can fix it.
    pub repairable: bool,
}

/// Episodes of one (hand, task, object).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Group {
    pub hand: String,
    pub task: String,
    pub object: String,
    pub success: usize,
    pub failure: usize,
    pub unlabelled: usize,
    pub duration_s: f64,
}

/// Progress of one (hand, task) toward its quota of successful episodes.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct QuotaRow {
    pub hand: String,
    pub task: String,
    pub success: usize,
    pub unlabelled: usize,
    pub quota: usize,
}

impl QuotaRow {
    /// "23 / 50 inspire · pick_place".
    pub fn label(&self) -> String {
        format!(
            "{} / {} {} · {}",
            self.success, self.quota, self.hand, self.task
        )
    }
}

/// A scanned dataset directory.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Catalog {
    pub dir: PathBuf,
    pub episodes: Vec<EpisodeEntry>,
    pub problems: Vec<Problem>,
}

impl Catalog {
    /// Reads the summary and metadata of every `*.mcap` under `dir`
    /// (recursively); `progress(done, total)` after each file.
    pub fn scan(dir: &Path, mut progress: impl FnMut(usize, usize)) -> Result<Self> {
        let mut files = Vec::new();
        collect(dir, &mut files)?;
        files.sort();
        let mut episodes = Vec::new();
        let mut problems = Vec::new();
        let total = files.len();
        for (i, path) in files.into_iter().enumerate() {
            match entry(&path) {
                Ok(e) => episodes.push(e),
                Err(e) => problems.push(Problem {
                    repairable: matches!(e, crate::RecorderError::Truncated { .. }),
                    error: e.to_string(),
                    path,
                }),
            }
            progress(i + 1, total);
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            episodes,
            problems,
        })
    }

    pub fn groups(&self) -> Vec<Group> {
        let mut m: BTreeMap<(String, String, String), Group> = BTreeMap::new();
        for e in &self.episodes {
            let g = m
                .entry((e.hand.clone(), e.task.clone(), e.object.clone()))
                .or_insert_with(|| Group {
                    hand: e.hand.clone(),
                    task: e.task.clone(),
                    object: e.object.clone(),
                    success: 0,
                    failure: 0,
                    unlabelled: 0,
                    duration_s: 0.0,
                });
            match Outcome::from_name(e.outcome).unwrap_or_default() {
                Outcome::Success => g.success += 1,
                Outcome::Failure => g.failure += 1,
                Outcome::Unlabelled => g.unlabelled += 1,
            }
            g.duration_s += e.duration_s;
        }
        m.into_values().collect()
    }

    /// Successful episodes per (hand, task) against `quota`.
    pub fn quota(&self, quota: usize) -> Vec<QuotaRow> {
        let mut m: BTreeMap<(String, String), QuotaRow> = BTreeMap::new();
        for g in self.groups() {
            let r = m
                .entry((g.hand.clone(), g.task.clone()))
                .or_insert_with(|| QuotaRow {
                    hand: g.hand.clone(),
                    task: g.task.clone(),
                    success: 0,
                    unlabelled: 0,
                    quota,
                });
            r.success += g.success;
            r.unlabelled += g.unlabelled;
        }
        m.into_values().collect()
    }
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    for e in std::fs::read_dir(dir).at(dir)? {
        let e = e.at(dir)?;
        let p = e.path();
        if e.file_type().at(&p)?.is_dir() {
            collect(&p, out)?;
        } else if p.extension().is_some_and(|x| x == "mcap") {
            out.push(p);
        }
    }
    Ok(())
}

fn entry(path: &Path) -> Result<EpisodeEntry> {
    let r = EpisodeReader::open(path)?;
    let m = r.meta()?;
    let stats = r.summary().stats.clone().unwrap_or_default();
    let duration_s = stats
        .message_end_time
        .saturating_sub(stats.message_start_time) as f64
        * 1e-9;
    Ok(EpisodeEntry {
        path: path.to_path_buf(),
        hand: m.hand,
        task: m.task,
        object: m.object,
        operator: m.operator,
        outcome: m.outcome.name(),
        duration_s,
        messages: stats.message_count,
        size_bytes: std::fs::metadata(path).at(path)?.len(),
        seed: m.seed,
    })
}
