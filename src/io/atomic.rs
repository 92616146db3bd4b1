//! Write-then-rename outputs: a file is written under a temporary name in the target's folder
//! and renamed over the target only when complete, so a crash or an error never leaves a
//! half-written file under the real name and an existing file is replaced only on success.
//! A target that is a symbolic link is written through: the file it points to is replaced
//! and the link kept. Temporaries are named `.NAME.tmp-PID@HOST` (`.NAME.tmp-PID` where the
//! host has no name); the ones a killed process left (its PID no longer running on this host)
//! are removed when a process first writes into their folder, and by
//! `remove_stale_temporaries` for a whole tree of folders. Another host's are left alone (its PIDs mean nothing here: the tasks of a
//! cluster job share the folder), except by `remove_stale_temporaries_of_all_hosts`, for a
//! process that holds a job alone. The temporaries this process is writing
//! are recorded while they live ([`create_temporary`], [`rename_temporary`]), so that a
//! process stopped by a signal removes them before it exits ([`stop_writing`]): an
//! interrupted run leaves no partial file behind, under any name.
//!
//! Also the spool files that writers use for bodies whose counts are known only at the end.

use std::collections::HashSet;
use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::error::{Error, Result};

/// The temporaries this process has created and not yet renamed or removed.
static LIVE: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);

fn live() -> MutexGuard<'static, Option<HashSet<PathBuf>>> {
    // Every update is one insertion or removal: a panic elsewhere leaves the set whole.
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Creates (or truncates) the temporary file `temp` for writing and records it as live
/// until [`rename_temporary`] or [`discard_temporary`]. After [`stop_writing`] it waits for
/// the process to exit.
///
/// # Errors
/// The operating system's, when the file cannot be created.
pub fn create_temporary(temp: &Path) -> std::io::Result<File> {
    let mut live = live();
    let file = File::create(temp)?;
    live.get_or_insert_with(HashSet::new)
        .insert(temp.to_path_buf());
    Ok(file)
}

/// Renames the live temporary `temp` to `target` (see [`create_temporary`]).
///
/// # Errors
/// The operating system's, when the rename fails.
pub fn rename_temporary(temp: &Path, target: &Path) -> std::io::Result<()> {
    let mut live = live();
    fs::rename(temp, target)?;
    if let Some(set) = live.as_mut() {
        set.remove(temp);
    }
    Ok(())
}

/// Removes the live temporary `temp` (best effort: it may be gone already).
pub fn discard_temporary(temp: &Path) {
    let mut live = live();
    let _ = fs::remove_file(temp);
    if let Some(set) = live.as_mut() {
        set.remove(temp);
    }
}

/// For a process about to exit on a signal: removes every live temporary and makes every
/// later `create_temporary`, `rename_temporary` and `discard_temporary` wait for the
/// exit, so that no file appears or is completed after this; returns how many were removed.
/// A unit a thread was writing is simply not done, as after `kill -9`, and a rerun does it.
pub fn stop_writing() -> usize {
    let mut live = live();
    let removed = live
        .take()
        .unwrap_or_default()
        .iter()
        .filter(|temp| fs::remove_file(temp).is_ok())
        .count();
    // Held until the process exits: the writers wait rather than go on.
    std::mem::forget(live);
    removed
}

/// Buffer size for output streams.
pub const WRITE_BUFFER: usize = 1 << 20;

/// A file being written under a temporary name; `commit` renames it into place. Dropping it
/// without committing removes the temporary file.
pub struct AtomicFile {
    target: PathBuf,
    temp: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `target` (through a temporary file beside it).
    ///
    /// # Errors
    /// `Error::Io` when the temporary file cannot be created (e.g. missing folder).
    pub fn create(target: &Path) -> Result<AtomicFile> {
        let target = resolve_link(target);
        remove_stale_temporaries_of(&target);
        let temp = temp_path_for(&target);
        let file = create_temporary(&temp).map_err(|e| Error::io(&temp, e))?;
        Ok(AtomicFile {
            target,
            temp,
            writer: Some(BufWriter::with_capacity(WRITE_BUFFER, file)),
        })
    }

    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary path being written.
    pub fn temp_path(&self) -> &Path {
        &self.temp
    }

    /// The buffered writer.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.writer
            .as_mut()
            .expect("AtomicFile writer is present until commit")
    }

    /// Writes all of `bytes`, naming the target in any error.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        let temp = self.temp.clone();
        self.writer()
            .write_all(bytes)
            .map_err(|e| Error::io(&temp, e))
    }

    /// Flushes, syncs and renames the file into place.
    ///
    /// # Errors
    /// `Error::Io` when flushing, syncing or renaming fails; the target is then unchanged.
    pub fn commit(self) -> Result<()> {
        self.finish(true)
    }

    /// Flushes and renames the file into place without syncing it to the disk: a killed
    /// process cannot leave it partial, but a power loss may. Only for files that are checked
    /// (e.g. by a checksum) whenever they are read and made again when damaged.
    ///
    /// # Errors
    /// `Error::Io` when flushing or renaming fails; the target is then unchanged.
    pub fn commit_unsynced(self) -> Result<()> {
        self.finish(false)
    }

    fn finish(mut self, sync: bool) -> Result<()> {
        let writer = self
            .writer
            .take()
            .expect("AtomicFile writer is present until commit");
        let file = writer
            .into_inner()
            .map_err(|e| Error::io(&self.temp, e.into_error()))?;
        if sync {
            file.sync_all().map_err(|e| Error::io(&self.temp, e))?;
        }
        drop(file);
        rename_temporary(&self.temp, &self.target).map_err(|e| Error::io(&self.target, e))?;
        Ok(())
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            discard_temporary(&self.temp);
        }
    }
}

/// The temporary name used for `target`: a hidden file in the same folder, unique per process.
pub fn temp_path_for(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".to_string());
    let temp_name = match this_host() {
        Some(host) => format!(".{name}.tmp-{}@{host}", std::process::id()),
        None => format!(".{name}.tmp-{}", std::process::id()),
    };
    match target.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(temp_name),
        _ => PathBuf::from(temp_name),
    }
}

/// The file `path` names after following symbolic links (up to 40, as the kernel does);
/// `path` itself when it is no link. A dangling link gives the path it points to, so that
/// writing creates the file there.
pub fn resolve_link(path: &Path) -> PathBuf {
    let mut at = path.to_path_buf();
    for _ in 0..40 {
        let Ok(link) = fs::read_link(&at) else {
            return at;
        };
        at = match at.parent() {
            Some(dir) if link.is_relative() => dir.join(link),
            _ => link,
        };
    }
    at
}

/// This host's name as temporaries carry it (`None` when it has none a file name can hold).
fn this_host() -> Option<&'static str> {
    static HOST: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    HOST.get_or_init(|| {
        let name = fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
        let name = name.trim();
        let usable = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c));
        usable.then(|| name.to_string())
    })
    .as_deref()
}

/// Who wrote a temporary: the PID and the host (`None`: a name without one, taken as this
/// host's).
struct Owner<'a> {
    pid: u32,
    host: Option<&'a str>,
}

/// The owner in a temporary's name `.NAME.tmp-PID@HOST` or `.NAME.tmp-PID`.
fn temporary_owner(file_name: &str) -> Option<Owner<'_>> {
    let rest = file_name.strip_prefix('.')?;
    let (_target, owner) = rest.rsplit_once(".tmp-")?;
    let (pid, host) = match owner.split_once('@') {
        Some((pid, host)) => (pid, Some(host)),
        None => (owner, None),
    };
    Some(Owner {
        pid: pid.parse().ok()?,
        host,
    })
}

impl Owner<'_> {
    /// True when this temporary's writer is gone: a PID of this host that no longer runs,
    /// or (`all_hosts`) any other host's.
    fn is_gone(&self, all_hosts: bool) -> bool {
        match self.host {
            Some(host) if Some(host) != this_host() => all_hosts,
            _ => !is_running(self.pid),
        }
    }
}

/// True when process `pid` is running (on this machine).
fn is_running(pid: u32) -> bool {
    pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists()
}

/// The folders (by device, inode and birth time) this process has already swept of dead processes'
/// temporaries: each is listed once, at the first file this process writes there, not at
/// every file (an extraction writes tens of thousands of chunk files into one folder, and
/// listing it at each made the writes quadratic: a third of the depth-12 terrain's
/// extraction time went to `readdir`). A folder removed and made again at the same path is
/// born anew (file systems reuse inode numbers at once, so the inode alone would not tell),
/// so it is swept again.
static SWEPT: Mutex<Option<HashSet<(u64, u64, u128)>>> = Mutex::new(None);

/// Removes the temporaries that this host's killed processes left in `target`'s folder, the
/// first time this process writes there (best effort).
fn remove_stale_temporaries_of(target: &Path) {
    use std::os::unix::fs::MetadataExt;
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Ok(meta) = fs::metadata(dir) else {
        return;
    };
    // Where the file system keeps no birth time, every sweep after the first is skipped for
    // the inode, as for a folder that was never made anew.
    let born = meta
        .created()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    {
        // Every update is one insertion: a panic elsewhere leaves the set whole.
        let mut swept = SWEPT.lock().unwrap_or_else(|e| e.into_inner());
        if !swept
            .get_or_insert_with(HashSet::new)
            .insert((meta.dev(), meta.ino(), born))
        {
            return;
        }
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        let file = entry.file_name();
        if is_file && temporary_owner(&file.to_string_lossy()).is_some_and(|o| o.is_gone(false)) {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// Removes, in `dir` and the folders below it, the temporaries of this host's processes that
/// no longer run (`.NAME.tmp-PID[@HOST]` files and folders); returns how many. A live
/// process's are kept, and other hosts'.
///
/// # Errors
/// `Error::Io` when a folder cannot be listed or a temporary removed.
pub fn remove_stale_temporaries(dir: &Path) -> Result<u64> {
    remove_temporaries(dir, false)
}

/// [`remove_stale_temporaries`], and every other host's temporaries too: for a process that
/// holds the folder alone (a job's exclusive lock), so that no process anywhere writes there.
///
/// # Errors
/// As [`remove_stale_temporaries`].
pub fn remove_stale_temporaries_of_all_hosts(dir: &Path) -> Result<u64> {
    remove_temporaries(dir, true)
}

fn remove_temporaries(dir: &Path, all_hosts: bool) -> Result<u64> {
    let mut removed = 0;
    let Ok(entries) = fs::read_dir(dir) else {
        return Ok(0);
    };
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        let name = entry.file_name();
        let owner = temporary_owner(&name.to_string_lossy()).map(|o| o.is_gone(all_hosts));
        if owner == Some(true) {
            if is_dir {
                fs::remove_dir_all(&path).map_err(|e| Error::io(&path, e))?;
            } else {
                fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            }
            removed += 1;
        } else if is_dir {
            removed += remove_temporaries(&path, all_hosts)?;
        }
    }
    Ok(removed)
}

/// An anonymous temporary file for spooling a body whose size is known only at the end,
/// created in the target's folder (same file system, so no cross-device surprises).
///
/// # Errors
/// `Error::Io` when it cannot be created.
pub fn spool_beside(target: &Path) -> Result<BufWriter<File>> {
    let dir = match target.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let file = tempfile::tempfile_in(&dir).map_err(|e| Error::io(&dir, e))?;
    Ok(BufWriter::with_capacity(WRITE_BUFFER, file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_appears_only_on_commit() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("out.txt");
        let mut f = AtomicFile::create(&target).expect("create");
        f.write_all(b"hello").expect("write");
        assert!(!target.exists());
        f.commit().expect("commit");
        assert_eq!(fs::read(&target).expect("read"), b"hello");
    }

    #[test]
    fn a_link_is_written_through_and_stale_temporaries_of_dead_processes_go() {
        let dir = tempfile::tempdir().expect("tempdir");
        let real = dir.path().join("real.txt");
        let link = dir.path().join("link.txt");
        fs::write(&real, b"old").expect("seed");
        std::os::unix::fs::symlink("real.txt", &link).expect("symlink");
        // A dead process's temporary of the target, and a live one's (this process's
        // parent is alive) of another file.
        let dead = dir.path().join(".real.txt.tmp-4294967294");
        let live = dir.path().join(format!(
            ".other.tmp-{}",
            std::os::unix::process::parent_id()
        ));
        fs::write(&dead, b"x").expect("dead");
        fs::write(&live, b"x").expect("live");
        let mut f = AtomicFile::create(&link).expect("create");
        f.write_all(b"new").expect("write");
        f.commit().expect("commit");
        assert!(fs::symlink_metadata(&link)
            .expect("link")
            .file_type()
            .is_symlink());
        assert_eq!(fs::read(&real).expect("read"), b"new");
        assert!(!dead.exists());
        assert!(live.exists());
        let sub = dir.path().join("sub");
        fs::create_dir(&sub).expect("sub");
        fs::write(sub.join(".a.part.tmp-4294967294"), b"x").expect("nested");
        assert_eq!(remove_stale_temporaries(dir.path()).expect("sweep"), 1);
        assert!(live.exists());
    }

    #[test]
    fn a_folder_is_swept_at_its_first_write_and_again_when_made_anew() {
        let dir = tempfile::tempdir().expect("tempdir");
        let folder = dir.path().join("parts");
        let write = |name: &str| {
            let mut f = AtomicFile::create(&folder.join(name)).expect("create");
            f.write_all(b"x").expect("write");
            f.commit().expect("commit");
        };
        let dead_of = |name: &str| folder.join(format!(".{name}.tmp-4294967294"));
        fs::create_dir(&folder).expect("folder");
        fs::write(dead_of("b.part"), b"x").expect("dead");
        // The first write into the folder removes every dead temporary there, not only its
        // own target's.
        write("a.part");
        assert!(!dead_of("b.part").exists());
        // Later writes do not list the folder again: a temporary that appears now is left
        // to the next process (or to the job's own sweep when it opens).
        fs::write(dead_of("c.part"), b"x").expect("dead");
        write("c.part");
        assert!(dead_of("c.part").exists());
        assert_eq!(remove_stale_temporaries(&folder).expect("sweep"), 1);
        // A folder removed and made again at the same path is swept again.
        fs::remove_dir_all(&folder).expect("remove");
        fs::create_dir(&folder).expect("again");
        fs::write(dead_of("d.part"), b"x").expect("dead");
        write("a.part");
        assert!(!dead_of("d.part").exists());
        assert_eq!(fs::read(folder.join("a.part")).expect("read"), b"x");
    }

    #[test]
    fn another_hosts_temporaries_are_left_to_a_process_holding_the_folder_alone() {
        let Some(host) = this_host() else {
            eprintln!("skipped: this host has no name");
            return;
        };
        let dir = tempfile::tempdir().expect("tempdir");
        let temp = temp_path_for(&dir.path().join("a.bin"));
        let name = temp
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        assert_eq!(name, format!(".a.bin.tmp-{}@{host}", std::process::id()));
        let elsewhere = dir.path().join(".b.bin.tmp-4294967294@another-node");
        let here = dir.path().join(format!(".c.bin.tmp-4294967294@{host}"));
        fs::write(&elsewhere, b"x").expect("write");
        fs::write(&here, b"x").expect("write");
        assert_eq!(remove_stale_temporaries(dir.path()).expect("sweep"), 1);
        assert!(elsewhere.exists() && !here.exists());
        assert_eq!(
            remove_stale_temporaries_of_all_hosts(dir.path()).expect("sweep"),
            1
        );
        assert!(!elsewhere.exists());
    }

    #[test]
    fn dropped_file_leaves_existing_target_untouched() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("out.txt");
        fs::write(&target, b"old").expect("seed");
        {
            let mut f = AtomicFile::create(&target).expect("create");
            f.write_all(b"new").expect("write");
        }
        assert_eq!(fs::read(&target).expect("read"), b"old");
        assert_eq!(fs::read_dir(dir.path()).expect("ls").count(), 1);
    }
}
