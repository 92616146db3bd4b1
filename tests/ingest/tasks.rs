//! The ingest as cluster array tasks (`ingest --task K --tasks N [--scan-tasks]`, then a
//! finish without `--task`): tasks run in any order and at once give the store of one
//! process, byte for byte; a task killed and run again gives the same bytes; the finish
//! refuses, naming the missing task files, while some task has not run.

use std::path::Path;
use std::process::{Command, Output};

use octosurf::ingest::{self, Control, IngestParams, IngestPhase, SourceInputs};
use octosurf::io::PointSource;
use octosurf::job::JobDir;

use super::{assert_same_store, ingest_cli};

/// Three inputs of different sizes, some points invalid.
const INPUTS: [&str; 3] = [
    "synthetic:sphere:40000:bad=97",
    "synthetic:sphere:9000",
    "synthetic:sphere:23000:bad=13",
];

fn ingest(job: &Path, extra: &[String]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octosurf"));
    cmd.arg("ingest")
        .args(INPUTS)
        .arg("--job")
        .arg(job)
        .args(["--depth", "7", "--memory", "2M"])
        .args(extra);
    cmd
}

fn task_args(k: u64, n: u64, scan: bool) -> Vec<String> {
    let mut args = vec![
        "--task".to_string(),
        k.to_string(),
        "--tasks".into(),
        n.to_string(),
    ];
    if scan {
        args.push("--scan-tasks".into());
    }
    args
}

fn ok(out: Output) -> String {
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    said
}

/// Starts every task of one array at once, in the order given, and waits for them all.
fn array_at_once(job: &Path, order: &[u64], n: u64, scan: bool) {
    let children: Vec<_> = order
        .iter()
        .map(|&k| {
            ingest(job, &task_args(k, n, scan))
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("spawn")
        })
        .collect();
    for child in children {
        ok(child.wait_with_output().expect("wait"));
    }
}

/// The store of one process with the default budget (sorted in memory, no run files).
fn one_process(dir: &Path) -> std::path::PathBuf {
    let job = dir.join("one");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octosurf"));
    cmd.arg("ingest")
        .args(INPUTS)
        .arg("--job")
        .arg(&job)
        .args(["--depth", "7", "--quiet"]);
    ok(cmd.output().expect("runs"));
    job.join("octree")
}

#[test]
fn ingest_tasks_run_at_once_in_any_order_give_the_store_of_one_process() {
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = one_process(dir.path());
    let job = dir.path().join("tasks");
    array_at_once(&job, &[2, 0, 1], 3, true);
    array_at_once(&job, &[3, 1, 0, 2], 4, false);
    let pieces = std::fs::read_dir(job.join("work"))
        .expect("work")
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().starts_with("run-"))
        })
        .count();
    assert!(
        pieces > 4,
        "a budget of 2M cuts the inputs in {pieces} pieces"
    );
    let said = ok(ingest(&job, &[]).output().expect("runs"));
    assert!(said.contains("adopted 3 inputs' scans"), "{said}");
    assert_same_store(&reference, &job.join("octree"));
    assert!(
        !job.join("work").exists(),
        "the finish removes the tasks' files"
    );
    // A task of a finished ingest (a requeued one) does nothing and succeeds.
    let again = ok(ingest(&job, &task_args(1, 4, false))
        .output()
        .expect("runs"));
    assert!(again.contains("nothing to do"), "{again}");
    assert_same_store(&reference, &job.join("octree"));
}

#[test]
fn the_same_tasks_one_after_the_other_give_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = one_process(dir.path());
    let job = dir.path().join("tasks");
    for k in [1, 0] {
        ok(ingest(&job, &task_args(k, 2, true)).output().expect("runs"));
    }
    for k in [0, 1] {
        ok(ingest(&job, &task_args(k, 2, false))
            .output()
            .expect("runs"));
    }
    ok(ingest(&job, &[]).output().expect("runs"));
    assert_same_store(&reference, &job.join("octree"));
}

/// Runs spill task `k` of `n` in this process, stopping as if killed after `stop` units.
fn spill_in_process(job: &Path, k: u64, n: u64, stop: Option<u64>) -> octosurf::Result<()> {
    let inputs = SourceInputs::new(
        INPUTS.iter().map(|s| s.to_string()).collect(),
        |i| -> octosurf::Result<Box<dyn PointSource>> {
            Ok(Box::new(ingest::SyntheticSphere::parse(INPUTS[i])?))
        },
    );
    let params = IngestParams {
        depth: 7,
        memory: 2 << 20,
        ..IngestParams::default()
    };
    let control = Control {
        stop_after_units: stop,
        ..Control::default()
    };
    let lock = JobDir::new(job).lock_shared()?;
    ingest::ingest_task(
        &lock,
        job,
        &inputs,
        &params,
        &control,
        IngestPhase::Spill,
        (k, n),
    )
    .map(|_| ())
}

#[test]
fn a_spill_task_killed_then_run_again_gives_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = one_process(dir.path());
    let job = dir.path().join("tasks");
    ok(ingest(&job, &task_args(0, 1, true)).output().expect("runs"));
    // Task 0 of 2 stops after its first piece; a dead process left half a run behind.
    let stopped = spill_in_process(&job, 0, 2, Some(1)).expect_err("stops as asked");
    assert!(
        stopped.to_string().contains("stopped after 1 units"),
        "{stopped}"
    );
    let work = job.join("work");
    let dead_temporary = work.join(".run-000002.bin.tmp-4294967294");
    std::fs::write(&dead_temporary, b"half a run").expect("write");
    // Task 1 is killed at once by the scheduler (SIGKILL) while it works.
    let mut child = ingest(&job, &task_args(1, 2, false))
        .spawn()
        .expect("spawn");
    std::thread::sleep(std::time::Duration::from_millis(30));
    let _ = child.kill();
    let _ = child.wait();
    // The finish refuses until the reruns are done.
    let refused = ingest(&job, &[]).output().expect("runs");
    assert!(
        !refused.status.success(),
        "the finish waits for the spill tasks"
    );
    // The reruns, as Slurm's requeue does them.
    spill_in_process(&job, 0, 2, None).expect("task 0 again");
    ok(ingest(&job, &task_args(1, 2, false))
        .output()
        .expect("runs"));
    assert!(
        !dead_temporary.exists(),
        "a task removes a dead process's temporaries"
    );
    ok(ingest(&job, &[]).output().expect("runs"));
    assert_same_store(&reference, &job.join("octree"));
}

#[test]
fn the_finish_refuses_naming_the_missing_task_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("tasks");
    // A spill task before the scans: names the scan files it needs.
    let early = ingest(&job, &task_args(0, 2, false))
        .output()
        .expect("runs");
    assert!(!early.status.success());
    let said = String::from_utf8_lossy(&early.stderr);
    assert!(
        said.contains("work/tasks/scan-000000.bin") && said.contains("--scan-tasks"),
        "{said}"
    );
    // Scan task 1 of 2 is missing: input 1's scan.
    ok(ingest(&job, &task_args(0, 2, true)).output().expect("runs"));
    let out = ingest(&job, &[]).output().expect("runs");
    assert!(!out.status.success(), "the finish refuses");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        said.contains("work/tasks/scan-000001.bin (scan task 1 of 2)")
            && !said.contains("scan-000000")
            && !said.contains("scan-000002"),
        "{said}"
    );
    // Spill task 1 of 3 is missing: its runs are named, not the others'.
    ok(ingest(&job, &task_args(1, 2, true)).output().expect("runs"));
    for k in [0, 2] {
        ok(ingest(&job, &task_args(k, 3, false))
            .output()
            .expect("runs"));
    }
    let out = ingest(&job, &[]).output().expect("runs");
    assert!(!out.status.success(), "the finish refuses");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        said.contains("run-000001.bin (spill task 1 of 3)") && !said.contains("task 0 of 3"),
        "{said}"
    );
    // Another number of spill tasks than the pieces were dealt to is refused.
    let other = ingest(&job, &task_args(1, 2, false))
        .output()
        .expect("runs");
    assert!(!other.status.success());
    assert!(
        String::from_utf8_lossy(&other.stderr).contains("--tasks 3, not 2"),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    ok(ingest(&job, &task_args(1, 3, false))
        .output()
        .expect("runs"));
    ok(ingest(&job, &[]).output().expect("runs"));
    assert!(job.join("octree").is_dir());
}

#[test]
fn an_ingest_task_refuses_to_estimate_normals() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let out = ingest_cli(
        &job,
        &["--task", "0", "--tasks", "2", "--normals", "estimate"],
    )
    .output()
    .expect("runs");
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("octosurf normals"), "{said}");
}
