//! Benchmark of dual marching cubes: one extraction chunk (the chunk of depth 2 with the most
//! triangles) without and with its halo (`contour_part`, the unit of the streamed extraction),
//! and the whole extraction, on the octree of 30 000 samples of a torus at depth 7 with its
//! exact signed distance, and the busiest chunk again of the screened Poisson solution of
//! those samples (the field `octosurf extract` contours). The triangle counts are printed so
//! that times convert to triangles per second.
//!
//! Run with `cargo bench --bench dmc`.

use criterion::{criterion_group, criterion_main, Criterion};
use glam::DVec3;
use octosurf::dmc::{
    contour_chunk, contour_part, extract, DualGrid, ExtractOptions, ImplicitField,
};
use octosurf::octree::build::{write_store, Frame};
use octosurf::octree::OctreeStore;
use octosurf::sample::{Rng, Shape};

struct TorusField(Shape);

const STRETCH: f64 = 1.3 / 0.36;

impl ImplicitField for TorusField {
    fn value(&self, p: DVec3) -> f64 {
        self.0.signed_distance((p - DVec3::splat(0.5)) * STRETCH) / STRETCH
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        self.0.normal((p - DVec3::splat(0.5)) * STRETCH)
    }
}

fn bench(c: &mut Criterion) {
    let shape = Shape::standard("torus", 1.0).expect("torus");
    let samples = shape.sample(30_000, &mut Rng::new(1));
    let points: Vec<_> = samples
        .positions
        .iter()
        .zip(&samples.normals)
        .map(|(&p, &n)| (DVec3::splat(0.5) + p / STRETCH, n, 0u16))
        .collect();
    let dir = tempfile::tempdir().expect("tempdir");
    write_store(dir.path(), &points, 7, &Frame::identity()).expect("store");
    let store = OctreeStore::open(dir.path()).expect("open");
    let field = TorusField(shape);
    let options = ExtractOptions {
        chunk_depth: 2,
        ..ExtractOptions::default()
    };
    let grid = DualGrid::new(&store);
    let busiest = (0..grid.chunk_count(2))
        .max_by_key(|&k| contour_chunk(&grid, &field, &options, k).triangles.len())
        .unwrap_or(0);
    c.bench_function("dmc/one chunk (depth 2 of a depth-7 torus)", |b| {
        b.iter(|| {
            contour_chunk(&grid, &field, &options, busiest)
                .triangles
                .len()
        })
    });
    let busiest_triangles = contour_part(&grid, &field, &options, busiest, true)
        .faces
        .len();
    let whole = extract(&store, &field, &options).map_or(0, |m| m.faces.len());
    println!("busiest chunk: {busiest_triangles} triangles; whole torus: {whole} triangles");
    c.bench_function(
        "dmc/one chunk with its halo (depth 2 of a depth-7 torus)",
        |b| {
            b.iter(|| {
                contour_part(&grid, &field, &options, busiest, true)
                    .faces
                    .len()
            })
        },
    );
    c.bench_function("dmc/whole torus at depth 7", |b| {
        b.iter(|| extract(&store, &field, &options).map(|m| m.faces.len()))
    });
    // The same chunk of the screened Poisson χ of those samples: what `octosurf extract`
    // contours (leaf values through `poisson::fast_eval::CentreEvaluator`).
    let solution = octosurf::poisson::solve(&store, &octosurf::poisson::PoissonParams::default())
        .expect("solve");
    let chi = ExtractOptions {
        iso: solution.iso_value(),
        inside_below: false,
        ..options
    };
    let chi_triangles = contour_part(&grid, &solution, &chi, busiest, true)
        .faces
        .len();
    println!("busiest chunk of the Poisson solution: {chi_triangles} triangles");
    c.bench_function(
        "dmc/one chunk with its halo of the Poisson solution (depth 2 of a depth-7 torus)",
        |b| {
            b.iter(|| {
                contour_part(&grid, &solution, &chi, busiest, true)
                    .faces
                    .len()
            })
        },
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
