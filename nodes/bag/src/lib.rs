//! MCAP bags the way rosbag2's MCAP storage plugin writes them, so that any MCAP tool reads them:
//!
//! - profile `ros2`; one schema per message type, named `pkg/msg/Type`, encoding `ros2msg`, data
//!   the self-contained `.msg` text with its dependencies ([`qvec_msgs::ros2msg_schema`]);
//! - one channel per topic, named as in ROS 2 (`/qvec/sim_state`), message encoding `cdr`, channel
//!   metadata `offered_qos_profiles` (rosbag2's YAML);
//! - each message's bytes exactly as on the wire: the 4-byte CDR encapsulation header
//!   (`00 01 00 00` for little-endian CDR) and the payload; log time = receive time, publish
//!   time = the writer's source timestamp, both in ns since the Unix epoch;
//! - zstd-compressed chunks, written when they reach the chunk size and whenever the recorder
//!   flushes (each episode end and every few seconds), so a killed recorder loses at most the
//!   chunk in progress;
//! - a metadata record [`RUN_METADATA`] with the run's config, and [`ENV_METADATA`] with the
//!   environment spec the sim announced;
//! - on a clean finish, the summary section (schemas, channels, statistics, chunk and metadata
//!   indexes) and the footer.
//!
//! Reading ([`Bag::open`]) walks the file record by record (no index needed) and reports a
//! damaged or truncated file as a [`BagError`] naming the offset; [`Bag::open_lenient`] returns
//! every message of every complete chunk before the damage; [`recover`] writes those to a fresh,
//! complete file.
//!
//! [`profile`]: what a recording keeps (`recorder --profile`); [`summary`]: what a bag holds,
//! for people (`bag summary`).

pub mod profile;
pub mod summary;
pub use profile::RecordProfile;

use mcap::records::{self, MessageHeader, Record};
use mcap::{Compression, WriteOptions};
use qvec_msgs::RosMessage;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub const PROFILE: &str = "ros2";
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";
/// Metadata record with the run's configuration (operator, costs, seed, hyper-parameters,
/// versions).
pub const RUN_METADATA: &str = "qvec_run";
/// Metadata record with the environment spec of the run's START message.
pub const ENV_METADATA: &str = "qvec_env";

/// The [`ENV_METADATA`] record of a run: its environment's name, action sizes, state size,
/// horizon, number of episodes and spec (JSON), as the recorder writes it from the sim's START
/// and the Python package from the environment it steps.
pub fn env_metadata(run_id: &str, env_name: &str, action_sizes: &[u32], state_dim: u32, horizon: u64, episodes: u64, spec_json: &str) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    m.insert("run_id".into(), run_id.to_string());
    m.insert("env_name".into(), env_name.to_string());
    m.insert("action_sizes".into(), format!("{action_sizes:?}"));
    m.insert("state_dim".into(), state_dim.to_string());
    m.insert("horizon".into(), horizon.to_string());
    m.insert("episodes".into(), episodes.to_string());
    m.insert("spec_json".into(), spec_json.to_string());
    m
}
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Default uncompressed chunk size: small enough that a chunk closes every second or so of a
/// training run, large enough to compress well.
pub const DEFAULT_CHUNK_SIZE: u64 = 256 * 1024;

/// Why a bag could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("cannot {what} {path}: {source}")]
    Io { what: &'static str, path: PathBuf, source: std::io::Error },
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap { path: PathBuf },
    #[error(
        "{path} is damaged at byte {offset} of {len}: {detail}; the {messages} messages before it are readable: \
         `bag recover {path} OUT.mcap` writes them to a complete file"
    )]
    Damaged { path: PathBuf, offset: u64, len: u64, detail: String, messages: usize },
    #[error(
        "{path} is truncated after {len} bytes ({detail}: the recorder was stopped without finishing the file); \
         the {messages} messages of its complete chunks are readable: `bag recover {path} OUT.mcap` writes them to a complete file"
    )]
    Truncated { path: PathBuf, len: u64, detail: String, messages: usize },
    /// With the error's causes (an I/O error's "No space left on device" among them).
    #[error("MCAP: {}", chain(.0))]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Other(String),
}

pub type Result<T, E = BagError> = std::result::Result<T, E>;

/// An error and its causes, joined by ": ".
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let c_s = c.to_string();
        if !s.contains(&c_s) {
            s.push_str(": ");
            s.push_str(&c_s);
        }
        cause = c.source();
    }
    s
}

// ---------------------------------------------------------------------------------------------
// CDR and QoS: the messages crate's, re-exported for the bag's readers and writers.

pub use qvec_msgs::topics::{qos_depth, qos_yaml, Qos};
pub use qvec_msgs::{cdr_encode, CDR_LE_HEADER};

/// Decode a bag message's CDR bytes (see [`qvec_msgs::cdr_decode`]).
pub fn cdr_decode<T: serde::de::DeserializeOwned>(data: &[u8]) -> Result<T> {
    qvec_msgs::cdr_decode(data).map_err(|e| BagError::Other(e.0))
}

// ---------------------------------------------------------------------------------------------
// Writer

/// Options of a bag writer.
#[derive(Clone, Debug)]
pub struct WriterOptions {
    /// Uncompressed bytes after which a chunk is closed.
    pub chunk_size: u64,
    /// zstd (rosbag2's default "zstd_fast"-like); false writes uncompressed chunks.
    pub compress: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self { chunk_size: DEFAULT_CHUNK_SIZE, compress: true }
    }
}

/// Writes a bag. Dropping it without [`BagWriter::finish`] leaves a file without summary,
/// readable up to its last complete chunk.
pub struct BagWriter {
    w: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    channels: BTreeMap<String, u16>,
    sequences: BTreeMap<u16, u32>,
    pub messages: u64,
}

fn io_err<'a>(what: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> BagError + 'a {
    move |source| BagError::Io { what, path: path.to_path_buf(), source }
}

impl BagWriter {
    /// Create (or replace) `path`; its folder is created when missing.
    pub fn create(path: &Path, opts: &WriterOptions) -> Result<Self> {
        if let Some(d) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(d).map_err(io_err("create the folder of", path))?;
        }
        let f = File::create(path).map_err(io_err("create", path))?;
        let w = WriteOptions::new()
            .profile(PROFILE)
            .library(format!("qvec-arms {} (mcap-rs 0.26)", env!("CARGO_PKG_VERSION")))
            .compression(if opts.compress { Some(Compression::Zstd) } else { None })
            .chunk_size(Some(opts.chunk_size))
            .create(BufWriter::with_capacity(1 << 16, f))?;
        Ok(Self { w: Some(w), path: path.to_path_buf(), channels: BTreeMap::new(), sequences: BTreeMap::new(), messages: 0 })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn w(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.w.as_mut().expect("bag writer not finished")
    }

    /// The channel of `topic` with type `ros_type` ("pkg/msg/Type"), created on first use with
    /// the type's `ros2msg` schema. `qos` goes into `offered_qos_profiles`.
    pub fn channel(&mut self, topic: &str, ros_type: &str, qos: Qos) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema = qvec_msgs::ros2msg_schema(ros_type)
            .ok_or_else(|| BagError::Other(format!("no message definition for type {ros_type:?} (topic {topic})")))?;
        self.channel_with_schema(topic, ros_type, SCHEMA_ENCODING, schema.as_bytes(), MESSAGE_ENCODING, &{
            let mut m = BTreeMap::new();
            m.insert("offered_qos_profiles".to_string(), qos_yaml(qos));
            m
        })
    }

    /// A channel with an explicit schema (recovery copies the original ones).
    pub fn channel_with_schema(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema: &[u8],
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let w = self.w();
        let sid = w.add_schema(schema_name, schema_encoding, schema)?;
        let id = w.add_channel(sid, topic, message_encoding, metadata)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Write one message's bytes (CDR with header) on a channel from [`Self::channel`].
    pub fn write_raw(&mut self, channel: u16, log_time: u64, publish_time: u64, data: &[u8]) -> Result<()> {
        let seq = self.sequences.entry(channel).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = MessageHeader { channel_id: channel, sequence: *seq, log_time, publish_time };
        self.w().write_to_known_channel(&header, data)?;
        self.messages += 1;
        Ok(())
    }

    /// Serialise and write a typed message on `topic` (channel created on first use).
    pub fn write_message<T: RosMessage>(&mut self, topic: &str, msg: &T, log_time: u64, publish_time: u64) -> Result<()> {
        let ch = self.channel(topic, &T::ros_name(), Qos::volatile(16))?;
        self.write_raw(ch, log_time, publish_time, &cdr_encode(msg))
    }

    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<()> {
        self.w().write_metadata(&records::Metadata { name: name.to_string(), metadata })?;
        Ok(())
    }

    /// Close the chunk in progress and flush it to the file: every message written so far
    /// survives a SIGKILL from here on.
    pub fn flush(&mut self) -> Result<()> {
        self.w().flush()?;
        Ok(())
    }

    /// Write the summary section and footer.
    pub fn finish(mut self) -> Result<()> {
        let mut w = self.w.take().expect("finish once");
        w.finish()?;
        let mut inner = w.into_inner();
        std::io::Write::flush(&mut inner).map_err(io_err("write", &self.path))?;
        inner.get_ref().sync_all().map_err(io_err("sync", &self.path))?;
        Ok(())
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        // Not finished: keep what the chunks hold (the caller is failing; don't write a summary
        // that might claim more than the file has).
        if let Some(mut w) = self.w.take() {
            let _ = w.flush();
            std::mem::forget(w); // skip mcap's finish-on-drop
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Reader

/// A channel of a bag with its schema.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: Vec<u8>,
}

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct BagMessage {
    pub channel: u16,
    pub sequence: u32,
    /// Receive time, ns since the Unix epoch.
    pub log_time: u64,
    /// The publisher's source timestamp, ns since the Unix epoch.
    pub publish_time: u64,
    /// CDR bytes with encapsulation header.
    pub data: Vec<u8>,
}

/// Where and why reading stopped early.
#[derive(Clone, Debug, PartialEq)]
pub struct Damage {
    pub offset: u64,
    pub detail: String,
    /// The file just ends (no footer) rather than holding a bad record.
    pub truncated: bool,
}

/// The largest chunk this reader inflates, bytes (the recorder closes chunks at
/// [`DEFAULT_CHUNK_SIZE`]; rosbag2 and Foxglove write a few MB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// A whole bag in memory (bags of this project are tens of MB at most).
#[derive(Clone, Debug, Default)]
pub struct Bag {
    pub path: PathBuf,
    pub len: u64,
    pub profile: String,
    pub library: String,
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// Metadata records in file order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages in file order.
    pub messages: Vec<BagMessage>,
    pub chunks: usize,
    /// None: the file was read to its footer.
    pub damage: Option<Damage>,
}

impl Bag {
    /// Read a complete bag; a damaged or truncated one is an error that says how to recover it.
    pub fn open(path: &Path) -> Result<Bag> {
        let bag = Self::open_lenient(path)?;
        match &bag.damage {
            None => Ok(bag),
            Some(d) if d.truncated => {
                Err(BagError::Truncated { path: bag.path.clone(), len: bag.len, detail: d.detail.clone(), messages: bag.messages.len() })
            }
            Some(d) => Err(BagError::Damaged {
                path: bag.path.clone(),
                offset: d.offset,
                len: bag.len,
                detail: d.detail.clone(),
                messages: bag.messages.len(),
            }),
        }
    }

    /// Read every message of the complete chunks up to the first damage (see [`Bag::damage`]).
    /// Errors only when the file cannot be read or is no MCAP file at all.
    pub fn open_lenient(path: &Path) -> Result<Bag> {
        let buf = std::fs::read(path).map_err(io_err("read", path))?;
        Self::parse(path, &buf)
    }

    fn parse(path: &Path, buf: &[u8]) -> Result<Bag> {
        if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
            return Err(BagError::NotMcap { path: path.to_path_buf() });
        }
        let mut bag = Bag { path: path.to_path_buf(), len: buf.len() as u64, ..Default::default() };
        let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
        let mut pos = MAGIC.len();
        // Record by record, up to the footer or the first damage.
        bag.damage = loop {
            let (record, next) = match next_record(buf, pos) {
                Ok(r) => r,
                Err(d) => break Some(d),
            };
            match bag.take_record(record, buf, pos, next, &mut schemas) {
                Ok(true) => pos = next,
                Ok(false) => break None,
                Err(d) => break Some(d),
            }
        };
        Ok(bag)
    }

    /// Takes the record that starts at `pos` of the file `buf` (the next starts at `next`):
    /// Ok(false) at the footer, the damage for a record that contradicts the file.
    fn take_record(
        &mut self,
        record: Record<'_>,
        buf: &[u8],
        pos: usize,
        next: usize,
        schemas: &mut BTreeMap<u16, (String, String, Vec<u8>)>,
    ) -> std::result::Result<bool, Damage> {
        let damage = |detail: String| Damage { offset: pos as u64, detail, truncated: false };
        match record {
            Record::Header(h) => {
                self.profile = h.profile;
                self.library = h.library;
            }
            Record::DataEnd(end) => {
                // MCAP: the CRC-32 of every byte from the file's start up to this record
                // (0 = not computed). It catches damage outside chunks (metadata, schemas)
                // that the chunk CRCs cannot see.
                let crc = crc32fast::hash(&buf[..pos]);
                if end.data_section_crc != 0 && end.data_section_crc != crc {
                    return Err(damage(format!("data section CRC mismatch: the file says {:08x}, its bytes give {crc:08x}", end.data_section_crc)));
                }
            }
            Record::Footer(_) => {
                if buf.len() < next + MAGIC.len() || &buf[next..next + MAGIC.len()] != MAGIC {
                    return Err(Damage { offset: next as u64, detail: "no MCAP magic after the footer".into(), truncated: true });
                }
                return Ok(false);
            }
            Record::Chunk { header, data } => self.take_chunk(&header, &data, schemas).map_err(damage)?,
            other => {
                let mut msgs = Vec::new();
                take(other, schemas, &mut self.channels, &mut msgs, &mut self.metadata).map_err(damage)?;
                self.messages.extend(msgs);
            }
        }
        Ok(true)
    }

    /// All of a chunk's schemas, channels and messages, or none of them (its metadata records
    /// are kept up to a bad record).
    fn take_chunk(
        &mut self,
        header: &mcap::records::ChunkHeader,
        data: &[u8],
        schemas: &mut BTreeMap<u16, (String, String, Vec<u8>)>,
    ) -> std::result::Result<(), String> {
        let mut s2 = schemas.clone();
        let mut c2 = self.channels.clone();
        let mut msgs = Vec::new();
        for r in chunk_records(header, data)? {
            take(r, &mut s2, &mut c2, &mut msgs, &mut self.metadata)?;
        }
        *schemas = s2;
        self.channels = c2;
        self.messages.extend(msgs);
        self.chunks += 1;
        Ok(())
    }

    pub fn channel_of(&self, m: &BagMessage) -> &ChannelInfo {
        &self.channels[&m.channel]
    }

    /// The messages on topics whose name ends with `/<base>` (e.g. "sim_state"), in file order.
    pub fn on_topic<'a>(&'a self, base: &'a str) -> impl Iterator<Item = &'a BagMessage> + 'a {
        let ids: Vec<u16> = self.channels.values().filter(|c| c.topic.rsplit('/').next() == Some(base)).map(|c| c.id).collect();
        self.messages.iter().filter(move |m| ids.contains(&m.channel))
    }

    /// Decode the messages of a type on topics ending with `/<base>`; undecodable ones are an
    /// error naming the message.
    pub fn decode_all<T: RosMessage>(&self, base: &str) -> Result<Vec<(u64, T)>> {
        self.on_topic(base)
            .map(|m| {
                T::decode_recorded(&m.data).map(|v| (m.log_time, v)).map_err(|e| {
                    BagError::Other(format!("{}: message {} on {}: {e}", self.path.display(), m.sequence, self.channel_of(m).topic))
                })
            })
            .collect()
    }

    /// The first metadata record called `name`.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.iter().find(|(n, _)| n == name).map(|(_, m)| m)
    }
}

/// The record at `pos` of the file `buf` and where the next one starts, or the damage there: a
/// file that ends (no footer, a record cut off), or a record that does not parse.
fn next_record(buf: &[u8], pos: usize) -> std::result::Result<(Record<'_>, usize), Damage> {
    let truncated = |detail: String| Damage { offset: pos as u64, detail, truncated: true };
    if pos == buf.len() {
        return Err(truncated("file ends without a footer".into()));
    }
    if buf.len() - pos < 9 {
        return Err(truncated(format!("file ends inside a record header ({} bytes left)", buf.len() - pos)));
    }
    let op = buf[pos];
    let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().unwrap());
    let body_start = pos + 9;
    if len > (buf.len() - body_start) as u64 {
        // A record running past the end: the file was cut while it was written.
        return Err(truncated(format!("record 0x{op:02x} of {len} bytes runs past the end of the file ({} bytes left)", buf.len() - body_start)));
    }
    let body = &buf[body_start..body_start + len as usize];
    let bad = |e: String| Damage { offset: pos as u64, detail: format!("bad record 0x{op:02x}: {e}"), truncated: false };
    lengths_fit(op, body).map_err(bad)?;
    let record = mcap::read::parse_record(op, body).map_err(|e| bad(e.to_string()))?;
    Ok((record, body_start + len as usize))
}

/// The records of a chunk: inflated into at most its declared size (bounded by
/// [`MAX_CHUNK_BYTES`]), checked against its CRC, then split record by record with every length
/// checked against what is left. (mcap's own chunk reader trusts the size fields: a corrupt one
/// would be an 8 EB allocation.)
fn chunk_records(header: &mcap::records::ChunkHeader, data: &[u8]) -> std::result::Result<Vec<Record<'static>>, String> {
    let n = header.uncompressed_size;
    if n > MAX_CHUNK_BYTES {
        return Err(format!("chunk declares {n} uncompressed bytes; this reader takes at most {MAX_CHUNK_BYTES}"));
    }
    let bytes: Vec<u8> = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => {
            // Streamed, so that memory follows the bytes that come out, not the declared size.
            use std::io::Read;
            let mut out = Vec::new();
            zstd::stream::read::Decoder::new(data)
                .and_then(|d| d.take(n + 1).read_to_end(&mut out))
                .map_err(|e| format!("zstd chunk does not decompress: {e}"))?;
            out
        }
        "lz4" => {
            use std::io::Read;
            let mut out = Vec::new();
            lz4::Decoder::new(data)
                .and_then(|d| d.take(n + 1).read_to_end(&mut out))
                .map_err(|e| format!("lz4 chunk does not decompress: {e}"))?;
            out
        }
        other => return Err(format!("chunk compression {other:?} is not supported (expected zstd, lz4 or none)")),
    };
    if bytes.len() as u64 != n {
        return Err(format!("chunk holds {} bytes; its header declares {n}", bytes.len()));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&bytes);
        if crc != header.uncompressed_crc {
            return Err(format!("chunk CRC mismatch: the header says {:08x}, its bytes give {crc:08x}", header.uncompressed_crc));
        }
    }
    let mut records = Vec::new();
    let mut pos = 0usize;
    while pos < bytes.len() {
        if bytes.len() - pos < 9 {
            return Err(format!("chunk ends inside a record header at byte {pos}"));
        }
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().expect("8 bytes"));
        if len > (bytes.len() - pos - 9) as u64 {
            return Err(format!("record 0x{op:02x} at chunk byte {pos} claims {len} bytes; {} are left", bytes.len() - pos - 9));
        }
        let body = &bytes[pos + 9..pos + 9 + len as usize];
        lengths_fit(op, body).map_err(|e| format!("bad record 0x{op:02x} in chunk: {e}"))?;
        records.push(mcap::read::parse_record(op, body).map_err(|e| format!("bad record 0x{op:02x} in chunk: {e}"))?.into_owned());
        pos += 9 + len as usize;
    }
    Ok(records)
}

/// Checks that every length-prefixed field of an MCAP record (strings, byte arrays, maps and
/// arrays, MCAP spec "Records") fits in the record's body, before the mcap crate parses it: its
/// parser reserves a string's declared length up front, so a garbled length word would be a
/// gigabyte allocation instead of an error.
fn lengths_fit(op: u8, body: &[u8]) -> std::result::Result<(), String> {
    struct Cursor<'a> {
        body: &'a [u8],
        pos: usize,
    }
    impl Cursor<'_> {
        fn skip(&mut self, n: u64, what: &str) -> std::result::Result<(), String> {
            let left = (self.body.len() - self.pos) as u64;
            if n > left {
                return Err(format!("{what} of {n} bytes at record byte {} runs past the record's {} bytes", self.pos, self.body.len()));
            }
            self.pos += n as usize;
            Ok(())
        }
        fn word(&mut self, size: usize, what: &str) -> std::result::Result<u64, String> {
            let at = self.pos;
            self.skip(size as u64, what)?;
            let mut w = [0u8; 8];
            w[..size].copy_from_slice(&self.body[at..at + size]);
            Ok(u64::from_le_bytes(w))
        }
        /// A u32 (strings, maps, arrays) or u64 (chunk records, attachment data) length, then that many bytes.
        fn prefixed(&mut self, size: usize, what: &str) -> std::result::Result<(), String> {
            let n = self.word(size, what)?;
            self.skip(n, what)
        }
        /// A map of strings to strings: its byte length, then key and value strings within it.
        fn string_map(&mut self, what: &str) -> std::result::Result<(), String> {
            let n = self.word(4, what)?;
            let end = self.pos as u64 + n;
            self.skip(n, what)?;
            let mut inner = Cursor { body: &self.body[..end as usize], pos: end as usize - n as usize };
            while inner.pos < end as usize {
                inner.prefixed(4, what)?;
                inner.prefixed(4, what)?;
            }
            Ok(())
        }
    }
    let mut c = Cursor { body, pos: 0 };
    let s = |c: &mut Cursor, what| c.prefixed(4, what);
    match op {
        0x01 => {
            s(&mut c, "profile")?;
            s(&mut c, "library")
        }
        0x03 => {
            c.skip(2, "schema id")?;
            s(&mut c, "schema name")?;
            s(&mut c, "schema encoding")?;
            s(&mut c, "schema data")
        }
        0x04 => {
            c.skip(4, "channel ids")?;
            s(&mut c, "topic")?;
            s(&mut c, "message encoding")?;
            c.string_map("channel metadata")
        }
        0x06 => {
            c.skip(8 + 8 + 8 + 4, "chunk header")?;
            s(&mut c, "chunk compression")?;
            c.prefixed(8, "chunk records")
        }
        0x07 => {
            c.skip(2, "channel id")?;
            s(&mut c, "message index")
        }
        0x08 => {
            c.skip(8 + 8 + 8 + 8, "chunk index")?;
            s(&mut c, "message index offsets")?;
            c.skip(8, "message index length")?;
            s(&mut c, "chunk compression")
        }
        0x09 => {
            c.skip(8 + 8, "attachment times")?;
            s(&mut c, "attachment name")?;
            s(&mut c, "media type")?;
            c.prefixed(8, "attachment data")
        }
        0x0A => {
            c.skip(8 * 5, "attachment index")?;
            s(&mut c, "attachment name")?;
            s(&mut c, "media type")
        }
        0x0B => {
            c.skip(8 + 2 + 4 * 4 + 8 + 8, "statistics")?;
            s(&mut c, "channel message counts")
        }
        0x0C => {
            s(&mut c, "metadata name")?;
            c.string_map("metadata")
        }
        0x0D => {
            c.skip(8 + 8, "metadata index")?;
            s(&mut c, "metadata name")
        }
        // Message, footer, summary offset, data end and unknown records have no length field.
        _ => Ok(()),
    }
}

/// Take one record into the accumulators; Err(reason) for a record that contradicts the file.
fn take(
    r: Record<'_>,
    schemas: &mut BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: &mut BTreeMap<u16, ChannelInfo>,
    msgs: &mut Vec<BagMessage>,
    metadata: &mut Vec<(String, BTreeMap<String, String>)>,
) -> std::result::Result<(), String> {
    match r {
        Record::Schema { header, data } => {
            schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
        }
        Record::Channel(c) => {
            let (schema_name, schema_encoding, schema) = if c.schema_id == 0 {
                (String::new(), String::new(), Vec::new())
            } else {
                schemas.get(&c.schema_id).cloned().ok_or_else(|| format!("channel {} uses unknown schema {}", c.topic, c.schema_id))?
            };
            channels.insert(
                c.id,
                ChannelInfo {
                    id: c.id,
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    metadata: c.metadata,
                    schema_name,
                    schema_encoding,
                    schema,
                },
            );
        }
        Record::Message { header, data } => {
            if !channels.contains_key(&header.channel_id) {
                return Err(format!("message {} on unknown channel {}", header.sequence, header.channel_id));
            }
            msgs.push(BagMessage {
                channel: header.channel_id,
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                data: data.into_owned(),
            });
        }
        Record::Metadata(m) => metadata.push((m.name, m.metadata)),
        _ => {}
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Recovery

/// What [`recover`] did.
#[derive(Clone, Debug)]
pub struct RecoverReport {
    pub messages: usize,
    pub chunks: usize,
    pub metadata: usize,
    /// Where the input stopped being readable (None: it was complete).
    pub damage: Option<Damage>,
}

/// Read `input` up to its first damage (every complete chunk) and write what it holds to
/// `output` as a fresh, complete MCAP file: the same channels, schemas, metadata and messages.
pub fn recover(input: &Path, output: &Path, opts: &WriterOptions) -> Result<RecoverReport> {
    anyhow_same(input, output)?;
    let bag = Bag::open_lenient(input)?;
    write_bag(&bag, output, opts, |_| true)?;
    Ok(RecoverReport { messages: bag.messages.len(), chunks: bag.chunks, metadata: bag.metadata.len(), damage: bag.damage })
}

fn anyhow_same(a: &Path, b: &Path) -> Result<()> {
    if let (Ok(x), Ok(y)) = (a.canonicalize(), b.canonicalize()) {
        if x == y {
            return Err(BagError::Other(format!("recover writes a new file: OUT must differ from IN ({})", a.display())));
        }
    }
    Ok(())
}

/// Write the bag (its channels, metadata and the messages `keep` accepts) to `output`.
pub fn write_bag(bag: &Bag, output: &Path, opts: &WriterOptions, mut keep: impl FnMut(&BagMessage) -> bool) -> Result<()> {
    let mut w = BagWriter::create(output, opts)?;
    for (name, m) in &bag.metadata {
        w.write_metadata(name, m.clone())?;
    }
    let mut ids = BTreeMap::new();
    for c in bag.channels.values() {
        let id = w.channel_with_schema(&c.topic, &c.schema_name, &c.schema_encoding, &c.schema, &c.message_encoding, &c.metadata)?;
        ids.insert(c.id, id);
    }
    for m in &bag.messages {
        if keep(m) {
            w.write_raw(ids[&m.channel], m.log_time, m.publish_time, &m.data)?;
        }
    }
    w.finish()
}

/// Nanoseconds since the Unix epoch, now.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}
