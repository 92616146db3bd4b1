//! The solver's view of the octree: per level the node keys and cell coordinates, each node's
//! parent and children, and its 3×3×3 same-level neighbourhood, built once from the store's
//! sorted node arrays in linear passes (no hashing).
//!
//! Neighbourhoods are derived from the parent's: a cell's neighbours at offsets up to ±2 are
//! children of the parent's 3×3×3 neighbours, which is how 5×5×5 rings (degree-2 overlaps)
//! and rings around cells that are not in the tree (point evaluation) are found. This module
//! reads the levels' key slices; it does not open files and knows nothing of B-splines.

use std::cell::RefCell;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};
use crate::octree::store::LevelKeys;
use crate::octree::NodeKey;
use crate::poisson::scratch::{MappedVec, Scratch};

/// Marks a neighbour slot with no node.
pub(crate) const NONE: u32 = u32::MAX;

/// A ring of node indices at one level around one cell: `(2r+1)³` slots, x fastest.
pub(crate) type Ring27 = [u32; 27];

/// Slot of offset `(ox, oy, oz)` (each in `-r..=r`) in a ring of radius `r`.
pub(crate) fn ring_slot(offset: [i64; 3], radius: i64) -> usize {
    let side = 2 * radius + 1;
    ((offset[0] + radius) + side * (offset[1] + radius) + side * side * (offset[2] + radius))
        as usize
}

/// Offset of slot `slot` in a 5×5×5 ring.
pub(crate) fn offset125(slot: usize) -> [i64; 3] {
    let s = slot as i64;
    [s % 5 - 2, (s / 5) % 5 - 2, s / 25 - 2]
}

/// Offset of slot `slot` in a 3×3×3 ring.
pub(crate) fn offset27(slot: usize) -> [i64; 3] {
    let s = slot as i64;
    [s % 3 - 1, (s / 3) % 3 - 1, s / 9 - 1]
}

/// One level's topology (each array in anonymous memory or a scratch file, see
/// [`Scratch`]).
#[derive(Debug)]
pub(crate) struct Level {
    pub keys: MappedVec<NodeKey>,
    pub coords: MappedVec<[u32; 3]>,
    /// Index of the parent in the level above (`NONE` for the root).
    pub parent: MappedVec<u32>,
    /// First child in the level below, and which octants have a child (bit `o` for octant
    /// `o`; children are stored in octant order, so child `o` is at `first_child` plus the
    /// number of set bits below `o`).
    pub first_child: MappedVec<u32>,
    pub child_mask: MappedVec<u8>,
    /// 3×3×3 neighbours at this level, one ring per node; empty when the level's rings are
    /// derived on demand from the parent level's ([`Hierarchy::ring`]), which is what a
    /// level whose rings would not fit the scratch's share does (108 bytes per node: at
    /// depth 10 of a 1M-point torus, 832 MB that every pass over the samples would read).
    pub ring: MappedVec<Ring27>,
}

/// The whole tree's topology, levels `0..=depth`.
#[derive(Debug)]
pub struct Hierarchy {
    depth: u8,
    pub(crate) levels: Vec<Level>,
    /// This tree's number among all built in the process (never 0), which keys the
    /// thread's cache of derived rings (`DERIVED_RINGS`).
    id: u64,
}

/// The numbers of built trees (see `Hierarchy::id`).
static NEXT_TREE_ID: AtomicU64 = AtomicU64::new(1);

/// A fresh tree number.
fn next_tree_id() -> u64 {
    NEXT_TREE_ID.fetch_add(1, Ordering::Relaxed)
}

thread_local! {
    /// Per depth, the ring this thread derived last there: `(tree id, node, ring)`. Passes
    /// visit nodes in key order, so siblings ask for the same parent ring one after another
    /// and a node's ring is often asked for twice in a row; without this every derived ring
    /// is derived again along the whole chain of levels whose rings are not stored (at depth
    /// 11 of a 5M-point terrain, 13% of the solve's CPU).
    static DERIVED_RINGS: RefCell<Vec<(u64, u32, Ring27)>> = const { RefCell::new(Vec::new()) };
}

impl Hierarchy {
    /// Builds the topology from the store's level arrays (index = depth), in anonymous
    /// memory.
    ///
    /// # Errors
    /// `Error::InvalidArgument` when the arrays break the store's invariants: level 0 not the
    /// root alone, keys not strictly ascending, a node without a parent.
    pub fn build(levels: &[&[NodeKey]]) -> Result<Hierarchy> {
        let levels: Vec<LevelKeys<'_>> = levels.iter().map(|k| LevelKeys::listed(k)).collect();
        Hierarchy::build_in(&levels, &Scratch::in_memory())
    }

    /// As [`Hierarchy::build`], with the big arrays placed by `scratch`.
    ///
    /// # Errors
    /// As [`Hierarchy::build`], and `Error::Io` from the scratch files.
    pub fn build_in(levels: &[LevelKeys<'_>], scratch: &Scratch) -> Result<Hierarchy> {
        if levels.is_empty() || levels[0].len() != 1 || levels[0].at(0) != NodeKey(0) {
            return Err(Error::InvalidArgument(
                "octree level 0 must hold the root alone".into(),
            ));
        }
        if levels.len() > usize::from(crate::octree::MAX_DEPTH) + 1 {
            return Err(Error::InvalidArgument(format!(
                "octree has {} levels, more than the {} keys can address",
                levels.len(),
                crate::octree::MAX_DEPTH + 1
            )));
        }
        let mut built: Vec<Level> = Vec::with_capacity(levels.len());
        for (d, level_keys) in levels.iter().enumerate() {
            let n = level_keys.len();
            let keys = scratch.collect(n, level_keys.iter(), "keys")?;
            if let Some(i) = keys.windows(2).position(|w| w[0] >= w[1]) {
                return Err(Error::InvalidArgument(format!(
                    "octree level {d}: node {} key {} does not follow key {}",
                    i + 1,
                    keys[i + 1].0,
                    keys[i].0
                )));
            }
            let size = 1u64 << d;
            if let Some(i) = keys.iter().position(|k| k.0 >= size * size * size) {
                return Err(Error::InvalidArgument(format!(
                    "octree level {d}: node {i} key {} is outside the level",
                    keys[i].0
                )));
            }
            let coords = scratch.collect(n, keys.iter().map(|k| k.coords()), "coords")?;
            let mut level = Level {
                keys,
                coords,
                parent: scratch.filled(n, NONE, "parents")?,
                first_child: scratch.zeroed(n, "first-child")?,
                child_mask: scratch.zeroed(n, "child-mask")?,
                ring: scratch.zeroed(0, "rings")?,
            };
            if let Some(above) = built.last_mut() {
                link_parents(d, above, &mut level)?;
            }
            let stores_rings = d == 0 || ring_bytes(n) <= scratch.kept_ring_bytes();
            built.push(level);
            if stores_rings {
                let rings = compute_rings(&built, d as u8, scratch)?;
                if let Some(last) = built.last_mut() {
                    last.ring = rings;
                }
            }
        }
        Ok(Hierarchy {
            depth: (levels.len() - 1) as u8,
            levels: built,
            id: next_tree_id(),
        })
    }

    /// A tree of already built levels (index = depth), as `kept::open_kept` maps them.
    pub(crate) fn from_levels(levels: Vec<Level>) -> Hierarchy {
        Hierarchy {
            depth: levels.len().saturating_sub(1) as u8,
            levels,
            id: next_tree_id(),
        }
    }

    /// Advises every level's arrays for lookups in no order (`MappedVec::advise_random`).
    pub(crate) fn advise_random(&self) {
        for level in &self.levels {
            level.keys.advise_random();
            level.coords.advise_random();
            level.parent.advise_random();
            level.first_child.advise_random();
            level.child_mask.advise_random();
            level.ring.advise_random();
        }
    }

    /// Finest depth.
    pub fn depth(&self) -> u8 {
        self.depth
    }

    /// Number of nodes at `depth`.
    pub fn len(&self, depth: u8) -> usize {
        self.levels
            .get(usize::from(depth))
            .map_or(0, |l| l.keys.len())
    }

    /// True when the tree has no nodes (never, once built: the root is always there).
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Total nodes over all levels.
    pub fn total_nodes(&self) -> usize {
        self.levels.iter().map(|l| l.keys.len()).sum()
    }

    pub(crate) fn level(&self, depth: u8) -> &Level {
        &self.levels[usize::from(depth)]
    }

    /// The 3×3×3 ring around node `n` of `depth`: read from the level's stored rings, or
    /// derived from the parent's ring and the parent level's child masks (the same nodes
    /// either way).
    #[inline]
    pub(crate) fn ring(&self, depth: u8, n: u32) -> Ring27 {
        let level = self.level(depth);
        if level.ring.len() == level.keys.len() {
            return level.ring[n as usize];
        }
        self.derived_ring(depth, n)
    }

    /// [`Hierarchy::ring`] of a level whose rings are not stored: the thread's last derived
    /// ring of `depth` when it is node `n`'s of this tree, else derived from the parent's ring
    /// (itself through here) and remembered.
    fn derived_ring(&self, depth: u8, n: u32) -> Ring27 {
        let d = usize::from(depth);
        let cached = DERIVED_RINGS.with(|cache| {
            cache
                .borrow()
                .get(d)
                .filter(|&&(id, node, _)| id == self.id && node == n)
                .map(|&(_, _, ring)| ring)
        });
        if let Some(ring) = cached {
            return ring;
        }
        let level = self.level(depth);
        let parent_ring = self.ring(depth - 1, level.parent[n as usize]);
        let cell = level.coords[n as usize].map(i64::from);
        let ring = ring_below(self.level(depth - 1), depth, cell, &parent_ring);
        DERIVED_RINGS.with(|cache| {
            let mut cache = cache.borrow_mut();
            if cache.len() <= d {
                cache.resize(d + 1, (0, NONE, [NONE; 27]));
            }
            cache[d] = (self.id, n, ring);
        });
        ring
    }

    /// The 3×3×3 ring at level `depth ≥ 1` around `cell` (which need not be a node) from
    /// the ring around its parent cell.
    #[inline]
    pub(crate) fn ring_below(&self, depth: u8, cell: [i64; 3], parent_ring: &Ring27) -> Ring27 {
        ring_below(self.level(depth - 1), depth, cell, parent_ring)
    }

    /// True when the rings of `depth` are stored (not derived on demand).
    pub(crate) fn stores_rings(&self, depth: u8) -> bool {
        let level = self.level(depth);
        level.ring.len() == level.keys.len()
    }

    /// The ancestor of node `n` at `depth` (itself when `ancestor_depth == depth`).
    pub(crate) fn ancestor(&self, depth: u8, n: u32, ancestor_depth: u8) -> u32 {
        let mut node = n;
        let mut d = depth;
        while d > ancestor_depth {
            node = self.levels[usize::from(d)].parent[node as usize];
            d -= 1;
        }
        node
    }

    /// Node `n` of level `depth` and its ancestors: entry `d` is the ancestor at depth `d`
    /// (entries past `depth` are unused).
    pub(crate) fn ancestor_chain(&self, depth: u8, n: u32) -> [u32; 33] {
        let mut chain = [0u32; 33];
        let mut node = n;
        for d in (0..=depth).rev() {
            chain[usize::from(d)] = node;
            if d > 0 {
                node = self.levels[usize::from(d)].parent[node as usize];
            }
        }
        chain
    }

    /// The ring of radius `radius` (1 or 2) at `depth` around cell `cell` (which need not be a
    /// node), given the 3×3×3 ring around the cell's parent at `depth − 1`.
    pub(crate) fn ring_from_parent(
        &self,
        depth: u8,
        cell: [i64; 3],
        parent_ring: &Ring27,
        radius: i64,
        out: &mut [u32],
    ) {
        let full = ([-radius; 3], [radius; 3]);
        ring_around(&self.levels, depth, cell, parent_ring, radius, full, out);
    }

    /// The nodes at `depth` in the 6×6×6 cells covered by the children of the 3×3×3 ring
    /// around `parent` (a node at `depth − 1`, `depth ≥ 1`): entry `x + 6y + 36z` is the node
    /// at cell `2·parent − 2 + (x, y, z)`, or `NONE`. Every child of `parent` finds its whole
    /// 5×5×5 ring in it, so siblings share one fill.
    pub(crate) fn children_grid(&self, depth: u8, parent: u32, out: &mut [u32; 216]) {
        *out = [NONE; 216];
        let above = self.level(depth - 1);
        let ring = self.ring(depth - 1, parent);
        for (slot, &q) in ring.iter().enumerate() {
            if q == NONE {
                continue;
            }
            let q = q as usize;
            let mask = above.child_mask[q];
            let first = above.first_child[q];
            let base = [(slot % 3) * 2, (slot / 3 % 3) * 2, (slot / 9) * 2];
            let mut child = first;
            for octant in 0..8usize {
                if mask & (1 << octant) == 0 {
                    continue;
                }
                let x = base[0] + (octant & 1);
                let y = base[1] + ((octant >> 1) & 1);
                let z = base[2] + ((octant >> 2) & 1);
                out[x + 6 * y + 36 * z] = child;
                child += 1;
            }
        }
    }

    /// The 5×5×5 ring around node `n` at `depth`, filled only at offsets within `lo..=hi` per
    /// axis (other slots `NONE`).
    pub(crate) fn ring125_window(
        &self,
        depth: u8,
        n: u32,
        lo: [i64; 3],
        hi: [i64; 3],
        out: &mut [u32; 125],
    ) {
        *out = [NONE; 125];
        let level = self.level(depth);
        if depth == 0 {
            if lo.iter().all(|&l| l <= 0) && hi.iter().all(|&h| h >= 0) {
                out[ring_slot([0, 0, 0], 2)] = n;
            }
            return;
        }
        let c = level.coords[n as usize];
        let parent = level.parent[n as usize];
        let parent_ring = self.ring(depth - 1, parent);
        let cell = [i64::from(c[0]), i64::from(c[1]), i64::from(c[2])];
        ring_around(&self.levels, depth, cell, &parent_ring, 2, (lo, hi), out);
    }
}

/// Links every node of `level` (at depth `d`) to its parent in `above`, and `above`'s nodes
/// to their child runs, in one merge pass over both sorted arrays.
fn link_parents(d: usize, above: &mut Level, level: &mut Level) -> Result<()> {
    let mut p = 0usize;
    for (i, key) in level.keys.iter().enumerate() {
        let want = key.parent();
        while p < above.keys.len() && above.keys[p] < want {
            p += 1;
        }
        if p >= above.keys.len() || above.keys[p] != want {
            return Err(Error::InvalidArgument(format!(
                "octree level {d}: node {i} (key {}) has no parent at level {}",
                key.0,
                d - 1
            )));
        }
        if above.child_mask[p] == 0 {
            above.first_child[p] = i as u32;
        }
        above.child_mask[p] |= 1 << key.octant();
        level.parent[i] = p as u32;
    }
    Ok(())
}

/// Bytes of one level's stored rings.
pub(crate) fn ring_bytes(nodes: usize) -> u64 {
    nodes as u64 * std::mem::size_of::<Ring27>() as u64
}

/// The ring around node `n` of `depth` in `levels` (complete down to `depth`, rings stored
/// or derived as [`Hierarchy::ring`] says).
fn ring_in(levels: &[Level], depth: u8, n: u32) -> Ring27 {
    let level = &levels[usize::from(depth)];
    if level.ring.len() == level.keys.len() {
        return level.ring[n as usize];
    }
    let parent_ring = ring_in(levels, depth - 1, level.parent[n as usize]);
    let cell = level.coords[n as usize].map(i64::from);
    ring_below(&levels[usize::from(depth) - 1], depth, cell, &parent_ring)
}

/// The 3×3×3 ring at level `depth ≥ 1` around `cell` (which need not be a node) from the
/// ring around its parent cell at `above` (level `depth − 1`): `ring_around` of radius 1,
/// with each axis's three offsets resolved once (the parent-ring offset and octant bit).
fn ring_below(above: &Level, depth: u8, cell: [i64; 3], parent_ring: &Ring27) -> Ring27 {
    let size = 1i64 << depth;
    // Per axis and offset: (parent-ring offset, octant bit), or None outside the cube.
    let axis: [[Option<(usize, u8)>; 3]; 3] = std::array::from_fn(|a| {
        std::array::from_fn(|o| {
            let t = cell[a] + o as i64 - 1;
            (0..size)
                .contains(&t)
                .then(|| (((t >> 1) - (cell[a] >> 1) + 1) as usize, (t & 1) as u8))
        })
    });
    let mut ring = [NONE; 27];
    let mut slot = 0;
    for z in &axis[2] {
        for y in &axis[1] {
            for x in &axis[0] {
                if let (Some((px, bx)), Some((py, by)), Some((pz, bz))) = (x, y, z) {
                    let q = parent_ring[px + 3 * py + 9 * pz];
                    if q != NONE {
                        let octant = bx | (by << 1) | (bz << 2);
                        let mask = above.child_mask[q as usize];
                        if mask & (1 << octant) != 0 {
                            let before = (mask & ((1u8 << octant) - 1)).count_ones();
                            ring[slot] = above.first_child[q as usize] + before;
                        }
                    }
                }
                slot += 1;
            }
        }
    }
    ring
}

/// The 3×3×3 rings of the last level in `built`.
fn compute_rings(built: &[Level], depth: u8, scratch: &Scratch) -> Result<MappedVec<Ring27>> {
    use rayon::prelude::*;
    let level = &built[usize::from(depth)];
    let mut rings: MappedVec<Ring27> = scratch.zeroed(level.keys.len(), "rings")?;
    if depth == 0 {
        let mut ring = [NONE; 27];
        ring[ring_slot([0, 0, 0], 1)] = 0;
        rings[0] = ring;
        return Ok(rings);
    }
    // Siblings share the 4×4×4 cells around their parent's children: that window is found
    // once per parent (children are stored by parent), each child's ring copied out of it.
    rings
        .par_chunks_mut(4096)
        .enumerate()
        .for_each(|(chunk, out)| {
            let first = chunk * 4096;
            let mut window = [NONE; 64];
            let mut window_parent = NONE;
            for (i, ring) in out.iter_mut().enumerate() {
                let c = level.coords[first + i];
                let p = level.parent[first + i];
                if p != window_parent {
                    let parent_ring = ring_in(built, depth - 1, p);
                    let parent_cell = c.map(|v| i64::from(v >> 1));
                    children_window(built, depth, parent_cell, &parent_ring, &mut window);
                    window_parent = p;
                }
                let o = c.map(|v| (v & 1) as usize);
                for (slot, entry) in ring.iter_mut().enumerate() {
                    let (dx, dy, dz) = (slot % 3, (slot / 3) % 3, slot / 9);
                    *entry = window[(o[0] + dx) + 4 * (o[1] + dy) + 16 * (o[2] + dz)];
                }
            }
        });
    Ok(rings)
}

/// The nodes at `depth` of the 4×4×4 cells `2·parent_cell − 1 ..= 2·parent_cell + 2` (x
/// fastest; `NONE` where there is none), from the ring around the parent.
fn children_window(
    levels: &[Level],
    depth: u8,
    parent_cell: [i64; 3],
    parent_ring: &Ring27,
    out: &mut [u32; 64],
) {
    let size = 1i64 << depth;
    let above = &levels[usize::from(depth) - 1];
    for (w, entry) in out.iter_mut().enumerate() {
        let t = [w % 4, (w / 4) % 4, w / 16].map(|v| v as i64);
        let t = [0, 1, 2].map(|a| 2 * parent_cell[a] - 1 + t[a]);
        *entry = cell_from_parent_ring(above, size, parent_cell, parent_ring, t);
    }
}

/// The node of cell `t` at the level below `above` (whose side is `size` cells), found
/// through the 3×3×3 ring around `parent_cell` at `above`, or `NONE`.
#[inline]
fn cell_from_parent_ring(
    above: &Level,
    size: i64,
    parent_cell: [i64; 3],
    parent_ring: &Ring27,
    t: [i64; 3],
) -> u32 {
    if !t.iter().all(|&c| (0..size).contains(&c)) {
        return NONE;
    }
    let po = [0, 1, 2].map(|a| (t[a] >> 1) - parent_cell[a]);
    let q = parent_ring[ring_slot(po, 1)];
    if q == NONE {
        return NONE;
    }
    let q = q as usize;
    let octant = ((t[0] & 1) | ((t[1] & 1) << 1) | ((t[2] & 1) << 2)) as u8;
    let mask = above.child_mask[q];
    if mask & (1 << octant) == 0 {
        return NONE;
    }
    above.first_child[q] + (mask & ((1u8 << octant) - 1)).count_ones()
}

/// The ring of radius `radius` at `depth` around `cell` from the ring around its parent;
/// `levels` must be complete down to `depth − 1` and hold `depth`'s keys.
fn ring_around(
    levels: &[Level],
    depth: u8,
    cell: [i64; 3],
    parent_ring: &Ring27,
    radius: i64,
    (lo, hi): ([i64; 3], [i64; 3]),
    out: &mut [u32],
) {
    let size = 1i64 << depth;
    let side = 2 * radius + 1;
    let above = &levels[usize::from(depth) - 1];
    let parent = [cell[0] >> 1, cell[1] >> 1, cell[2] >> 1];
    for oz in lo[2].max(-radius)..=hi[2].min(radius) {
        for oy in lo[1].max(-radius)..=hi[1].min(radius) {
            for ox in lo[0].max(-radius)..=hi[0].min(radius) {
                let slot =
                    ((ox + radius) + side * (oy + radius) + side * side * (oz + radius)) as usize;
                let t = [cell[0] + ox, cell[1] + oy, cell[2] + oz];
                out[slot] = cell_from_parent_ring(above, size, parent, parent_ring, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Levels holding `finest` (keys at `depth`) and all their ancestors.
    fn levels_of(finest: &[NodeKey], depth: u8) -> Vec<Vec<NodeKey>> {
        let mut levels = vec![Vec::new(); usize::from(depth) + 1];
        for d in 0..=depth {
            let mut keys: Vec<NodeKey> = finest.iter().map(|k| k.ancestor(depth - d)).collect();
            keys.sort();
            keys.dedup();
            levels[usize::from(d)] = keys;
        }
        levels
    }

    fn find(levels: &[Vec<NodeKey>], d: u8, c: [i64; 3]) -> u32 {
        let size = 1i64 << d;
        if c.iter().any(|&v| !(0..size).contains(&v)) {
            return NONE;
        }
        let key = NodeKey::from_coords(c[0] as u32, c[1] as u32, c[2] as u32);
        levels[usize::from(d)]
            .binary_search(&key)
            .map_or(NONE, |i| i as u32)
    }

    #[test]
    fn rings_match_a_binary_search_on_a_sparse_tree() {
        let depth = 5u8;
        let mut state = 12345u64;
        let finest: Vec<NodeKey> = (0..400)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                NodeKey((state >> 20) % (1 << 15))
            })
            .collect();
        let levels = levels_of(&finest, depth);
        let slices: Vec<&[NodeKey]> = levels.iter().map(Vec::as_slice).collect();
        let tree = Hierarchy::build(&slices).expect("valid tree");
        for d in 1..=depth {
            for n in 0..tree.len(d) as u32 {
                let c = tree.level(d).coords[n as usize].map(i64::from);
                let mut ring = [NONE; 125];
                tree.ring125_window(d, n, [-2; 3], [2; 3], &mut ring);
                for (slot, &q) in ring.iter().enumerate() {
                    let s = slot as i64;
                    let o = [s % 5 - 2, (s / 5) % 5 - 2, s / 25 - 2];
                    let want = find(&levels, d, [c[0] + o[0], c[1] + o[1], c[2] + o[2]]);
                    assert_eq!(q, want, "level {d} node {n} offset {o:?}");
                }
                for (slot, &q) in tree.ring(d, n).iter().enumerate() {
                    let s = slot as i64;
                    let o = [s % 3 - 1, (s / 3) % 3 - 1, s / 9 - 1];
                    assert_eq!(q, find(&levels, d, [c[0] + o[0], c[1] + o[1], c[2] + o[2]]));
                }
                let parent = tree.level(d).parent[n as usize];
                let mut grid = [NONE; 216];
                tree.children_grid(d, parent, &mut grid);
                let p = tree.level(d - 1).coords[parent as usize].map(i64::from);
                for (slot, &q) in grid.iter().enumerate() {
                    let s = slot as i64;
                    let cell = [
                        2 * p[0] - 2 + s % 6,
                        2 * p[1] - 2 + s / 6 % 6,
                        2 * p[2] - 2 + s / 36,
                    ];
                    assert_eq!(
                        q,
                        find(&levels, d, cell),
                        "level {d} children grid {cell:?}"
                    );
                }
            }
        }
    }

    /// A tree whose scratch has no room for rings derives them: every ring, 5×5×5 window
    /// and children grid is the one of the tree that stores them.
    #[test]
    fn derived_rings_are_the_stored_rings() {
        let depth = 6u8;
        let mut state = 777u64;
        let finest: Vec<NodeKey> = (0..3000)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                NodeKey((state >> 20) % (1 << 18))
            })
            .collect();
        let levels = levels_of(&finest, depth);
        let keys: Vec<LevelKeys<'_>> = levels.iter().map(|k| LevelKeys::listed(k)).collect();
        let stored = Hierarchy::build_in(&keys, &Scratch::in_memory()).expect("stored");
        let files = tempfile::tempdir().expect("tempdir");
        let derived = Hierarchy::build_in(&keys, &Scratch::files(files.path(), 0).expect("dir"))
            .expect("derived");
        assert!(derived.stores_rings(0), "the root's ring is always stored");
        for d in 0..=depth {
            assert!(stored.stores_rings(d));
            assert_eq!(derived.stores_rings(d), d == 0, "level {d}");
            for n in 0..stored.len(d) as u32 {
                assert_eq!(stored.ring(d, n), derived.ring(d, n), "level {d} node {n}");
                if d == 0 {
                    continue;
                }
                let (mut a, mut b) = ([NONE; 125], [NONE; 125]);
                stored.ring125_window(d, n, [-2; 3], [2; 3], &mut a);
                derived.ring125_window(d, n, [-2; 3], [2; 3], &mut b);
                assert_eq!(a, b, "level {d} node {n}: 5×5×5");
                let parent = stored.level(d).parent[n as usize];
                let (mut a, mut b) = ([NONE; 216], [NONE; 216]);
                stored.children_grid(d, parent, &mut a);
                derived.children_grid(d, parent, &mut b);
                assert_eq!(a, b, "level {d} parent {parent}: children grid");
            }
        }
    }

    /// Two trees that derive their rings, asked in turns for the same nodes on one thread
    /// (its cache of derived rings holds one ring per depth): each gives its own rings, the
    /// ones its storing twin gives, whichever was asked last.
    #[test]
    fn derived_rings_of_two_trees_asked_in_turns_are_each_their_own() {
        let depth = 5u8;
        let clouds: Vec<Vec<NodeKey>> = [11u64, 29]
            .iter()
            .map(|&seed| {
                let mut state = seed;
                (0..800)
                    .map(|_| {
                        state = state
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        NodeKey((state >> 20) % (1 << 15))
                    })
                    .collect()
            })
            .collect();
        let files = tempfile::tempdir().expect("tempdir");
        let trees: Vec<(Hierarchy, Hierarchy)> = clouds
            .iter()
            .map(|finest| {
                let levels = levels_of(finest, depth);
                let keys: Vec<LevelKeys<'_>> =
                    levels.iter().map(|k| LevelKeys::listed(k)).collect();
                let stored = Hierarchy::build_in(&keys, &Scratch::in_memory()).expect("stored");
                let scratch = Scratch::files(files.path(), 0).expect("dir");
                let derived = Hierarchy::build_in(&keys, &scratch).expect("derived");
                (stored, derived)
            })
            .collect();
        for d in 1..=depth {
            let common = trees.iter().map(|(s, _)| s.len(d)).min().unwrap_or(0) as u32;
            assert!(common > 0, "level {d} has nodes in both trees");
            for n in 0..common {
                for _ in 0..2 {
                    for (stored, derived) in &trees {
                        assert!(!derived.stores_rings(d));
                        assert_eq!(stored.ring(d, n), derived.ring(d, n), "level {d} node {n}");
                    }
                }
            }
        }
    }

    #[test]
    fn broken_trees_are_refused() {
        let levels = levels_of(&[NodeKey(5), NodeKey(9)], 2);
        let mut orphan = levels.clone();
        orphan[1].remove(0);
        let slices: Vec<&[NodeKey]> = orphan.iter().map(Vec::as_slice).collect();
        assert!(Hierarchy::build(&slices).is_err());
        let mut unsorted = levels;
        unsorted[2].reverse();
        let slices: Vec<&[NodeKey]> = unsorted.iter().map(Vec::as_slice).collect();
        assert!(Hierarchy::build(&slices).is_err());
    }
}
