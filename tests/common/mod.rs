//! Helpers shared by the integration tests: where the shared data sets are, and the binary.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `../shared/data` beside the checkout, or `None` (after printing why) when it is absent.
pub fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: {} is absent", dir.display());
        None
    }
}

/// A file under `../shared/data`, or `None` (with a message) when absent.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let path = shared_data()?.join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} is absent", path.display());
        None
    }
}

/// Runs the `octosurf` binary with `args`.
pub fn octosurf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(args)
        .output()
        .expect("the octosurf binary runs")
}

/// Runs the `octosurf` binary with `args`, which must succeed (else the test fails naming
/// the arguments and what the binary said); returns its standard error.
pub fn octosurf_ok(args: &[&str]) -> String {
    let out = octosurf(args);
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{args:?}: {said}");
    said
}

/// A memory cgroup of `limit` bytes to run commands in (page cache counts, as for a Slurm
/// job or a container), removed when dropped; `None` (after printing why) when this process
/// cannot make one (not root, no memory controller).
pub struct MemoryCap {
    dir: PathBuf,
    procs: PathBuf,
}

impl MemoryCap {
    pub fn new(limit: u64) -> Option<MemoryCap> {
        let name = format!(
            "octosurf-test-{}-{}",
            std::process::id(),
            CAPS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        );
        let v2 = Path::new("/sys/fs/cgroup/cgroup.controllers");
        let made = if std::fs::read_to_string(v2).is_ok_and(|c| c.contains("memory")) {
            let dir = Path::new("/sys/fs/cgroup").join(&name);
            Self::make(&dir, "memory.max", limit, "cgroup.procs")
        } else {
            let dir = Path::new("/sys/fs/cgroup/memory").join(&name);
            Self::make(&dir, "memory.limit_in_bytes", limit, "cgroup.procs")
        };
        match made {
            Ok(cap) => Some(cap),
            Err(why) => {
                eprintln!("skipping: cannot make a memory cgroup ({why})");
                None
            }
        }
    }

    fn make(dir: &Path, limit_file: &str, limit: u64, procs: &str) -> std::io::Result<MemoryCap> {
        std::fs::create_dir(dir)?;
        let cap = MemoryCap {
            dir: dir.to_path_buf(),
            procs: dir.join(procs),
        };
        std::fs::write(dir.join(limit_file), limit.to_string())?;
        Ok(cap)
    }

    /// `program args...` inside the cgroup (a shell puts itself in, then execs it).
    pub fn command(&self, program: &Path, args: &[&str]) -> Command {
        let mut cmd = Command::new("sh");
        cmd.arg("-c")
            .arg("echo $$ > \"$0\" && exec \"$@\"")
            .arg(&self.procs)
            .arg(program)
            .args(args);
        cmd
    }
}

impl Drop for MemoryCap {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.dir);
    }
}

static CAPS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Bytes of every file under `dir`.
pub fn tree_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| match e.file_type() {
                    Ok(t) if t.is_dir() => tree_bytes(&e.path()),
                    _ => e.metadata().map_or(0, |m| m.len()),
                })
                .sum()
        })
        .unwrap_or(0)
}
