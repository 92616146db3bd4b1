//! Dual marching cubes over the adaptive octree store: the surface `field = iso` of any
//! implicit field, contoured on the dual grid of the store's leaves, chunk by chunk in
//! parallel, crack-free however unbalanced the octree.
//!
//! This module owns the options (the field trait it contours is `crate::field`'s);
//! `dual_grid` the leaves and dual cells, `contour` the per-cell triangles and global vertex and face ids, `stream` the chunk parts
//! (a chunk with its halo) and their canonical, streamed assembly, `chunks` the in-memory
//! driver, `job` the resumable extraction in a job directory (a file per chunk, chunks as
//! independent tasks), `split` the vertex splitting of the rare pinches degenerate
//! cells make (measured: 13 of 1468 random adaptive octrees with random blob fields needed
//! it, `tests/dmc` `pinch_frequency_over_2000_random_cases`), `trim` the density-trimming
//! and small-component rule on a mesh in memory, `components` the same chunk by chunk (a
//! task per chunk, a graph of chunk components, the kept mesh streamed). It does not solve
//! for the field (the Poisson solver does) and does not write files (`io` does).
//!
//! # Conventions
//! Positions are in the store's unit cube (`StoreHeader::to_input` maps them back). With
//! `inside_below` (signed distances) the object is where the field is below the iso-value,
//! otherwise (an indicator function χ, larger inside) where it is at or above; either way
//! faces wind counter-clockwise seen from outside and normals point outward. Dual vertices are
//! the leaf centres; a crossing starts linear along its dual edge, as in the paper, and is
//! refined by one regula-falsi step on the field (`contour::REFINE_STEPS`). The surface
//! is closed wherever it does not reach the leaves touching the unit cube's boundary (dual
//! cells exist only around interior octree vertices).
//!
//! # References
//! - S. Schaefer, J. Warren, "Dual Marching Cubes: Primal Contouring of Dual Grids",
//!   Pacific Graphics 2004.

pub mod chunks;
pub mod components;
pub mod contour;
pub mod dual_grid;
pub mod job;
pub mod split;
pub mod stream;
pub mod trim;

pub use chunks::{contour_chunk, extract, extract_unsplit, extract_with_report, ExtractReport};
pub use stream::{assemble, contour_part, AssemblyReport, ChunkLayout, ChunkPart};

/// The name of the per-vertex density property.
pub const DENSITY: &str = "density";

pub use dual_grid::{DualCell, DualGrid, HaloLeaves, Leaf, LeafNode};
// The field interface lives below both the solver and the extractor (`crate::field`).
pub use crate::field::{FieldEvaluator, ImplicitField};

use crate::core::PolyMesh;
use crate::octree::store::StoreHeader;

/// The chunk depth used when none is asked for: chunks 64 finest cells wide (six depths above
/// the finest), at least depth 3. A chunk's part, and the 27 a component task holds, then
/// stay about the same size whatever the tree's depth: on a 1M-point torus at depth 10,
/// chunk depth 4 rather than 3 took the extraction from 13.5–16.2 s to 11.8–12.8 s and its
/// peak anonymous memory from 331–363 MiB to 218–228 MiB (`--memory 512M`; 213 → 93 MiB
/// at `--memory 160M`); at depth 8 (the bunny) depth 3 is fastest (1.1–1.2 s, against
/// 1.3 s at 2 and 1.6–1.8 s at 4). The output does not depend on it.
pub fn default_chunk_depth(finest: u8) -> u8 {
    finest.saturating_sub(6).max(3)
}

/// Options of an extraction.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExtractOptions {
    /// The iso-value.
    pub iso: f64,
    /// True when the object is where the field is below `iso` (signed distances); false when
    /// it is at or above (indicator functions).
    pub inside_below: bool,
    /// Depth of the chunks (clamped to the store's depth); the output does not depend on it.
    pub chunk_depth: u8,
    /// Give every vertex a unit normal from the field's gradient.
    pub normals: bool,
    /// Give every vertex a `density` extra: samples per finest-cell volume in the leaves of
    /// its dual edge (see `trim`).
    pub density: bool,
    /// Give every vertex the mean colour of the samples in its dual edge's leaves (the
    /// store's `points.rgb`; grey where there are none).
    pub colors: bool,
}

impl Default for ExtractOptions {
    fn default() -> Self {
        ExtractOptions {
            iso: 0.0,
            inside_below: true,
            chunk_depth: 3,
            normals: false,
            density: false,
            colors: false,
        }
    }
}

/// Maps a mesh extracted in unit-cube coordinates back to the input coordinates of `header`.
pub fn to_input_coordinates(mesh: &mut PolyMesh, header: &StoreHeader) {
    for p in &mut mesh.vertices.positions {
        *p = header.to_input(*p);
    }
}
