//! The in-memory extraction driver: every chunk contoured in parallel with rayon (with its
//! halo, `stream::contour_part`), then assembled by the same `stream::assemble` the job
//! extraction streams files with, into a `PolyMesh`. So the in-memory and the streamed
//! outputs are the same mesh, and neither depends on the chunk depth or the thread count.
//!
//! This module owns the one-call API (`extract`, `extract_with_report`, `extract_unsplit`).
//! Ordering and ownership are `stream`'s; files are `job`'s.
//!
//! # Memory
//! This path holds every chunk's part (the whole mesh, as it returns it). The job extraction
//! (`job`) holds one chunk and its neighbours at a time.

use std::sync::Arc;

use rayon::prelude::*;

use super::contour::{CellContourer, CellTriangles};
use super::dual_grid::DualGrid;
use super::stream::{assemble, contour_part, output_schema, ChunkLayout, ChunkPart, MemoryParts};
use super::{ExtractOptions, ImplicitField};
use crate::core::{FaceList, PointChunk, PolyMesh};
use crate::error::Result;
use crate::octree::store::OctreeStore;

/// Contours the cells one chunk of the dual grid owns (chunk `chunk` of depth
/// `options.chunk_depth`), without its halo: the unit of contouring work, for benchmarks.
pub fn contour_chunk<F: ImplicitField + ?Sized>(
    grid: &DualGrid<'_>,
    field: &F,
    options: &ExtractOptions,
    chunk: u64,
) -> CellTriangles {
    let mut contourer = CellContourer::for_options(field, grid.store(), options);
    let mut out = CellTriangles::default();
    for cell in grid.chunk_cells(options.chunk_depth, chunk) {
        contourer.contour(&cell, &mut out);
    }
    out
}

/// Extracts the level set `field = iso` over the dual grid of `store` as a closed, manifold,
/// outward-oriented triangle mesh in unit-cube coordinates (positions `f64`, normals when
/// asked for), pinched vertices split.
///
/// # Errors
/// `Error::InvalidArgument` when the mesh would have more than `u32::MAX` vertices.
pub fn extract<F: ImplicitField + ?Sized>(
    store: &OctreeStore,
    field: &F,
    options: &ExtractOptions,
) -> Result<PolyMesh> {
    extract_with_report(store, field, options).map(|(mesh, _)| mesh)
}

/// The contoured mesh before vertex splitting (pinches possible; for measurements).
///
/// # Errors
/// As [`extract`].
pub fn extract_unsplit<F: ImplicitField + ?Sized>(
    store: &OctreeStore,
    field: &F,
    options: &ExtractOptions,
) -> Result<PolyMesh> {
    extract_in_memory(store, field, options, false).map(|(mesh, _)| mesh)
}

/// What an extraction did besides the mesh.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExtractReport {
    /// Triangles made (after dropping collapsed ones).
    pub triangles: usize,
    /// Vertices added by splitting pinched vertices (`split::vertex_fans`).
    pub split_vertices: usize,
}

/// [`extract`], with a report of what it did (triangles, vertices added by splitting the
/// rare pinched vertices and edges of degenerate dual cells).
///
/// # Errors
/// As [`extract`].
pub fn extract_with_report<F: ImplicitField + ?Sized>(
    store: &OctreeStore,
    field: &F,
    options: &ExtractOptions,
) -> Result<(PolyMesh, ExtractReport)> {
    extract_in_memory(store, field, options, true)
}

/// All parts contoured in parallel, then assembled into a mesh in memory: the same code as
/// the streamed job extraction, with a `PolyMesh` as the output.
fn extract_in_memory<F: ImplicitField + ?Sized>(
    store: &OctreeStore,
    field: &F,
    options: &ExtractOptions,
    split: bool,
) -> Result<(PolyMesh, ExtractReport)> {
    let grid = DualGrid::new(store);
    let layout = ChunkLayout::new(options.chunk_depth, grid.finest());
    let chunks = grid.occupied_chunks(layout.chunk_depth);
    let parts: Vec<Arc<ChunkPart>> = chunks
        .par_iter()
        .map(|&chunk| Arc::new(contour_part(&grid, field, options, chunk, split)))
        .collect();
    let parts = MemoryParts::new(chunks, parts)?;
    let schema = output_schema(options, super::Precision::Double);
    let mut mesh = PolyMesh {
        vertices: PointChunk::for_schema(&schema),
        schema,
        faces: FaceList::new(),
    };
    let report = assemble(&parts, layout, options, &|p| p, &mut mesh)?;
    let report = ExtractReport {
        triangles: report.triangles as usize,
        split_vertices: report.split_vertices as usize,
    };
    Ok((mesh, report))
}
