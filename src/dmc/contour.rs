//! Contouring one dual cell: field values at its eight dual vertices, the marching-cubes
//! triangles of the shared per-cell step (`grid::cubes::cell_triangles`), global vertex ids
//! from the crossed dual edges, and the collapse of triangles that degenerate cells make.
//!
//! This module owns vertex identity and placement. It does not enumerate cells (`dual_grid`)
//! or order the output (`chunks`).
//!
//! # Vertex identity
//! A crossed dual edge joins two face-adjacent leaves; of the two, the *small* one is the
//! deeper (the lower one along the edge's axis when they have the same depth), and the other
//! is the leaf across one of its six faces. The id is `(Morton key of the small leaf's minimal
//! corner at the finest depth, its depth, the face number)`, packed in a `u128`: every chunk
//! computes the same id and the same position (from the two leaves alone, always from the
//! lower end of the edge) for a shared vertex, with no global table. The rare private vertex a
//! marching-cubes case puts inside a cell gets the id of the cell's owner leaf (the Morton key
//! of its minimal corner) with the marker `0xFF00 | corner` in the low bits (the owner's corner
//! at the cell's point). Either way the Morton key in the high bits names a leaf, the vertex's
//! *owner leaf*, and the chunk holding that leaf owns the vertex.
//!
//! # Face identity
//! A face is identified and ordered by its [`FaceKey`]: the owner leaf of its cell (canonical
//! leaf order), the cell's point, and the triangle's rank among the cell's triangles.
//!
//! # Degenerate cells
//! Where a leaf repeats, several cube edges are the same dual edge and give the same id; a
//! triangle with a repeated id is dropped. What remains is watertight and manifold (tested on
//! random adaptive octrees with random fields in `tests/dmc`).
//!
//! # References
//! - S. Schaefer, J. Warren, "Dual Marching Cubes: Primal Contouring of Dual Grids",
//!   Pacific Graphics 2004.

use std::cell::RefCell;
use std::collections::HashMap;

use glam::DVec3;

use serde::{Deserialize, Serialize};

use super::dual_grid::{leaf_order_key, DualCell, HaloLeaves, Leaf, LeafNode};
use super::sampling_depth::SamplingDepth;
use super::{ExtractOptions, FieldEvaluator, ImplicitField};
use crate::grid::cube_tables::{CENTRE, EDGE_CORNERS};
use crate::grid::cubes::{cell_triangles, crossing, FaceRule};
use crate::octree::key::NodeKey;
use crate::octree::record::NO_COLOR;
use crate::octree::store::OctreeStore;

/// The field at a leaf's centre, through the node holding it: the leaf itself when it is a
/// node of the store, else its parent (a virtual leaf is an absent child). The value
/// `ImplicitField::values_at_leaf_centres` gives, as for a chunk's leaves.
fn leaf_value(field: &mut dyn FieldEvaluator, store: &OctreeStore, leaf: Leaf) -> f64 {
    let node = match store.find(leaf.depth, leaf.key) {
        Some(i) => Some((leaf.depth, i)),
        None if leaf.depth > 0 => store
            .find(leaf.depth - 1, leaf.key.parent())
            .map(|i| (leaf.depth - 1, i)),
        None => None,
    };
    let Some((depth, index)) = node else {
        return field.value(leaf.centre());
    };
    let node = LeafNode {
        depth,
        index: index as u32,
    };
    let mut out = Vec::with_capacity(1);
    field.values_at_leaf_centres(&[leaf], &[node], &mut out);
    out[0]
}

/// The field at `p`, a point inside `leaf`, through the node holding it (see `leaf_value`).
fn value_in_leaf(field: &mut dyn FieldEvaluator, store: &OctreeStore, leaf: Leaf, p: DVec3) -> f64 {
    if let Some(i) = store.find(leaf.depth, leaf.key) {
        return field.value_in_node(leaf.depth, i as u32, p);
    }
    if leaf.depth > 0 {
        if let Some(i) = store.find(leaf.depth - 1, leaf.key.parent()) {
            return field.value_in_node(leaf.depth - 1, i as u32, p);
        }
    }
    field.value(p)
}

/// True when `p` falls in `leaf`'s cell as the field's evaluation sees it (floor of the
/// scaled coordinates, clamped to the cube).
fn leaf_holds(leaf: Leaf, p: DVec3) -> bool {
    let size = (1u64 << leaf.depth) as f64;
    let coords = leaf.key.coords();
    (0..3).all(|a| (p[a] * size).floor().clamp(0.0, size - 1.0) as i64 == i64::from(coords[a]))
}

/// The field at `p` on the dual edge between `a` and `b`: through whichever leaf holds it,
/// else by a plain evaluation.
/// `nodes` are the leaves' nodes (`LeafNode`) when known.
fn value_on_edge(
    field: &mut dyn FieldEvaluator,
    store: &OctreeStore,
    [a, b]: [Leaf; 2],
    nodes: [Option<LeafNode>; 2],
    p: DVec3,
) -> f64 {
    for (leaf, node) in [(a, nodes[0]), (b, nodes[1])] {
        if leaf_holds(leaf, p) {
            return match node {
                Some(n) => field.value_in_node(n.depth, n.index, p),
                None => value_in_leaf(field, store, leaf, p),
            };
        }
    }
    field.value(p)
}

/// The parent of a leaf (`None` for the root).
fn parent(leaf: Leaf) -> Option<Leaf> {
    (leaf.depth > 0).then(|| Leaf {
        depth: leaf.depth - 1,
        key: leaf.key.parent(),
    })
}

/// Regula-falsi steps refining each crossing on the field (see `refined_crossing`).
///
/// Measured on 1M-point tori (mean distance of the vertices to the true torus, in bounding
/// box diagonals; `tools/surface_error.py`): at depth 9, 0 steps 1.493e-5, 1 step 1.107e-5,
/// 2 steps 1.115e-5, 3 and 4 steps 1.115e-5 (converged); at depth 7 (200k points) 5.72e-5,
/// 3.95e-5, 4.00e-5, 4.00e-5. One step gets all the accuracy refinement can give (the
/// converged root of χ is no closer to the true surface), at half the evaluations of two;
/// none is 35-45% worse.
pub const REFINE_STEPS: usize = 1;

/// A global vertex id (see the module docs).
pub type VertexId = u128;

/// A vertex made by a chunk: its id, position (unit cube) and optional unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChunkVertex {
    /// The global id.
    pub id: VertexId,
    /// Position in unit-cube coordinates.
    pub position: DVec3,
    /// Unit normal (outward), zero when normals were not asked for.
    pub normal: DVec3,
    /// The sampling depth at the vertex (`sampling_depth`, PoissonRecon's `--density`
    /// value; the mean of the cell's crossings for a private vertex); 0 when densities were
    /// not asked for.
    pub density: f64,
    /// Mean colour of the samples in the edge's two leaves (their nearest ancestors' with
    /// samples when both are empty); grey when the store has no colours or none are near.
    pub color: [u8; 3],
}

/// The canonical identity and order of a face (see the module docs).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct FaceKey {
    /// Morton key of the minimal corner of the cell's owner leaf.
    pub owner: u64,
    /// Morton key of the cell's point (`DualCell::order_key`).
    pub cell: u64,
    /// Rank of the triangle among the cell's kept triangles.
    pub rank: u8,
}

/// The triangles of some cells, by global vertex id, and the vertices they use.
#[derive(Clone, Debug, Default)]
pub struct CellTriangles {
    /// `(face key, triangle)` in the order the cells were contoured.
    pub triangles: Vec<(FaceKey, [VertexId; 3])>,
    /// The vertices used (possibly repeated).
    pub vertices: Vec<ChunkVertex>,
}

/// Evaluates the field at leaf centres once per leaf and contours cells.
pub struct CellContourer<'f, F: ImplicitField + ?Sized> {
    field: &'f F,
    store: &'f OctreeStore,
    finest: u8,
    /// `+1` when the object is below the iso-value, `−1` when above.
    sign: f64,
    iso: f64,
    normals: bool,
    /// Give vertices the colours of nearby samples (when the store has colours).
    colors: bool,
    /// Give vertices their sampling depth (`None`: densities not asked for).
    sampling: Option<RefCell<SamplingDepth<'f>>>,
    /// The field's evaluator (its caches), for this contourer's thread.
    evaluator: RefCell<Box<dyn FieldEvaluator + 'f>>,
    values: HashMap<Leaf, f64>,
    /// The current chunk's leaves (`begin_chunk`), their nodes and their oriented values.
    halo: HaloLeaves,
    halo_values: Vec<f64>,
    /// Edge vertices made so far (a vertex is asked for by every triangle that uses it), and
    /// whether a kept triangle has used it yet.
    edge_vertices: RefCell<HashMap<VertexId, (ChunkVertex, bool), IdHash>>,
}

/// A hasher for ids that are already well spread (Morton keys and small tags): a multiply
/// and a fold, instead of SipHash. Only lookups use it, never an iteration order.
#[derive(Clone, Copy, Default)]
pub struct IdHash;

impl std::hash::BuildHasher for IdHash {
    type Hasher = IdHasher;
    fn build_hasher(&self) -> IdHasher {
        IdHasher(0)
    }
}

/// The hasher of [`IdHash`].
#[derive(Clone, Copy, Default)]
pub struct IdHasher(u64);

impl std::hash::Hasher for IdHasher {
    fn finish(&self) -> u64 {
        let h = (self.0 ^ (self.0 >> 29)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        h ^ (h >> 32)
    }
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(23) ^ i).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
    fn write_u128(&mut self, i: u128) {
        self.write_u64(i as u64);
        self.write_u64((i >> 64) as u64);
    }
}

impl<'f, F: ImplicitField + ?Sized> CellContourer<'f, F> {
    /// A contourer of `field − iso` (`inside_below`: the object is where the field is below
    /// the iso-value, as for signed distances; otherwise above, as for an indicator).
    pub fn new(
        field: &'f F,
        store: &'f OctreeStore,
        iso: f64,
        inside_below: bool,
        normals: bool,
    ) -> Self {
        CellContourer {
            field,
            store,
            finest: store.depth(),
            sign: if inside_below { 1.0 } else { -1.0 },
            iso,
            normals,
            colors: false,
            sampling: None,
            evaluator: RefCell::new(field.evaluator()),
            values: HashMap::new(),
            halo: HaloLeaves::default(),
            halo_values: Vec::new(),
            edge_vertices: RefCell::new(HashMap::default()),
        }
    }

    /// A contourer for `options` (iso-value, side, normals, colours).
    pub fn for_options(field: &'f F, store: &'f OctreeStore, options: &ExtractOptions) -> Self {
        let mut contourer = CellContourer::new(
            field,
            store,
            options.iso,
            options.inside_below,
            options.normals,
        );
        contourer.colors = options.colors;
        contourer.sampling = options
            .density
            .then(|| RefCell::new(SamplingDepth::new(store)));
        contourer
    }

    /// The oriented value at a leaf (positive outside).
    fn value(&mut self, leaf: Leaf) -> f64 {
        let (store, sign, iso) = (self.store, self.sign, self.iso);
        let evaluator = self.evaluator.get_mut();
        *self
            .values
            .entry(leaf)
            .or_insert_with(|| sign * (leaf_value(&mut **evaluator, store, leaf) - iso))
    }

    /// Starts a chunk whose cells are made of `halo`'s leaves (see
    /// `DualGrid::for_each_indexed_halo_cell`), for [`CellContourer::contour_indexed`].
    /// Evaluates the field at all of them at once (nearly every one is a corner of a cell
    /// the chunk contours).
    pub fn begin_chunk(&mut self, halo: &HaloLeaves) {
        self.halo.clone_from(halo);
        self.halo_values.clear();
        self.evaluator.get_mut().values_at_leaf_centres(
            &halo.leaves,
            &halo.nodes,
            &mut self.halo_values,
        );
        let (sign, iso) = (self.sign, self.iso);
        for v in &mut self.halo_values {
            *v = sign * (*v - iso);
        }
    }

    /// The oriented value at the leaf of index `i` in the chunk's table.
    fn halo_value(&self, i: usize) -> f64 {
        self.halo_values[i]
    }

    /// Contours `cell`, appending its triangles and vertices to `out`.
    pub fn contour(&mut self, cell: &DualCell, out: &mut CellTriangles) {
        let values: [f64; 8] = std::array::from_fn(|c| self.value(cell.leaves[c]));
        self.contour_values(cell, &values, &[None; 8], out);
    }

    /// [`CellContourer::contour`] for a cell of the chunk begun by `begin_chunk`, its leaves
    /// given by their indices in the chunk's table (`u32::MAX`: not in it).
    pub fn contour_indexed(
        &mut self,
        cell: &DualCell,
        indices: &[u32; 8],
        out: &mut CellTriangles,
    ) {
        let n = self.halo.leaves.len();
        let values: [f64; 8] = std::array::from_fn(|c| {
            let i = indices[c] as usize;
            if i < n {
                self.halo_value(i)
            } else {
                self.value(cell.leaves[c])
            }
        });
        let nodes: [Option<LeafNode>; 8] =
            std::array::from_fn(|c| self.halo.nodes.get(indices[c] as usize).copied());
        self.contour_values(cell, &values, &nodes, out);
    }

    /// Contours `cell` given the oriented values at its leaves (and their nodes, when known).
    fn contour_values(
        &mut self,
        cell: &DualCell,
        values: &[f64; 8],
        nodes: &[Option<LeafNode>; 8],
        out: &mut CellTriangles,
    ) {
        let values = *values;
        if values.iter().any(|v| !v.is_finite()) {
            return;
        }
        let triangles = cell_triangles(&values, 0.0, FaceRule::Asymptotic);
        if triangles.is_empty() {
            return;
        }
        let Some(owner_octant) = cell.owner_octant(self.finest) else {
            return;
        };
        let owner = leaf_order_key(cell.leaves[owner_octant], self.finest);
        let order = cell.order_key();
        let mut rank = 0u8;
        let edge_vertex = |edge: u8| -> Option<ChunkVertex> {
            let [a, b] = EDGE_CORNERS[usize::from(edge)];
            let (la, lb) = (cell.leaves[usize::from(a)], cell.leaves[usize::from(b)]);
            (la != lb).then(|| {
                self.edge_vertex(
                    [la, lb],
                    [nodes[usize::from(a)], nodes[usize::from(b)]],
                    values[usize::from(a)],
                    values[usize::from(b)],
                    usize::from(edge) / 4,
                )
            })
        };
        let mut centre: Option<(ChunkVertex, bool)> = None;
        for tri in triangles {
            let mut corners = [None; 3];
            for (slot, &edge) in corners.iter_mut().zip(tri) {
                *slot = if edge == CENTRE {
                    if centre.is_none() {
                        centre = self.centre_vertex(cell, nodes, owner, owner_octant, &values);
                    }
                    centre.map(|(v, _)| v)
                } else {
                    edge_vertex(edge)
                };
            }
            let [Some(v0), Some(v1), Some(v2)] = corners else {
                continue;
            };
            if v0.id == v1.id || v1.id == v2.id || v0.id == v2.id {
                continue;
            }
            let key = FaceKey {
                owner,
                cell: order,
                rank,
            };
            rank += 1;
            out.triangles.push((key, [v0.id, v1.id, v2.id]));
            // Each vertex once per chunk: edge vertices when a kept triangle first uses
            // them, the cell's private vertex at its first use.
            for v in [v0, v1, v2] {
                if let Some((c, used)) = centre.as_mut().filter(|(c, _)| c.id == v.id) {
                    if !*used {
                        *used = true;
                        out.vertices.push(*c);
                    }
                } else if let Some((_, used)) = self.edge_vertices.borrow_mut().get_mut(&v.id) {
                    if !*used {
                        *used = true;
                        out.vertices.push(v);
                    }
                }
            }
        }
    }

    /// The vertex on the dual edge from `lower` to `upper` along `axis` (their nodes in
    /// `nodes`, when known).
    fn edge_vertex(
        &self,
        [lower, upper]: [Leaf; 2],
        nodes: [Option<LeafNode>; 2],
        va: f64,
        vb: f64,
        axis: usize,
    ) -> ChunkVertex {
        let id = edge_id(lower, upper, axis, self.finest);
        if let Some((v, _)) = self.edge_vertices.borrow().get(&id) {
            return *v;
        }
        let (ca, cb) = (lower.centre(), upper.centre());
        let position = ca + (cb - ca) * self.refined_crossing([lower, upper], nodes, va, vb);
        let vertex = ChunkVertex {
            id,
            position,
            normal: self.normal_at(position),
            density: self.sampling_depth(position),
            color: self.edge_color(lower, upper),
        };
        self.edge_vertices.borrow_mut().insert(id, (vertex, false));
        vertex
    }

    /// Where `field = iso` along the dual edge `ca → cb` (values `va`, `vb` of opposite
    /// signs), as a fraction of the edge: the linear crossing, then `REFINE_STEPS` steps of
    /// the Illinois variant of regula falsi on the field itself, since χ is not linear
    /// between leaf centres. A function of the edge alone, so every chunk agrees.
    fn refined_crossing(
        &self,
        [lower, upper]: [Leaf; 2],
        nodes: [Option<LeafNode>; 2],
        va: f64,
        vb: f64,
    ) -> f64 {
        let (ca, cb) = (lower.centre(), upper.centre());
        let (mut t0, mut f0, mut t1, mut f1) = (0.0, va, 1.0, vb);
        let mut t = crossing(va, vb, 0.0);
        let mut last_side = 0i8;
        for _ in 0..REFINE_STEPS {
            let p = ca + (cb - ca) * t;
            let value = value_on_edge(
                &mut **self.evaluator.borrow_mut(),
                self.store,
                [lower, upper],
                nodes,
                p,
            );
            let f = self.sign * (value - self.iso);
            if !f.is_finite() || f == 0.0 {
                break;
            }
            if (f < 0.0) == (f0 < 0.0) {
                (t0, f0) = (t, f);
                if last_side == -1 {
                    f1 *= 0.5;
                }
                last_side = -1;
            } else {
                (t1, f1) = (t, f);
                if last_side == 1 {
                    f0 *= 0.5;
                }
                last_side = 1;
            }
            let next = t0 + (t1 - t0) * f0 / (f0 - f1);
            if !next.is_finite() {
                break;
            }
            t = next.clamp(t0.min(t1), t0.max(t1));
        }
        t
    }

    /// The private vertex of a cell: the mean of its crossings. `owner` is the order key of
    /// the cell's owner leaf, the leaf of octant `owner_octant`.
    /// Returned with a flag, `false`: not yet in the chunk's vertices.
    fn centre_vertex(
        &self,
        cell: &DualCell,
        nodes: &[Option<LeafNode>; 8],
        owner: u64,
        owner_octant: usize,
        values: &[f64; 8],
    ) -> Option<(ChunkVertex, bool)> {
        let mut sum = DVec3::ZERO;
        let mut density = 0.0;
        let mut color = [0.0f64; 3];
        let mut count = 0.0;
        for (e, [a, b]) in EDGE_CORNERS.iter().enumerate() {
            let (a, b) = (usize::from(*a), usize::from(*b));
            let (la, lb) = (cell.leaves[a], cell.leaves[b]);
            if la != lb && (values[a] >= 0.0) != (values[b] >= 0.0) {
                let v =
                    self.edge_vertex([la, lb], [nodes[a], nodes[b]], values[a], values[b], e / 4);
                sum += v.position;
                density += v.density;
                for (c, v) in color.iter_mut().zip(v.color) {
                    *c += f64::from(v);
                }
                count += 1.0;
            }
        }
        (count > 0.0).then(|| {
            let position = sum / count;
            let vertex = ChunkVertex {
                // The point is the owner's corner on the side opposite its octant.
                id: (u128::from(owner) << 16) | 0xFF00 | (!owner_octant & 7) as u128,
                position,
                normal: self.normal_at(position),
                density: density / count,
                color: color.map(|c| (c / count).round() as u8),
            };
            (vertex, false)
        })
    }

    /// The sampling depth at `p` when densities were asked for, else 0.
    fn sampling_depth(&self, p: DVec3) -> f64 {
        self.sampling
            .as_ref()
            .map_or(0.0, |estimator| estimator.borrow_mut().at(p))
    }

    /// The mean colour of the samples of `lower` and `upper`, else of their parents (and so on
    /// up), else grey (`octree::record::NO_COLOR`); grey for every vertex when colours are off.
    fn edge_color(&self, lower: Leaf, upper: Leaf) -> [u8; 3] {
        let Some(colors) = self.store.colors().filter(|_| self.colors) else {
            return NO_COLOR;
        };
        let mut sum = [0u64; 3];
        let mut n = 0u64;
        let (mut a, mut b) = (Some(lower), Some(upper));
        while a.is_some() || b.is_some() {
            let leaves = [a, b];
            (a, b) = (a.and_then(parent), b.and_then(parent));
            for leaf in leaves.into_iter().flatten() {
                let Some(i) = self.store.find(leaf.depth, leaf.key) else {
                    continue;
                };
                let record = self.store.record(leaf.depth, i);
                let start = (record.point_start as usize).min(colors.len());
                let end = (start + record.point_count as usize).min(colors.len());
                for c in &colors[start..end] {
                    for (s, &v) in sum.iter_mut().zip(c) {
                        *s += u64::from(v);
                    }
                }
                n += (end - start) as u64;
            }
            if n > 0 {
                return sum.map(|s| ((s + n / 2) / n) as u8);
            }
        }
        NO_COLOR
    }

    fn normal_at(&self, position: DVec3) -> DVec3 {
        if self.normals {
            (self.field.gradient(position) * self.sign).normalize_or_zero()
        } else {
            DVec3::ZERO
        }
    }
}

/// The Morton key of a vertex's owner leaf (see the module docs).
pub fn vertex_owner_key(id: VertexId) -> u64 {
    (id >> 16) as u64
}

/// The global id of the dual edge from `lower` to `upper` (face-adjacent along `axis`).
pub fn edge_id(lower: Leaf, upper: Leaf, axis: usize, finest: u8) -> VertexId {
    debug_assert!(finest < 0xFF, "depths fit below the private-vertex marker");
    // The small leaf and the face (2·axis + 1 = its + face, 2·axis = its − face) it shares.
    let (small, face) = if upper.depth > lower.depth {
        (upper, 2 * axis)
    } else {
        (lower, 2 * axis + 1)
    };
    let [x, y, z] = small.min_corner(finest);
    let morton = NodeKey::from_coords(x, y, z).0;
    (u128::from(morton) << 16) | (u128::from(small.depth) << 8) | face as u128
}
