//! Keypoint CSV files: 63 columns per row in dexstudio's layout (metres,
//! wrist frame), header row optional.

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{Context, Result, bail};
use retarget::keypoints::{self, Keypoints, N_VALUES};

/// Reads every frame; a row with the wrong column count or a value that is
/// not a number (NaN and inf are numbers here: the retargeter rejects them)
/// is an error naming the line.
pub fn read(path: &Path) -> Result<Vec<Keypoints>> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut frames = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line_no = i + 1;
        let line = line.with_context(|| format!("{}:{line_no}: reading", path.display()))?;
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        if cells.len() != N_VALUES {
            bail!(
                "{}:{line_no}: expected {N_VALUES} columns (21 keypoints × 3), found {}",
                path.display(),
                cells.len()
            );
        }
        let parsed: Result<Vec<f64>, _> = cells.iter().map(|c| c.parse::<f64>()).collect();
        match parsed {
            Ok(values) => frames.push(keypoints::from_flat(&values).context("63 values")?),
            Err(_) if frames.is_empty() && line_no == 1 => continue, // header row
            Err(e) => bail!("{}:{line_no}: not a number: {e}", path.display()),
        }
    }
    Ok(frames)
}

pub fn write_header(out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(out, "{}", keypoints::column_names().join(","))
}

pub fn write_frame(out: &mut dyn Write, k: &Keypoints) -> std::io::Result<()> {
    let mut flat = [0.0; N_VALUES];
    keypoints::to_flat(k, &mut flat);
    let row: Vec<String> = flat.iter().map(|v| format!("{v:.6}")).collect();
    writeln!(out, "{}", row.join(","))
}
