//! Pass 3: merge the sorted runs into the store's point columns and, in the same streaming
//! pass, the nodes holding points at every level (counts, sums) into per-level sample files.
//!
//! The merge is ordered by (key, run index), which is (key, input order) because runs cover
//! consecutive stretches of the inputs. It checkpoints every few million points: the outputs
//! are flushed and their lengths, the runs' read positions and the nodes still open are
//! recorded, so a resumed merge truncates the outputs and carries on from there.
//!
//! A cloud sorted in memory (see `spill`) is merged by `run_in_memory` instead: the columns
//! are written from the sorted buffer by one thread while the nodes are formed on all
//! threads, in pieces that each hold whole nodes of a coarse level, without checkpoints (the
//! unit is the whole spill and merge). The pieces' nodes are counted first, so each piece
//! writes its own at their final offsets of the sample files.
//!
//! Sums follow `octree::build`'s rule: a finest node sums its points in order, a coarser
//! node its children in key order (the cascade below closes a child before its parent).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::PathBuf;
use std::sync::mpsc;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::ingest::files::{Appender, PositionedFile, RecordReader};
use crate::ingest::Context;
use crate::job::manifest::MergeCheckpoint;
use crate::octree::record::{add_child, add_point, empty_node, PointRecord};
use crate::octree::store::{files, NodeRecord};
use crate::octree::writer::{append_colors, append_columns};
use crate::octree::NodeKey;

/// Output points between checkpoints (unless a test asks for another interval).
pub const CHECKPOINT_POINTS: u64 = 4 << 20;
/// Points gathered before they are split into the four columns and written.
const OUT_BATCH: usize = 1 << 12;

/// The per-level sample file of level `depth`.
pub fn samples_name(depth: u8) -> String {
    format!("samples-{depth:02}.bin")
}

/// Merges the runs, resuming from the last checkpoint.
pub(crate) fn run(ctx: &mut Context<'_>) -> Result<()> {
    if ctx.manifest.ingest.merge.done {
        return Ok(());
    }
    let depth = ctx.depth;
    let runs = ctx.manifest.ingest.spill.runs.len();
    let total: u64 = ctx.manifest.ingest.spill.runs.iter().sum();
    let checkpoint = ctx
        .manifest
        .ingest
        .merge
        .checkpoint
        .clone()
        .unwrap_or_else(|| MergeCheckpoint {
            points: 0,
            cursors: vec![0; runs],
            samples: vec![0; usize::from(depth) + 1],
            open: vec![None; usize::from(depth) + 1],
        });
    let block = (ctx.memory / 4 / (runs.max(1) as u64) / 40).clamp(256, 1 << 16) as usize;
    let mut readers = (0..runs)
        .map(|r| {
            RecordReader::<PointRecord>::open(&ctx.job.ingest_run(r), checkpoint.cursors[r], block)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut out = Columns::open(ctx, checkpoint.points)?;
    let mut cascade = Cascade::open(ctx, &checkpoint)?;
    let mut heap = BinaryHeap::with_capacity(runs);
    for (r, reader) in readers.iter_mut().enumerate() {
        if let Some(head) = reader.peek()? {
            heap.push(Reverse((head.key, r)));
        }
    }
    let bar = crate::progress::bar(total, "merge");
    bar.set_position(checkpoint.points);
    let interval = ctx
        .control
        .merge_checkpoint_points
        .unwrap_or(CHECKPOINT_POINTS)
        .max(1);
    let mut index = checkpoint.points;
    while let Some(Reverse((_, r))) = heap.pop() {
        let record = readers[r]
            .next_record()?
            .expect("a run in the heap has a head record");
        cascade.push(index, &record)?;
        out.push(record)?;
        index += 1;
        if let Some(head) = readers[r].peek()? {
            heap.push(Reverse((head.key, r)));
        }
        if index % (1 << 16) == 0 {
            bar.set_position(index);
        }
        if index % interval == 0 && !heap.is_empty() {
            out.flush()?;
            cascade.flush()?;
            bar.set_position(index);
            ctx.manifest.ingest.merge.checkpoint = Some(MergeCheckpoint {
                points: index,
                cursors: readers.iter().map(RecordReader::position).collect(),
                samples: cascade.counts.clone(),
                open: cascade.open_bytes(),
            });
            ctx.unit_done()?;
        }
    }
    cascade.finish()?;
    out.flush()?;
    bar.finish_and_clear();
    ctx.manifest.ingest.merge.checkpoint = None;
    ctx.manifest.ingest.merge.done = true;
    ctx.unit_done()
}

/// Records split into column bytes at a time by `run_in_memory`.
const MEMORY_BATCH: usize = 1 << 16;
/// `run_in_memory` builds the nodes at this level and below piece by piece in parallel (and
/// the merge tasks of `merge_tasks` those of their own range of keys).
pub(crate) const SPLIT_LEVEL: u8 = 5;
/// Points per piece of `run_in_memory` (pieces end where a node of `SPLIT_LEVEL` ends).
pub const PIECE_POINTS: usize = 1 << 16;
/// Node records a piece buffers per level before writing them.
const NODE_BLOCK: usize = 1 << 12;

/// Writes the point columns and the per-level sample files of `records`, the whole cloud
/// sorted by key. It does not touch the manifest; the caller records the unit.
///
/// The nodes are built in pieces of the records that end where a node of level
/// `SPLIT_LEVEL` (or the finest, if coarser) ends, so every node at that level and below
/// lies in one piece and is built there, on all threads, by the same cascade as the
/// streaming merge. A first pass counts each piece's nodes per level, so each piece writes
/// its nodes at their final offsets of the sample files, straight from a small buffer; the
/// coarser levels are then built from the split level's nodes in key order, one thread.
/// The sums are therefore added in the same order as a sequential merge: the same bits.
pub(crate) fn run_in_memory(ctx: &Context<'_>, records: &[PointRecord]) -> Result<()> {
    let depth = usize::from(ctx.depth);
    let split = ctx.depth.min(SPLIT_LEVEL);
    let fresh = MergeCheckpoint {
        points: 0,
        cursors: Vec::new(),
        samples: vec![0; depth + 1],
        open: vec![None; depth + 1],
    };
    let mut cascade = Cascade::open_levels(ctx, &fresh, usize::from(split))?;
    let dir = ctx.job.partial_store();
    let bar = crate::progress::bar(records.len() as u64, "merge");
    let colors = ctx.colors;
    let piece_points = ctx
        .control
        .merge_piece_points
        .unwrap_or(PIECE_POINTS)
        .max(1);
    let bounds = piece_bounds(records, 3 * u32::from(ctx.depth - split), piece_points);
    let pieces: Vec<&[usize]> = bounds.windows(2).collect();
    let (columns, nodes) = std::thread::scope(|scope| {
        let writer = scope.spawn(|| write_all_columns(&dir, records, colors));
        let nodes = (|| {
            let counts: Vec<Vec<u64>> = pieces
                .par_iter()
                .map(|w| piece_node_counts(&records[w[0]..w[1]], ctx.depth, split))
                .collect();
            let firsts = running_offsets(&counts);
            let levels = usize::from(ctx.depth - split) + 1;
            let outputs = (0..levels)
                .map(|l| {
                    let d = usize::from(split) + l;
                    let file = PositionedFile::create(&ctx.job.work().join(samples_name(d as u8)))?;
                    let total: u64 = counts.iter().map(|c| c[l]).sum();
                    file.preallocate(total * NODE_BYTES)?;
                    Ok(file)
                })
                .collect::<Result<Vec<_>>>()?;
            let done = std::sync::atomic::AtomicU64::new(0);
            let tops: Vec<Vec<NodeRecord>> = pieces
                .par_iter()
                .zip(&firsts)
                .map(|(w, first)| {
                    let mut piece =
                        PieceCascade::new(ctx.depth, split, ctx.weighted, &outputs, first);
                    for (i, r) in records[w[0]..w[1]].iter().enumerate() {
                        piece.push(w[0] as u64 + i as u64, r)?;
                    }
                    let top = piece.finish()?;
                    let n =
                        done.fetch_add((w[1] - w[0]) as u64, std::sync::atomic::Ordering::Relaxed);
                    bar.set_position(n + (w[1] - w[0]) as u64);
                    Ok(top)
                })
                .collect::<Result<Vec<_>>>()?;
            for file in outputs {
                file.finish()?;
            }
            for node in tops.iter().flatten() {
                cascade.add_to_parent(usize::from(split), node)?;
            }
            cascade.finish()
        })();
        let columns = writer.join().unwrap_or_else(|_| {
            Err(Error::Job {
                path: dir.clone(),
                message: "the column-writing thread panicked".into(),
            })
        });
        (columns, nodes)
    });
    bar.finish_and_clear();
    columns.and(nodes)
}

/// Bytes per node record.
const NODE_BYTES: u64 = std::mem::size_of::<NodeRecord>() as u64;

/// Where the pieces of `records` start and end: about `points` apart, each end where the
/// key's bits above `shift` change (or at the end).
fn piece_bounds(records: &[PointRecord], shift: u32, points: usize) -> Vec<usize> {
    let mut bounds = vec![0];
    let mut end = 0;
    while end < records.len() {
        end = (end + points).min(records.len());
        while end < records.len() && records[end].key >> shift == records[end - 1].key >> shift {
            end += 1;
        }
        bounds.push(end);
    }
    bounds
}

/// The number of nodes of each level `split ..= depth` (index `d − split`) that the
/// points of one piece (whole nodes of level `split`) fall in.
fn piece_node_counts(records: &[PointRecord], depth: u8, split: u8) -> Vec<u64> {
    let levels = usize::from(depth - split) + 1;
    let mut counts = vec![0u64; levels];
    let mut previous: Option<u64> = None;
    for r in records {
        // The coarsest level whose node changes here, and every finer one, start a node.
        let from = match previous {
            None => 0,
            Some(p) if p == r.key => levels,
            Some(p) => {
                let changed = (63 - (p ^ r.key).leading_zeros()) / 3;
                levels - 1 - (changed as usize).min(levels - 1)
            }
        };
        for c in &mut counts[from..] {
            *c += 1;
        }
        previous = Some(r.key);
    }
    counts
}

/// For each piece, the index of its first node at each level: the nodes of the pieces
/// before it.
fn running_offsets(counts: &[Vec<u64>]) -> Vec<Vec<u64>> {
    let mut before = vec![0u64; counts.first().map_or(0, Vec::len)];
    counts
        .iter()
        .map(|c| {
            let first = before.clone();
            for (b, n) in before.iter_mut().zip(c) {
                *b += n;
            }
            first
        })
        .collect()
}

/// `Cascade` for the levels `split ..` of one piece, writing each level's nodes at the
/// piece's offsets of the sample files; keeps the nodes of level `split` for the levels
/// above.
struct PieceCascade<'f> {
    split: usize,
    /// The store is weighted (`build::point_weight`).
    weighted: bool,
    open: Vec<Option<NodeRecord>>,
    buffers: Vec<Vec<NodeRecord>>,
    outputs: &'f [PositionedFile],
    /// Per level, the index in its sample file of the first buffered node.
    next: Vec<u64>,
    top: Vec<NodeRecord>,
}

impl<'f> PieceCascade<'f> {
    fn new(
        depth: u8,
        split: u8,
        weighted: bool,
        outputs: &'f [PositionedFile],
        first: &[u64],
    ) -> PieceCascade<'f> {
        let levels = usize::from(depth - split) + 1;
        PieceCascade {
            split: usize::from(split),
            weighted,
            open: vec![None; levels],
            buffers: (0..levels)
                .map(|_| Vec::with_capacity(NODE_BLOCK))
                .collect(),
            outputs,
            next: first.to_vec(),
            top: Vec::new(),
        }
    }

    fn push(&mut self, index: u64, r: &PointRecord) -> Result<()> {
        let d = self.open.len() - 1;
        if self.open[d].is_some_and(|n| n.key.0 != r.key) {
            self.close(d + self.split)?;
        }
        let node = self.open[d].get_or_insert_with(|| empty_node(NodeKey(r.key), index));
        add_point(node, r, self.weighted);
        Ok(())
    }

    /// Closes level `d`'s open node into its parent (down to `split`, which is only kept).
    fn close(&mut self, d: usize) -> Result<()> {
        let l = d - self.split;
        let Some(node) = self.open[l].take() else {
            return Ok(());
        };
        self.buffers[l].push(node);
        if self.buffers[l].len() == NODE_BLOCK {
            self.write(l)?;
        }
        if l > 0 {
            let parent_key = node.key.parent();
            if self.open[l - 1].is_some_and(|p| p.key != parent_key) {
                self.close(d - 1)?;
            }
            let parent =
                self.open[l - 1].get_or_insert_with(|| empty_node(parent_key, node.point_start));
            add_child(parent, &node);
        } else {
            self.top.push(node);
        }
        Ok(())
    }

    /// Writes level `l`'s buffered nodes at their place.
    fn write(&mut self, l: usize) -> Result<()> {
        let buffer = &mut self.buffers[l];
        self.outputs[l].write_at(self.next[l] * NODE_BYTES, buffer)?;
        self.next[l] += buffer.len() as u64;
        buffer.clear();
        Ok(())
    }

    /// Closes the open nodes and writes what is buffered; returns the nodes of level
    /// `split`.
    fn finish(mut self) -> Result<Vec<NodeRecord>> {
        for d in (self.split..self.split + self.open.len()).rev() {
            self.close(d)?;
        }
        for l in 0..self.buffers.len() {
            self.write(l)?;
        }
        Ok(self.top)
    }
}

/// Writes the point columns of `records` (with colours if asked) into `dir`, from scratch.
fn write_all_columns(dir: &std::path::Path, records: &[PointRecord], colors: bool) -> Result<()> {
    let mut files = ColumnFiles::open(dir, 0, colors, 0)?;
    files.preallocate(records.len() as u64)?;
    let mut bytes = ColumnBytes::default();
    for batch in records.chunks(MEMORY_BATCH) {
        files.write(batch, &mut bytes)?;
    }
    files.flush()
}

/// The point column files being appended to.
pub(crate) struct ColumnFiles {
    columns: [Appender; 4],
    colors: Option<Appender>,
}

/// Reused byte buffers, one per column.
#[derive(Default)]
pub(crate) struct ColumnBytes {
    columns: [Vec<u8>; 4],
    colors: Vec<u8>,
}

impl ColumnFiles {
    /// Opens the columns in `dir` at `points` points (`buffer` bytes of buffering each).
    pub(crate) fn open(
        dir: &std::path::Path,
        points: u64,
        colors: bool,
        buffer: usize,
    ) -> Result<Self> {
        let open =
            |name: &str, size: u64| Appender::open_at(&dir.join(name), points * size, buffer);
        Ok(ColumnFiles {
            columns: [
                open(files::KEYS, 8)?,
                open(files::POSITIONS, 12)?,
                open(files::NORMALS, 12)?,
                open(files::SOURCES, 2)?,
            ],
            colors: if colors {
                Some(open(files::COLORS, 3)?)
            } else {
                None
            },
        })
    }

    /// Allocates the columns' bytes for `points` points up front (a from-scratch write of
    /// exactly that many).
    fn preallocate(&mut self, points: u64) -> Result<()> {
        for (file, size) in self.columns.iter_mut().zip([8, 12, 12, 2]) {
            file.preallocate(points * size)?;
        }
        self.colors
            .as_mut()
            .map_or(Ok(()), |file| file.preallocate(points * 3))
    }

    /// Splits `batch` into the columns' bytes and appends them.
    pub(crate) fn write(&mut self, batch: &[PointRecord], bytes: &mut ColumnBytes) -> Result<()> {
        let [k, p, n, s] = &mut bytes.columns;
        for b in [&mut *k, &mut *p, &mut *n, &mut *s] {
            b.clear();
        }
        append_columns(batch, k, p, n, s);
        for (file, bytes) in self.columns.iter_mut().zip(bytes.columns.iter()) {
            file.write(bytes)?;
        }
        if let Some(file) = &mut self.colors {
            bytes.colors.clear();
            append_colors(batch, &mut bytes.colors);
            file.write(&bytes.colors)?;
        }
        Ok(())
    }

    pub(crate) fn flush(&mut self) -> Result<()> {
        self.columns.iter_mut().try_for_each(Appender::flush)?;
        self.colors.as_mut().map_or(Ok(()), Appender::flush)
    }
}

/// What the merge sends the column-writing thread.
enum ColumnMessage {
    /// Points to split into the columns and append.
    Batch(Vec<PointRecord>),
    /// Write everything buffered to the files, then answer (with the first error, if any).
    Flush(mpsc::SyncSender<Result<()>>),
}

/// The four point columns, appended by a thread of their own so that splitting records into
/// columns and copying them into the page cache overlaps the merge.
struct Columns {
    dir: PathBuf,
    sender: Option<mpsc::SyncSender<ColumnMessage>>,
    thread: Option<std::thread::JoinHandle<()>>,
    batch: Vec<PointRecord>,
}

impl Columns {
    fn open(ctx: &Context<'_>, points: u64) -> Result<Columns> {
        let dir = ctx.job.partial_store();
        let mut files = ColumnFiles::open(&dir, points, ctx.colors, 1 << 18)?;
        let (sender, receiver) = mpsc::sync_channel::<ColumnMessage>(1);
        let thread = std::thread::Builder::new()
            .name("merge-columns".into())
            .spawn(move || {
                let mut bytes = ColumnBytes::default();
                let mut error: Option<Error> = None;
                for message in receiver {
                    match message {
                        ColumnMessage::Batch(batch) => {
                            if error.is_none() {
                                error = files.write(&batch, &mut bytes).err();
                            }
                        }
                        ColumnMessage::Flush(answer) => {
                            let result = match error.take() {
                                Some(e) => Err(e),
                                None => files.flush(),
                            };
                            let _ = answer.send(result);
                        }
                    }
                }
            })
            .map_err(|e| Error::io(&dir, e))?;
        Ok(Columns {
            dir,
            sender: Some(sender),
            thread: Some(thread),
            batch: Vec::with_capacity(OUT_BATCH),
        })
    }

    fn push(&mut self, record: PointRecord) -> Result<()> {
        self.batch.push(record);
        if self.batch.len() == OUT_BATCH {
            let batch = std::mem::replace(&mut self.batch, Vec::with_capacity(OUT_BATCH));
            self.send(ColumnMessage::Batch(batch))?;
        }
        Ok(())
    }

    fn send(&self, message: ColumnMessage) -> Result<()> {
        self.sender
            .as_ref()
            .and_then(|s| s.send(message).ok())
            .ok_or_else(|| self.stopped())
    }

    fn stopped(&self) -> Error {
        Error::Job {
            path: self.dir.clone(),
            message: "the column-writing thread stopped unexpectedly".into(),
        }
    }

    /// Writes every point pushed so far to the files.
    fn flush(&mut self) -> Result<()> {
        let batch = std::mem::take(&mut self.batch);
        self.send(ColumnMessage::Batch(batch))?;
        let (answer, result) = mpsc::sync_channel(1);
        self.send(ColumnMessage::Flush(answer))?;
        result.recv().map_err(|_| self.stopped())?
    }
}

impl Drop for Columns {
    fn drop(&mut self) {
        self.sender.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The nodes holding points at every level, built bottom-up as sorted points stream past.
pub(crate) struct Cascade {
    depth: u8,
    /// The coarsest level written: its nodes are not added to parents.
    first: usize,
    /// The store is weighted (`build::point_weight`).
    weighted: bool,
    open: Vec<Option<NodeRecord>>,
    writers: Vec<Appender>,
    counts: Vec<u64>,
}

impl Cascade {
    fn open(ctx: &Context<'_>, checkpoint: &MergeCheckpoint) -> Result<Cascade> {
        Cascade::open_levels(ctx, checkpoint, usize::from(ctx.depth) + 1)
    }

    /// A cascade that writes the sample files of levels `0 .. levels` only (the nodes of
    /// the finer levels come from elsewhere: `run_in_memory`).
    fn open_levels(
        ctx: &Context<'_>,
        checkpoint: &MergeCheckpoint,
        levels: usize,
    ) -> Result<Cascade> {
        let shape = (ctx.depth, ctx.weighted);
        Cascade::in_folder(&ctx.job.work(), shape, checkpoint, 0..levels)
    }

    /// A fresh cascade of a store of finest depth `depth` (`weighted` or not) that writes the
    /// sample files of the levels `levels` into `dir` and adds nodes to parents down to the
    /// coarsest of them only (`merge_tasks`: a task's levels from the split level down, or
    /// the levels above it from the split level's nodes).
    pub(crate) fn fresh(
        dir: &std::path::Path,
        (depth, weighted): (u8, bool),
        levels: std::ops::Range<usize>,
    ) -> Result<Cascade> {
        let levels_in_all = usize::from(depth) + 1;
        let fresh = MergeCheckpoint {
            points: 0,
            cursors: Vec::new(),
            samples: vec![0; levels_in_all],
            open: vec![None; levels_in_all],
        };
        Cascade::in_folder(dir, (depth, weighted), &fresh, levels)
    }

    fn in_folder(
        dir: &std::path::Path,
        (depth, weighted): (u8, bool),
        checkpoint: &MergeCheckpoint,
        levels: std::ops::Range<usize>,
    ) -> Result<Cascade> {
        let size = std::mem::size_of::<NodeRecord>() as u64;
        let writers = levels
            .clone()
            .map(|d| {
                let path: PathBuf = dir.join(samples_name(d as u8));
                Appender::open_at(&path, checkpoint.samples[d] * size, 1 << 16)
            })
            .collect::<Result<Vec<_>>>()?;
        let open = checkpoint
            .open
            .iter()
            .map(|bytes| {
                bytes
                    .as_ref()
                    .and_then(|b| bytemuck::try_pod_read_unaligned::<NodeRecord>(b).ok())
            })
            .collect();
        Ok(Cascade {
            depth,
            first: levels.start,
            weighted,
            open,
            writers,
            counts: checkpoint.samples.clone(),
        })
    }

    fn open_bytes(&self) -> Vec<Option<Vec<u8>>> {
        self.open
            .iter()
            .map(|n| n.as_ref().map(|n| bytemuck::bytes_of(n).to_vec()))
            .collect()
    }

    /// Adds point `index` (the next in key order).
    pub(crate) fn push(&mut self, index: u64, r: &PointRecord) -> Result<()> {
        let d = usize::from(self.depth);
        if self.open[d].is_some_and(|n| n.key.0 != r.key) {
            self.close(d)?;
        }
        let node = self.open[d].get_or_insert_with(|| empty_node(NodeKey(r.key), index));
        add_point(node, r, self.weighted);
        Ok(())
    }

    /// Writes level `d`'s open node and adds it to its parent (closing the parent first if
    /// the new node belongs to another one).
    fn close(&mut self, d: usize) -> Result<()> {
        let node = self.open[d]
            .take()
            .expect("close is called on an open node");
        self.writers[d - self.first].write(bytemuck::bytes_of(&node))?;
        self.counts[d] += 1;
        self.add_to_parent(d, &node)
    }

    /// Adds level `d`'s closed `node` to its parent (closing the parent first if the node
    /// belongs to another one).
    pub(crate) fn add_to_parent(&mut self, d: usize, node: &NodeRecord) -> Result<()> {
        if d > self.first {
            let parent_key = node.key.parent();
            if self.open[d - 1].is_some_and(|p| p.key != parent_key) {
                self.close(d - 1)?;
            }
            let parent =
                self.open[d - 1].get_or_insert_with(|| empty_node(parent_key, node.point_start));
            add_child(parent, node);
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.writers.iter_mut().try_for_each(Appender::flush)
    }

    pub(crate) fn finish(&mut self) -> Result<()> {
        for d in (0..=usize::from(self.depth)).rev() {
            if self.open[d].is_some() {
                self.close(d)?;
            }
        }
        self.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The counting pass finds, per level, exactly the nodes the points fall in.
        #[test]
        fn piece_node_counts_are_the_distinct_ancestors(
            raw in proptest::collection::vec(0u64..1 << 21, 1..400),
            depth in 1u8..8,
            split_back in 0u8..8,
        ) {
            let split = depth.saturating_sub(split_back);
            let mut keys: Vec<u64> = raw.iter().map(|k| k & ((1 << (3 * u32::from(depth))) - 1)).collect();
            keys.sort_unstable();
            let records: Vec<PointRecord> = keys
                .iter()
                .map(|&k| PointRecord { key: k, ..PointRecord::default() })
                .collect();
            let counts = piece_node_counts(&records, depth, split);
            for (l, &count) in counts.iter().enumerate() {
                let up = 3 * u32::from(depth - split - l as u8);
                let mut nodes: Vec<u64> = keys.iter().map(|k| k >> up).collect();
                nodes.dedup();
                prop_assert_eq!(count, nodes.len() as u64, "level {}", usize::from(split) + l);
            }
        }
    }
}
