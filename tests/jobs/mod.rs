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
        // Removing the temporary job's own folder leaves nothing behind.
        let folder = job.parent().expect("the temporary folder");
        assert!(
            said.contains(&format!("rm -r {}`", folder.display())),
            "{said}"
        );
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

/// The files under `dir` (recursively) named as temporaries (`.NAME.tmp-PID`).
fn temporaries_under(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return found;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().contains(".tmp-") {
            found.push(path.clone());
        }
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            found.extend(temporaries_under(&path));
        }
    }
    found
}

/// Runs `args`, and once it is writing a temporary of its own under `watch` (or after
/// `patience` without one) sends it `signal`; returns what it said, its exit code and
/// whether a temporary of its own was live when the signal went.
fn interrupted(
    args: &[&str],
    watch: &Path,
    signal: i32,
    patience: Duration,
) -> (String, Option<i32>, bool) {
    let mut child = bin()
        .args(args)
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let own = format!(".tmp-{}", child.id());
    let start = Instant::now();
    let seen = loop {
        // `.NAME.tmp-PID@HOST` (`.NAME.tmp-PID` on a host without a name).
        let live = temporaries_under(watch).iter().any(|t| {
            let name = t.to_string_lossy();
            name.ends_with(&own) || name.contains(&format!("{own}@"))
        });
        if live || start.elapsed() > patience {
            break live;
        }
        assert!(
            child.try_wait().expect("wait").is_none(),
            "{args:?} ended before it was signalled"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    // SAFETY: signals the child this test spawned and still waits for.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
    let run = child.wait_with_output().expect("wait");
    (text(&run.stderr), run.status.code(), seen)
}

/// The command a stopped run printed to resume it (the line after "resume with").
fn printed_resume_command(said: &str) -> Vec<String> {
    said.lines()
        .skip_while(|l| !l.contains("is kept: resume with"))
        .nth(1)
        .unwrap_or_else(|| panic!("no resume command in: {said}"))
        .split_whitespace()
        .skip(1) // "octosurf"
        .map(str::to_string)
        .collect()
}

/// SIGINT or SIGTERM during `ingest`, `solve` and `extract` of a job: each stops with 128 +
/// the signal, removes the files it was writing (none of its temporaries is left, in the job
/// or beside the output), keeps the job and prints the command that resumes it; running
/// that command finishes the stage, and the mesh is the bytes of an uninterrupted run.
#[test]
fn interrupted_stages_leave_no_partial_file_and_the_printed_command_resumes_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = "synthetic:sphere:150000";
    let stages = |job: &Path, out: &Path| -> [Vec<String>; 3] {
        let (j, o) = (job.to_str().unwrap(), out.to_str().unwrap());
        let words = |w: &[&str]| w.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        [
            words(&[
                "ingest", cloud, "--job", j, "--depth", "7", "--memory", "2M",
            ]),
            words(&["solve", "--job", j]),
            words(&["extract", "--job", j, "-o", o]),
        ]
    };
    let whole = dir.path().join("whole");
    let reference = dir.path().join("whole.ply");
    for args in stages(&whole, &reference) {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        octosurf_ok(&[&["-q"], &args[..]].concat());
    }
    let job = dir.path().join("job");
    let out_dir = dir.path().join("out");
    std::fs::create_dir(&out_dir).expect("out");
    let out = out_dir.join("mesh.ply");
    let signals = [
        (libc::SIGINT, 130),
        (libc::SIGTERM, 143),
        (libc::SIGINT, 130),
    ];
    let mut live_when_signalled = 0;
    for (args, (signal, code)) in stages(&job, &out).iter().zip(signals) {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let (said, exit, seen) = interrupted(&args, dir.path(), signal, Duration::from_secs(2));
        assert_eq!(exit, Some(code), "{args:?}: {said}");
        live_when_signalled += usize::from(seen);
        let left = temporaries_under(dir.path());
        assert!(left.is_empty(), "{args:?} left {left:?}: {said}");
        assert!(!out.exists(), "{args:?} wrote the output");
        let resume = printed_resume_command(&said);
        assert_eq!(resume, args, "{said}");
        let resume: Vec<&str> = resume.iter().map(String::as_str).collect();
        octosurf_ok(&[&["-q"], &resume[..]].concat());
    }
    assert!(
        live_when_signalled >= 2,
        "only {live_when_signalled} of the 3 signals landed while a file was being written"
    );
    assert!(
        std::fs::read(&out).expect("mesh") == std::fs::read(&reference).expect("reference"),
        "the interrupted and resumed stages made other bytes than an uninterrupted run"
    );
}

/// A verb outside the pipeline (`convert`) signalled while it writes its output removes the
/// unfinished file and says so: no output, no temporary, exit 128 + the signal. The input
/// is a FIFO (XYZ, read as a stream) whose writer sends half a cloud and waits, so the
/// output is surely being written when signalled.
#[test]
fn an_interrupted_convert_removes_its_unfinished_output() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (signal, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let fifo = dir.path().join(format!("half-{signal}.xyz"));
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).expect("path");
        // SAFETY: `name` is a NUL-terminated path that outlives the call.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        let out = dir.path().join(format!("out-{signal}.ply"));
        let feeder = {
            let fifo = fifo.clone();
            std::thread::spawn(move || {
                use std::io::Write;
                let mut w = std::fs::OpenOptions::new()
                    .write(true)
                    .open(&fifo)
                    .expect("fifo");
                for i in 0..500 {
                    writeln!(w, "{i} 0 0").expect("vertex");
                }
                w.flush().expect("flush");
                // Held open, the other half never comes: the reader waits for it.
                std::thread::sleep(Duration::from_secs(30));
            })
        };
        let args = ["convert", fifo.to_str().unwrap(), out.to_str().unwrap()];
        let (said, exit, seen) = interrupted(&args, dir.path(), signal, Duration::from_secs(20));
        assert!(seen, "the output's temporary never appeared: {said}");
        assert_eq!(exit, Some(code), "{said}");
        assert!(said.contains("unfinished file removed"), "{said}");
        assert!(
            !out.exists(),
            "an interrupted convert wrote {}",
            out.display()
        );
        let left = temporaries_under(dir.path());
        assert!(left.is_empty(), "left {left:?}");
        drop(feeder);
    }
}
