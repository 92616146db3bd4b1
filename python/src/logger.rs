//! The library's messages (the `log` facade) to Python's `logging`, under the logger named
//! `octosurf`: warnings and notes (info) by default; Python's own configuration decides
//! what is shown. Installed once, when the module is imported, unless the process already
//! has a `log` logger.

use log::{Level, LevelFilter, Log, Metadata, Record};
use pyo3::prelude::*;

struct PythonLogger;

/// Python's `logging` level for a `log` level.
fn python_level(level: Level) -> u32 {
    match level {
        Level::Error => 40,
        Level::Warn => 30,
        Level::Info => 20,
        Level::Debug | Level::Trace => 10,
    }
}

impl Log for PythonLogger {
    fn enabled(&self, metadata: &Metadata<'_>) -> bool {
        metadata.target().starts_with("octosurf")
    }

    fn log(&self, record: &Record<'_>) {
        if !self.enabled(record.metadata()) {
            return;
        }
        let message = record.args().to_string();
        let level = python_level(record.level());
        Python::attach(|py| {
            let logged = py
                .import("logging")
                .and_then(|logging| logging.call_method1("getLogger", ("octosurf",)))
                .and_then(|logger| logger.call_method1("log", (level, message)));
            // A message that cannot be logged is not worth an exception in the caller's work.
            if let Err(error) = logged {
                error.write_unraisable(py, None);
            }
        });
    }

    fn flush(&self) {}
}

/// Makes the library's messages go to Python's `logging`.
pub fn install() {
    if log::set_boxed_logger(Box::new(PythonLogger)).is_ok() {
        log::set_max_level(LevelFilter::Info);
    }
}
