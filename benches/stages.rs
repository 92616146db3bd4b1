//! Per-stage benchmarks that the other bench files do not cover (issue 7), on data made here,
//! through the public API only:
//!
//! - `stages/write_points_ply`: a 1M-point cloud (float positions and normals) through the
//!   PLY sink, written and renamed into place (reading is `benches/io.rs`);
//! - `stages/write_mesh_ply`: a 1M-triangle closed mesh through `io::write_mesh`;
//! - `stages/ingest_radix_sort`: the ingest's in-memory run sort, 1M (depth-10 Morton key,
//!   point index) pairs of a sphere in shuffled order, and `sort_unique` of their keys;
//! - `stages/poisson_finest_level`: one solver level, the finest of a 100k-point torus at
//!   depth 7, with the coarser levels solved in the untimed setup (the whole solve is
//!   `benches/poisson.rs`).
//!
//! One extraction chunk is `benches/dmc.rs`; marching cubes on a grid is
//! `benches/marching_cubes.rs`; a whole ingest is `benches/ingest.rs`.
//!
//! Run: `cargo bench --bench stages` (sizes from `OCTOSURF_BENCH_POINTS`, default 1000000,
//! for the first three).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use glam::DVec3;
use octosurf::bench_support::{radix_sort_by_key, sort_unique};
use octosurf::core::{PointChunk, PointSchema, PolyMesh, ScalarType};
use octosurf::io::{self, WriteOptions};
use octosurf::octree::build::{write_store, Frame};
use octosurf::octree::{NodeKey, OctreeStore};
use octosurf::poisson::{PoissonParams, PoissonSolver, TreeInput};
use octosurf::sample::{Rng, Shape};

fn points_from_env() -> usize {
    std::env::var("OCTOSURF_BENCH_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000)
}

/// `n` samples of the unit sphere with exact normals, as the sampler makes them.
fn sphere_cloud(n: usize) -> PointChunk {
    Shape::standard("sphere", 1.0)
        .expect("the standard sphere")
        .sample(n, &mut Rng::new(7))
}

/// A closed torus grid with about `triangles` triangles.
fn torus_mesh(triangles: usize) -> PolyMesh {
    let side = ((triangles / 2) as f64).sqrt().max(3.0) as u32;
    let ring = |i: u32| std::f64::consts::TAU * f64::from(i) / f64::from(side);
    let mut positions = Vec::with_capacity((side * side) as usize);
    for i in 0..side {
        for j in 0..side {
            let (u, v) = (ring(i), ring(j));
            let r = 1.0 + 0.3 * v.cos();
            positions.push(DVec3::new(r * u.cos(), r * u.sin(), 0.3 * v.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % side) * side + (j % side);
    let mut faces = Vec::with_capacity(2 * (side * side) as usize);
    for i in 0..side {
        for j in 0..side {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    PolyMesh::from_triangles(positions, &faces)
}

fn bench_writers(c: &mut Criterion) {
    let n = points_from_env();
    let cloud = sphere_cloud(n);
    let schema = PointSchema {
        normal_type: Some(ScalarType::F32),
        ..PointSchema::positions(ScalarType::F32)
    };
    let mesh = torus_mesh(n);
    let dir = tempfile::tempdir().expect("temp dir");
    let cloud_path = dir.path().join("cloud.ply");
    let mesh_path = dir.path().join("mesh.ply");
    let options = WriteOptions::default();
    let mut group = c.benchmark_group("stages");
    group.sample_size(10);
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function(format!("write_points_ply_{n}"), |b| {
        b.iter(|| {
            let mut sink = io::create_sink(&cloud_path, &schema, &options).expect("sink");
            sink.write_vertices(&cloud).expect("vertices");
            sink.finish().expect("finish");
        })
    });
    group.throughput(Throughput::Elements(mesh.face_count() as u64));
    group.bench_function(
        format!("write_mesh_ply_{}_triangles", mesh.face_count()),
        |b| b.iter(|| io::write_mesh(&mesh_path, &mesh, &options).expect("write mesh")),
    );
    group.finish();
}

/// (depth-10 Morton key, index) of each point of the unit sphere, in the order a
/// Fisher–Yates shuffle leaves them (inputs arrive unsorted).
fn shuffled_keys(cloud: &PointChunk) -> Vec<(u64, u32)> {
    let mut keyed: Vec<(u64, u32)> = cloud
        .positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let unit = (*p * 0.45 + DVec3::splat(0.5)).to_array();
            (NodeKey::of_point(unit, 10).0, i as u32)
        })
        .collect();
    let mut rng = Rng::new(11);
    for i in (1..keyed.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        keyed.swap(i, j);
    }
    keyed
}

fn bench_sort(c: &mut Criterion) {
    let n = points_from_env();
    let keyed = shuffled_keys(&sphere_cloud(n));
    let keys: Vec<u64> = keyed.iter().map(|k| k.0).collect();
    let mut group = c.benchmark_group("stages");
    group.sample_size(10);
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function(format!("ingest_radix_sort_{n}"), |b| {
        let mut scratch = Vec::new();
        b.iter_batched_ref(
            || keyed.clone(),
            |items| radix_sort_by_key(items, &mut scratch, 30, |k| k.0),
            BatchSize::LargeInput,
        )
    });
    group.bench_function(format!("ingest_sort_unique_{n}"), |b| {
        let mut scratch = Vec::new();
        b.iter_batched_ref(
            || keys.clone(),
            |items| sort_unique(items, &mut scratch, 30),
            BatchSize::LargeInput,
        )
    });
    group.finish();
}

fn bench_solver_level(c: &mut Criterion) {
    let (n, depth) = (100_000, 7);
    let torus = Shape::standard("torus", 1.0).expect("the standard torus");
    let samples = torus.sample(n, &mut Rng::new(3));
    let points: Vec<_> = samples
        .positions
        .iter()
        .zip(&samples.normals)
        .map(|(&p, &normal)| (p * 0.35 + DVec3::splat(0.5), normal, 0u16))
        .collect();
    let dir = tempfile::tempdir().expect("temp dir");
    write_store(dir.path(), &points, depth, &Frame::identity()).expect("store");
    let store = OctreeStore::open(dir.path()).expect("store opens");
    let input = TreeInput::from_store(&store);
    let params = PoissonParams::default();
    let coarser_solved = || {
        let mut solver = PoissonSolver::new(&input, &params).expect("solver");
        while solver.next_level() != Some(depth) {
            solver.solve_next_level().expect("coarser level");
        }
        solver
    };
    let mut group = c.benchmark_group("stages");
    group.sample_size(10);
    group.bench_function(
        format!("poisson_finest_level_torus_{n}_depth_{depth}"),
        |b| {
            b.iter_batched_ref(
                coarser_solved,
                |solver| solver.solve_next_level().expect("finest level"),
                BatchSize::PerIteration,
            )
        },
    );
    group.finish();
}

criterion_group!(benches, bench_writers, bench_sort, bench_solver_level);
criterion_main!(benches);
