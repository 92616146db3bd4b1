#![warn(missing_docs)]
//! octosurf: huge point clouds to watertight meshes, out of core, plus the classic geometry
//! toolkit.
//!
//! The crate is laid out like the pipeline (see ARCHITECTURE.md):
//! - [`core`]: the shared data types (point chunks, polygon meshes, boxes);
//! - [`io`]: streaming readers and writers (`PointSource`, `MeshSource`, `MeshSink`);
//! - [`delaunay`]: 2-D Delaunay triangulations (Lawson flips, exact predicates) and Voronoi cells;
//! - [`mesh`]: the halfedge mesh and its checks (manifold, Euler, genus, watertight);
//! - [`octree`]: Morton keys and the on-disk linear octree store;
//! - [`normals`]: normal estimation and orientation (k-NN plane fits, MST), in and out of core;
//! - [`subdivision`]: Loop, Catmull–Clark and Doo–Sabin subdivision on the halfedge mesh;
//! - [`poisson`]: the screened Poisson solve over the octree (cascadic multigrid) and χ;
//! - [`job`], [`ingest`], [`memory`]: the job directory, streaming points into the store under
//!   a memory budget (resumably), and memory budgets and measurement;
//! - [`sample`]: test clouds with exact normals on analytic shapes and meshes;
//! - [`render`]: a small software rasteriser for looking at meshes;
//! - [`grid`]: marching squares and marching cubes on uniform grids (the per-cell cube step
//!   is shared with the dual marching cubes), [`volume_io`]: NIfTI, MetaImage, NRRD and raw
//!   volumes, [`implicit`]: Hoppe and partition-of-unity fields from oriented points;
//! - [`tsdf`]: depth-image fusion into a sparse truncated signed distance field;
//! - [`dmc`]: dual marching cubes over the octree store, chunk by chunk in parallel;
//! - [`plan`]: a job's run as stages of cluster array tasks (Slurm batch scripts) or shell
//!   commands;
//! - [`progress`]: progress bars that every long step uses.
//!
//! Library errors are [`Error`]; every fallible function returns [`Result`].

pub mod core;
pub mod delaunay;
pub mod dmc;
pub mod error;
pub mod field;
pub mod grid;
pub mod implicit;
pub mod ingest;
pub mod io;
pub mod job;
pub mod memory;
pub mod mesh;
pub mod normals;
pub mod octree;
pub mod pipeline;
pub mod plan;
pub mod poisson;
pub mod progress;
pub mod render;
pub mod resident;
pub mod sample;
pub mod subdivision;
pub mod tsdf;
pub mod volume_io;

/// The few internals the crate's benchmarks (`benches/`) time on their own: not part of the
/// API (hidden from the documentation; they may change or go at any time).
#[doc(hidden)]
pub mod bench_support {
    pub use crate::ingest::sort::{radix_sort_by_key, sort_unique};
    pub use crate::normals::estimate::{neighbourhoods_in, spatial_order};
    pub use crate::normals::kdtree::build_tree;
}

pub use crate::error::{Error, Result};
pub use crate::pipeline::{
    reconstruct, ExtractParams, Job, JobStatus, Mesh, NormalsOptions, Params, PointSet,
};
