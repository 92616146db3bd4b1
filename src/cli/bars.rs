//! The binary's progress bars, drawn from the library's progress events
//! (`octosurf::progress::Observer`): indicatif bars with rate and ETA on stderr, only when it
//! is a terminal and the user did not ask for `--quiet`, so they never garble logs.
//!
//! Every bar joins one process-wide `MultiProgress`, so the bars of a multi-stage command
//! (`reconstruct`: a bar over the stages, and under it each task's own bar) stack in one
//! display; [`print_line`] (the logger's, and [`note`]) prints a line above them without
//! tearing them.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use octosurf::progress::{Event, Observer};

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
    if !QUIET.load(Ordering::Relaxed) {
        print_line(line);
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

fn draw_target() -> ProgressDrawTarget {
    if enabled() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    }
}

/// A bar over `total` units named `what` (`None`: a spinner), in the shared display.
fn new_bar(total: Option<u64>, what: &str) -> ProgressBar {
    let bar = display().add(ProgressBar::with_draw_target(total, draw_target()));
    let template = match total {
        Some(_) => "{prefix:>10} [{bar:30}] {human_pos}/{human_len} {msg} ({per_sec}, ETA {eta})",
        None => "{prefix:>10} {spinner} {human_pos} {msg} ({per_sec})",
    };
    let style = ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(what.to_string());
    bar
}

/// Draws a bar per task, and for a multi-stage command a bar over its stages.
#[derive(Default)]
struct Bars {
    tasks: Mutex<HashMap<u64, ProgressBar>>,
    stages: Mutex<Option<ProgressBar>>,
}

impl Bars {
    fn task(&self, id: u64, f: impl FnOnce(&ProgressBar)) {
        // A panic while the map was held cannot leave it inconsistent (one step each).
        if let Some(bar) = self
            .tasks
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&id)
        {
            f(bar);
        }
    }

    fn stages(&self, f: impl FnOnce(&ProgressBar)) {
        if let Some(bar) = &*self.stages.lock().unwrap_or_else(|e| e.into_inner()) {
            f(bar);
        }
    }
}

impl Observer for Bars {
    fn event(&self, event: &Event<'_>) {
        match *event {
            Event::StageStarted(stage) => self.stages(|b| b.set_message(stage.name())),
            Event::StageFinished(_) => self.stages(|b| b.inc(1)),
            Event::TaskStarted { id, name, total } => {
                let bar = new_bar(total, name);
                self.tasks
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .insert(id, bar);
            }
            Event::TaskProgress { id, done, total } => self.task(id, |b| {
                if let Some(total) = total {
                    if b.length() != Some(total) {
                        b.set_length(total);
                    }
                }
                b.set_position(done);
            }),
            Event::TaskMessage { id, message } => {
                self.task(id, |b| b.set_message(message.to_string()));
            }
            Event::TaskFinished { id } => {
                let bar = self
                    .tasks
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .remove(&id);
                if let Some(bar) = bar {
                    bar.finish_and_clear();
                }
            }
        }
    }
}

static BARS: OnceLock<Arc<Bars>> = OnceLock::new();

/// Draws the library's progress from now on (when bars are enabled).
pub fn install() {
    if enabled() {
        let bars = Arc::clone(BARS.get_or_init(Arc::default));
        octosurf::progress::set_observer(Some(bars));
    }
}

/// Shows a bar over `count` stages named `what`, advanced as the library finishes stages.
pub fn show_stages(count: u64, what: &str) {
    if let Some(bars) = BARS.get() {
        *bars.stages.lock().unwrap_or_else(|e| e.into_inner()) = Some(new_bar(Some(count), what));
    }
}

/// Takes the stage bar away.
pub fn hide_stages() {
    if let Some(bars) = BARS.get() {
        if let Some(bar) = bars.stages.lock().unwrap_or_else(|e| e.into_inner()).take() {
            bar.finish_and_clear();
        }
    }
}

/// A bar of the binary's own (a verb's loop over frames or files), drawn with the others.
pub fn bar(total: u64, what: &str) -> ProgressBar {
    if enabled() {
        new_bar(Some(total), what)
    } else {
        ProgressBar::hidden()
    }
}
