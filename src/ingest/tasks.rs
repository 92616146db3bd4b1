//! The ingest as the tasks of cluster array jobs on a shared job directory: a first array of
//! scan tasks (input `I` by task `I mod N`), a second of spill tasks (piece `R` of the
//! inputs by task `R mod N`), optionally the merge and closure tasks of `merge_tasks`, and a
//! finish (`ingest` without tasks: the merge and the per-level closure, where no task made
//! them) that adopts the tasks' files and refuses, naming them, while some are missing.
//!
//! ```text
//! DIR/work/tasks/scan-IIIIII.bin   input I's scan (with its identity and confidence option)
//! DIR/work/tasks/pieces.bin        the spill's pieces: (input, first point, points) each,
//!                                  made once by the first spill task (created exclusively)
//! DIR/work/run-RRRRRR.bin          piece R's sorted run, under the merge's own name
//! ```
//!
//! Tasks take the job's shared lock, never write the manifest, and write each file under a
//! temporary name, flushed, then renamed (the pieces' record by a hard link, so the first
//! writer wins and every task reads the same one). A piece is a stretch of one input, the
//! pieces in input order: merged by (key, run index), their runs give the order of the
//! one-process spill, so the store is the same bytes. A task rerun after a kill redoes only
//! its files that are missing; a task of a finished ingest does nothing. Inputs without
//! normals are read through their companions in `DIR/normals/`, each made by the scan task
//! of its input (`normals::prepare_inputs_task`, called by the front end before the task).
//! `task_progress` tells `info` which task files are saved and which are missing.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::core::PointChunk;
use crate::error::{Error, IngestError, Result};
use crate::ingest::sort::bucket_sort_by_key;
use crate::ingest::spill::{extend_records, run_capacity, skip};
use crate::ingest::weights::column_of;
use crate::ingest::{scan, Inputs, Prepared, READ_CHUNK};
use crate::job::manifest::{Confidence, InputScan, Manifest};
use crate::job::state::{StateKind, StateProblem};
use crate::job::{InputIdentity, JobDir, JobOptions};
use crate::octree::record::PointRecord;

/// Which array of the ingest a task belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IngestPhase {
    /// Pass 1: the inputs `I` with `I mod N = K`.
    Scan,
    /// Pass 2: the pieces `R` with `R mod N = K` (every input must be scanned).
    Spill,
    /// Pass 3: the merge of range `K` of `N` of the keys of every run (every run must be
    /// spilled; see `merge_tasks`).
    Merge,
    /// Pass 4: the levels' closure (the finest level at position 0, then coarser ones) and
    /// the joining of the point columns (the last position), positions `P mod N = K`
    /// (every merge task's part must be there; see `merge_tasks`).
    Closure,
}

impl IngestPhase {
    /// The phase in words, for messages.
    pub fn name(self) -> &'static str {
        match self {
            IngestPhase::Scan => "scan",
            IngestPhase::Spill => "spill",
            IngestPhase::Merge => "merge",
            IngestPhase::Closure => "closure",
        }
    }
}

/// What one ingest task did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct IngestTaskReport {
    /// Units (inputs scanned, pieces spilled) this task made now.
    pub done: u64,
    /// Its units whose files an earlier run left (kept as they are).
    pub reused: u64,
    /// Points read by this run (the points skipped to reach a piece included).
    pub points_read: u64,
    /// The ingest was finished already: nothing to do.
    pub finished: bool,
}

/// Fewest points per spill piece (unless an input is smaller).
pub const MIN_PIECE: u64 = 4096;

/// A scan task's file: the scan and what it was made of.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct ScanRecord {
    identity: InputIdentity,
    confidence: Confidence,
    /// The number of scan tasks of the array that made it.
    tasks: u64,
    /// The number of inputs of the ingest (so that `info` can name the missing ones).
    inputs: u64,
    scan: InputScan,
}

const SCAN_KIND: StateKind = StateKind {
    magic: *b"OSTSCAN1",
    version: 2,
    what: "ingest scan task record",
};

/// One stretch of one input, sorted into one run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Piece {
    /// The input.
    pub input: u32,
    /// Its first point (kept or not) in the piece.
    pub first: u64,
    /// Points (kept or not) in the piece.
    pub points: u64,
}

/// The spill's pieces, fixed by the first spill task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct PieceLayout {
    options: JobOptions,
    identities: Vec<InputIdentity>,
    /// The number of spill tasks the pieces are dealt to.
    tasks: u64,
    pub(super) pieces: Vec<Piece>,
}

const PIECES_KIND: StateKind = StateKind {
    magic: *b"OSTPIECE",
    version: 1,
    what: "ingest spill task pieces",
};

/// Paths of the task files.
pub(super) fn tasks_dir(job: &JobDir) -> PathBuf {
    job.work().join("tasks")
}

fn scan_path(job: &JobDir, input: usize) -> PathBuf {
    tasks_dir(job).join(format!("scan-{input:06}.bin"))
}

fn pieces_path(job: &JobDir) -> PathBuf {
    tasks_dir(job).join("pieces.bin")
}

pub(super) fn run_path(job: &JobDir, piece: usize) -> PathBuf {
    job.ingest_run(piece)
}

/// The job's folder relative name of a task file, for messages.
pub(super) fn shown(job: &JobDir, path: &Path) -> String {
    path.strip_prefix(job.root())
        .unwrap_or(path)
        .display()
        .to_string()
}

/// What every task of `tasks` does first (the caller, `ingest::ingest_task`, then runs task
/// `task` of its phase here or in `merge_tasks`, holding the job's lock, shared with the
/// other tasks): checks the task against the job and makes the tasks' folder. `None` when
/// the ingest is finished (the task has nothing to do).
///
/// # Errors
/// `Error::InvalidArgument` unless `task < tasks`; the stage error (`IngestError`) when the
/// job was made of other inputs or options; `Error::Io` from the folder.
pub(super) fn open_task(
    dir: &Path,
    prepared: &Prepared,
    (task, tasks): (u64, u64),
) -> Result<Option<JobDir>> {
    crate::job::check_task(task, tasks)?;
    let job = JobDir::new(dir);
    if job.exists() {
        let manifest = Manifest::load(&job.manifest())?;
        if let Some(difference) =
            super::differences(&manifest, &prepared.options, &prepared.identities)
        {
            return Err(Error::stage(job.root(), as_task(difference)));
        }
        if manifest.ingest.finished {
            return Ok(None);
        }
    }
    let folder = tasks_dir(&job);
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    super::mark_work_format(&job)?;
    Ok(Some(job))
}

/// Counts units and stops as if killed where a test asks.
pub(super) struct Stop<'a> {
    after: Option<u64>,
    units: u64,
    job: &'a JobDir,
}

impl<'a> Stop<'a> {
    /// Stops a task of `job` after `after` units (for tests), or never.
    pub(super) fn new(job: &'a JobDir, after: Option<u64>) -> Stop<'a> {
        Stop {
            after,
            units: 0,
            job,
        }
    }
}

impl Stop<'_> {
    pub(super) fn unit_done(&mut self) -> Result<()> {
        self.units += 1;
        if self.after == Some(self.units) {
            return Err(job_error(
                self.job,
                format!("stopped after {} units as asked", self.units),
            ));
        }
        Ok(())
    }
}

/// A difference between the job and a task, as the task says it: a task never removes the
/// other tasks' files, so it asks for an ingest with force, not as a task.
fn as_task(difference: IngestError) -> IngestError {
    match difference {
        IngestError::OptionChanged { option, was, now } => IngestError::TaskOptionChanged {
            file: None,
            option,
            was,
            now,
        },
        IngestError::InputsChanged { difference } => {
            IngestError::TaskConflict { reason: difference }
        }
        other => other,
    }
}

pub(super) fn job_error(job: &JobDir, message: String) -> Error {
    Error::Job {
        path: job.root().to_path_buf(),
        message,
    }
}

/// Scans the inputs `task mod tasks` whose scan file is missing.
pub(super) fn scan_task(
    job: &JobDir,
    inputs: &dyn Inputs,
    prepared: &Prepared,
    task: u64,
    tasks: u64,
    stop: &mut Stop<'_>,
) -> Result<IngestTaskReport> {
    let mut report = IngestTaskReport::default();
    for input in (0..inputs.len()).filter(|&i| i as u64 % tasks == task) {
        let path = scan_path(job, input);
        if read_scan(job, &path, prepared, input)?.is_some() {
            report.reused += 1;
            continue;
        }
        let mut source = inputs.open(input)?;
        let name = inputs.name(input);
        let column = prepared.weight_columns[input];
        let found = scan::scan_weighted_source(source.as_mut(), column, &name, &|_| {})?;
        report.points_read += found.points;
        let record = ScanRecord {
            identity: prepared.identities[input].clone(),
            confidence: prepared.options.confidence.clone(),
            tasks,
            inputs: inputs.len() as u64,
            scan: found,
        };
        SCAN_KIND.write(&path, &record, true)?;
        report.done += 1;
        stop.unit_done()?;
    }
    Ok(report)
}

/// The scan in `path` when it is there and was made of input `input` as `prepared` says
/// (a record of another file or another confidence is an error).
fn read_scan(
    job: &JobDir,
    path: &Path,
    prepared: &Prepared,
    input: usize,
) -> Result<Option<ScanRecord>> {
    let record: ScanRecord = match SCAN_KIND.read(path) {
        Ok(record) => record,
        Err(StateProblem::Missing) => return Ok(None),
        // A damaged record is made again.
        Err(StateProblem::Damaged(_) | StateProblem::OtherVersion(_)) => return Ok(None),
    };
    if let Some(difference) = record.identity.difference(&prepared.identities[input]) {
        return Err(Error::stage(
            job.root(),
            IngestError::TaskConflict {
                reason: format!("{}: {difference} since its scan task ran", shown(job, path)),
            },
        ));
    }
    if record.confidence != prepared.options.confidence {
        return Err(Error::stage(
            job.root(),
            IngestError::TaskOptionChanged {
                file: Some(shown(job, path)),
                option: "confidence",
                was: record.confidence.to_string(),
                now: prepared.options.confidence.to_string(),
            },
        ));
    }
    Ok(Some(record))
}

/// Every input's scan: from the manifest where an earlier one-process run recorded it, else
/// from the scan tasks' files; the missing ones named in the error.
pub(super) fn all_scans(
    job: &JobDir,
    prepared: &Prepared,
    recorded: &[Option<InputScan>],
) -> Result<std::result::Result<Vec<InputScan>, Missing>> {
    let mut scans = Vec::with_capacity(prepared.identities.len());
    let mut missing = Vec::new();
    let mut tasks = None;
    for input in 0..prepared.identities.len() {
        if let Some(Some(scan)) = recorded.get(input) {
            scans.push(scan.clone());
            continue;
        }
        let path = scan_path(job, input);
        match read_scan(job, &path, prepared, input)? {
            Some(record) => {
                tasks = Some(record.tasks);
                scans.push(record.scan);
            }
            None => missing.push(input),
        }
    }
    if missing.is_empty() {
        return Ok(Ok(scans));
    }
    Ok(Err(Missing {
        files: missing
            .into_iter()
            .map(|input| missing_scan(job, input, tasks))
            .collect(),
        found_any: tasks.is_some(),
    }))
}

/// Every input's scan ([`all_scans`]) for `who` (the tasks of a later pass), refusing while
/// some is missing.
pub(super) fn every_scan(
    job: &JobDir,
    prepared: &Prepared,
    recorded: &[Option<InputScan>],
    who: &str,
) -> Result<Vec<InputScan>> {
    all_scans(job, prepared, recorded)?.map_err(|missing| {
        missing.error(
            job,
            &format!("{who} need every input scanned"),
            IngestPhase::Scan,
        )
    })
}

/// Input `input`'s missing scan file and the task that makes it (of `tasks`, when a scan
/// file says how many), in words.
fn missing_scan(job: &JobDir, input: usize, tasks: Option<u64>) -> String {
    let by = match tasks {
        Some(n) => format!("scan task {} of {n}", input as u64 % n.max(1)),
        None => format!("the scan task of input {input}"),
    };
    format!("{} ({by})", shown(job, &scan_path(job, input)))
}

/// The runs of `layout` that are missing, each with the spill task that makes it, in words.
pub(super) fn missing_runs(job: &JobDir, layout: &PieceLayout) -> Vec<String> {
    (0..layout.pieces.len())
        .filter(|&r| !run_path(job, r).is_file())
        .map(|r| {
            format!(
                "{} (spill task {} of {})",
                shown(job, &run_path(job, r)),
                r as u64 % layout.tasks.max(1),
                layout.tasks
            )
        })
        .collect()
}

/// Task files a step needs that are not there, in words.
pub(super) struct Missing {
    pub(super) files: Vec<String>,
    /// Some file of the same kind is there (so tasks were run).
    pub(super) found_any: bool,
}

impl Missing {
    /// The error of step `step` refused while these files, which `phase`'s tasks make, are
    /// missing.
    pub(super) fn error(self, job: &JobDir, step: &str, phase: IngestPhase) -> Error {
        let (step, files) = (step.to_string(), self.files);
        let reason = match phase {
            IngestPhase::Scan => IngestError::ScansMissing { step, files },
            IngestPhase::Spill => IngestError::RunsMissing { step, files },
            IngestPhase::Merge => IngestError::PartsMissing { step, files },
            IngestPhase::Closure => IngestError::ClosuresMissing { step, files },
        };
        Error::stage(job.root(), reason)
    }
}

/// Spills the pieces `task mod tasks` whose run is missing.
pub(super) fn spill_task(
    job: &JobDir,
    inputs: &dyn Inputs,
    prepared: &Prepared,
    task: u64,
    tasks: u64,
    stop: &mut Stop<'_>,
) -> Result<IngestTaskReport> {
    let recorded = if job.exists() {
        Manifest::load(&job.manifest())?.ingest.scans
    } else {
        Vec::new()
    };
    let scans = every_scan(job, prepared, &recorded, "the spill tasks")?;
    let layout = pieces_for(job, prepared, &scans, tasks)?;
    let frame = scan::frame_of(&scans);
    let depth = prepared.options.depth;
    let mut report = IngestTaskReport::default();
    let mut records: Vec<PointRecord> = Vec::new();
    let mut scratch = Vec::new();
    for (r, piece) in layout.pieces.iter().enumerate() {
        if r as u64 % tasks != task {
            continue;
        }
        let path = run_path(job, r);
        if path.is_file() {
            report.reused += 1;
            continue;
        }
        let input = piece.input as usize;
        let mut source = inputs.open(input)?;
        let name = inputs.name(input);
        skip(source.as_mut(), piece.first, &name)?;
        records.clear();
        let mut chunk = PointChunk::default();
        let mut left = piece.points;
        while left > 0 {
            let got = source.read_chunk(&mut chunk, (left as usize).min(READ_CHUNK))?;
            if got == 0 {
                return Err(Error::format(
                    &name,
                    format!(
                        "holds fewer points than the {} its scan counted; was it changed during the ingest?",
                        scans[input].points
                    ),
                ));
            }
            left -= got as u64;
            let weights = column_of(&chunk, prepared.weight_columns[input], &name)?;
            extend_records(&mut records, &chunk, weights, &frame, input as u16, depth);
        }
        report.points_read += piece.first + piece.points;
        bucket_sort_by_key(&mut records, &mut scratch, 3 * u32::from(depth), |r| r.key);
        write_synced(&path, bytemuck::cast_slice(&records))?;
        report.done += 1;
        stop.unit_done()?;
    }
    Ok(report)
}

/// The pieces recorded in the job, or (by the first spill task) the pieces of `scans` for
/// `tasks` tasks, recorded now.
fn pieces_for(
    job: &JobDir,
    prepared: &Prepared,
    scans: &[InputScan],
    tasks: u64,
) -> Result<PieceLayout> {
    let path = pieces_path(job);
    if !path.is_file() {
        let layout = PieceLayout {
            options: prepared.options.clone(),
            identities: prepared.identities.clone(),
            tasks,
            pieces: lay_out(scans, tasks, prepared.memory),
        };
        let bytes = PIECES_KIND.encode(&path, &layout)?;
        create_exclusively(&path, &bytes)?;
    }
    let layout = read_layout(job)?
        .ok_or_else(|| job_error(job, format!("{} vanished while read", shown(job, &path))))?;
    check_layout(job, &layout, prepared)?;
    if layout.tasks != tasks {
        return Err(Error::stage(
            job.root(),
            IngestError::PiecesDealtOtherwise {
                was: layout.tasks,
                now: tasks,
            },
        ));
    }
    Ok(layout)
}

/// The recorded pieces (`None` when no spill task has run).
pub(super) fn read_layout(job: &JobDir) -> Result<Option<PieceLayout>> {
    let path = pieces_path(job);
    match PIECES_KIND.read(&path) {
        Ok(layout) => Ok(Some(layout)),
        Err(StateProblem::Missing) => Ok(None),
        Err(problem) => Err(Error::stage(
            job.root(),
            IngestError::TaskConflict {
                reason: PIECES_KIND.describe(&path, &problem),
            },
        )),
    }
}

/// Refuses pieces laid out for other inputs or options.
pub(super) fn check_layout(job: &JobDir, layout: &PieceLayout, prepared: &Prepared) -> Result<()> {
    let same = layout.options == prepared.options && layout.identities == prepared.identities;
    if same {
        return Ok(());
    }
    Err(Error::stage(
        job.root(),
        IngestError::TaskConflict {
            reason: format!(
                "{} was made for other inputs or options (depth {}, confidence {})",
                shown(job, &pieces_path(job)),
                layout.options.depth,
                layout.options.confidence
            ),
        },
    ))
}

/// The pieces of the scanned inputs for `tasks` tasks: each input cut in order into pieces
/// of `ceil(all points / tasks)` points (at least `MIN_PIECE`, at most what a run of the
/// budget `memory` holds).
pub fn lay_out(scans: &[InputScan], tasks: u64, memory: u64) -> Vec<Piece> {
    let total: u64 = scans.iter().map(|s| s.points).sum();
    let size = total
        .div_ceil(tasks.max(1))
        .max(MIN_PIECE)
        .min(run_capacity(memory) as u64)
        .max(1);
    let mut pieces = Vec::new();
    for (input, scan) in scans.iter().enumerate() {
        let mut first = 0;
        while first < scan.points {
            let points = size.min(scan.points - first);
            pieces.push(Piece {
                input: input as u32,
                first,
                points,
            });
            first += points;
        }
    }
    pieces
}

/// Writes `bytes` to `path` through a flushed temporary and a rename.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = crate::io::atomic::AtomicFile::create(path)?;
    file.write_all(bytes)?;
    file.commit()
}

/// Makes `path` hold `bytes` unless it exists already (then it is left as it is): a flushed
/// temporary hard-linked to the name, which fails when another process made it first.
fn create_exclusively(path: &Path, bytes: &[u8]) -> Result<()> {
    let temp = crate::io::atomic::temp_path_for(path);
    {
        let mut file = std::fs::File::create(&temp).map_err(|e| Error::io(&temp, e))?;
        std::io::Write::write_all(&mut file, bytes).map_err(|e| Error::io(&temp, e))?;
        file.sync_all().map_err(|e| Error::io(&temp, e))?;
    }
    let linked = std::fs::hard_link(&temp, path);
    let _ = std::fs::remove_file(&temp);
    match linked {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// What the finish adopted from the tasks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Adopted {
    pub scans: usize,
    pub runs: usize,
    /// Merge tasks' parts joined (0 when no merge task ran).
    pub merge_parts: usize,
}

/// The finish's side: records the scan tasks' scans and, when spill tasks ran, their runs in
/// the manifest of `ctx` (saved), refusing while some task file is missing. Nothing to do
/// for a job no task ran on.
pub(crate) fn adopt(ctx: &mut super::Context<'_>, prepared: &Prepared) -> Result<Adopted> {
    let job = ctx.job.clone();
    if !tasks_dir(&job).is_dir() {
        return Ok(Adopted::default());
    }
    let mut adopted = Adopted::default();
    let recorded = ctx.manifest.ingest.scans.clone();
    if recorded.iter().any(Option::is_none) {
        match all_scans(&job, prepared, &recorded)? {
            Ok(scans) => {
                adopted.scans = recorded.iter().filter(|s| s.is_none()).count();
                ctx.manifest.ingest.scans = scans.into_iter().map(Some).collect();
                ctx.unit_done()?;
            }
            Err(missing) if missing.found_any => {
                return Err(missing.error(&job, "the ingest cannot finish", IngestPhase::Scan));
            }
            // No scan task ran: the finish scans itself.
            Err(_) => return Ok(adopted),
        }
    }
    if ctx.manifest.ingest.spill.done {
        return Ok(adopted);
    }
    let Some(layout) = read_layout(&job)? else {
        return Ok(adopted);
    };
    check_layout(&job, &layout, prepared)?;
    let missing = missing_runs(&job, &layout);
    if !missing.is_empty() {
        let missing = Missing {
            files: missing,
            found_any: true,
        };
        return Err(missing.error(&job, "the ingest cannot finish", IngestPhase::Spill));
    }
    let record = std::mem::size_of::<PointRecord>() as u64;
    let runs = (0..layout.pieces.len())
        .map(|r| {
            let path = run_path(&job, r);
            let len = std::fs::metadata(&path)
                .map_err(|e| Error::io(&path, e))?
                .len();
            if len % record != 0 {
                return Err(job_error(
                    &job,
                    format!(
                        "{} is not whole records; remove it and run its spill task again",
                        shown(&job, &path)
                    ),
                ));
            }
            Ok(len / record)
        })
        .collect::<Result<Vec<u64>>>()?;
    let kept: u64 = ctx.scans().iter().map(InputScan::kept).sum();
    let spilled: u64 = runs.iter().sum();
    if spilled != kept {
        return Err(Error::stage(
            job.root(),
            IngestError::InputsChanged {
                difference: format!(
                    "the spill tasks' runs hold {spilled} points, not the {kept} the scans kept \
                     (were the inputs changed during the ingest?)"
                ),
            },
        ));
    }
    adopted.runs = runs.len();
    let spill = &mut ctx.manifest.ingest.spill;
    spill.runs = runs;
    spill.input = ctx.inputs.len() as u32;
    spill.consumed = 0;
    spill.done = true;
    ctx.unit_done()?;
    Ok(adopted)
}

/// The ingest tasks' files, saved and missing, for `info`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(crate) struct TaskProgress {
    /// Inputs whose scan task file is saved, and the inputs in all (`None`: no scan file
    /// says).
    pub scans: (u64, Option<u64>),
    /// The missing scan files, each with the task that makes it.
    pub missing_scans: Vec<String>,
    /// Once the pieces are laid out: runs saved and pieces in all.
    pub runs: Option<(u64, u64)>,
    /// The missing runs, each with the task that makes it.
    pub missing_runs: Vec<String>,
    /// Once a merge task ran: its array's parts saved, and its tasks.
    pub merge_parts: Option<(u64, u64)>,
    /// Once a closure task finished: its array's tasks finished, and its tasks.
    pub closure_tasks: Option<(u64, u64)>,
}

/// The progress of the ingest's scan and spill tasks in job `job` (`ingest::task_progress`
/// adds the merge and closure tasks'); `None` when no task ran there.
pub(crate) fn task_progress(job: &JobDir) -> Option<TaskProgress> {
    if !any_task_files(job) {
        return None;
    }
    let mut progress = TaskProgress::default();
    let found: Vec<usize> = std::fs::read_dir(tasks_dir(job))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix("scan-")?
                .strip_suffix(".bin")?
                .parse()
                .ok()
        })
        .collect();
    let record = found
        .iter()
        .find_map(|&i| SCAN_KIND.read::<ScanRecord>(&scan_path(job, i)).ok());
    let inputs = record.as_ref().map(|r| r.inputs);
    let scanned = found
        .iter()
        .filter(|&&i| inputs.map_or(true, |n| (i as u64) < n))
        .count() as u64;
    progress.scans = (scanned, inputs);
    if let Some(record) = &record {
        progress.missing_scans = (0..record.inputs as usize)
            .filter(|i| !found.contains(i))
            .map(|i| missing_scan(job, i, Some(record.tasks)))
            .collect();
    }
    if let Ok(Some(layout)) = read_layout(job) {
        let pieces = layout.pieces.len();
        progress.missing_runs = missing_runs(job, &layout);
        let saved = (pieces - progress.missing_runs.len()) as u64;
        progress.runs = Some((saved, pieces as u64));
    }
    Some(progress)
}

/// True when some task file of the ingest is in the job (so a manifest without scans is not
/// a run that never started).
pub(crate) fn any_task_files(job: &JobDir) -> bool {
    std::fs::read_dir(tasks_dir(job))
        .map(|mut entries| entries.next().is_some())
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::Aabb;

    fn scan(points: u64) -> InputScan {
        InputScan {
            points,
            bad_positions: 0,
            bad_normals: 0,
            zero_weights: 0,
            weighted: false,
            bounds: Aabb::EMPTY,
        }
    }

    #[test]
    fn pieces_cover_every_input_in_order_and_are_dealt_evenly() {
        let scans = [scan(100_000), scan(0), scan(30_001)];
        let pieces = lay_out(&scans, 4, 1 << 30);
        let size = 130_001_u64.div_ceil(4);
        let mut next = [0_u64; 3];
        for p in &pieces {
            assert_eq!(
                p.first, next[p.input as usize],
                "{p:?} follows the one before"
            );
            assert!(p.points <= size && p.points > 0, "{p:?}");
            next[p.input as usize] += p.points;
        }
        assert_eq!(next, [100_000, 0, 30_001]);
        assert!(pieces.len() >= 4, "{} pieces for 4 tasks", pieces.len());
    }

    #[test]
    fn pieces_are_at_most_a_run_of_the_budget() {
        let pieces = lay_out(&[scan(10_000_000)], 2, 64 << 20);
        let cap = run_capacity(64 << 20) as u64;
        assert!(pieces.iter().all(|p| p.points <= cap));
        assert_eq!(pieces.iter().map(|p| p.points).sum::<u64>(), 10_000_000);
    }
}
