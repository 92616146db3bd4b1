//! The dual grid of the adaptive octree store: its leaves, the leaf around any finest-level
//! cell, and the dual cells (one per interior leaf corner), chunk by chunk.
//!
//! This module owns the topology of the dual grid. It does not evaluate fields or make
//! triangles (`contour` does) and does not schedule chunks (`chunks` does).
//!
//! # Leaves
//! A store level holds the occupied nodes plus their neighbour and parent closure, so a
//! present node may have only some of its eight children present. The leaves are
//! - every present node with no present child (a *real* leaf), and
//! - every absent child of a present node that has at least one present child (a *virtual*
//!   leaf: empty space at the size of its siblings).
//!
//! They partition the unit cube: a point's deepest present ancestor is either a real leaf or
//! has children, and then the child holding the point is absent, hence a virtual leaf.
//!
//! # Dual cells
//! One dual vertex per leaf (its centre) and one dual cell per *octree vertex*: a point that
//! is a corner of at least one leaf and lies strictly inside the unit cube. The cell's eight
//! corners are the leaves holding the eight octants around the point (corner `c = x + 2y + 4z`
//! is the octant on the `+` side of each axis whose bit is set). Where leaves differ in size a
//! leaf repeats and the cell degenerates, as in Schaefer & Warren's dual marching cubes. This
//! is the same set of cells their recursive cell/face/edge/vertex procedures produce: every
//! leaf corner inside the cube is reached by exactly one vertex procedure (the centre of a
//! subdivided cell, face or edge). We enumerate it directly: every leaf visits its corners,
//! and a corner's cell is made by its *owner*, the leaf of the lowest-numbered octant of which
//! the point is a corner, so every cell is made exactly once whatever the chunking.
//!
//! # Chunks
//! A chunk is a node of depth `C` (clamped to the finest depth). It holds the leaves of depth
//! `≥ C` below it and the leaves of depth `< C` whose minimal corner is its minimal corner;
//! the chunks partition the leaves, so they partition the cells (by owner). A chunk's *halo
//! cells* are all the cells that have one of its leaves among their eight; they are found
//! from the leaves touching the closed box of the chunk's leaves (a descent of the store),
//! each visited by its owner, with the leaves around each point looked up in a dense table
//! of that box's finest cells (the store's binary searches when the box is too large).
//!
//! # References
//! - S. Schaefer, J. Warren, "Dual Marching Cubes: Primal Contouring of Dual Grids",
//!   Pacific Graphics 2004.

use crate::octree::key::NodeKey;
use crate::octree::store::OctreeStore;

// Leaves are the octree's (`octree::leaf`), so that a field can be asked at them without
// importing the extractor; re-exported where extraction code has always found them.
pub use crate::octree::leaf::{Leaf, LeafNode};

/// One dual cell: the octree vertex it is dual to and the leaves of its eight octants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DualCell {
    /// The octree vertex on the lattice of the finest depth (every coordinate in `1..2^D`).
    pub point: [u32; 3],
    /// The leaf of octant `c` (`c = x + 2y + 4z`, bit set = `+` side of that axis).
    pub leaves: [Leaf; 8],
}

impl DualCell {
    /// The Morton key of the cell's point at the finest depth: the canonical cell order.
    pub fn order_key(&self) -> u64 {
        let [x, y, z] = self.point;
        NodeKey::from_coords(x, y, z).0
    }

    /// The octant of the cell's owner: the lowest-numbered octant whose leaf has the point as
    /// a corner (`finest` is the store's depth).
    pub fn owner_octant(&self, finest: u8) -> Option<usize> {
        (0..8).find(|&c| is_corner_of(self.leaves[c], c, self.point, finest))
    }
}

/// True when `point` is a corner of `leaf`, the leaf of octant `c` around it.
fn is_corner_of(leaf: Leaf, c: usize, point: [u32; 3], finest: u8) -> bool {
    is_box_corner(leaf.min_corner(finest), leaf.span(finest), c, point)
}

/// True when the box (`min`, `span` on the finest lattice) lying in octant `c` around `point`
/// has `point` as a corner: its low side on the axes where `c` is on the `+` side, its high
/// side on the others.
fn is_box_corner(min: [u32; 3], span: u32, c: usize, point: [u32; 3]) -> bool {
    (0..3).all(|axis| {
        let expected = if (c >> axis) & 1 == 1 {
            min[axis]
        } else {
            min[axis] + span
        };
        point[axis] == expected
    })
}

/// The Morton key of a leaf's minimal corner at the finest depth: the canonical leaf order
/// (leaves partition the cube, so no two share it).
pub fn leaf_order_key(leaf: Leaf, finest: u8) -> u64 {
    let [x, y, z] = leaf.min_corner(finest);
    NodeKey::from_coords(x, y, z).0
}

/// The chunk of depth `chunk_depth` (already clamped to `finest`) holding the finest-depth
/// Morton key `order_key`: chunks own contiguous ranges of the canonical leaf order.
pub fn chunk_of_order_key(order_key: u64, chunk_depth: u8, finest: u8) -> u64 {
    order_key >> (3 * u32::from(finest - chunk_depth))
}

/// Most finest cells a chunk's dense leaf table may cover (16 MiB of indices).
const DENSE_LOOKUP_CELLS: usize = 1 << 22;

/// `DualGrid::leaf_at` for the finest cells around a chunk's box: a dense table of indices
/// into the leaves touching the box when it is small enough, else the store's search.
struct LeafLookup<'g, 'a> {
    grid: &'g DualGrid<'a>,
    leaves: &'g [Leaf],
    /// Minimal finest cell of the table and its extent per axis.
    origin: [u32; 3],
    dims: [usize; 3],
    table: Vec<u32>,
    /// Slot offset of the cell of octant `c` from the cell of octant 0 around a point.
    octant_offsets: [usize; 8],
    /// Each leaf's minimal corner and edge length on the finest lattice.
    boxes: Vec<([u32; 3], u32)>,
}

impl<'g, 'a> LeafLookup<'g, 'a> {
    /// The table of the cells whose closure meets the closed box `lo..=hi`; every such
    /// cell's leaf touches the box, hence is among `leaves`.
    fn new(grid: &'g DualGrid<'a>, leaves: &'g [Leaf], lo: [u32; 3], hi: [u32; 3]) -> Self {
        let extent = 1u32 << grid.finest;
        let origin = lo.map(|l| l.saturating_sub(1));
        let end: [u32; 3] = std::array::from_fn(|a| (hi[a] + 1).min(extent));
        let dims: [usize; 3] = std::array::from_fn(|a| (end[a] - origin[a]) as usize);
        let volume = dims.iter().product::<usize>();
        let boxes = leaves
            .iter()
            .map(|leaf| (leaf.min_corner(grid.finest), leaf.span(grid.finest)))
            .collect();
        let mut lookup = LeafLookup {
            grid,
            leaves,
            origin,
            dims,
            table: Vec::new(),
            octant_offsets: std::array::from_fn(|c| {
                (c & 1) + dims[0] * ((c >> 1) & 1) + dims[0] * dims[1] * (c >> 2)
            }),
            boxes,
        };
        if volume > DENSE_LOOKUP_CELLS || leaves.len() >= u32::MAX as usize {
            return lookup;
        }
        lookup.table = vec![u32::MAX; volume];
        for (index, &(min, span)) in lookup.boxes.iter().enumerate() {
            let from: [u32; 3] = std::array::from_fn(|a| min[a].max(origin[a]));
            let to: [u32; 3] = std::array::from_fn(|a| (min[a] + span).min(end[a]));
            if (0..3).any(|a| from[a] >= to[a]) {
                continue;
            }
            for z in from[2]..to[2] {
                for y in from[1]..to[1] {
                    let row = lookup.slot([from[0], y, z]);
                    let len = (to[0] - from[0]) as usize;
                    lookup.table[row..row + len].fill(index as u32);
                }
            }
        }
        lookup
    }

    fn slot(&self, cell: [u32; 3]) -> usize {
        let [x, y, z] = std::array::from_fn(|a| (cell[a] - self.origin[a]) as usize);
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    /// The table slot of the cell of octant 0 around `point` (the cell `point − 1`), when
    /// the table covers the eight cells around it.
    fn base_slot(&self, point: [u32; 3]) -> Option<usize> {
        if self.table.is_empty() {
            return None;
        }
        let mut base = 0;
        let mut stride = 1;
        for ((&p, &origin), &dim) in point.iter().zip(&self.origin).zip(&self.dims) {
            let lo = p.checked_sub(1)?.checked_sub(origin)? as usize;
            if lo + 1 >= dim {
                return None;
            }
            base += lo * stride;
            stride *= dim;
        }
        Some(base)
    }

    /// The index in `leaves` of the leaf of octant `c` around the point of `base_slot`
    /// `base` (`None` if it is not there, which a cell around the box never hits).
    fn index_at(&self, base: usize, c: usize) -> Option<u32> {
        let i = self.table[base + self.octant_offsets[c]];
        ((i as usize) < self.leaves.len()).then_some(i)
    }

    /// True when `point` is a corner of the leaf of index `i`, the leaf of octant `c`
    /// around it (as `is_corner_of`).
    fn is_corner_of(&self, i: u32, c: usize, point: [u32; 3]) -> bool {
        let (min, span) = self.boxes[i as usize];
        is_box_corner(min, span, c, point)
    }

    /// The leaf holding `cell` and its index in `leaves` (`u32::MAX` if it is not there,
    /// which a cell around the box never hits).
    fn leaf_at(&self, cell: [u32; 3]) -> (Leaf, u32) {
        let covered = !self.table.is_empty()
            && (0..3).all(|a| {
                cell[a] >= self.origin[a] && ((cell[a] - self.origin[a]) as usize) < self.dims[a]
            });
        if covered {
            let index = self.table[self.slot(cell)];
            if let Some(&leaf) = self.leaves.get(index as usize) {
                return (leaf, index);
            }
        }
        let leaf = self.grid.leaf_at(cell);
        let index = self
            .leaves
            .binary_search(&leaf)
            .map_or(u32::MAX, |i| i as u32);
        (leaf, index)
    }
}

/// The leaves a chunk's halo cells are made of, by depth then key, and the node each one's
/// points are evaluated through (see [`DualGrid::for_each_indexed_halo_cell`]).
#[derive(Clone, Debug, Default)]
pub struct HaloLeaves {
    /// The leaves.
    pub leaves: Vec<Leaf>,
    /// The node of each leaf.
    pub nodes: Vec<LeafNode>,
}

/// Leaf queries over an opened store.
pub struct DualGrid<'a> {
    store: &'a OctreeStore,
    finest: u8,
}

impl<'a> DualGrid<'a> {
    /// The dual grid of `store`.
    pub fn new(store: &'a OctreeStore) -> DualGrid<'a> {
        DualGrid {
            store,
            finest: store.depth(),
        }
    }

    /// The finest depth `D`.
    pub fn finest(&self) -> u8 {
        self.finest
    }

    /// The store the grid reads.
    pub fn store(&self) -> &'a OctreeStore {
        self.store
    }

    fn present(&self, depth: u8, key: u64) -> bool {
        self.store.find(depth, NodeKey(key)).is_some()
    }

    /// True when the present node `(depth, key)` has at least one present child.
    pub fn has_child(&self, depth: u8, key: u64) -> bool {
        if depth >= self.finest {
            return false;
        }
        self.store
            .level_keys(depth + 1)
            .has_children_of(NodeKey(key))
    }

    /// The leaf holding the finest-depth cell `cell` (each coordinate below `2^D`).
    pub fn leaf_at(&self, cell: [u32; 3]) -> Leaf {
        let key_at = |d: u8| {
            let shift = self.finest - d;
            NodeKey::from_coords(cell[0] >> shift, cell[1] >> shift, cell[2] >> shift).0
        };
        // Presence is monotone along the path (parents are present): find the deepest.
        let (mut lo, mut hi) = (0u8, self.finest);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if self.present(mid, key_at(mid)) {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        let key = key_at(lo);
        if self.has_child(lo, key) {
            Leaf {
                depth: lo + 1,
                key: NodeKey(key_at(lo + 1)),
            }
        } else {
            Leaf {
                depth: lo,
                key: NodeKey(key),
            }
        }
    }

    /// The keys at `depth` that belong to chunk `chunk` of depth `chunk_depth`, as a range.
    fn chunk_range(depth: u8, chunk_depth: u8, chunk: u64) -> Option<(u64, u64)> {
        if depth >= chunk_depth {
            let shift = 3 * u32::from(depth - chunk_depth);
            Some((chunk << shift, (chunk + 1) << shift))
        } else {
            let shift = 3 * u32::from(chunk_depth - depth);
            (chunk & ((1u64 << shift) - 1) == 0).then_some((chunk >> shift, (chunk >> shift) + 1))
        }
    }

    /// The keys at `depth` in `lo..hi`, ascending.
    fn level_run(&self, depth: u8, lo: u64, hi: u64) -> impl Iterator<Item = NodeKey> + 'a {
        let level = self.store.level_keys(depth);
        let a = level.lower_bound(NodeKey(lo));
        let b = level.lower_bound(NodeKey(hi));
        (a..b).map(move |i| level.at(i))
    }

    /// The leaves of chunk `chunk` at depth `chunk_depth` (see the module docs), real and
    /// virtual, by depth then key.
    pub fn chunk_leaves(&self, chunk_depth: u8, chunk: u64) -> Vec<Leaf> {
        let chunk_depth = chunk_depth.min(self.finest);
        let mut leaves = Vec::new();
        for depth in 0..=self.finest {
            let Some((lo, hi)) = Self::chunk_range(depth, chunk_depth, chunk) else {
                continue;
            };
            for key in self.level_run(depth, lo, hi) {
                if !self.has_child(depth, key.0) {
                    leaves.push(Leaf { depth, key });
                }
            }
            if depth == 0 {
                continue;
            }
            let mut virtual_leaves = Vec::new();
            for parent in self.level_run(depth - 1, lo >> 3, ((hi - 1) >> 3) + 1) {
                if !self.has_child(depth - 1, parent.0) {
                    continue;
                }
                for octant in 0..8 {
                    let key = parent.child(octant);
                    if (lo..hi).contains(&key.0) && !self.present(depth, key.0) {
                        virtual_leaves.push(Leaf { depth, key });
                    }
                }
            }
            leaves.extend(virtual_leaves);
        }
        leaves.sort_unstable();
        leaves
    }

    /// The closed box `lo..=hi` (finest lattice) of the leaves of chunk `chunk` of depth
    /// `chunk_depth` (already clamped), `None` when it has none: the chunk's cube when its
    /// node is present or a virtual leaf, the cube of the larger leaf starting at its minimal
    /// corner if there is one (a chunk then holds that leaf alone), else no leaf. The box of
    /// [`DualGrid::chunk_leaves`], without listing them.
    pub fn chunk_box(&self, chunk_depth: u8, chunk: u64) -> Option<([u32; 3], [u32; 3])> {
        let chunk = Leaf {
            depth: chunk_depth,
            key: NodeKey(chunk),
        };
        let min = chunk.min_corner(self.finest);
        let leaf = self.leaf_at(min);
        let cube = if leaf.depth >= chunk_depth {
            chunk
        } else if leaf.min_corner(self.finest) == min {
            leaf
        } else {
            return None;
        };
        let span = cube.span(self.finest);
        Some((min, min.map(|m| m + span)))
    }

    /// The eight leaves around the lattice point `point` (every coordinate in `1..2^D`).
    pub fn leaves_around(&self, point: [u32; 3]) -> [Leaf; 8] {
        std::array::from_fn(|c| {
            let cell = std::array::from_fn(|axis| point[axis] - 1 + ((c as u32 >> axis) & 1));
            self.leaf_at(cell)
        })
    }

    fn is_corner_of(&self, leaf: Leaf, c: usize, point: [u32; 3]) -> bool {
        is_corner_of(leaf, c, point, self.finest)
    }

    /// The dual cells owned by the leaves of one chunk, in canonical (Morton) order of their
    /// points.
    pub fn chunk_cells(&self, chunk_depth: u8, chunk: u64) -> Vec<DualCell> {
        let extent = 1u32 << self.finest;
        let mut cells = Vec::new();
        for leaf in self.chunk_leaves(chunk_depth, chunk) {
            let min = leaf.min_corner(self.finest);
            let span = leaf.span(self.finest);
            for corner in 0..8usize {
                let point: [u32; 3] =
                    std::array::from_fn(|axis| min[axis] + span * ((corner as u32 >> axis) & 1));
                if point.iter().any(|&p| p == 0 || p >= extent) {
                    continue;
                }
                let leaves = self.leaves_around(point);
                let owner = (0..8).find(|&c| self.is_corner_of(leaves[c], c, point));
                if owner.is_some_and(|c| leaves[c] == leaf) {
                    cells.push(DualCell { point, leaves });
                }
            }
        }
        cells.sort_unstable_by_key(DualCell::order_key);
        cells
    }

    /// The eight leaves around `point`, corner `corner` of `leaf`, when `leaf` owns the cell
    /// there; `None` (after looking up only the lower octants) when another leaf does.
    /// With the index of each in `lookup.leaves` (`leaf` is at `index`).
    fn leaves_around_if_owner(
        &self,
        lookup: &LeafLookup<'_, 'a>,
        (leaf, index): (Leaf, u32),
        corner: usize,
        point: [u32; 3],
    ) -> Option<([Leaf; 8], [u32; 8])> {
        // The leaf lies in the octant on the other side of each axis from its corner.
        let own_octant = !corner & 7;
        // The dense table's fast path: reads at fixed offsets, the lower octants first (in a
        // uniform region the leaf of octant 0 owns the point, so most corners are turned
        // down after one read).
        if let Some(base) = lookup.base_slot(point) {
            let mut indices = [index; 8];
            let mut complete = true;
            for (c, slot) in indices.iter_mut().enumerate() {
                let Some(i) = lookup.index_at(base, c) else {
                    complete = false;
                    break;
                };
                if c < own_octant && lookup.is_corner_of(i, c, point) {
                    return None;
                }
                *slot = i;
            }
            if complete {
                return Some((indices.map(|i| lookup.leaves[i as usize]), indices));
            }
        }
        let at = |c: usize| {
            let cell = std::array::from_fn(|axis| point[axis] - 1 + ((c as u32 >> axis) & 1));
            lookup.leaf_at(cell)
        };
        let mut leaves = [leaf; 8];
        let mut indices = [index; 8];
        for c in 0..own_octant {
            (leaves[c], indices[c]) = at(c);
            if self.is_corner_of(leaves[c], c, point) {
                return None;
            }
        }
        for c in own_octant + 1..8 {
            (leaves[c], indices[c]) = at(c);
        }
        Some((leaves, indices))
    }

    /// The leaves (real and virtual) whose closed boxes touch the closed box `lo..=hi` of the
    /// finest lattice, by depth then key.
    pub fn leaves_touching(&self, lo: [u32; 3], hi: [u32; 3]) -> Vec<Leaf> {
        self.leaf_nodes_touching(lo, hi).0
    }

    /// [`DualGrid::leaves_touching`], with the node each leaf is evaluated through.
    fn leaf_nodes_touching(&self, lo: [u32; 3], hi: [u32; 3]) -> (Vec<Leaf>, Vec<LeafNode>) {
        let mut found = Vec::new();
        if let Some(root) = self.store.find(0, NodeKey(0)) {
            let root = LeafNode {
                depth: 0,
                index: root as u32,
            };
            let mut hints = [0usize; crate::octree::MAX_DEPTH as usize + 2];
            self.collect_touching(root, NodeKey(0), lo, hi, &mut hints, &mut found);
        }
        found.sort_unstable_by_key(|&(leaf, _)| leaf);
        found.into_iter().unzip()
    }

    fn touches(&self, leaf: Leaf, lo: [u32; 3], hi: [u32; 3]) -> bool {
        let min = leaf.min_corner(self.finest);
        let span = leaf.span(self.finest);
        (0..3).all(|axis| min[axis] <= hi[axis] && min[axis] + span >= lo[axis])
    }

    /// Descends from the present node `node` (key `key`), which touches the box.
    fn collect_touching(
        &self,
        node: LeafNode,
        key: NodeKey,
        lo: [u32; 3],
        hi: [u32; 3],
        hints: &mut [usize],
        out: &mut Vec<(Leaf, LeafNode)>,
    ) {
        let depth = node.depth;
        // The descent meets each level's nodes in increasing key order, so each search of
        // a level starts where the previous one ended.
        let (first, count) = self.children_of(depth, key.0, hints[usize::from(depth) + 1]);
        hints[usize::from(depth) + 1] = first + count;
        if count == 0 {
            out.push((Leaf { depth, key }, node));
            return;
        }
        let below = self.store.level_keys(depth + 1);
        let mut next = 0;
        for octant in 0..8 {
            let child = Leaf {
                depth: depth + 1,
                key: key.child(octant),
            };
            // Children are sorted by key, so by octant.
            let present = next < count && below.at(first + next) == child.key;
            let index = first + next;
            if present {
                next += 1;
            }
            if !self.touches(child, lo, hi) {
                continue;
            }
            if present {
                let child_node = LeafNode {
                    depth: child.depth,
                    index: index as u32,
                };
                self.collect_touching(child_node, child.key, lo, hi, hints, out);
            } else {
                out.push((child, node));
            }
        }
    }

    /// The present children of the present node `(depth, key)`: the index of the first in
    /// the level below and how many there are (none at the finest depth). `from`, an index
    /// of the level below, is a guess at or before the children: searched onward by
    /// doubling steps when right, the whole level when not.
    fn children_of(&self, depth: u8, key: u64, from: usize) -> (usize, usize) {
        if depth >= self.finest {
            return (0, 0);
        }
        let level = self.store.level_keys(depth + 1);
        let target = NodeKey(key << 3);
        let from = from.min(level.len());
        let a = if from > 0 && level.at(from - 1) >= target {
            level.lower_bound(target)
        } else {
            // Everything before `lo` is below the target; the first child is in `lo..=hi`.
            let (mut lo, mut step) = (from, 1);
            let hi = loop {
                let hi = (lo + step).min(level.len());
                if hi == level.len() || level.at(hi) >= target {
                    break hi;
                }
                lo = hi;
                step *= 2;
            };
            level.lower_bound_in(target, lo, hi)
        };
        let count = (a..level.len().min(a + 8))
            .take_while(|&i| level.at(i).0 >> 3 == key)
            .count();
        (a, count)
    }

    /// The dual cells that have a leaf of chunk `chunk` among their eight, each with its
    /// owner leaf, in no particular order: the chunk's own cells plus its *halo* (cells on
    /// its boundary owned by other chunks). These are all the cells that can use a vertex
    /// whose small leaf is in the chunk, so the chunk sees every face around its vertices.
    pub fn chunk_halo_cells(&self, chunk_depth: u8, chunk: u64) -> Vec<(DualCell, Leaf)> {
        let mut cells = Vec::new();
        self.for_each_halo_cell(chunk_depth, chunk, |cell, owner| cells.push((*cell, owner)));
        cells
    }

    /// [`DualGrid::chunk_halo_cells`] one at a time, without collecting them.
    pub fn for_each_halo_cell(
        &self,
        chunk_depth: u8,
        chunk: u64,
        mut visit: impl FnMut(&DualCell, Leaf),
    ) {
        self.for_each_indexed_halo_cell(
            chunk_depth,
            chunk,
            |_| {},
            |cell, owner, _| {
                visit(cell, owner);
            },
        );
    }

    /// [`DualGrid::for_each_halo_cell`], with the chunk's leaf table: `begin` first gets the
    /// leaves the cells are made of (by depth then key) and the node each is evaluated
    /// through; `visit` then gets each cell with the index of each of its eight leaves in
    /// that table.
    pub fn for_each_indexed_halo_cell(
        &self,
        chunk_depth: u8,
        chunk: u64,
        begin: impl FnOnce(&HaloLeaves),
        mut visit: impl FnMut(&DualCell, Leaf, &[u32; 8]),
    ) {
        let chunk_depth = chunk_depth.min(self.finest);
        let Some((lo, hi)) = self.chunk_box(chunk_depth, chunk) else {
            return;
        };
        let extent = 1u32 << self.finest;
        let inside = |p: [u32; 3]| (0..3).all(|a| lo[a] <= p[a] && p[a] <= hi[a]);
        let (touching, nodes) = self.leaf_nodes_touching(lo, hi);
        let in_chunk: Vec<bool> = touching
            .iter()
            .map(|&leaf| {
                chunk_of_order_key(leaf_order_key(leaf, self.finest), chunk_depth, self.finest)
                    == chunk
            })
            .collect();
        let halo = HaloLeaves {
            leaves: touching,
            nodes,
        };
        let lookup = LeafLookup::new(self, &halo.leaves, lo, hi);
        begin(&halo);
        let in_chunk = |c: usize, leaves: &[Leaf; 8], indices: &[u32; 8]| {
            in_chunk
                .get(indices[c] as usize)
                .copied()
                .unwrap_or_else(|| {
                    chunk_of_order_key(
                        leaf_order_key(leaves[c], self.finest),
                        chunk_depth,
                        self.finest,
                    ) == chunk
                })
        };
        for (index, &leaf) in halo.leaves.iter().enumerate() {
            let min = leaf.min_corner(self.finest);
            let span = leaf.span(self.finest);
            for corner in 0..8usize {
                let point: [u32; 3] =
                    std::array::from_fn(|axis| min[axis] + span * ((corner as u32 >> axis) & 1));
                if !inside(point) || point.iter().any(|&p| p == 0 || p >= extent) {
                    continue;
                }
                let Some((leaves, indices)) =
                    self.leaves_around_if_owner(&lookup, (leaf, index as u32), corner, point)
                else {
                    continue;
                };
                if (0..8).any(|c| in_chunk(c, &leaves, &indices)) {
                    visit(&DualCell { point, leaves }, leaf, &indices);
                }
            }
        }
    }

    /// Number of chunks at `chunk_depth` (clamped to the finest depth) in the full grid:
    /// `8^C`, most of them empty in a sparse tree (see [`DualGrid::occupied_chunks`]).
    pub fn chunk_count(&self, chunk_depth: u8) -> u64 {
        1u64 << (3 * u32::from(chunk_depth.min(self.finest)))
    }

    /// The chunks of depth `chunk_depth` (clamped to the finest depth) that hold at least one
    /// leaf, ascending: the nodes of that level, its virtual leaves, and the chunk at the
    /// minimal corner of every coarser leaf. Read from the levels down to the chunk depth
    /// only, so their number and the time to list them follow the occupied tree, not `8^C`.
    pub fn occupied_chunks(&self, chunk_depth: u8) -> Vec<u64> {
        let chunk_depth = chunk_depth.min(self.finest);
        let mut chunks = Vec::new();
        for depth in 0..=chunk_depth {
            let shift = 3 * u32::from(chunk_depth - depth);
            let level = self.store.level_keys(depth);
            for i in 0..level.len() {
                let key = level.at(i);
                if depth == chunk_depth {
                    chunks.push(key.0);
                    continue;
                }
                let children = self.children_present(depth, key);
                if children == 0 {
                    // A real leaf coarser than the chunks.
                    chunks.push(key.0 << shift);
                } else if children != 0xFF {
                    // Virtual leaves: the absent children of a partly refined node.
                    for octant in (0..8u8).filter(|o| children & (1 << o) == 0) {
                        chunks.push(key.child(octant).0 << (shift - 3));
                    }
                }
            }
        }
        chunks.sort_unstable();
        chunks.dedup();
        chunks
    }

    /// The octants of the present node `(depth, key)` whose children are present, as a mask.
    fn children_present(&self, depth: u8, key: NodeKey) -> u8 {
        if depth >= self.finest {
            return 0;
        }
        let below = self.store.level_keys(depth + 1);
        let first = below.lower_bound(key.child(0));
        (first..below.len().min(first + 8))
            .map(|i| below.at(i))
            .take_while(|child| child.parent() == key)
            .fold(0u8, |mask, child| mask | 1 << (child.0 & 7))
    }
}
