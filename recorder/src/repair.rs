//! Recovering an interrupted recording.
//!
//! A file cut off mid-write (kill -9, power loss, disk full) has its header,
//! schemas, channels, metadata and every chunk the writer had closed, then a
//! partial record and no summary. [`repair`] copies every complete record
//! (chunks whose contents decode in full) into a new, valid file with a
//! fresh summary and indexes, and reports what it dropped.

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::records::Record as McapRecord;

use crate::error::{IoContext, RecorderError, Result};
use crate::reader::MAGIC;

/// What [`repair`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RepairReport {
    pub input: PathBuf,
    pub output: PathBuf,
    /// The input already had its summary and footer: nothing to do.
    pub already_complete: bool,
    pub messages: u64,
    pub chunks_kept: u64,
    /// Chunks that were cut off or did not decode.
    pub chunks_dropped: u64,
    pub metadata_records: u64,
    /// Bytes at the end of the input that could not be used.
    pub bytes_dropped: u64,
    /// Log time of the last recovered message, ns.
    pub last_log_time_ns: Option<u64>,
}

/// Is this file complete (summary and footer present)?
pub fn is_complete(path: &Path) -> Result<bool> {
    match crate::reader::EpisodeReader::open(path) {
        Ok(_) => Ok(true),
        Err(RecorderError::Truncated { .. }) => Ok(false),
        Err(e) => Err(e),
    }
}

/// Writes the recoverable content of `input` into `output` (which must not
/// exist). A complete input is reported and not copied.
pub fn repair(input: &Path, output: &Path) -> Result<RepairReport> {
    let mut report = RepairReport {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        ..Default::default()
    };
    if is_complete(input)? {
        report.already_complete = true;
        return Ok(report);
    }
    let bytes = std::fs::read(input).at(input)?;
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(RecorderError::Format {
            path: input.to_path_buf(),
            reason: "not an MCAP file (bad magic): nothing to recover".into(),
        });
    }
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(output)
        .at(output)?;
    let mut out = crate::writer::mcap_options("dexstudio-repair", &Default::default())
        .create(BufWriter::new(file))
        .at(output)?;

    let mut schemas: HashMap<u16, u16> = HashMap::new();
    let mut channels: HashMap<u16, u16> = HashMap::new();
    let mut consumed = MAGIC.len() as u64;

    // Walk records by hand so that we know where the last good one ended.
    let mut pos = MAGIC.len();
    while let Some((op, body, next)) = record_at(&bytes, pos) {
        let record = match mcap::read::parse_record(op, body) {
            Ok(r) => r,
            Err(_) => break,
        };
        let ok = match record {
            McapRecord::Chunk { header, data } => match decode_chunk(header, &data) {
                Some(inner) => {
                    for r in inner {
                        copy(
                            &mut out,
                            r,
                            &mut schemas,
                            &mut channels,
                            &mut report,
                            output,
                        )?;
                    }
                    report.chunks_kept += 1;
                    true
                }
                None => false,
            },
            McapRecord::Footer(_) | McapRecord::DataEnd(_) => {
                consumed = next as u64;
                break;
            }
            r @ (McapRecord::Schema { .. }
            | McapRecord::Channel(_)
            | McapRecord::Message { .. }
            | McapRecord::Metadata(_)
            | McapRecord::Attachment { .. }) => {
                copy(
                    &mut out,
                    r,
                    &mut schemas,
                    &mut channels,
                    &mut report,
                    output,
                )?;
                true
            }
            _ => true,
        };
        if !ok {
            report.chunks_dropped += 1;
            break;
        }
        consumed = next as u64;
        pos = next;
    }
    if (consumed as usize) < bytes.len() && report.chunks_dropped == 0 {
        // A partial record at the end (a chunk cut off mid-write).
        if bytes.get(consumed as usize) == Some(&mcap::records::op::CHUNK) {
            report.chunks_dropped += 1;
        }
    }
    report.bytes_dropped = bytes.len() as u64 - consumed;
    out.finish().at(output)?;
    out.into_inner().flush().at(output)?;
    Ok(report)
}

/// Repairs `path` in place: the recovered file takes its name and the
/// original is kept beside it as `<name>.truncated`.
pub fn repair_in_place(path: &Path) -> Result<RepairReport> {
    let tmp = path.with_extension("mcap.repairing");
    let _ = std::fs::remove_file(&tmp);
    let mut report = repair(path, &tmp)?;
    if report.already_complete {
        report.output = path.to_path_buf();
        return Ok(report);
    }
    let mut backup = path.as_os_str().to_owned();
    backup.push(".truncated");
    let backup = PathBuf::from(backup);
    std::fs::rename(path, &backup).at(path)?;
    std::fs::rename(&tmp, path).at(path)?;
    report.input = backup;
    report.output = path.to_path_buf();
    Ok(report)
}

/// The record at `pos`: opcode, body, offset after it; None if cut off.
fn record_at(bytes: &[u8], pos: usize) -> Option<(u8, &[u8], usize)> {
    let op = *bytes.get(pos)?;
    let len_bytes: [u8; 8] = bytes.get(pos + 1..pos + 9)?.try_into().ok()?;
    let len = usize::try_from(u64::from_le_bytes(len_bytes)).ok()?;
    let start = pos + 9;
    let end = start.checked_add(len)?;
    let body = bytes.get(start..end)?;
    Some((op, body, end))
}

/// All records of a chunk, or None if any fails to decode.
fn decode_chunk<'a>(
    header: mcap::records::ChunkHeader,
    data: &'a [u8],
) -> Option<Vec<McapRecord<'a>>> {
    let reader = mcap::read::ChunkReader::new(header, data).ok()?;
    reader.collect::<mcap::McapResult<Vec<_>>>().ok()
}

fn copy<W: std::io::Write + std::io::Seek>(
    out: &mut mcap::Writer<W>,
    record: McapRecord<'_>,
    schemas: &mut HashMap<u16, u16>,
    channels: &mut HashMap<u16, u16>,
    report: &mut RepairReport,
    path: &Path,
) -> Result<()> {
    match record {
        McapRecord::Schema { header, data } => {
            if let Entry::Vacant(slot) = schemas.entry(header.id) {
                slot.insert(
                    out.add_schema(&header.name, &header.encoding, &data)
                        .at(path)?,
                );
            }
        }
        McapRecord::Channel(c) => {
            if let Entry::Vacant(slot) = channels.entry(c.id) {
                let schema_id = if c.schema_id == 0 {
                    0
                } else {
                    *schemas
                        .get(&c.schema_id)
                        .ok_or_else(|| RecorderError::Format {
                            path: path.to_path_buf(),
                            reason: format!(
                                "channel {} names unknown schema {}",
                                c.topic, c.schema_id
                            ),
                        })?
                };
                let id = out
                    .add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                    .at(path)?;
                slot.insert(id);
            }
        }
        McapRecord::Message { header, data } => {
            let Some(&channel_id) = channels.get(&header.channel_id) else {
                return Ok(());
            };
            let h = mcap::records::MessageHeader {
                channel_id,
                ..header
            };
            out.write_to_known_channel(&h, &data).at(path)?;
            report.messages += 1;
            report.last_log_time_ns = Some(
                report
                    .last_log_time_ns
                    .map_or(header.log_time, |t| t.max(header.log_time)),
            );
        }
        McapRecord::Metadata(m) => {
            out.write_metadata(&m).at(path)?;
            report.metadata_records += 1;
        }
        McapRecord::Attachment { header, data, .. } => {
            out.attach(&mcap::Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name,
                media_type: header.media_type,
                data,
            })
            .at(path)?;
        }
        _ => {}
    }
    Ok(())
}
