//! The solve as slab tasks (`octosurf solve --task K --tasks N`, `poisson::slab`): tasks in
//! any order, run again or on another thread count give the same bytes, the finish step
//! names the tasks it lacks, the assembled mesh is watertight and within the stated
//! agreement of the one-process mesh, and one slab task is the plain solve.

use std::path::{Path, PathBuf};

use octosurf::poisson::DEFAULT_SLAB_HALO as DEFAULT_HALO;
use octosurf::Job;

use crate::common::octosurf;

/// A torus cloud of `n` points with exact normals, as a binary PLY of floats.
fn torus_cloud(dir: &Path, n: u64) -> PathBuf {
    let shape = octosurf::sample::Shape::standard("torus", 1.0).expect("torus");
    let options = octosurf::sample::SampleOptions {
        count: n,
        seed: 11,
        ..Default::default()
    };
    let cloud = octosurf::sample::sample_points(&shape, &options).expect("samples");
    let path = dir.join("torus.ply");
    let schema = octosurf::core::PointSchema {
        normal_type: Some(octosurf::core::ScalarType::F32),
        ..octosurf::core::PointSchema::default()
    };
    let mut sink = octosurf::io::create_sink(&path, &schema, &Default::default()).expect("sink");
    sink.write_vertices(&cloud).expect("write");
    sink.finish().expect("finish");
    path
}

const DEPTH: u8 = 7;

/// A job at `dir` with the cloud ingested at `DEPTH`.
fn ingested(dir: &Path, cloud: &Path) -> Job {
    let job = Job::create(dir).expect("job").with_memory(256 << 20);
    let params = octosurf::Params::default();
    job.ingest(
        std::slice::from_ref(&cloud.to_path_buf()),
        DEPTH,
        &params.confidence,
    )
    .expect("ingest");
    job
}

/// The bytes of slab task files `0..tasks` of `job`.
fn slab_bytes(job: &Job, tasks: u32) -> Vec<Vec<u8>> {
    (0..tasks)
        .map(|k| std::fs::read(job.dir().solve_slab(k, tasks)).expect("slab file"))
        .collect()
}

/// Mean |distance| of the mesh's vertices to the unit torus; the mesh must be watertight.
fn torus_error(job: &Job) -> f64 {
    let (mesh, _) = job
        .extract_mesh(&octosurf::Params::default().extract)
        .expect("extract");
    let check = octosurf::mesh::check(&mesh);
    assert!(check.watertight && check.genus == Some(1), "{check:?}");
    let shape = octosurf::sample::Shape::standard("torus", 1.0).expect("torus");
    let positions = &mesh.vertices.positions;
    positions
        .iter()
        .map(|p| shape.signed_distance(*p).abs())
        .sum::<f64>()
        / positions.len() as f64
}

/// Four slab tasks in shuffled order, then all again in order on one thread: the same
/// bytes; the finish step first names the task still missing, then assembles a watertight
/// torus within 1.02 × the one-process mesh's error.
#[test]
fn slab_tasks_are_deterministic_and_assemble_a_mesh_within_the_agreement() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 30_000);
    let params = octosurf::Params::default().solver;
    let plain = ingested(&dir.path().join("plain"), &cloud);
    plain.solve(&params).expect("plain solve");
    let plain_error = torus_error(&plain);

    let slabs = ingested(&dir.path().join("slabs"), &cloud);
    for k in [2, 0, 1] {
        slabs
            .solve_task(&params, k, 4, DEFAULT_HALO)
            .expect("slab task");
    }
    let refused = slabs.solve(&params).expect_err("a slab task is missing");
    let message = refused.to_string();
    assert!(
        message.contains("slab-3-of-4.bin") && !message.contains("slab-1-of-4.bin"),
        "{message}"
    );
    assert!(
        !message.contains("--")
            && matches!(
                refused,
                octosurf::Error::Stage {
                    error: octosurf::error::StageError::Solve(
                        octosurf::error::SolveError::SlabsMissing { tasks: 4, .. }
                    ),
                    ..
                }
            ),
        "the library's reason, without flags: {message}"
    );
    let job_arg = slabs.path().to_str().expect("utf-8");
    let out = octosurf(&["-q", "solve", "--job", job_arg]);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && said.contains("`octosurf solve --job ")
            && said.contains(" --task K --tasks 4` for them"),
        "the command line says what to run: {said}"
    );
    let solve_stage = slabs
        .status()
        .stage(octosurf::pipeline::Stage::Solve)
        .map(|s| s.state);
    assert_eq!(
        solve_stage,
        Some(octosurf::pipeline::StageState::InProgress)
    );
    let out = octosurf(&[
        "-q",
        "solve",
        "--job",
        slabs.path().to_str().expect("utf-8"),
        "--task",
        "3",
        "--tasks",
        "4",
    ]);
    assert!(out.status.success(), "{out:?}");
    let first = slab_bytes(&slabs, 4);
    // The coarse step of a plan (`solve --coarse-levels`) makes the file the first slab task
    // made, byte for byte, and only once.
    let coarse = slabs.dir().solve_coarse();
    let made_by_a_task = std::fs::read(&coarse).expect("coarse.bin");
    std::fs::remove_file(&coarse).expect("remove coarse.bin");
    for made in [true, false] {
        let report = slabs.solve_coarse_levels(&params).expect("coarse levels");
        assert_eq!(report.made, made, "made only when missing");
    }
    assert!(
        std::fs::read(&coarse).expect("coarse.bin") == made_by_a_task,
        "the coarse step's file differs from the slab task's"
    );
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for k in 0..4 {
        let report = one_thread
            .install(|| slabs.solve_task(&params, k, 4, DEFAULT_HALO))
            .expect("slab task again");
        assert!(
            report.coarse_loaded,
            "the coarse levels are read once saved"
        );
    }
    assert!(
        slab_bytes(&slabs, 4) == first,
        "a rerun changed a slab file"
    );

    slabs.solve(&params).expect("finish");
    assert!(!slabs.dir().solve_slabs_dir().exists(), "slab files kept");
    let finest = |job: &Job| std::fs::read(job.dir().solve_level(DEPTH)).expect("level");
    assert!(
        finest(&slabs) != finest(&plain),
        "the slabs solved the whole level"
    );
    let slab_error = torus_error(&slabs);
    eprintln!("4 slabs: mean error {slab_error:.4e}, one process {plain_error:.4e}");
    assert!(
        slab_error <= 1.02 * plain_error,
        "4 slabs: mean error {slab_error:.3e}, one process {plain_error:.3e}"
    );
}

/// One slab task is the plain solve, bit for bit: the same coefficient files and iso-value.
#[test]
fn one_slab_task_is_the_plain_solve() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 8_000);
    let params = octosurf::Params::default().solver;
    let plain = ingested(&dir.path().join("plain"), &cloud);
    let plain_report = plain.solve(&params).expect("plain solve");
    let single = ingested(&dir.path().join("single"), &cloud);
    single
        .solve_task(&params, 0, 1, DEFAULT_HALO)
        .expect("slab task");
    let report = single.solve(&params).expect("finish");
    assert_eq!(report.iso_value.to_bits(), plain_report.iso_value.to_bits());
    for d in 0..=DEPTH {
        let a = std::fs::read(plain.dir().solve_level(d)).expect("plain level");
        let b = std::fs::read(single.dir().solve_level(d)).expect("slab level");
        assert!(a == b, "level {d} differs");
    }
}

/// Bad task numbers are refused with a message.
#[test]
fn slab_tasks_refuse_bad_numbers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 2_000);
    let job = ingested(&dir.path().join("job"), &cloud);
    let params = octosurf::Params::default().solver;
    let bad = job
        .solve_task(&params, 4, 4, DEFAULT_HALO)
        .expect_err("K = N");
    assert!(bad.to_string().contains("K must be below N"), "{bad}");
}

/// With refinement passes, one slab task is the plain refined solve bit for bit (the
/// cascade's and the refined levels' files, the iso-value), and three slab tasks, each
/// refining over its regions, assemble a watertight torus within 1.02 × the one-process
/// refined mesh's error.
#[test]
fn slab_tasks_make_the_refinement_passes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 8_000);
    let params = octosurf::poisson::PoissonParams {
        refine_passes: 1,
        ..octosurf::Params::default().solver
    };
    let plain = ingested(&dir.path().join("plain"), &cloud);
    let plain_report = plain.solve(&params).expect("plain solve");
    let single = ingested(&dir.path().join("single"), &cloud);
    single
        .solve_task(&params, 0, 1, DEFAULT_HALO)
        .expect("slab task");
    let report = single.solve(&params).expect("finish");
    assert_eq!(report.iso_value.to_bits(), plain_report.iso_value.to_bits());
    let files = |job: &Job, d: u8| {
        let dir = job.dir();
        let refined = std::fs::read(dir.solve_refined(d)).ok();
        (std::fs::read(dir.solve_level(d)).expect("level"), refined)
    };
    for d in 0..=DEPTH {
        assert!(files(&plain, d) == files(&single, d), "level {d} differs");
    }
    assert!(files(&single, DEPTH).1.is_some(), "no refined level saved");
    let plain_error = torus_error(&plain);

    let slabs = ingested(&dir.path().join("slabs"), &cloud);
    for k in [1, 2, 0] {
        slabs
            .solve_task(&params, k, 3, DEFAULT_HALO)
            .expect("slab task");
    }
    slabs.solve(&params).expect("finish");
    let slab_error = torus_error(&slabs);
    eprintln!("3 refined slabs: mean error {slab_error:.4e}, one process {plain_error:.4e}");
    assert!(
        slab_error <= 1.02 * plain_error,
        "3 refined slabs: mean error {slab_error:.3e}, one process {plain_error:.3e}"
    );
}

/// A field of `/proc/PID/status` in kB (`RssAnon`, `VmRSS`); `None` once the process is gone.
fn status_kb(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// True when process `pid` waits for a `flock` (a blocked request in `/proc/locks`).
fn waits_on_a_lock(pid: u32) -> bool {
    let locks = std::fs::read_to_string("/proc/locks").unwrap_or_default();
    locks.lines().any(|l| {
        let words: Vec<&str> = l.split_whitespace().collect();
        words.get(1) == Some(&"->") && words.get(5) == Some(&pid.to_string().as_str())
    })
}

/// A slab task that finds the coarse levels being made (here: the test holds
/// `coarse.lock`) waits holding nothing of its own: its anonymous resident memory while it
/// waits is under a quarter of what it holds once it solves its slab.
#[cfg(target_os = "linux")]
#[test]
fn a_slab_task_waiting_for_the_coarse_levels_holds_no_allocation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 30_000);
    let job = ingested(&dir.path().join("job"), &cloud);
    std::fs::create_dir_all(job.dir().solve_slabs_dir()).expect("slabs folder");
    let gate = octosurf::job::StateGate::enter(&job.dir().solve_coarse_gate()).expect("gate");
    let mut task = std::process::Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["-q", "solve", "--job"])
        .arg(job.path())
        .args(["--task", "1", "--tasks", "4", "--memory", "256M"])
        .spawn()
        .expect("spawn the slab task");
    let pid = task.id();
    let start = std::time::Instant::now();
    while !waits_on_a_lock(pid) {
        assert!(
            start.elapsed().as_secs() < 120 && task.try_wait().expect("wait").is_none(),
            "the slab task never waited on coarse.lock"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let waiting = status_kb(pid, "RssAnon:").expect("the waiting task's RssAnon");
    drop(gate);
    let mut working = 0;
    while task.try_wait().expect("wait").is_none() {
        working = working.max(status_kb(pid, "RssAnon:").unwrap_or(0));
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    assert!(task.wait().expect("wait").success(), "the slab task failed");
    eprintln!("slab task RssAnon: {waiting} kB waiting, at most {working} kB solving");
    assert!(
        4 * waiting < working,
        "{waiting} kB anonymous while waiting, {working} kB while solving"
    );
}
