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
