//! The ingest's merge and per-level closure as the tasks of cluster array jobs, after the scan
//! and spill tasks of `tasks`: a third array of merge tasks and a fourth of closure tasks,
//! then the finish (`ingest` without tasks), which adopts their files and refuses, naming
//! them, while some are missing.
//!
//! ```text
//! DIR/work/tasks/merge-KKKKKK-of-NNNNNN/   merge task K's part: the point columns of its keys
//!                                          (the store's names), samples-DD.bin of the levels
//!                                          S..=D, part.bin (its record); made in a temporary
//!                                          folder renamed into place whole
//! DIR/work/samples-DD.bin                  level d's nodes with points, joined from the parts
//! DIR/octree.partial/level-DD.*            level d, by the closure task of level d
//! DIR/octree.partial/points.*              the parts' columns joined, by the closure task of
//!                                          the last position
//! DIR/work/tasks/closure-KKKKKK-of-NNNNNN.bin   closure task K's record, written last
//! ```
//!
//! Merge task K of N merges the runs' records whose keys lie in the K-th of N ranges: whole
//! nodes of the split level `S = min(D, merge::SPLIT_LEVEL)`, cut at the points of ranks
//! `K · total / N` of the merged order (found by bisection on the key over the mapped runs,
//! the same for every task). A range's points are merged by (key, run index) as one process
//! merges them, numbered from the count of the runs' records before the range, into the
//! columns and, by the one-process cascade, the nodes of the levels `S..=D` (each lies in
//! one range). The levels above `S` are built from level `S`'s nodes in key order, as the
//! one-process cascade adds them: so the store is the same bytes.
//!
//! Closure task K of N takes the units at positions `P mod N = K` of: level D, level D−1, …,
//! level 0, then the point columns. A level is joined from the parts (or, above `S`, built
//! from them) into its sample file and closed (`closure::write_level`), writing only that
//! level's files; the columns are the parts' columns one after the other. Each unit is done
//! once its files are in place (written under temporary names, then renamed), so a task
//! rerun after a kill redoes only what is missing and gives the same bytes. The finish
//! joins and closes whatever no closure task did (all of it when none ran).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, IngestError, Result};
use crate::ingest::closure::write_level;
use crate::ingest::files::MappedRecords;
use crate::ingest::merge::{samples_name, Cascade, ColumnBytes, ColumnFiles, SPLIT_LEVEL};
use crate::ingest::tasks::{
    check_layout, every_scan, job_error, missing_runs, read_layout, run_path, shown, tasks_dir,
    IngestPhase, IngestTaskReport, Missing, Stop,
};
use crate::ingest::{Context, Prepared};
use crate::io::atomic::{create_temporary, discard_temporary, rename_temporary, temp_path_for};
use crate::job::manifest::Manifest;
use crate::job::state::{StateKind, StateProblem};
use crate::job::{InputIdentity, JobDir, JobOptions};
use crate::octree::record::PointRecord;
use crate::octree::store::{files, NodeRecord};

/// A merge task's record, the last file of its part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PartRecord {
    options: JobOptions,
    identities: Vec<InputIdentity>,
    task: u64,
    tasks: u64,
    /// The keys `lo .. hi` it merged.
    keys: (u64, u64),
    /// The index of its first point in the store.
    first_point: u64,
    points: u64,
    /// The store has the colour column.
    colors: bool,
    /// The store is weighted.
    weighted: bool,
}

const PART_KIND: StateKind = StateKind {
    magic: *b"OSTMERGE",
    version: 1,
    what: "ingest merge task record",
};

/// A closure task's record: what it made, written once all its units are done.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct ClosureRecord {
    options: JobOptions,
    identities: Vec<InputIdentity>,
    task: u64,
    tasks: u64,
    units: Vec<String>,
}

const CLOSURE_KIND: StateKind = StateKind {
    magic: *b"OSTCLOSE",
    version: 1,
    what: "ingest closure task record",
};

/// The record file in a merge task's part.
const PART_FILE: &str = "part.bin";

fn part_dir(job: &JobDir, (task, tasks): (u64, u64)) -> PathBuf {
    tasks_dir(job).join(format!("merge-{task:06}-of-{tasks:06}"))
}

fn closure_path(job: &JobDir, (task, tasks): (u64, u64)) -> PathBuf {
    tasks_dir(job).join(format!("closure-{task:06}-of-{tasks:06}.bin"))
}

/// The `(task, tasks)` of the files in `work/tasks/` named `PREFIX-KKKKKK-of-NNNNNN[.bin]`.
fn listed(job: &JobDir, prefix: &str) -> Vec<(u64, u64)> {
    let mut found: Vec<(u64, u64)> = std::fs::read_dir(tasks_dir(job))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let rest = name.strip_prefix(prefix)?.strip_prefix('-')?;
            let rest = rest.strip_suffix(".bin").unwrap_or(rest);
            let (k, n) = rest.split_once("-of-")?;
            Some((k.parse().ok()?, n.parse().ok()?))
        })
        .collect();
    found.sort_unstable();
    found
}

/// The one number of tasks the files of `prefix` were made by, when some are there;
/// refuses files of two numbers, or of another number than `asked`.
fn tasks_of(job: &JobDir, prefix: &'static str, asked: Option<u64>) -> Result<Option<u64>> {
    let found = listed(job, prefix);
    let mut counts: Vec<u64> = found.iter().map(|&(_, n)| n).collect();
    counts.sort_unstable();
    counts.dedup();
    match (counts.as_slice(), asked) {
        ([], _) => Ok(None),
        ([n], Some(asked)) if *n != asked => Err(Error::stage(
            job.root(),
            IngestError::TaskFilesOfOtherCount {
                phase: prefix,
                was: *n,
                now: asked,
            },
        )),
        ([n], _) => Ok(Some(*n)),
        (many, _) => Err(Error::stage(
            job.root(),
            IngestError::TaskFilesOfSeveralCounts {
                phase: prefix,
                counts: many.to_vec(),
            },
        )),
    }
}

/// The merge task's part record in `dir` when it is complete and of these inputs and options.
fn read_part(job: &JobDir, dir: &Path, prepared: &Prepared) -> Result<Option<PartRecord>> {
    let path = dir.join(PART_FILE);
    let record: PartRecord = match PART_KIND.read(&path) {
        Ok(record) => record,
        Err(StateProblem::Missing) => return Ok(None),
        Err(problem) => {
            return Err(job_error(
                job,
                format!(
                    "{}; remove {} and run its merge task again",
                    PART_KIND.describe(&path, &problem),
                    shown(job, dir)
                ),
            ))
        }
    };
    if record.options != prepared.options || record.identities != prepared.identities {
        return Err(Error::stage(
            job.root(),
            IngestError::TaskConflict {
                reason: format!("{} was made for other inputs or options", shown(job, dir)),
            },
        ));
    }
    Ok(Some(record))
}

/// The number of runs the merge reads (every one of them there), and whether the store is
/// weighted; `None` when the job's merge is done already (by a one-process ingest).
fn runs_to_merge(job: &JobDir, prepared: &Prepared) -> Result<Option<(usize, bool)>> {
    let recorded = if job.exists() {
        let manifest = Manifest::load(&job.manifest())?;
        if manifest.ingest.merge.done {
            return Ok(None);
        }
        manifest.ingest.scans
    } else {
        Vec::new()
    };
    let scans = every_scan(job, prepared, &recorded, "the merge tasks")?;
    let weighted = scans.iter().any(|s| s.weighted);
    let Some(layout) = read_layout(job)? else {
        return Err(Error::stage(job.root(), IngestError::NoSpill));
    };
    check_layout(job, &layout, prepared)?;
    let missing = missing_runs(job, &layout);
    if !missing.is_empty() {
        let missing = Missing {
            files: missing,
            found_any: true,
        };
        return Err(missing.error(job, "the merge tasks need every run", IngestPhase::Spill));
    }
    Ok(Some((layout.pieces.len(), weighted)))
}

/// Merge task `task` of `tasks`: the part of the keys in its range (see the module's doc).
pub(super) fn merge_task(
    job: &JobDir,
    prepared: &Prepared,
    (task, tasks): (u64, u64),
    stop: &mut Stop<'_>,
) -> Result<IngestTaskReport> {
    let mut report = IngestTaskReport::default();
    tasks_of(job, "merge", Some(tasks))?;
    let Some((runs, weighted)) = runs_to_merge(job, prepared)? else {
        report.reused = 1;
        return Ok(report);
    };
    let dir = part_dir(job, (task, tasks));
    if read_part(job, &dir, prepared)?.is_some() {
        report.reused = 1;
        return Ok(report);
    }
    let maps = (0..runs)
        .map(|r| MappedRecords::<PointRecord>::open(&run_path(job, r)))
        .collect::<Result<Vec<_>>>()?;
    let slices: Vec<&[PointRecord]> = maps.iter().map(MappedRecords::records).collect();
    let depth = prepared.options.depth;
    let bounds = key_bounds(&slices, tasks, depth);
    let keys = (bounds[task as usize], bounds[task as usize + 1]);
    let ranges: Vec<(usize, usize)> = slices
        .iter()
        .map(|s| {
            (
                s.partition_point(|r| r.key < keys.0),
                s.partition_point(|r| r.key < keys.1),
            )
        })
        .collect();
    let record = PartRecord {
        options: prepared.options.clone(),
        identities: prepared.identities.clone(),
        task,
        tasks,
        keys,
        first_point: ranges.iter().map(|r| r.0 as u64).sum(),
        points: ranges.iter().map(|r| (r.1 - r.0) as u64).sum(),
        colors: prepared.colors,
        weighted,
    };
    let temp = temp_path_for(&dir);
    if temp.exists() {
        std::fs::remove_dir_all(&temp).map_err(|e| Error::io(&temp, e))?;
    }
    std::fs::create_dir_all(&temp).map_err(|e| Error::io(&temp, e))?;
    merge_range(&temp, &slices, &ranges, &record)?;
    PART_KIND.write(&temp.join(PART_FILE), &record, false)?;
    if let Err(e) = std::fs::rename(&temp, &dir) {
        // Another run of this task put the same part in place first.
        let _ = std::fs::remove_dir_all(&temp);
        if read_part(job, &dir, prepared)?.is_none() {
            return Err(Error::io(&dir, e));
        }
        report.reused = 1;
        return Ok(report);
    }
    report.done = 1;
    report.points_read = record.points;
    stop.unit_done()?;
    Ok(report)
}

/// Records split into column bytes at a time.
const BATCH: usize = 1 << 12;

/// Merges the records `ranges[r]` of every run `slices[r]` by (key, run) into the columns and
/// the sample files of the levels from the split level down, in `dir`.
fn merge_range(
    dir: &Path,
    slices: &[&[PointRecord]],
    ranges: &[(usize, usize)],
    record: &PartRecord,
) -> Result<()> {
    let depth = record.options.depth;
    let split = usize::from(depth.min(SPLIT_LEVEL));
    let mut columns = ColumnFiles::open(dir, 0, record.colors, 1 << 18)?;
    let mut cascade = Cascade::fresh(dir, (depth, record.weighted), split..usize::from(depth) + 1)?;
    let mut cursors: Vec<usize> = ranges.iter().map(|r| r.0).collect();
    let mut heap = BinaryHeap::with_capacity(slices.len());
    for (r, s) in slices.iter().enumerate() {
        if cursors[r] < ranges[r].1 {
            heap.push(Reverse((s[cursors[r]].key, r)));
        }
    }
    let mut batch = Vec::with_capacity(BATCH);
    let mut bytes = ColumnBytes::default();
    let mut index = record.first_point;
    while let Some(Reverse((_, r))) = heap.pop() {
        let point = slices[r][cursors[r]];
        cursors[r] += 1;
        if cursors[r] < ranges[r].1 {
            heap.push(Reverse((slices[r][cursors[r]].key, r)));
        }
        cascade.push(index, &point)?;
        index += 1;
        batch.push(point);
        if batch.len() == BATCH {
            columns.write(&batch, &mut bytes)?;
            batch.clear();
        }
    }
    columns.write(&batch, &mut bytes)?;
    columns.flush()?;
    cascade.finish()
}

/// The `tasks + 1` bounds of the merge tasks' ranges of keys: range `K` is the keys
/// `bounds[K] .. bounds[K + 1]`, each bound the first key of a node of the split level, at
/// (or before) the point of rank `K · total / tasks` of the merged order.
fn key_bounds(slices: &[&[PointRecord]], tasks: u64, depth: u8) -> Vec<u64> {
    let total: u64 = slices.iter().map(|s| s.len() as u64).sum();
    let shift = 3 * u32::from(depth - depth.min(SPLIT_LEVEL));
    let mut bounds = vec![0u64];
    for k in 1..tasks {
        let rank = (u128::from(total) * u128::from(k) / u128::from(tasks)) as u64;
        let bound = if rank >= total {
            u64::MAX
        } else {
            (key_of_rank(slices, rank, depth) >> shift) << shift
        };
        let last = *bounds.last().unwrap_or(&0);
        bounds.push(bound.max(last));
    }
    bounds.push(u64::MAX);
    bounds
}

/// The key of the point of rank `rank` (below the total) in the merged order of `slices`:
/// the smallest key with more than `rank` points at or below it.
fn key_of_rank(slices: &[&[PointRecord]], rank: u64, depth: u8) -> u64 {
    let at_or_below = |key: u64| -> u64 {
        slices
            .iter()
            .map(|s| s.partition_point(|r| r.key <= key) as u64)
            .sum()
    };
    let (mut lo, mut hi) = (0u64, (1u64 << (3 * u32::from(depth))) - 1);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if at_or_below(mid) > rank {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

/// Every merge task's part, in task order, refusing (naming the missing ones) while some is
/// not there; `None` when no merge task has run.
fn all_parts(job: &JobDir, prepared: &Prepared, what: &str) -> Result<Option<Vec<PartRecord>>> {
    let Some(tasks) = tasks_of(job, "merge", None)? else {
        return Ok(None);
    };
    let mut parts = Vec::new();
    let mut missing = Vec::new();
    for task in 0..tasks {
        let dir = part_dir(job, (task, tasks));
        match read_part(job, &dir, prepared)? {
            Some(part) => parts.push(part),
            None => missing.push(format!(
                "{} (merge task {task} of {tasks})",
                shown(job, &dir)
            )),
        }
    }
    if !missing.is_empty() {
        let missing = Missing {
            files: missing,
            found_any: true,
        };
        return Err(missing.error(job, what, IngestPhase::Merge));
    }
    Ok(Some(parts))
}

/// A unit of the closure tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Unit {
    Level(u8),
    Columns,
}

impl Unit {
    fn name(self) -> String {
        match self {
            Unit::Level(d) => format!("level {d}"),
            Unit::Columns => "the point columns".into(),
        }
    }
}

/// The closure tasks' units in position order: the levels finest first, then the columns.
fn closure_units(depth: u8) -> Vec<Unit> {
    (0..=depth)
        .rev()
        .map(Unit::Level)
        .chain([Unit::Columns])
        .collect()
}

/// Closure task `task` of `tasks`: its levels and, at the last position, the columns.
pub(super) fn closure_task(
    job: &JobDir,
    prepared: &Prepared,
    (task, tasks): (u64, u64),
    stop: &mut Stop<'_>,
) -> Result<IngestTaskReport> {
    let mut report = IngestTaskReport::default();
    tasks_of(job, "closure", Some(tasks))?;
    let path = closure_path(job, (task, tasks));
    if CLOSURE_KIND.read::<ClosureRecord>(&path).is_ok() {
        report.reused = 1;
        return Ok(report);
    }
    let parts = match all_parts(
        job,
        prepared,
        "the closure tasks need every merge task's part",
    )? {
        Some(parts) => parts,
        None => {
            return Err(job_error(
                job,
                format!(
                    "the closure tasks need the merge tasks' parts, and no merge task has run; \
                     run them (`octosurf ingest ... --job {} --task K --tasks N --merge-tasks`) \
                     first",
                    job.root().display()
                ),
            ))
        }
    };
    let store = job.partial_store();
    std::fs::create_dir_all(&store).map_err(|e| Error::io(&store, e))?;
    let depth = prepared.options.depth;
    let mut units = Vec::new();
    for (p, unit) in closure_units(depth).into_iter().enumerate() {
        if p as u64 % tasks != task {
            continue;
        }
        units.push(unit.name());
        if unit_done(job, &parts, unit) {
            report.reused += 1;
            continue;
        }
        match unit {
            Unit::Level(d) => close_level(job, &parts, d, prepared.memory)?,
            Unit::Columns => join_columns(job, &parts)?,
        }
        report.done += 1;
        stop.unit_done()?;
    }
    let record = ClosureRecord {
        options: prepared.options.clone(),
        identities: prepared.identities.clone(),
        task,
        tasks,
        units,
    };
    CLOSURE_KIND.write(&path, &record, false)?;
    Ok(report)
}

/// True when `unit`'s files are in the store being written.
fn unit_done(job: &JobDir, parts: &[PartRecord], unit: Unit) -> bool {
    let store = job.partial_store();
    match unit {
        Unit::Level(d) => store.join(files::level(d)).is_file(),
        Unit::Columns => column_names(parts)
            .iter()
            .all(|name| store.join(name).is_file()),
    }
}

/// The point columns the parts hold.
fn column_names(parts: &[PartRecord]) -> Vec<&'static str> {
    let mut names = vec![
        files::KEYS,
        files::POSITIONS,
        files::NORMALS,
        files::SOURCES,
    ];
    if parts.first().is_some_and(|p| p.colors) {
        names.push(files::COLORS);
    }
    names
}

/// Level `d`'s sample file from the parts, then its closure into the store.
fn close_level(job: &JobDir, parts: &[PartRecord], d: u8, memory: u64) -> Result<()> {
    let samples = job.work().join(samples_name(d));
    level_samples(job, parts, d, &samples)?;
    let depth = parts.first().map_or(d, |p| p.options.depth);
    write_level(job, (depth, d), memory, &samples)
}

/// Writes level `d`'s nodes with points into `target` (under a temporary name): the parts'
/// own sample files one after the other at the split level and below, else built from the
/// split level's nodes in key order.
fn level_samples(job: &JobDir, parts: &[PartRecord], d: u8, target: &Path) -> Result<()> {
    let Some(first) = parts.first() else {
        return Ok(());
    };
    let depth = first.options.depth;
    let split = depth.min(SPLIT_LEVEL);
    let sources = |level: u8| -> Vec<PathBuf> {
        parts
            .iter()
            .map(|p| part_dir(job, (p.task, p.tasks)).join(samples_name(level)))
            .collect()
    };
    if d >= split {
        return join_files(&sources(d), target);
    }
    // The levels above the split level, built in a folder of this process's, then level d
    // renamed out of it.
    let folder = temp_path_for(&job.work().join(format!("coarse-{d:02}")));
    if folder.exists() {
        std::fs::remove_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    }
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    let built = (|| {
        let mut cascade = Cascade::fresh(&folder, (depth, first.weighted), 0..usize::from(split))?;
        for source in sources(split) {
            let nodes = MappedRecords::<NodeRecord>::open(&source)?;
            for node in nodes.records() {
                cascade.add_to_parent(usize::from(split), node)?;
            }
        }
        cascade.finish()?;
        drop(cascade);
        let built = folder.join(samples_name(d));
        std::fs::rename(&built, target).map_err(|e| Error::io(target, e))
    })();
    let _ = std::fs::remove_dir_all(&folder);
    built
}

/// The parts' columns joined into the store being written.
fn join_columns(job: &JobDir, parts: &[PartRecord]) -> Result<()> {
    let store = job.partial_store();
    for name in column_names(parts) {
        let sources: Vec<PathBuf> = parts
            .iter()
            .map(|p| part_dir(job, (p.task, p.tasks)).join(name))
            .collect();
        join_files(&sources, &store.join(name))?;
    }
    Ok(())
}

/// Writes `sources` one after the other into `target`, under a temporary name renamed into
/// place (the copy left to the kernel where it can: `copy_file_range`).
fn join_files(sources: &[PathBuf], target: &Path) -> Result<()> {
    let temp = temp_path_for(target);
    let mut out = create_temporary(&temp).map_err(|e| Error::io(&temp, e))?;
    let copied = sources.iter().try_for_each(|source| {
        let mut input = std::fs::File::open(source).map_err(|e| Error::io(source, e))?;
        std::io::copy(&mut input, &mut out)
            .map(|_| ())
            .map_err(|e| Error::io(&temp, e))
    });
    drop(out);
    if let Err(e) = copied {
        discard_temporary(&temp);
        return Err(e);
    }
    rename_temporary(&temp, target).map_err(|e| Error::io(target, e))
}

/// The finish's side: when merge tasks ran, refuses while a part (or, when closure tasks
/// ran, a closure task's record) is missing, naming it; then joins the columns and the
/// levels' sample files no closure task made, and records the merge as done (the finish's
/// closure then closes the levels not yet in the store). Returns the parts joined (0 when no
/// merge task ran).
pub(crate) fn adopt(ctx: &mut Context<'_>, prepared: &Prepared) -> Result<usize> {
    let job = ctx.job.clone();
    if ctx.manifest.ingest.merge.done || !ctx.manifest.ingest.spill.done {
        return Ok(0);
    }
    let Some(parts) = all_parts(&job, prepared, "the ingest cannot finish")? else {
        return Ok(0);
    };
    if let Some(tasks) = tasks_of(&job, "closure", None)? {
        let missing: Vec<String> = (0..tasks)
            .filter(|&k| {
                CLOSURE_KIND
                    .read::<ClosureRecord>(&closure_path(&job, (k, tasks)))
                    .is_err()
            })
            .map(|k| {
                format!(
                    "{} (closure task {k} of {tasks})",
                    shown(&job, &closure_path(&job, (k, tasks)))
                )
            })
            .collect();
        if !missing.is_empty() {
            let missing = Missing {
                files: missing,
                found_any: true,
            };
            return Err(missing.error(&job, "the ingest cannot finish", IngestPhase::Closure));
        }
    }
    let points: u64 = parts.iter().map(|p| p.points).sum();
    let spilled: u64 = ctx.manifest.ingest.spill.runs.iter().sum();
    if points != spilled {
        return Err(Error::stage(
            job.root(),
            IngestError::TaskConflict {
                reason: format!(
                    "the merge tasks' parts hold {points} points, not the {spilled} of the runs"
                ),
            },
        ));
    }
    for unit in closure_units(ctx.depth) {
        if unit_done(&job, &parts, unit) {
            continue;
        }
        match unit {
            Unit::Level(d) => level_samples(&job, &parts, d, &job.work().join(samples_name(d)))?,
            Unit::Columns => join_columns(&job, &parts)?,
        }
    }
    ctx.manifest.ingest.merge.done = true;
    ctx.unit_done()?;
    Ok(parts.len())
}

/// Of an array's tasks, how many left their file and how many there are.
pub(crate) type Saved = Option<(u64, u64)>;

/// For `info`: (merge parts saved, merge tasks) and (closure tasks finished, closure
/// tasks), each once some task of the array left its file.
pub(super) fn progress(job: &JobDir) -> (Saved, Saved) {
    let count = |prefix: &str| {
        let found = listed(job, prefix);
        let tasks = found.first()?.1;
        let saved = found.iter().filter(|&&(_, n)| n == tasks).count() as u64;
        Some((saved, tasks))
    };
    (count("merge"), count("closure"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn records(keys: &[u64]) -> Vec<PointRecord> {
        keys.iter()
            .map(|&key| PointRecord {
                key,
                ..PointRecord::default()
            })
            .collect()
    }

    #[test]
    fn key_bounds_cut_at_split_level_nodes_near_the_ranks() {
        // Depth 6: split level 5, a node of it is 8 keys.
        let a = records(&[1, 2, 9, 17, 18, 40, 41, 42]);
        let b = records(&[0, 3, 16, 33, 64, 65, 100, 200]);
        let slices = [a.as_slice(), b.as_slice()];
        let bounds = key_bounds(&slices, 4, 6);
        assert_eq!(bounds.len(), 5);
        assert_eq!((bounds[0], bounds[4]), (0, u64::MAX));
        assert!(bounds.windows(2).all(|w| w[0] <= w[1]), "{bounds:?}");
        assert!(bounds[1..4].iter().all(|b| b % 8 == 0), "{bounds:?}");
        // Ranks 4, 8, 12 of the merged keys 0 1 2 3 9 16 17 18 33 40 41 42 64 65 100 200.
        assert_eq!(&bounds[1..4], &[8, 32, 64]);
        assert_eq!(key_of_rank(&slices, 0, 6), 0);
        assert_eq!(key_of_rank(&slices, 15, 6), 200);
    }
}
