//! The binary's logger for the library's messages (the `log` facade): each line on stderr as
//! `octosurf: MESSAGE`, printed above the progress bars so that it does not tear them.
//! Warnings and notes (info) as the verbs' own lines, unless `--quiet` (then errors only);
//! details (debug) only while bars are drawn (a terminal, not `--quiet`).

use log::{Level, LevelFilter, Log, Metadata, Record};

struct Logger {
    level: LevelFilter,
}

impl Log for Logger {
    fn enabled(&self, metadata: &Metadata<'_>) -> bool {
        metadata.level() <= self.level && metadata.target().starts_with("octosurf")
    }

    fn log(&self, record: &Record<'_>) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let line = match record.level() {
            Level::Error => format!("octosurf: error: {}", record.args()),
            _ => format!("octosurf: {}", record.args()),
        };
        super::bars::print_line(&line);
    }

    fn flush(&self) {}
}

/// Installs the logger (once; a second call keeps the first).
pub fn install() {
    let level = if super::bars::quiet() {
        LevelFilter::Error
    } else if super::bars::enabled() {
        LevelFilter::Debug
    } else {
        LevelFilter::Info
    };
    if log::set_boxed_logger(Box::new(Logger { level })).is_ok() {
        log::set_max_level(level);
    }
}
