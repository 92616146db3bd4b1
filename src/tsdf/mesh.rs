//! Meshing a fused volume: marching cubes over its blocks, crack-free across block borders.
//!
//! Every cell belongs to the block of its lowest corner; a block's cells that reach into the
//! next block on +x, +y or +z read those neighbours' voxels, so the two blocks around a border
//! see the same corner values and the shared cells exist exactly once. A vertex on a crossed
//! voxel edge is identified by the edge's global voxel coordinates and axis, so blocks agree
//! on it without coordination. Cells with a corner that no frame observed (weight 0) produce
//! nothing: surface appears only where it was seen, and is closed wherever the observed
//! surface is. Triangles face increasing TSDF, i.e. out of the object towards the cameras.
//!
//! Blocks are meshed in key order, in batches, and the edge→vertex map forgets edges that no
//! later block can share, so meshing memory follows a slab of blocks, not the volume (the
//! output mesh itself is still built in memory).
//!
//! Cells are contoured with the toolkit's per-cell marching cubes (`grid::cubes`) with the
//! asymptotic decider, whose face rule neighbours share, so the result is watertight and
//! manifold wherever every cell around a vertex was observed. Where the observed part ends,
//! two sheets of triangles can meet at one vertex whose other cells were not observed (a
//! pinch: the 150-frame 7-Scenes room had 81); such a vertex is split, one copy per fan of
//! its faces (`mesh::split`), so the mesh is edge- and vertex-manifold, open where the scan
//! is.

use rustc_hash::FxHashMap as HashMap;

use glam::DVec3;
use rayon::prelude::*;

use crate::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};
use crate::error::Result;
use crate::grid::cube_tables::{corner_coords, CENTRE, EDGE_CORNERS};
use crate::grid::cubes::{cell_triangles, crossing, FaceRule};
use crate::tsdf::blocks::BlockStore;
use crate::tsdf::lookup::VoxelLookup;
use crate::tsdf::volume::{voxel_index, BlockKey, BLOCK};

/// Corner samples of one block's cells: `(BLOCK + 1)³` values, NaN where unobserved.
struct BlockSamples {
    key: BlockKey,
    values: Vec<f32>,
    /// Colours at the same samples; empty when the volume has none.
    colors: Vec<[u8; 3]>,
}

const SIDE: usize = BLOCK + 1;

/// Blocks gathered per parallel batch (bounds memory: each holds `SIDE³` floats).
const BATCH: usize = 512;

/// The triangles of one block with vertices named by global edge (or private centre).
struct BlockSurface {
    key: BlockKey,
    /// Crossed edges: (global edge id, position, colour).
    edge_vertices: Vec<(EdgeId, DVec3, [u8; 3])>,
    /// Cell-centre vertices private to this block, with their colours.
    centre_vertices: Vec<(DVec3, [u8; 3])>,
    /// Triangles over local vertex references.
    triangles: Vec<[VertexRef; 3]>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
struct EdgeId {
    voxel: [i64; 3],
    axis: u8,
}

#[derive(Clone, Copy, Debug)]
enum VertexRef {
    Edge(EdgeId),
    Centre(u32),
}

/// Extracts the zero level set of the volume in `store` (voxel edge `voxel`, metres). When
/// the volume carries colour, every vertex gets the colour interpolated along its edge.
///
/// Vertices are welded across blocks, then pinched vertices are split (the copies appended
/// after the others), so the mesh is edge- and vertex-manifold; the output does not depend
/// on the thread count or on which blocks were spilled.
///
/// # Errors
/// `Error::Io` when spilled blocks cannot be read back.
pub fn extract_mesh(store: &mut BlockStore, voxel: f64) -> Result<PolyMesh> {
    let keys = store.keys();
    let with_color = store.with_color();
    let mut schema = PointSchema::positions(ScalarType::F32);
    schema.has_colors = with_color;
    let mut mesh = PolyMesh {
        vertices: PointChunk::for_schema(&schema),
        schema,
        faces: FaceList::new(),
    };
    let mut index_of: HashMap<EdgeId, u32> = HashMap::default();
    let mut slab = keys.first().map_or(0, |k| k.0[0]);
    let mut lookup = VoxelLookup::new(store, voxel);
    for batch in keys.chunks(BATCH) {
        let samples = batch
            .iter()
            .map(|&key| gather(&mut lookup, key, with_color))
            .collect::<Result<Vec<_>>>()?;
        lookup.clear();
        let surfaces: Vec<BlockSurface> = samples
            .par_iter()
            .map(|s| contour_block(s, voxel))
            .collect();
        for surface in surfaces {
            forget_passed_edges(&mut index_of, &mut slab, surface.key);
            append(&mut mesh, &mut index_of, surface);
        }
    }
    crate::mesh::split_nonmanifold(&mut mesh);
    Ok(mesh)
}

/// Blocks are visited in key order, x first: an edge whose lowest voxel has x below the
/// current block's first voxel column is shared only with blocks of smaller x, all done, so
/// its map entry can go. This bounds the map by one slab of blocks rather than the volume.
fn forget_passed_edges(index_of: &mut HashMap<EdgeId, u32>, slab: &mut i32, key: BlockKey) {
    if key.0[0] > *slab {
        *slab = key.0[0];
        let first_column = i64::from(key.0[0]) * BLOCK as i64;
        index_of.retain(|id, _| id.voxel[0] >= first_column);
    }
}

fn gather(lookup: &mut VoxelLookup<'_>, key: BlockKey, with_color: bool) -> Result<BlockSamples> {
    // The block itself and its 7 neighbours on the + sides, fetched once each.
    let neighbour = |o: usize| {
        let [x, y, z] = key.0;
        BlockKey([
            x + (o & 1) as i32,
            y + (o >> 1 & 1) as i32,
            z + (o >> 2 & 1) as i32,
        ])
    };
    for o in 0..8 {
        lookup.fetch(neighbour(o))?;
    }
    let blocks: Vec<Option<&crate::tsdf::volume::Block>> =
        (0..8).map(|o| lookup.cached(neighbour(o))).collect();
    let mut values = vec![f32::NAN; SIDE * SIDE * SIDE];
    let mut colors = if with_color {
        vec![[0u8; 3]; SIDE * SIDE * SIDE]
    } else {
        Vec::new()
    };
    for z in 0..SIDE {
        for y in 0..SIDE {
            for x in 0..SIDE {
                let (bx, by, bz) = (x / BLOCK, y / BLOCK, z / BLOCK);
                let Some(block) = blocks[bx + 2 * by + 4 * bz] else {
                    continue;
                };
                let local = voxel_index(x % BLOCK, y % BLOCK, z % BLOCK);
                if block.weight[local] > 0.0 {
                    let sample = x + SIDE * (y + SIDE * z);
                    values[sample] = block.tsdf[local];
                    if let (Some(out), Some(&c)) = (colors.get_mut(sample), block.color.get(local))
                    {
                        *out = c;
                    }
                }
            }
        }
    }
    Ok(BlockSamples {
        key,
        values,
        colors,
    })
}

fn contour_block(samples: &BlockSamples, voxel: f64) -> BlockSurface {
    let base = samples.key.0.map(|c| i64::from(c) * BLOCK as i64);
    let mut surface = BlockSurface {
        key: samples.key,
        edge_vertices: Vec::new(),
        centre_vertices: Vec::new(),
        triangles: Vec::new(),
    };
    for z in 0..BLOCK {
        for y in 0..BLOCK {
            for x in 0..BLOCK {
                let mut corners = [0.0f64; 8];
                let mut corner_colors = [[0u8; 3]; 8];
                let mut observed = true;
                for (c, value) in corners.iter_mut().enumerate() {
                    let [dx, dy, dz] = corner_coords(c as u8).map(usize::from);
                    let sample = (x + dx) + SIDE * ((y + dy) + SIDE * (z + dz));
                    let v = samples.values[sample];
                    observed &= !v.is_nan();
                    *value = f64::from(v);
                    if let Some(&color) = samples.colors.get(sample) {
                        corner_colors[c] = color;
                    }
                }
                if !observed {
                    continue;
                }
                let triangles = cell_triangles(&corners, 0.0, FaceRule::Asymptotic);
                if triangles.is_empty() {
                    continue;
                }
                let cell = [base[0] + x as i64, base[1] + y as i64, base[2] + z as i64];
                let cell = Cell {
                    origin: cell,
                    corners: &corners,
                    colors: &corner_colors,
                };
                contour_cell(&mut surface, &cell, triangles, voxel);
            }
        }
    }
    surface
}

/// One cell being contoured: its lowest corner (global voxel coordinates), corner values and
/// corner colours.
struct Cell<'a> {
    origin: [i64; 3],
    corners: &'a [f64; 8],
    colors: &'a [[u8; 3]; 8],
}

/// Colour at `t` between `a` and `b`, rounded.
fn lerp_color(a: [u8; 3], b: [u8; 3], t: f64) -> [u8; 3] {
    let mix = |i: usize| {
        (f64::from(a[i]) + (f64::from(b[i]) - f64::from(a[i])) * t)
            .round()
            .clamp(0.0, 255.0) as u8
    };
    [mix(0), mix(1), mix(2)]
}

fn contour_cell(surface: &mut BlockSurface, cell: &Cell<'_>, triangles: &[[u8; 3]], voxel: f64) {
    let corners = cell.corners;
    let colors = cell.colors;
    let cell = cell.origin;
    let corner_position = |c: u8| {
        let [dx, dy, dz] = corner_coords(c).map(i64::from);
        DVec3::new(
            (cell[0] + dx) as f64,
            (cell[1] + dy) as f64,
            (cell[2] + dz) as f64,
        ) * voxel
    };
    let edge_point = |e: u8| {
        let [a, b] = EDGE_CORNERS[e as usize];
        let t = crossing(corners[a as usize], corners[b as usize], 0.0);
        (
            corner_position(a).lerp(corner_position(b), t),
            lerp_color(colors[a as usize], colors[b as usize], t),
        )
    };
    let edge_id = |e: u8| {
        let [a, b] = EDGE_CORNERS[e as usize];
        let [dx, dy, dz] = corner_coords(a).map(i64::from);
        let axis = (0..3)
            .find(|&k| corner_coords(a)[k] != corner_coords(b)[k])
            .unwrap_or(0) as u8;
        EdgeId {
            voxel: [cell[0] + dx, cell[1] + dy, cell[2] + dz],
            axis,
        }
    };
    let mut centre: Option<u32> = None;
    for triangle in triangles {
        let refs = triangle.map(|e| {
            if e == CENTRE {
                let id = *centre.get_or_insert_with(|| {
                    let crossed: Vec<(DVec3, [u8; 3])> = (0..12u8)
                        .filter(|&e| {
                            let [a, b] = EDGE_CORNERS[e as usize];
                            (corners[a as usize] >= 0.0) != (corners[b as usize] >= 0.0)
                        })
                        .map(edge_point)
                        .collect();
                    let n = crossed.len().max(1) as f64;
                    let mean = crossed.iter().map(|c| c.0).sum::<DVec3>() / n;
                    let channel = |i: usize| {
                        (crossed.iter().map(|c| f64::from(c.1[i])).sum::<f64>() / n).round() as u8
                    };
                    surface
                        .centre_vertices
                        .push((mean, [channel(0), channel(1), channel(2)]));
                    (surface.centre_vertices.len() - 1) as u32
                });
                VertexRef::Centre(id)
            } else {
                let id = edge_id(e);
                let (position, color) = edge_point(e);
                surface.edge_vertices.push((id, position, color));
                VertexRef::Edge(id)
            }
        });
        surface.triangles.push(refs);
    }
}

fn append(mesh: &mut PolyMesh, index_of: &mut HashMap<EdgeId, u32>, surface: BlockSurface) {
    let with_color = mesh.schema.has_colors;
    for (id, position, color) in surface.edge_vertices {
        index_of.entry(id).or_insert_with(|| {
            mesh.vertices.positions.push(position);
            if with_color {
                mesh.vertices.colors.push(color);
            }
            (mesh.vertices.positions.len() - 1) as u32
        });
    }
    let centre_base = mesh.vertices.positions.len() as u32;
    for (position, color) in surface.centre_vertices {
        mesh.vertices.positions.push(position);
        if with_color {
            mesh.vertices.colors.push(color);
        }
    }
    for triangle in surface.triangles {
        let face = triangle.map(|r| match r {
            VertexRef::Edge(id) => index_of[&id],
            VertexRef::Centre(i) => centre_base + i,
        });
        mesh.faces.push(&face);
    }
}
