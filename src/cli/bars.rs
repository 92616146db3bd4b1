//! The binary's progress bars, drawn from the library's progress events
//! (`octosurf::progress::Observer`): indicatif bars with a rounded rate and an ETA (shown
//! only once there is something to show) on stderr, only when it is a terminal and the user
//! did not ask for `--quiet`, so they never garble logs.
//!
//! Every bar joins one process-wide `MultiProgress`, so the bars of a multi-stage command
//! (`reconstruct`: a bar over the stages, and under it each task's own bar) stack in one
//! display; [`print_line`] (the logger's, and [`note`]) prints a line above them without
//! tearing them.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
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

/// True under `--quiet`: only errors are to be printed.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// Prints `line` on stderr above the bars (or plainly when bars are off) unless quiet; a
/// closed stderr is ignored.
pub fn note(line: &str) {
    if !quiet() {
        print_line(line);
    }
}

/// Prints `line` on stderr above the bars (or plainly when bars are off), whatever
/// `--quiet` says: for a logger that has already decided the line is wanted.
pub fn print_line(line: &str) {
    if enabled() {
        let _ = display().println(line);
    } else {
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "{line}");
    }
}

fn draw_target() -> ProgressDrawTarget {
    if enabled() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    }
}

/// What a bar shows after its message: a rate and an ETA (units of work), or nothing (a
/// bar over a command's stages, whose "stages per second" would mean nothing).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Tail {
    RateEta,
    Nothing,
}

/// The indicatif template of a bar with a length (`Some`) or a spinner.
fn template(total: Option<u64>, tail: Tail) -> &'static str {
    match (total, tail) {
        (Some(_), Tail::RateEta) => {
            "{prefix:>10} [{bar:30}] {human_pos}/{human_len} {msg}{rate_eta}"
        }
        (Some(_), Tail::Nothing) => "{prefix:>10} [{bar:30}] {human_pos}/{human_len} {msg}",
        (None, Tail::RateEta) => "{prefix:>10} {spinner} {human_pos} {msg}{rate_eta}",
        (None, Tail::Nothing) => "{prefix:>10} {spinner} {human_pos} {msg}",
    }
}

/// A bar over `total` units named `what` (`None`: a spinner), in the shared display.
fn new_bar(total: Option<u64>, what: &str) -> ProgressBar {
    new_bar_with(total, what, Tail::RateEta)
}

fn new_bar_with(total: Option<u64>, what: &str, tail: Tail) -> ProgressBar {
    let bar = display().add(ProgressBar::with_draw_target(total, draw_target()));
    let template = template(total, tail);
    let style = ProgressStyle::with_template(template)
        .map(|style| {
            style.with_key(
                "rate_eta",
                |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = w.write_str(&rate_and_eta(
                        state.pos(),
                        state.len(),
                        state.per_sec(),
                        state.eta(),
                    ));
                },
            )
        })
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(what.to_string());
    bar
}

/// A rate rounded to three significant digits with a k/M/G suffix ("12.3k/s", "870/s"), or
/// `None` while there is none to show.
fn rate_text(per_sec: f64) -> Option<String> {
    if !per_sec.is_finite() || per_sec < 0.5 {
        return None;
    }
    let (value, suffix) = [(1e9, "G"), (1e6, "M"), (1e3, "k")]
        .into_iter()
        .find(|(scale, _)| per_sec >= *scale)
        .map_or((per_sec, ""), |(scale, suffix)| (per_sec / scale, suffix));
    let digits = if value >= 100.0 {
        0
    } else if value >= 10.0 {
        1
    } else {
        2
    };
    let text = format!("{value:.digits$}");
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    Some(format!("{text}{suffix}/s"))
}

/// The bar's tail: " (RATE, ETA T)", " (RATE)" or nothing: no rate before the first unit
/// is done, no ETA without a known length, a rate or a second left to wait.
fn rate_and_eta(pos: u64, len: Option<u64>, per_sec: f64, eta: Duration) -> String {
    let Some(rate) = rate_text(per_sec).filter(|_| pos > 0) else {
        return String::new();
    };
    let left = len.is_some_and(|len| len > pos);
    if left && eta >= Duration::from_secs(1) {
        format!(" ({rate}, ETA {:#})", indicatif::HumanDuration(eta))
    } else {
        format!(" ({rate})")
    }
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
        *bars.stages.lock().unwrap_or_else(|e| e.into_inner()) =
            Some(new_bar_with(Some(count), what, Tail::Nothing));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_rounded_and_nothing_is_shown_before_there_is_a_rate() {
        assert_eq!(rate_text(12_345.678).as_deref(), Some("12.3k/s"));
        assert_eq!(rate_text(870.2).as_deref(), Some("870/s"));
        assert_eq!(rate_text(1.5e6).as_deref(), Some("1.5M/s"));
        assert_eq!(rate_text(3.0).as_deref(), Some("3/s"));
        assert_eq!(rate_text(0.0), None);
        assert_eq!(rate_text(f64::NAN), None);
        let eta = Duration::from_secs(75);
        assert_eq!(rate_and_eta(0, Some(10), 0.0, Duration::ZERO), "");
        assert_eq!(rate_and_eta(0, Some(10), 5.0, eta), "");
        assert_eq!(rate_and_eta(4, Some(10), 2.0, eta), " (2/s, ETA 75s)");
        assert_eq!(rate_and_eta(10, Some(10), 2.0, Duration::ZERO), " (2/s)");
        assert_eq!(rate_and_eta(4, None, 2.0, eta), " (2/s)");
    }

    /// The bar over a command's stages shows where it is, never "stages per second".
    #[test]
    fn only_bars_of_work_units_show_a_rate() {
        for total in [Some(6), None] {
            assert!(template(total, Tail::RateEta).contains("{rate_eta}"));
            assert!(!template(total, Tail::Nothing).contains("rate"));
            assert!(template(total, Tail::Nothing).contains("{msg}"));
        }
        let stages = new_bar_with(Some(6), "reconstruct", Tail::Nothing);
        stages.set_position(2);
        stages.set_message("solve");
        assert_eq!(stages.position(), 2);
    }
}
