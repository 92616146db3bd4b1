//! Depth-fusion throughput (criterion): fusing one synthetic 640×480 depth frame of a sphere
//! into a fresh volume at 1 cm, the block search alone, and meshing the fused volume.
//!
//! ```text
//! cargo bench --bench tsdf
//! ```
//!
//! The whole-process comparison with Open3D on real frames is `tools/bench_tsdf_vs_open3d.py`.

use std::hint::black_box;

use criterion::{Criterion, Throughput};
use glam::DVec3;
use octosurf::tsdf::integrate_frame;
use octosurf::tsdf::BlockStore;
use octosurf::tsdf::{look_at, render_depth, SdfShape};
use octosurf::tsdf::{touched_blocks, FrameView};
use octosurf::tsdf::{FusionParams, Intrinsics};

const INTRINSICS: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

fn bench_fusion(c: &mut Criterion) {
    let shape = SdfShape::Sphere {
        center: DVec3::ZERO,
        radius: 0.5,
    };
    let pose = look_at(DVec3::new(0.0, 0.0, -1.5), DVec3::ZERO, DVec3::Y);
    let depth = render_depth(&shape, INTRINSICS, 640, 480, pose, 4.0);
    let params = FusionParams::with_voxel(0.01);
    let mut group = c.benchmark_group("tsdf");
    group.throughput(Throughput::Elements(1));
    group.bench_function("frame_view_confidence", |b| {
        b.iter(|| FrameView::new(black_box(&depth), None, INTRINSICS, pose))
    });
    let view = FrameView::new(&depth, None, INTRINSICS, pose);
    group.bench_function("touched_blocks", |b| {
        b.iter(|| touched_blocks(black_box(&view), &params))
    });
    group.bench_function("integrate_frame", |b| {
        b.iter(|| {
            let mut store = BlockStore::temporary(None, false, 1 << 20).expect("store");
            integrate_frame(&mut store, black_box(&view), &params, 0).expect("fuse")
        })
    });
    let mut store = BlockStore::temporary(None, false, 1 << 20).expect("store");
    integrate_frame(&mut store, &view, &params, 0).expect("fuse");
    group.bench_function("extract_mesh", |b| {
        b.iter(|| octosurf::tsdf::extract_mesh(&mut store, params.voxel).expect("mesh"))
    });
    group.finish();
}

fn main() {
    let mut criterion = Criterion::default().configure_from_args();
    bench_fusion(&mut criterion);
    criterion.final_summary();
}
