//! When a finished octree store reaches stable storage: now, later (in the background of the
//! next stage), or never, and how a store that never got there is recognised after the
//! machine restarts.
//!
//! Ingest writes the store through the page cache. Flushing it (`fsync`) before the ingest
//! returns costs as much as the rest of the ingest on a large cloud (1.1 s of 2.8 s at 10M
//! points) and protects only against a power loss or a kernel crash: a killed process loses
//! nothing the kernel already has. So by default ([`SyncPolicy::Later`]) the store is renamed
//! into place unflushed with a small, flushed marker file, `unflushed`, naming the boot and
//! the host it was written on; the next stage (the solve) flushes it on a background thread
//! while it computes and then removes the marker.
//!
//! Beside the marker ingest writes `checksums` (unflushed too): the length and CRC-32 of
//! every file of the store, itself checksummed. [`state`] reads the marker. A store whose
//! marker names another boot of *this* host may have lost pages in the restart (or the
//! machine was shut down cleanly, and nothing was lost): its files are read once and checked
//! against `checksums`; if they all match, the store is flushed and used; if not, it is
//! [`FlushState::Stale`], every stage refuses it, and ingest rebuilds it (the store is a
//! deterministic function of the inputs, so the stages after it stay valid). A marker from
//! another host is trusted: that host's pages can only have reached this one through a
//! shared file system, which had them when they were written. Without a boot id (not Linux)
//! nothing can be told apart, so `Later` flushes at once like [`SyncPolicy::Now`].

use std::fs::File;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;

/// The marker file's name inside the store folder.
pub const MARKER: &str = "unflushed";
/// The file of the store's checksums, beside the marker.
pub const CHECKSUMS: &str = "checksums";

/// True for the files of a store folder that say where the store is (the marker and the
/// checksums), not what it holds.
pub fn is_bookkeeping(name: &str) -> bool {
    name == MARKER || name == CHECKSUMS
}

/// When ingest's finished store is flushed to stable storage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SyncPolicy {
    /// Before the ingest returns (every file, then the folder).
    Now,
    /// By the next stage, in the background (the default; see the module docs).
    #[default]
    Later,
    /// Never by octosurf: the kernel writes the pages back in its own time (for a job that
    /// is thrown away after the run). A restart before that still makes the store stale.
    Never,
}

impl SyncPolicy {
    /// Parses `now`, `later` or `never`.
    ///
    /// # Errors
    /// A message naming the accepted words.
    pub fn parse(text: &str) -> std::result::Result<SyncPolicy, String> {
        match text {
            "now" => Ok(SyncPolicy::Now),
            "later" => Ok(SyncPolicy::Later),
            "never" => Ok(SyncPolicy::Never),
            other => Err(format!("{other:?}: expected now, later or never")),
        }
    }
}

/// What a store's marker says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FlushState {
    /// No marker: the store is on stable storage (or was made by a test, not by ingest).
    Flushed,
    /// Unflushed, written in this boot or on another host: safe to read. `flush_wanted` is
    /// false for [`SyncPolicy::Never`].
    Pending {
        /// A later stage should flush it.
        flush_wanted: bool,
    },
    /// Unflushed and written before this host restarted: pages may be missing.
    Stale {
        /// Why, in words, for the error message.
        reason: String,
    },
}

/// This boot's identity: the kernel's boot id and the host name (`None` off Linux).
pub fn boot_identity() -> Option<(String, String)> {
    let read = |path: &str| {
        std::fs::read_to_string(path)
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    Some((
        read("/proc/sys/kernel/random/boot_id")?,
        read("/proc/sys/kernel/hostname")?,
    ))
}

/// Writes and flushes the marker into the store folder `dir` (before it is renamed into
/// place). Writes nothing when there is no boot identity: a folder without a marker must
/// then be flushed by its writer.
///
/// # Errors
/// `Error::Io` when the marker cannot be written or flushed.
pub fn write_marker(dir: &Path, policy: SyncPolicy) -> Result<()> {
    let Some((boot, host)) = boot_identity() else {
        return Ok(());
    };
    let flush = if policy == SyncPolicy::Never {
        "never"
    } else {
        "later"
    };
    let mut file = AtomicFile::create(&dir.join(MARKER))?;
    file.write_all(
        format!("octosurf unflushed store\nboot {boot}\nhost {host}\nflush {flush}\n").as_bytes(),
    )?;
    file.commit()?;
    sync_dir(dir)
}

/// Reads the marker of the store folder `dir`. A marker from before a restart of this host
/// makes the store's files be checked against their checksums: when they all match, the
/// store is flushed now and is [`FlushState::Flushed`] (so only the first stage after the
/// restart reads it all).
pub fn state(dir: &Path) -> FlushState {
    let path = dir.join(MARKER);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return if path.exists() {
            FlushState::Stale {
                reason: format!("{} cannot be read", path.display()),
            }
        } else {
            FlushState::Flushed
        };
    };
    match state_from_marker(&text, boot_identity()) {
        FlushState::Stale { reason } => match verify_checksums(dir) {
            Ok(()) => match flush(dir) {
                Ok(()) => FlushState::Flushed,
                Err(_) => FlushState::Pending { flush_wanted: true },
            },
            Err(why) => FlushState::Stale {
                reason: format!("{reason} ({why})"),
            },
        },
        other => other,
    }
}

/// Writes `checksums` into the store folder `dir` (unflushed, through a temporary name):
/// per file but the bookkeeping ones, by name, its length and CRC-32, then a CRC-32 of
/// those lines.
///
/// # Errors
/// `Error::Io` when a file cannot be read or the checksums written.
pub fn write_checksums(dir: &Path) -> Result<()> {
    use rayon::prelude::*;
    let mut names = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .map(|entry| {
            entry
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .map_err(|e| Error::io(dir, e))
        })
        .collect::<Result<Vec<_>>>()?;
    names.retain(|name| !is_bookkeeping(name) && !name.starts_with('.'));
    names.sort();
    let lines = names
        .par_iter()
        .map(|name| {
            let path = dir.join(name);
            let (len, crc) = file_crc(&path).map_err(|e| Error::io(&path, e))?;
            Ok(format!("{name} {len} {crc:08x}\n"))
        })
        .collect::<Result<Vec<_>>>()?
        .concat();
    let text = format!("{lines}end {:08x}\n", crc32fast::hash(lines.as_bytes()));
    let mut file = AtomicFile::create(&dir.join(CHECKSUMS))?;
    file.write_all(text.as_bytes())?;
    // Unsynced: read only after a restart, and then checked against its own CRC.
    file.commit_unsynced()
}

/// Checks every file `checksums` lists in `dir`; says what does not match.
fn verify_checksums(dir: &Path) -> std::result::Result<(), String> {
    use rayon::prelude::*;
    let text = std::fs::read_to_string(dir.join(CHECKSUMS))
        .map_err(|e| format!("its checksums cannot be read: {e}"))?;
    let (lines, end) = match text.rfind("end ") {
        Some(at) => text.split_at(at),
        None => return Err("its checksums are damaged".into()),
    };
    if end.trim_end() != format!("end {:08x}", crc32fast::hash(lines.as_bytes())) {
        return Err("its checksums are damaged".into());
    }
    lines
        .lines()
        .collect::<Vec<_>>()
        .par_iter()
        .try_for_each(|line| {
            let mut words = line.split(' ');
            let (Some(name), Some(Ok(len)), Some(Ok(crc))) = (
                words.next(),
                words.next().map(str::parse::<u64>),
                words.next().map(|w| u32::from_str_radix(w, 16)),
            ) else {
                return Err("its checksums are damaged".to_string());
            };
            let got = file_crc(&dir.join(name)).map_err(|e| format!("{name}: {e}"))?;
            if got == (len, crc) {
                Ok(())
            } else {
                Err(format!("{name} does not match its checksum"))
            }
        })
}

/// Length and CRC-32 of a file.
fn file_crc(path: &Path) -> std::io::Result<(u64, u32)> {
    use std::io::Read;
    let mut file = File::open(path)?;
    let mut hasher = crc32fast::Hasher::new();
    let mut buffer = vec![0u8; 1 << 20];
    let mut len = 0u64;
    loop {
        let n = file.read(&mut buffer)?;
        if n == 0 {
            return Ok((len, hasher.finalize()));
        }
        hasher.update(&buffer[..n]);
        len += n as u64;
    }
}

/// [`state`] for a marker's text, judged from the boot identity `now`.
fn state_from_marker(text: &str, now: Option<(String, String)>) -> FlushState {
    let field = |name: &str| {
        text.lines()
            .find_map(|line| line.strip_prefix(name)?.strip_prefix(' '))
            .map(str::trim)
    };
    let (Some(boot), Some(host), Some(flush)) = (field("boot"), field("host"), field("flush"))
    else {
        return FlushState::Stale {
            reason: "its unflushed-store marker is damaged".into(),
        };
    };
    let pending = FlushState::Pending {
        flush_wanted: flush != "never",
    };
    match now {
        Some((now_boot, now_host)) if now_host == host && now_boot != boot => FlushState::Stale {
            reason: format!(
                "it was written before {host} restarted (boot {boot}) and never flushed to disk, \
                 so some of it may be lost"
            ),
        },
        _ => pending,
    }
}

/// The error every stage gives for a stale store.
pub fn stale_error(dir: &Path, reason: &str) -> Error {
    Error::Job {
        path: dir.to_path_buf(),
        message: format!(
            "the octree store cannot be trusted: {reason}; ingest the job again: that \
             rebuilds the store with the same bytes"
        ),
    }
}

/// Flushes every file of the store folder `dir`, then removes its marker and flushes the
/// folder. Safe to run while others read the store.
///
/// # Errors
/// `Error::Io` when a file cannot be flushed or the marker removed.
pub fn flush(dir: &Path) -> Result<()> {
    sync_folder(dir)?;
    let marker = dir.join(MARKER);
    match std::fs::remove_file(&marker) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(&marker, e)),
    }
    sync_dir(dir)
}

/// A [`flush`] of a pending store on its own thread, started by a stage that reads the
/// store for a while; [`BackgroundFlush::finish`] waits for it.
pub struct BackgroundFlush {
    dir: PathBuf,
    thread: Option<JoinHandle<Result<()>>>,
}

impl BackgroundFlush {
    /// Checks the store folder `dir`: refuses a stale store, starts flushing a pending one
    /// that wants it, and does nothing for a flushed one.
    ///
    /// # Errors
    /// `Error::Job` for a stale store.
    pub fn start(dir: &Path) -> Result<BackgroundFlush> {
        let thread = match state(dir) {
            FlushState::Flushed
            | FlushState::Pending {
                flush_wanted: false,
            } => None,
            FlushState::Stale { reason } => return Err(stale_error(dir, &reason)),
            FlushState::Pending { flush_wanted: true } => {
                let dir = dir.to_path_buf();
                Some(std::thread::spawn(move || flush(&dir)))
            }
        };
        Ok(BackgroundFlush {
            dir: dir.to_path_buf(),
            thread,
        })
    }

    /// Waits for the flush to end.
    ///
    /// # Errors
    /// The flush's error.
    pub fn finish(mut self) -> Result<()> {
        match self.thread.take() {
            Some(thread) => thread.join().unwrap_or_else(|_| {
                Err(Error::Job {
                    path: self.dir.clone(),
                    message: "the store's background flush panicked".into(),
                })
            }),
            None => Ok(()),
        }
    }
}

impl Drop for BackgroundFlush {
    fn drop(&mut self) {
        // A stage that fails still lets the flush end (it only helps), but ignores its result.
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Flushes every file of `dir` (in parallel, so the disk sees them queued together) and then
/// the folder itself to stable storage.
///
/// # Errors
/// `Error::Io` when the folder cannot be listed or a file cannot be synced.
pub fn sync_folder(dir: &Path) -> Result<()> {
    use rayon::prelude::*;
    let paths = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .map(|entry| entry.map(|e| e.path()).map_err(|e| Error::io(dir, e)))
        .collect::<Result<Vec<_>>>()?;
    paths.par_iter().try_for_each(|path| {
        File::open(path)
            .and_then(|f| f.sync_all())
            .map_err(|e| Error::io(path, e))
    })?;
    sync_dir(dir)
}

/// Flushes a folder's entries (names created or renamed in it) to stable storage.
///
/// # Errors
/// `Error::Io` when the folder cannot be opened or synced.
pub fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| Error::io(dir, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marker(boot: &str, host: &str, flush: &str) -> String {
        format!("octosurf unflushed store\nboot {boot}\nhost {host}\nflush {flush}\n")
    }

    fn now() -> Option<(String, String)> {
        Some(("b-now".into(), "node1".into()))
    }

    #[test]
    fn a_marker_of_this_boot_is_pending_and_says_whether_to_flush() {
        assert_eq!(
            state_from_marker(&marker("b-now", "node1", "later"), now()),
            FlushState::Pending { flush_wanted: true }
        );
        assert_eq!(
            state_from_marker(&marker("b-now", "node1", "never"), now()),
            FlushState::Pending {
                flush_wanted: false
            }
        );
    }

    #[test]
    fn a_marker_of_an_earlier_boot_of_this_host_is_stale() {
        let state = state_from_marker(&marker("b-old", "node1", "later"), now());
        assert!(matches!(state, FlushState::Stale { ref reason } if reason.contains("b-old")));
        let never = state_from_marker(&marker("b-old", "node1", "never"), now());
        assert!(matches!(never, FlushState::Stale { .. }));
    }

    #[test]
    fn a_marker_of_another_host_is_trusted() {
        assert_eq!(
            state_from_marker(&marker("b-other", "node2", "later"), now()),
            FlushState::Pending { flush_wanted: true }
        );
    }

    #[test]
    fn a_damaged_marker_is_stale() {
        let state = state_from_marker("octosurf unflushed store\nboot", now());
        assert!(matches!(state, FlushState::Stale { .. }));
    }

    #[test]
    fn after_a_restart_intact_files_are_kept_and_damaged_ones_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("a.bin"), vec![7u8; 3000]).expect("write");
        std::fs::write(dir.path().join("b.bin"), b"second").expect("write");
        let Some((_, host)) = boot_identity() else {
            eprintln!("skipped: no boot id on this system");
            return;
        };
        write_checksums(dir.path()).expect("checksums");
        let old = marker("b-old", &host, "later");
        std::fs::write(dir.path().join(MARKER), &old).expect("marker");
        assert_eq!(state(dir.path()), FlushState::Flushed);
        assert!(!dir.path().join(MARKER).exists(), "verified and flushed");
        std::fs::write(dir.path().join(MARKER), &old).expect("marker");
        let mut bytes = std::fs::read(dir.path().join("a.bin")).expect("read");
        bytes[1234] ^= 1;
        std::fs::write(dir.path().join("a.bin"), bytes).expect("write");
        let state = state(dir.path());
        assert!(
            matches!(state, FlushState::Stale { ref reason } if reason.contains("a.bin")),
            "{state:?}"
        );
        std::fs::write(dir.path().join(CHECKSUMS), b"a.bin 3000 00000000\nend 0\n").expect("write");
        let state = super::state(dir.path());
        assert!(
            matches!(state, FlushState::Stale { ref reason } if reason.contains("damaged")),
            "{state:?}"
        );
    }

    #[test]
    fn flushing_removes_the_marker_and_a_stale_store_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("data"), b"bytes").expect("write");
        if boot_identity().is_none() {
            eprintln!("skipped: no boot id on this system");
            return;
        }
        write_marker(dir.path(), SyncPolicy::Later).expect("marker");
        assert_eq!(
            state(dir.path()),
            FlushState::Pending { flush_wanted: true }
        );
        BackgroundFlush::start(dir.path())
            .expect("start")
            .finish()
            .expect("flush");
        assert_eq!(state(dir.path()), FlushState::Flushed);
        let (_, host) = boot_identity().expect("identity");
        std::fs::write(dir.path().join(MARKER), marker("b-old", &host, "later")).expect("write");
        let err = BackgroundFlush::start(dir.path()).err().expect("refused");
        assert!(err.to_string().contains("restarted"), "{err}");
    }
}
