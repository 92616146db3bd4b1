//! Pass 4: one unit per level, the level's group and rank files: the level's nodes holding
//! points (from the merge's sample file), every node of their neighbourhoods (3×3×3 on the
//! two finest levels, 5×5×5 above: `octree::store::closure_radius`), and the siblings of
//! all of these (a level is sibling-complete: see `octree::store`), as sibling groups in
//! key order.
//!
//! Neighbourhoods are generated per parent: the children holding points of one parent form
//! an 8-bit mask, whose neighbourhoods fall on the parent and its 26 neighbours, so they are
//! handed out as up to 27 *items*, each a neighbour parent's key with the 8-bit mask of its
//! children that are nodes (`key << 8 | mask`, by table): all eight of a parent the
//! neighbourhoods reach. Items are gathered up to the memory budget, radix-sorted by key,
//! and items of the same parent joined by OR-ing their masks; each joined item is one
//! sibling group of the level, whose parent key is what the group file holds. Repeats
//! among neighbouring parents are joined as they are made, through a small cache.
//!
//! A level whose parents' bitmap is small (at most 32 bytes per sample and, one bitmap
//! per thread, a quarter of the budget: the finest levels of a dense cloud) skips the
//! items: each thread sets the bits of the parents its piece reaches in its own bitmap
//! over every parent key, and the ORed bitmaps, scanned in key order, are the joined
//! items, with no sort (`dense_items`).
//!
//! Otherwise the samples are read through a memory map, cut into pieces at parent borders and
//! gathered on all threads; a level whose items fit the budget is written by all threads at
//! once, each piece of groups at its own offset of the group file (group `g` at byte
//! `8 g`), so the bytes do not depend on the thread count. Items over the budget are
//! spilled as sorted, joined runs and merged from disk (joining across runs too), and the
//! level is written by one thread. Memory: the items and their sort scratch (16 bytes per
//! item) are sized from the budget; samples and level files are mapped or streamed.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::ingest::files::{
    start_writeback, write_atomic, MappedRecords, PartFile, PositionedFile, RecordReader,
};
use crate::ingest::merge::samples_name;
use crate::ingest::sort::radix_sort_by_key;
use crate::ingest::Context;
use crate::job::JobDir;
use crate::octree::store::{closure_radius, files, NodeRecord};
use crate::octree::writer::RankBuilder;
use crate::octree::NodeKey;

/// Bytes per item held in memory (the item and its sort scratch).
const BYTES_PER_ITEM: u64 = 16;
/// Nodes written at a time.
const WRITE_BLOCK: usize = 4096;
/// Most items one parent's children give (one per neighbour parent).
const ITEMS_PER_GROUP: usize = 27;
/// Below this much room a batch of items is spilled before more are gathered.
const MIN_WINDOW: usize = 1024;
/// Slots of each piece's cache of recent items (a power of two, as bits).
const CACHE_BITS: u32 = 14;
/// Bitmap bytes per sample up to which a level's closure is taken on a dense bitmap.
const DENSE_BYTES_PER_SAMPLE: u64 = 32;
/// Key size in bytes.
const KEY_BYTES: u64 = 8;

/// Writes every level not written yet, finest first, each on all threads with the whole
/// budget, recording each when it is complete.
pub(crate) fn run(ctx: &mut Context<'_>) -> Result<()> {
    // A level file appears under its name only when complete, so one that a killed run
    // finished but did not get to record is done too.
    for d in 0..=ctx.depth {
        let done = ctx.manifest.ingest.levels_done[usize::from(d)];
        if !done && ctx.job.partial_store().join(files::level(d)).is_file() {
            ctx.manifest.ingest.levels_done[usize::from(d)] = true;
            ctx.unit_done()?;
        }
    }
    let todo: Vec<u8> = (0..=ctx.depth)
        .rev()
        .filter(|&d| !ctx.manifest.ingest.levels_done[usize::from(d)])
        .collect();
    let bar = crate::progress::bar(u64::from(ctx.depth) + 1, "levels");
    bar.set_position((usize::from(ctx.depth) + 1 - todo.len()) as u64);
    let store = ctx.job.partial_store();
    let sync = ctx.control.sync == crate::octree::flush::SyncPolicy::Now;
    let writeback = |name: &str| {
        if sync {
            start_writeback(&store.join(name));
        }
    };
    if !todo.is_empty() {
        for name in [
            files::KEYS,
            files::POSITIONS,
            files::NORMALS,
            files::SOURCES,
            files::COLORS,
        ] {
            writeback(name);
        }
    }
    for d in todo {
        let samples = ctx.job.work().join(samples_name(d));
        write_level(&ctx.job, (ctx.depth, d), ctx.memory, &samples)?;
        for name in [
            files::level_groups(d),
            files::level_rank(d),
            files::level(d),
        ] {
            writeback(&name);
        }
        ctx.manifest.ingest.levels_done[usize::from(d)] = true;
        ctx.unit_done()?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(())
}

/// Builds and writes level `d` of the store of finest depth `finest` in `job`: its group and
/// rank files, then its record file, which is the merge's sample file of the level
/// (`samples_path`) renamed into the store (the same records, already in key order), last,
/// so that a level whose record file is in place is complete. Writes only level `d`'s files
/// (and its own spilled items, `work/closure-DD-*.bin`), so the levels may be written by
/// separate processes at once (`merge_tasks`).
pub(crate) fn write_level(
    job: &JobDir,
    (finest, d): (u8, u8),
    memory: u64,
    samples_path: &Path,
) -> Result<()> {
    let store = job.partial_store();
    {
        let mapped = MappedRecords::<NodeRecord>::open(samples_path)?;
        let samples = mapped.records();
        let occupied = if d == 0 {
            // The root alone, without a group file.
            let root = u64::from(samples.first().is_some_and(|s| s.key.0 == 0));
            write_rank(&store, d, &[root])?
        } else {
            close_level(job, (finest, d), memory, samples)?
        };
        if occupied != samples.len() as u64 {
            return Err(Error::format(
                samples_path,
                format!(
                    "level {d}: {} nodes with points, but the closure found {occupied} of them",
                    samples.len()
                ),
            ));
        }
    }
    let target = store.join(files::level(d));
    std::fs::rename(samples_path, &target).map_err(|e| Error::io(&target, e))
}

/// The closure of level `d > 0`: writes its group and rank files; returns the number of
/// nodes it found holding points.
fn close_level(
    job: &JobDir,
    (finest, d): (u8, u8),
    memory: u64,
    samples: &[NodeRecord],
) -> Result<u64> {
    let partial = job.partial_store();
    let store = partial.as_path();
    let groups = PositionedFile::create(&store.join(files::level_groups(d)))?;
    let radius = closure_radius(d, finest);
    // A bitmap per thread, of at most four words per sample, all of them in a quarter of
    // the budget: dense enough that setting and scanning them beats sorting the items.
    let maps = rayon::current_num_threads().clamp(1, 8);
    let dense_limit = (memory / 4 / maps as u64).min(DENSE_BYTES_PER_SAMPLE * samples.len() as u64);
    if let Some(words) = dense_words(d, dense_limit) {
        let pieces = maps.min(samples.len().div_ceil(1 << 12)).max(1);
        let items = dense_items(samples, d, radius, words, pieces);
        let masks = write_in_parallel(&groups, &items, samples)?;
        let occupied = write_rank(store, d, &occupancy_words(&masks))?;
        groups.finish()?;
        return Ok(occupied);
    }
    let capacity = (memory / 2 / BYTES_PER_ITEM).max(1 << 12) as usize;
    let mut items = Items::new(job, (finest, d), capacity, samples.len());
    let mut start = 0;
    while start < samples.len() {
        let mut room = capacity.saturating_sub(items.items.len());
        if room < ITEMS_PER_GROUP * MIN_WINDOW && !items.items.is_empty() {
            items.spill()?;
            room = capacity;
        }
        let end = group_end(
            samples,
            (start + (room / ITEMS_PER_GROUP).max(1)).min(samples.len()),
        );
        items.gather(&samples[start..end]);
        start = end;
    }
    let occupied = match &mut items.finish()? {
        Merged::Memory(items) => {
            let masks = write_in_parallel(&groups, items, samples)?;
            write_rank(store, d, &occupancy_words(&masks))?
        }
        runs => {
            let mut buffer = Groups::new(samples, 0);
            let mut ranks = RankBuilder::default();
            let rank_path = store.join(files::level_rank(d));
            let mut rank = PartFile::create(&rank_path)?;
            let mut first = 0;
            while let Some(item) = runs.next_item()? {
                buffer.push(item);
                if buffer.parents.len() >= WRITE_BLOCK {
                    first = buffer.write(&groups, first, &mut ranks)?;
                    rank.write(&ranks.take_blocks())?;
                }
            }
            buffer.write(&groups, first, &mut ranks)?;
            rank.write(&ranks.finish())?;
            rank.finish()?;
            ranks.occupied()
        }
    };
    groups.finish()?;
    Ok(occupied)
}

/// Writes the rank file of level `d` from its occupancy words (bit `i` of word `w` for node
/// `64 w + i`); returns the number of nodes with points.
fn write_rank(store: &Path, d: u8, words: &[u64]) -> Result<u64> {
    let mut ranks = RankBuilder::default();
    for &w in words {
        ranks.push_block(w);
    }
    let blocks = ranks.take_blocks();
    let mut rank = PartFile::create(&store.join(files::level_rank(d)))?;
    rank.write(&blocks)?;
    rank.finish()?;
    Ok(ranks.occupied())
}

/// The occupancy words of a level from its groups' masks (group `g` is nodes `8 g ..
/// 8 g + 8`, so eight groups make one word, the first in its low byte).
fn occupancy_words(masks: &[u8]) -> Vec<u64> {
    masks
        .chunks(8)
        .map(|m| {
            let mut bytes = [0u8; 8];
            bytes[..m.len()].copy_from_slice(m);
            u64::from_le_bytes(bytes)
        })
        .collect()
}

/// The first index at or after `end` that starts a new parent (or the end of `samples`).
fn group_end(samples: &[NodeRecord], mut end: usize) -> usize {
    while end > 0
        && end < samples.len()
        && samples[end].key.parent() == samples[end - 1].key.parent()
    {
        end += 1;
    }
    end
}

/// Where pieces of `samples` about `piece_len` long start and end, each end at a parent
/// border (`group_end`), so every parent's children lie in one piece.
fn group_bounds(samples: &[NodeRecord], piece_len: usize) -> Vec<usize> {
    let mut bounds = vec![0];
    while let Some(&last) = bounds.last() {
        if last >= samples.len() {
            break;
        }
        bounds.push(group_end(samples, (last + piece_len).min(samples.len())));
    }
    bounds
}

/// Writes the parents of `items` (sorted, joined: one sibling group each) into `out`, a
/// piece of items per task at its own offset (group `g` at byte `8 g`), so the bytes do not
/// depend on the thread count; returns each group's mask of children holding points.
fn write_in_parallel(
    out: &PositionedFile,
    items: &[u64],
    samples: &[NodeRecord],
) -> Result<Vec<u8>> {
    let mut masks = vec![0u8; items.len()];
    if items.is_empty() {
        return Ok(masks);
    }
    let pieces = 4 * rayon::current_num_threads().max(1);
    let piece_len = items.len().div_ceil(pieces).max(1 << 12);
    out.preallocate(items.len() as u64 * KEY_BYTES)?;
    items
        .par_chunks(piece_len)
        .zip(masks.par_chunks_mut(piece_len))
        .enumerate()
        .try_for_each(|(p, (piece, piece_masks))| {
            let first = (piece[0] >> 8) << 3;
            let next = samples.partition_point(|s| s.key.0 < first);
            let mut buffer = Groups::new(samples, next);
            let mut group = (p * piece_len) as u64;
            let mut done = 0;
            for &item in piece {
                buffer.push(item);
                if buffer.parents.len() >= WRITE_BLOCK {
                    out.write_at(group * KEY_BYTES, &buffer.parents)?;
                    let n = buffer.parents.len();
                    piece_masks[done..done + n].copy_from_slice(&buffer.masks);
                    group += n as u64;
                    done += n;
                    buffer.clear();
                }
            }
            out.write_at(group * KEY_BYTES, &buffer.parents)?;
            piece_masks[done..].copy_from_slice(&buffer.masks);
            Ok::<(), crate::error::Error>(())
        })?;
    Ok(masks)
}

/// Turns joined items into sibling groups: buffers each group's parent key and the mask of
/// its children that hold points (a sample with that key exists), walking the samples
/// alongside.
struct Groups<'a> {
    samples: &'a [NodeRecord],
    next: usize,
    parents: Vec<u64>,
    masks: Vec<u8>,
}

impl<'a> Groups<'a> {
    fn new(samples: &'a [NodeRecord], next: usize) -> Groups<'a> {
        Groups {
            samples,
            next,
            parents: Vec::with_capacity(WRITE_BLOCK),
            masks: Vec::with_capacity(WRITE_BLOCK),
        }
    }

    /// Pushes the group of `item` (all eight children of its parent: levels are
    /// sibling-complete, so its mask is full).
    fn push(&mut self, item: u64) {
        debug_assert_eq!(item & 0xff, 0xff, "a partial sibling group");
        let parent = item >> 8;
        while self
            .samples
            .get(self.next)
            .is_some_and(|s| s.key.0 >> 3 < parent)
        {
            self.next += 1;
        }
        let mut mask = 0u8;
        while let Some(s) = self
            .samples
            .get(self.next)
            .filter(|s| s.key.0 >> 3 == parent)
        {
            mask |= 1 << s.key.octant();
            self.next += 1;
        }
        self.parents.push(parent);
        self.masks.push(mask);
    }

    fn clear(&mut self) {
        self.parents.clear();
        self.masks.clear();
    }

    /// Writes the buffered groups as groups `first ..` of the group file and their
    /// occupancy into `ranks` (groups in order); returns the group after them.
    fn write(&mut self, out: &PositionedFile, first: u64, ranks: &mut RankBuilder) -> Result<u64> {
        out.write_at(first * KEY_BYTES, &self.parents)?;
        for &mask in &self.masks {
            for octant in 0..8 {
                ranks.push(mask & (1 << octant) != 0);
            }
        }
        let next = first + self.parents.len() as u64;
        self.clear();
        Ok(next)
    }
}

/// For each 8-bit set of children, the masks of the children of the parent and its 26
/// neighbours (index `(ox + 1) + 3 (oy + 1) + 9 (oz + 1)`) that are nodes when the set's
/// children take their neighbourhoods of `radius` (1 or 2): all eight of a parent the
/// neighbourhoods reach (levels are sibling-complete), none of the others.
fn neighbour_masks(radius: u8) -> &'static [[u8; ITEMS_PER_GROUP]; 256] {
    static TABLES: OnceLock<[[[u8; ITEMS_PER_GROUP]; 256]; 2]> = OnceLock::new();
    let tables = TABLES.get_or_init(|| [masks_of_radius(1), masks_of_radius(2)]);
    &tables[usize::from(radius.clamp(1, 2) - 1)]
}

fn masks_of_radius(radius: i32) -> [[u8; ITEMS_PER_GROUP]; 256] {
    let mut table = [[0u8; ITEMS_PER_GROUP]; 256];
    for (set, masks) in table.iter_mut().enumerate() {
        for octant in (0..8).filter(|o| set & (1 << o) != 0) {
            // Per axis, the neighbour parents (offset + 1) the child's cells c − r ..= c + r
            // fall in, the child at c ∈ {0, 1} of its parent.
            let reach = |bit: i32| {
                let c = (octant >> bit) & 1;
                (c - radius).div_euclid(2) + 1..=(c + radius).div_euclid(2) + 1
            };
            for oz in reach(2) {
                for oy in reach(1) {
                    for ox in reach(0) {
                        masks[(ox + 3 * oy + 9 * oz) as usize] = u8::MAX;
                    }
                }
            }
        }
    }
    table
}

/// Items gathered in memory and spilled as sorted, joined runs.
struct Items {
    dir: PathBuf,
    depth: u8,
    /// The neighbourhood radius of the level (`octree::store::closure_radius`).
    radius: u8,
    capacity: usize,
    items: Vec<u64>,
    scratch: Vec<u64>,
    files: Vec<PathBuf>,
}

impl Items {
    fn new(job: &JobDir, (finest, depth): (u8, u8), capacity: usize, samples: usize) -> Items {
        Items {
            dir: job.work(),
            depth,
            radius: closure_radius(depth, finest),
            capacity,
            items: Vec::with_capacity(capacity.min(samples.saturating_mul(ITEMS_PER_GROUP))),
            scratch: Vec::new(),
            files: Vec::new(),
        }
    }

    /// Adds the items of `samples` (whole parent groups), gathered in pieces on all threads
    /// and appended in order.
    fn gather(&mut self, samples: &[NodeRecord]) {
        let pieces = 2 * rayon::current_num_threads().max(1);
        let piece_len = samples.len().div_ceil(pieces).max(1 << 12);
        let bounds = group_bounds(samples, piece_len);
        let (depth, radius) = (self.depth, self.radius);
        let parts: Vec<Vec<u64>> = bounds
            .par_windows(2)
            .map(|w| piece_items(&samples[w[0]..w[1]], depth, radius))
            .collect();
        for part in parts {
            self.items.extend_from_slice(&part);
        }
    }

    /// Sorts the items by key and joins those of one parent.
    fn sort_and_join(&mut self) {
        sort_and_join(&mut self.items, &mut self.scratch, self.depth);
    }

    fn spill(&mut self) -> Result<()> {
        self.sort_and_join();
        let path = self.dir.join(format!(
            "closure-{:02}-{:04}.bin",
            self.depth,
            self.files.len()
        ));
        write_atomic(&path, bytemuck::cast_slice(&self.items))?;
        self.files.push(path);
        self.items.clear();
        Ok(())
    }

    /// All items, sorted and joined, in memory when they fit or merged from the runs.
    fn finish(mut self) -> Result<Merged> {
        if self.files.is_empty() {
            self.sort_and_join();
            return Ok(Merged::Memory(self.items));
        }
        if !self.items.is_empty() {
            self.spill()?;
        }
        drop(self.scratch);
        drop(self.items);
        let block = (self.capacity / self.files.len()).clamp(512, 1 << 16);
        let mut readers = self
            .files
            .iter()
            .map(|p| RecordReader::<u64>::open(p, 0, block))
            .collect::<Result<Vec<_>>>()?;
        let mut heap = BinaryHeap::new();
        for (r, reader) in readers.iter_mut().enumerate() {
            if let Some(&k) = reader.peek()? {
                heap.push(Reverse((k, r)));
            }
        }
        Ok(Merged::Runs {
            readers,
            heap,
            files: self.files,
        })
    }
}

/// Sorts `items` (of level `depth`'s parents) by key and joins those of one parent, OR-ing
/// their masks.
fn sort_and_join(items: &mut Vec<u64>, scratch: &mut Vec<u64>, depth: u8) {
    let bits = 3 * u32::from(depth - 1);
    radix_sort_by_key(items, scratch, bits, |&i| i >> 8);
    let mut kept = 0;
    for r in 0..items.len() {
        let item = items[r];
        if kept > 0 && items[kept - 1] >> 8 == item >> 8 {
            items[kept - 1] |= item & 0xff;
        } else {
            items[kept] = item;
            kept += 1;
        }
    }
    items.truncate(kept);
}

/// The items of one piece of samples (whole parent groups), repeats joined through a cache.
fn piece_items(samples: &[NodeRecord], d: u8, radius: u8) -> Vec<u64> {
    let mut items = Vec::with_capacity(samples.len() * 4);
    let mut cache = vec![(0u64, 0usize); 1 << CACHE_BITS];
    for_each_reached_parent(samples, d, radius, |key, mask| {
        let slot = (key.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - CACHE_BITS)) as usize;
        let (cached, index) = cache[slot];
        if cached == key + 1 {
            items[index] |= u64::from(mask);
        } else {
            cache[slot] = (key + 1, items.len());
            items.push((key << 8) | u64::from(mask));
        }
    });
    items
}

/// Calls `visit(parent key, mask)` for every parent (a key at depth `d − 1`) whose children
/// the neighbourhoods of `radius` of `samples` (whole parent groups) reach, with the mask
/// of its children that are nodes (all eight: levels are sibling-complete); a parent may
/// come more than once.
fn for_each_reached_parent(
    samples: &[NodeRecord],
    d: u8,
    radius: u8,
    mut visit: impl FnMut(u64, u8),
) {
    let size = 1u32 << (d - 1);
    let mut i = 0;
    while i < samples.len() {
        let parent = samples[i].key.parent();
        let mut set = 0u8;
        while i < samples.len() && samples[i].key.parent() == parent {
            set |= 1 << samples[i].key.octant();
            i += 1;
        }
        // The interleaved bits of the parent-level coordinates p - 1, p, p + 1 per axis
        // (`None` outside the cube); a key is the OR of one entry per axis.
        let axis = |p: u32, shift: u32| -> [Option<u64>; 3] {
            let mut spread = [None; 3];
            for (o, s) in spread.iter_mut().enumerate() {
                let c = (p + o as u32).wrapping_sub(1);
                if c < size {
                    *s = Some(NodeKey::from_coords(c, 0, 0).0 << shift);
                }
            }
            spread
        };
        let [px, py, pz] = parent.coords();
        let (sx, sy, sz) = (axis(px, 0), axis(py, 1), axis(pz, 2));
        let masks = &neighbour_masks(radius)[usize::from(set)];
        // Neighbour `ox + 3 oy + 9 oz`, in that (ascending) order.
        for (oz, z) in sz.iter().enumerate() {
            let Some(z) = z else { continue };
            for (oy, y) in sy.iter().enumerate() {
                let Some(y) = y else { continue };
                let row = &masks[3 * oy + 9 * oz..][..3];
                for (&mask, x) in row.iter().zip(&sx) {
                    if let (true, Some(x)) = (mask != 0, x) {
                        visit(x | y | z, mask);
                    }
                }
            }
        }
    }
}

/// The words of a bitmap over every parent key of level `d` (bit `k` for key `k`), when it
/// takes at most `memory` bytes.
fn dense_words(d: u8, memory: u64) -> Option<usize> {
    let parents = 1u64.checked_shl(3 * u32::from(d - 1))?;
    let words = parents.div_ceil(64);
    (words * 8 <= memory).then_some(words as usize)
}

/// The sorted, joined items of level `d` from bitmaps over every parent key (`words` each,
/// see `dense_words`): the same items as gathering, sorting and joining them, without the
/// sort, as a set bit is a reached parent and a bitmap's order is key order. Each of
/// `maps` pieces of the samples sets its own bitmap with plain stores (cheaper than atomic
/// ones on a shared map); the scan ORs them, on all threads.
fn dense_items(samples: &[NodeRecord], d: u8, radius: u8, words: usize, maps: usize) -> Vec<u64> {
    let piece_len = samples.len().div_ceil(maps.max(1)).max(1);
    let bounds = group_bounds(samples, piece_len);
    let bitmaps: Vec<Vec<u64>> = bounds
        .par_windows(2)
        .map(|w| {
            let mut bitmap = vec![0u64; words];
            for_each_reached_parent(&samples[w[0]..w[1]], d, radius, |key, mask| {
                debug_assert_eq!(mask, u8::MAX);
                bitmap[(key / 64) as usize] |= 1 << (key % 64);
            });
            bitmap
        })
        .collect();
    let chunk = words
        .div_ceil(4 * rayon::current_num_threads().max(1))
        .max(1 << 10);
    (0..words.div_ceil(chunk))
        .into_par_iter()
        .flat_map_iter(|c| {
            let mut items = Vec::new();
            for w in c * chunk..((c + 1) * chunk).min(words) {
                let mut bits = bitmaps.iter().fold(0, |bits, map| bits | map[w]);
                let base = (w * 64) as u64;
                while bits != 0 {
                    let key = base + u64::from(bits.trailing_zeros());
                    bits &= bits - 1;
                    items.push((key << 8) | 0xff);
                }
            }
            items
        })
        .collect()
}

/// Sorted, joined items from memory or from runs on disk (removed when dropped).
enum Merged {
    Memory(Vec<u64>),
    Runs {
        readers: Vec<RecordReader<u64>>,
        heap: BinaryHeap<Reverse<(u64, usize)>>,
        files: Vec<PathBuf>,
    },
}

impl Merged {
    /// The next item of the runs, joined across them (only called on `Runs`).
    fn next_item(&mut self) -> Result<Option<u64>> {
        let Merged::Runs { readers, heap, .. } = self else {
            return Ok(None);
        };
        let Some(Reverse((mut item, r))) = heap.pop() else {
            return Ok(None);
        };
        advance(readers, heap, r)?;
        while let Some(&Reverse((next, r))) = heap.peek() {
            if next >> 8 != item >> 8 {
                break;
            }
            heap.pop();
            item |= next & 0xff;
            advance(readers, heap, r)?;
        }
        Ok(Some(item))
    }
}

/// Moves run `r` past its head and puts its next item in the heap.
fn advance(
    readers: &mut [RecordReader<u64>],
    heap: &mut BinaryHeap<Reverse<(u64, usize)>>,
    r: usize,
) -> Result<()> {
    readers[r].next_record()?;
    if let Some(&next) = readers[r].peek()? {
        heap.push(Reverse((next, r)));
    }
    Ok(())
}

impl Drop for Merged {
    fn drop(&mut self) {
        if let Merged::Runs { files, .. } = self {
            for f in files {
                let _ = std::fs::remove_file(f);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::record::empty_node;
    use proptest::prelude::*;
    use std::collections::BTreeSet;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        /// The items of any set of samples, gathered in two pieces, sorted and joined, give
        /// exactly the neighbourhoods of either radius of the samples (inside the cube) and
        /// their siblings, in key order.
        #[test]
        fn joined_items_are_exactly_the_neighbourhoods(
            depth in 1u8..7,
            radius in 1u8..=2,
            raw in proptest::collection::vec(any::<u64>(), 1..300),
            cut in 0usize..300,
        ) {
            let mask = (1u64 << (3 * u32::from(depth))) - 1;
            let keys: BTreeSet<u64> = raw.iter().map(|k| k & mask).collect();
            let samples: Vec<NodeRecord> =
                keys.iter().map(|&k| empty_node(NodeKey(k), 0)).collect();
            let mut expected = BTreeSet::new();
            let r = i32::from(radius);
            for &k in &keys {
                for dz in -r..=r {
                    for dy in -r..=r {
                        for dx in -r..=r {
                            if let Some(n) = NodeKey(k).offset(depth, dx, dy, dz) {
                                expected.extend((n.0 & !7)..(n.0 | 7) + 1);
                            }
                        }
                    }
                }
            }
            let c = group_end(&samples, cut.min(samples.len()));
            let mut items = piece_items(&samples[..c], depth, radius);
            items.extend(piece_items(&samples[c..], depth, radius));
            sort_and_join(&mut items, &mut Vec::new(), depth);
            let got: Vec<u64> = items
                .iter()
                .flat_map(|&item| {
                    let mask = item & 0xff;
                    (0..8u64).filter(move |o| mask & (1 << o) != 0).map(move |o| (item >> 8) << 3 | o)
                })
                .collect();
            prop_assert_eq!(got, expected.into_iter().collect::<Vec<_>>());
            prop_assert!(items.iter().all(|&item| item & 0xff == 0xff), "whole sibling groups");
            // The bitmaps give the same items, however many pieces set them.
            let words = dense_words(depth, u64::MAX).expect("a small level");
            for maps in [1, 3] {
                prop_assert_eq!(&dense_items(&samples, depth, radius, words, maps), &items);
            }
        }
    }
}
