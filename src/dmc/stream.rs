//! The streamed extraction: each chunk contoured with its halo into a self-contained
//! [`ChunkPart`] (its own vertices, its own faces, its split decisions), and the assembly that
//! streams parts, chunk by chunk, into any mesh output in a canonical order that does not
//! depend on the chunk depth or the thread count.
//!
//! This module owns ownership, ordering and assembly. It does not enumerate cells
//! (`dual_grid`), place vertices (`contour`), decide fans (`split`) or touch files (`job`).
//!
//! # Ownership
//! A vertex belongs to the chunk holding its owner leaf (`contour::vertex_owner_key`), a face
//! to the chunk holding its cell's owner leaf (`contour::FaceKey::owner`). Chunks own
//! contiguous ranges of the canonical leaf order, so the global order below is the
//! concatenation of the chunks' orders.
//!
//! # Halo
//! A chunk contours every dual cell that has one of its leaves among its eight
//! (`DualGrid::chunk_halo_cells`): all the faces around each of its vertices, so it alone
//! decides whether the vertex is used and how it splits (`split::vertex_fans`, on the faces
//! in canonical order, the first fan keeping the vertex). For the rare faces that use a
//! further copy it records `(face, vertex, copy)` in a small table, `moved`, and it lists the
//! other chunks owning a face around one of its vertices, `reach` (in a dense tree they are
//! its neighbours; in a sparse one a large leaf's cells are owned far away), which the
//! component tasks load.
//!
//! # Occupied chunks
//! Only the chunks holding leaves have parts (`DualGrid::occupied_chunks`); the assembly
//! walks them in increasing order, so a sparse tree at depth 16 costs its few chunks, not
//! `8^C`.
//!
//! # Canonical order
//! Vertices by id, each followed by its split copies; faces by `FaceKey`. The global index
//! of a vertex is the number of output vertices in earlier chunks plus its rank in its chunk;
//! a face corner owned by another chunk is found by binary search in that chunk's id list.
//!
//! # Memory
//! Contouring holds one chunk with its halo (its cells are visited, not collected) and a
//! dense table of the leaves around it. The assembly holds the part being streamed and the
//! parts its faces reach into (kept while the next chunk uses them), plus one count per
//! occupied chunk. So memory follows the size of a chunk (the number of
//! triangles in it), not of the mesh: with a fixed number of finest cells per chunk
//! (chunk depth = depth − k) it stays flat as the mesh grows.

use std::collections::HashMap;
use std::sync::Arc;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::contour::{vertex_owner_key, CellContourer, CellTriangles, FaceKey, VertexId};
use super::dual_grid::{chunk_of_order_key, DualGrid};
use super::precision::{is_suspect, Face, FloatGuard, OutputPositions, Pick, Precision, StarHints};
use super::{ExtractOptions, ImplicitField, DENSITY};
use crate::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};
use crate::error::{Error, Result};
use crate::io::MeshSink;
use crate::mesh::split::vertex_fans;

/// The chunking of a store: chunks of depth `chunk_depth` (at most `finest`, the store's
/// depth).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkLayout {
    /// Depth of the chunks, clamped to `finest`.
    pub chunk_depth: u8,
    /// The store's finest depth.
    pub finest: u8,
}

impl ChunkLayout {
    /// Chunks of depth `chunk_depth` (clamped) over a store of depth `finest`.
    pub fn new(chunk_depth: u8, finest: u8) -> ChunkLayout {
        ChunkLayout {
            chunk_depth: chunk_depth.min(finest),
            finest,
        }
    }

    /// Number of chunks in the full grid, `8^C` (most of them empty in a sparse tree: the
    /// extraction visits only `DualGrid::occupied_chunks`).
    pub fn chunk_count(self) -> u64 {
        1u64 << (3 * u32::from(self.chunk_depth))
    }

    /// The chunk holding the leaf whose canonical order key is `order_key`.
    pub fn chunk_of(self, order_key: u64) -> u64 {
        chunk_of_order_key(order_key, self.chunk_depth, self.finest)
    }
}

/// What one chunk contributes to the mesh (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChunkPart {
    /// The chunk's index at its depth.
    pub chunk: u64,
    /// Ids of the chunk's vertices, increasing.
    pub ids: Vec<VertexId>,
    /// Index among the chunk's output vertices of each id's first copy.
    pub first: Vec<u32>,
    /// Number of output copies of each id (1 unless it was split).
    pub copies: Vec<u32>,
    /// Position of each id (unit cube).
    pub positions: Vec<DVec3>,
    /// Unit normal of each id (empty unless asked for).
    pub normals: Vec<DVec3>,
    /// Density of each id (empty unless asked for).
    pub densities: Vec<f64>,
    /// Vertex colours, when asked for.
    pub colors: Vec<[u8; 3]>,
    /// The chunk's faces in canonical order, by vertex id.
    pub faces: Vec<[VertexId; 3]>,
    /// The key of each face.
    pub face_keys: Vec<FaceKey>,
    /// `(face, vertex, copy)` for each face around a vertex of this chunk that uses a copy
    /// other than the first, increasing.
    pub moved: Vec<(FaceKey, VertexId, u32)>,
    /// The other chunks owning a face that uses one of this chunk's vertices, increasing
    /// (from the halo: in a sparse tree they need not be the chunk's neighbours).
    pub reach: Vec<u64>,
    /// The faces (indices into `faces`, increasing) that rounding to floats may damage
    /// (`precision::is_suspect`) with positions mapped as `suspect_map` says: the float
    /// guard's damage pass looks at these alone.
    pub suspects: Vec<u32>,
    /// Where the mapping the suspects were found with sends the unit cube's corners
    /// `(0, 0, 0)` and `(1, 1, 1)` (the store's placement, `StoreHeader::to_input`). An
    /// assembly whose map sends them elsewhere looks at every face.
    pub suspect_map: [DVec3; 2],
}

impl ChunkPart {
    /// Number of output vertices (copies included).
    pub fn vertex_count(&self) -> u64 {
        self.copies.iter().map(|&c| u64::from(c)).sum()
    }

    /// Bytes of memory the part's columns hold (their lengths, not capacities).
    pub fn heap_bytes(&self) -> u64 {
        use std::mem::size_of_val;
        let bytes = size_of_val(&self.ids[..])
            + size_of_val(&self.first[..])
            + size_of_val(&self.copies[..])
            + size_of_val(&self.positions[..])
            + size_of_val(&self.normals[..])
            + size_of_val(&self.densities[..])
            + size_of_val(&self.colors[..])
            + size_of_val(&self.faces[..])
            + size_of_val(&self.face_keys[..])
            + size_of_val(&self.moved[..])
            + size_of_val(&self.reach[..])
            + size_of_val(&self.suspects[..]);
        (bytes + std::mem::size_of::<ChunkPart>()) as u64
    }

    /// Number of vertices added by splitting.
    pub fn split_vertices(&self) -> u64 {
        self.copies.iter().map(|&c| u64::from(c) - 1).sum()
    }

    /// The index among this chunk's output vertices of `id` as used by face `key`, when the
    /// chunk owns `id`.
    pub fn local_index(&self, id: VertexId, key: &FaceKey) -> Option<u32> {
        let rank = self.ids.binary_search(&id).ok()?;
        Some(self.local_index_at(rank, id, key))
    }

    /// As [`ChunkPart::local_index`], for the vertex at `rank` in `ids` (found already).
    pub fn local_index_at(&self, rank: usize, id: VertexId, key: &FaceKey) -> u32 {
        let copy = if self.copies[rank] > 1 {
            self.moved
                .binary_search_by(|m| (m.0, m.1).cmp(&(*key, id)))
                .map_or(0, |i| self.moved[i].2)
        } else {
            0
        };
        self.first[rank] + copy
    }

    /// The faces a pass of `pick` must look at, with positions mapped by `map`: for a float
    /// guard's damage pass that takes only the picked faces (`every_face` false), the
    /// suspects when `map` is the one they were found with; else every face.
    pub(crate) fn faces_to_check(
        &self,
        pick: Pick<'_>,
        every_face: bool,
        map: &dyn Fn(DVec3) -> DVec3,
    ) -> FacesToCheck<'_> {
        let suspects_do = matches!(pick, Pick::Damaged)
            && !every_face
            && map(DVec3::ZERO) == self.suspect_map[0]
            && map(DVec3::ONE) == self.suspect_map[1];
        if suspects_do {
            FacesToCheck::Some(&self.suspects)
        } else {
            FacesToCheck::All(self.faces.len())
        }
    }

    /// True when the columns agree in length with each other and with `options`.
    pub fn is_consistent(&self, options: &ExtractOptions) -> bool {
        let n = self.ids.len();
        self.first.len() == n
            && self.copies.len() == n
            && self.positions.len() == n
            && self.normals.len() == if options.normals { n } else { 0 }
            && self.densities.len() == if options.density { n } else { 0 }
            && self.colors.len() == if options.colors { n } else { 0 }
            && self.face_keys.len() == self.faces.len()
            && self.copies.iter().all(|&c| c >= 1)
            && self.suspects.windows(2).all(|w| w[0] < w[1])
            && self
                .suspects
                .last()
                .map_or(true, |&f| (f as usize) < self.faces.len())
    }
}

/// What the start of a chunk file's body says of the float guard's suspects
/// (`ChunkPart::suspects`): their number and where the map they were found with sends the
/// unit cube's corners. The damage pass reads it alone to skip the chunks without any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SuspectSummary {
    /// Number of suspect faces.
    pub suspects: u64,
    /// `ChunkPart::suspect_map`.
    pub map: [DVec3; 2],
}

/// The faces of a part a damage pass looks at ([`ChunkPart::faces_to_check`]).
pub(crate) enum FacesToCheck<'p> {
    /// These (increasing indices into the part's faces).
    Some(&'p [u32]),
    /// All of the part's this many faces.
    All(usize),
}

impl FacesToCheck<'_> {
    /// The face indices, increasing.
    pub(crate) fn iter(&self) -> Box<dyn Iterator<Item = usize> + '_> {
        match self {
            FacesToCheck::Some(faces) => Box::new(faces.iter().map(|&f| f as usize)),
            FacesToCheck::All(n) => Box::new(0..*n),
        }
    }
}

/// Contours chunk `chunk` (of depth `options.chunk_depth`) with its halo; with `split`, also
/// decides the fans of its pinched vertices; marks the faces floats may damage, with
/// positions mapped into the store's input coordinates (`ChunkPart::suspects`).
pub fn contour_part<F: ImplicitField + ?Sized>(
    grid: &DualGrid<'_>,
    field: &F,
    options: &ExtractOptions,
    chunk: u64,
    split: bool,
) -> ChunkPart {
    let layout = ChunkLayout::new(options.chunk_depth, grid.finest());
    let contourer = CellContourer::for_options(field, grid.store(), options);
    let mut out = CellTriangles::default();
    let contourer = std::cell::RefCell::new(contourer);
    grid.for_each_indexed_halo_cell(
        layout.chunk_depth,
        chunk,
        |halo| contourer.borrow_mut().begin_chunk(halo),
        |cell, _, indices| {
            contourer
                .borrow_mut()
                .contour_indexed(cell, indices, &mut out)
        },
    );
    let CellTriangles {
        mut triangles,
        mut vertices,
    } = out;
    vertices.sort_unstable_by_key(|v| v.id);
    vertices.dedup_by_key(|v| v.id);
    triangles.sort_unstable_by_key(|t| t.0);
    let mine = |owner_key: u64| layout.chunk_of(owner_key) == chunk;
    let local = |id: VertexId| -> u32 {
        vertices
            .binary_search_by_key(&id, |v| v.id)
            .expect("every triangle's vertex was collected with it") as u32
    };
    let local_triangles: Vec<[u32; 3]> = triangles.iter().map(|(_, t)| t.map(local)).collect();
    let fans = if split {
        vertex_fans(&local_triangles, |v| {
            mine(vertex_owner_key(vertices[v as usize].id))
        })
    } else {
        Vec::new()
    };
    let mut part = ChunkPart {
        chunk,
        ..ChunkPart::default()
    };
    let mut next = 0u32;
    for (v, vertex) in vertices.iter().enumerate() {
        if !mine(vertex_owner_key(vertex.id)) {
            continue;
        }
        let copies = fans
            .binary_search_by_key(&(v as u32), |f| f.vertex)
            .map_or(1, |i| fans[i].fans);
        part.ids.push(vertex.id);
        part.first.push(next);
        part.copies.push(copies);
        part.positions.push(vertex.position);
        if options.normals {
            part.normals.push(vertex.normal);
        }
        if options.density {
            part.densities.push(vertex.density);
        }
        if options.colors {
            part.colors.push(vertex.color);
        }
        next += copies;
    }
    for split in &fans {
        let id = vertices[split.vertex as usize].id;
        for &(face, copy) in &split.moved {
            part.moved.push((triangles[face as usize].0, id, copy));
        }
    }
    part.moved.sort_unstable();
    let header = grid.store().header();
    let map = |p| header.to_input(p);
    part.suspect_map = [map(DVec3::ZERO), map(DVec3::ONE)];
    for ((key, triangle), local) in triangles.into_iter().zip(&local_triangles) {
        if mine(key.owner) {
            let corners = local.map(|v| map(vertices[v as usize].position));
            if is_suspect(&corners) {
                part.suspects.push(part.faces.len() as u32);
            }
            part.faces.push(triangle);
            part.face_keys.push(key);
        } else if triangle.iter().any(|&id| mine(vertex_owner_key(id))) {
            part.reach.push(layout.chunk_of(key.owner));
        }
    }
    part.reach.sort_unstable();
    part.reach.dedup();
    part
}

/// The vertex schema of the extracted mesh: positions of `precision`, `f32` normals when
/// asked for, a `density` extra when asked for.
pub fn output_schema(options: &ExtractOptions, precision: Precision) -> PointSchema {
    let mut schema = PointSchema::positions(precision.scalar());
    if options.normals {
        schema.normal_type = Some(ScalarType::F32);
    }
    if options.density {
        schema.extras.push((DENSITY.to_string(), ScalarType::F32));
    }
    schema.has_colors = options.colors;
    schema
}

/// Where the assembly finds the chunks' parts.
pub trait PartSource {
    /// The chunks that have parts (the occupied ones), increasing.
    fn chunks(&self) -> &[u64];

    /// The position of chunk `k` in [`PartSource::chunks`].
    ///
    /// # Errors
    /// `Error::InvalidArgument` when `k` is not one of them.
    fn position(&self, k: u64) -> Result<usize> {
        self.chunks()
            .binary_search(&k)
            .map_err(|_| Error::InvalidArgument(format!("chunk {k} holds no leaves")))
    }

    /// Number of output vertices of chunk `k` (without necessarily loading the part).
    ///
    /// # Errors
    /// When the part cannot be read.
    fn vertex_count(&self, k: u64) -> Result<u64>;

    /// The part of chunk `k`.
    ///
    /// # Errors
    /// When the part cannot be read or is malformed.
    fn load(&self, k: u64) -> Result<Arc<ChunkPart>>;

    /// What chunk `k` says of its float-guard suspects without loading its part (`None`:
    /// the source cannot tell, and a damage pass loads the part).
    ///
    /// # Errors
    /// When the part's file cannot be read.
    fn suspects(&self, _k: u64) -> Result<Option<SuspectSummary>> {
        Ok(None)
    }
}

/// True when a pass of `pick` that takes only the picked faces (`every_face` false) may skip
/// chunk `k` unloaded: a star pass that knows where the stars lie, or a damage pass (with
/// positions mapped by `map`) whose chunk says it has no suspects for this map. A pass that
/// numbers every face skips nothing and reads no chunk's first bytes.
pub(crate) fn skips_chunk(
    parts: &dyn PartSource,
    pick: Pick<'_>,
    every_face: bool,
    k: u64,
    map: &dyn Fn(DVec3) -> DVec3,
) -> Result<bool> {
    if every_face {
        return Ok(false);
    }
    if !pick.visits(k) {
        return Ok(true);
    }
    if !matches!(pick, Pick::Damaged) {
        return Ok(false);
    }
    Ok(parts
        .suspects(k)?
        .is_some_and(|s| s.suspects == 0 && s.map == [map(DVec3::ZERO), map(DVec3::ONE)]))
}

/// Parts held in memory: the occupied chunks, increasing, and their parts.
pub struct MemoryParts {
    chunks: Vec<u64>,
    parts: Vec<Arc<ChunkPart>>,
}

impl MemoryParts {
    /// The parts of `chunks` (increasing), `parts[i]` the part of `chunks[i]`.
    ///
    /// # Errors
    /// `Error::InvalidArgument` when the lengths differ or a part is of another chunk.
    pub fn new(chunks: Vec<u64>, parts: Vec<Arc<ChunkPart>>) -> Result<MemoryParts> {
        let fits = chunks.len() == parts.len()
            && chunks.windows(2).all(|w| w[0] < w[1])
            && chunks.iter().zip(&parts).all(|(&k, p)| p.chunk == k);
        if !fits {
            return Err(Error::InvalidArgument(
                "the parts do not match the chunk list".to_string(),
            ));
        }
        Ok(MemoryParts { chunks, parts })
    }
}

impl PartSource for MemoryParts {
    fn chunks(&self) -> &[u64] {
        &self.chunks
    }
    fn vertex_count(&self, k: u64) -> Result<u64> {
        self.load(k).map(|p| p.vertex_count())
    }
    fn load(&self, k: u64) -> Result<Arc<ChunkPart>> {
        Ok(Arc::clone(&self.parts[self.position(k)?]))
    }
}

/// Where the assembly writes: a mesh in memory or a `MeshSink`.
pub trait MeshOut {
    /// Appends vertices.
    ///
    /// # Errors
    /// The sink's write errors.
    fn vertices(&mut self, chunk: &PointChunk) -> Result<()>;

    /// Appends faces.
    ///
    /// # Errors
    /// The sink's write errors.
    fn faces(&mut self, faces: &FaceList) -> Result<()>;
}

impl MeshOut for PolyMesh {
    fn vertices(&mut self, chunk: &PointChunk) -> Result<()> {
        self.vertices.extend_from(chunk);
        Ok(())
    }
    fn faces(&mut self, faces: &FaceList) -> Result<()> {
        self.faces.extend_from(faces, 0);
        Ok(())
    }
}

impl MeshOut for Box<dyn MeshSink> {
    fn vertices(&mut self, chunk: &PointChunk) -> Result<()> {
        self.write_vertices(chunk)
    }
    fn faces(&mut self, faces: &FaceList) -> Result<()> {
        self.write_faces(faces)
    }
}

/// What an assembly wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AssemblyReport {
    /// Vertices written (split copies included).
    pub vertices: u64,
    /// Triangles written.
    pub triangles: u64,
    /// Vertices added by splitting pinches.
    pub split_vertices: u64,
    /// Vertices written off their own rounded position: merged by a collapse, or moved a
    /// float step so that a triangle's corners stay apart (`dmc::precision`; 0 for doubles).
    pub float_moved: u64,
    /// Vertices removed by collapsing edges too short for floats, two faces each
    /// (`dmc::precision`; 0 for doubles).
    pub float_merged: u64,
}

/// Streams the parts of `parts` into `out` with `f64` positions (mapped by `map`): all
/// faces chunk by chunk, then all vertices chunk by chunk. See [`assemble_as`].
///
/// # Errors
/// As [`assemble_as`].
pub fn assemble(
    parts: &dyn PartSource,
    layout: ChunkLayout,
    options: &ExtractOptions,
    map: &dyn Fn(DVec3) -> DVec3,
    out: &mut dyn MeshOut,
) -> Result<AssemblyReport> {
    let job = std::path::Path::new("(in memory)");
    assemble_as(parts, layout, options, Precision::Double, job, map, out)
}

/// Streams the parts of `parts` into `out`: all faces chunk by chunk, then all vertices
/// chunk by chunk (positions mapped by `map`, then rounded to `precision` as
/// `dmc::precision` says: for floats its guard walks the faces once or twice before any is
/// written, `guard_positions`, and the faces and vertices written are those its collapses
/// leave).
///
/// # Errors
/// `Error::InvalidArgument` when the mesh would have more than `u32::MAX` vertices or a part
/// does not fit the others (a face using a vertex its owner does not list); the stage error
/// `ExtractError::FloatsCollide` of `job` when floats cannot keep a triangle's corners
/// apart; the errors of `parts` and `out`.
pub fn assemble_as(
    parts: &dyn PartSource,
    layout: ChunkLayout,
    options: &ExtractOptions,
    precision: Precision,
    job: &std::path::Path,
    map: &dyn Fn(DVec3) -> DVec3,
    out: &mut dyn MeshOut,
) -> Result<AssemblyReport> {
    let all = 0..parts.chunks().len();
    let positions = guard_positions(precision, job, &mut |pick, out| {
        assemble_range(
            parts,
            layout,
            options,
            precision,
            map,
            all.clone(),
            pick,
            out,
        )
        .map(|_| ())
    })?;
    let mut streamed = Streamed::new(positions, out);
    let mut report = assemble_range(
        parts,
        layout,
        options,
        precision,
        map,
        all,
        Pick::Nothing,
        &mut streamed,
    )?;
    let written = streamed.finish();
    report.vertices -= written.float_merged;
    (report.triangles, report.float_moved, report.float_merged) =
        (written.triangles, written.float_moved, written.float_merged);
    Ok(report)
}

/// A face the float guard looks at (`dmc::precision`): its output indices and its corners'
/// output positions.
pub(crate) type NearFace = Face;

/// The float guard's decision (`dmc::precision`) for the mesh whose faces `pass` walks: each
/// call walks all of them in output order, handing `out` the faces its pick picks. For
/// floats, a pass for the damaged faces, then, when there are any, one for the faces around
/// their corners; no pass for doubles. `job` names the job in the guard's error.
///
/// # Errors
/// The errors of `pass`; the stage error `ExtractError::FloatsCollide` of `job` when floats
/// cannot keep a triangle's corners apart.
pub(crate) fn guard_positions(
    precision: Precision,
    job: &std::path::Path,
    pass: &mut dyn FnMut(Pick<'_>, &mut dyn AssemblyOut) -> Result<()>,
) -> Result<OutputPositions> {
    let mut guard = FloatGuard::new(precision);
    if guard.looks() {
        let mut damaged = Picked::default();
        pass(Pick::Damaged, &mut damaged)?;
        for (corners, positions) in damaged.faces {
            guard.record(corners, positions);
        }
        let wanted = guard.wanted();
        if !wanted.is_empty() {
            // Where the damage pass said where they lie, the star pass looks there alone.
            let mut hints = damaged.hints;
            hints.finish();
            let visit = (!hints.is_empty()).then_some(&hints);
            let mut stars = Picked::default();
            pass(Pick::Touching(&wanted, visit), &mut stars)?;
            for (corners, positions) in stars.faces {
                guard.star_face(corners, positions);
            }
        }
    }
    guard.resolve().map_err(|e| Error::stage(job, e))
}

/// The faces a guard pass picked, in output order (it takes neither the other faces nor
/// vertices), and where the pass said the faces around their corners lie.
#[derive(Default)]
struct Picked {
    faces: Vec<Face>,
    hints: StarHints,
}

impl AssemblyOut for Picked {
    fn faces(&mut self, _: &FaceList, picked: &[NearFace]) -> Result<()> {
        self.faces.extend_from_slice(picked);
        Ok(())
    }

    fn star_hints(&mut self, hints: &StarHints) {
        self.hints.extend(hints);
    }

    fn wants_faces(&self) -> bool {
        false
    }

    fn wants_vertices(&self) -> bool {
        false
    }

    fn vertices(&mut self, _: PointChunk) -> Result<()> {
        Ok(())
    }

    fn copies(&mut self, _: PointChunk) -> Result<()> {
        Ok(())
    }
}

/// Where an assembly of a range of chunks hands its output, in this order: every chunk's
/// faces (with those of them its pick picks, for the float guard), then every chunk's
/// vertices (positions not rounded yet), then the pinch copies of a trimmed mesh. One
/// process streams them into a mesh output ([`Streamed`]), after the guard's passes
/// ([`guard_positions`]); an assembly task saves them, with the damaged faces, in its piece
/// file (`dmc::pieces`), and the finish makes the guard's passes over the pieces, then streams
/// them in task order.
pub(crate) trait AssemblyOut {
    /// One chunk's faces, by output vertex index, and those of them the pass picked
    /// (`dmc::precision::Pick`), with their corners' output positions.
    ///
    /// # Errors
    /// The output's write errors.
    fn faces(&mut self, faces: &FaceList, picked: &[NearFace]) -> Result<()>;

    /// Where the faces around the corners of the faces picked in the next call of `faces`
    /// lie (`precision::StarHints`): a star pass then looks only there when a damage pass
    /// said it for all its picks. Said only by assemblies over the chunks' parts, before
    /// their `faces`.
    fn star_hints(&mut self, _hints: &StarHints) {}

    /// False when the output takes only the picked faces (a float guard's pass): the
    /// assembly then need not number the others.
    fn wants_faces(&self) -> bool {
        true
    }

    /// False when the output takes only faces (a float guard's pass): the assembly then
    /// stops after them.
    fn wants_vertices(&self) -> bool {
        true
    }

    /// One chunk's output vertices, in index order.
    ///
    /// # Errors
    /// As `faces`, and the float guard's when it resolves.
    fn vertices(&mut self, vertices: PointChunk) -> Result<()>;

    /// One chunk's pinch copies (after all chunks' vertices).
    ///
    /// # Errors
    /// As `vertices`.
    fn copies(&mut self, copies: PointChunk) -> Result<()>;
}

/// The assembly's output in one process, once the float guard has decided
/// ([`guard_positions`]): faces renumbered past the vertices its collapses removed (those
/// faces left out) and streamed into a mesh output, then every vertex rounded (merged, moved
/// or left out where the guard says) in output order.
pub(crate) struct Streamed<'o> {
    positions: OutputPositions,
    out: &'o mut dyn MeshOut,
    /// Vertices handed on so far, in the numbering before the collapses.
    handed: u64,
    triangles: u64,
}

/// What [`Streamed`] wrote: triangles, and the guard's moved and merged vertices.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Written {
    pub triangles: u64,
    pub float_moved: u64,
    pub float_merged: u64,
}

impl<'o> Streamed<'o> {
    /// Streams into `out` what the guard's `positions` say.
    pub(crate) fn new(positions: OutputPositions, out: &'o mut dyn MeshOut) -> Streamed<'o> {
        Streamed {
            positions,
            out,
            handed: 0,
            triangles: 0,
        }
    }

    /// What was written.
    pub(crate) fn finish(self) -> Written {
        Written {
            triangles: self.triangles,
            float_moved: self.positions.moved() as u64,
            float_merged: self.positions.merged() as u64,
        }
    }
}

impl AssemblyOut for Streamed<'_> {
    fn faces(&mut self, faces: &FaceList, _: &[NearFace]) -> Result<()> {
        let faces = self.positions.faces(faces);
        self.triangles += faces.len() as u64;
        self.out.faces(&faces)
    }

    fn vertices(&mut self, mut vertices: PointChunk) -> Result<()> {
        let first = self.handed;
        self.handed += vertices.len() as u64;
        self.positions.apply(&mut vertices, first);
        self.out.vertices(&vertices)
    }

    fn copies(&mut self, copies: PointChunk) -> Result<()> {
        self.vertices(copies)
    }
}

/// The chunks at positions `range` of `parts`' list assembled into `out`: their faces chunk
/// by chunk (indices into the whole mesh's vertices, with the faces `pick` picks for the
/// float guard), then their vertices chunk by chunk (unless `out` takes only faces). The
/// report's vertices are the whole mesh's before any collapse, its triangles and moves left
/// to `out`.
///
/// # Errors
/// As [`assemble_as`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn assemble_range(
    parts: &dyn PartSource,
    layout: ChunkLayout,
    options: &ExtractOptions,
    precision: Precision,
    map: &dyn Fn(DVec3) -> DVec3,
    range: std::ops::Range<usize>,
    pick: Pick<'_>,
    out: &mut dyn AssemblyOut,
) -> Result<AssemblyReport> {
    let chunks = parts.chunks();
    let mut bases = Vec::with_capacity(chunks.len());
    let mut total = 0u64;
    for &k in chunks {
        bases.push(total);
        total += parts.vertex_count(k)?;
    }
    if total > u64::from(u32::MAX) {
        return Err(Error::InvalidArgument(format!(
            "the mesh would have {total} vertices, more than a u32 index holds"
        )));
    }
    let schema = output_schema(options, precision);
    let mut report = AssemblyReport {
        vertices: total,
        ..AssemblyReport::default()
    };
    let single = pick.needs_positions();
    let every_face = out.wants_faces();
    let damage = matches!(pick, Pick::Damaged);
    let mut neighbours: HashMap<u64, Arc<ChunkPart>> = HashMap::new();
    for &k in &chunks[range.clone()] {
        if skips_chunk(parts, pick, every_face, k, map)? {
            continue;
        }
        let part = parts.load(k)?;
        report.split_vertices += part.split_vertices();
        let mut faces = FaceList::new();
        let mut near = Vec::new();
        let mut used: Vec<u64> = Vec::new();
        let mut hints = StarHints::default();
        for f in part.faces_to_check(pick, every_face, map).iter() {
            let (triangle, key) = (&part.faces[f], &part.face_keys[f]);
            if !every_face && !pick.may_pick(triangle) {
                continue;
            }
            let mut indices = [0u32; 3];
            let mut positions = [DVec3::ZERO; 3];
            let mut holders: [Option<Arc<ChunkPart>>; 3] = [None, None, None];
            for (((slot, position), holding), &id) in indices
                .iter_mut()
                .zip(&mut positions)
                .zip(&mut holders)
                .zip(triangle)
            {
                let owner = layout.chunk_of(vertex_owner_key(id));
                if !used.contains(&owner) {
                    used.push(owner);
                }
                let holder = if owner == k {
                    Arc::clone(&part)
                } else {
                    match neighbours.get(&owner) {
                        Some(p) => Arc::clone(p),
                        None => {
                            let p = parts.load(owner)?;
                            neighbours.insert(owner, Arc::clone(&p));
                            p
                        }
                    }
                };
                let rank = holder.ids.binary_search(&id).map_err(|_| {
                    Error::InvalidArgument(format!(
                        "chunk {k}: a face uses vertex {id:#x}, which chunk {owner} does not list"
                    ))
                })?;
                let local = holder.local_index_at(rank, id, key);
                *slot = (bases[parts.position(owner)?] + u64::from(local)) as u32;
                if single {
                    *position = map(holder.positions[rank]);
                }
                if damage {
                    *holding = Some(holder);
                }
            }
            if single && pick.picks(&indices, &positions) {
                near.push((indices, positions));
                // The faces around a corner are its owner's and those of the chunks the
                // owner's part reaches into.
                for holder in holders.iter().flatten() {
                    hints.chunks.push(holder.chunk);
                    hints.chunks.extend_from_slice(&holder.reach);
                }
                if damage {
                    hints.ids.extend_from_slice(triangle);
                }
            }
            if every_face {
                faces.push(&indices);
            }
        }
        if !hints.is_empty() {
            out.star_hints(&hints);
        }
        out.faces(&faces, &near)?;
        // The next chunk reaches into mostly the same neighbours; keep only those.
        neighbours.retain(|owner, _| used.contains(owner));
    }
    drop(neighbours);
    if !out.wants_vertices() {
        return Ok(report);
    }
    for &k in &chunks[range] {
        let part = parts.load(k)?;
        out.vertices(expand_vertices(&part, &schema, map))?;
    }
    Ok(report)
}

/// The output vertices of one part: each id repeated for its copies.
fn expand_vertices(
    part: &ChunkPart,
    schema: &PointSchema,
    map: &dyn Fn(DVec3) -> DVec3,
) -> PointChunk {
    let mut chunk = PointChunk::for_schema(schema);
    for (v, &copies) in part.copies.iter().enumerate() {
        for _ in 0..copies {
            chunk.positions.push(map(part.positions[v]));
            if let Some(&n) = part.normals.get(v) {
                chunk.normals.push(n);
            }
            if let (Some(column), Some(&d)) = (chunk.extras.first_mut(), part.densities.get(v)) {
                column.push(d);
            }
            if let Some(&c) = part.colors.get(v) {
                chunk.colors.push(c);
            }
        }
    }
    chunk
}
