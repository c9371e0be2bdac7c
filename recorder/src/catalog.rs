//! The dataset: a directory of episode files, grouped by hand / task /
//! object / outcome, with progress toward the quota operators work to (50
//! successful demonstrations per hand and task by default).
//!
//! Only files that pass every check count: each file's chunks and CRCs are
//! verified ([`EpisodeReader::verify`]), files still being recorded are
//! skipped (their lock is held), and anything else is a [`Problem`]. So
//! that a rescan does not re-read the whole dataset, files found clean are
//! remembered in [`VERIFIED_CACHE_FILE`] in the directory, keyed by size,
//! modification time and, on Unix, inode and change time: any write through
//! the file system changes the key (the change time cannot be set back),
//! and only clean results are kept, so the cache can skip work but not hide
//! damage. Damage below the file system (a failing disk) is not seen by the
//! key: `scan_with(.., Cache::Recheck, ..)` (`dexstudio dataset --recheck`)
//! verifies everything again.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{IoContext, RecorderError, Result};
use crate::meta::Outcome;
use crate::reader::EpisodeReader;

/// `path` itself if it is a file, or the `.mcap` files of the directory
/// `path`, sorted; `what` names one file in errors ("an episode").
pub fn mcap_files(path: &Path, what: &'static str) -> Result<Vec<PathBuf>> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.is_dir() {
        return Err(RecorderError::NotFileOrDirectory {
            path: path.to_path_buf(),
            what,
        });
    }
    let mut out: Vec<PathBuf> = std::fs::read_dir(path)
        .at(path)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(RecorderError::NoMcapFiles {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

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
    /// Reads and verifies every `*.mcap` under `dir` (recursively), trusting
    /// the cache of files already verified; `progress(done, total)` after
    /// each file.
    pub fn scan(dir: &Path, progress: impl FnMut(usize, usize)) -> Result<Self> {
        Self::scan_with(dir, Cache::Use, progress)
    }

    /// [`Self::scan`], choosing whether to trust the verified-files cache.
    pub fn scan_with(
        dir: &Path,
        cache: Cache,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<Self> {
        let mut files = Vec::new();
        collect(dir, &mut files)?;
        files.sort();
        let mut verified = VerifiedCache::load(dir, cache);
        let mut episodes = Vec::new();
        let mut problems = Vec::new();
        let total = files.len();
        for (i, path) in files.into_iter().enumerate() {
            match entry(&path, &mut verified) {
                Ok(e) => episodes.push(e),
                Err(e) => problems.push(Problem {
                    repairable: matches!(
                        e,
                        crate::RecorderError::Truncated { .. }
                            | crate::RecorderError::CorruptChunk { .. }
                            | crate::RecorderError::Corrupt { .. }
                    ),
                    error: e.to_string(),
                    path,
                }),
            }
            progress(i + 1, total);
        }
        verified.save();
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

/// Whether [`Catalog::scan_with`] trusts the verified-files cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cache {
    /// Skip files verified before and unchanged since.
    Use,
    /// Verify every file again (and refresh the cache).
    Recheck,
}

/// The file in a dataset directory that remembers which files were verified
/// clean (one line each: size, mtime, inode, ctime, path relative to the
/// directory). Deleting it only costs time.
pub const VERIFIED_CACHE_FILE: &str = ".dexstudio-verified";
const CACHE_HEADER: &str = "dexstudio-verified v1";

/// What identifies a file's contents for the cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileKey {
    size: u64,
    mtime_ns: u128,
    inode: u64,
    ctime_ns: i128,
}

impl FileKey {
    fn of(meta: &std::fs::Metadata) -> Option<Self> {
        let mtime_ns = meta
            .modified()
            .ok()?
            .duration_since(std::time::UNIX_EPOCH)
            .ok()?
            .as_nanos();
        #[cfg(unix)]
        let (inode, ctime_ns) = {
            use std::os::unix::fs::MetadataExt;
            (
                meta.ino(),
                i128::from(meta.ctime()) * 1_000_000_000 + i128::from(meta.ctime_nsec()),
            )
        };
        #[cfg(not(unix))]
        let (inode, ctime_ns) = (0, 0);
        Some(Self {
            size: meta.len(),
            mtime_ns,
            inode,
            ctime_ns,
        })
    }

    fn line(&self, rel: &str) -> String {
        format!(
            "{} {} {} {} {rel}",
            self.size, self.mtime_ns, self.inode, self.ctime_ns
        )
    }

    fn parse(line: &str) -> Option<(String, Self)> {
        let mut it = line.splitn(5, ' ');
        let key = Self {
            size: it.next()?.parse().ok()?,
            mtime_ns: it.next()?.parse().ok()?,
            inode: it.next()?.parse().ok()?,
            ctime_ns: it.next()?.parse().ok()?,
        };
        Some((it.next()?.to_string(), key))
    }
}

struct VerifiedCache {
    dir: PathBuf,
    clean: HashMap<String, FileKey>,
    seen: HashSet<String>,
    changed: bool,
}

impl VerifiedCache {
    fn load(dir: &Path, mode: Cache) -> Self {
        let mut clean = HashMap::new();
        // A missing or unreadable cache only means verifying again.
        if mode == Cache::Use
            && let Ok(text) = std::fs::read_to_string(dir.join(VERIFIED_CACHE_FILE))
            && text.lines().next() == Some(CACHE_HEADER)
        {
            clean = text.lines().skip(1).filter_map(FileKey::parse).collect();
        }
        Self {
            dir: dir.to_path_buf(),
            changed: mode == Cache::Recheck,
            clean,
            seen: HashSet::new(),
        }
    }

    fn rel(&self, path: &Path) -> Option<String> {
        let rel = path.strip_prefix(&self.dir).ok()?.to_str()?;
        (!rel.contains('\n')).then(|| rel.to_string())
    }

    fn is_clean(&mut self, rel: &str, key: FileKey) -> bool {
        self.seen.insert(rel.to_string());
        self.clean.get(rel) == Some(&key)
    }

    fn set(&mut self, rel: &str, key: Option<FileKey>) {
        let old = match key {
            Some(k) => self.clean.insert(rel.to_string(), k),
            None => self.clean.remove(rel),
        };
        self.changed |= old != key;
    }

    /// Writes the cache (atomically: a temporary file renamed over it).
    /// Best effort: a read-only dataset is still listed, only slower.
    fn save(mut self) {
        let before = self.clean.len();
        let seen = std::mem::take(&mut self.seen);
        self.clean.retain(|rel, _| seen.contains(rel));
        if !self.changed && self.clean.len() == before {
            return;
        }
        let mut lines: Vec<String> = self.clean.iter().map(|(rel, k)| k.line(rel)).collect();
        lines.sort();
        let mut text = format!("{CACHE_HEADER}\n");
        for l in lines {
            text.push_str(&l);
            text.push('\n');
        }
        let tmp = self
            .dir
            .join(format!("{VERIFIED_CACHE_FILE}.{}.tmp", std::process::id()));
        if std::fs::write(&tmp, text).is_err()
            || std::fs::rename(&tmp, self.dir.join(VERIFIED_CACHE_FILE)).is_err()
        {
            let _ = std::fs::remove_file(&tmp);
        }
    }
}

fn entry(path: &Path, verified: &mut VerifiedCache) -> Result<EpisodeEntry> {
    let mut r = EpisodeReader::open(path)?;
    let m = r.meta()?;
    // The key is taken before verifying: a write during the check changes
    // it, so what is cached is never newer than what was checked.
    let key = std::fs::metadata(path).ok().as_ref().and_then(FileKey::of);
    let rel = verified.rel(path);
    let cached = match (&rel, key) {
        (Some(rel), Some(key)) => verified.is_clean(rel, key),
        _ => false,
    };
    if !cached {
        let v = r.verify()?;
        if let Some(e) = v.error(path) {
            if let Some(rel) = &rel {
                verified.set(rel, None);
            }
            return Err(e);
        }
        if let Some(rel) = &rel {
            verified.set(rel, key);
        }
    }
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
