//! The pipeline as a library and its job state: `octosurf info DIR` reports every stage's
//! progress (normals, ingest, solve levels, extraction chunks, component tasks, assembly)
//! and, on a job a killed run left, the stage and the unit it stopped at (here the ingest's
//! phases, the solve's set-up phases and the ingest's and solve's cluster tasks, killed
//! through the public API; the normals stage, the solve's levels and the extraction's chunks
//! are unit tests of `pipeline::status`, which write the stages' state records themselves).

use std::path::Path;

use crate::common::{octosurf, octosurf_ok};
use octosurf::job::JobDir;

fn info(job: &Path) -> serde_json::Value {
    let job = job.to_str().expect("utf-8");
    let out = octosurf(&["info", job, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

/// The `state` and `detail` of `stage` in `info`.
fn stage<'a>(info: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    info["status"]["stages"]
        .as_array()
        .expect("stages")
        .iter()
        .find(|s| s["stage"] == name)
        .expect("every stage is reported")
}

/// A small solved job (8000 points on a sphere, depth 5).
fn solved_job(dir: &Path) -> String {
    let job = dir.join("job").to_str().expect("utf-8").to_string();
    octosurf_ok(&[
        "-q",
        "ingest",
        "synthetic:sphere:8000",
        "--job",
        &job,
        "--depth",
        "5",
    ]);
    octosurf_ok(&["-q", "solve", "--job", &job]);
    job
}

#[test]
fn info_reports_every_stage_of_a_finished_job() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = solved_job(dir.path());
    let out = dir.path().join("mesh.ply");
    let out_arg = out.to_str().expect("utf-8");
    let before = info(Path::new(&job));
    assert_eq!(stage(&before, "solve")["state"], "done");
    assert_eq!(stage(&before, "solve")["done"], 6);
    assert_eq!(stage(&before, "extract")["state"], "not-started");
    assert_eq!(
        before["position"], "stopped after solve; extract is next",
        "{before}"
    );
    octosurf_ok(&[
        "-q",
        "extract",
        "--job",
        &job,
        "-o",
        out_arg,
        "--chunk-depth",
        "2",
    ]);
    let after = info(Path::new(&job));
    assert_eq!(stage(&after, "normals")["state"], "not-needed");
    assert_eq!(stage(&after, "ingest")["state"], "done");
    let extract = stage(&after, "extract");
    assert_eq!(extract["state"], "done");
    assert_eq!(
        (&extract["done"], &extract["total"]),
        (&64.into(), &64.into())
    );
    // The default --min-component runs the component tasks.
    assert_eq!(stage(&after, "components")["state"], "done");
    let assembly = stage(&after, "assembly");
    assert_eq!(assembly["state"], "done");
    let mesh = octosurf::io::read_mesh(&out).expect("mesh");
    // Each stand-alone stage measured itself into stats.json: the extraction too.
    let stats: serde_json::Value = serde_json::from_slice(
        &std::fs::read(Path::new(&job).join("stats.json")).expect("stats.json"),
    )
    .expect("stats are JSON");
    let extracted = &stats["extract"];
    assert_eq!(
        extracted["counts"]["triangles"].as_u64(),
        Some(mesh.faces.len() as u64),
        "{stats}"
    );
    assert_eq!(extracted["counts"]["chunks_contoured"].as_u64(), Some(64));
    for field in ["bytes_read", "bytes_written", "peak_resident_bytes"] {
        assert!(extracted[field].is_u64(), "{field} missing: {stats}");
    }
    assert!(stats["solve"]["bytes_written"].is_u64(), "{stats}");
    let detail = assembly["detail"].as_str().expect("detail");
    assert!(
        detail.contains(&format!("{} triangles", mesh.faces.len())) && detail.contains(out_arg),
        "{detail}"
    );
    assert!(after["position"].is_null(), "{after}");
    let text = String::from_utf8_lossy(&octosurf(&["info", &job]).stdout).into_owned();
    for name in [
        "normals",
        "ingest",
        "solve",
        "extract",
        "components",
        "assembly",
    ] {
        assert!(text.contains(&format!("stage:     {name}: ")), "{text}");
    }
}

/// A torus cloud of `n` points with exact normals, as a binary PLY of floats.
fn torus_cloud(dir: &Path, n: u64) -> std::path::PathBuf {
    let shape = octosurf::sample::Shape::standard("torus", 1.0).expect("torus");
    let options = octosurf::sample::SampleOptions {
        count: n,
        seed: 3,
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

/// The command line, a `Job` driven stage by stage and `octosurf::reconstruct` on the cloud
/// in memory are one pipeline: the same mesh, to the bit.
#[test]
fn the_library_pipeline_gives_the_mesh_of_the_command_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = torus_cloud(dir.path(), 20_000);
    let cli_out = dir.path().join("cli.ply");
    octosurf_ok(&[
        "-q",
        "reconstruct",
        cloud.to_str().expect("utf-8"),
        "-o",
        cli_out.to_str().expect("utf-8"),
        "--depth",
        "6",
    ]);
    let cli_bytes = std::fs::read(&cli_out).expect("cli mesh");

    let job = octosurf::Job::create(&dir.path().join("job"))
        .expect("job")
        .with_memory(256 << 20);
    let params = octosurf::Params {
        depth: 6,
        ..Default::default()
    };
    let prepared = job
        .normals(
            std::slice::from_ref(&cloud),
            &params.normals,
            &params.confidence,
            false,
        )
        .expect("normals");
    assert_eq!(prepared.paths.len(), 1);
    assert_eq!(prepared.paths[0], cloud, "the cloud has its own normals");
    job.ingest(&prepared.paths, params.depth, &params.confidence)
        .expect("ingest");
    let solve = job.solve(&params.solver).expect("solve");
    assert_eq!(solve.levels.len(), 7);
    let job_out = dir.path().join("job.ply");
    let report = job
        .extract_to(&params.extract, &job_out, &Default::default())
        .expect("extract");
    assert!(std::fs::read(&job_out).expect("job mesh") == cli_bytes);
    let status = job.status();
    assert!(status.current().is_none(), "{status:?}");
    assert_eq!(
        status
            .stage(octosurf::pipeline::Stage::Assembly)
            .map(|s| s.state),
        Some(octosurf::pipeline::StageState::Done)
    );

    let points = octosurf::io::read_mesh(&cloud).expect("cloud").vertices;
    let mesh = octosurf::reconstruct(&points, &params).expect("reconstruct");
    let cli = octosurf::io::read_mesh(&cli_out).expect("cli mesh");
    assert_eq!(mesh.face_count() as u64, report.triangles);
    assert_eq!(mesh.faces, cli.faces);
    // The command line writes floats; the mesh in memory keeps doubles, which round to them
    // (the torus near the origin needs no guard move, `dmc::precision`).
    assert_eq!(report.float_moved, 0);
    let bits = |m: &octosurf::Mesh| -> Vec<[u32; 3]> {
        m.vertices
            .positions
            .iter()
            .map(|p| p.as_vec3().to_array().map(f32::to_bits))
            .collect()
    };
    assert_eq!(bits(&mesh), bits(&cli));
    let check = octosurf::mesh::check(&mesh);
    assert!(check.watertight && check.genus == Some(1), "{check:?}");
}

/// A cloud without normals gets them estimated in memory's job too, and an empty cloud is
/// refused with a message, not a panic.
#[test]
fn reconstruct_estimates_missing_normals_and_refuses_an_empty_cloud() {
    let shape = octosurf::sample::Shape::standard("sphere", 1.0).expect("sphere");
    let options = octosurf::sample::SampleOptions {
        count: 6000,
        seed: 5,
        ..Default::default()
    };
    let mut points = octosurf::sample::sample_points(&shape, &options).expect("samples");
    points.normals.clear();
    let params = octosurf::Params {
        depth: 5,
        ..Default::default()
    };
    let mesh = octosurf::reconstruct(&points, &params).expect("reconstruct");
    let check = octosurf::mesh::check(&mesh);
    assert!(check.watertight && check.genus == Some(0), "{check:?}");
    let mean = mesh
        .vertices
        .positions
        .iter()
        .map(|p| (p.length() - 1.0).abs())
        .sum::<f64>()
        / mesh.vertex_count() as f64;
    assert!(mean < 0.02, "mean distance {mean} to the unit sphere");
    let err = octosurf::reconstruct(&octosurf::PointSet::default(), &params).expect_err("empty");
    assert!(err.to_string().contains("empty cloud"), "{err}");
}

/// A `Job`'s observer hears each stage start and end in pipeline order, and every task with
/// its units: the contouring's task ends with every occupied chunk done.
#[test]
fn a_job_observer_hears_every_stage_and_the_chunks() {
    use octosurf::progress::{Event, Stage};
    use std::sync::{Arc, Mutex};

    #[derive(Default)]
    struct Heard {
        stages: Vec<(bool, Stage)>,
        tasks: std::collections::HashMap<u64, (String, Option<u64>, u64, bool)>,
    }
    let heard: Arc<Mutex<Heard>> = Arc::default();
    let sink = Arc::clone(&heard);
    let observer = move |e: &Event<'_>| {
        let mut h = sink.lock().expect("lock");
        match *e {
            Event::StageStarted(s) => h.stages.push((true, s)),
            Event::StageFinished(s) => h.stages.push((false, s)),
            Event::TaskStarted { id, name, total } => {
                h.tasks.insert(id, (name.to_string(), total, 0, false));
            }
            Event::TaskProgress { id, done, total } => {
                let task = h.tasks.get_mut(&id).expect("a started task");
                task.1 = total;
                task.2 = task.2.max(done);
            }
            Event::TaskMessage { .. } => {}
            Event::TaskFinished { id } => h.tasks.get_mut(&id).expect("started").3 = true,
        }
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let job = octosurf::Job::create(&dir.path().join("job"))
        .expect("job")
        .with_memory(128 << 20)
        .with_observer(Arc::new(observer));
    let inputs = ["synthetic:sphere:8000".into()];
    let prepared = job
        .normals(&inputs, &Default::default(), &Default::default(), false)
        .expect("normals");
    job.ingest(&prepared.paths, 5, &Default::default())
        .expect("ingest");
    job.solve(&Default::default()).expect("solve");
    let params = octosurf::ExtractParams {
        min_component: 0.0,
        ..Default::default()
    };
    job.extract_mesh(&params).expect("extract");
    let h = heard.lock().expect("lock");
    let order = [
        Stage::Normals,
        Stage::Ingest,
        Stage::Solve,
        Stage::Extract,
        Stage::Assembly,
    ];
    let expected: Vec<(bool, Stage)> = order
        .iter()
        .flat_map(|&s| [(true, s), (false, s)])
        .collect();
    assert_eq!(h.stages, expected);
    assert!(
        h.tasks.values().all(|t| t.3),
        "every task finished: {:?}",
        h.tasks
    );
    let chunks = job.status().stage(Stage::Extract).expect("extract").total;
    let contour: Vec<_> = h.tasks.values().filter(|t| t.0 == "contour").collect();
    assert_eq!(contour.len(), 1);
    assert_eq!((contour[0].1, Some(contour[0].2)), (chunks, chunks));
    let solve: Vec<_> = h.tasks.values().filter(|t| t.0 == "solve").collect();
    assert_eq!((solve[0].1, solve[0].2), (Some(6), 6), "six levels");
    for name in ["scan", "merge", "levels"] {
        assert!(
            h.tasks.values().any(|t| t.0 == name),
            "an ingest task {name}: {:?}",
            h.tasks
        );
    }
}

/// Where `status` says a job no process holds stopped: the stage in progress and its next
/// unit, which the one-line summary (`octosurf info`'s position) names.
fn stopped_at(job: &Path) -> (octosurf::pipeline::StageProgress, String) {
    let status = octosurf::Job::open(job).expect("job").status();
    let Some(current) = status.current().cloned() else {
        panic!("no stage in progress: {status:?}");
    };
    let next = current.next.clone().expect("the unit it stopped before");
    assert_eq!(
        status.summary().expect("a position"),
        format!(
            "stopped in {} at {next} (no process holds the job; run it again to continue)",
            current.stage
        )
    );
    (current, next)
}

/// An ingest killed after each of its units in turn (scans of the inputs, sorted runs
/// spilled, merge checkpoints, levels written): every time, `status` names the ingest and
/// the unit it stopped before, of the phase it was in, and the next run continues there.
#[test]
fn info_names_the_unit_a_killed_ingest_stopped_at_in_every_phase() {
    use octosurf::ingest::{self, Control, FileInputs, IngestParams};
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let inputs = FileInputs::new(vec![
        "synthetic:sphere:30000".into(),
        "synthetic:sphere:20000".into(),
    ]);
    // A budget of 1M spills the 50,000 points' records in several sorted runs.
    let params = IngestParams {
        depth: 5,
        memory: 1 << 20,
        ..IngestParams::default()
    };
    let control = Control {
        stop_after_units: Some(1),
        merge_checkpoint_points: Some(10_000),
        ..Control::default()
    };
    let mut units = std::collections::BTreeSet::new();
    let mut stops = 0;
    while let Err(e) = ingest::ingest(&job, &inputs, &params, &control) {
        assert!(e.to_string().contains("stopped after"), "{e}");
        stops += 1;
        assert!(stops < 100, "no progress");
        let status = octosurf::Job::open(&job).expect("job").status();
        if status
            .stage(octosurf::pipeline::Stage::Ingest)
            .map(|s| s.state)
            == Some(octosurf::pipeline::StageState::Done)
        {
            break; // stopped right after its last unit: complete
        }
        let (current, next) = stopped_at(&job);
        assert_eq!(current.stage, octosurf::pipeline::Stage::Ingest);
        let prefix = match current.unit {
            "input" => "the scan of input ",
            "run" => "run ",
            "point" => "the merge from point ",
            // After the last level, the header that puts the store in place.
            "level" if current.done == current.total.expect("levels") => "the store's header",
            "level" => "level ",
            other => panic!("unit {other}: {current:?}"),
        };
        assert!(next.starts_with(prefix), "{next}: {current:?}");
        units.insert(current.unit);
    }
    assert_eq!(
        units.into_iter().collect::<Vec<_>>(),
        ["input", "level", "point", "run"],
        "a kill in every phase"
    );
    let status = octosurf::Job::open(&job).expect("job").status();
    let ingest = status
        .stage(octosurf::pipeline::Stage::Ingest)
        .expect("ingest");
    assert_eq!(ingest.state, octosurf::pipeline::StageState::Done);
    assert_eq!(
        status.summary().as_deref(),
        Some("stopped after ingest; solve is next, from level 0")
    );
}

/// Runs the solve of `job` with an observer that panics at the first event `kill` picks:
/// the solve unwinds as a killed one stops, leaving what it wrote.
fn killed_solve(
    job: &Path,
    kill: impl Fn(&octosurf::progress::Event<'_>) -> bool + Send + Sync + 'static,
) {
    use octosurf::progress::{Event, Observer};
    use std::sync::atomic::{AtomicBool, Ordering};

    /// Panics once, at the first event its predicate picks.
    struct Killer<F>(F, AtomicBool);
    impl<F: Fn(&Event<'_>) -> bool + Send + Sync> Observer for Killer<F> {
        fn event(&self, event: &Event<'_>) {
            if (self.0)(event) && !self.1.swap(true, Ordering::Relaxed) {
                panic!("killed");
            }
        }
    }
    let job = octosurf::Job::open(job)
        .expect("job")
        .with_observer(std::sync::Arc::new(Killer(kill, AtomicBool::new(false))));
    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        job.solve(&octosurf::poisson::PoissonParams::default())
    }));
    assert!(run.is_err(), "the solve was not killed");
}

/// A new job in `dir` named `name`, ingested (8000 points on a sphere, depth 5).
fn ingested(dir: &Path, name: &str) -> std::path::PathBuf {
    let job = dir.join(name);
    octosurf::Job::create(&job)
        .expect("job")
        .ingest(
            &["synthetic:sphere:8000".into()],
            5,
            &octosurf::ingest::Confidence::default(),
        )
        .expect("ingest");
    job
}

/// True for the solve's message about a level (solved or resumed).
fn a_level_message(e: &octosurf::progress::Event<'_>) -> bool {
    use octosurf::progress::Event;
    matches!(e, Event::TaskMessage { message, .. } if message.starts_with("level "))
}

/// A solve killed before its first level or between levels (here by an observer that panics
/// when the solve starts, then when it reports its first level: the solve unwinds as a killed
/// one stops, leaving what it wrote): `status` names the level it stopped before, never
/// just the stage, and the rerun continues there to the coefficients of an uninterrupted solve.
#[test]
fn info_names_the_level_a_killed_solve_stopped_at() {
    use octosurf::pipeline::{Stage, StageState};
    use octosurf::poisson::PoissonParams;
    use octosurf::progress::Event;

    let dir = tempfile::tempdir().expect("tempdir");
    let ingested = |name: &str| ingested(dir.path(), name);
    let job = ingested("job");
    let status = octosurf::Job::open(&job).expect("job").status();
    let solve = status.stage(Stage::Solve).expect("solve");
    assert_eq!(
        (solve.state, solve.next.as_deref(), solve.total),
        (StageState::NotStarted, Some("level 0"), Some(6))
    );
    assert_eq!(
        status.summary().as_deref(),
        Some("stopped after ingest; solve is next, from level 0")
    );

    // Killed as the solve stage begins: nothing of it is on disk.
    killed_solve(&job, |e| matches!(e, Event::StageStarted(Stage::Solve)));
    assert_eq!(
        octosurf::Job::open(&job)
            .expect("job")
            .status()
            .summary()
            .as_deref(),
        Some("stopped after ingest; solve is next, from level 0")
    );
    // Killed once level 0 is saved (the solve's message about it): at level 1.
    killed_solve(&job, a_level_message);
    let (current, next) = stopped_at(&job);
    assert_eq!((current.stage, current.done), (Stage::Solve, 1));
    assert_eq!(next, "level 1");

    let resumed = octosurf::Job::open(&job)
        .expect("job")
        .solve(&PoissonParams::default())
        .expect("resumed");
    assert_eq!(resumed.levels_resumed, 1);
    assert_levels_of_a_whole_solve(&job, &ingested("whole"));
}

/// Solves the ingested job `whole` in one go and asserts that `job`'s six level files are
/// its bytes.
fn assert_levels_of_a_whole_solve(job: &Path, whole: &Path) {
    octosurf::Job::open(whole)
        .expect("job")
        .solve(&octosurf::poisson::PoissonParams::default())
        .expect("solve");
    for d in 0..=5 {
        let level = |job: &Path| std::fs::read(JobDir::new(job).solve_level(d)).expect("level");
        assert!(level(job) == level(whole), "level {d} differs");
    }
}

/// A solve killed in its set-up, before a level is solved (here by an observer that panics
/// at the solve's message as it enters each phase: the hierarchy, the integral tables, the
/// noise estimate, the splat, the screening samples, the divergence): `status` and `info`
/// name the set-up and the phase, for a fresh solve and for one resuming from a saved
/// level, and the rerun gives the coefficients of an uninterrupted solve and leaves no
/// marker.
#[test]
fn info_names_the_set_up_phase_a_killed_solve_stopped_in() {
    use octosurf::pipeline::{Stage, StageState};
    use octosurf::poisson::PoissonParams;
    use octosurf::progress::Event;

    const CONTINUE: &str = "(no process holds the job; run it again to continue)";
    let phases = [
        "building the hierarchy",
        "tabulating the B-spline integrals",
        "estimating the samples' noise",
        "splatting the normals",
        "placing the screening samples",
        "computing the constraints from the divergence",
    ];
    /// True for the solve's message as its set-up enters the phase that does `words`.
    fn entering(words: &'static str) -> impl Fn(&Event<'_>) -> bool + Send + Sync + 'static {
        move |e| match e {
            Event::TaskMessage { message, .. } => message.ends_with(words),
            _ => false,
        }
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let job = ingested(dir.path(), "job");
    for (i, words) in phases.into_iter().enumerate() {
        killed_solve(&job, entering(words));
        let status = octosurf::Job::open(&job).expect("job").status();
        let solve = status.stage(Stage::Solve).expect("solve");
        let phase = format!("the set-up, phase {} of 6: {words}", i + 1);
        assert_eq!(
            (solve.state, solve.done, solve.next.as_deref()),
            (StageState::InProgress, 0, Some("level 0"))
        );
        assert_eq!(solve.phase.as_deref(), Some(phase.as_str()));
        assert_eq!(solve.detail, format!("0 of 6 levels solved; in {phase}"));
        assert_eq!(
            status.summary(),
            Some(format!(
                "stopped in solve at level 0, in {phase} {CONTINUE}"
            ))
        );
    }
    // The command line says it: the text's stage and status lines, the JSON's fields.
    let path = job.to_str().expect("utf-8");
    let text = octosurf(&["info", path]);
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).expect("utf-8");
    let phase = "the set-up, phase 6 of 6: computing the constraints from the divergence";
    assert!(
        text.contains(&format!(
            "stage:     solve: 0 of 6 levels solved; in {phase}; stopped before level 0\n"
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!(
            "status:    stopped in solve at level 0, in {phase} {CONTINUE}\n"
        )),
        "{text}"
    );
    let json = info(&job);
    let solve = stage(&json, "solve");
    assert_eq!(
        (&solve["next"], &solve["phase"]),
        (&"level 0".into(), &phase.into())
    );
    assert_eq!(stage(&json, "ingest")["phase"], serde_json::Value::Null);

    // One level saved, then killed in the set-up of the run resuming from it: at level 1,
    // in the phase.
    killed_solve(&job, a_level_message);
    killed_solve(&job, entering("splatting the normals"));
    let status = octosurf::Job::open(&job).expect("job").status();
    assert_eq!(
        status.summary(),
        Some(format!(
            "stopped in solve at level 1, in the set-up, phase 4 of 6: splatting the normals \
             {CONTINUE}"
        ))
    );
    let resumed = octosurf::Job::open(&job)
        .expect("job")
        .solve(&PoissonParams::default())
        .expect("resumed");
    assert_eq!(resumed.levels_resumed, 1);
    let paths = JobDir::new(&job);
    assert!(!paths.solve_setup().exists(), "the set-up's marker is left");
    let status = octosurf::Job::open(&job).expect("job").status();
    let solve = status.stage(Stage::Solve).expect("solve");
    assert_eq!(
        (solve.state, solve.phase.as_deref()),
        (StageState::Done, None)
    );
    assert_levels_of_a_whole_solve(&job, &ingested(dir.path(), "whole"));
}

/// The ingest's and the solve's cluster tasks leave only their own files (no manifest, no
/// solve state): `status` counts them and names the first missing one (with the task that
/// makes it), and once all are there the finish that is next.
#[test]
fn info_names_the_missing_unit_of_ingest_and_slab_tasks() {
    use octosurf::ingest::{self, Control, FileInputs, IngestParams, IngestPhase};
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let inputs = FileInputs::new(vec![
        "synthetic:sphere:9000".into(),
        "synthetic:sphere:30000".into(),
        "synthetic:sphere:6000".into(),
    ]);
    let params = IngestParams {
        depth: 5,
        memory: 1 << 20,
        ..IngestParams::default()
    };
    std::fs::create_dir_all(&job).expect("job folder");
    let task = |phase, k, n, stop| {
        let lock = JobDir::new(&job).lock_shared().expect("lock");
        let control = Control {
            stop_after_units: stop,
            ..Control::default()
        };
        ingest::ingest_task(&lock, &job, &inputs, &params, &control, phase, (k, n))
    };
    // Scan task 0 of 2 scans inputs 0 and 2; input 1's scan file is scan task 1's.
    task(IngestPhase::Scan, 0, 2, None).expect("scan task 0");
    let (current, next) = stopped_at(&job);
    assert_eq!(
        (current.unit, current.done, current.total),
        ("input", 2, Some(3))
    );
    assert_eq!(next, "work/tasks/scan-000001.bin (scan task 1 of 2)");
    task(IngestPhase::Scan, 1, 2, None).expect("scan task 1");
    assert_eq!(stopped_at(&job).1, "the spill tasks");
    // Spill task 0 of 2, killed after its first piece: piece 1 is task 1's.
    task(IngestPhase::Spill, 0, 2, Some(1)).expect_err("stopped");
    let (current, next) = stopped_at(&job);
    let pieces = current.total.expect("the pieces are laid out");
    assert!(pieces >= 3, "{current:?}");
    assert_eq!((current.unit, current.done), ("run", 1));
    assert_eq!(next, "work/run-000001.bin (spill task 1 of 2)");
    task(IngestPhase::Spill, 0, 2, None).expect("spill task 0");
    task(IngestPhase::Spill, 1, 2, None).expect("spill task 1");
    assert_eq!(stopped_at(&job).1, "the finish (an ingest, not as a task)");
    ingest::ingest(&job, &inputs, &params, &Control::default()).expect("finish");

    // Slab task 2 of 3 only: the solve stopped before slab task 0; all three, the assembly.
    let solver = octosurf::poisson::PoissonParams::default();
    let halo = octosurf::poisson::DEFAULT_SLAB_HALO;
    let solve_task = |k| {
        octosurf::Job::open(&job)
            .expect("job")
            .solve_task(&solver, k, 3, halo)
            .expect("slab task")
    };
    solve_task(2);
    let (current, next) = stopped_at(&job);
    assert_eq!(current.stage, octosurf::pipeline::Stage::Solve);
    assert_eq!(
        (current.unit, current.done, current.total),
        ("slab", 1, Some(3))
    );
    assert_eq!(next, "slab task 0");
    solve_task(0);
    assert_eq!(stopped_at(&job).1, "slab task 1");
    solve_task(1);
    assert!(stopped_at(&job).1.starts_with("the assembly of the slabs"));
    octosurf::Job::open(&job)
        .expect("job")
        .solve(&solver)
        .expect("assembled");
    assert_eq!(
        octosurf::Job::open(&job)
            .expect("job")
            .status()
            .summary()
            .as_deref(),
        Some("stopped after solve; extract is next")
    );
}

/// A rerun of `extract` whose chunk files are all there and sound contours nothing, and so
/// does not read the solution (here moved away: the rerun still writes the same bytes); with
/// a chunk file missing it must contour, and the solution is read again.
#[test]
fn a_rerun_extract_with_every_chunk_file_reads_no_solution() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = solved_job(dir.path());
    let first = dir.path().join("first.ply");
    let first_arg = first.to_str().expect("utf-8");
    octosurf_ok(&["-q", "extract", "--job", &job, "-o", first_arg]);
    let bytes = std::fs::read(&first).expect("first mesh");

    let solve = Path::new(&job).join("solve");
    let aside = dir.path().join("coefficients");
    std::fs::create_dir(&aside).expect("aside");
    let coefficients: Vec<_> = std::fs::read_dir(&solve)
        .expect("solve folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "coef"))
        .collect();
    assert!(
        !coefficients.is_empty(),
        "the solve keeps its levels' coefficients"
    );
    for path in &coefficients {
        let name = path.file_name().expect("name");
        std::fs::rename(path, aside.join(name)).expect("move aside");
    }
    let again = dir.path().join("again.ply");
    let again_arg = again.to_str().expect("utf-8");
    octosurf_ok(&["-q", "extract", "--job", &job, "-o", again_arg]);
    assert!(std::fs::read(&again).expect("again") == bytes);

    // One chunk file gone: the rerun must contour it, which needs the solution.
    let chunk = std::fs::read_dir(Path::new(&job).join("extract"))
        .expect("extract folder")
        .map(|e| e.expect("entry").path())
        .find(|p| p.extension().is_some_and(|e| e == "part"))
        .expect("a chunk file");
    std::fs::remove_file(&chunk).expect("remove a chunk file");
    let refused = octosurf(&["-q", "extract", "--job", &job, "-o", again_arg]);
    assert!(!refused.status.success(), "contoured without the solution");
    for path in &coefficients {
        let name = path.file_name().expect("name");
        std::fs::rename(aside.join(name), path).expect("move back");
    }
    octosurf_ok(&["-q", "extract", "--job", &job, "-o", again_arg]);
    assert!(std::fs::read(&again).expect("again") == bytes);
    assert!(chunk.exists(), "the missing chunk was contoured again");
}
