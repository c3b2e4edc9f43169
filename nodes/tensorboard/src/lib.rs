//! TensorBoard event files with scalar summaries, written in the documented format that
//! TensorBoard, `tbparse` and TensorFlow's `summary_iterator` read:
//!
//! - the file is `events.out.tfevents.<seconds>.<host>` in the run's log folder;
//! - it is a sequence of TFRecords: `u64 length`, `u32 masked CRC-32C of the length`, the
//!   data, `u32 masked CRC-32C of the data` (little-endian; tensorflow/core/lib/io/record_writer.cc);
//! - each record is a `tensorflow.Event` protocol buffer (tensorflow/core/util/event.proto):
//!   the first holds `file_version = "brain.Event:2"`, every later one a `wall_time`, a `step`
//!   and a `Summary` of `Value { tag, simple_value }` (tensorflow/core/framework/summary.proto).
//!
//! Only scalars, hence a few dozen lines of protocol-buffer encoding rather than a protobuf
//! dependency. Every write is flushed, so a run stopped at any moment leaves complete records.

use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as TFRecord uses.
pub fn crc32c(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0x82F6_3B78 } else { crc >> 1 };
        }
    }
    !crc
}

/// TFRecord's masked CRC: rotated right by 15 bits plus a constant.
fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

/// A length-delimited field (wire type 2).
fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, ((field as u64) << 3) | 2);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

/// `Event { wall_time = 1 (double), step = 2 (int64), file_version = 3 | summary = 5 }`.
fn event(wall_time: f64, step: i64, body: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut e = Vec::new();
    varint(&mut e, (1 << 3) | 1);
    e.extend_from_slice(&wall_time.to_le_bytes());
    varint(&mut e, 2 << 3);
    varint(&mut e, step as u64);
    body(&mut e);
    e
}

/// `Summary { repeated Value value = 1 }`, `Value { string tag = 1; float simple_value = 2 }`.
fn summary(scalars: &[(&str, f64)]) -> Vec<u8> {
    let mut s = Vec::new();
    for (tag, v) in scalars {
        let mut value = Vec::new();
        bytes_field(&mut value, 1, tag.as_bytes());
        varint(&mut value, (2 << 3) | 5);
        value.extend_from_slice(&(*v as f32).to_le_bytes());
        bytes_field(&mut s, 1, &value);
    }
    s
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// One event file in a log folder; TensorBoard shows the folder as one run.
pub struct EventWriter {
    file: File,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing) whose scalars start at `first_step`. A
    /// resumed run writes a second file into the same folder, beginning with TensorFlow's
    /// `SessionLog START` at its first step: TensorBoard then drops what the earlier file holds
    /// from that step on (the episodes after the checkpoint, played again).
    pub fn create(dir: &Path, first_step: u64) -> io::Result<EventWriter> {
        std::fs::create_dir_all(dir).map_err(|e| io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.display())))?;
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_else(|_| "localhost".into());
        let secs = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
        // The pid keeps two writers started in the same second apart.
        let path = dir.join(format!("events.out.tfevents.{secs}.{host}.{}", std::process::id()));
        let file = File::create(&path).map_err(|e| io::Error::new(e.kind(), format!("cannot create {}: {e}", path.display())))?;
        let mut w = EventWriter { file, path };
        let first = event(now(), 0, |e| bytes_field(e, 3, b"brain.Event:2"));
        w.record(&first)?;
        if first_step > 0 {
            // Event.session_log = 6: SessionLog { status = 1: START }.
            let start = event(now(), first_step as i64, |e| bytes_field(e, 6, &[0x08, 0x01]));
            w.record(&start)?;
        }
        Ok(w)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        let mut rec = Vec::with_capacity(data.len() + 16);
        rec.extend_from_slice(&len);
        rec.extend_from_slice(&masked_crc(&len).to_le_bytes());
        rec.extend_from_slice(data);
        rec.extend_from_slice(&masked_crc(data).to_le_bytes());
        self.file
            .write_all(&rec)
            .and_then(|()| self.file.flush())
            .map_err(|e| io::Error::new(e.kind(), format!("cannot write {}: {e}", self.path.display())))
    }

    /// Scalars at `step` (TensorBoard's x axis; here the episode), each stored as f32 as
    /// TensorBoard's `simple_value` is.
    pub fn scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> io::Result<()> {
        let s = summary(scalars);
        let e = event(now(), step as i64, |e| bytes_field(e, 5, &s));
        self.record(&e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The check values of the CRC-32C definition (RFC 3720, B.4) and TFRecord's framing.
    #[test]
    fn crc_and_records_follow_the_format() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(&[0u8; 32]), 0x8A91_36AA);
        assert_eq!(crc32c(&[0xffu8; 32]), 0x62A8_AB43);
        let dir = tempfile::tempdir().unwrap();
        let mut w = EventWriter::create(dir.path(), 0).unwrap();
        w.scalars(3, &[("a/b", 1.5)]).unwrap();
        let bytes = std::fs::read(w.path()).unwrap();
        let mut at = 0;
        let mut n = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            assert_eq!(u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap()), masked_crc(&bytes[at..at + 8]));
            let data = &bytes[at + 12..at + 12 + len];
            assert_eq!(u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap()), masked_crc(data));
            at += 16 + len;
            n += 1;
        }
        assert_eq!((at, n), (bytes.len(), 2));
        assert!(bytes.windows(13).any(|w| w == b"brain.Event:2"));
        assert!(bytes.windows(4).any(|w| w == 1.5f32.to_le_bytes()));
    }
}
