//! Depth-image fusion into a sparse truncated signed distance field, and meshing it.
//!
//! - `frames`: sequences on disk (7-Scenes and TUM RGB-D layouts), depth PNG and colour
//!   PNG/JPEG decoding;
//! - `volume`: voxel blocks and the fusion of one frame (projective TSDF, weighted average);
//! - `blocks`: resident blocks under a memory budget and the spill log on disk;
//! - `fuse`: the driver over a whole sequence, resumable in a job directory;
//! - `raycast`: a small sphere tracer that renders depth images of analytic shapes (for tests
//!   and benchmarks).
//!
//! - `mesh`: marching cubes over the blocks, crack-free across block borders, with vertex
//!   colours when colour was fused.
//!
//! [`fuse`] is the whole of it in one call (what `octosurf fuse` runs): a folder of frames
//! to a mesh.

pub(crate) mod blocks;
pub(crate) mod frames;
pub(crate) mod fuse;
pub(crate) mod lookup;
pub(crate) mod mesh;
pub(crate) mod raycast;
pub(crate) mod volume;

pub use blocks::BlockStore;
pub use fuse::integrate_frame;
pub use lookup::VoxelLookup;
pub use volume::{touched_blocks, FrameView};

pub use frames::{
    open_sequence, read_depth_png, write_color_png, write_depth_png, ColorImage, DepthImage,
    Intrinsics, Layout, Sequence,
};
pub use fuse::{fuse_sequence, FuseOptions, FuseReport};
pub use mesh::extract_mesh;
pub use raycast::{look_at, render_depth, write_sequence, SdfShape};
pub use volume::{FusionParams, BLOCK, DEFAULT_VOXEL};

use std::path::Path;

use crate::core::PolyMesh;
use crate::error::Result;

/// What [`fuse`] made: the mesh and how the fusion went.
#[derive(Clone, Debug)]
pub struct Fused {
    /// The surface of the fused field (vertex colours when colour was fused).
    pub mesh: PolyMesh,
    /// The fusion's report.
    pub report: FuseReport,
}

/// Fuses the depth frames with poses in the folder `frames` (7-Scenes or TUM RGB-D layout,
/// detected) into a sparse TSDF as `options` say (resumably when `options.job` is given) and
/// meshes it; the process's resident set is kept within `options.memory` meanwhile.
///
/// # Errors
/// As [`open_sequence`], [`fuse_sequence`] and [`extract_mesh`].
pub fn fuse(frames: &Path, options: &FuseOptions) -> Result<Fused> {
    let _bounded = crate::resident::bounded(options.memory);
    let sequence = open_sequence(frames)?;
    let (mut store, report) = fuse_sequence(&sequence, options)?;
    let mesh = extract_mesh(&mut store, options.params.voxel)?;
    Ok(Fused { mesh, report })
}
