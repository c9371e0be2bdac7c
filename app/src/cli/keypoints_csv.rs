//! Keypoint CSV files: 63 columns per row in dexstudio's layout (metres,
//! wrist frame), header row optional.
//!
//! [`Reader`] streams a file one row at a time (constant memory whatever the
//! file's length); [`read_flat`] keeps every frame as one compact
//! `[f32; 63]` (252 bytes a frame) for callers that need them all at once.
//! A line longer than [`MAX_LINE_BYTES`] is refused, so a file without line
//! breaks cannot grow a buffer without bound.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use retarget::keypoints::{self, Keypoints, N_VALUES};

/// Longest line accepted, bytes: 63 numbers in full `f64` precision with
/// separators take under 2 KB.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

/// One data row of a keypoint CSV.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    /// 1-based line number in the file.
    pub line: usize,
    /// The 63 values in column order (NaN and inf are numbers here: the
    /// retargeter rejects such frames, other callers decide).
    pub values: [f64; N_VALUES],
}

impl Row {
    pub fn keypoints(&self) -> Keypoints {
        let mut k = [nalgebra::Vector3::zeros(); keypoints::N_KEYPOINTS];
        for (i, p) in k.iter_mut().enumerate() {
            *p = nalgebra::Vector3::new(
                self.values[3 * i],
                self.values[3 * i + 1],
                self.values[3 * i + 2],
            );
        }
        k
    }
}

/// Streams the rows of a keypoint CSV; blank lines and `#` comments are
/// skipped, a first line that is not numeric is taken as the header. A row
/// with the wrong column count or a cell that is not a number is an error
/// naming the line.
pub struct Reader {
    path: PathBuf,
    input: BufReader<Box<dyn Read + Send>>,
    buf: Vec<u8>,
    line_no: usize,
    rows: usize,
    bytes_read: u64,
}

impl std::fmt::Debug for Reader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reader")
            .field("path", &self.path)
            .field("line", &self.line_no)
            .finish()
    }
}

impl Reader {
    pub fn open(path: &Path) -> Result<Self> {
        let file =
            std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
        Ok(Self::new(Box::new(file), path))
    }

    /// Reads from any source; `path` names it in errors.
    pub fn new(input: Box<dyn Read + Send>, path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            input: BufReader::with_capacity(1 << 16, input),
            buf: Vec::with_capacity(4096),
            line_no: 0,
            rows: 0,
            bytes_read: 0,
        }
    }

    /// Bytes consumed so far (for progress against the file's length).
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    /// Data rows returned so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The next data row, `None` at the end of the file.
    pub fn next_row(&mut self) -> Result<Option<Row>> {
        loop {
            self.buf.clear();
            let limit = MAX_LINE_BYTES as u64 + 1;
            let n = (&mut self.input)
                .take(limit)
                .read_until(b'\n', &mut self.buf)
                .with_context(|| {
                    format!("{}:{}: reading", self.path.display(), self.line_no + 1)
                })?;
            if n == 0 {
                return Ok(None);
            }
            self.line_no += 1;
            self.bytes_read += n as u64;
            let line_no = self.line_no;
            if self.buf.len() > MAX_LINE_BYTES {
                bail!(
                    "{}:{line_no}: line is longer than {MAX_LINE_BYTES} bytes \
                     (a row of 63 numbers takes under 2 KB)",
                    self.path.display()
                );
            }
            let Ok(text) = std::str::from_utf8(&self.buf) else {
                bail!("{}:{line_no}: not UTF-8 text", self.path.display());
            };
            let trimmed = text.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let mut values = [0.0; N_VALUES];
            let mut count = 0;
            let mut bad = None;
            for cell in trimmed.split(',') {
                if count < N_VALUES {
                    match cell.trim().parse::<f64>() {
                        Ok(v) => values[count] = v,
                        Err(e) => {
                            if bad.is_none() {
                                bad = Some((count, e));
                            }
                        }
                    }
                }
                count += 1;
            }
            if count != N_VALUES {
                bail!(
                    "{}:{line_no}: expected {N_VALUES} columns (21 keypoints × 3), found {count}",
                    self.path.display()
                );
            }
            if let Some((column, e)) = bad {
                if self.rows == 0 && line_no == 1 {
                    continue; // header row
                }
                bail!(
                    "{}:{line_no}: column {} ({}) is not a number: {e}",
                    self.path.display(),
                    column + 1,
                    keypoints::column_names()[column]
                );
            }
            self.rows += 1;
            return Ok(Some(Row {
                line: line_no,
                values,
            }));
        }
    }
}

impl Iterator for Reader {
    type Item = Result<Row>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_row().transpose()
    }
}

/// Reads every frame. Prefer [`Reader`] for long files: this keeps them all
/// (504 bytes a frame).
pub fn read(path: &Path) -> Result<Vec<Keypoints>> {
    Reader::open(path)?
        .map(|r| r.map(|row| row.keypoints()))
        .collect()
}

/// Reads every frame as compact `[f32; 63]` (252 bytes a frame, no
/// per-row allocation). `f32` keeps keypoints to well under a micrometre.
pub fn read_flat(path: &Path) -> Result<Vec<[f32; N_VALUES]>> {
    let mut frames = Vec::new();
    for row in Reader::open(path)? {
        let row = row?;
        frames.push(row.values.map(|v| v as f32));
    }
    Ok(frames)
}

pub fn write_header(out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(out, "{}", keypoints::column_names().join(","))
}

pub fn write_frame(out: &mut dyn Write, k: &Keypoints) -> std::io::Result<()> {
    let mut flat = [0.0; N_VALUES];
    keypoints::to_flat(k, &mut flat);
    for (i, v) in flat.iter().enumerate() {
        if i > 0 {
            out.write_all(b",")?;
        }
        write!(out, "{v:.6}")?;
    }
    writeln!(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(text: &str) -> Reader {
        Reader::new(
            Box::new(std::io::Cursor::new(text.as_bytes().to_vec())),
            Path::new("k.csv"),
        )
    }

    fn row(v: f64) -> String {
        vec![format!("{v}"); N_VALUES].join(",")
    }

    #[test]
    fn header_comments_and_rows() {
        let header = keypoints::column_names().join(",");
        let text = format!("{header}\n\n# note\n{}\n{}\n", row(0.5), row(-1.0));
        let rows: Vec<Row> = reader(&text).collect::<Result<_>>().expect("rows");
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].line, 4);
        assert_eq!(rows[1].values[62], -1.0);
        assert_eq!(rows[1].keypoints()[20].z, -1.0);
    }

    #[test]
    fn bad_cells_and_long_lines_name_the_line() {
        let mut bad = vec!["0".to_owned(); N_VALUES];
        bad[4] = "x".into();
        let text = format!("{}\n{}\n", row(0.0), bad.join(","));
        let e = reader(&text).collect::<Result<Vec<_>>>().expect_err("bad");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("k.csv:2: column 5 (thumb_cmc_y) is not a number"),
            "{msg}"
        );
        // A line without breaks is refused once it passes the cap, not read
        // whole into memory.
        let long = "0,".repeat(MAX_LINE_BYTES);
        let e = reader(&long).next_row().expect_err("long");
        assert!(
            format!("{e:#}").contains("k.csv:1: line is longer than"),
            "{e:#}"
        );
    }

    /// A million-row file streams through [`Reader`] in constant memory;
    /// here 20 000 rows are read from a generator (no file, no Vec) and the
    /// reader's own buffer stays one line long.
    #[test]
    fn streaming_keeps_one_line() {
        struct Rows {
            left: usize,
            pending: Vec<u8>,
        }
        impl Read for Rows {
            fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
                if self.pending.is_empty() {
                    if self.left == 0 {
                        return Ok(0);
                    }
                    self.left -= 1;
                    self.pending = format!("{}\n", vec!["0.01"; N_VALUES].join(",")).into_bytes();
                }
                let n = out.len().min(self.pending.len());
                out[..n].copy_from_slice(&self.pending[..n]);
                self.pending.drain(..n);
                Ok(n)
            }
        }
        let mut r = Reader::new(
            Box::new(Rows {
                left: 20_000,
                pending: Vec::new(),
            }),
            Path::new("gen.csv"),
        );
        let mut n = 0;
        while let Some(row) = r.next_row().expect("row") {
            assert_eq!(row.values[0], 0.01);
            n += 1;
        }
        assert_eq!(n, 20_000);
        assert!(r.buf.capacity() < 8 * 1024, "{}", r.buf.capacity());
    }

    fn fuzz_cases() -> u32 {
        std::env::var("FUZZ_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(256)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(fuzz_cases()))]

        /// Fuzz: a valid file with random edits (bytes dropped, flipped or
        /// inserted; cells turned hostile) reads as rows of 63 values or
        /// fails naming the file and a line that exists; never panics.
        #[test]
        fn mutated_csvs_are_rows_or_located_errors(
            edits in proptest::collection::vec((0usize..1_000_000, 0u8..=255), 0..8),
            hostile in proptest::sample::select(vec!["NaN", "inf", "-1e400", "", " ", "1,", "\u{feff}0", "0x1", "\"1\""]),
        ) {
            let header = keypoints::column_names().join(",");
            let mut text = format!("{header}\n{}\n{}\n", row(0.01), row(-0.02)).into_bytes();
            for &(pos, kind) in &edits {
                let at = pos % (text.len() + 1);
                match kind % 4 {
                    0 if at < text.len() => { text.remove(at); }
                    1 if at < text.len() => text[at] ^= 1 << (kind % 8),
                    2 => text.insert(at, b",\n#.-e9x"[usize::from(kind) % 8]),
                    _ => {
                        let at = at.min(text.len());
                        text.splice(at..at, hostile.bytes());
                    }
                }
            }
            let lines = text.iter().filter(|&&b| b == b'\n').count() + 1;
            let mut r = Reader::new(Box::new(std::io::Cursor::new(text)), Path::new("k.csv"));
            loop {
                match r.next_row() {
                    Ok(Some(row)) => proptest::prop_assert!(row.line <= lines),
                    Ok(None) => break,
                    Err(e) => {
                        let msg = format!("{e:#}");
                        let line: usize = msg
                            .strip_prefix("k.csv:")
                            .and_then(|m| m.split(':').next())
                            .and_then(|n| n.parse().ok())
                            .unwrap_or(0);
                        proptest::prop_assert!(line >= 1 && line <= lines, "{}", msg);
                        break;
                    }
                }
            }
        }
    }
}
