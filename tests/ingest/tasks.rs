//! The ingest as cluster array tasks (`ingest --task K --tasks N [--scan-tasks |
//! --merge-tasks | --closure-tasks]`, then a finish without `--task`): tasks run in any
//! order and at once give the store of one process, byte for byte; a task killed and run
//! again gives the same bytes; the finish refuses, naming the missing task files, while some
//! task has not run.

use std::path::Path;
use std::process::{Command, Output};

use octosurf::error::{IngestError, StageError};
use octosurf::ingest::{self, Control, IngestParams, IngestPhase, SourceInputs};
use octosurf::io::PointSource;
use octosurf::job::JobDir;

use super::assert_same_store;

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

/// `--task K --tasks N` with the flag of a phase (`--merge-tasks`, `--closure-tasks`).
fn phase_args(k: u64, n: u64, flag: &str) -> Vec<String> {
    let mut args = task_args(k, n, false);
    args.push(flag.to_string());
    args
}

/// Starts every task of one array of `flag`'s phase at once, in the order given, and waits.
fn phase_at_once(job: &Path, order: &[u64], n: u64, flag: &str) {
    at_once(job, order, |k| phase_args(k, n, flag));
}

/// What `octosurf info JOB` prints.
fn info(job: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .arg("info")
        .arg(job)
        .output()
        .expect("runs");
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    said
}

/// The ingest's reason of a library error, whose words name no command-line flag (the
/// command line adds them: `cli/words.rs`).
fn ingest_reason(error: octosurf::Error) -> IngestError {
    let said = error.to_string();
    assert!(!said.contains("--"), "{said}");
    match error {
        octosurf::Error::Stage {
            error: StageError::Ingest(reason),
            ..
        } => reason,
        other => panic!("not an ingest's reason: {other}"),
    }
}

fn ok(out: Output) -> String {
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    said
}

/// Starts the tasks `order` at once, in that order, each with `args(K)`, and waits for them.
fn at_once(job: &Path, order: &[u64], args: impl Fn(u64) -> Vec<String>) {
    let children: Vec<_> = order
        .iter()
        .map(|&k| {
            ingest(job, &args(k))
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("spawn")
        })
        .collect();
    for child in children {
        ok(child.wait_with_output().expect("wait"));
    }
}

/// Starts every task of one scan or spill array at once, in the order given, and waits.
fn array_at_once(job: &Path, order: &[u64], n: u64, scan: bool) {
    at_once(job, order, |k| task_args(k, n, scan));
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

/// The merge and the closure as tasks too: run at once out of order, then each again (as a
/// requeue does), the finish (which then only writes the header) gives one process's store;
/// before, the closure tasks and the finish name the merge part that is missing, and the
/// finish the closure task's record that is missing.
#[test]
fn merge_and_closure_tasks_in_any_order_and_twice_give_the_store_of_one_process() {
    let dir = tempfile::tempdir().expect("tempdir");
    let reference = one_process(dir.path());
    let job = dir.path().join("tasks");
    array_at_once(&job, &[1, 0], 2, true);
    array_at_once(&job, &[2, 0, 1], 3, false);
    // Merge tasks 3, 0 and 2 of 4 at once.
    phase_at_once(&job, &[3, 0, 2], 4, "--merge-tasks");
    let said = info(&job);
    assert!(said.contains("merge tasks: 3 of 4 parts saved"), "{said}");
    for out in [
        ingest(&job, &phase_args(0, 3, "--closure-tasks")).output(),
        ingest(&job, &[]).output(),
    ] {
        let out = out.expect("runs");
        let said = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "refused while a part is missing");
        assert!(
            said.contains("work/tasks/merge-000001-of-000004 (merge task 1 of 4)")
                && !said.contains("merge task 0 of 4")
                && said.contains("--merge-tasks"),
            "{said}"
        );
    }
    let other = ingest(&job, &phase_args(1, 3, "--merge-tasks"))
        .output()
        .expect("runs");
    assert!(
        !other.status.success()
            && String::from_utf8_lossy(&other.stderr).contains("--tasks 4, not 3"),
        "{}",
        String::from_utf8_lossy(&other.stderr)
    );
    ok(ingest(&job, &phase_args(1, 4, "--merge-tasks"))
        .output()
        .expect("runs"));
    // Closure tasks 2 and 0 of 3 at once; the finish names task 1's record.
    phase_at_once(&job, &[2, 0], 3, "--closure-tasks");
    let out = ingest(&job, &[]).output().expect("runs");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && said.contains("work/tasks/closure-000001-of-000003.bin (closure task 1 of 3)")
            && !said.contains("closure task 0 of 3"),
        "{said}"
    );
    // Task 1; then merge task 2 and closure task 0 (the finest level's) again from scratch,
    // as after a kill, and every task once more: the same bytes.
    ok(ingest(&job, &phase_args(1, 3, "--closure-tasks"))
        .output()
        .expect("runs"));
    let partial = job.join("octree.partial");
    let finest = ["level-07.groups", "level-07.rank", "level-07.nodes"];
    let before: Vec<Vec<u8>> = finest
        .iter()
        .map(|f| std::fs::read(partial.join(f)).expect("the finest level is closed"))
        .collect();
    let tasks_dir = job.join("work").join("tasks");
    std::fs::remove_dir_all(tasks_dir.join("merge-000002-of-000004")).expect("rm part");
    std::fs::remove_file(tasks_dir.join("closure-000000-of-000003.bin")).expect("rm record");
    for f in finest {
        std::fs::remove_file(partial.join(f)).expect("rm level");
    }
    phase_at_once(&job, &[2, 3], 4, "--merge-tasks");
    phase_at_once(&job, &[0, 1, 2], 3, "--closure-tasks");
    for (f, was) in finest.iter().zip(&before) {
        assert!(
            was == &std::fs::read(partial.join(f)).expect("level"),
            "{f} rerun"
        );
    }
    let said = ok(ingest(&job, &[]).output().expect("runs"));
    assert!(said.contains("4 merge parts"), "{said}");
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
    // Scan task 1 of 2 is missing: input 1's scan. `info` says so before any finish ran.
    ok(ingest(&job, &task_args(0, 2, true)).output().expect("runs"));
    let early = spill_in_process(&job, 0, 2, None).expect_err("input 1 is not scanned");
    assert_eq!(
        ingest_reason(early),
        IngestError::ScansMissing {
            step: "the spill tasks need every input scanned".into(),
            files: vec!["work/tasks/scan-000001.bin (scan task 1 of 2)".into()],
        }
    );
    let said = info(&job);
    assert!(
        said.contains("scan tasks: 2 of 3 inputs scanned, missing work/tasks/scan-000001.bin (scan task 1 of 2)"),
        "{said}"
    );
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
    let said = info(&job);
    assert!(
        said.contains("scan tasks: 3 of 3 inputs scanned")
            && said.contains("runs saved, missing work/run-000001.bin (spill task 1 of 3)")
            && !said.contains("(spill task 0 of 3)"),
        "{said}"
    );
    // Another number of spill tasks than the pieces were dealt to is refused.
    let other = ingest(&job, &task_args(1, 2, false))
        .output()
        .expect("runs");
    assert!(!other.status.success());
    let said = String::from_utf8_lossy(&other.stderr);
    assert!(
        said.contains("--tasks 3, not 2") && said.contains("--force (without --task)"),
        "{said}"
    );
    let other = spill_in_process(&job, 1, 2, None).expect_err("dealt to 3 tasks");
    assert_eq!(
        ingest_reason(other),
        IngestError::PiecesDealtOtherwise { was: 3, now: 2 }
    );
    ok(ingest(&job, &task_args(1, 3, false))
        .output()
        .expect("runs"));
    ok(ingest(&job, &[]).output().expect("runs"));
    assert!(job.join("octree").is_dir());
}

/// An XYZ cloud of `n` samples of `shape`, positions only (no normals).
fn cloud_without_normals(path: &Path, shape: &str, n: u64) {
    let shape = octosurf::sample::Shape::standard(shape, 1.0).expect("shape");
    let options = octosurf::sample::SampleOptions {
        count: n,
        seed: 3,
        ..Default::default()
    };
    let cloud = octosurf::sample::sample_points(&shape, &options).expect("samples");
    let text: String = cloud
        .positions
        .iter()
        .map(|p| format!("{} {} {}\n", p.x, p.y, p.z))
        .collect();
    std::fs::write(path, text).expect("write");
}

/// Inputs without normals: each scan task estimates its inputs' normals into DIR/normals/
/// (tasks at once), the spill tasks and the finish read them, and the store and the
/// companions are the bytes of one process's ingest (which estimates them itself).
#[test]
fn ingest_tasks_estimate_the_normals_of_inputs_without_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let inputs = [dir.path().join("a.xyz"), dir.path().join("b.xyz")];
    cloud_without_normals(&inputs[0], "sphere", 3000);
    cloud_without_normals(&inputs[1], "torus", 2000);
    let run = |job: &Path, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .arg("ingest")
            .args(&inputs)
            .arg("--job")
            .arg(job)
            .args(["--depth", "6", "--memory", "64M"])
            .args(extra)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let one = dir.path().join("one");
    ok(run(&one, &[]).wait_with_output().expect("wait"));
    let tasks = dir.path().join("tasks");
    let scans: Vec<_> = [1, 0]
        .iter()
        .map(|k| {
            let k = k.to_string();
            run(&tasks, &["--task", &k, "--tasks", "2", "--scan-tasks"])
        })
        .collect();
    for scan in scans {
        ok(scan.wait_with_output().expect("wait"));
    }
    for k in ["0", "1"] {
        ok(run(&tasks, &["--task", k, "--tasks", "2"])
            .wait_with_output()
            .expect("wait"));
    }
    ok(run(&tasks, &[]).wait_with_output().expect("wait"));
    assert_same_store(&one.join("octree"), &tasks.join("octree"));
    let companions = |job: &Path| {
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(job.join("normals"))
            .expect("normals folder")
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().ends_with(".ply"))
            .map(|e| {
                let bytes = std::fs::read(e.path()).expect("companion");
                (e.file_name().to_string_lossy().into_owned(), bytes)
            })
            .collect();
        files.sort();
        files
    };
    let made = companions(&tasks);
    assert_eq!(made.len(), 2, "one companion per input");
    assert!(made == companions(&one), "the companions differ");
}

/// With `--normals keep` an input without normals is refused, saying what to do.
#[test]
fn an_ingest_task_keeping_normals_refuses_an_input_without_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("a.xyz");
    cloud_without_normals(&input, "sphere", 500);
    let out = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .arg("ingest")
        .arg(&input)
        .arg("--job")
        .arg(dir.path().join("job"))
        .args([
            "--task",
            "0",
            "--tasks",
            "1",
            "--scan-tasks",
            "--normals",
            "keep",
        ])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        said.contains("has no normals") && said.contains("--normals auto"),
        "{said}"
    );
}
