//! Pass 2: normalise the kept points into the unit cube, key them, and spill them as sorted
//! runs of at most a budget-sized number of records; one unit per run. A run covers a
//! contiguous stretch of the inputs, so sorting it stably by key and merging runs in order
//! with ties broken by run index yields the global (key, input order) order the store wants.
//!
//! A resumed spill reopens the input the next run starts in and skips the points the
//! manifest says were consumed.
//!
//! When the whole cloud fits the budget (two copies of its records: the buffer and the
//! sort's scratch), no run is written: the points are sorted in memory and merged straight
//! from there (`merge::run_in_memory`), and the spill and the merge complete as one unit.
//! A run killed in that unit starts again from the scans, the last unit completed; the
//! bytes are the same either way, as the budget never decides the outputs. Binary PLY
//! inputs are then keyed and bucketed straight from their memory-mapped bytes (`mapped`),
//! one record per point in memory instead of two; other inputs go through their sources.

use std::sync::mpsc;

use glam::DVec3;
use rayon::prelude::*;

use crate::core::PointChunk;
use crate::error::{Error, Result};
use crate::ingest::files::write_atomic;
use crate::ingest::mapped::{sort_mapped, MappedPly};
use crate::ingest::sort::bucket_sort_by_key;
use crate::ingest::weights::column_of;
use crate::ingest::{merge, Context, READ_CHUNK};
use crate::io::PointSource;
use crate::job::manifest::InputScan;
use crate::octree::record::{check_weight, is_valid_point, PointRecord};

/// Bytes of memory a spilled point costs: the buffer being filled, the one being sorted,
/// and the sort's scratch copy.
pub const BYTES_PER_SPILLED_POINT: u64 = 3 * std::mem::size_of::<PointRecord>() as u64;
/// Most points per run, whatever the budget (a checkpoint at least this often).
pub const MAX_RUN: u64 = 4 << 20;

/// Bytes of memory a point costs when the whole cloud is sorted at once: its record and the
/// sort's scratch copy.
pub const BYTES_PER_MEMORY_POINT: u64 = 2 * std::mem::size_of::<PointRecord>() as u64;
/// Budget kept aside from the in-memory sort for read chunks and write buffers.
const MEMORY_SORT_RESERVE: u64 = 8 << 20;

/// Points per run for a budget: what is left after the fixed buffers, over three copies.
pub fn run_capacity(memory: u64) -> usize {
    let fixed = 4 << 20;
    (memory.saturating_sub(fixed) / BYTES_PER_SPILLED_POINT).clamp(4096, MAX_RUN) as usize
}

/// A full buffer handed to the sorting thread, and where the inputs stand after it.
struct RunJob {
    records: Vec<PointRecord>,
    input: u32,
    consumed: u64,
}

/// A run written by the sorting thread: its length, and its buffer back (emptied).
struct RunDone {
    records: Vec<PointRecord>,
    len: u64,
    input: u32,
    consumed: u64,
}

/// Spills every input not spilled yet. The calling thread reads and converts points into
/// one buffer while a second thread sorts and writes the previous one; runs are recorded
/// in the manifest in order, as the sorting thread reports them written.
pub(crate) fn run(ctx: &mut Context<'_>) -> Result<()> {
    if ctx.manifest.ingest.spill.done {
        return Ok(());
    }
    if let Some(kept) = fits_in_memory(ctx) {
        return sort_in_memory(ctx, kept);
    }
    let capacity = run_capacity(ctx.memory);
    let bits = 3 * u32::from(ctx.depth);
    let first_run = ctx.manifest.ingest.spill.runs.len();
    let dir = ctx.job.clone();
    std::thread::scope(|scope| {
        let (job_tx, job_rx) = mpsc::sync_channel::<RunJob>(1);
        let (done_tx, done_rx) = mpsc::channel::<Result<RunDone>>();
        let worker = scope.spawn(move || {
            let mut scratch = Vec::new();
            for (k, mut job) in job_rx.into_iter().enumerate() {
                bucket_sort_by_key(&mut job.records, &mut scratch, bits, |r| r.key);
                let path = dir.ingest_run(first_run + k);
                let written = write_atomic(&path, bytemuck::cast_slice(&job.records)).map(|()| {
                    let len = job.records.len() as u64;
                    job.records.clear();
                    RunDone {
                        records: job.records,
                        len,
                        input: job.input,
                        consumed: job.consumed,
                    }
                });
                let failed = written.is_err();
                if done_tx.send(written).is_err() || failed {
                    break;
                }
            }
        });
        let mut runs = Runs {
            jobs: job_tx,
            done: done_rx,
            spare: vec![Vec::with_capacity(capacity)],
            in_flight: 0,
        };
        let result = read_inputs(ctx, &mut runs, capacity);
        drop(runs);
        // The worker only stops early after reporting its own error, which `result` holds.
        let _ = worker.join();
        result
    })?;
    ctx.manifest.ingest.spill.input = ctx.inputs.len() as u32;
    ctx.manifest.ingest.spill.consumed = 0;
    ctx.manifest.ingest.spill.done = true;
    ctx.unit_done()
}

/// The number of kept points when a spill not yet started can sort them all in memory.
fn fits_in_memory(ctx: &Context<'_>) -> Option<usize> {
    let state = &ctx.manifest.ingest.spill;
    if !state.runs.is_empty() || state.input != 0 || state.consumed != 0 {
        return None;
    }
    let kept: u64 = ctx.scans().iter().map(InputScan::kept).sum();
    let needed = kept.checked_mul(BYTES_PER_MEMORY_POINT)?;
    let room = ctx.memory.checked_sub(MEMORY_SORT_RESERVE)?;
    (needed <= room)
        .then(|| usize::try_from(kept).ok())
        .flatten()
}

/// Reads every input into one buffer, sorts it and merges it without writing runs; records
/// the spill and the merge as done together. Binary PLY inputs are decoded and bucketed
/// straight from their mapped bytes (`mapped`), others read through their sources.
fn sort_in_memory(ctx: &mut Context<'_>, kept: usize) -> Result<()> {
    let frame = ctx.frame();
    let depth = ctx.depth;
    let total: u64 = ctx.scans().iter().map(|s| s.points).sum();
    let bar = crate::progress::bar(total, "read");
    let start = std::time::Instant::now();
    let records = match mapped_inputs(ctx)? {
        Some(maps) => sort_mapped(&maps, &frame, depth, kept, ctx.job.root(), &|n| bar.inc(n))?,
        None => read_and_sort(ctx, kept, &bar)?,
    };
    ctx.sort_seconds = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    merge::run_in_memory(ctx, &records)?;
    let state = &mut ctx.manifest.ingest;
    state.spill.runs = if records.is_empty() {
        Vec::new()
    } else {
        vec![records.len() as u64]
    };
    state.spill.input = ctx.inputs.len() as u32;
    state.spill.consumed = 0;
    state.spill.done = true;
    state.merge.checkpoint = None;
    state.merge.done = true;
    ctx.unit_done()
}

/// The inputs mapped for `mapped::sort_mapped`, when every one of them can be: binary PLY
/// files, none with a weight property, in a store without colours.
fn mapped_inputs(ctx: &Context<'_>) -> Result<Option<Vec<MappedPly>>> {
    if ctx.colors || ctx.weight_columns.iter().any(Option::is_some) {
        return Ok(None);
    }
    let mut maps = Vec::with_capacity(ctx.inputs.len());
    for input in 0..ctx.inputs.len() {
        let Some(path) = ctx.inputs.path(input) else {
            return Ok(None);
        };
        match MappedPly::open(&path)? {
            Some(map) => maps.push(map),
            None => return Ok(None),
        }
    }
    Ok(Some(maps))
}

/// Reads every input through its source into one buffer and sorts it.
fn read_and_sort(
    ctx: &Context<'_>,
    kept: usize,
    bar: &crate::progress::Task,
) -> Result<Vec<PointRecord>> {
    let frame = ctx.frame();
    let depth = ctx.depth;
    let mut records: Vec<PointRecord> = Vec::with_capacity(kept);
    let mut chunk = PointChunk::default();
    for input in 0..ctx.inputs.len() {
        let mut source = ctx.inputs.open(input)?;
        let name = ctx.inputs.name(input);
        while source.read_chunk(&mut chunk, READ_CHUNK)? > 0 {
            let weights = column_of(&chunk, ctx.weight_columns[input], &name)?;
            extend_records(&mut records, &chunk, weights, &frame, input as u16, depth);
            bar.inc(chunk.len() as u64);
        }
    }
    if records.len() != kept {
        return Err(Error::Job {
            path: ctx.job.root().to_path_buf(),
            message: format!(
                "the inputs now hold {} valid points, not the {kept} their scan counted; were they changed during the ingest?",
                records.len()
            ),
        });
    }
    let mut scratch = Vec::new();
    bucket_sort_by_key(&mut records, &mut scratch, 3 * u32::from(depth), |r| r.key);
    Ok(records)
}

/// Appends the stored records of `chunk`'s valid points (in parallel, in order), with
/// their colours when the chunk has them (`NO_COLOR` otherwise), weighted by `weights`
/// when given (points of zero weight dropped; the scan refused invalid weights, and kept
/// weights are exactly 1 when the store is unweighted, so those records are `new`'s).
pub(crate) fn extend_records(
    records: &mut Vec<PointRecord>,
    chunk: &PointChunk,
    weights: Option<&[f64]>,
    frame: &crate::octree::record::Frame,
    source_index: u16,
    depth: u8,
) {
    if let Some(weights) = weights {
        return extend_weighted_records(records, chunk, weights, frame, source_index, depth);
    }
    let record = |p: DVec3, n: DVec3| PointRecord::new(frame.to_unit(p), n, source_index, depth);
    let points = chunk.positions.par_iter().zip(chunk.normals.par_iter());
    if chunk.colors.len() == chunk.positions.len() && !chunk.colors.is_empty() {
        records.par_extend(
            points
                .zip(chunk.colors.par_iter())
                .filter(|((p, n), _)| is_valid_point(**p, **n))
                .map(|((&p, &n), &c)| record(p, n).with_color(c)),
        );
    } else {
        records.par_extend(
            points
                .filter(|(p, n)| is_valid_point(**p, **n))
                .map(|(&p, &n)| record(p, n)),
        );
    }
}

/// `extend_records` for a chunk with a weight per point.
fn extend_weighted_records(
    records: &mut Vec<PointRecord>,
    chunk: &PointChunk,
    weights: &[f64],
    frame: &crate::octree::record::Frame,
    source_index: u16,
    depth: u8,
) {
    let colors = chunk.colors.len() == chunk.positions.len() && !chunk.colors.is_empty();
    records.par_extend(
        chunk
            .positions
            .par_iter()
            .zip(chunk.normals.par_iter())
            .zip(weights.par_iter())
            .enumerate()
            .filter(|(_, ((p, n), w))| is_valid_point(**p, **n) && check_weight(**w) == Ok(true))
            .map(|(i, ((&p, &n), &w))| {
                let r = PointRecord::weighted(frame.to_unit(p), n, w, source_index, depth);
                if colors {
                    r.with_color(chunk.colors[i])
                } else {
                    r
                }
            }),
    );
}

/// The calling thread's side of the spill: buffers going out, written runs coming back.
struct Runs {
    jobs: mpsc::SyncSender<RunJob>,
    done: mpsc::Receiver<Result<RunDone>>,
    spare: Vec<Vec<PointRecord>>,
    in_flight: usize,
}

impl Runs {
    /// Hands `records` over for sorting and writing; returns an empty buffer to fill next,
    /// recording finished runs when it has to wait for one.
    fn hand_over(
        &mut self,
        ctx: &mut Context<'_>,
        records: Vec<PointRecord>,
        input: u32,
        consumed: u64,
    ) -> Result<Vec<PointRecord>> {
        let job = RunJob {
            records,
            input,
            consumed,
        };
        if self.jobs.send(job).is_err() {
            // The worker stopped: its error is waiting in `done`.
            self.record_next(ctx)?;
        }
        self.in_flight += 1;
        match self.spare.pop() {
            Some(buffer) => Ok(buffer),
            None => self.record_next(ctx),
        }
    }

    /// Waits for the next written run, records it, and returns its buffer.
    fn record_next(&mut self, ctx: &mut Context<'_>) -> Result<Vec<PointRecord>> {
        let done = self.done.recv().map_err(|_| Error::Job {
            path: ctx.job.root().to_path_buf(),
            message: "the run-sorting thread stopped unexpectedly".into(),
        })??;
        self.in_flight -= 1;
        let state = &mut ctx.manifest.ingest.spill;
        state.runs.push(done.len);
        state.input = done.input;
        state.consumed = done.consumed;
        ctx.unit_done()?;
        Ok(done.records)
    }

    /// Records every run still being written.
    fn drain(&mut self, ctx: &mut Context<'_>) -> Result<()> {
        while self.in_flight > 0 {
            let buffer = self.record_next(ctx)?;
            self.spare.push(buffer);
        }
        Ok(())
    }
}

/// Reads the inputs from where the manifest stands, filling buffers of `capacity` records.
fn read_inputs(ctx: &mut Context<'_>, runs: &mut Runs, capacity: usize) -> Result<()> {
    let frame = ctx.frame();
    let depth = ctx.depth;
    let total: u64 = ctx.scans().iter().map(|s| s.points).sum();
    let bar = crate::progress::bar(total, "spill");
    let start = ctx.manifest.ingest.spill.input as usize;
    let mut consumed = ctx.manifest.ingest.spill.consumed;
    bar.set_position(ctx.consumed_before(start) + consumed);
    let mut records: Vec<PointRecord> = Vec::with_capacity(capacity);
    let mut chunk = PointChunk::default();
    for input in start..ctx.inputs.len() {
        let mut source = ctx.inputs.open(input)?;
        let name = ctx.inputs.name(input);
        skip(source.as_mut(), consumed, &name)?;
        loop {
            let room = capacity - records.len();
            let got = source.read_chunk(&mut chunk, room.min(READ_CHUNK))?;
            if got == 0 {
                break;
            }
            consumed += got as u64;
            let weights = column_of(&chunk, ctx.weight_columns[input], &name)?;
            extend_records(&mut records, &chunk, weights, &frame, input as u16, depth);
            bar.inc(got as u64);
            if records.len() == capacity {
                records = runs.hand_over(ctx, records, input as u32, consumed)?;
            }
        }
        consumed = 0;
    }
    if !records.is_empty() {
        runs.hand_over(ctx, records, ctx.inputs.len() as u32, 0)?;
    }
    runs.drain(ctx)?;
    bar.finish_and_clear();
    Ok(())
}

/// Moves past the first `count` points of `source` (by a seek where its format allows:
/// `PointSource::skip_points`).
pub(crate) fn skip(source: &mut dyn PointSource, count: u64, name: &str) -> Result<()> {
    if source.skip_points(count)? < count {
        return Err(Error::format(
            name,
            format!("holds fewer points than the {count} the job already read from it"),
        ));
    }
    Ok(())
}
