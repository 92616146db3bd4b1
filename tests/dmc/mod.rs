//! Dual marching cubes: closed, manifold, oriented surfaces of analytic shapes on adaptive
//! octrees built from samples of those shapes; random octrees with random fields; output
//! independent of the chunk depth and the thread count.

mod precision;
mod sparse;
mod stream;
mod trim;

use glam::DVec3;
use octosurf::core::PolyMesh;
use octosurf::dmc::{extract, extract_unsplit, ExtractOptions, ImplicitField};
use octosurf::dmc::{trim, TrimOptions};
use octosurf::mesh::check;
use octosurf::octree::build::{write_store, Frame};
use octosurf::octree::OctreeStore;
use octosurf::sample::{Rng, Shape};

/// A shape's signed distance, with the shape scaled by `1 / stretch` into the unit cube
/// around its centre.
struct ShapeField {
    shape: Shape,
    stretch: f64,
}

impl ShapeField {
    fn new(name: &str, half_extent: f64) -> ShapeField {
        let shape = Shape::standard(name, 1.0).expect("standard shape");
        let b = shape.bounds();
        let extent = (b.max - b.min).max_element() / 2.0;
        ShapeField {
            shape,
            stretch: extent / half_extent,
        }
    }

    fn to_shape(&self, p: DVec3) -> DVec3 {
        (p - DVec3::splat(0.5)) * self.stretch
    }

    /// `n` samples in unit-cube coordinates with normals.
    fn samples(&self, n: usize, seed: u64) -> Vec<(DVec3, DVec3, u16)> {
        let chunk = self.shape.sample(n, &mut Rng::new(seed));
        chunk
            .positions
            .iter()
            .zip(&chunk.normals)
            .map(|(&p, &nrm)| (DVec3::splat(0.5) + p / self.stretch, nrm, 0))
            .collect()
    }
}

impl ImplicitField for ShapeField {
    fn value(&self, p: DVec3) -> f64 {
        self.shape.signed_distance(self.to_shape(p)) / self.stretch
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        self.shape.normal(self.to_shape(p))
    }
}

/// `threshold − Σ exp(−|p − c|² / 2σ²)`: negative inside blobs around the centres.
struct Blobs {
    centres: Vec<(DVec3, f64)>,
    threshold: f64,
}

impl Blobs {
    fn random(rng: &mut Rng) -> Blobs {
        let count = 1 + (rng.next_u64() % 4) as usize;
        let centres = (0..count)
            .map(|_| {
                let c = DVec3::new(
                    rng.range(0.3, 0.7),
                    rng.range(0.3, 0.7),
                    rng.range(0.3, 0.7),
                );
                (c, rng.range(0.03, 0.09))
            })
            .collect();
        Blobs {
            centres,
            threshold: rng.range(0.2, 0.8),
        }
    }
}

impl ImplicitField for Blobs {
    fn value(&self, p: DVec3) -> f64 {
        let sum: f64 = self
            .centres
            .iter()
            .map(|&(c, s)| (-(p - c).length_squared() / (2.0 * s * s)).exp())
            .sum();
        self.threshold - sum
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        self.centres
            .iter()
            .map(|&(c, s)| {
                let g = (-(p - c).length_squared() / (2.0 * s * s)).exp();
                (p - c) * (g / (s * s))
            })
            .sum()
    }
}

fn store_of(points: &[(DVec3, DVec3, u16)], depth: u8) -> (tempfile::TempDir, OctreeStore) {
    let dir = tempfile::tempdir().expect("tempdir");
    write_store(dir.path(), points, depth, &Frame::identity()).expect("write store");
    let store = OctreeStore::open(dir.path()).expect("open store");
    (dir, store)
}

fn options(chunk_depth: u8) -> ExtractOptions {
    ExtractOptions {
        chunk_depth,
        ..ExtractOptions::default()
    }
}

/// Asserts closed, edge- and vertex-manifold, consistently oriented outward; returns genus.
fn assert_closed_manifold(mesh: &PolyMesh, what: &str) -> i64 {
    let r = check(mesh);
    assert_eq!(r.boundary_edges, 0, "{what}: boundary edges {r:?}");
    assert_eq!(r.nonmanifold_edges, 0, "{what}: non-manifold edges {r:?}");
    assert_eq!(
        r.nonmanifold_vertices, 0,
        "{what}: non-manifold vertices {r:?}"
    );
    assert_eq!(r.inconsistent_edges, 0, "{what}: inconsistent edges {r:?}");
    assert_eq!(r.degenerate_faces, 0, "{what}: degenerate faces {r:?}");
    assert_eq!(r.duplicate_faces, 0, "{what}: duplicate faces {r:?}");
    assert_eq!(r.isolated_vertices, 0, "{what}: isolated vertices {r:?}");
    if r.faces > 0 {
        let volume = r.volume.expect("closed oriented mesh has a volume");
        assert!(volume > 0.0, "{what}: faces wind inward (volume {volume})");
    }
    r.genus.unwrap_or(0)
}

fn shape_case(name: &str, depth: u8, points: usize, genus: i64) {
    let field = ShapeField::new(name, 0.36);
    let (_dir, store) = store_of(&field.samples(points, 7), depth);
    let mesh = extract(&store, &field, &options(2)).expect("extract");
    let what = format!("{name} at depth {depth}");
    assert!(
        mesh.faces.len() > 100,
        "{what}: only {} faces",
        mesh.faces.len()
    );
    assert_eq!(assert_closed_manifold(&mesh, &what), genus, "{what}: genus");
    assert_eq!(check(&mesh).components, 1, "{what}: one component");
    let h = 0.5f64.powi(i32::from(depth));
    let worst = mesh
        .vertices
        .positions
        .iter()
        .map(|&p| field.value(p).abs())
        .fold(0.0, f64::max);
    println!("{what}: worst vertex {:.4} finest cells off", worst / h);
    // Linear interpolation of an exact distance between finest leaf centres (measured worst:
    // 0.044 cells, double torus at depth 6).
    assert!(
        worst < 0.1 * h,
        "{what}: a vertex is {} cells off the surface",
        worst / h
    );
}

#[test]
fn sphere_is_closed_genus_0_and_close() {
    shape_case("sphere", 5, 6000, 0);
    shape_case("sphere", 6, 20000, 0);
}

#[test]
fn torus_is_closed_genus_1_and_close() {
    shape_case("torus", 5, 8000, 1);
    shape_case("torus", 6, 30000, 1);
}

#[test]
fn double_torus_is_closed_genus_2_and_close() {
    shape_case("double-torus", 6, 30000, 2);
}

#[test]
fn torus_at_depth_7_is_closed_genus_1() {
    shape_case("torus", 7, 80000, 1);
}

#[test]
fn random_octrees_with_random_fields_are_closed_manifold_oriented() {
    let (surfaces, _) = random_cases(2024, 120);
    assert!(surfaces > 60, "only {surfaces} of 120 cases made a surface");
}

/// The measurement of how often pinches happen before splitting (run with `--ignored`).
#[test]
#[ignore = "a measurement over 2000 random cases; about four minutes in debug"]
fn pinch_frequency_over_2000_random_cases() {
    let (surfaces, pinched) = random_cases(77, 2000);
    println!("{pinched} of {surfaces} surfaces needed vertex splitting");
    assert!(surfaces > 1000);
}

/// Random point sets at random depths, random blob fields, random chunk depths: every output
/// is closed, manifold and oriented. Returns (cases with a surface, cases that were pinched
/// before splitting).
fn random_cases(seed: u64, cases: usize) -> (usize, usize) {
    let mut rng = Rng::new(seed);
    let mut non_empty = 0;
    let mut pinched = 0;
    for case in 0..cases {
        let depth = 2 + (rng.next_u64() % 5) as u8;
        let count = 1 + (rng.next_u64() % 30) as usize;
        let points: Vec<_> = (0..count)
            .map(|_| {
                let p = DVec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                (p, DVec3::Z, 0u16)
            })
            .collect();
        let field = Blobs::random(&mut rng);
        let (_dir, store) = store_of(&points, depth);
        let chunk_depth = (rng.next_u64() % 3) as u8;
        let mesh = extract(&store, &field, &options(chunk_depth)).expect("extract");
        assert_closed_manifold(&mesh, &format!("case {case} (depth {depth})"));
        let raw = check(&extract_unsplit(&store, &field, &options(chunk_depth)).expect("extract"));
        pinched += usize::from(raw.nonmanifold_vertices + raw.nonmanifold_edges > 0);
        non_empty += usize::from(!mesh.faces.is_empty());
    }
    (non_empty, pinched)
}

fn ply_bytes(mesh: &PolyMesh) -> Vec<u8> {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("m.ply");
    octosurf::io::write_mesh(&path, mesh, &Default::default()).expect("write ply");
    std::fs::read(&path).expect("read ply")
}

#[test]
fn chunked_output_equals_unchunked_bytes() {
    let field = ShapeField::new("torus", 0.36);
    let (_dir, store) = store_of(&field.samples(8000, 3), 5);
    let whole = ply_bytes(&extract(&store, &field, &options(0)).expect("extract"));
    for chunk_depth in [1, 2, 3, 5] {
        let chunked = ply_bytes(&extract(&store, &field, &options(chunk_depth)).expect("extract"));
        assert!(
            whole == chunked,
            "chunk depth {chunk_depth} changed the bytes"
        );
    }
}

#[test]
fn one_and_two_threads_give_the_same_bytes() {
    let field = ShapeField::new("double-torus", 0.36);
    let (_dir, store) = store_of(&field.samples(8000, 5), 5);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        let opts = ExtractOptions {
            normals: true,
            ..options(2)
        };
        pool.install(|| ply_bytes(&extract(&store, &field, &opts).expect("extract")))
    };
    assert!(run(1) == run(2), "thread count changed the bytes");
}

#[test]
fn cli_extract_after_ingest_and_solve_gives_a_closed_sphere() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let run = crate::common::octosurf_ok;
    run(&[
        "ingest",
        "synthetic:sphere:20000",
        "--job",
        job_arg,
        "--depth",
        "6",
    ]);
    run(&["solve", "--job", job_arg]);
    let out = dir.path().join("sphere.ply");
    let out_arg = out.to_str().expect("utf-8 path");
    run(&["extract", "--job", job_arg, "-o", out_arg, "--normals"]);
    let mesh = octosurf::io::read_mesh(&out).expect("read output");
    assert!(mesh.faces.len() > 1000, "only {} faces", mesh.faces.len());
    assert_eq!(assert_closed_manifold(&mesh, "poisson sphere"), 0);
    // The synthetic sphere's radius, from the sample bounds: every vertex near it.
    let store = OctreeStore::open(&job.join("octree")).expect("store");
    let b = store.header().input_bounds;
    let centre = (b.min + b.max) / 2.0;
    let radius = (b.max - b.min).max_element() / 2.0;
    let cell = store.header().scale / 64.0;
    let worst = mesh
        .vertices
        .positions
        .iter()
        .map(|p| ((*p - centre).length() - radius).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < cell,
        "a vertex is {} finest cells off the sphere",
        worst / cell
    );
    // Same bytes again with another chunk depth.
    let again = dir.path().join("again.ply");
    run(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        again.to_str().expect("utf-8"),
        "--normals",
        "--chunk-depth",
        "1",
    ]);
    assert!(std::fs::read(&out).expect("read") == std::fs::read(&again).expect("read"));
}

/// Ingests 20,000 points of a sphere at depth 6 into the job `job` and solves it.
fn solved_sphere(job: &str) {
    let ingest = [
        "ingest",
        "synthetic:sphere:20000",
        "--job",
        job,
        "--depth",
        "6",
    ];
    crate::common::octosurf_ok(&ingest);
    crate::common::octosurf_ok(&["solve", "--job", job]);
}

/// A cluster run: contouring tasks `K mod 2`, then component tasks `K mod 2`
/// (`--component-tasks`, which need no solution), then assembly tasks (`--assembly-tasks`,
/// task 1 first, run twice: the same piece) and their finish, gives the bytes of one plain
/// run; a component task before the chunks are contoured fails naming a chunk file, the
/// finish before every piece is there names the missing one.
#[test]
fn cli_contour_and_component_tasks_then_assembly_equal_one_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let run = |args: &[&str]| crate::common::octosurf(args);
    let ok = |args: &[&str]| {
        crate::common::octosurf_ok(args);
    };
    solved_sphere(job_arg);
    let trim = ["--trim", "0.5", "--chunk-depth", "2"];
    let task = |k: &str, components: bool| {
        let mut args = vec!["extract", "--job", job_arg, "--task", k, "--tasks", "2"];
        args.extend(trim);
        if components {
            args.push("--component-tasks");
        }
        args.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let early = run(&task("0", true)
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>());
    assert!(
        !early.status.success(),
        "a component task ran before the chunks"
    );
    let stderr = String::from_utf8_lossy(&early.stderr);
    assert!(stderr.contains(".part"), "{stderr}");
    for components in [false, true] {
        for k in ["0", "1"] {
            ok(&task(k, components)
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>());
        }
    }
    let comp_dir = job.join("extract").join("components");
    let comp_files = std::fs::read_dir(&comp_dir)
        .expect("components folder")
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().ends_with(".comp"))
        })
        .count();
    assert_eq!(comp_files, 64, "one component file per chunk");
    let assembly_task = |k: &str| {
        let mut args = task(k, false);
        args.push("--assembly-tasks".into());
        ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    };
    let tasks_out = dir.path().join("tasks.ply");
    let mut args = vec![
        "extract",
        "--job",
        job_arg,
        "-o",
        tasks_out.to_str().expect("utf-8"),
    ];
    args.extend(trim);
    let pieces = job.join("extract").join("pieces");
    assembly_task("1");
    let first = std::fs::read(pieces.join("piece-1-of-2.bin")).expect("piece 1");
    assembly_task("1");
    assert!(
        std::fs::read(pieces.join("piece-1-of-2.bin")).expect("piece 1") == first,
        "a rerun of an assembly task writes the same piece"
    );
    let early = run(&args);
    let stderr = String::from_utf8_lossy(&early.stderr);
    assert!(
        !early.status.success()
            && stderr.contains("piece-0-of-2.bin")
            && stderr.contains("--task K --tasks 2 --assembly-tasks"),
        "the finish with a piece missing: {stderr}"
    );
    assert!(!tasks_out.exists(), "no output while a piece is missing");
    assembly_task("0");
    ok(&args);
    assert!(!pieces.exists(), "the finish removes the pieces");
    std::fs::remove_dir_all(job.join("extract")).expect("remove extract");
    let plain_out = dir.path().join("plain.ply");
    let mut args = vec![
        "extract",
        "--job",
        job_arg,
        "-o",
        plain_out.to_str().expect("utf-8"),
    ];
    args.extend(trim);
    ok(&args);
    assert!(
        std::fs::read(&tasks_out).expect("read") == std::fs::read(&plain_out).expect("read"),
        "the task-by-task run differs from the plain one"
    );
}

/// Assembly tasks of an untrimmed mesh (`--min-component 0`, 3 tasks run in the order
/// task 2, task 0, task 1) and their finish into a text format (OFF) give the bytes of one
/// process's assembly into the same file.
#[test]
fn cli_assembly_tasks_of_an_untrimmed_mesh_equal_one_run_in_a_text_format() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let ok = |args: &[&str]| {
        crate::common::octosurf_ok(args);
    };
    solved_sphere(job_arg);
    let options = [
        "--min-component",
        "0",
        "--chunk-depth",
        "2",
        "--vertex-normals",
    ];
    for (k, pieces) in [
        ("0", false),
        ("1", false),
        ("2", false),
        ("2", true),
        ("0", true),
        ("1", true),
    ] {
        let mut args = vec!["extract", "--job", job_arg, "--task", k, "--tasks", "3"];
        args.extend(options);
        if pieces {
            args.push("--assembly-tasks");
        }
        ok(&args);
    }
    let extract_to = |name: &str| {
        let out = dir.path().join(name);
        let mut args = vec![
            "extract",
            "--job",
            job_arg,
            "-o",
            out.to_str().expect("utf-8"),
        ];
        args.extend(options);
        ok(&args);
        std::fs::read(&out).expect("read the mesh")
    };
    let from_pieces = extract_to("tasks.off");
    assert!(!job.join("extract").join("pieces").exists());
    let plain = extract_to("plain.off");
    assert!(from_pieces.len() > 10_000, "a real mesh");
    assert!(
        from_pieces == plain,
        "the assembly tasks' mesh differs from one process's"
    );
}

#[test]
fn cli_reconstruct_without_input_meshes_the_builtin_scan_and_resumes_identically() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = dir.path().join("first.ply");
    let run = crate::common::octosurf_ok;
    run(&[
        "reconstruct",
        "-o",
        first.to_str().expect("utf-8"),
        "--depth",
        "5",
    ]);
    let mesh = octosurf::io::read_mesh(&first).expect("read output");
    assert!(mesh.faces.len() > 200, "only {} faces", mesh.faces.len());
    // The built-in input is a virtual scan of the genus-2 double torus.
    assert_eq!(assert_closed_manifold(&mesh, "built-in scan"), 2);
    // With a job: a second run over the finished job writes the same bytes.
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8");
    let second = dir.path().join("second.ply");
    let third = dir.path().join("third.ply");
    run(&[
        "reconstruct",
        "-o",
        second.to_str().expect("utf-8"),
        "--depth",
        "5",
        "--job",
        job_arg,
    ]);
    run(&[
        "reconstruct",
        "-o",
        third.to_str().expect("utf-8"),
        "--depth",
        "5",
        "--job",
        job_arg,
    ]);
    let bytes = std::fs::read(&first).expect("read");
    assert!(
        bytes == std::fs::read(&second).expect("read"),
        "job run differs"
    );
    assert!(
        bytes == std::fs::read(&third).expect("read"),
        "resumed run differs"
    );
}

#[test]
fn trimming_a_half_sampled_sphere_keeps_the_sampled_half_as_an_open_manifold() {
    let field = ShapeField::new("sphere", 0.36);
    let upper: Vec<_> = field
        .samples(16000, 9)
        .into_iter()
        .filter(|(p, _, _)| p.z > 0.5)
        .collect();
    let (_dir, store) = store_of(&upper, 5);
    let opts = ExtractOptions {
        density: true,
        ..options(2)
    };
    let mut mesh = extract(&store, &field, &opts).expect("extract");
    assert_closed_manifold(&mesh, "untrimmed sphere");
    let closed_area = check(&mesh).area;
    assert_eq!(mesh.schema.extras.len(), 1, "a density column");
    // The density is the sampling depth (PoissonRecon's `--density` value): about the same
    // over the sampled half, much lower over the cap the surface closes it with; trim half a
    // level below the sampled half's median.
    let density = &mesh.vertices.extras[0];
    let mut sampled: Vec<f64> = mesh
        .vertices
        .positions
        .iter()
        .zip(density.iter())
        .filter(|(p, _)| p.z > 0.7)
        .map(|(_, &d)| d)
        .collect();
    sampled.sort_by(f64::total_cmp);
    let typical = sampled[sampled.len() / 2];
    let cap = density
        .iter()
        .zip(&mesh.vertices.positions)
        .filter(|(_, p)| p.z < 0.3)
        .map(|(&d, _)| d)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        typical > cap + 1.0,
        "sampled depth {typical}, the cap's highest {cap}"
    );
    let report = trim(
        &mut mesh,
        &TrimOptions {
            threshold: Some(typical - 0.5),
            min_island: 0.01,
            min_component: 0.0,
        },
    )
    .expect("trim");
    assert!(report.low_density_faces > 0);
    let r = check(&mesh);
    assert!(r.boundary_edges > 0, "the trimmed mesh is open");
    assert_eq!(r.nonmanifold_edges, 0);
    assert_eq!(r.nonmanifold_vertices, 0);
    assert_eq!(r.inconsistent_edges, 0);
    assert_eq!(r.isolated_vertices, 0);
    assert_eq!(r.components, 1, "{r:?}");
    let ratio = r.area / closed_area;
    assert!((0.4..0.65).contains(&ratio), "kept {ratio} of the area");
    let cell = 1.0 / 32.0;
    assert!(
        mesh.vertices
            .positions
            .iter()
            .all(|p| p.z > 0.5 - 1.5 * cell),
        "a vertex of the unsampled half survived"
    );
    // The density column survives a PLY round trip.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("trimmed.ply");
    octosurf::io::write_mesh(&path, &mesh, &Default::default()).expect("write");
    let back = octosurf::io::read_mesh(&path).expect("read");
    assert_eq!(
        back.schema.extras.first().map(|e| e.0.as_str()),
        Some("density")
    );
    assert_eq!(back.faces.len(), mesh.faces.len());
}

/// `Solution::value_at_cell_centre` (the tables of `poisson::fast_eval`) against
/// `value_in_node` and `value` at every node's centre and at the centres of every absent child
/// of a node with children (virtual leaves, evaluated through the parent), for both degrees
/// and all boundaries: the same bits; and `value_in_node_fast` against `value_in_node` at
/// points around those centres.
#[test]
fn centre_values_are_value_in_node_bit_for_bit() {
    use octosurf::poisson::{self, Boundary, Degree, PoissonParams};
    let field = ShapeField::new("torus", 0.36);
    let (_dir, store) = store_of(&field.samples(6000, 3), 6);
    for (degree, boundary) in [
        (Degree::Quadratic, Boundary::Neumann),
        (Degree::Quadratic, Boundary::Dirichlet),
        (Degree::Linear, Boundary::Free),
    ] {
        let params = PoissonParams {
            degree,
            boundary,
            ..PoissonParams::default()
        };
        let solution = poisson::solve(&store, &params).expect("solves");
        let mut checked = 0usize;
        for depth in 0..=store.depth() {
            for (i, node) in store.level(depth).iter().enumerate() {
                let mut cells = vec![(depth, node.key)];
                if depth < store.depth() {
                    cells.extend((0..8).map(|o| node.key.child(o)).filter_map(|k| {
                        store.find(depth + 1, k).is_none().then_some((depth + 1, k))
                    }));
                }
                for (cell_depth, key) in cells {
                    let coords = key.coords();
                    let size = 0.5f64.powi(i32::from(cell_depth));
                    let p = coords.map(|c| (f64::from(c) + 0.5) * size);
                    let fast = solution.value_at_cell_centre(cell_depth, coords, depth, i as u32);
                    let slow = solution.value_in_node(depth, i as u32, p);
                    assert_eq!(
                        fast.to_bits(),
                        slow.to_bits(),
                        "{degree:?}/{boundary:?}: cell {coords:?} of depth {cell_depth} in node {i} of depth {depth}: {fast} vs {slow}"
                    );
                    assert_eq!(fast.to_bits(), solution.value(p).to_bits());
                    // Any point of the node, as the crossings' refinement asks.
                    let q = p.map(|c| c + 0.3 * size * (c * 97.0).sin());
                    let inside = (0..3).all(|a| {
                        let lo = f64::from(node.key.coords()[a]) * 0.5f64.powi(i32::from(depth));
                        q[a] >= lo && q[a] < lo + 0.5f64.powi(i32::from(depth))
                    });
                    if inside {
                        assert_eq!(
                            solution.value_in_node_fast(depth, i as u32, q).to_bits(),
                            solution.value_in_node(depth, i as u32, q).to_bits(),
                            "{degree:?}/{boundary:?}: {q:?} in node {i} of depth {depth}"
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 10_000, "only {checked} centres");
    }
}

/// Every node's cell and every virtual leaf's (an absent child of a node with children), as
/// `(cell depth, cell coordinates, node depth, node index)`: the cells extraction evaluates.
fn centre_cells(store: &OctreeStore) -> Vec<(u8, [u32; 3], u8, u32)> {
    let mut cells = Vec::new();
    for depth in 0..=store.depth() {
        for (i, node) in store.level(depth).iter().enumerate() {
            cells.push((depth, node.key.coords(), depth, i as u32));
            if depth < store.depth() {
                for o in 0..8 {
                    let k = node.key.child(o);
                    if store.find(depth + 1, k).is_none() {
                        cells.push((depth + 1, k.coords(), depth, i as u32));
                    }
                }
            }
        }
    }
    cells
}

/// `CentreEvaluator` (the coarse levels as one polynomial per node) against `value_in_node`
/// at every node's centre and every virtual leaf's, for both degrees and all boundaries:
/// equal within rounding; and the same bits whatever the order of the questions (a cell's
/// value depends on the cell alone, so every chunk agrees on a shared leaf).
#[test]
fn centre_evaluator_is_value_in_node_within_rounding_in_any_order() {
    use octosurf::poisson::{self, Boundary, Degree, PoissonParams};
    let field = ShapeField::new("torus", 0.36);
    let (_dir, store) = store_of(&field.samples(6000, 3), 6);
    for (degree, boundary) in [
        (Degree::Quadratic, Boundary::Neumann),
        (Degree::Quadratic, Boundary::Dirichlet),
        (Degree::Quadratic, Boundary::Free),
        (Degree::Linear, Boundary::Free),
    ] {
        let params = PoissonParams {
            degree,
            boundary,
            ..PoissonParams::default()
        };
        let solution = poisson::solve(&store, &params).expect("solves");
        let cells = centre_cells(&store);
        let mut forward = solution.centre_evaluator();
        let values: Vec<f64> = cells
            .iter()
            .map(|&(cd, c, d, n)| forward.value(cd, c, d, n))
            .collect();
        let mut backward = solution.centre_evaluator();
        let mut worst = 0.0f64;
        for (&(cd, c, d, n), &v) in cells.iter().zip(&values).rev() {
            assert_eq!(backward.value(cd, c, d, n).to_bits(), v.to_bits());
            let p = c.map(|x| (f64::from(x) + 0.5) * 0.5f64.powi(i32::from(cd)));
            let exact = solution.value_in_node(d, n, p);
            worst = worst.max((v - exact).abs());
            assert!(
                (v - exact).abs() <= 1e-12 * exact.abs().max(1.0),
                "{degree:?}/{boundary:?}: cell {c:?} of depth {cd} in node {n} of depth {d}: {v} vs {exact}"
            );
        }
        assert!(cells.len() > 10_000, "only {} centres", cells.len());
        println!("{degree:?}/{boundary:?}: largest difference {worst:e}");
    }
}

/// `CentreEvaluator` over a solution whose rings are derived on demand (scratch files with
/// no room for rings: every level but the root derives its rings from its parent's, and the
/// evaluator caches them) gives the bits of the same solution with every ring stored, in
/// either order of the questions.
#[test]
fn centre_evaluator_with_derived_rings_is_the_stored_rings_bit_for_bit() {
    use octosurf::poisson::{PoissonParams, PoissonSolver, Scratch, TreeInput};
    let field = ShapeField::new("torus", 0.36);
    let (_dir, store) = store_of(&field.samples(6000, 3), 6);
    let input = TreeInput::from_store(&store);
    let params = PoissonParams::default();
    let solve = |scratch: Scratch| {
        let mut solver = PoissonSolver::new_in(&input, &params, scratch).expect("set up");
        while solver.next_level().is_some() {
            solver.solve_next_level().expect("level");
        }
        solver.finish(&input)
    };
    let stored = solve(Scratch::in_memory());
    let files = tempfile::tempdir().expect("tempdir");
    let derived = solve(Scratch::files(files.path(), 0).expect("scratch"));
    let cells = centre_cells(&store);
    let mut from_stored = stored.centre_evaluator();
    let mut from_derived = derived.centre_evaluator();
    let values: Vec<u64> = cells
        .iter()
        .map(|&(cd, c, d, n)| from_stored.value(cd, c, d, n).to_bits())
        .collect();
    for (&(cd, c, d, n), &v) in cells.iter().zip(&values) {
        assert_eq!(
            from_derived.value(cd, c, d, n).to_bits(),
            v,
            "cell {c:?} of depth {cd}"
        );
    }
    let mut backward = derived.centre_evaluator();
    for (&(cd, c, d, n), &v) in cells.iter().zip(&values).rev() {
        assert_eq!(
            backward.value(cd, c, d, n).to_bits(),
            v,
            "cell {c:?} of depth {cd}"
        );
    }
    assert!(cells.len() > 10_000, "only {} centres", cells.len());
}

/// `DualGrid::chunk_box` is the box of `DualGrid::chunk_leaves` (or `None` when there are
/// none) for every chunk of random adaptive octrees at every chunk depth, and
/// `DualGrid::occupied_chunks` lists exactly the chunks with leaves.
#[test]
fn chunk_boxes_bound_the_chunk_leaves() {
    use octosurf::dmc::DualGrid;
    let mut rng = Rng::new(99);
    let mut boxes = 0;
    for _ in 0..40 {
        let depth = 2 + (rng.next_u64() % 4) as u8;
        let count = 1 + (rng.next_u64() % 30) as usize;
        let points: Vec<_> = (0..count)
            .map(|_| {
                let p = DVec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                (p, DVec3::Z, 0u16)
            })
            .collect();
        let (_dir, store) = store_of(&points, depth);
        let grid = DualGrid::new(&store);
        for chunk_depth in 0..=depth.min(3) {
            let occupied = grid.occupied_chunks(chunk_depth);
            for chunk in 0..grid.chunk_count(chunk_depth) {
                let leaves = grid.chunk_leaves(chunk_depth, chunk);
                assert_eq!(
                    occupied.binary_search(&chunk).is_ok(),
                    !leaves.is_empty(),
                    "depth {depth}, chunk {chunk} of depth {chunk_depth}: listed as occupied?"
                );
                let expected = leaves.first().map(|first| {
                    let mut lo = first.min_corner(depth);
                    let mut hi = lo;
                    for leaf in &leaves {
                        let (min, span) = (leaf.min_corner(depth), leaf.span(depth));
                        for a in 0..3 {
                            lo[a] = lo[a].min(min[a]);
                            hi[a] = hi[a].max(min[a] + span);
                        }
                    }
                    (lo, hi)
                });
                assert_eq!(
                    grid.chunk_box(chunk_depth, chunk),
                    expected,
                    "depth {depth}, chunk {chunk} of depth {chunk_depth}"
                );
                boxes += usize::from(expected.is_some());
            }
        }
    }
    assert!(boxes > 500, "only {boxes} non-empty chunks");
}

/// The command that failed with "chunk 131800: a face uses vertex …, which chunk 131835 does
/// not list" after 4.5 minutes: 100 points at depth 12 give one closed sphere, the same
/// bytes with chunks of depth 4 (at most 8^4 = 4,096, within `dmc::MIN_CHUNK_LIMIT`) as
/// with the default (sized to the sparse tree), and a
/// chunk depth deeper than the tree is refused with a message naming the limit.
#[test]
fn cli_sparse_cloud_at_depth_12_reconstructs_a_closed_sphere_in_any_chunking() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let out = dir.path().join("s.ply");
    let out_arg = out.to_str().expect("utf-8 path");
    let run = crate::common::octosurf_ok;
    run(&[
        "reconstruct",
        "synthetic:sphere:100",
        "--depth",
        "12",
        "--job",
        job_arg,
        "-o",
        out_arg,
    ]);
    let mesh = octosurf::io::read_mesh(&out).expect("read output");
    assert_eq!(assert_closed_manifold(&mesh, "100 points at depth 12"), 0);
    assert_eq!(check(&mesh).components, 1);
    let again = dir.path().join("again.ply");
    let again_arg = again.to_str().expect("utf-8 path");
    run(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        again_arg,
        "--chunk-depth",
        "4",
    ]);
    assert!(std::fs::read(&out).expect("read") == std::fs::read(&again).expect("read"));
    let deep = crate::common::octosurf(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        again_arg,
        "--chunk-depth",
        "13",
    ]);
    let said = String::from_utf8_lossy(&deep.stderr);
    assert!(!deep.status.success());
    assert!(
        said.contains("--chunk-depth 13") && said.contains("(12)"),
        "{said}"
    );
}

/// The deepest supported depth, 19 (`octree::record::MAX_BUILD_DEPTH`: the ingest closure
/// packs a parent key and its child mask in 64 bits), reconstructs a sparse cloud to one
/// closed sphere; depth 20 is refused with a message naming the maximum.
#[test]
fn cli_the_deepest_supported_depth_reconstructs_and_one_deeper_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let out = dir.path().join("s.ply");
    let out_arg = out.to_str().expect("utf-8 path");
    let deepest = octosurf::octree::record::MAX_BUILD_DEPTH.to_string();
    assert_eq!(deepest, "19");
    crate::common::octosurf_ok(&[
        "-q",
        "reconstruct",
        "synthetic:sphere:100",
        "--depth",
        &deepest,
        "--job",
        job_arg,
        "-o",
        out_arg,
    ]);
    let mesh = octosurf::io::read_mesh(&out).expect("read output");
    assert_eq!(assert_closed_manifold(&mesh, "100 points at depth 19"), 0);
    assert_eq!(check(&mesh).components, 1);
    let deeper = crate::common::octosurf(&[
        "ingest",
        "synthetic:sphere:100",
        "--depth",
        "20",
        "--job",
        dir.path().join("deeper").to_str().expect("utf-8"),
    ]);
    let said = String::from_utf8_lossy(&deeper.stderr);
    assert!(!deeper.status.success());
    assert!(said.contains("20") && said.contains("19"), "{said}");
}

/// An asked chunk depth that would make more chunk files than the tree warrants
/// (`dmc::chunk_count_limit`: 4,096, or 8 × the default depth's chunks) is refused before
/// any chunk is written, with a message naming the option, the value, the count, the limit
/// and the deepest depth within it, which is right: its chunks fit, one deeper do not.
#[test]
fn cli_a_chunk_depth_with_too_many_chunks_is_refused_naming_the_deepest_that_fits() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let out = dir.path().join("mesh.ply");
    let out_arg = out.to_str().expect("utf-8 path");
    let cloud = "synthetic:sphere:5000";
    crate::common::octosurf_ok(&["-q", "ingest", cloud, "--job", job_arg, "--depth", "7"]);
    crate::common::octosurf_ok(&["-q", "solve", "--job", job_arg]);
    let run = crate::common::octosurf(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        out_arg,
        "--chunk-depth",
        "7",
    ]);
    let said = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "{said}");
    let paths = octosurf::job::JobDir::new(&job);
    let store = octosurf::octree::OctreeStore::open(&paths.store()).expect("store");
    let limit = octosurf::dmc::chunk_count_limit(&store);
    assert!(
        said.contains("--chunk-depth 7: at least ")
            && said.contains(&format!("more than the {limit} allowed")),
        "{said}"
    );
    let deepest: u8 = said
        .split("give --chunk-depth ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no depth suggested: {said}"));
    let grid = octosurf::dmc::DualGrid::new(&store);
    assert!(
        grid.occupied_chunks(deepest).len() as u64 <= limit,
        "{said}"
    );
    assert!(
        grid.occupied_chunks(deepest + 1).len() as u64 > limit,
        "{said}"
    );
    assert!(!out.exists(), "a refused extraction wrote its output");
    let chunks = std::fs::read_dir(paths.extract_dir()).map_or(0, |d| {
        d.flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with("chunk-"))
            .count()
    });
    assert_eq!(chunks, 0, "a refused extraction wrote chunk files");
}
