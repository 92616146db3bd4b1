//! Telling the user how to resume a job that stopped: the command line to run again (this
//! one, with `--job DIR` added when it had none), for a late failure and for an interrupt.
//!
//! On SIGINT or SIGTERM, whatever the verb, the files this process was writing under their
//! temporary names are removed (`octosurf::io::atomic::stop_writing`: no partial output,
//! and no unit of a job is left half-written), then the process exits with 128 + the
//! signal's number. While a job is being driven (`reconstruct`, `ingest`, `solve`,
//! `extract`, `fuse --job`) the job is kept — it is resumable by design, and a run of hours
//! should not be lost to one keystroke — and its folder, size and the command to resume (or
//! to remove it) are printed. The handler only writes a byte to a pipe; a thread reading the
//! pipe does the removing, the printing and the exit.

use std::ffi::OsString;
use std::os::fd::RawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::{Mutex, Once};

/// The job being driven, and whether this process made it (without `--job`).
struct Driven {
    job: PathBuf,
    temporary: bool,
}

static DRIVEN: Mutex<Option<Driven>> = Mutex::new(None);
static PIPE_WRITE: AtomicI32 = AtomicI32::new(-1);
static INSTALL: Once = Once::new();

/// While alive, an interrupt keeps `job` and prints how to resume it.
pub struct InterruptGuard(());

impl Drop for InterruptGuard {
    fn drop(&mut self) {
        if let Ok(mut driven) = DRIVEN.lock() {
            *driven = None;
        }
    }
}

/// Arms the interrupt message for `job` (`temporary`: made by this run without `--job`).
pub fn on_interrupt_keep(job: &Path, temporary: bool) -> InterruptGuard {
    if let Ok(mut driven) = DRIVEN.lock() {
        *driven = Some(Driven {
            job: job.to_path_buf(),
            temporary,
        });
    }
    handle_interrupts();
    InterruptGuard(())
}

/// Installs the SIGINT and SIGTERM handling (once): every verb stops cleanly on them.
pub fn handle_interrupts() {
    INSTALL.call_once(install);
}

/// The command line of this process as a shell would take it back, with `--job DIR`
/// appended when it has no `--job`.
pub fn command_with_job(job: &Path) -> String {
    let mut args: Vec<OsString> = std::env::args_os().collect();
    if let Some(program) = args.first_mut() {
        *program = OsString::from("octosurf");
    }
    let has_job = args
        .iter()
        .any(|a| a == "--job" || a.to_string_lossy().starts_with("--job="));
    if !has_job {
        args.push("--job".into());
        args.push(job.as_os_str().to_os_string());
    }
    args.iter()
        .map(|a| quoted(&a.to_string_lossy()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `word` as a shell word: as it is when it needs no quoting, else in single quotes.
fn quoted(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=:,+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// An error's last word: the job is kept and how to resume it (`cli::report` prints it
/// after the error it wraps).
#[derive(Debug)]
pub struct Kept(pub String);

impl std::fmt::Display for Kept {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// True when a run that stopped with `error` is worth resuming from `job`: its ingest is
/// done (the store, and maybe the solve, would be made again otherwise), or it failed on a
/// file operation (a full disk, a folder gone) that may go away. A run stopped by its inputs
/// or options (no usable points, a malformed file) would stop the same way again.
pub fn worth_resuming(job: &Path, error: &anyhow::Error) -> bool {
    let ingested = octosurf::Job::open(job).is_ok_and(|job| job.ingest_finished());
    let file_error = error.chain().any(|cause| {
        matches!(
            cause.downcast_ref::<octosurf::Error>(),
            Some(octosurf::Error::Io { .. })
        ) || cause.is::<std::io::Error>()
    });
    ingested || file_error
}

/// What to say when a run stopped with its job at `job` kept. A temporary job lives in a
/// folder of its own (`TMPDIR/.tmpXXXX/job`): removing that folder leaves nothing behind.
pub fn resume_message(job: &Path, temporary: bool) -> String {
    let size = folder_size(job);
    let what = if temporary { "temporary job" } else { "job" };
    let size = match size {
        0..1024 => format!("{size} bytes"),
        _ => format!("{}B", octosurf::memory::format_size(size)),
    };
    let removed = match job.parent() {
        Some(folder) if temporary && !folder.as_os_str().is_empty() => folder,
        _ => job,
    };
    format!(
        "the {what} {} ({size}) is kept: resume with\n    {}\nor remove it with `rm -r {}`",
        job.display(),
        command_with_job(job),
        quoted(&removed.display().to_string())
    )
}

/// The bytes of the files under `dir`.
fn folder_size(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => folder_size(&e.path()),
            _ => e.metadata().map_or(0, |m| m.len()),
        })
        .sum()
}

extern "C" fn on_signal(signal: libc::c_int) {
    let byte = signal as u8;
    let fd = PIPE_WRITE.load(Ordering::Relaxed);
    // SAFETY: `write` is async-signal-safe; it reads one byte from the stack.
    unsafe {
        libc::write(fd, (&byte as *const u8).cast(), 1);
    }
}

/// Installs the SIGINT and SIGTERM handlers and the thread that answers them.
fn install() {
    let mut fds = [0 as RawFd; 2];
    // SAFETY: `pipe` writes two descriptors into the array it is given.
    if unsafe { libc::pipe(fds.as_mut_ptr()) } != 0 {
        return;
    }
    let [read_end, write_end] = fds;
    PIPE_WRITE.store(write_end, Ordering::Relaxed);
    let spawned = std::thread::Builder::new()
        .name("interrupt".into())
        .spawn(move || answer_signals(read_end));
    if spawned.is_err() {
        return;
    }
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed `sigaction` is a valid value to fill; the handler only calls
        // `write`, which is async-signal-safe.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// Waits for a signal byte, removes the files being written, prints where the job is and
/// how to resume, and exits.
fn answer_signals(read_end: RawFd) {
    let mut byte = 0u8;
    // SAFETY: `read` writes at most one byte into `byte`, which outlives the call.
    let n = unsafe { libc::read(read_end, (&mut byte as *mut u8).cast(), 1) };
    if n != 1 {
        return;
    }
    let name = if i32::from(byte) == libc::SIGTERM {
        "terminated"
    } else {
        "interrupted"
    };
    let removed = octosurf::io::stop_writing();
    let unfinished = match removed {
        0 => String::new(),
        1 => " (1 unfinished file removed)".to_string(),
        n => format!(" ({n} unfinished files removed)"),
    };
    let message = DRIVEN
        .lock()
        .ok()
        .and_then(|d| d.as_ref().map(|d| resume_message(&d.job, d.temporary)));
    use std::io::Write;
    let mut stderr = std::io::stderr().lock();
    let _ = match message {
        Some(m) => writeln!(stderr, "\noctosurf: {name}{unfinished}: {m}"),
        None => writeln!(stderr, "\noctosurf: {name}{unfinished}"),
    };
    std::process::exit(128 + i32::from(byte));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_quoted_for_the_shell_only_when_needed() {
        assert_eq!(quoted("a/b-c.ply"), "a/b-c.ply");
        assert_eq!(quoted("my scan.ply"), "'my scan.ply'");
        assert_eq!(quoted("it's"), r"'it'\''s'");
        assert_eq!(quoted(""), "''");
    }
}
