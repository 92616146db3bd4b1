//! The on-disk linear octree: the contract between ingest (which writes it) and every later
//! stage (which reads it through memory maps, one level or one Z-order run at a time).
//!
//! # Layout (all files under `JOB/octree/`, little-endian, no padding between records)
//!
//! | file              | record                         | order                              |
//! |-------------------|--------------------------------|------------------------------------|
//! | `header.bin`      | bincode [`StoreHeader`]        | one                                |
//! | `points.key`      | `u64` depth-`D` Morton key     | ascending (ties: input order)      |
//! | `points.pos`      | `[f32; 3]` unit-cube position  | same as `points.key`               |
//! | `points.nrm`      | `[f32; 3]` normal (see below)  | same                               |
//! | `points.src`      | `u16` index of the input file  | same                               |
//! | `points.rgb`      | `[u8; 3]` RGB colour, optional | same                               |
//! | `level-DD.groups` | [`NodeKey`] (`u64`) at depth `DD − 1`, one per 8 nodes | ascending (levels 1 ..= D) |
//! | `level-DD.nodes`  | [`NodeRecord`] (80 bytes), only the nodes with points | ascending key |
//! | `level-DD.rank`   | [`RankBlock`] (16 bytes) per 64 nodes | node index / 64        |
//!
//! Format 5 (grouped keys): every level below the root is sibling-complete (a parent has
//! all eight children or none, see the invariants), so a level is a list of *sibling
//! groups*: `level-DD.groups` holds, ascending, the keys of the parents (nodes of level
//! `DD − 1`) whose children are at level `DD`, and node `8 g + o` of the level is child `o`
//! of group `g`'s parent ([`LevelKeys`]). Eight bytes per eight nodes instead of per node;
//! a key is found by a binary search over the groups for its parent. Level 0, the root
//! alone, has no group file.
//!
//! Format 3 (slim levels): most nodes of a level are *neighbour-only*, present for the
//! closure (see the invariants) but holding no point (a 1M-point sphere at depth 10 has
//! about 13M finest nodes, one in sixteen with points). Such a node is its key alone (a
//! bit of a sibling group) and two bits in `level-DD.rank`, instead of an 80-byte
//! record. `level-DD.rank` says which nodes hold points: block `b` covers nodes
//! `64 b .. 64 b + 64`, bit `i` of its `bits` set when node `64 b + i` has a record,
//! `before` the number of records of the blocks before it, so node `i`'s record (if any)
//! is `level-DD.nodes[before + popcount(bits below i)]`, O(1).
//! A node without a record reads as a zero record ([`LevelView::record`]) with its key and
//! `point_start` the start of the next node with points (the point count past the last),
//! which is exactly the record format 2 stored for it, so readers see the same values.
//!
//! `points.rgb` is present only when at least one input had colours (PLY `red green blue`,
//! PCD `rgb`, LAS colours); points of inputs without colours then hold the neutral grey
//! `octree::record::NO_COLOR` (128, 128, 128). Its presence is told by the file alone: the
//! header and every other file are the same bytes with or without it, so a store without
//! colours is exactly what it was before the column existed.
//!
//! Sample weights follow PoissonRecon's `--confidence` convention: when
//! `StoreHeader::weighted_normals` is true, a stored normal is `n̂ · w`, its length the
//! point's weight `w > 0` (e.g. the confidence of an estimated normal), and a node's
//! `weight_sum` is `Σ w` (each `w` read back as the `f64` length of the stored `f32` normal)
//! and its `normal_sum` is `Σ w · n̂`. When it is false every normal is a unit normal, every
//! point weighs 1 and `weight_sum` equals `point_count`: the point and node files are the
//! same bytes as a store made before weights existed (an input whose weights are all
//! exactly 1 gives such a store). `position_sum` is never weighted.
//!
//! Because points are sorted by their finest key, every node at every level owns one
//! contiguous run `point_start .. point_start + point_count` of the point columns, and every
//! spatial Z-order slab of a level is a contiguous run of its node array.
//!
//! # Invariants
//! - Level `d` holds every node that contains a sample, plus every node of the
//!   neighbourhood (at the same depth, inside the unit cube) of such a node: 3×3×3 on the
//!   two finest levels, so a degree-2 B-spline basis finds all its neighbours, and 5×5×5 on
//!   the coarser ones ([`closure_radius`]); plus the siblings of all of these: a parent has
//!   all eight children or none (format 4). Nodes holding no point have no record (read as
//!   `point_count == 0`), and every record has `point_count > 0`.
//! - Why the wider band (format 4): the band of nodes around the surface is where the
//!   cascadic solver corrects what the coarser levels got wrong, and a band one node wide on
//!   each side of the samples' nodes is too thin for it (it left terraces of the coarser
//!   cells where the surface is parallel to a grid plane). The siblings widen the finest
//!   levels' band to one or two nodes, the 5×5×5 neighbourhoods the coarser levels' to two
//!   or three. On a 1M-point torus at depth 10 the mean surface error falls from 9.8e-6 to
//!   6.1e-6 of the diagonal, for about 40% more finest nodes; a 5×5×5 neighbourhood on the
//!   finest levels too is better still on the clean torus but worse on the bunny scan
//!   (`benches/results/2026-12-23-sibling-complete-levels.md`).
//! - The parent of every node at level `d > 0` is present at level `d − 1`.
//! - Level 0 is the root alone; level `D = header.depth` is the finest.
//! - Positions are in the unit cube `[0, 1)³`; `StoreHeader::to_input` maps them back (f64).

use std::fs::File;
use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use glam::DVec3;
use memmap2::Mmap;
use serde::{Deserialize, Serialize};

use crate::core::Aabb;
use crate::error::{Error, Result};
use crate::octree::key::NodeKey;

/// Magic bytes at the start of `header.bin`'s payload.
pub const STORE_MAGIC: [u8; 8] = *b"OCTSTORE";
/// Version of this layout; bumped on any change to the files above.
/// Version 2 added `StoreHeader::weighted_normals`; version 3 the slim levels (`.keys`,
/// `.rank`, records only for nodes with points, `StoreHeader::occupied_counts`); version 4
/// sibling-complete levels with 5×5×5 neighbourhoods above the two finest (same files, more
/// nodes: see the invariants); version 5 the grouped keys (`.groups` for `.keys`).
pub const STORE_VERSION: u32 = 5;

/// The radius, in nodes, of the neighbourhood that level `d` of a store of finest depth
/// `finest` holds around each of its nodes with points (before their siblings are added):
/// 1 (3×3×3) on the two finest levels, 2 (5×5×5) on the coarser ones (see the invariants).
pub fn closure_radius(d: u8, finest: u8) -> u8 {
    if u16::from(d) + 2 <= u16::from(finest) {
        2
    } else {
        1
    }
}

/// What the store holds and how to map it back to the input's coordinates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoreHeader {
    /// `STORE_MAGIC`.
    pub magic: [u8; 8],
    /// `STORE_VERSION` of the build that wrote the store.
    pub version: u32,
    /// Finest depth `D`.
    pub depth: u8,
    /// Points in the point columns (after dropping invalid ones).
    pub point_count: u64,
    /// Nodes per level, index = depth.
    pub level_counts: Vec<u64>,
    /// Nodes holding points (records in `level-DD.nodes`) per level, index = depth.
    pub occupied_counts: Vec<u64>,
    /// Unit-cube coordinates `u` map to input coordinates as `origin + u * scale`.
    pub origin: [f64; 3],
    /// Edge of the unit cube in input units.
    pub scale: f64,
    /// Bounding box of the input points, in input coordinates.
    pub input_bounds: Aabb,
    /// Stored normals carry the points' weights as their length (see the module docs);
    /// false: unit normals, every point weighs 1.
    pub weighted_normals: bool,
}

impl StoreHeader {
    /// Maps a unit-cube point back to the input's coordinates.
    pub fn to_input(&self, unit: DVec3) -> DVec3 {
        DVec3::from(self.origin) + unit * self.scale
    }

    /// Maps an input point into the unit cube.
    pub fn to_unit(&self, input: DVec3) -> DVec3 {
        (input - DVec3::from(self.origin)) / self.scale
    }
}

/// One node of one level.
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct NodeRecord {
    /// Morton key at this node's depth.
    pub key: NodeKey,
    /// First point of this node in the point columns.
    pub point_start: u64,
    /// Number of points inside this node (0 for neighbour-only nodes).
    pub point_count: u64,
    /// Sum of the stored normals of the points inside (`Σ w · n̂` in a weighted store).
    pub normal_sum: [f64; 3],
    /// Sum of the unit-cube positions of the points inside (centroid = sum / count).
    pub position_sum: [f64; 3],
    /// Sum of the sample weights inside (`point_count` in an unweighted store).
    pub weight_sum: f64,
}

/// File names inside `JOB/octree/`.
pub mod files {
    /// The header, written last.
    pub const HEADER: &str = "header.bin";
    /// The points' depth-D Morton keys (`u64`), sorted.
    pub const KEYS: &str = "points.key";
    /// The points' unit-cube positions (`[f32; 3]`).
    pub const POSITIONS: &str = "points.pos";
    /// The points' normals (`[f32; 3]`, weighted in a weighted store).
    pub const NORMALS: &str = "points.nrm";
    /// The points' input indices (`u16`).
    pub const SOURCES: &str = "points.src";
    /// Optional: present only when some input had colours.
    pub const COLORS: &str = "points.rgb";

    /// The record file of level `depth` (nodes holding points).
    pub fn level(depth: u8) -> String {
        format!("level-{depth:02}.nodes")
    }

    /// The sibling-group file of level `depth` (the parents of its nodes; none at depth 0).
    pub fn level_groups(depth: u8) -> String {
        format!("level-{depth:02}.groups")
    }

    /// The rank file of level `depth` (which nodes have a record).
    pub fn level_rank(depth: u8) -> String {
        format!("level-{depth:02}.rank")
    }
}

/// Which of 64 consecutive nodes of a level hold points, and how many records come before.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct RankBlock {
    /// Bit `i` set: node `64 b + i` has a record.
    pub bits: u64,
    /// Records of all blocks before this one.
    pub before: u64,
}

/// Nodes per [`RankBlock`].
pub const RANK_BLOCK_NODES: usize = 64;

/// The rank blocks of a level of `nodes` nodes.
pub fn rank_blocks(nodes: u64) -> u64 {
    nodes.div_ceil(RANK_BLOCK_NODES as u64)
}

/// Level 0's only key, the root's.
static ROOT: [NodeKey; 1] = [NodeKey(0)];

/// The keys of one level's nodes, ascending: listed one per node, or, as a store holds
/// them, *grouped*: a list of parent keys, node `8 g + o` being child `o` of parent `g`
/// (see the module docs). Cheap to copy.
#[derive(Clone, Copy, Debug)]
pub struct LevelKeys<'a> {
    keys: &'a [NodeKey],
    grouped: bool,
}

impl<'a> LevelKeys<'a> {
    /// Keys listed one per node (strictly ascending).
    pub fn listed(keys: &'a [NodeKey]) -> LevelKeys<'a> {
        LevelKeys {
            keys,
            grouped: false,
        }
    }

    /// The nodes of sibling groups: all eight children of each of `parents` (strictly
    /// ascending keys one level up).
    pub fn grouped(parents: &'a [NodeKey]) -> LevelKeys<'a> {
        LevelKeys {
            keys: parents,
            grouped: true,
        }
    }

    /// Level 0: the root alone.
    pub fn root() -> LevelKeys<'static> {
        LevelKeys::listed(&ROOT)
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        if self.grouped {
            self.keys.len() * 8
        } else {
            self.keys.len()
        }
    }

    /// True for a level without nodes.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// The key of node `i`.
    ///
    /// # Panics
    /// When `i` is past the level (as slice indexing does).
    #[inline]
    pub fn at(&self, i: usize) -> NodeKey {
        if self.grouped {
            self.keys[i / 8].child((i % 8) as u8)
        } else {
            self.keys[i]
        }
    }

    /// The key of node `i`, `None` past the level.
    #[inline]
    pub fn get(&self, i: usize) -> Option<NodeKey> {
        (i < self.len()).then(|| self.at(i))
    }

    /// The parent keys of the sibling groups (`None` for listed keys).
    pub fn groups(&self) -> Option<&'a [NodeKey]> {
        self.grouped.then_some(self.keys)
    }

    /// Every key in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = NodeKey> + Clone + 'a {
        let keys = *self;
        (0..keys.len()).map(move |i| keys.at(i))
    }

    /// The keys as a vector.
    pub fn to_vec(self) -> Vec<NodeKey> {
        self.iter().collect()
    }

    /// Index of the first node whose key is not below `key` (the level's length when all
    /// are), by binary search.
    pub fn lower_bound(&self, key: NodeKey) -> usize {
        if !self.grouped {
            return self.keys.partition_point(|k| *k < key);
        }
        let parent = key.parent();
        let g = self.keys.partition_point(|p| *p < parent);
        if self.keys.get(g) == Some(&parent) {
            8 * g + usize::from(key.octant())
        } else {
            8 * g
        }
    }

    /// Index of the first node in `lo..hi` whose key is not below `key` (`hi` when all
    /// are), by binary search over node indices.
    pub fn lower_bound_in(&self, key: NodeKey, mut lo: usize, mut hi: usize) -> usize {
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if self.at(mid) < key {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Index of the node with `key`, by binary search.
    pub fn find(&self, key: NodeKey) -> Option<usize> {
        if self.grouped {
            let g = self.keys.binary_search(&key.parent()).ok()?;
            Some(8 * g + usize::from(key.octant()))
        } else {
            self.keys.binary_search(&key).ok()
        }
    }

    /// True when some node of the level is a child of `parent` (a key one level up).
    pub fn has_children_of(&self, parent: NodeKey) -> bool {
        if self.grouped {
            self.keys.binary_search(&parent).is_ok()
        } else {
            let first = self.keys.partition_point(|k| k.0 < parent.0 << 3);
            self.keys.get(first).is_some_and(|k| k.parent() == parent)
        }
    }
}

/// One level of a store: every node's key, the records of the nodes with points, and the
/// rank blocks that join them (see the module docs). Cheap to copy.
#[derive(Clone, Copy, Debug)]
pub struct LevelView<'a> {
    keys: LevelKeys<'a>,
    records: &'a [NodeRecord],
    rank: &'a [RankBlock],
    points: u64,
}

impl<'a> LevelView<'a> {
    /// A view of slices laid out as the files are (`points`: the store's point count, the
    /// `point_start` of a node without a record past the last one).
    pub fn new(
        keys: LevelKeys<'a>,
        records: &'a [NodeRecord],
        rank: &'a [RankBlock],
        points: u64,
    ) -> LevelView<'a> {
        LevelView {
            keys,
            records,
            rank,
            points,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// True for a level without nodes.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Keys of all nodes, ascending.
    pub fn keys(&self) -> LevelKeys<'a> {
        self.keys
    }

    /// Records of the nodes holding points, ascending.
    pub fn occupied(&self) -> &'a [NodeRecord] {
        self.records
    }

    /// The rank blocks.
    pub fn rank(&self) -> &'a [RankBlock] {
        self.rank
    }

    /// Index in [`LevelView::occupied`] of node `node`'s record, `None` for a node without
    /// points (or past the level).
    pub fn slot(&self, node: usize) -> Option<usize> {
        let block = self.rank.get(node / RANK_BLOCK_NODES)?;
        let bit = 1u64 << (node % RANK_BLOCK_NODES);
        (block.bits & bit != 0)
            .then(|| (block.before + u64::from((block.bits & (bit - 1)).count_ones())) as usize)
    }

    /// Index in [`LevelView::occupied`] of the first record at or after node `node`.
    fn next_slot(&self, node: usize) -> usize {
        self.rank
            .get(node / RANK_BLOCK_NODES)
            .map_or(self.records.len(), |block| {
                let below = (1u64 << (node % RANK_BLOCK_NODES)) - 1;
                (block.before + u64::from((block.bits & below).count_ones())) as usize
            })
    }

    /// The record of node `node`: its stored record, or for a node without points a zero
    /// record with its key placed where its points would be (the format-2 record).
    ///
    /// # Panics
    /// When `node` is past the level (as slice indexing does).
    pub fn record(&self, node: usize) -> NodeRecord {
        let key = self.keys.at(node);
        match self.slot(node) {
            Some(s) => self.records[s],
            None => self.empty_record(key, self.next_slot(node)),
        }
    }

    fn empty_record(&self, key: NodeKey, next: usize) -> NodeRecord {
        NodeRecord {
            key,
            point_start: self
                .records
                .get(next)
                .map_or(self.points, |r| r.point_start),
            ..NodeRecord::default()
        }
    }

    /// The nodes holding points, as (node index, record), ascending.
    pub fn occupied_nodes(&self) -> impl Iterator<Item = (usize, &'a NodeRecord)> + 'a {
        let records = self.records;
        let mut slot = 0usize;
        self.rank.iter().enumerate().flat_map(move |(b, block)| {
            let mut bits = block.bits;
            let start = slot;
            slot += bits.count_ones() as usize;
            let mut s = start;
            std::iter::from_fn(move || {
                if bits == 0 {
                    return None;
                }
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let r = &records[s];
                s += 1;
                Some((b * RANK_BLOCK_NODES + i, r))
            })
        })
    }

    /// Node index of the record in slot `slot` of [`LevelView::occupied`] (binary search on
    /// the rank blocks).
    ///
    /// # Panics
    /// When `slot` is past the records.
    pub fn node_of_slot(&self, slot: usize) -> usize {
        assert!(slot < self.records.len(), "slot {slot} past the records");
        let b = self.rank.partition_point(|r| r.before <= slot as u64) - 1;
        let mut bits = self.rank[b].bits;
        for _ in 0..(slot as u64 - self.rank[b].before) {
            bits &= bits - 1;
        }
        b * RANK_BLOCK_NODES + bits.trailing_zeros() as usize
    }

    /// Every node's record in order (see [`LevelView::record`]), without a search per node.
    pub fn iter(&self) -> impl Iterator<Item = NodeRecord> + 'a {
        let view = *self;
        let mut next = 0usize;
        self.keys.iter().enumerate().map(move |(i, key)| {
            if view.slot(i).is_some() {
                next += 1;
                view.records[next - 1]
            } else {
                view.empty_record(key, next)
            }
        })
    }

    /// Index of the node with `key`, by binary search.
    pub fn find(&self, key: NodeKey) -> Option<usize> {
        self.keys.find(key)
    }
}

/// A read-only view of a finished store, through memory maps.
pub struct OctreeStore {
    dir: PathBuf,
    header: StoreHeader,
    keys: Column,
    positions: Column,
    normals: Column,
    sources: Column,
    colors: Option<Column>,
    levels: Vec<LevelColumns>,
}

/// The three files of one level (no group file at level 0, the root alone).
struct LevelColumns {
    groups: Option<Column>,
    records: Column,
    rank: Column,
}

impl OctreeStore {
    /// Reads and checks `header.bin` of the store in `dir` alone.
    ///
    /// # Errors
    /// As [`OctreeStore::open`] for the header.
    pub fn open_header(dir: &Path) -> Result<StoreHeader> {
        let header_path = dir.join(files::HEADER);
        let bytes = std::fs::read(&header_path).map_err(|e| Error::io(&header_path, e))?;
        let version = header_version(&bytes);
        if version.is_some_and(|v| v != STORE_VERSION) {
            return Err(Error::format(
                &header_path,
                format!(
                    "an octree store of format version {}, this build reads version {STORE_VERSION}: run ingest (or reconstruct) again to rebuild it",
                    version.unwrap_or(0)
                ),
            ));
        }
        let (header, _): (StoreHeader, usize) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard())
                .map_err(|e| Error::format(&header_path, format!("bad store header: {e}")))?;
        if header.magic != STORE_MAGIC || header.version != STORE_VERSION {
            return Err(Error::format(
                &header_path,
                format!(
                    "not an octree store of version {STORE_VERSION} (magic {:?}, version {})",
                    header.magic, header.version
                ),
            ));
        }
        Ok(header)
    }

    /// Opens the store in `dir` (a job's `octree/` folder).
    ///
    /// # Errors
    /// `Error::Io` for a missing file, `Error::Format` for a bad header or a file whose size
    /// does not match the header's counts, `Error::Job` for a store that never reached the
    /// disk before the machine restarted (see [`super::flush`]).
    pub fn open(dir: &Path) -> Result<OctreeStore> {
        if let super::flush::FlushState::Stale { reason } = super::flush::state(dir) {
            return Err(super::flush::stale_error(dir, &reason));
        }
        let header = Self::open_header(dir)?;
        let header_path = dir.join(files::HEADER);
        let n = header.point_count;
        let keys = Column::open(&dir.join(files::KEYS), n, 8)?;
        let positions = Column::open(&dir.join(files::POSITIONS), n, 12)?;
        let normals = Column::open(&dir.join(files::NORMALS), n, 12)?;
        let sources = Column::open(&dir.join(files::SOURCES), n, 2)?;
        let colors_path = dir.join(files::COLORS);
        let colors = if colors_path.exists() {
            Some(Column::open(&colors_path, n, 3)?)
        } else {
            None
        };
        let levels = (0..=header.depth)
            .map(|d| {
                let count = |counts: &[u64]| counts.get(usize::from(d)).copied().unwrap_or(0);
                let nodes = count(&header.level_counts);
                let occupied = count(&header.occupied_counts);
                if occupied > nodes {
                    return Err(Error::format(
                        &header_path,
                        format!("level {d}: {occupied} nodes with points of {nodes} nodes"),
                    ));
                }
                let groups = if d == 0 {
                    if nodes != 1 {
                        return Err(Error::format(
                            &header_path,
                            format!("level 0 holds {nodes} nodes, not the root alone"),
                        ));
                    }
                    None
                } else {
                    if nodes % 8 != 0 {
                        return Err(Error::format(
                            &header_path,
                            format!("level {d}: {nodes} nodes, not whole sibling groups of 8"),
                        ));
                    }
                    Some(Column::open(
                        &dir.join(files::level_groups(d)),
                        nodes / 8,
                        8,
                    )?)
                };
                let level = LevelColumns {
                    groups,
                    records: Column::open(
                        &dir.join(files::level(d)),
                        occupied,
                        std::mem::size_of::<NodeRecord>(),
                    )?,
                    rank: Column::open(
                        &dir.join(files::level_rank(d)),
                        rank_blocks(nodes),
                        std::mem::size_of::<RankBlock>(),
                    )?,
                };
                check_rank(level.rank.records(), nodes, occupied)
                    .map_err(|m| Error::format(dir.join(files::level_rank(d)), m))?;
                Ok(level)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(OctreeStore {
            dir: dir.to_path_buf(),
            header,
            keys,
            positions,
            normals,
            sources,
            colors,
            levels,
        })
    }

    /// The folder this store lives in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Advises the store's mapped files for reads in no order (`MADV_RANDOM`), as the
    /// extraction's dual grid makes them (searches and lookups by key, chunk by chunk): when
    /// the budget keeps only part of the store in memory, a read then brings in its page
    /// instead of a readahead window around it. Passes that read the store in order should
    /// not use it.
    pub fn advise_random_access(&self) {
        let columns = [&self.keys, &self.positions, &self.normals, &self.sources];
        for column in columns.into_iter().chain(self.colors.as_ref()) {
            column.advise_random();
        }
        for level in &self.levels {
            if let Some(groups) = &level.groups {
                groups.advise_random();
            }
            level.records.advise_random();
            level.rank.advise_random();
        }
    }

    /// The header.
    pub fn header(&self) -> &StoreHeader {
        &self.header
    }

    /// Finest depth.
    pub fn depth(&self) -> u8 {
        self.header.depth
    }

    /// Number of points.
    pub fn point_count(&self) -> u64 {
        self.header.point_count
    }

    /// Level `depth`: its keys, records and rank (empty past the finest level).
    pub fn level(&self, depth: u8) -> LevelView<'_> {
        match self.levels.get(usize::from(depth)) {
            Some(l) => LevelView::new(
                Self::keys_of(l),
                l.records.records(),
                l.rank.records(),
                self.header.point_count,
            ),
            None => LevelView::new(LevelKeys::listed(&[]), &[], &[], self.header.point_count),
        }
    }

    fn keys_of(level: &LevelColumns) -> LevelKeys<'_> {
        match &level.groups {
            Some(groups) => LevelKeys::grouped(groups.records()),
            None => LevelKeys::root(),
        }
    }

    /// The keys of all nodes of level `depth`, ascending (empty past the finest level).
    pub fn level_keys(&self, depth: u8) -> LevelKeys<'_> {
        self.levels
            .get(usize::from(depth))
            .map_or(LevelKeys::listed(&[]), Self::keys_of)
    }

    /// The record of node `index` of level `depth` (a zero record with its key for a node
    /// without points, see `LevelView::record`).
    ///
    /// # Panics
    /// When `index` is past the level.
    pub fn record(&self, depth: u8, index: usize) -> NodeRecord {
        self.level(depth).record(index)
    }

    /// The records of the nodes of level `depth` that hold points, ascending.
    pub fn occupied(&self, depth: u8) -> &[NodeRecord] {
        self.levels
            .get(usize::from(depth))
            .map_or(&[], |l| l.records.records())
    }

    /// Index of the node with `key` at `depth`, by binary search.
    pub fn find(&self, depth: u8, key: NodeKey) -> Option<usize> {
        self.level_keys(depth).find(key)
    }

    /// Depth-`D` Morton keys of all points.
    pub fn keys(&self) -> &[NodeKey] {
        self.keys.records()
    }

    /// Unit-cube positions of all points.
    pub fn positions(&self) -> &[[f32; 3]] {
        self.positions.records()
    }

    /// Normals of all points: unit normals, or `n̂ · w` when
    /// [`OctreeStore::weighted_normals`].
    pub fn normals(&self) -> &[[f32; 3]] {
        self.normals.records()
    }

    /// True when the stored normals carry the points' weights as their lengths.
    pub fn weighted_normals(&self) -> bool {
        self.header.weighted_normals
    }

    /// Input-file index of all points.
    pub fn sources(&self) -> &[u16] {
        self.sources.records()
    }

    /// RGB colours of all points, when some input had colours (`points.rgb`; points of
    /// inputs without colours hold `octree::record::NO_COLOR`).
    pub fn colors(&self) -> Option<&[[u8; 3]]> {
        self.colors.as_ref().map(Column::records)
    }
}

/// Checks that rank blocks agree with a level of `nodes` nodes and `occupied` records (no
/// bit past the last node, every `before` the running count, `occupied` in all), so that a
/// record lookup through them stays inside the record file.
fn check_rank(rank: &[RankBlock], nodes: u64, occupied: u64) -> std::result::Result<(), String> {
    let mut before = 0u64;
    for (b, block) in rank.iter().enumerate() {
        if block.before != before {
            return Err(format!(
                "rank block {b} counts {} records before it, the blocks before hold {before}",
                block.before
            ));
        }
        let first = (b * RANK_BLOCK_NODES) as u64;
        let valid = nodes - first;
        if valid < RANK_BLOCK_NODES as u64 && block.bits >> valid != 0 {
            return Err(format!(
                "rank block {b} marks a node past the {nodes} nodes"
            ));
        }
        before += u64::from(block.bits.count_ones());
    }
    if before != occupied {
        return Err(format!(
            "the rank blocks mark {before} nodes with points, the header says {occupied}"
        ));
    }
    Ok(())
}

/// The format version of the store in `dir` when it is not the one this build reads
/// (`Some(0)` for a header that does not say); `None` when it is, or there is no header.
pub fn outdated_version(dir: &Path) -> Option<u32> {
    let bytes = std::fs::read(dir.join(files::HEADER)).ok()?;
    let version = header_version(&bytes).unwrap_or(0);
    (version != STORE_VERSION).then_some(version)
}

/// The format version of a store header's bytes, read before decoding the rest (whose
/// fields depend on it): the magic's eight bytes, then the version as bincode's varint.
/// `None` when the bytes do not start with the magic or a readable version.
fn header_version(bytes: &[u8]) -> Option<u32> {
    if bytes.get(..8)? != STORE_MAGIC {
        return None;
    }
    let (version, _): (u32, usize) =
        bincode::serde::decode_from_slice(&bytes[8..], bincode::config::standard()).ok()?;
    Some(version)
}

/// One memory-mapped column file of fixed-size records (an empty file maps to no bytes),
/// registered with the resident-set bound (a read-only shared map: its pages can be released).
struct Column {
    /// Declared first: dropped, unregistering the map, before the map is unmapped.
    _registration: Option<crate::resident::Registration>,
    map: Option<Mmap>,
}

impl Column {
    fn open(path: &Path, records: u64, record_size: usize) -> Result<Column> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let expected = records * record_size as u64;
        if len != expected {
            return Err(Error::format(
                path,
                format!("holds {len} bytes, the header says {records} records of {record_size} bytes ({expected} bytes)"),
            ));
        }
        if len == 0 {
            return Ok(Column {
                _registration: None,
                map: None,
            });
        }
        // SAFETY: the store's files are written once by ingest, renamed into place, and never
        // modified afterwards (a rerun with --force replaces the whole folder), so the mapping
        // is not mutated underneath us while it lives.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        Ok(Column {
            _registration: crate::resident::register(&map),
            map: Some(map),
        })
    }

    fn bytes(&self) -> &[u8] {
        self.map.as_deref().unwrap_or(&[])
    }

    fn advise_random(&self) {
        if let Some(map) = &self.map {
            // A hint: an error changes nothing but the speed.
            let _ = map.advise(memmap2::Advice::Random);
        }
    }

    /// The file as records (an empty file, whose byte slice may be unaligned, is no record;
    /// a map is page-aligned and its length was checked in `open`).
    fn records<T: Pod>(&self) -> &[T] {
        bytemuck::try_cast_slice(self.bytes()).unwrap_or(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeSet;

    proptest! {
        /// Grouped keys answer every query as the same keys listed one per node.
        #[test]
        fn grouped_keys_read_as_the_listed_keys(
            raw in proptest::collection::btree_set(0u64..512, 0..60),
            probes in proptest::collection::vec(0u64..4096, 1..40),
        ) {
            let parents: Vec<NodeKey> = raw.iter().map(|&k| NodeKey(k)).collect();
            let listed: Vec<NodeKey> = parents.iter().flat_map(|p| (0..8).map(|o| p.child(o))).collect();
            let grouped = LevelKeys::grouped(&parents);
            let plain = LevelKeys::listed(&listed);
            prop_assert_eq!(grouped.len(), listed.len());
            prop_assert_eq!(grouped.to_vec(), listed.clone());
            prop_assert_eq!(grouped.get(listed.len()), None);
            let present: BTreeSet<u64> = listed.iter().map(|k| k.0).collect();
            for &p in &probes {
                let key = NodeKey(p);
                prop_assert_eq!(grouped.find(key), plain.find(key));
                prop_assert_eq!(grouped.find(key).is_some(), present.contains(&p));
                prop_assert_eq!(grouped.lower_bound(key), plain.lower_bound(key));
                prop_assert_eq!(grouped.lower_bound(key), listed.partition_point(|k| *k < key));
                prop_assert_eq!(
                    grouped.lower_bound_in(key, 0, grouped.len()),
                    plain.lower_bound(key)
                );
                let parent = NodeKey(p >> 3);
                prop_assert_eq!(grouped.has_children_of(parent), plain.has_children_of(parent));
                prop_assert_eq!(grouped.has_children_of(parent), raw.contains(&parent.0));
            }
        }
    }
}
