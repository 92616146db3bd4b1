//! The pipeline as a library and its job state: `octosurf info DIR` reports every stage's
//! progress (normals, ingest, solve levels, extraction chunks, component tasks, assembly)
//! and, on a job a killed run left, the stage and the unit it stopped at; continuing from
//! there gives the bytes of an uninterrupted run.

use std::path::Path;

use crate::common::{octosurf, octosurf_ok};
use octosurf::job::JobDir;
use octosurf::poisson::storage::{SolveState, SOLVE_KIND};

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

/// A solve killed after its third level leaves a state saying three levels are done and
/// their coefficient files; a contouring killed midway leaves some chunk files. Both are
/// made here exactly (no timing), and `info` must name the unit each stopped before.
#[test]
fn info_names_the_unit_a_killed_solve_or_extraction_stopped_at_and_a_rerun_continues() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = solved_job(dir.path());
    let out = dir.path().join("whole.ply");
    octosurf_ok(&[
        "-q",
        "extract",
        "--job",
        &job,
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    let whole = std::fs::read(&out).expect("mesh");

    let job_dir = JobDir::new(Path::new(&job));
    let mut state: SolveState = SOLVE_KIND.read(&job_dir.solve_state()).expect("state");
    state.levels_done = 3;
    state.reports.truncate(3);
    state.iso_bits = None;
    SOLVE_KIND
        .write(&job_dir.solve_state(), &state, false)
        .expect("write");
    for d in 3..6 {
        std::fs::remove_file(job_dir.solve_level(d)).expect("remove a level");
    }
    let killed = info(Path::new(&job));
    assert_eq!(stage(&killed, "solve")["state"], "in-progress");
    assert_eq!(stage(&killed, "solve")["next"], "level 3");
    assert_eq!(
        killed["position"],
        "stopped in solve at level 3 (no process holds the job; run it again to continue)"
    );
    // The chunk files belong to the finished solve's state, not to this one.
    assert_eq!(stage(&killed, "extract")["state"], "stale");
    let said = octosurf_ok(&["solve", "--job", &job]);
    assert!(said.contains("(3 levels resumed)"), "{said}");

    let again = dir.path().join("again.ply");
    octosurf_ok(&[
        "-q",
        "extract",
        "--job",
        &job,
        "-o",
        again.to_str().expect("utf-8"),
    ]);
    assert!(std::fs::read(&again).expect("mesh") == whole);
    // Only the occupied chunks have files; take three of them away.
    let chunks = octosurf::job::layout::chunk_files(&job_dir.extract_dir(), "part");
    assert!(chunks.len() >= 6, "only {} chunks", chunks.len());
    let removed = [chunks[1], chunks[3], chunks[chunks.len() - 1]];
    for k in removed {
        std::fs::remove_file(job_dir.chunk_part(k)).expect("remove a chunk file");
    }
    std::fs::remove_file(job_dir.assembly_state()).expect("remove the assembly record");
    let killed = info(Path::new(&job));
    let extract = stage(&killed, "extract");
    assert_eq!(extract["state"], "in-progress");
    assert_eq!(
        (&extract["done"], &extract["total"]),
        (&(chunks.len() - 3).into(), &chunks.len().into())
    );
    assert_eq!(
        killed["position"],
        format!(
            "stopped in extract at chunk {} (no process holds the job; run it again to \
             continue)",
            removed[0]
        )
    );
    octosurf_ok(&[
        "-q",
        "extract",
        "--job",
        &job,
        "-o",
        again.to_str().expect("utf-8"),
    ]);
    assert!(std::fs::read(&again).expect("mesh") == whole);
    assert_eq!(stage(&info(Path::new(&job)), "assembly")["state"], "done");
}

/// A job killed while the normals stage estimated its inputs' normals has no manifest yet;
/// `info` still reports it, naming the input it stopped at.
#[test]
fn info_reports_a_job_stopped_in_the_normals_stage() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let state = octosurf::normals::pipeline::NormalsState {
        inputs: vec![
            octosurf::normals::pipeline::NormalsUnit {
                input: "a.ply".into(),
                companion: Some("normals/input-000.ply".into()),
                done: true,
            },
            octosurf::normals::pipeline::NormalsUnit {
                input: "b.ply".into(),
                companion: None,
                done: true,
            },
            octosurf::normals::pipeline::NormalsUnit {
                input: "c.ply".into(),
                companion: Some("normals/input-002.ply".into()),
                done: false,
            },
        ],
    };
    std::fs::create_dir_all(JobDir::new(&job).normals_dir()).expect("folder");
    octosurf::normals::pipeline::NORMALS_KIND
        .write(&JobDir::new(&job).normals_state(), &state, false)
        .expect("write");
    let info = info(&job);
    let normals = stage(&info, "normals");
    assert_eq!(
        (&normals["done"], &normals["total"]),
        (&1.into(), &2.into())
    );
    assert_eq!(
        info["position"],
        "stopped in normals at input 2 (c.ply) (no process holds the job; run it again to \
         continue)"
    );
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
