//! A store ingest left unflushed (`--sync later`, the default, or `never`): the solve flushes
//! it; after a simulated restart of the machine (a marker naming another boot of this host)
//! an intact store is checked against its checksums and kept, a damaged one is refused by
//! every stage and rebuilt by ingest with the same bytes, and unfinished work is started
//! over; `--sync now` leaves nothing to flush. A store of an older format is refused and
//! rebuilt the same way.

use std::path::{Path, PathBuf};

use octosurf::ingest::{self, Control, IngestParams, Outcome};
use octosurf::octree::flush::{self, FlushState};

use super::{assert_same_store, ingest_cli, often, small_params, spheres, store_bytes};
use crate::common::octosurf;

/// Rewrites the marker in `dir` as if written in an earlier boot of this host; false (the
/// test then skips) when this system has no boot id.
fn pretend_written_before_a_restart(dir: &Path) -> bool {
    let Some((_, host)) = flush::boot_identity() else {
        eprintln!("skipping: no boot id on this system");
        return false;
    };
    let marker = dir.join(flush::MARKER);
    assert!(marker.is_file(), "{} holds no marker", dir.display());
    let text = format!(
        "octosurf unflushed store\nboot 00000000-0000-0000-0000-000000000000\nhost {host}\nflush later\n"
    );
    std::fs::write(&marker, text).expect("write marker");
    true
}

/// A job ingested with the defaults whose store then looks written before a restart: its
/// folder (kept alive by the first), the job, the store and the store's bytes; `None` (the
/// test then skips) without a boot id.
fn ingested_then_restarted() -> Option<(tempfile::TempDir, PathBuf, PathBuf, StoreBytes)> {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    run_ok(&mut ingest_cli(&job, &[]));
    let store = job.join("octree");
    let before = store_bytes(&store);
    pretend_written_before_a_restart(&store).then_some((dir, job, store, before))
}

/// What `store_bytes` returns.
type StoreBytes = Vec<(String, Vec<u8>)>;

/// Solves the job, which must succeed.
fn solve_ok(job: &Path) {
    let out = solve(job);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn run_ok(cmd: &mut std::process::Command) -> String {
    let out = cmd.output().expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    stderr
}

fn info_json(job: &Path) -> serde_json::Value {
    let out = octosurf(&["info", job.to_str().expect("utf-8"), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

fn solve(job: &Path) -> std::process::Output {
    octosurf(&["solve", "--job", job.to_str().expect("utf-8"), "--quiet"])
}

#[test]
fn the_solve_flushes_a_store_ingest_left_unflushed() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    run_ok(&mut ingest_cli(&job, &[]));
    let store = job.join("octree");
    if flush::boot_identity().is_none() {
        eprintln!("skipping: no boot id on this system");
        return;
    }
    assert_eq!(
        flush::state(&store),
        FlushState::Pending { flush_wanted: true }
    );
    assert_eq!(
        info_json(&job)["store_flush"],
        "pending (the solve flushes it)"
    );
    solve_ok(&job);
    assert_eq!(flush::state(&store), FlushState::Flushed);
    assert_eq!(info_json(&job)["store_flush"], "flushed");
}

#[test]
fn sync_now_leaves_nothing_to_flush_and_the_same_store() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (later, now) = (dir.path().join("later"), dir.path().join("now"));
    run_ok(&mut ingest_cli(&later, &[]));
    run_ok(&mut ingest_cli(&now, &["--sync", "now"]));
    assert_eq!(flush::state(&now.join("octree")), FlushState::Flushed);
    assert_same_store(&later.join("octree"), &now.join("octree"));
    // On a finished job, --sync now flushes what an earlier run left for later.
    if flush::boot_identity().is_some() {
        assert_ne!(flush::state(&later.join("octree")), FlushState::Flushed);
        let stderr = run_ok(&mut ingest_cli(&later, &["--sync", "now"]));
        assert!(stderr.contains("nothing to do"), "{stderr}");
        assert_eq!(flush::state(&later.join("octree")), FlushState::Flushed);
    }
    let out = octosurf(&[
        "ingest",
        "synthetic:sphere:10",
        "--job",
        "x",
        "--sync",
        "soon",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("now, later or never"));
}

#[test]
fn an_intact_store_unflushed_before_a_restart_is_checked_and_kept() {
    let Some((_dir, job, store, before)) = ingested_then_restarted() else {
        return;
    };
    // A clean shutdown loses nothing: the files match their checksums and are used.
    solve_ok(&job);
    assert_eq!(flush::state(&store), FlushState::Flushed);
    assert_eq!(store_bytes(&store), before);
}

#[test]
fn a_store_damaged_before_a_restart_is_refused_then_rebuilt_with_the_same_bytes() {
    let Some((_dir, job, store, before)) = ingested_then_restarted() else {
        return;
    };
    // Pages lost in a crash read back as zeros.
    let positions = store.join("points.pos");
    let mut bytes = std::fs::read(&positions).expect("read");
    bytes[4096..8192].fill(0);
    std::fs::write(&positions, bytes).expect("write");
    let out = solve(&job);
    assert!(!out.status.success(), "a stale store must be refused");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("restarted")
            && stderr.contains("points.pos")
            && stderr.contains("octree")
            && stderr.contains("ingest"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let info = info_json(&job);
    assert_eq!(info["store_flush"], "lost in a restart");
    assert!(info["stages"]["ingest"]
        .as_str()
        .expect("state")
        .starts_with("lost in a restart"));
    let stderr = run_ok(&mut ingest_cli(&job, &[]));
    assert!(stderr.contains("started the ingest over"), "{stderr}");
    assert_eq!(store_bytes(&store), before);
    solve_ok(&job);
}

/// An uninterrupted ingest of two spheres beside the same ingest stopped after four units.
struct CutIngest {
    _dir: tempfile::TempDir,
    whole: PathBuf,
    cut: PathBuf,
    params: IngestParams,
}

/// The spheres of [`CutIngest`].
const CUT_SPHERES: [u64; 2] = [20_000, 7_000];

impl CutIngest {
    fn new() -> CutIngest {
        let dir = tempfile::tempdir().expect("tempdir");
        let (whole, cut) = (dir.path().join("whole"), dir.path().join("cut"));
        let params = small_params(6);
        let inputs = spheres(&CUT_SPHERES);
        ingest::ingest(&whole, &inputs, &params, &often()).expect("whole run");
        let stopped = Control {
            stop_after_units: Some(4),
            ..often()
        };
        assert!(ingest::ingest(&cut, &inputs, &params, &stopped).is_err());
        CutIngest {
            _dir: dir,
            whole,
            cut,
            params,
        }
    }

    /// Reruns the cut ingest: it must start over, saying why (`because`), and give the
    /// uninterrupted run's store.
    fn finishes_started_over(&self, because: &str) {
        let inputs = spheres(&CUT_SPHERES);
        match ingest::ingest(&self.cut, &inputs, &self.params, &often()).expect("rerun") {
            Outcome::Built(report) => {
                let why = report.rebuilt_after_restart.expect("says it started over");
                assert!(why.contains(because), "{why}");
            }
            Outcome::AlreadyDone => panic!("the cut job was not finished"),
        }
        assert_same_store(&self.whole.join("octree"), &self.cut.join("octree"));
    }
}

#[test]
fn unfinished_work_from_before_a_restart_is_started_over() {
    let cut = CutIngest::new();
    if !pretend_written_before_a_restart(&cut.cut.join("work")) {
        return;
    }
    cut.finishes_started_over("restarted");
}

#[test]
fn a_finished_job_whose_store_is_missing_is_rebuilt() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (whole, gone) = (dir.path().join("whole"), dir.path().join("gone"));
    let params = small_params(6);
    let inputs = spheres(&[9_000]);
    ingest::ingest(&whole, &inputs, &params, &often()).expect("whole run");
    ingest::ingest(&gone, &inputs, &params, &often()).expect("second job");
    std::fs::remove_dir_all(gone.join("octree")).expect("remove the store");
    match ingest::ingest(&gone, &inputs, &params, &often()).expect("rerun") {
        Outcome::Built(report) => {
            assert!(report
                .rebuilt_after_restart
                .expect("why")
                .contains("missing"));
        }
        Outcome::AlreadyDone => panic!("a missing store is not done"),
    }
    assert_same_store(&whole.join("octree"), &gone.join("octree"));
    assert_eq!(
        ingest::ingest(&gone, &inputs, &params, &often()).expect("third run"),
        Outcome::AlreadyDone
    );
}

#[test]
fn a_finished_job_whose_store_is_of_an_older_format_is_refused_then_rebuilt() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (whole, old) = (dir.path().join("whole"), dir.path().join("old"));
    let params = small_params(6);
    let inputs = spheres(&[9_000]);
    ingest::ingest(&whole, &inputs, &params, &often()).expect("whole run");
    ingest::ingest(&old, &inputs, &params, &often()).expect("second job");
    // The magic's 8 bytes, then the format version as a one-byte varint.
    let header = old.join("octree").join("header.bin");
    let mut bytes = std::fs::read(&header).expect("read");
    bytes[8] -= 1;
    std::fs::write(&header, bytes).expect("write");
    let out = solve(&old);
    assert!(!out.status.success(), "an older store must be refused");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("header.bin")
            && stderr.contains("format version")
            && stderr.contains("ingest"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let info = info_json(&old);
    let state = info["stages"]["ingest"].as_str().expect("state");
    assert!(state.starts_with("done by an older build"), "{state}");
    match ingest::ingest(&old, &inputs, &params, &often()).expect("rerun") {
        Outcome::Built(report) => {
            let why = report.rebuilt_after_restart.expect("says it started over");
            assert!(why.contains("format version"), "{why}");
        }
        Outcome::AlreadyDone => panic!("a store of an older format is not done"),
    }
    assert_same_store(&whole.join("octree"), &old.join("octree"));
    solve_ok(&old);
}

#[test]
fn unfinished_work_of_another_store_format_is_started_over() {
    let cut = CutIngest::new();
    // What a build of an older format leaves: work without a note of the format.
    let note = cut.cut.join("work").join("store-format");
    assert!(note.is_file(), "the work names its store format");
    std::fs::remove_file(&note).expect("remove");
    cut.finishes_started_over("store format");
}
