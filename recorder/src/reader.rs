//! Reading an episode: summary, metadata, and any subset of channels in
//! log-time order (through the chunk indexes: only the chunks holding the
//! requested channels are read and decompressed).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::sans_io::indexed_reader::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder,
};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};

use crate::error::{IoContext, RecorderError, Result};
use crate::meta::{self, Annotations, EpisodeMeta};

/// The 8 bytes every MCAP file starts (and ends) with.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// One channel of a file.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// One message as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct RawMessage {
    pub topic: Arc<str>,
    pub log_time_ns: u64,
    pub sequence: u32,
    pub data: Vec<u8>,
}

/// The hand as it was recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedHand {
    pub info: devices::HandInfo,
    pub fingers: Vec<String>,
    pub root_frame: String,
    pub links: Vec<String>,
}

/// An episode file opened for reading.
#[derive(Debug)]
pub struct EpisodeReader {
    path: PathBuf,
    file: File,
    summary: mcap::Summary,
    metadata: Vec<(String, BTreeMap<String, String>)>,
}

fn list(m: &BTreeMap<String, String>, k: &str) -> Vec<String> {
    m.get(k)
        .map(|v| {
            v.split(',')
                .filter(|s| !s.is_empty())
                .map(str::to_string)
                .collect()
        })
        .unwrap_or_default()
}

impl EpisodeReader {
    /// Opens a finished episode. A file without its summary (interrupted
    /// recording) is [`RecorderError::Truncated`]; `repair` fixes it.
    pub fn open(path: &Path) -> Result<Self> {
        let mut file = File::open(path).at(path)?;
        let size = file.metadata().at(path)?.len();
        let mut head = [0u8; 8];
        if size < 8 || file.read_exact(&mut head).is_err() || &head != MAGIC {
            return Err(RecorderError::Format {
                path: path.to_path_buf(),
                reason: "not an MCAP file (bad magic)".into(),
            });
        }
        let summary = read_summary(&mut file, size)
            .map_err(|_| RecorderError::Truncated {
                path: path.to_path_buf(),
            })?
            .ok_or_else(|| RecorderError::Truncated {
                path: path.to_path_buf(),
            })?;
        let mut metadata = Vec::new();
        for idx in &summary.metadata_indexes {
            file.seek(SeekFrom::Start(idx.offset)).at(path)?;
            let mut buf = vec![0u8; idx.length as usize];
            file.read_exact(&mut buf).at(path)?;
            let mut lr = mcap::read::LinearReader::sans_magic(&buf);
            match lr.next() {
                Some(Ok(mcap::records::Record::Metadata(m))) => metadata.push((m.name, m.metadata)),
                Some(Err(e)) => return Err(e).at(path),
                _ => {
                    return Err(RecorderError::Format {
                        path: path.to_path_buf(),
                        reason: "metadata index points at something else".into(),
                    });
                }
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            summary,
            metadata,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn summary(&self) -> &mcap::Summary {
        &self.summary
    }

    /// All metadata records in file order (a name may repeat: the last wins).
    pub fn metadata_records(&self) -> &[(String, BTreeMap<String, String>)] {
        &self.metadata
    }

    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// The episode record (the final one when the episode was finished).
    pub fn meta(&self) -> Result<EpisodeMeta> {
        let m = self
            .metadata(meta::EPISODE_RECORD)
            .ok_or_else(|| RecorderError::Format {
                path: self.path.clone(),
                reason: format!(
                    "no `{}` metadata: not a dexstudio episode",
                    meta::EPISODE_RECORD
                ),
            })?;
        EpisodeMeta::from_map(m)
    }

    pub fn annotations(&self) -> Result<Option<Annotations>> {
        self.metadata(meta::ANNOTATIONS_RECORD)
            .map(Annotations::from_map)
            .transpose()
    }

    pub fn hand(&self) -> Result<RecordedHand> {
        let m = self
            .metadata(meta::HAND_RECORD)
            .ok_or_else(|| RecorderError::Format {
                path: self.path.clone(),
                reason: format!("no `{}` metadata", meta::HAND_RECORD),
            })?;
        Ok(RecordedHand {
            info: meta::hand_info_from_map(m)?,
            fingers: list(m, "fingers"),
            root_frame: m.get("root_frame").cloned().unwrap_or_default(),
            links: list(m, "links"),
        })
    }

    /// Channels sorted by topic, with message counts from the statistics.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        let counts = self
            .summary
            .stats
            .as_ref()
            .map(|s| s.channel_message_counts.clone())
            .unwrap_or_default();
        let mut out: Vec<ChannelInfo> = self
            .summary
            .channels
            .values()
            .map(|c| ChannelInfo {
                id: c.id,
                topic: c.topic.clone(),
                schema: c
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                schema_encoding: c
                    .schema
                    .as_ref()
                    .map(|s| s.encoding.clone())
                    .unwrap_or_default(),
                message_encoding: c.message_encoding.clone(),
                messages: counts.get(&c.id).copied().unwrap_or(0),
            })
            .collect();
        out.sort_by(|a, b| a.topic.cmp(&b.topic));
        out
    }

    /// Messages of `topics` (all when empty) in log-time order.
    pub fn messages(&mut self, topics: &[&str]) -> Result<Messages<'_>> {
        let mut opts = IndexedReaderOptions::new().with_order(ReadOrder::LogTime);
        if !topics.is_empty() {
            opts = opts.include_topics(topics.iter().map(|t| t.to_string()));
        }
        let reader = IndexedReader::new_with_options(&self.summary, opts).at(&self.path)?;
        let topic_of = self
            .summary
            .channels
            .iter()
            .map(|(id, c)| (*id, Arc::<str>::from(c.topic.as_str())))
            .collect();
        Ok(Messages {
            path: &self.path,
            file: &mut self.file,
            reader,
            topic_of,
            buf: Vec::new(),
        })
    }

    /// The cameras recorded (from their `/camera/<name>/color` channels).
    pub fn camera_names(&self) -> Vec<String> {
        self.channels()
            .into_iter()
            .filter_map(|c| {
                c.topic
                    .strip_prefix("/camera/")
                    .and_then(|t| t.strip_suffix("/color"))
                    .map(str::to_owned)
            })
            .collect()
    }

    /// A camera's colour frames as recorded (PNG bytes, decode with
    /// [`crate::image::decode_png_rgb8`]), with their capture times.
    pub fn camera_color_png(&mut self, camera: &str) -> Result<Vec<(u64, Vec<u8>)>> {
        Ok(self
            .read_topic::<foxglove::messages::CompressedImage>(
                &crate::schema::topic::camera_color(camera),
            )?
            .into_iter()
            .map(|(t, m)| (t, m.data.to_vec()))
            .collect())
    }

    /// Decodes every message of one topic as `M`.
    pub fn read_topic<M: prost::Message + Default>(
        &mut self,
        topic: &str,
    ) -> Result<Vec<(u64, M)>> {
        let schema = self
            .channels()
            .into_iter()
            .find(|c| c.topic == topic)
            .map(|c| c.schema)
            .unwrap_or_default();
        let path = self.path.clone();
        let mut out = Vec::new();
        for m in self.messages(&[topic])? {
            let m = m?;
            let decoded = M::decode(m.data.as_slice()).map_err(|source| RecorderError::Decode {
                path: path.clone(),
                topic: topic.to_string(),
                schema: schema.clone(),
                log_time_ns: m.log_time_ns,
                source,
            })?;
            out.push((m.log_time_ns, decoded));
        }
        Ok(out)
    }
}

fn read_summary(file: &mut File, size: u64) -> mcap::McapResult<Option<mcap::Summary>> {
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Iterator over messages in log-time order.
pub struct Messages<'a> {
    path: &'a Path,
    file: &'a mut File,
    reader: IndexedReader,
    topic_of: std::collections::HashMap<u16, Arc<str>>,
    buf: Vec<u8>,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("path", &self.path)
            .finish()
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<RawMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let event = match self.reader.next_event()? {
                Ok(e) => e,
                Err(e) => return Some(Err(e).at(self.path)),
            };
            match event {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    self.buf.resize(length, 0);
                    let read = self
                        .file
                        .seek(SeekFrom::Start(offset))
                        .and_then(|_| self.file.read_exact(&mut self.buf));
                    if let Err(e) = read {
                        return Some(Err(e).at(self.path));
                    }
                    if let Err(e) = self.reader.insert_chunk_record_data(offset, &self.buf) {
                        return Some(Err(e).at(self.path));
                    }
                }
                IndexedReadEvent::Message { header, data } => {
                    let topic = self
                        .topic_of
                        .get(&header.channel_id)
                        .cloned()
                        .unwrap_or_else(|| Arc::from(""));
                    return Some(Ok(RawMessage {
                        topic,
                        log_time_ns: header.log_time,
                        sequence: header.sequence,
                        data: data.to_vec(),
                    }));
                }
            }
        }
    }
}
