//! The job directory: where a pipeline run keeps everything it knows and makes, so that any
//! stage can be killed and continued. This module owns the folder's layout, the manifest (see
//! `manifest`), the inputs' identities (see `identity`) and the lock that keeps two processes
//! from driving one job at once.
//!
//! ```text
//! DIR/manifest.bin     options, inputs, stage states (atomic replace after every unit)
//! DIR/lock             flock held by the process driving the job (its pid inside)
//! DIR/stats.json       per-stage measurements (wall, CPU, peak memory, counts)
//! DIR/work/            stage scratch (sorted runs, per-level samples), removed when done
//! DIR/octree.partial/  the store being written; renamed to DIR/octree/ when complete
//! DIR/octree/          the finished store (see `crate::octree::store`)
//! ```
//!
//! It does not run stages; `crate::ingest` does.

pub(crate) mod columns;
pub(crate) mod identity;
pub(crate) mod layout;
pub(crate) mod manifest;
pub(crate) mod state;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

pub use identity::InputIdentity;
pub use manifest::{IngestState, JobOptions, Manifest};

/// Paths inside a job directory.
#[derive(Clone, Debug)]
pub struct JobDir {
    root: PathBuf,
}

impl JobDir {
    /// The job at `root` (nothing is created).
    pub fn new(root: &Path) -> JobDir {
        JobDir {
            root: root.to_path_buf(),
        }
    }

    /// The job's folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `manifest.bin`.
    pub fn manifest(&self) -> PathBuf {
        self.root.join("manifest.bin")
    }

    /// `stats.json`.
    pub fn stats(&self) -> PathBuf {
        self.root.join("stats.json")
    }

    /// True when `stats.json` holds a `key` entry.
    pub fn has_stats_entry(&self, key: &str) -> bool {
        std::fs::read(self.stats())
            .ok()
            .and_then(|b| {
                serde_json::from_slice::<serde_json::Map<String, serde_json::Value>>(&b).ok()
            })
            .is_some_and(|all| all.contains_key(key))
    }

    /// Replaces the `key` entry of `stats.json` (one JSON object, an entry per writer:
    /// `ingest`, `solve`, `reconstruct`) by `value`, keeping the others; atomic.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written, `Error::Format` when it cannot be encoded.
    pub fn set_stats_entry(&self, key: &str, value: serde_json::Value) -> Result<()> {
        let path = self.stats();
        let mut all: serde_json::Map<String, serde_json::Value> = std::fs::read(&path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
            .unwrap_or_default();
        all.insert(key.to_string(), value);
        let text = serde_json::to_vec_pretty(&all)
            .map_err(|e| Error::format(&path, format!("cannot encode stats: {e}")))?;
        let mut file = crate::io::atomic::AtomicFile::create(&path)?;
        file.write_all(&text)?;
        file.commit()
    }

    /// The scratch folder.
    pub fn work(&self) -> PathBuf {
        self.root.join("work")
    }

    /// The store being written.
    pub fn partial_store(&self) -> PathBuf {
        self.root.join("octree.partial")
    }

    /// The finished store.
    pub fn store(&self) -> PathBuf {
        self.root.join("octree")
    }

    /// True when the folder holds a manifest.
    pub fn exists(&self) -> bool {
        self.manifest().is_file()
    }

    /// Creates the folder and its scratch folders.
    ///
    /// # Errors
    /// `Error::Io` when they cannot be created.
    pub fn create(&self) -> Result<()> {
        for dir in [self.root.clone(), self.work(), self.partial_store()] {
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
        Ok(())
    }

    /// Removes everything the job made (for `--force`), keeping the folder itself: the
    /// store and its work, and the solve and extraction made from that store.
    ///
    /// # Errors
    /// `Error::Io` when something cannot be removed.
    pub fn clear(&self) -> Result<()> {
        let stages = [self.root.join("solve"), self.root.join("extract")];
        for dir in [self.work(), self.partial_store(), self.store()]
            .into_iter()
            .chain(stages)
        {
            if dir.exists() {
                std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            }
        }
        for file in [self.manifest(), self.stats()] {
            if file.exists() {
                std::fs::remove_file(&file).map_err(|e| Error::io(&file, e))?;
            }
        }
        Ok(())
    }

    /// Removes the temporaries (`.NAME.tmp-PID@HOST`) that this host's killed processes left
    /// anywhere in the job (a live process's are kept, and other hosts', so it is safe beside
    /// running tasks on any node); every lock does it once taken, the exclusive one for
    /// every host's, so a rerun clears what `kill -9` or a full disk left.
    ///
    /// # Errors
    /// `Error::Io` when a folder cannot be listed or a temporary removed.
    pub fn remove_stale_temporaries(&self) -> Result<u64> {
        crate::io::atomic::remove_stale_temporaries(&self.root)
    }

    /// Takes the job's lock: fails when another process (or another lock in this one)
    /// holds it, takes over one a killed process left.
    ///
    /// Mutual exclusion is an advisory `flock` on `DIR/lock`, which the kernel drops when
    /// its holder exits however it dies, so taking it is atomic and a stale lock is never
    /// mistaken for a live one. The file also holds the holder's pid, for the message and
    /// to respect a live process that wrote its pid without taking the `flock` (older
    /// versions did that). A refused `flock` is tried again for up to 100 ms, so that a
    /// child another thread is starting, which holds a copy of the descriptor until it
    /// execs, is not taken for a holder.
    ///
    /// # Errors
    /// `Error::Job` when the folder does not exist or another live process drives the job;
    /// `Error::Io` on file errors.
    pub fn lock(&self) -> Result<JobLock> {
        self.take_lock(Mode::Exclusive)
    }

    /// Takes the job's lock shared with other holders of a shared lock — the tasks of an
    /// array job (`extract --task`), which write only their own units' files — and against
    /// every exclusive holder (the processes that drive the job: ingest, solve, extract,
    /// reconstruct). Fails at once when an exclusive holder has it.
    ///
    /// # Errors
    /// As [`JobDir::lock`].
    pub fn lock_shared(&self) -> Result<JobLock> {
        self.take_lock(Mode::Shared)
    }

    fn take_lock(&self, mode: Mode) -> Result<JobLock> {
        let lock = self.flock_lock_file(mode)?;
        if mode == Mode::Exclusive {
            // No task runs anywhere: other hosts' temporaries are stale too.
            crate::io::atomic::remove_stale_temporaries_of_all_hosts(&self.root)?;
        } else {
            self.remove_stale_temporaries()?;
        }
        Ok(lock)
    }

    fn flock_lock_file(&self, mode: Mode) -> Result<JobLock> {
        if !self.root.is_dir() {
            return Err(Error::stage(&self.root, crate::error::JobError::Missing));
        }
        let path = self.root.join("lock");
        // A holder that is releasing unlinks the file before closing it; a lock taken on
        // the unlinked file is worthless, so retry on the new one.
        for _ in 0..16 {
            let mut file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| Error::io(&path, e))?;
            match try_flock_patiently(&file, mode, LOCK_PATIENCE) {
                Ok(true) => {}
                Ok(false) => {
                    let holder = self.holder().or_else(|| holder_pid(&mut file));
                    return Err(self.in_use(&path, holder));
                }
                Err(e) => return Err(Error::io(&path, e)),
            }
            if !is_same_file(&file, &path) {
                continue;
            }
            if mode == Mode::Shared {
                // Shared holders leave the file's pid alone: it names the last driver.
                return Ok(JobLock {
                    path,
                    mode,
                    _file: file,
                });
            }
            if let Some(pid) = holder_pid(&mut file) {
                if pid != std::process::id() && Path::new(&format!("/proc/{pid}")).exists() {
                    return Err(self.in_use(&path, Some(pid)));
                }
            }
            write_pid(&mut file).map_err(|e| Error::io(&path, e))?;
            return Ok(JobLock {
                path,
                mode,
                _file: file,
            });
        }
        Err(Error::Job {
            path: self.root.clone(),
            message: format!(
                "could not take {} (it keeps being replaced)",
                path.display()
            ),
        })
    }

    /// The process driving the job now, if one holds its lock: a look that takes nothing
    /// (for `octosurf info`), from the kernel's table of `flock`s (`/proc/locks`), or where
    /// that cannot be read, from the pid in the lock file and whether that process lives.
    pub fn holder(&self) -> Option<u32> {
        use std::os::unix::fs::MetadataExt;
        let path = self.lock_path();
        let meta = std::fs::metadata(&path).ok()?;
        if let Ok(table) = std::fs::read_to_string("/proc/locks") {
            return flock_holder(&table, meta.dev(), meta.ino());
        }
        let mut file = std::fs::File::open(&path).ok()?;
        holder_pid(&mut file).filter(|pid| Path::new(&format!("/proc/{pid}")).exists())
    }

    fn in_use(&self, path: &Path, pid: Option<u32>) -> Error {
        let holder = pid.map_or_else(|| "another process".to_string(), |p| format!("process {p}"));
        Error::Job {
            path: self.root.clone(),
            message: format!(
                "in use by {holder} (remove {} if it is not an octosurf)",
                path.display()
            ),
        }
    }
}

/// How a lock is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// One holder: a process driving the job.
    Exclusive,
    /// Any number of holders (and no exclusive one): tasks of an array job.
    Shared,
}

/// How long a refused `flock` on the job's lock is tried again before the job is reported in
/// use. A child that another thread of this process is starting holds a copy of every
/// descriptor of the process from its fork until its exec (ours are close-on-exec), and so,
/// for that moment, the `flock` of a lock file this process has just closed: without
/// patience, a lock this process has just let go reads as held by this process. A holder
/// that drives the job holds it far longer.
const LOCK_PATIENCE: std::time::Duration = std::time::Duration::from_millis(100);

/// [`try_flock`], tried again (after 1, 2, 4, ... ms, at most 20 ms apart) while it is refused,
/// for up to `patience`: `Ok(false)` when it still is then.
fn try_flock_patiently(
    file: &std::fs::File,
    mode: Mode,
    patience: std::time::Duration,
) -> std::io::Result<bool> {
    use std::time::{Duration, Instant};
    let start = Instant::now();
    let mut pause = Duration::from_millis(1);
    loop {
        if try_flock(file, mode)? {
            return Ok(true);
        }
        let waited = start.elapsed();
        if waited >= patience {
            return Ok(false);
        }
        std::thread::sleep(pause.min(patience - waited));
        pause = (pause * 2).min(Duration::from_millis(20));
    }
}

/// Takes a `flock` on `file` without waiting: `Ok(false)` when another open file description
/// holds a conflicting one.
fn try_flock(file: &std::fs::File, mode: Mode) -> std::io::Result<bool> {
    use std::os::unix::io::AsRawFd;
    let operation = match mode {
        Mode::Exclusive => libc::LOCK_EX,
        Mode::Shared => libc::LOCK_SH,
    };
    // SAFETY: `flock` only reads the descriptor number, which `file` keeps open for the call.
    let result = unsafe { libc::flock(file.as_raw_fd(), operation | libc::LOCK_NB) };
    if result == 0 {
        return Ok(true);
    }
    let error = std::io::Error::last_os_error();
    if error.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(error)
    }
}

/// The pid holding a `flock` on the file `dev`/`ino` in `table`, the text of `/proc/locks`
/// (`N: FLOCK ADVISORY WRITE PID MAJ:MIN:INODE START END`, device numbers in hex).
fn flock_holder(table: &str, dev: u64, ino: u64) -> Option<u32> {
    let device = format!("{:02x}:{:02x}:{ino}", libc::major(dev), libc::minor(dev));
    table.lines().find_map(|line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        // A blocked waiter's line starts `N: -> FLOCK ...`; it does not hold the lock.
        match fields.as_slice() {
            [_, "FLOCK", _, _, pid, file, ..] if *file == device => pid.parse().ok(),
            _ => None,
        }
    })
}

/// The pid written in a lock file, if any.
fn holder_pid(file: &mut std::fs::File) -> Option<u32> {
    use std::io::{Read, Seek};
    let mut text = String::new();
    file.seek(std::io::SeekFrom::Start(0)).ok()?;
    file.read_to_string(&mut text).ok()?;
    text.trim().parse().ok()
}

/// Replaces the lock file's content with this process's pid.
fn write_pid(file: &mut std::fs::File) -> std::io::Result<()> {
    use std::io::{Seek, Write};
    file.set_len(0)?;
    file.seek(std::io::SeekFrom::Start(0))?;
    file.write_all(format!("{}\n", std::process::id()).as_bytes())
}

/// True when `path` still names the open `file` (it was not unlinked or replaced).
fn is_same_file(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Held while a process drives a job (or, shared, works on its tasks); releases the `flock`
/// when dropped, an exclusive holder removing the lock file first (a killed holder's
/// `flock` is released by the kernel).
pub struct JobLock {
    path: PathBuf,
    mode: Mode,
    _file: std::fs::File,
}

impl JobLock {
    /// How the lock is held.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// True when this is the exclusive lock of the job at `root`.
    pub fn drives(&self, root: &Path) -> bool {
        use std::os::unix::fs::MetadataExt;
        let held = self.path.parent().and_then(|p| std::fs::metadata(p).ok());
        let asked = std::fs::metadata(root).ok();
        self.mode == Mode::Exclusive
            && matches!((held, asked), (Some(a), Some(b)) if a.dev() == b.dev() && a.ino() == b.ino())
    }
}

/// Refuses task `task` of `tasks` of a stage's array unless `task < tasks`: the check of
/// every stage's tasks (ingest, solve, extraction, components).
///
/// # Errors
/// `Error::InvalidArgument`.
pub(crate) fn check_task(task: u64, tasks: u64) -> Result<()> {
    if task < tasks {
        return Ok(());
    }
    Err(Error::InvalidArgument(format!(
        "task {task} of {tasks}: K must be below N, the number of tasks"
    )))
}

/// The task files `PREFIX-K-of-N.bin` in `dir` (a stage's tasks' outputs: slab files,
/// assembly pieces): `(K, N, path)` of each, by N then K; none when `dir` is missing.
pub(crate) fn task_files(dir: &Path, prefix: &str) -> Vec<(u64, u64, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut found: Vec<(u64, u64, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let (k, n) = name
                .strip_prefix(prefix)?
                .strip_prefix('-')?
                .strip_suffix(".bin")?
                .split_once("-of-")?;
            Some((k.parse().ok()?, n.parse().ok()?, e.path()))
        })
        .collect();
    found.sort_by_key(|&(k, n, _)| (n, k));
    found
}

/// A blocking exclusive `flock` on a small file beside some state (e.g.
/// `extract/state.lock`), serialising the shared holders of a job that may create that
/// state; released when dropped.
pub struct StateGate {
    _file: std::fs::File,
}

impl StateGate {
    /// Waits for the gate at `path` (created if missing).
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be opened or locked.
    pub fn enter(path: &Path) -> Result<StateGate> {
        use std::os::unix::io::AsRawFd;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        loop {
            // SAFETY: `flock` only reads the descriptor number, which `file` keeps open.
            if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) } == 0 {
                return Ok(StateGate { _file: file });
            }
            let error = std::io::Error::last_os_error();
            if error.kind() != std::io::ErrorKind::Interrupted {
                return Err(Error::io(path, error));
            }
        }
    }
}

impl Drop for JobLock {
    fn drop(&mut self) {
        // Unlink while still holding the lock; `lock` retries on a file unlinked under it.
        // A shared holder leaves it: others may hold it too.
        if self.mode == Mode::Exclusive {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_lock_is_refused_and_a_stale_one_taken_over() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = JobDir::new(dir.path());
        job.create().expect("create");
        // pid 1 is alive on Linux; a pid beyond pid_max never is.
        std::fs::write(dir.path().join("lock"), "1\n").expect("write");
        assert!(job.lock().is_err());
        std::fs::write(dir.path().join("lock"), "4294967295\n").expect("write");
        let lock = job.lock().expect("stale lock taken over");
        drop(lock);
        assert!(!dir.path().join("lock").exists());
    }

    #[test]
    fn a_held_lock_is_refused_even_to_the_same_process_and_free_once_dropped() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = JobDir::new(dir.path());
        job.create().expect("create");
        let held = job.lock().expect("first lock");
        let err = job.lock().err().expect("a second lock is refused");
        assert!(
            err.to_string()
                .contains(&format!("process {}", std::process::id())),
            "{err}"
        );
        assert_eq!(job.holder(), Some(std::process::id()));
        drop(held);
        assert_eq!(job.holder(), None);
        job.lock().expect("free again once dropped");
    }

    /// The race of a child started by another thread: between its fork and its exec it
    /// holds a copy of the lock file's descriptor, so for a moment the `flock` stays held
    /// after this process let go. Here a child holds it on purpose (the locked file is its
    /// standard output: `cat`, until its input ends), long enough to be refused, then lets
    /// go 20 ms into the next `lock`, which takes it.
    #[test]
    fn a_lock_a_child_holds_for_a_moment_is_taken_once_it_lets_go() {
        use std::process::{Command, Stdio};
        let dir = tempfile::tempdir().expect("tempdir");
        let job = JobDir::new(dir.path());
        job.create().expect("create");
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(job.lock_path())
            .expect("lock file");
        assert!(try_flock(&file, Mode::Exclusive).expect("flock"));
        let mut child = Command::new("cat")
            .stdin(Stdio::piped())
            .stdout(Stdio::from(file))
            .spawn()
            .expect("spawn cat");
        // Only the child's copy of the descriptor holds the flock now (spawn returns once
        // it has exec'd): held for longer than the patience, the lock is refused.
        let refused = job.lock().err().expect("a lock the child holds is refused");
        assert!(refused.to_string().contains("in use by"), "{refused}");
        let input = child.stdin.take().expect("cat's input");
        let release = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            drop(input); // cat sees the end of its input and exits: the flock goes
        });
        // Patient for seconds here, not the lock's 100 ms, so that a slow machine's late
        // `cat` does not fail the test: what is tested is that a refused flock is tried
        // again until it is free.
        let again = std::fs::File::open(job.lock_path()).expect("lock file again");
        let started = std::time::Instant::now();
        let taken =
            try_flock_patiently(&again, Mode::Exclusive, std::time::Duration::from_secs(10));
        let waited = started.elapsed();
        assert!(taken.expect("flock"), "not taken once the child let go");
        drop(again);
        let lock = job.lock().expect("free once the child let go");
        release.join().expect("release");
        assert!(child.wait().expect("cat").success());
        assert!(
            waited >= std::time::Duration::from_millis(15),
            "taken after {waited:?}, before the child let go"
        );
        let text = std::fs::read_to_string(job.lock_path()).expect("read");
        assert_eq!(text.trim(), std::process::id().to_string());
        drop(lock);
    }

    #[test]
    fn a_lock_file_left_by_a_killed_holder_is_taken_over() {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = JobDir::new(dir.path());
        job.create().expect("create");
        // A killed holder leaves its file (and pid) but no flock.
        let mut child = std::process::Command::new("sleep")
            .arg("0")
            .spawn()
            .expect("spawn");
        let pid = child.id();
        child.wait().expect("wait");
        std::fs::write(dir.path().join("lock"), format!("{pid}\n")).expect("write");
        let lock = job.lock().expect("taken over");
        let text = std::fs::read_to_string(dir.path().join("lock")).expect("read");
        assert_eq!(text.trim(), std::process::id().to_string());
        drop(lock);
    }
}
