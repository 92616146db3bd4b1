//! The screened Poisson solve end to end on clouds built in code: spheres and tori with exact
//! normals written into real stores by the reference builder, checked against the true
//! surfaces, a direct solve of the same system, and thread-count determinism.

use glam::DVec3;
use octosurf::octree::build::{write_store, Frame};
use octosurf::octree::OctreeStore;
use octosurf::poisson::{self, Boundary, Degree, PoissonParams, Solution};

/// A small deterministic generator (xorshift64*), uniform in [0, 1).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next().max(1e-300), self.next());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

const CENTRE: DVec3 = DVec3::new(0.5, 0.5, 0.5);

/// `n` points uniformly on the sphere of radius `r` about the centre, with outward normals.
fn sphere(n: usize, r: f64, seed: u64) -> Vec<(DVec3, DVec3)> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let d = DVec3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            (CENTRE + d * r, d)
        })
        .collect()
}

/// `n` points uniformly (by area) on the torus of radii `big`, `small` about the centre
/// (axis z), with outward normals.
fn torus(n: usize, big: f64, small: f64, seed: u64) -> Vec<(DVec3, DVec3)> {
    let mut rng = Rng(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let u = rng.next() * std::f64::consts::TAU;
        let v = rng.next() * std::f64::consts::TAU;
        // Area density ∝ big + small·cos v: accept by rejection.
        if rng.next() * (big + small) > big + small * v.cos() {
            continue;
        }
        let ring = DVec3::new(u.cos(), u.sin(), 0.0);
        let normal = ring * v.cos() + DVec3::Z * v.sin();
        out.push((CENTRE + ring * big + normal * small, normal));
    }
    out
}

/// The store of `points` at `depth`, in a temporary folder.
fn store_of(points: &[(DVec3, DVec3)], depth: u8) -> (tempfile::TempDir, OctreeStore) {
    let dir = tempfile::tempdir().expect("temp dir");
    let tagged: Vec<(DVec3, DVec3, u16)> = points.iter().map(|&(p, n)| (p, n, 0)).collect();
    write_store(dir.path(), &tagged, depth, &Frame::identity()).expect("store written");
    let store = OctreeStore::open(dir.path()).expect("store opens");
    (dir, store)
}

/// Mean and max of `|χ(p) − iso| / |∇χ(p)|` over `points`, in finest cells.
fn surface_error(solution: &Solution, points: &[(DVec3, DVec3)]) -> (f64, f64) {
    let cell = (-f64::from(solution.depth())).exp2();
    let iso = solution.iso_value();
    let errors: Vec<f64> = points
        .iter()
        .map(|(p, _)| {
            let (v, g) = solution.value_gradient(p.to_array());
            let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            (v - iso).abs() / len / cell
        })
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let max = errors.iter().cloned().fold(0.0, f64::max);
    (mean, max)
}

#[test]
fn sphere_zero_set_lies_near_the_true_surface_and_inside_is_above_iso() {
    let points = sphere(30_000, 0.3, 7);
    let (_dir, store) = store_of(&points, 6);
    let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let iso = solution.iso_value();
    assert!(solution.value([0.5, 0.5, 0.5]) > iso);
    assert!(solution.value([0.05, 0.5, 0.5]) < iso);
    let (mean, max) = surface_error(&solution, &sphere(2000, 0.3, 99));
    eprintln!("sphere depth 6: mean {mean:.4} max {max:.4} cells");
    assert!(mean < 0.1 && max < 0.5, "mean {mean} max {max}");
}

/// `max |a − b|` over `points`, relative to the spread of `b` over them.
fn relative_difference(a: &Solution, b: &Solution, points: &[(DVec3, DVec3)]) -> f64 {
    let (mut diff, mut lo, mut hi) = (0.0f64, f64::MAX, f64::MIN);
    for (p, _) in points {
        let (va, vb) = (a.value(p.to_array()), b.value(p.to_array()));
        diff = diff.max((va - vb).abs());
        lo = lo.min(vb);
        hi = hi.max(vb);
    }
    diff / (hi - lo)
}

/// A sphere plus, in every finest cell, two samples with opposite normals at the cell centre
/// (their normals cancel), so that every level of the tree is full.
fn full_tree_cloud(depth: u8) -> Vec<(DVec3, DVec3)> {
    let mut points = sphere(3000, 0.3, 3);
    let n = 1u32 << depth;
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let c = (DVec3::new(f64::from(x), f64::from(y), f64::from(z)) + 0.5) / f64::from(n);
                points.push((c, DVec3::X));
                points.push((c, -DVec3::X));
            }
        }
    }
    points
}

/// The reference: only the finest level, solved by CG to 1e-12 from zero (on a full tree its
/// space contains every coarser level's, so this is the minimiser of the same energy).
fn finest_level_direct(store: &OctreeStore, params: &PoissonParams) -> Solution {
    let input = poisson::TreeInput::from_store(store);
    let direct = PoissonParams {
        full_depth: store.depth(),
        cg_tolerance: 1e-12,
        cg_max_iters: 10_000,
        ..params.clone()
    };
    let mut solver = poisson::PoissonSolver::new(&input, &direct).expect("solver");
    while solver.next_level() != Some(store.depth()) {
        let d = solver.next_level().expect("levels left");
        let zeros = vec![0.0; solver.tree().len(d)];
        let report = poisson::LevelReport {
            depth: d,
            nodes: zeros.len() as u64,
            nonzeros: 0,
            rows_on_disk: false,
            method: "none".into(),
            iterations: 0,
            residual_before: 0.0,
            residual_after: 0.0,
            ..Default::default()
        };
        solver.restore_next_level(zeros, report).expect("restores");
    }
    solver.solve_next_level().expect("solves");
    solver.finish(&input)
}

#[test]
fn cascadic_solution_matches_a_direct_solve_on_a_full_tree() {
    let depth = 4;
    let (_dir, store) = store_of(&full_tree_cloud(depth), depth);
    for d in 0..=depth {
        assert_eq!(store.level(d).len(), 1 << (3 * d), "level {d} is full");
    }
    let probe = sphere(500, 0.3, 11);
    let params = PoissonParams::default();
    let direct = finest_level_direct(&store, &params);
    // Every level by CG: the cascade ends in the same minimiser.
    let all_cg = poisson::solve(
        &store,
        &PoissonParams {
            full_depth: depth,
            cg_tolerance: 1e-12,
            ..params.clone()
        },
    )
    .expect("solves");
    let exact = relative_difference(&all_cg, &direct, &probe);
    assert!(
        exact < 1e-8,
        "all-CG cascade differs from the direct solve by {exact}"
    );
    // CG to depth 2, then 8 Gauss–Seidel sweeps at depths 3 and 4.
    let cascadic = poisson::solve(
        &store,
        &PoissonParams {
            full_depth: 2,
            ..params.clone()
        },
    )
    .expect("solves");
    let approx = relative_difference(&cascadic, &direct, &probe);
    // More sweeps converge to the direct solution.
    let longer = poisson::solve(
        &store,
        &PoissonParams {
            full_depth: 2,
            iters: 64,
            ..params.clone()
        },
    )
    .expect("solves");
    let closer = relative_difference(&longer, &direct, &probe);
    eprintln!("full tree depth 4: all-CG {exact:.2e}, cascadic 8 sweeps {approx:.2e}, 64 sweeps {closer:.2e} of the range");
    assert!(
        approx < 3e-2,
        "cascadic differs from the direct solve by {approx}"
    );
    assert!(
        closer < approx / 4.0,
        "64 sweeps {closer} vs 8 sweeps {approx}"
    );
    assert!((cascadic.iso_value() - direct.iso_value()).abs() < 3e-2);
}

#[test]
fn results_are_bit_identical_with_one_and_two_threads() {
    let (_dir, store) = store_of(&torus(8000, 0.25, 0.1, 5), 5);
    let params = PoissonParams {
        full_depth: 3,
        ..PoissonParams::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| poisson::solve(&store, &params).expect("solves"))
    };
    let (one, two) = (run(1), run(2));
    for d in 0..=store.depth() {
        let a: Vec<u64> = one.coefficients(d).iter().map(|v| v.to_bits()).collect();
        let b: Vec<u64> = two.coefficients(d).iter().map(|v| v.to_bits()).collect();
        assert_eq!(a, b, "level {d} differs between 1 and 2 threads");
    }
    assert_eq!(one.iso_value().to_bits(), two.iso_value().to_bits());
}

#[test]
fn torus_zero_set_is_close_and_every_level_reduces_its_residual() {
    let (_dir, store) = store_of(&torus(40_000, 0.25, 0.1, 21), 6);
    let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let (mean, max) = surface_error(&solution, &torus(2000, 0.25, 0.1, 77));
    eprintln!("torus depth 6: mean {mean:.4} max {max:.4} cells");
    assert!(mean < 0.1 && max < 0.5, "mean {mean} max {max}");
    let iso = solution.iso_value();
    assert!(solution.value([0.75, 0.5, 0.5]) > iso, "inside the tube");
    assert!(solution.value([0.5, 0.5, 0.5]) < iso, "the hole is outside");
    for r in solution.reports() {
        if r.residual_before > 1e-12 {
            assert!(
                r.residual_after < 0.5 * r.residual_before,
                "level {} residual {} -> {}",
                r.depth,
                r.residual_before,
                r.residual_after
            );
        }
    }
}

/// Mean distance estimate `|χ(s) − iso| / |∇χ(s)|` at `points`, in finest cells.
fn mean_distance_to(solution: &Solution, points: &[(DVec3, DVec3)]) -> f64 {
    surface_error(solution, points).0
}

#[test]
fn screening_pulls_the_surface_toward_noisy_samples() {
    let depth = 5;
    let cell = (-f64::from(depth)).exp2();
    let mut rng = Rng(17);
    let noisy: Vec<(DVec3, DVec3)> = sphere(15_000, 0.3, 13)
        .into_iter()
        .map(|(p, n)| (p + n * (rng.normal() * 0.5 * cell), n))
        .collect();
    let (_dir, store) = store_of(&noisy, depth);
    let screened = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let plain = poisson::solve(
        &store,
        &PoissonParams {
            point_weight: 0.0,
            ..PoissonParams::default()
        },
    )
    .expect("solves");
    let (with, without) = (
        mean_distance_to(&screened, &noisy),
        mean_distance_to(&plain, &noisy),
    );
    eprintln!(
        "noisy sphere: mean distance to samples {with:.4} (α = 4) vs {without:.4} (α = 0) cells"
    );
    assert!(
        with < 0.95 * without,
        "screened {with} vs unscreened {without}"
    );
}

#[test]
fn degree_one_and_other_boundaries_still_find_the_sphere() {
    let points = sphere(12_000, 0.3, 1);
    let (_dir, store) = store_of(&points, 5);
    let probe = sphere(500, 0.3, 2);
    for (degree, boundary, bound) in [
        (Degree::Linear, Boundary::Neumann, 0.35),
        (Degree::Quadratic, Boundary::Dirichlet, 0.1),
        (Degree::Quadratic, Boundary::Free, 0.1),
    ] {
        let params = PoissonParams {
            degree,
            boundary,
            ..PoissonParams::default()
        };
        let solution = poisson::solve(&store, &params).expect("solves");
        let (mean, max) = surface_error(&solution, &probe);
        eprintln!("{degree:?} {boundary:?}: mean {mean:.4} max {max:.4} cells");
        assert!(mean < bound, "{degree:?} {boundary:?}: mean {mean}");
        assert!(solution.value([0.5, 0.5, 0.5]) > solution.iso_value());
    }
}

#[test]
fn unusable_parameters_are_refused() {
    let (_dir, store) = store_of(&sphere(500, 0.3, 4), 3);
    for params in [
        PoissonParams {
            point_weight: -1.0,
            ..PoissonParams::default()
        },
        PoissonParams {
            samples_per_node: 0.0,
            ..PoissonParams::default()
        },
        PoissonParams {
            point_weight: f64::NAN,
            ..PoissonParams::default()
        },
    ] {
        let error = poisson::solve(&store, &params).expect_err("refused");
        // The library names the parameter's field, not a command-line flag.
        let said = error.to_string();
        assert!(
            (said.contains("point_weight") || said.contains("samples_per_node"))
                && !said.contains("--"),
            "{error}"
        );
    }
}

/// A job folder holding the store of a 6000-point sphere at depth 5 (not solved).
fn sphere_job_of_depth_5() -> tempfile::TempDir {
    let job = tempfile::tempdir().expect("temp dir");
    let tagged: Vec<(DVec3, DVec3, u16)> = sphere(6000, 0.3, 8)
        .into_iter()
        .map(|(p, n)| (p, n, 0))
        .collect();
    write_store(&job.path().join("octree"), &tagged, 5, &Frame::identity()).expect("store");
    job
}

#[test]
fn a_killed_job_solve_resumes_at_its_level_with_identical_results() {
    let job = sphere_job_of_depth_5();
    let params = PoissonParams {
        full_depth: 3,
        ..PoissonParams::default()
    };
    let first = poisson::solve_job(job.path(), &params, None, |_, _| {}).expect("solves");
    // Pretend the process died while solving level 4: the state says 4 levels are done.
    let dir = poisson::SolveDir::in_job(job.path());
    let mut state = dir.load_state().expect("state saved");
    assert_eq!(state.levels_done, 6);
    state.levels_done = 4;
    state.reports.truncate(4);
    dir.save_state(&state).expect("state rewritten");
    std::fs::remove_file(dir.level_path(5)).expect("level 5 removed");
    let mut restored = Vec::new();
    let second = poisson::solve_job(job.path(), &params, Some(1 << 16), |r, was_restored| {
        restored.push((r.depth, was_restored));
    })
    .expect("resumes");
    let expect: Vec<(u8, bool)> = (0..6).map(|d| (d, d < 4)).collect();
    assert_eq!(restored, expect);
    // The resumed run had a 64 KiB budget: its per-node arrays went to scratch files in
    // solve/scratch/ (held by the solution), which are gone once it is dropped, and the
    // results are unchanged.
    let scratch = dir.root().join("scratch");
    let held = std::fs::read_dir(&scratch).expect("scratch folder").count();
    assert!(
        held > 0,
        "a budgeted solve keeps its big arrays in scratch files"
    );
    for d in 0..=5 {
        assert_eq!(first.coefficients(d), second.coefficients(d), "level {d}");
    }
    drop(second);
    let left: Vec<_> = std::fs::read_dir(&scratch)
        .expect("list")
        .flatten()
        .collect();
    assert!(left.is_empty(), "scratch files left behind: {left:?}");
    // Other parameters do not reuse the saved levels.
    let mut fresh = Vec::new();
    let other = PoissonParams {
        iters: 3,
        ..params.clone()
    };
    poisson::solve_job(job.path(), &other, None, |_, was_restored| {
        fresh.push(was_restored)
    })
    .expect("solves");
    assert!(fresh.iter().all(|r| !r));
}

#[test]
fn the_solve_verb_writes_levels_and_stats_into_the_job() {
    let job = tempfile::tempdir().expect("temp dir");
    let tagged: Vec<(DVec3, DVec3, u16)> = sphere(3000, 0.3, 9)
        .into_iter()
        .map(|(p, n)| (p, n, 0))
        .collect();
    write_store(&job.path().join("octree"), &tagged, 4, &Frame::identity()).expect("store");
    let dir = job.path().to_string_lossy().into_owned();
    let out = crate::common::octosurf(&["solve", "--job", &dir, "--iters", "4", "--quiet"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job.path().join("stats.json")).expect("stats"))
            .expect("json");
    let levels = stats["solve"]["levels"].as_array().expect("levels");
    assert_eq!(levels.len(), 5);
    assert!(job.path().join("solve/level-04.coef").is_file());
    // Run again, it solves nothing: the first run's figures stay, the rerun's go beside them.
    crate::common::octosurf_ok(&["solve", "--job", &dir, "--iters", "4", "--quiet"]);
    let again: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job.path().join("stats.json")).expect("stats"))
            .expect("json");
    assert_eq!(again["solve"], stats["solve"]);
    assert_eq!(stats["solve"]["levels_resumed"], 0);
    assert_eq!(again["solve_rerun"]["levels_resumed"], 5);
    let bad = crate::common::octosurf(&["solve", "--job", &dir, "--point-weight", "-2"]);
    assert!(!bad.status.success());
}

/// The accuracy target at depth 8 (too slow for debug; run with
/// `cargo test --release --test tests poisson::depth_8 -- --ignored --nocapture`).
#[test]
#[ignore = "release-mode accuracy run at depth 8"]
fn depth_8_sphere_and_torus_zero_sets_lie_within_a_quarter_cell() {
    for (name, cloud, probe) in [
        ("sphere", sphere(600_000, 0.3, 31), sphere(5000, 0.3, 32)),
        (
            "torus",
            torus(600_000, 0.25, 0.1, 33),
            torus(5000, 0.25, 0.1, 34),
        ),
    ] {
        let (_dir, store) = store_of(&cloud, 8);
        let start = std::time::Instant::now();
        let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
        let seconds = start.elapsed().as_secs_f64();
        let (mean, max) = surface_error(&solution, &probe);
        eprintln!("{name} depth 8: mean {mean:.4} max {max:.4} cells, solve {seconds:.1}s");
        for r in solution.reports() {
            eprintln!(
                "  level {}: {} nodes {} residual {:.3e} -> {:.3e} {:.2}s",
                r.depth, r.nodes, r.method, r.residual_before, r.residual_after, r.seconds
            );
        }
        assert!(mean < 0.25 && max < 0.5, "{name}: mean {mean} max {max}");
    }
}

/// Points on the faces of the box `lo..hi` (area-uniform), with outward normals.
fn thin_box(n: usize, lo: DVec3, hi: DVec3, seed: u64) -> Vec<(DVec3, DVec3)> {
    let mut rng = Rng(seed);
    let size = hi - lo;
    let areas = [size.y * size.z, size.x * size.z, size.x * size.y];
    let total = 2.0 * (areas[0] + areas[1] + areas[2]);
    (0..n)
        .map(|_| {
            let mut pick = rng.next() * total;
            let mut axis = 0;
            while axis < 2 && pick >= 2.0 * areas[axis] {
                pick -= 2.0 * areas[axis];
                axis += 1;
            }
            let upper = pick >= areas[axis];
            let mut p = lo + DVec3::new(rng.next(), rng.next(), rng.next()) * size;
            let mut normal = DVec3::ZERO;
            p[axis] = if upper { hi[axis] } else { lo[axis] };
            normal[axis] = if upper { 1.0 } else { -1.0 };
            (p, normal)
        })
        .collect()
}

#[test]
fn screening_keeps_a_thin_plate_close_to_its_samples() {
    let depth = 5;
    let cell = (-f64::from(depth)).exp2();
    let half = 0.75 * cell;
    let lo = DVec3::new(0.3, 0.3, 0.5 - half);
    let hi = DVec3::new(0.7, 0.7, 0.5 + half);
    let cloud = thin_box(20_000, lo, hi, 41);
    let (_dir, store) = store_of(&cloud, depth);
    let screened = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let plain = poisson::solve(
        &store,
        &PoissonParams {
            point_weight: 0.0,
            ..PoissonParams::default()
        },
    )
    .expect("solves");
    let (with, without) = (
        mean_distance_to(&screened, &cloud),
        mean_distance_to(&plain, &cloud),
    );
    eprintln!("thin plate (1.5 cells): mean distance to samples {with:.4} (α = 4) vs {without:.4} (α = 0) cells");
    assert!(
        with < 0.8 * without,
        "screened {with} vs unscreened {without}"
    );
    assert!(
        screened.value([0.5, 0.5, 0.5]) > screened.iso_value(),
        "the plate's middle is inside"
    );
}

#[test]
fn value_alone_is_the_value_of_value_gradient() {
    let (_dir, store) = store_of(&sphere(3000, 0.3, 21), 5);
    let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let mut rng = Rng(99);
    for _ in 0..500 {
        let p = [rng.next(), rng.next(), rng.next()];
        let (v, _) = solution.value_gradient(p);
        assert_eq!(solution.value(p).to_bits(), v.to_bits(), "at {p:?}");
    }
    let inside = solution.value([0.5, 0.5, 0.5]) - solution.iso_value();
    assert!(inside > 0.0, "centre of the sphere is inside: {inside}");
}

#[test]
fn value_in_node_is_value_bit_for_bit_at_points_inside_the_node() {
    let (_dir, store) = store_of(&sphere(3000, 0.3, 22), 5);
    let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let mut rng = Rng(7);
    for depth in 0..=store.depth() {
        let level = store.level(depth);
        for (i, node) in level.iter().enumerate().step_by(7) {
            let [x, y, z] = node.key.coords();
            let size = 0.5f64.powi(i32::from(depth));
            let p = [
                (f64::from(x) + rng.next()) * size,
                (f64::from(y) + rng.next()) * size,
                (f64::from(z) + rng.next()) * size,
            ];
            assert_eq!(
                solution.value_in_node(depth, i as u32, p).to_bits(),
                solution.value(p).to_bits(),
                "node {i} of depth {depth} at {p:?}"
            );
        }
    }
}

/// Fixed overhead above `--memory` the solver's memory test allows: the coarse levels kept
/// in memory, per-thread block grids, the store's mapped pages that count as anonymous (none),
/// thread stacks and allocator slack.
const SOLVE_FIXED_OVERHEAD: u64 = 6 << 20;

/// Runs `octosurf` with `args`, expecting success.
fn octosurf_ok(args: &[&str]) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(args)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The solve's peak anonymous memory from a job's `stats.json`.
fn solve_peak(job: &std::path::Path) -> u64 {
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(job.join("stats.json")).expect("stats"))
            .expect("json");
    stats["solve"]["peak_anonymous_bytes"]
        .as_u64()
        .expect("peak")
}

#[test]
fn a_solve_under_a_small_budget_stays_under_it_with_the_same_coefficients() {
    // Each solve in its own process, so no other test's memory is counted.
    let dir = tempfile::tempdir().expect("tempdir");
    let (small, large) = (dir.path().join("small"), dir.path().join("large"));
    for job in [&small, &large] {
        let job = job.to_str().expect("utf-8 path");
        octosurf_ok(&[
            "ingest",
            "synthetic:sphere:150000",
            "--job",
            job,
            "--depth",
            "7",
            "--quiet",
        ]);
    }
    let budget: u64 = 8 << 20;
    octosurf_ok(&[
        "solve",
        "--job",
        small.to_str().expect("utf-8"),
        "--memory",
        "8M",
    ]);
    octosurf_ok(&[
        "solve",
        "--job",
        large.to_str().expect("utf-8"),
        "--memory",
        "8G",
    ]);
    let (tight, roomy) = (solve_peak(&small), solve_peak(&large));
    eprintln!("solve peak anonymous: {tight} bytes under 8M, {roomy} bytes under 8G");
    assert!(
        tight < budget + SOLVE_FIXED_OVERHEAD,
        "peak {tight} over the budget {budget} + {SOLVE_FIXED_OVERHEAD}"
    );
    assert!(
        roomy > tight + (4 << 20),
        "in memory the same solve needs more ({roomy} vs {tight}): the budget is what keeps it small"
    );
    let (a, b) = (
        poisson::SolveDir::in_job(&small),
        poisson::SolveDir::in_job(&large),
    );
    for d in 0..=7u8 {
        let (x, y) = (
            std::fs::read(a.level_path(d)).expect("level"),
            std::fs::read(b.level_path(d)).expect("level"),
        );
        assert!(x == y, "level {d} differs between the budgets");
    }
    let left = std::fs::read_dir(small.join("solve").join("scratch"))
        .expect("scratch folder")
        .count();
    assert_eq!(left, 0, "scratch files are removed after the solve");
}

/// Points with their normals.
type Probes = Vec<(DVec3, DVec3)>;

/// Probes of a clean sphere, and those of them where the surface is nearly parallel to a
/// grid plane.
fn sphere_probes() -> (Probes, Probes) {
    let probe = sphere(6000, 0.3, 32);
    let axis_aligned = probe
        .iter()
        .copied()
        .filter(|(_, n)| n.abs().max_element() > 0.95)
        .collect();
    (probe, axis_aligned)
}

/// Where the surface is nearly parallel to a grid plane the cascade, which fixes each coarse
/// level before the finer ones, used to leave terraces of the coarser levels' cells (about
/// 0.05 finest cells), three times the error elsewhere: the finest levels' band of nodes,
/// one node each side of the samples' nodes, was too thin to correct them. With
/// sibling-complete levels (`octree::store`) those patches are no worse than the rest.
#[test]
fn the_cascade_leaves_no_terraces_where_the_surface_is_parallel_to_a_grid_plane() {
    let points = sphere(120_000, 0.3, 31);
    let (_dir, store) = store_of(&points, 7);
    let (probe, axis_aligned) = sphere_probes();
    let solution = poisson::solve(&store, &PoissonParams::default()).expect("solves");
    let (all, axis) = (
        mean_distance_to(&solution, &probe),
        mean_distance_to(&solution, &axis_aligned),
    );
    eprintln!(
        "sphere depth 7: mean {all:.4} cells, axis-aligned patches {axis:.4} ({} probes)",
        axis_aligned.len()
    );
    assert!(axis < all, "axis-aligned probes {axis} against all {all}");
    assert!(all < 0.01, "mean {all} cells");
}

/// The refinement passes (block Gauss–Seidel over the levels after the cascade) bring the
/// zero set of a clean sphere closer, and the axis-aligned patches stay closer than the
/// rest. (They used to be what the passes fixed; since the splat puts the median of the
/// field's profile on the samples, the cascade alone leaves no terrace there.)
#[test]
fn refinement_passes_bring_the_zero_set_closer_to_a_clean_sphere() {
    let points = sphere(120_000, 0.3, 31);
    let (_dir, store) = store_of(&points, 7);
    let (probe, axis_aligned) = sphere_probes();
    let solve = |passes: u32| {
        poisson::solve(
            &store,
            &PoissonParams {
                refine_passes: passes,
                ..PoissonParams::default()
            },
        )
        .expect("solves")
    };
    let (plain, refined) = (solve(0), solve(2));
    let (all0, all2) = (
        mean_distance_to(&plain, &probe),
        mean_distance_to(&refined, &probe),
    );
    let (axis0, axis2) = (
        mean_distance_to(&plain, &axis_aligned),
        mean_distance_to(&refined, &axis_aligned),
    );
    eprintln!(
        "sphere depth 7: mean {all0:.6} -> {all2:.6} cells, axis-aligned patches {axis0:.6} -> \
         {axis2:.6} ({} probes)",
        axis_aligned.len()
    );
    assert!(all2 < all0, "all probes: {all0} -> {all2}");
    assert!(
        axis2 < all2,
        "axis-aligned probes {axis2} against all {all2}"
    );
}

/// A solve killed during its refinement passes (every level saved, the passes' files partly
/// written) redoes them from the cascade's levels and gives the same bytes; the loaded
/// solution is the refined one.
#[test]
fn a_solve_killed_during_its_refinement_passes_resumes_with_identical_results() {
    let job = sphere_job_of_depth_5();
    let params = PoissonParams {
        full_depth: 3,
        refine_passes: 2,
        ..PoissonParams::default()
    };
    let first = poisson::solve_job(job.path(), &params, None, |_, _| {}).expect("solves");
    let dir = poisson::SolveDir::in_job(job.path());
    let mut state = dir.load_state().expect("state saved");
    assert!(state.refined);
    state.refined = false;
    dir.save_state(&state).expect("state rewritten");
    let len = std::fs::metadata(dir.refined_path(4))
        .expect("refined level 4")
        .len();
    std::fs::write(dir.refined_path(4), vec![0u8; len as usize]).expect("overwritten");
    assert!(
        poisson::load_solution(job.path()).is_err(),
        "an unfinished refinement is not loaded"
    );
    let mut restored = Vec::new();
    let second = poisson::solve_job(job.path(), &params, None, |r, was_restored| {
        restored.push((r.depth, was_restored));
    })
    .expect("resumes");
    assert!(restored.iter().all(|&(_, was)| was), "{restored:?}");
    let loaded = poisson::load_solution(job.path()).expect("loads");
    for d in 0..=5 {
        assert_eq!(first.coefficients(d), second.coefficients(d), "level {d}");
        assert_eq!(
            first.coefficients(d),
            loaded.coefficients(d),
            "loaded level {d}"
        );
    }
    assert_eq!(first.iso_value().to_bits(), loaded.iso_value().to_bits());
    // The refined levels differ from the cascade's saved ones.
    let cascade = dir
        .load_level(5, first.coefficients(5).len())
        .expect("level 5");
    assert_ne!(cascade, first.coefficients(5));
}

/// A finished solve run again loads what it saved instead of setting the solver up again:
/// every level reported as restored, the same coefficients and iso-value, and the point
/// columns not read (the solver refuses the NaN normals written over them).
#[test]
fn a_finished_solve_run_again_is_loaded_not_solved() {
    let job = sphere_job_of_depth_5();
    let params = PoissonParams {
        full_depth: 3,
        ..PoissonParams::default()
    };
    let first = poisson::solve_job(job.path(), &params, None, |_, _| {}).expect("solves");
    let normals = job.path().join("octree/points.nrm");
    let len = std::fs::metadata(&normals).expect("normals").len();
    std::fs::write(&normals, vec![0xffu8; len as usize]).expect("NaN normals");
    let mut restored = Vec::new();
    let again = poisson::solve_job(job.path(), &params, Some(1 << 16), |r, was| {
        restored.push((r.depth, was));
    })
    .expect("loads");
    assert_eq!(restored, (0..=5).map(|d| (d, true)).collect::<Vec<_>>());
    for d in 0..=5 {
        assert_eq!(first.coefficients(d), again.coefficients(d), "level {d}");
    }
    assert_eq!(first.iso_value().to_bits(), again.iso_value().to_bits());
    // Other parameters set the solver up again, which reads the normals.
    let other = PoissonParams {
        iters: 3,
        ..params.clone()
    };
    assert!(poisson::solve_job(job.path(), &other, None, |_, _| {}).is_err());
}
