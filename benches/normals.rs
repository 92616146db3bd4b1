//! Speed of normal estimation: points per second for k-NN plane fits with k = 16 (Morton
//! order, grid neighbour search, plane fits), their parts, the kd-tree search it replaced,
//! and MST orientation on top.
//!
//! Run: `CARGO_TARGET_DIR=... cargo bench --bench normals` (the target: ≥ 1M points/s for
//! estimation on 2 cores).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

use glam::DVec3;
use octosurf::bench_support::{build_tree, neighbourhoods_in, spatial_order};
use octosurf::normals::neighbourhoods;
use octosurf::normals::{estimate_from, estimate_oriented, NormalParams, Orientation};
use octosurf::sample::{Rng, Shape};

fn estimation(c: &mut Criterion) {
    let mut group = c.benchmark_group("normals");
    group.sample_size(10);
    let n = 500_000;
    let shape = Shape::standard("torus", 1.0).expect("torus");
    let positions = shape.sample(n, &mut Rng::new(1)).positions;
    let params = NormalParams {
        k: 16,
        radius: None,
    };
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function("estimate_k16_500k", |b| {
        b.iter(|| estimate_oriented(&positions, &params, &Orientation::None).expect("estimate"))
    });
    // The parts, on a Morton-ordered copy as `estimate_oriented` runs them.
    let order = spatial_order(&positions);
    let sorted: Vec<DVec3> = order.iter().map(|&i| positions[i as usize]).collect();
    group.bench_function("morton_order_500k", |b| {
        b.iter(|| spatial_order(&positions))
    });
    group.bench_function("neighbours_grid_k16_500k", |b| {
        b.iter(|| neighbourhoods(&sorted, &params).expect("grid"))
    });
    let graph = neighbourhoods(&sorted, &params).expect("grid");
    group.bench_function("plane_fits_k16_500k", |b| {
        b.iter(|| estimate_from(&sorted, &graph))
    });
    group.bench_function("neighbours_kdtree_k16_500k", |b| {
        b.iter(|| {
            let tree = build_tree(&sorted).expect("tree");
            neighbourhoods_in(&tree, &sorted, &params)
        })
    });
    group.bench_function("estimate_and_mst_k16_500k", |b| {
        b.iter(|| estimate_oriented(&positions, &params, &Orientation::Mst).expect("estimate"))
    });
    group.finish();
}

criterion_group!(benches, estimation);
criterion_main!(benches);
