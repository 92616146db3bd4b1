//! `octosurf reconstruct` end to end: the built-in default input gives a closed genus-2 mesh
//! near the true surface, every stage is measured in `stats.json`, a run killed at any moment
//! and started again writes the same bytes as an uninterrupted one, and a failed run leaves an
//! existing output alone.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use octosurf::mesh::check;
use octosurf::octree::OctreeStore;
use octosurf::sample::Shape;

fn reconstruct(job: &Path, out: &Path, extra: &[&str]) -> Command {
    reconstruct_at(6, job, out, extra)
}

fn reconstruct_at(depth: u8, job: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octosurf"));
    cmd.arg("--quiet")
        .arg("reconstruct")
        .arg("-o")
        .arg(out)
        .arg("--job")
        .arg(job)
        .arg("--depth")
        .arg(depth.to_string())
        .args(extra);
    cmd
}

fn succeed(cmd: &mut Command) {
    let out = cmd.output().expect("octosurf runs");
    assert!(
        out.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_builtin_scan_gives_a_closed_genus_2_mesh_near_the_true_surface() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let out = dir.path().join("dt.ply");
    succeed(&mut reconstruct(&job, &out, &[]));
    let mesh = octosurf::io::read_mesh(&out).expect("read the output");
    let report = check(&mesh);
    assert!(report.watertight && report.oriented, "{report:?}");
    assert_eq!(report.components, 1, "{report:?}");
    assert_eq!(report.genus, Some(2), "{report:?}");
    assert!(
        report.volume.unwrap_or(0.0) > 0.0,
        "outward orientation: {report:?}"
    );
    // Distances to the exact surface, in finest cells.
    let store = OctreeStore::open(&job.join("octree")).expect("store");
    let cell = store.header().scale / f64::from(1u32 << store.depth());
    let shape = Shape::standard("double-torus", 1.0).expect("shape");
    let distances: Vec<f64> = mesh
        .vertices
        .positions
        .iter()
        .map(|p| shape.signed_distance(*p).abs() / cell)
        .collect();
    let mean = distances.iter().sum::<f64>() / distances.len() as f64;
    let max = distances.iter().copied().fold(0.0, f64::max);
    eprintln!("depth 6: mean {mean:.4} and max {max:.4} finest cells from the true surface");
    assert!(mean < 0.05 && max < 0.25, "mean {mean}, max {max} cells");
}

#[test]
fn stats_record_every_stage_and_can_be_copied_out_of_a_temporary_job() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("dt.ply");
    let stats = dir.path().join("stats.json");
    let status = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["--quiet", "reconstruct", "--depth", "5", "-o"])
        .arg(&out)
        .arg("--stats")
        .arg(&stats)
        .output()
        .expect("runs");
    assert!(status.status.success(), "{status:?}");
    let all: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&stats).expect("stats copied")).expect("json");
    let run = &all["reconstruct"];
    assert_eq!(run["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(run["depth"], 5);
    let names: Vec<&str> = run["stages"]
        .as_array()
        .expect("stages")
        .iter()
        .map(|s| s["name"].as_str().expect("name"))
        .collect();
    assert_eq!(names, ["normals", "ingest", "solve", "extract"]);
    for stage in run["stages"].as_array().expect("stages") {
        assert!(stage["wall_seconds"].as_f64().expect("wall") >= 0.0);
        assert!(stage["cpu_seconds"].as_f64().expect("cpu") >= 0.0);
        assert!(stage["peak_anonymous_bytes"].as_u64().expect("peak") > 0);
    }
    let mesh = octosurf::io::read_mesh(&out).expect("output");
    let extract = &run["stages"][3]["counts"];
    assert_eq!(extract["triangles"], mesh.faces.len());
    assert_eq!(extract["vertices"], mesh.vertices.positions.len());
    let levels = run["stages"][2]["counts"]["levels"]
        .as_array()
        .expect("levels");
    assert_eq!(levels.len(), 6);
    assert!(all["ingest"]["points_kept"].as_u64().expect("points") > 1000);
}

#[test]
fn killed_at_any_moment_then_rerun_gives_the_bytes_of_an_uninterrupted_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let whole_out = dir.path().join("whole.ply");
    let started = Instant::now();
    succeed(&mut reconstruct(&dir.path().join("whole"), &whole_out, &[]));
    let full_run = started.elapsed();
    let job = dir.path().join("killed");
    let out = dir.path().join("killed.ply");
    // Kills spread over the whole run, so they land in every stage.
    for fraction in [0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 0.95] {
        let mut child = reconstruct(&job, &out, &[]).spawn().expect("spawn");
        std::thread::sleep(full_run.mul_f64(fraction));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        assert_info_names_where_it_stopped(&job);
        if out.exists() {
            // Only ever the complete output, renamed into place at the very end.
            assert_eq!(
                std::fs::read(&out).expect("read"),
                std::fs::read(&whole_out).expect("read")
            );
        }
    }
    std::thread::sleep(Duration::from_millis(10));
    succeed(&mut reconstruct(&job, &out, &[]));
    assert!(
        std::fs::read(&out).expect("read") == std::fs::read(&whole_out).expect("read"),
        "a resumed reconstruction differs from an uninterrupted one"
    );
}

/// `octosurf info` on a killed job: the stage it stopped in (the first one not done) and,
/// when that stage had begun, the unit it stopped before.
fn assert_info_names_where_it_stopped(job: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["info", "--json"])
        .arg(job)
        .output()
        .expect("runs");
    if !job.join("manifest.bin").is_file() && !out.status.success() {
        return; // killed before the job had any state: "not a job directory"
    }
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let stages = info["status"]["stages"].as_array().expect("stages");
    let Some(first) = stages
        .iter()
        .find(|s| !matches!(s["state"].as_str(), Some("done" | "not-needed")))
    else {
        assert!(info["position"].is_null(), "a finished job: {info}");
        return;
    };
    let position = info["position"].as_str().expect("a position");
    let stage = first["stage"].as_str().expect("stage");
    assert!(position.starts_with("stopped"), "{position}");
    assert!(position.contains(stage), "{position} names {stage}");
    if first["state"] == "in-progress" {
        let next = first["next"].as_str().expect("the unit it stopped before");
        assert!(
            position.contains(&format!("in {stage} at {next}")),
            "{position}"
        );
    }
}

#[test]
fn a_failing_run_leaves_an_existing_output_alone() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("keep.ply");
    std::fs::write(&out, b"precious").expect("write");
    let bad = dir.path().join("bad.xyz");
    std::fs::write(&bad, "0 0 0 0 0 1\n1 1 oops 0 0 1\n").expect("write");
    let result = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["--quiet", "reconstruct"])
        .arg(&bad)
        .arg("-o")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(!result.status.success());
    let message = String::from_utf8_lossy(&result.stderr);
    assert!(message.contains("bad.xyz"), "{message}");
    assert_eq!(std::fs::read(&out).expect("read"), b"precious");
}

/// A sphere cloud with exact normals, red above the equator and blue below.
fn two_colour_sphere(path: &Path) {
    use octosurf::core::{PointChunk, PointSchema, ScalarType};
    use octosurf::sample::{sample_points, SampleOptions};
    let shape = Shape::standard("sphere", 1.0).expect("shape");
    let options = SampleOptions {
        count: 30_000,
        seed: 3,
        ..SampleOptions::default()
    };
    let mut cloud: PointChunk = sample_points(&shape, &options).expect("samples");
    cloud.colors = cloud
        .positions
        .iter()
        .map(|p| {
            if p.z > 0.0 {
                [220, 20, 20]
            } else {
                [20, 20, 220]
            }
        })
        .collect();
    let schema = PointSchema {
        position_type: ScalarType::F32,
        normal_type: Some(ScalarType::F32),
        has_colors: true,
        ..PointSchema::default()
    };
    let mut sink = octosurf::io::create_sink(path, &schema, &Default::default()).expect("sink");
    sink.write_vertices(&cloud).expect("write");
    sink.finish().expect("finish");
}

#[test]
fn colours_of_the_samples_reach_the_vertices_near_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("coloured.ply");
    two_colour_sphere(&input);
    let out = dir.path().join("coloured-mesh.ply");
    succeed(
        Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .args(["--quiet", "reconstruct"])
            .arg(&input)
            .arg("-o")
            .arg(&out)
            .args(["--depth", "6", "--colors"]),
    );
    let mesh = octosurf::io::read_mesh(&out).expect("read");
    assert!(mesh.schema.has_colors, "the output has colours");
    assert_eq!(mesh.vertices.colors.len(), mesh.vertices.positions.len());
    let mut checked = 0;
    for (p, c) in mesh.vertices.positions.iter().zip(&mesh.vertices.colors) {
        if p.z > 0.2 {
            assert!(c[0] > 150 && c[2] < 100, "red above: {c:?} at {p}");
            checked += 1;
        } else if p.z < -0.2 {
            assert!(c[2] > 150 && c[0] < 100, "blue below: {c:?} at {p}");
            checked += 1;
        }
    }
    assert!(checked > 1000, "{checked}");
    assert!(check(&mesh).watertight);
}

#[test]
fn asking_for_colours_of_a_job_without_them_is_refused_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("x.ply");
    let result = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["--quiet", "reconstruct", "--depth", "4", "--colors", "-o"])
        .arg(&out)
        .output()
        .expect("runs");
    assert!(!result.status.success());
    let message = String::from_utf8_lossy(&result.stderr);
    assert!(message.contains("no colours"), "{message}");
    assert!(!out.exists());
}

/// The solve options given to `reconstruct` reach the solver: the levels above
/// `--full-depth` are relaxed `--iters` times, `stats.json` records every option, and the
/// linear elements with a Dirichlet boundary still give a closed mesh.
#[test]
fn solver_options_reach_the_solve() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let out = dir.path().join("dt.ply");
    succeed(&mut reconstruct(
        &job,
        &out,
        &[
            "--degree",
            "1",
            "--iters",
            "3",
            "--full-depth",
            "3",
            "--boundary",
            "dirichlet",
            "--samples-per-node",
            "2",
            "--point-weight",
            "2",
        ],
    ));
    let all: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job.join("stats.json")).expect("stats"))
            .expect("json");
    let solver = &all["reconstruct"]["solver"];
    assert_eq!(solver["degree"], "Linear", "{solver}");
    assert_eq!(solver["boundary"], "Dirichlet", "{solver}");
    assert_eq!(solver["iters"], 3, "{solver}");
    assert_eq!(solver["full_depth"], 3, "{solver}");
    assert_eq!(solver["samples_per_node"], 2.0, "{solver}");
    assert_eq!(solver["point_weight"], 2.0, "{solver}");
    let levels = all["reconstruct"]["stages"][2]["counts"]["levels"]
        .as_array()
        .expect("levels");
    for level in levels {
        let depth = level["depth"].as_u64().expect("depth");
        if depth > 3 {
            assert_eq!(level["method"], "gauss-seidel", "{level}");
            assert_eq!(level["iterations"], 3, "{level}");
        } else {
            assert_eq!(level["method"], "cg", "{level}");
        }
    }
    let mesh = octosurf::io::read_mesh(&out).expect("read the output");
    let report = check(&mesh);
    assert!(report.watertight && report.oriented, "{report:?}");
}

/// `octosurf sample SHAPE` with `--noise` (fraction of the box diagonal) into `path`.
fn sample_cloud(shape: &str, points: usize, noise: f64, seed: u64, path: &Path) {
    succeed(
        Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .args(["--quiet", "sample", shape, "-n"])
            .arg(points.to_string())
            .arg("--seed")
            .arg(seed.to_string())
            .arg("--noise")
            .arg(noise.to_string())
            .arg("-o")
            .arg(path),
    );
}

/// Torus and genus-2 clouds, clean and noisy, through the whole pipeline: each mesh is
/// closed, manifold, outward, one component of the expected genus, free of
/// self-intersections (exact predicates), and near the true surface.
#[test]
fn clean_and_noisy_torus_and_double_torus_give_closed_embedded_meshes_of_their_genus() {
    // Bounds in finest cells, about 2-4x the measured means. Depth 6, 40k points: torus
    // 0.005 clean, 0.023 noisy; double torus 0.016 clean, 0.019 noisy (noise σ is about 0.17
    // cells). Depth 7, 100k points, seed 3: the cloud whose flat triangles in one plane of
    // leaf centres once looked self-intersecting (σ about 0.33 cells).
    let cases = [
        ("torus", 1, 0.0, 6, 40_000, 7, 0.04),
        ("torus", 1, 0.002, 6, 40_000, 7, 0.08),
        ("double-torus", 2, 0.0, 6, 40_000, 7, 0.04),
        ("double-torus", 2, 0.002, 6, 40_000, 7, 0.08),
        ("double-torus", 2, 0.002, 7, 100_000, 3, 0.12),
    ];
    for (shape, genus, noise, depth, points, seed, bound) in cases {
        let dir = tempfile::tempdir().expect("tempdir");
        let cloud = dir.path().join("cloud.ply");
        let job = dir.path().join("job");
        let out = dir.path().join("mesh.ply");
        sample_cloud(shape, points, noise, seed, &cloud);
        let mut cmd = reconstruct_at(depth, &job, &out, &[]);
        cmd.arg(&cloud);
        succeed(&mut cmd);
        let mesh = octosurf::io::read_mesh(&out).expect("read the output");
        let what = format!("{shape}, noise {noise}, depth {depth}");
        let report = check(&mesh);
        assert!(
            report.watertight && report.oriented && report.nonmanifold_vertices == 0,
            "{what}: {report:?}"
        );
        assert_eq!(report.components, 1, "{what}: {report:?}");
        assert_eq!(report.genus, Some(genus), "{what}: {report:?}");
        assert!(report.volume.unwrap_or(0.0) > 0.0, "{what}: inward");
        let crossings = octosurf::mesh::self_intersections(&mesh);
        assert_eq!(crossings.pairs, 0, "{what}: {crossings:?}");
        let store = OctreeStore::open(&job.join("octree")).expect("store");
        let cell = store.header().scale / f64::from(1u32 << store.depth());
        let truth = Shape::standard(shape, 1.0).expect("shape");
        let mean = mesh
            .vertices
            .positions
            .iter()
            .map(|p| truth.signed_distance(*p).abs() / cell)
            .sum::<f64>()
            / mesh.vertices.positions.len() as f64;
        eprintln!("{what}: mean {mean:.4} finest cells from the true surface (bound {bound})");
        assert!(mean < bound, "{what}: mean {mean} cells");
    }
}

/// A torus under noise several finest cells deep (σ = 2% of the diagonal, about 2.5 cells
/// at depth 7): the screening must not pin χ to the noisy samples. Each finest node holds one
/// or two samples, whose centroid is off the surface by σ; screened at full weight they
/// opened handles and split the mesh (genus 10-13, 7-9 components for seeds 1-3 and 7 before
/// `poisson/noise.rs` weighed each level's screening samples by how well their centroid is
/// known). One watertight component of genus 1, near the true surface.
#[test]
fn a_torus_under_noise_of_several_cells_keeps_genus_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = dir.path().join("cloud.ply");
    let job = dir.path().join("job");
    let out = dir.path().join("mesh.ply");
    sample_cloud("torus", 30_000, 0.02, 7, &cloud);
    let mut cmd = reconstruct_at(7, &job, &out, &["--normals", "keep"]);
    cmd.arg(&cloud);
    succeed(&mut cmd);
    let mesh = octosurf::io::read_mesh(&out).expect("read the output");
    let report = check(&mesh);
    assert!(
        report.watertight && report.oriented && report.nonmanifold_vertices == 0,
        "{report:?}"
    );
    assert_eq!(report.components, 1, "{report:?}");
    assert_eq!(report.genus, Some(1), "{report:?}");
    let store = OctreeStore::open(&job.join("octree")).expect("store");
    let cell = store.header().scale / f64::from(1u32 << store.depth());
    let truth = Shape::standard("torus", 1.0).expect("shape");
    let mean = mesh
        .vertices
        .positions
        .iter()
        .map(|p| truth.signed_distance(*p).abs() / cell)
        .sum::<f64>()
        / mesh.vertices.positions.len() as f64;
    eprintln!("noisy torus: mean {mean:.4} finest cells from the true surface");
    assert!(mean < 0.9, "mean {mean} cells");
}

/// The default chunks of a deep tree (sized from its levels, `dmc::default_chunk_depth`)
/// give the same bytes as `--chunk-depth 3`, watertight and manifold.
#[test]
fn the_default_chunks_of_a_deep_tree_give_the_bytes_of_coarser_chunks() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = dir.path().join("cloud.ply");
    sample_cloud("sphere", 6000, 0.0, 3, &cloud);
    let job = dir.path().join("job");
    let default = dir.path().join("default.ply");
    succeed(reconstruct_at(10, &job, &default, &[]).arg(&cloud));
    let coarse = dir.path().join("coarse.ply");
    succeed(
        Command::new(env!("CARGO_BIN_EXE_octosurf"))
            .args(["--quiet", "extract", "--chunk-depth", "3", "--job"])
            .arg(&job)
            .arg("-o")
            .arg(&coarse),
    );
    let (a, b) = (
        std::fs::read(&default).expect("default mesh"),
        std::fs::read(&coarse).expect("coarse-chunk mesh"),
    );
    assert!(
        a == b,
        "the meshes differ ({} and {} bytes)",
        a.len(),
        b.len()
    );
    let mesh = octosurf::io::read_mesh(&default).expect("read");
    let report = check(&mesh);
    assert!(report.watertight && report.oriented, "{report:?}");
    assert_eq!(report.components, 1, "{report:?}");
}

/// `reconstruct` hands the solution it solved straight to the extraction (no second build of
/// the hierarchy): the mesh must be the bytes of the three stages run one command each, the
/// extraction loading the solve from the job, with the per-node arrays in scratch files.
#[test]
fn one_reconstruct_writes_the_bytes_of_ingest_solve_and_extract_run_apart() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = dir.path().join("torus.ply");
    sample_cloud("torus", 20_000, 0.0, 5, &cloud);
    let memory = ["--memory", "2M"];
    // The default solve, and one whose fine levels are refined after the cascade.
    for (name, solver) in [
        ("plain", &[][..]),
        ("refined", &["--refine-passes", "1"][..]),
    ] {
        let together = dir.path().join(format!("{name}-together.ply"));
        let job = dir.path().join(format!("{name}-one"));
        let mut cmd = reconstruct_at(7, &job, &together, &memory);
        succeed(cmd.args(solver).arg(&cloud));
        let job = dir.path().join(format!("{name}-apart"));
        let apart = dir.path().join(format!("{name}-apart.ply"));
        let stage = |args: &[&std::ffi::OsStr]| {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_octosurf"));
            succeed(cmd.arg("--quiet").args(args).args(memory));
        };
        stage(&[
            "ingest".as_ref(),
            cloud.as_os_str(),
            "--job".as_ref(),
            job.as_os_str(),
            "--depth".as_ref(),
            "7".as_ref(),
        ]);
        let mut solve: Vec<&std::ffi::OsStr> = vec!["solve".as_ref(), "--job".as_ref()];
        solve.push(job.as_os_str());
        solve.extend(solver.iter().map(|a| std::ffi::OsStr::new(*a)));
        stage(&solve);
        let scratch = job.join("solve").join("scratch");
        stage(&[
            "extract".as_ref(),
            "--job".as_ref(),
            job.as_os_str(),
            "-o".as_ref(),
            apart.as_os_str(),
        ]);
        let (a, b) = (
            std::fs::read(&together).expect("together"),
            std::fs::read(&apart).expect("apart"),
        );
        assert!(a == b, "{name}: reconstruct and the three stages differ");
        let mesh = octosurf::io::read_mesh(&together).expect("read the output");
        let report = check(&mesh);
        assert!(report.watertight && report.oriented, "{name}: {report:?}");
        assert!(
            scratch.is_dir(),
            "{name}: the solve used no scratch folder under 2M"
        );
    }
}
