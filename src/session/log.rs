//! The append-only capture log.
//!
//! One record per line: `CRC32 JSON\n`, the CRC (8 lowercase hex digits) over the JSON bytes. A
//! record counts once its line, newline included, is on disk (written then fsynced). On open, a
//! last line without its newline or whose CRC does not match is a torn tail: it is reported and
//! dropped (the file is truncated back to the last good record before anything is appended). A bad
//! record before the last is corruption, not a torn write, and is an error.

use serde::{de::DeserializeOwned, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("cannot read capture log {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("capture log {path} is corrupt at line {line} (not the last line, so not a torn write): {why}")]
    Corrupt { path: PathBuf, line: usize, why: LineError },
}

/// What is wrong with one line of a log.
#[derive(Debug, thiserror::Error)]
pub enum LineError {
    #[error("no checksum prefix")]
    NoChecksum,
    #[error("checksum is not hex")]
    ChecksumNotHex,
    #[error("checksum mismatch")]
    Mismatch,
    #[error("bad record: {0}")]
    Record(#[from] serde_json::Error),
}

/// What opening found.
#[derive(Debug)]
pub struct Opened<T> {
    pub records: Vec<T>,
    /// Bytes of a torn last record that were dropped.
    pub dropped_tail: Option<usize>,
}

/// An open log, ready to append.
#[derive(Debug)]
pub struct CaptureLog {
    path: PathBuf,
    file: File,
}

fn encode_line<T: Serialize>(record: &T) -> Vec<u8> {
    let json = serde_json::to_vec(record).expect("log records serialise");
    let crc = crc32fast::hash(&json);
    let mut line = format!("{crc:08x} ").into_bytes();
    line.extend_from_slice(&json);
    line.push(b'\n');
    line
}

fn decode_line<T: DeserializeOwned>(line: &[u8]) -> Result<T, LineError> {
    if line.len() < 10 || line[8] != b' ' {
        return Err(LineError::NoChecksum);
    }
    let crc = std::str::from_utf8(&line[..8])
        .ok()
        .and_then(|text| u32::from_str_radix(text, 16).ok())
        .ok_or(LineError::ChecksumNotHex)?;
    let json = &line[9..];
    if crc32fast::hash(json) != crc {
        return Err(LineError::Mismatch);
    }
    Ok(serde_json::from_slice(json)?)
}

/// The records in a log's bytes and where the last good one ends.
fn scan<T: DeserializeOwned>(bytes: &[u8], path: &Path) -> Result<(Opened<T>, usize), LogError> {
    let mut records = Vec::new();
    let mut good_end = 0usize;
    let mut dropped_tail = None;
    let mut start = 0usize;
    let mut line_no = 0usize;
    while start < bytes.len() {
        line_no += 1;
        let end = bytes[start..].iter().position(|&b| b == b'\n').map(|p| start + p);
        let is_last = end.is_none_or(|e| e + 1 >= bytes.len());
        let line = &bytes[start..end.unwrap_or(bytes.len())];
        match (end, decode_line::<T>(line)) {
            (Some(e), Ok(r)) => {
                records.push(r);
                good_end = e + 1;
                start = e + 1;
            }
            (_, Err(_)) | (None, Ok(_)) if is_last => {
                dropped_tail = Some(bytes.len() - start);
                break;
            }
            (_, Err(why)) => {
                return Err(LogError::Corrupt { path: path.to_owned(), line: line_no, why });
            }
            (None, Ok(_)) => unreachable!("a line without newline is the last"),
        }
    }
    Ok((Opened { records, dropped_tail }, good_end))
}

impl CaptureLog {
    /// Opens (creating if absent) and reads every record, dropping a torn tail.
    pub fn open<T: DeserializeOwned>(path: &Path) -> Result<(Self, Opened<T>), LogError> {
        let io_err = |source| LogError::Io { path: path.to_owned(), source };
        let mut file = OpenOptions::new().read(true).append(true).create(true).open(path).map_err(io_err)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io_err)?;
        let (opened, good_end) = scan(&bytes, path)?;
        if opened.dropped_tail.is_some() {
            file.set_len(good_end as u64).map_err(io_err)?;
            file.sync_all().map_err(io_err)?;
        }
        file.seek(SeekFrom::End(0)).map_err(io_err)?;
        Ok((CaptureLog { path: path.to_owned(), file }, opened))
    }

    /// Reads every record without writing anything: a torn tail is reported but stays on disk
    /// (it may be a record another process is appending right now). A missing log is empty.
    pub fn read<T: DeserializeOwned>(path: &Path) -> Result<Opened<T>, LogError> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => Vec::new(),
            Err(source) => return Err(LogError::Io { path: path.to_owned(), source }),
        };
        Ok(scan(&bytes, path)?.0)
    }

    /// Appends a record and makes it durable before returning.
    pub fn append<T: Serialize>(&mut self, record: &T) -> Result<(), LogError> {
        let io_err = |source| LogError::Io { path: self.path.clone(), source };
        let line = encode_line(record);
        #[cfg(test)]
        {
            let was_dead = super::atomic::fault::dead();
            if let Err(e) = super::atomic::fault::check(super::atomic::fault::Op::LogWrite, None) {
                if !was_dead {
                    // Half the record reached the disk when the power went.
                    let _ = self.file.write_all(&line[..line.len() / 2]);
                }
                return Err(io_err(e));
            }
        }
        self.file.write_all(&line).map_err(io_err)?;
        #[cfg(test)]
        super::atomic::fault::check(super::atomic::fault::Op::LogSync, None).map_err(io_err)?;
        self.file.sync_data().map_err(io_err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Serialize, serde::Deserialize, PartialEq)]
    struct R {
        seq: u32,
        name: String,
    }

    #[test]
    fn reading_leaves_a_torn_tail_on_disk_for_the_writer_to_finish() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log");
        assert!(CaptureLog::read::<R>(&path).unwrap().records.is_empty(), "a missing log is empty");
        assert!(!path.exists(), "reading creates nothing");
        let (mut log, _) = CaptureLog::open::<R>(&path).unwrap();
        log.append(&R { seq: 1, name: "a".into() }).unwrap();
        let line = encode_line(&R { seq: 2, name: "b".into() });
        let half = line.len() / 2;
        // A record half appended (by the appliance, say) while a reader looks.
        log.file.write_all(&line[..half]).unwrap();
        let before = std::fs::read(&path).unwrap();
        let seen = CaptureLog::read::<R>(&path).unwrap();
        assert_eq!(seen.records.len(), 1);
        assert_eq!(seen.dropped_tail, Some(half));
        assert_eq!(std::fs::read(&path).unwrap(), before, "the reader truncated nothing");
        log.file.write_all(&line[half..]).unwrap();
        let done = CaptureLog::read::<R>(&path).unwrap();
        assert_eq!(done.records, vec![R { seq: 1, name: "a".into() }, R { seq: 2, name: "b".into() }]);
    }

    #[test]
    fn records_survive_and_a_torn_tail_is_dropped_at_every_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log");
        {
            let (mut log, opened) = CaptureLog::open::<R>(&path).unwrap();
            assert!(opened.records.is_empty());
            for seq in 0..3 {
                log.append(&R { seq, name: format!("f{seq}") }).unwrap();
            }
        }
        let full = std::fs::read(&path).unwrap();
        let second_end = full.iter().enumerate().filter(|(_, &b)| b == b'\n').nth(1).unwrap().0 + 1;
        // Cut the file at every byte inside the third record: two records stay, the tail goes.
        for cut in second_end..full.len() {
            std::fs::write(&path, &full[..cut]).unwrap();
            let (mut log, opened) = CaptureLog::open::<R>(&path).unwrap();
            assert_eq!(opened.records.len(), 2, "cut at {cut}");
            assert_eq!(opened.dropped_tail.is_some(), cut > second_end, "cut at {cut}");
            log.append(&R { seq: 9, name: "after".into() }).unwrap();
            let (_, again) = CaptureLog::open::<R>(&path).unwrap();
            assert_eq!(again.records.len(), 3);
            assert_eq!(again.records[2], R { seq: 9, name: "after".into() });
        }
    }

    #[test]
    fn corruption_before_the_tail_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log");
        {
            let (mut log, _) = CaptureLog::open::<R>(&path).unwrap();
            for seq in 0..3 {
                log.append(&R { seq, name: "x".into() }).unwrap();
            }
        }
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[12] ^= 0x01;
        std::fs::write(&path, &bytes).unwrap();
        match CaptureLog::open::<R>(&path) {
            Err(LogError::Corrupt { line: 1, .. }) => {}
            other => panic!("expected corruption at line 1, got {:?}", other.map(|o| o.1.records)),
        }
    }
}
