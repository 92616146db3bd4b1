//! Dual marching cubes over the adaptive octree store: the surface `field = iso` of any
//! implicit field, contoured on the dual grid of the store's leaves, chunk by chunk in
//! parallel, crack-free however unbalanced the octree.
//!
//! This module owns the options (the field trait it contours is `crate::field`'s);
//! `dual_grid` the leaves and dual cells, `contour` the per-cell triangles and global vertex and face ids, `stream` the chunk parts
//! (a chunk with its halo) and their canonical, streamed assembly, `chunks` the in-memory
//! driver, `job` the resumable extraction in a job directory (a file per chunk, chunks as
//! independent tasks), `pieces` the assembly as tasks (a piece of the mesh per task, streamed
//! into the output by the finish), `split` (re-exported from `mesh::split`) the vertex splitting of the
//! rare pinches degenerate cells make (measured: 13 of 1468 random adaptive octrees with random blob fields needed
//! it, `tests/dmc` `pinch_frequency_over_2000_random_cases`), `sampling_depth` the
//! per-vertex density (PoissonRecon's sampling depth), `trim` the density-trimming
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

pub(crate) mod chunks;
pub(crate) mod components;
pub(crate) mod contour;
pub(crate) mod dual_grid;
pub(crate) mod files;
pub(crate) mod job;
pub(crate) mod pieces;
pub(crate) mod precision;
pub(crate) mod sampling_depth;
/// Vertex splitting lives with the meshes (`mesh::split`); re-exported where it always was.
pub use crate::mesh::split;
pub(crate) mod stream;
pub(crate) mod trim;

pub use components::CleanReport;
pub use job::{CacheStats, ExtractDir, ExtractState, TaskReport};
pub use precision::Precision;
pub use stream::{output_schema, MeshOut};
pub use trim::{trim, TrimOptions};

pub use chunks::{contour_chunk, extract, extract_unsplit, extract_with_report, ExtractReport};
pub use stream::{assemble, assemble_as, contour_part, AssemblyReport, ChunkLayout, ChunkPart};

/// The name of the per-vertex density property.
pub const DENSITY: &str = "density";

pub use dual_grid::{DualCell, DualGrid, HaloLeaves, Leaf, LeafNode};
// The field interface lives below both the solver and the extractor (`crate::field`).
pub use crate::field::{FieldEvaluator, ImplicitField};

use crate::core::PolyMesh;
use crate::octree::store::{OctreeStore, StoreHeader};

/// The chunk depth used when none is asked for: the one that gives chunks about
/// [`NODES_PER_CHUNK`] nodes each (see [`chunk_depth_for_levels`]), from the store's level
/// sizes. It follows the occupied tree, not its depth: one point at depth 16 gets a handful
/// of chunks, a surface sampled densely gets chunks about 64 finest cells wide. The output
/// does not depend on it.
pub fn default_chunk_depth(store: &OctreeStore) -> u8 {
    let sizes: Vec<u64> = (0..=store.depth())
        .map(|d| store.level(d).len() as u64)
        .collect();
    chunk_depth_for_levels(&sizes)
}

/// The work a default chunk gets: nodes of the levels at and below the chunk depth per node
/// of the chunk depth. Calibrated on the runs that chose the fixed rule this replaces
/// (chunks six depths above the finest, at least depth 3): on a 1M-point torus at depth 10
/// chunk depth 4 rather than 3 took the extraction from 13.5–16.2 s to 11.8–12.8 s and its
/// peak anonymous memory from 331–363 MiB to 218–228 MiB, and the bunny scan at depth 8 was
/// fastest at chunk depth 3 (1.1–1.2 s, against 1.3 s at 2 and 1.6–1.8 s at 4). 1536 gives
/// those depths (5.3k and 2.0k nodes per chunk; the next depth down gives 1.0k and 0.3k),
/// and depth 4 for the bunny at depth 10.
pub const NODES_PER_CHUNK: u64 = 1536;

/// The deepest chunk depth `C` whose chunks hold at least [`NODES_PER_CHUNK`] nodes on
/// average: `Σ_{d ≥ C} sizes[d] / sizes[C] ≥ NODES_PER_CHUNK`, or 0 (one chunk) when no depth
/// does. `sizes[d]` is the node count of level `d`, from the root to the finest level.
pub fn chunk_depth_for_levels(sizes: &[u64]) -> u8 {
    let mut below = 0u64;
    let mut best = 0u8;
    for (depth, &size) in sizes.iter().enumerate().rev() {
        below += size;
        if size > 0 && below / size >= NODES_PER_CHUNK {
            best = depth as u8;
            break;
        }
    }
    best
}

/// The fewest chunks an asked chunk depth may always make (a file each in `DIR/extract/`):
/// 4,096. Each chunk has a fixed cost of a few milliseconds (its file, its state, its
/// neighbourhood) whatever it holds: 63,624 chunks of a 5,000-point sphere at depth 6 took
/// 41 minutes on the loaded two-core machine (about 220 a second when quiet), so a floor of
/// 65,536 let a small input "hang" for minutes; 4,096 take seconds. An asked depth may make
/// more when the default depth already makes nearly that many ([`CHUNKS_PER_DEFAULT_CHUNK`]).
pub const MIN_CHUNK_LIMIT: u64 = 1 << 12;

/// How many times the default chunk depth's chunk count an asked depth may make: one depth
/// deeper than the default (eight times the chunks, an eighth of the nodes each) is the
/// finest split that still gives each chunk work worth a file.
pub const CHUNKS_PER_DEFAULT_CHUNK: u64 = 8;

/// The most chunks an extraction of `store` may be split into:
/// `max(MIN_CHUNK_LIMIT, CHUNKS_PER_DEFAULT_CHUNK × the default depth's chunks)`.
pub fn chunk_count_limit(store: &OctreeStore) -> u64 {
    let grid = DualGrid::new(store);
    let default = grid.occupied_chunks(default_chunk_depth(store)).len() as u64;
    MIN_CHUNK_LIMIT.max(CHUNKS_PER_DEFAULT_CHUNK.saturating_mul(default))
}

/// Why chunks of depth `asked` (at most the store's depth) are refused for `store`: more
/// chunks than [`chunk_count_limit`], with the deepest depth within it. `None` when they
/// are fine. A depth's chunks are at least its level's nodes, so a depth whose level alone
/// is over the limit is refused without listing its chunks.
pub fn too_many_chunks(store: &OctreeStore, asked: u8) -> Option<crate::error::ExtractError> {
    let limit = chunk_count_limit(store);
    let grid = DualGrid::new(store);
    let chunks_at = |depth: u8| -> u64 {
        let level = store.level(depth).len() as u64;
        if level > limit {
            level
        } else {
            grid.occupied_chunks(depth).len() as u64
        }
    };
    let chunks = chunks_at(asked);
    if chunks <= limit {
        return None;
    }
    let deepest = (0..asked)
        .rev()
        .find(|&depth| chunks_at(depth) <= limit)
        .unwrap_or(0);
    Some(crate::error::ExtractError::TooManyChunks {
        asked,
        chunks,
        limit,
        deepest,
    })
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
    /// Give every vertex a `density` extra: the sampling depth there (`sampling_depth`,
    /// PoissonRecon's `--density` value), which `trim` compares with its threshold.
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The level sizes of real stores give the chunk depths the fixed rule was measured
    /// best at, and a sparse tree gets few chunks however deep it is.
    #[test]
    fn default_chunk_depths_follow_the_occupied_tree() {
        // 1M-point torus at depth 10 and the bunny scan at depths 8 and 10 (`octosurf info`).
        let torus = [
            1, 8, 64, 512, 2048, 10880, 51088, 199344, 808824, 2067792, 7710384,
        ];
        let bunny8 = [1, 8, 64, 512, 3272, 15680, 67624, 184240, 734936];
        let bunny10 = [
            1, 8, 64, 512, 3272, 15680, 67624, 274264, 1107256, 2854856, 10077168,
        ];
        assert_eq!(chunk_depth_for_levels(&torus), 4);
        assert_eq!(chunk_depth_for_levels(&bunny8), 3);
        assert_eq!(chunk_depth_for_levels(&bunny10), 4);
        // One point at depth 16: a handful of nodes per level, one chunk.
        let mut one_point = vec![1u64, 8, 64];
        one_point.extend([216u64; 12]);
        one_point.extend([64u64; 2]);
        assert_eq!(chunk_depth_for_levels(&one_point), 0);
        // 100 points at depth 12: a few chunks.
        let sparse = [
            1, 8, 64, 512, 3840, 15448, 21600, 21600, 21600, 21600, 21600, 6400, 6400,
        ];
        assert_eq!(chunk_depth_for_levels(&sparse), 2);
        assert_eq!(chunk_depth_for_levels(&[1]), 0);
        assert_eq!(chunk_depth_for_levels(&[]), 0);
    }
}
