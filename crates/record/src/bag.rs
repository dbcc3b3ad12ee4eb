//! ROS 2 bags (rosbag2) read without ROS: a bag directory (its `metadata.yaml` names the
//! storage and the files) or one storage file, in either storage rosbag2 writes: MCAP (the
//! default since ROS 2 Iron) or sqlite3 (`.db3`, the default before).
//!
//! The reader hands out each topic's serialized messages in log-time order; [`crate::cdr`]
//! decodes them. Files are read whole (a bag of a few minutes of one LiDAR is a few GB at
//! most; streaming is for later).

use crate::error::{Error, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The storages a bag can be in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageId {
    /// `mcap`: MCAP files with CDR messages.
    Mcap,
    /// `sqlite3`: SQLite databases with `topics` and `messages` tables.
    Sqlite3,
}

impl StorageId {
    /// From rosbag2's `storage_identifier`.
    pub fn parse(id: &str) -> Option<StorageId> {
        match id {
            "mcap" => Some(StorageId::Mcap),
            "sqlite3" => Some(StorageId::Sqlite3),
            _ => None,
        }
    }

    /// By the file's first bytes.
    fn sniff(head: &[u8]) -> Option<StorageId> {
        if head.starts_with(mcap::MAGIC) {
            Some(StorageId::Mcap)
        } else if head.starts_with(b"SQLite format 3\0") {
            Some(StorageId::Sqlite3)
        } else {
            None
        }
    }
}

/// One topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Its name (`/ouster/points`).
    pub name: String,
    /// Its message type (`sensor_msgs/msg/PointCloud2`).
    pub type_name: String,
    /// Messages on it.
    pub count: usize,
}

/// One serialized message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// When it was recorded (ns).
    pub log_time_ns: u64,
    /// Its CDR bytes.
    pub data: Vec<u8>,
}

/// One storage file of a bag.
enum File {
    Mcap { path: PathBuf, bytes: Vec<u8> },
    Sqlite { path: PathBuf, db: rusqlite::Connection },
}

/// An open bag.
pub struct Bag {
    path: PathBuf,
    storage: StorageId,
    files: Vec<File>,
    topics: Vec<Topic>,
}

#[derive(serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: Info,
}

#[derive(serde::Deserialize)]
struct Info {
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
}

impl Bag {
    /// Opens a bag directory or one `.mcap` / `.db3` file.
    pub fn open(path: &Path) -> Result<Bag> {
        let shown = path.display().to_string();
        let (storage, paths) = if path.is_dir() {
            let meta = path.join("metadata.yaml");
            if meta.is_file() {
                let text = storey_cloud::read_text(&meta, 1 << 20).map_err(|e| Error::io(&meta, e))?;
                let m: Metadata = serde_saphyr::from_str(&text).map_err(|e| Error::Storage {
                    path: meta.display().to_string(),
                    detail: format!("not a rosbag2 metadata.yaml: {e}"),
                })?;
                let id = &m.rosbag2_bagfile_information.storage_identifier;
                let storage = StorageId::parse(id).ok_or_else(|| Error::Storage {
                    path: meta.display().to_string(),
                    detail: format!("storage_identifier '{id}' is not one storey reads (mcap, sqlite3)"),
                })?;
                let root = path.canonicalize().map_err(|e| Error::io(path, e))?;
                let mut files = Vec::new();
                for f in &m.rosbag2_bagfile_information.relative_file_paths {
                    files.push(inside(path, &root, f).map_err(|detail| Error::Storage {
                        path: meta.display().to_string(),
                        detail: format!("relative_file_paths entry '{f}': {detail}"),
                    })?);
                }
                (storage, files)
            } else {
                let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                    .map_err(|e| Error::io(path, e))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|x| x == "mcap" || x == "db3"))
                    .collect();
                files.sort();
                let Some(first) = files.first() else {
                    return Err(Error::Storage {
                        path: shown,
                        detail: "no metadata.yaml and no .mcap or .db3 file in the directory".into(),
                    });
                };
                (sniff(first)?, files)
            }
        } else {
            (sniff(path)?, vec![path.to_path_buf()])
        };
        if paths.is_empty() {
            return Err(Error::Storage { path: shown, detail: "metadata.yaml lists no files".into() });
        }
        let mut files = Vec::new();
        for p in paths {
            if sniff(&p)? != storage {
                return Err(Error::Storage {
                    path: p.display().to_string(),
                    detail: format!("is not {storage:?} storage like the rest of the bag"),
                });
            }
            files.push(match storage {
                StorageId::Mcap => File::Mcap { bytes: std::fs::read(&p).map_err(|e| Error::io(&p, e))?, path: p },
                StorageId::Sqlite3 => File::Sqlite { db: open_db(&p)?, path: p },
            });
        }
        let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
        for f in &files {
            for t in file_topics(f)? {
                let entry = topics.entry(t.name.clone()).or_insert(Topic { count: 0, ..t.clone() });
                if entry.type_name != t.type_name {
                    return Err(Error::Topic {
                        topic: t.name,
                        detail: format!("is {} in one file and {} in another", entry.type_name, t.type_name),
                    });
                }
                entry.count += t.count;
            }
        }
        Ok(Bag { path: path.to_path_buf(), storage, files, topics: topics.into_values().collect() })
    }

    /// The bag's storage.
    pub fn storage(&self) -> StorageId {
        self.storage
    }

    /// Its topics, by name.
    pub fn topics(&self) -> &[Topic] {
        &self.topics
    }

    /// The messages of `topic`, which must be of type `type_name`, in log-time order.
    pub fn messages(&self, topic: &str, type_name: &str) -> Result<Vec<Message>> {
        let Some(t) = self.topics.iter().find(|t| t.name == topic) else {
            let names: Vec<&str> = self.topics.iter().map(|t| t.name.as_str()).collect();
            return Err(Error::Topic {
                topic: topic.into(),
                detail: format!("not in {} (its topics: {})", self.path.display(), names.join(", ")),
            });
        };
        if t.type_name != type_name {
            return Err(Error::Topic { topic: topic.into(), detail: format!("is {}, not {type_name}", t.type_name) });
        }
        let mut out = Vec::with_capacity(t.count);
        for f in &self.files {
            match f {
                File::Mcap { path, bytes } => mcap_each(path, bytes, |m| {
                    if m.channel.topic == topic {
                        out.push(Message { log_time_ns: m.log_time, data: m.data.into_owned() });
                    }
                    Ok(())
                })?,
                File::Sqlite { path, db } => sqlite_messages(path, db, topic, &mut out)?,
            }
        }
        if out.len() != t.count {
            return Err(Error::Topic {
                topic: topic.into(),
                detail: format!("the bag's index counts {} messages, its data holds {}", t.count, out.len()),
            });
        }
        out.sort_by_key(|m| m.log_time_ns);
        Ok(out)
    }
}

fn sniff(path: &Path) -> Result<StorageId> {
    use std::io::Read;
    let mut head = [0u8; 16];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let n = f.read(&mut head).map_err(|e| Error::io(path, e))?;
    StorageId::sniff(&head[..n]).ok_or_else(|| Error::Storage {
        path: path.display().to_string(),
        detail: "neither an MCAP file nor an SQLite database (by its first bytes)".into(),
    })
}

/// `dir/rel` for a file a bag's `metadata.yaml` names: a plain relative path whose target,
/// symbolic links followed, is inside `dir` (canonically `root`; an entry `/etc/passwd` or
/// `../x` was opened).
fn inside(dir: &Path, root: &Path, rel: &str) -> std::result::Result<PathBuf, String> {
    use std::path::Component;
    let p = Path::new(rel);
    if rel.is_empty() || !p.components().all(|c| matches!(c, Component::Normal(_) | Component::CurDir)) {
        return Err("not a path relative to the bag folder (absolute, or through '..')".into());
    }
    let joined = dir.join(p);
    let real = joined.canonicalize().map_err(|e| format!("{}: {e}", joined.display()))?;
    if !real.starts_with(root) {
        return Err(format!("leads outside the bag folder, to {}", real.display()));
    }
    Ok(joined)
}

fn open_db(path: &Path) -> Result<rusqlite::Connection> {
    let flags = rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let fail = |detail: String| Error::Sqlite { path: path.display().to_string(), detail };
    let db = rusqlite::Connection::open_with_flags(path, flags).map_err(|e| fail(e.to_string()))?;
    // rosbag2's two tables must be tables: a view (a recursive one never ends) or a missing
    // one is refused before any query runs over it.
    for table in ["topics", "messages"] {
        let kind: Option<String> = db
            .query_row("SELECT type FROM sqlite_master WHERE name = ?1", [table], |r| r.get(0))
            .map(Some)
            .or_else(|e| if e == rusqlite::Error::QueryReturnedNoRows { Ok(None) } else { Err(e) })
            .map_err(|e| fail(e.to_string()))?;
        match kind.as_deref() {
            Some("table") => {}
            Some(other) => return Err(fail(format!("`{table}` is a {other}, not a table (not a rosbag2 database)"))),
            None => return Err(fail(format!("no `{table}` table (not a rosbag2 database)"))),
        }
    }
    Ok(db)
}

fn sqlite_err(path: &Path) -> impl Fn(rusqlite::Error) -> Error + '_ {
    move |e| Error::Sqlite { path: path.display().to_string(), detail: e.to_string() }
}

/// Longest MCAP record storey reads (bytes): a record inside a chunk may be longer than the
/// file (a compressed chunk), so 16 times the file, at least 64 MiB, at most 4 GiB.
fn record_limit(file_len: usize) -> usize {
    let max = usize::try_from(4u64 << 30).unwrap_or(usize::MAX);
    file_len.saturating_mul(16).clamp(64 << 20, max)
}

/// Reads length-prefixed fields of a record.
struct Fields<'a> {
    data: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    fn skip(&mut self, n: usize) -> bool {
        let ok = self.data.len() - self.at >= n;
        self.at += if ok { n } else { 0 };
        ok
    }

    /// A `u32` length and that many bytes, within `end`.
    fn prefixed(&mut self, end: usize) -> Option<usize> {
        let head = self.data.get(self.at..self.at + 4)?;
        let n = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
        self.at += 4;
        (end - self.at.min(end) >= n).then(|| {
            self.at += n;
            n
        })
    }
}

/// Whether the length-prefixed fields of a schema or channel record fit inside it: the `mcap`
/// crate reserves a prefix's length before it reads the bytes, so a string claiming 2³² bytes
/// in a short record would allocate 4 GiB (found by `fuzz/fuzz_targets/bag.rs`).
fn fields_fit(opcode: u8, data: &[u8]) -> bool {
    use mcap::records::op;
    let mut f = Fields { data, at: 0 };
    let end = data.len();
    match opcode {
        // id, name, encoding, data.
        op::SCHEMA => f.skip(2) && f.prefixed(end).is_some() && f.prefixed(end).is_some() && f.prefixed(end).is_some(),
        // id, schema id, topic, message encoding, then the metadata map: its byte length and
        // key/value string pairs inside it.
        op::CHANNEL => {
            if !(f.skip(4) && f.prefixed(end).is_some() && f.prefixed(end).is_some()) {
                return false;
            }
            let Some(len) = f.prefixed(end) else { return false };
            let map_end = f.at;
            f.at -= len;
            while f.at < map_end {
                if f.prefixed(map_end).is_none() || f.prefixed(map_end).is_none() {
                    return false;
                }
            }
            true
        }
        _ => true,
    }
}

/// Every message of an MCAP file in file order; a truncated or corrupt file is an error
/// naming how far it read.
///
/// This is `mcap::MessageStream`'s reading driven by hand: its chunk reader has no record
/// length limit, so a record length near 2⁶⁴ overflows inside the crate (mcap 0.26, found by
/// `fuzz/fuzz_targets/bag.rs`); here the sans-I/O reader runs with [`record_limit`]. As
/// there, schemas and channels are linked as they come and the summary after the data end
/// is not read again.
fn mcap_each(path: &Path, bytes: &[u8], mut each: impl FnMut(mcap::Message) -> Result<()>) -> Result<()> {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    use std::borrow::Cow;
    let fail = |n: usize, e: mcap::McapError| Error::Mcap {
        path: path.display().to_string(),
        detail: format!("{e} (after {n} complete messages of the file's {} bytes)", bytes.len()),
    };
    // Each chunk's CRC is checked before any of its messages is handed out, and the data
    // section's at its end (a CRC of 0 means none was written, as the format says).
    let options = LinearReaderOptions::default()
        .with_record_length_limit(record_limit(bytes.len()))
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true);
    let mut reader = LinearReader::new_with_options(options);
    let mut channels = mcap::read::ChannelAccumulator::default();
    let (mut rest, mut n) = (bytes, 0usize);
    loop {
        let record = match reader.next_event() {
            None => return Ok(()),
            Some(Err(e)) => return Err(fail(n, e)),
            Some(Ok(LinearReadEvent::ReadRequest(need))) => {
                let len = need.min(rest.len());
                reader.insert(len).copy_from_slice(&rest[..len]);
                reader.notify_read(len);
                rest = &rest[len..];
                continue;
            }
            Some(Ok(LinearReadEvent::Record { data, opcode })) => {
                use mcap::records::op;
                // Only what messages need; the rest (attachments, metadata, indexes) is skipped
                // unparsed.
                if ![op::SCHEMA, op::CHANNEL, op::MESSAGE, op::DATA_END].contains(&opcode) {
                    continue;
                }
                if !fields_fit(opcode, data) {
                    return Err(fail(n, mcap::McapError::UnexpectedEof));
                }
                mcap::parse_record(opcode, data).map(Record::into_owned)
            }
        };
        match record.map_err(|e| fail(n, e))? {
            Record::Schema { header, data } => {
                channels.add_schema(header, Cow::Owned(data.into_owned())).map_err(|e| fail(n, e))?
            }
            Record::Channel(c) => channels.add_channel(c).map_err(|e| fail(n, e))?,
            Record::Message { header, data } => {
                let channel = channels
                    .get(header.channel_id)
                    .ok_or_else(|| fail(n, mcap::McapError::UnknownChannel(header.sequence, header.channel_id)))?;
                each(mcap::Message {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: Cow::Owned(data.into_owned()),
                })?;
                n += 1;
            }
            // The summary repeats the schemas and channels: the messages are all read.
            Record::DataEnd(_) => return Ok(()),
            _ => {}
        }
    }
}

fn file_topics(f: &File) -> Result<Vec<Topic>> {
    match f {
        File::Mcap { path, bytes } => {
            let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
            let mut add = |c: &mcap::Channel, count: usize| {
                if c.message_encoding != "cdr" {
                    return Err(Error::Topic {
                        topic: c.topic.clone(),
                        detail: format!("message encoding '{}', not cdr (not a rosbag2 topic)", c.message_encoding),
                    });
                }
                let type_name = c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                let name = c.topic.clone();
                topics.entry(name.clone()).or_insert(Topic { name, type_name, count: 0 }).count += count;
                Ok(())
            };
            // Every message once: the counts are the data's own (a summary's statistics
            // could claim any count).
            mcap_each(path, bytes, |m| add(&m.channel, 1))?;
            Ok(topics.into_values().collect())
        }
        File::Sqlite { path, db } => {
            let err = sqlite_err(path);
            let mut q = db
                .prepare(
                    "SELECT t.name, t.type, (SELECT COUNT(*) FROM messages m WHERE m.topic_id = t.id) \
                     FROM topics t ORDER BY t.name",
                )
                .map_err(&err)?;
            let rows = q
                .query_map([], |r| {
                    Ok(Topic { name: r.get(0)?, type_name: r.get(1)?, count: r.get::<_, i64>(2)?.max(0) as usize })
                })
                .map_err(&err)?;
            rows.collect::<std::result::Result<Vec<_>, _>>().map_err(&err)
        }
    }
}

fn sqlite_messages(path: &Path, db: &rusqlite::Connection, topic: &str, out: &mut Vec<Message>) -> Result<()> {
    let err = sqlite_err(path);
    let mut q = db
        .prepare(
            "SELECT m.timestamp, m.data FROM messages m JOIN topics t ON t.id = m.topic_id \
             WHERE t.name = ?1 ORDER BY m.timestamp, m.id",
        )
        .map_err(&err)?;
    let rows = q
        .query_map([topic], |r| Ok(Message { log_time_ns: r.get::<_, i64>(0)?.max(0) as u64, data: r.get(1)? }))
        .map_err(&err)?;
    for m in rows {
        out.push(m.map_err(&err)?);
    }
    Ok(())
}
