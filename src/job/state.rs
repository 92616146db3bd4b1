//! The one format every stage keeps its state in: a small record that says what the stage has
//! done and with which options, replaced atomically after every unit of work.
//!
//! ```text
//! magic     8 bytes   which record this is (one per stage: `OCTJOB\0\0` for the manifest, ...)
//! version   u32 LE    the record's version; bumped whenever its type or the files it
//!                     describes change
//! length    u64 LE    payload bytes
//! payload             bincode (standard configuration) of the record
//! checksum  u64 LE    FNV-1a of the payload
//! ```
//!
//! Records are small metadata (options, counts, per-unit flags); bulk arrays never go through
//! bincode (they are fixed little-endian layouts described by the stage that owns them), so
//! no job on disk depends on a serializer's layout beyond these records. A record of another
//! version is refused with a message that says so, and the stage that owns it does its work
//! again (the ingest asks for `--force`-like clearing through its own message).
//!
//! This module encodes and checks; it does not know what the records mean.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::job::identity::{fnv1a, FNV_OFFSET};

/// Bytes before the payload: magic, version, length.
const HEADER: usize = 20;

/// Which record a state file holds and the version this build reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StateKind {
    /// The first eight bytes.
    pub magic: [u8; 8],
    /// The version this build writes (and the only one it reads).
    pub version: u32,
    /// What the record is, in words, for messages ("solve state").
    pub what: &'static str,
}

/// Why a state file could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum StateProblem {
    /// No file.
    Missing,
    /// Not a state file of this kind (other magic, truncated, bad checksum, undecodable).
    Damaged(String),
    /// A record of this kind written by a build that used another version.
    OtherVersion(u32),
}

impl StateKind {
    /// The bytes of `value` in this format.
    ///
    /// # Errors
    /// `Error::Format` naming `path` when the value cannot be encoded.
    pub fn encode<T: Serialize>(&self, path: &Path, value: &T) -> Result<Vec<u8>> {
        let payload = bincode::serde::encode_to_vec(value, bincode::config::standard())
            .map_err(|e| Error::format(path, format!("cannot encode the {}: {e}", self.what)))?;
        let mut bytes = Vec::with_capacity(payload.len() + HEADER + 8);
        bytes.extend_from_slice(&self.magic);
        bytes.extend_from_slice(&self.version.to_le_bytes());
        bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        bytes.extend_from_slice(&payload);
        bytes.extend_from_slice(&fnv1a(FNV_OFFSET, &payload).to_le_bytes());
        Ok(bytes)
    }

    /// The record in `bytes`, checked.
    ///
    /// # Errors
    /// The problem, in a form the caller turns into its own message.
    pub fn decode<T: DeserializeOwned>(&self, bytes: &[u8]) -> Result<T, StateProblem> {
        let damaged = |why: &str| StateProblem::Damaged(why.to_string());
        if bytes.len() < HEADER + 8 || bytes[..8] != self.magic {
            return Err(damaged(&format!("not an octosurf {}", self.what)));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if version != self.version {
            return Err(StateProblem::OtherVersion(version));
        }
        let mut word = [0u8; 8];
        word.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(word);
        let end = (HEADER as u64)
            .checked_add(len)
            .filter(|&e| e + 8 == bytes.len() as u64);
        let Some(end) = end.map(|e| e as usize) else {
            return Err(damaged("truncated"));
        };
        let payload = &bytes[HEADER..end];
        word.copy_from_slice(&bytes[end..]);
        if u64::from_le_bytes(word) != fnv1a(FNV_OFFSET, payload) {
            return Err(damaged("fails its checksum"));
        }
        let (value, used) = bincode::serde::decode_from_slice(payload, bincode::config::standard())
            .map_err(|e| StateProblem::Damaged(format!("does not decode: {e}")))?;
        if used != payload.len() {
            return Err(damaged("has bytes after its record"));
        }
        Ok(value)
    }

    /// Reads and checks the record at `path`.
    ///
    /// # Errors
    /// [`StateProblem::Missing`] when there is no file, else as [`StateKind::decode`] (an
    /// unreadable file is `Damaged`).
    pub fn read<T: DeserializeOwned>(&self, path: &Path) -> Result<T, StateProblem> {
        match std::fs::read(path) {
            Ok(bytes) => self.decode(&bytes),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(StateProblem::Missing),
            Err(e) => Err(StateProblem::Damaged(e.to_string())),
        }
    }

    /// As [`StateKind::read`], `None` on any problem (for a stage that redoes its work then).
    pub fn read_ok<T: DeserializeOwned>(&self, path: &Path) -> Option<T> {
        self.read(path).ok()
    }

    /// The message for a `problem` reading `path`.
    pub fn describe(&self, path: &Path, problem: &StateProblem) -> String {
        match problem {
            StateProblem::Missing => format!("{}: no {}", path.display(), self.what),
            StateProblem::Damaged(why) => format!("{}: {} {why}", path.display(), self.what),
            StateProblem::OtherVersion(v) => format!(
                "{}: a {} of version {v}, written by another build (this build reads \
                 version {})",
                path.display(),
                self.what,
                self.version
            ),
        }
    }

    /// Writes `value` to `path` atomically (write a temporary, rename; a killed process
    /// leaves the old or the new record). With `sync`, the file and its folder are flushed
    /// to stable storage too.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written, synced or renamed.
    pub fn write<T: Serialize>(&self, path: &Path, value: &T, sync: bool) -> Result<()> {
        let bytes = self.encode(path, value)?;
        write_bytes(path, &bytes, sync)
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename (`io::atomic`).
fn write_bytes(path: &Path, bytes: &[u8], sync: bool) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes)?;
    if !sync {
        return file.commit_unsynced();
    }
    file.commit()?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::File::open(dir)
            .and_then(|f| f.sync_all())
            .map_err(|e| Error::io(dir, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIND: StateKind = StateKind {
        magic: *b"OCTTEST\0",
        version: 3,
        what: "test state",
    };

    #[test]
    fn a_record_round_trips_and_damage_or_another_version_is_told() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("state.bin");
        let value = (7u32, vec![1.5f64, -0.0, f64::MIN_POSITIVE], "x".to_string());
        KIND.write(&path, &value, false).expect("write");
        let back: (u32, Vec<f64>, String) = KIND.read(&path).expect("read");
        assert_eq!(back.0, 7);
        assert_eq!(
            back.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            value.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let mut bytes = std::fs::read(&path).expect("bytes");
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x10;
        let err = KIND
            .decode::<(u32, Vec<f64>, String)>(&bytes)
            .expect_err("damaged");
        assert!(
            matches!(err, StateProblem::Damaged(ref w) if w.contains("checksum")),
            "{err:?}"
        );
        bytes[mid] ^= 0x10;
        bytes[8] = 2;
        let err = KIND
            .decode::<(u32, Vec<f64>, String)>(&bytes)
            .expect_err("old");
        assert_eq!(err, StateProblem::OtherVersion(2));
        assert!(KIND.describe(&path, &err).contains("version 2"));
        assert_eq!(
            KIND.read::<u32>(&dir.path().join("none")),
            Err(StateProblem::Missing)
        );
        let other = StateKind {
            magic: *b"OCTOTHER",
            ..KIND
        };
        assert!(matches!(
            other.read::<(u32, Vec<f64>, String)>(&path),
            Err(StateProblem::Damaged(_))
        ));
    }
}
