//! A job directory and the processes around it: the lock every stage takes (shared by the
//! tasks of an array job, exclusive for the rest), temporaries that killed processes left,
//! and a `reconstruct` without `--job` that is interrupted or fails late.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use octosurf::job::JobDir;

use crate::common::{octosurf, octosurf_ok};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_octosurf"))
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A sphere cloud ingested and solved at depth 5 in `dir/job`; returns the cloud and job.
fn solved_job(dir: &Path) -> (PathBuf, PathBuf) {
    let cloud = dir.join("sphere.ply");
    let job = dir.join("job");
    let (c, j) = (cloud.to_str().unwrap(), job.to_str().unwrap());
    octosurf_ok(&["sample", "sphere", "-n", "4000", "-o", c]);
    octosurf_ok(&["-q", "ingest", c, "--job", j, "--depth", "5"]);
    octosurf_ok(&["-q", "solve", "--job", j]);
    (cloud, job)
}

#[test]
fn every_stage_takes_the_job_lock_and_tasks_share_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cloud, job) = solved_job(dir.path());
    let out = dir.path().join("out.ply");
    let (c, j, o) = (
        cloud.to_str().unwrap(),
        job.to_str().unwrap(),
        out.to_str().unwrap(),
    );
    let task = ["extract", "--job", j, "--task", "0", "--tasks", "2"];
    let cases: [(bool, &[&str], bool); 8] = [
        (true, &task, false),
        (true, &["extract", "--job", j, "-o", o], false),
        (true, &["solve", "--job", j], false),
        (
            true,
            &["reconstruct", c, "--job", j, "-o", o, "--depth", "5"],
            false,
        ),
        (true, &["ingest", c, "--job", j, "--depth", "5"], false),
        (false, &task, true),
        (false, &["extract", "--job", j, "-o", o], false),
        (
            false,
            &["reconstruct", c, "--job", j, "-o", o, "--depth", "5"],
            false,
        ),
    ];
    for (exclusive, args, succeeds) in cases {
        let held = if exclusive {
            JobDir::new(&job).lock()
        } else {
            JobDir::new(&job).lock_shared()
        }
        .expect("the test takes the lock");
        let run = octosurf(args);
        drop(held);
        let said = text(&run.stderr);
        assert_eq!(
            run.status.success(),
            succeeds,
            "held exclusive: {exclusive}, {args:?}: {said}"
        );
        if !succeeds {
            assert!(said.contains("in use by process"), "{args:?}: {said}");
        }
    }
    assert!(!out.exists(), "a refused run wrote its output");
}

#[test]
fn tasks_run_at_once_and_the_assembly_gives_the_bytes_of_one_extraction() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, job) = solved_job(dir.path());
    let j = job.to_str().unwrap();
    let whole = dir.path().join("whole.ply");
    let joined = dir.path().join("joined.ply");
    let trim = ["--min-component", "0.5"];
    octosurf_ok(
        &[
            &["-q", "extract", "--job", j, "-o", whole.to_str().unwrap()][..],
            &trim,
        ]
        .concat(),
    );
    std::fs::remove_dir_all(job.join("extract")).expect("start the extraction over");
    for component_tasks in [false, true] {
        let mut running = Vec::new();
        for k in ["0", "1", "2"] {
            let mut args = vec!["-q", "extract", "--job", j, "--task", k, "--tasks", "3"];
            args.extend(trim);
            if component_tasks {
                args.push("--component-tasks");
            }
            running.push(
                bin()
                    .args(&args)
                    .stderr(Stdio::piped())
                    .spawn()
                    .expect("spawn"),
            );
        }
        for child in running {
            let out = child.wait_with_output().expect("task");
            assert!(out.status.success(), "{}", text(&out.stderr));
        }
    }
    octosurf_ok(
        &[
            &["-q", "extract", "--job", j, "-o", joined.to_str().unwrap()][..],
            &trim,
        ]
        .concat(),
    );
    assert_eq!(
        std::fs::read(&whole).expect("whole"),
        std::fs::read(&joined).expect("joined")
    );
}

#[test]
fn a_rerun_removes_the_temporaries_of_dead_processes_and_keeps_live_ones() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (_, job) = solved_job(dir.path());
    let out = dir.path().join("mesh.ply");
    let j = job.to_str().unwrap();
    octosurf_ok(&["-q", "extract", "--job", j, "-o", out.to_str().unwrap()]);
    // pid_max is at most 2^22 on Linux: these processes do not exist.
    let dead = [
        job.join("extract/.chunk-0000000.part.tmp-4294967290"),
        job.join("solve/.state.bin.tmp-4294967291"),
        job.join(".manifest.bin.tmp-4294967292"),
        dir.path().join(".mesh.ply.tmp-4294967293"),
    ];
    let live = job.join(format!(
        "extract/.chunk-0000001.part.tmp-{}",
        std::process::id()
    ));
    for path in dead.iter().chain([&live]) {
        std::fs::write(path, vec![0u8; 4096]).expect("temporary");
    }
    octosurf_ok(&["-q", "extract", "--job", j, "-o", out.to_str().unwrap()]);
    for path in &dead {
        assert!(!path.exists(), "{} is left", path.display());
    }
    assert!(live.exists(), "a live process's temporary was removed");
}

/// Waits until `dir` holds a temporary job with its lock taken; returns the job.
fn wait_for_temporary_job(dir: &Path) -> PathBuf {
    let start = Instant::now();
    loop {
        let found = std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path().join("job"))
            .find(|job| job.join("lock").exists());
        if let Some(job) = found {
            return job;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no temporary job appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn an_interrupted_reconstruct_without_job_keeps_it_and_says_how_to_resume() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (signal, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let temp = dir.path().join(format!("tmp-{signal}"));
        std::fs::create_dir(&temp).expect("tmp");
        // Reading a FIFO nobody writes blocks: the run is surely under way when signalled.
        let fifo = dir.path().join(format!("scan-{signal}.ply"));
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).expect("path");
        // SAFETY: `name` is a NUL-terminated path that outlives the call.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        let out = dir.path().join("mesh.ply");
        let child = bin()
            .args([
                "reconstruct",
                fifo.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ])
            .env("TMPDIR", &temp)
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        let job = wait_for_temporary_job(&temp);
        std::thread::sleep(Duration::from_millis(300));
        // SAFETY: signals the child this test spawned and still waits for.
        assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
        let run = child.wait_with_output().expect("wait");
        let said = text(&run.stderr);
        assert_eq!(run.status.code(), Some(code), "{said}");
        assert!(job.is_dir(), "the temporary job was removed");
        let resume = format!("--job {}", job.display());
        assert!(
            said.contains("is kept: resume with") && said.contains(&resume),
            "{said}"
        );
        assert!(said.contains(&format!("rm -r {}", job.display())), "{said}");
    }
}

#[test]
fn a_late_failure_keeps_the_temporary_job_and_the_printed_command_resumes_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let temp = dir.path().join("tmp");
    std::fs::create_dir(&temp).expect("tmp");
    let cloud = dir.path().join("sphere.ply");
    octosurf_ok(&[
        "sample",
        "sphere",
        "-n",
        "4000",
        "-o",
        cloud.to_str().unwrap(),
    ]);
    let out = dir.path().join("mesh.ply");
    let (c, o) = (cloud.to_str().unwrap(), out.to_str().unwrap());
    // The cloud has no colours: the extraction refuses --colors, after the ingest and solve.
    let run = bin()
        .args(["reconstruct", c, "-o", o, "--depth", "5", "--colors"])
        .env("TMPDIR", &temp)
        .output()
        .expect("runs");
    let said = text(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{said}");
    let job = wait_for_kept_job(&temp);
    let printed = said
        .lines()
        .skip_while(|l| !l.contains("is kept: resume with"))
        .nth(1)
        .expect("the resume command")
        .trim()
        .to_string();
    assert!(
        printed.ends_with(&format!("--job {}", job.display())),
        "{said}"
    );
    // The same command without the option at fault continues the kept job.
    let args: Vec<&str> = printed
        .split(' ')
        .skip(1)
        .filter(|a| *a != "--colors")
        .collect();
    octosurf_ok(&args);
    assert!(out.exists());
    std::fs::remove_dir_all(&job).expect("remove the kept job");
}

fn wait_for_kept_job(dir: &Path) -> PathBuf {
    std::fs::read_dir(dir)
        .expect("tmp")
        .flatten()
        .map(|e| e.path().join("job"))
        .find(|job| job.join("manifest.bin").exists())
        .expect("a kept job")
}
