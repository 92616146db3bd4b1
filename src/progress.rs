//! Progress reporting for long steps: indicatif bars with rate and ETA, drawn on stderr only
//! when it is a terminal and the user did not ask for `--quiet`, so they never garble logs.
//!
//! Every bar joins one process-wide `MultiProgress`, so the bars of a multi-stage command
//! (`reconstruct`: a stage bar over ingest → solve → extract, and under it each pass's own
//! bar) stack in one display; [`note`] prints a line above them without tearing them.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Turns every later progress bar off (`--quiet`).
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// True when bars are drawn: not quiet and stderr is a terminal.
pub fn enabled() -> bool {
    !QUIET.load(Ordering::Relaxed) && std::io::stderr().is_terminal()
}

/// The display every bar joins (drawn on stderr when enabled, hidden otherwise).
fn display() -> &'static MultiProgress {
    static DISPLAY: OnceLock<MultiProgress> = OnceLock::new();
    DISPLAY.get_or_init(|| MultiProgress::with_draw_target(draw_target()))
}

/// Prints `line` on stderr above the bars (or plainly when bars are off) unless quiet.
pub fn note(line: &str) {
    if QUIET.load(Ordering::Relaxed) {
        return;
    }
    if enabled() {
        let _ = display().println(line);
    } else {
        eprintln!("{line}");
    }
}

/// Prints `line` on stderr above the bars (or plainly when bars are off), whatever
/// `--quiet` says: for a logger that has already decided the line is wanted.
pub fn print_line(line: &str) {
    if enabled() {
        let _ = display().println(line);
    } else {
        eprintln!("{line}");
    }
}

/// A bar over `total` units (points, nodes, chunks) named `what`, hidden when disabled.
pub fn bar(total: u64, what: &str) -> ProgressBar {
    let bar = attach(ProgressBar::with_draw_target(Some(total), draw_target()));
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix:>10} [{bar:30}] {human_pos}/{human_len} {msg} ({per_sec}, ETA {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// A spinner for a step of unknown length, hidden when disabled.
pub fn spinner(what: &str) -> ProgressBar {
    let bar = attach(ProgressBar::with_draw_target(None, draw_target()));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>10} {spinner} {human_pos} {msg} ({per_sec})")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// Adds `bar` to the shared display when bars are drawn.
fn attach(bar: ProgressBar) -> ProgressBar {
    if enabled() {
        display().add(bar)
    } else {
        bar
    }
}

fn draw_target() -> ProgressDrawTarget {
    if enabled() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    }
}
