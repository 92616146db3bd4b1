//! Ingest: stream the input clouds into the job's on-disk adaptive octree store
//! (`crate::octree::store`) under a memory budget, resumably.
//!
//! Four passes, each split into units of work recorded in the job manifest after they
//! complete (see `crate::job`): (1) `scan` each input (counts, invalid points, bounds);
//! (2) `spill` normalised, keyed points as sorted runs sized from the budget; (3) `merge` the
//! runs into the point columns and the per-level nodes holding points, with checkpoints;
//! (4) `closure`: each level with the neighbourhoods of its nodes and their siblings.
//! Then the header is written and `octree.partial/` renamed to `octree/`. A killed run
//! continues from its last unit and produces the same bytes; the result equals
//! `octree::build::write_store`'s.
//!
//! Weights: each point may carry a sample weight (`--confidence`, see `weights`); when some
//! kept point weighs other than 1 the store is weighted (normals `n̂ · w`, node weight sums
//! `Σ w`), else its bytes are those of a store without weights.
//!
//! Colours: when some input has colours, every record carries one (`NO_COLOR` grey for
//! inputs without) and the merge writes the optional `points.rgb` column as well.
//!
//! This module does not parse files (inputs come as `PointSource`s) and does not own the
//! store layout.

pub(crate) mod closure;
pub(crate) mod files;
pub(crate) mod inputs;
mod mapped;
pub(crate) mod merge;
pub(crate) mod merge_tasks;
pub(crate) mod scan;
pub(crate) mod sort;
pub(crate) mod spill;
pub(crate) mod tasks;
pub(crate) mod weights;

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::error::{Error, IngestError, Result};
use crate::io::atomic::AtomicFile;
use crate::job::manifest::InputScan;
use crate::job::{IngestState, JobDir, JobLock, JobOptions, Manifest};
use crate::memory::{self, PeakSampler};
use crate::octree::flush::{self, FlushState, SyncPolicy};
use crate::octree::record::{check_depth, Frame};
use crate::octree::store::{files as store_files, outdated_version, STORE_VERSION};
use crate::octree::writer::header_bytes;

pub use crate::job::manifest::Confidence;
pub use inputs::{FileInputs, Inputs, SourceInputs, SyntheticSphere};
pub use tasks::{IngestPhase, IngestTaskReport};

/// Points asked of a source per read.
pub const READ_CHUNK: usize = 1 << 14;
/// Default finest depth.
pub const DEFAULT_DEPTH: u8 = 10;

/// What to build and with which resources.
#[derive(Clone, Debug)]
pub struct IngestParams {
    /// Finest depth `D` (at most `octree::record::MAX_BUILD_DEPTH`).
    pub depth: u8,
    /// Memory budget in bytes for the passes' buffers.
    pub memory: u64,
    /// Discard an existing job in the folder and start over.
    pub force: bool,
    /// Where each point's sample weight comes from (see `weights`).
    pub confidence: Confidence,
}

impl Default for IngestParams {
    fn default() -> Self {
        IngestParams {
            depth: DEFAULT_DEPTH,
            memory: memory::default_budget(),
            force: false,
            confidence: Confidence::Auto,
        }
    }
}

/// Hooks for tests and benchmarks: stop after some units as if killed, checkpoint the merge
/// more often or cut its in-memory pieces smaller, skip the final fsync.
#[derive(Clone, Debug, Default)]
pub struct Control {
    /// Fail with `Error::Job` right after this many units complete in this call.
    pub stop_after_units: Option<u64>,
    /// Merge checkpoint interval in points (default `merge::CHECKPOINT_POINTS`).
    pub merge_checkpoint_points: Option<u64>,
    /// Points per piece of the in-memory merge (default `merge::PIECE_POINTS`; small
    /// pieces let a test cloud cross many piece borders).
    pub merge_piece_points: Option<usize>,
    /// When the finished store is flushed to stable storage (see `octree::flush`).
    pub sync: SyncPolicy,
}

/// What an ingest did, also written to `DIR/stats.json` under `"ingest"`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IngestReport {
    /// Points read from all inputs.
    pub points_in: u64,
    /// Points stored.
    pub points_kept: u64,
    /// Points dropped for a NaN or infinite coordinate.
    pub dropped_bad_positions: u64,
    /// Points dropped for a zero-length or non-finite normal.
    pub dropped_bad_normals: u64,
    /// Points dropped for a zero weight.
    pub dropped_zero_weights: u64,
    /// Per input: the vertex property its points were weighted by (`None`: weight 1).
    pub weight_properties: Vec<Option<String>>,
    /// The store's normals carry the weights (some kept point weighs other than 1).
    pub weighted: bool,
    /// Nodes per level.
    pub nodes_per_level: Vec<u64>,
    /// Sorted runs spilled (1 when the cloud was sorted in memory without run files).
    pub runs: u64,
    /// Wall seconds over all runs of this job's ingest.
    pub wall_seconds: f64,
    /// CPU seconds (user + system) over all runs of this job's ingest.
    pub cpu_seconds: f64,
    /// Peak anonymous memory (sampled `RssAnon`), largest over all runs, in bytes.
    pub peak_rss_anon: u64,
    /// `VmHWM` of the last run, in bytes (includes file-backed pages).
    pub vm_hwm: u64,
    /// Bytes the last run's process read from and wrote to storage so far
    /// (`memory::IoCounters`: memory-map faults included, page-cache hits not).
    #[serde(default)]
    pub io: memory::IoCounters,
    /// The budget of the last run, in bytes.
    pub memory_budget: u64,
    /// Wall seconds of each pass in the last run (0 for a pass done by an earlier run).
    pub pass_seconds: PassSeconds,
    /// Set when this run threw away the job's earlier ingest work (why, in words) and started
    /// over: the machine restarted before the work reached the disk, or the finished store
    /// is of an older format than this build writes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rebuilt_after_restart: Option<String>,
}

/// Wall seconds per pass.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PassSeconds {
    /// Pass 1: counts and bounds.
    pub scan: f64,
    /// Pass 2: sorted runs.
    pub spill: f64,
    /// Of `spill`, for a cloud sorted in memory: reading, keying and sorting it (the rest
    /// is its merge into the columns and nodes); 0 when runs were spilled.
    pub spill_sort: f64,
    /// Pass 3: point columns and per-level samples.
    pub merge: f64,
    /// Pass 4: level files with their neighbour closure.
    pub levels: f64,
}

/// Runs `f`, returning its wall seconds.
fn timed(f: impl FnOnce() -> Result<()>) -> Result<f64> {
    let start = Instant::now();
    f()?;
    Ok(start.elapsed().as_secs_f64())
}

/// How a call to `ingest` ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// The store was built (or its build finished) by this call.
    Built(Box<IngestReport>),
    /// The job was already complete with these inputs and options; nothing was done.
    AlreadyDone,
}

/// The state one call works with.
pub(crate) struct Context<'a> {
    pub job: JobDir,
    pub inputs: &'a dyn Inputs,
    pub manifest: Manifest,
    pub depth: u8,
    pub memory: u64,
    pub control: &'a Control,
    /// Some input has colours: the store gets the `points.rgb` column.
    pub colors: bool,
    /// Per input: the index in its schema's extras of its weight property (see `weights`).
    pub weight_columns: Vec<Option<usize>>,
    /// Per input: the name of that property.
    pub weight_properties: Vec<Option<String>>,
    /// The store is weighted (known once every input is scanned).
    pub weighted: bool,
    /// Wall seconds the in-memory spill took to read and sort the cloud (see `PassSeconds`).
    pub sort_seconds: f64,
    units: u64,
    started: Instant,
    cpu_at_start: f64,
    base_wall: f64,
    base_cpu: f64,
}

impl Context<'_> {
    /// Records a completed unit: saves the manifest (with times so far).
    pub fn unit_done(&mut self) -> Result<()> {
        self.manifest.ingest.wall_seconds = self.base_wall + self.started.elapsed().as_secs_f64();
        self.manifest.ingest.cpu_seconds =
            self.base_cpu + memory::cpu_seconds() - self.cpu_at_start;
        if self.manifest.ingest.finished && self.control.sync == SyncPolicy::Now {
            self.manifest.save_synced(&self.job.manifest())?;
        } else {
            self.manifest.save(&self.job.manifest())?;
        }
        self.units += 1;
        if self.control.stop_after_units == Some(self.units) {
            return Err(Error::Job {
                path: self.job.root().to_path_buf(),
                message: format!("stopped after {} units as asked", self.units),
            });
        }
        Ok(())
    }

    /// The scans (all done once pass 1 is).
    pub fn scans(&self) -> Vec<InputScan> {
        self.manifest
            .ingest
            .scans
            .iter()
            .flatten()
            .cloned()
            .collect()
    }

    /// Points (kept or not) in inputs before `input`.
    pub fn consumed_before(&self, input: usize) -> u64 {
        self.manifest
            .ingest
            .scans
            .iter()
            .take(input)
            .flatten()
            .map(|s| s.points)
            .sum()
    }

    /// True when some scanned input has a kept point of weight other than 1.
    pub fn scans_weighted(&self) -> bool {
        self.scans().iter().any(|s| s.weighted)
    }

    /// The unit-cube frame of all inputs.
    pub fn frame(&self) -> Frame {
        scan::frame_of(&self.scans())
    }
}

/// Ingests `inputs` into the job at `dir` (created if missing), or continues it.
///
/// # Errors
/// `Error::InvalidArgument` for a bad depth or no input; `Error::Job` when `dir` holds a
/// job with other inputs or options (naming what differs; `force` starts over), holds
/// something else, or is in use; `Error::Unsupported` for an input without normals; any
/// read or write error of the inputs or the job's files; `Error::Unsupported` for an input
/// without the property `params.confidence` names, `Error::Element` naming the input and
/// the point for a negative, NaN or too large weight.
pub fn ingest(
    dir: &Path,
    inputs: &dyn Inputs,
    params: &IngestParams,
    control: &Control,
) -> Result<Outcome> {
    check_request(inputs, params)?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let lock = JobDir::new(dir).lock()?;
    ingest_locked(&lock, dir, inputs, params, control)
}

/// The checks made before touching the job: the depth and the number of inputs.
fn check_request(inputs: &dyn Inputs, params: &IngestParams) -> Result<()> {
    check_depth(params.depth)?;
    if inputs.is_empty() {
        return Err(Error::InvalidArgument("no input to ingest".into()));
    }
    if inputs.len() > usize::from(u16::MAX) + 1 {
        return Err(Error::InvalidArgument(format!(
            "{} inputs; at most 65536 are supported",
            inputs.len()
        )));
    }
    Ok(())
}

/// What the inputs and options say before any pass: the job's options and the inputs'
/// identities, whether some input has colours, and each input's weight property.
pub(crate) struct Prepared {
    pub options: JobOptions,
    pub identities: Vec<crate::job::InputIdentity>,
    pub colors: bool,
    pub weight_columns: Vec<Option<usize>>,
    pub weight_properties: Vec<Option<String>>,
    pub memory: u64,
}

impl Prepared {
    /// Opens every input's header: refuses one without normals or without the weight
    /// property `params.confidence` names.
    fn of(inputs: &dyn Inputs, params: &IngestParams) -> Result<Prepared> {
        Prepared::of_some(inputs, params, &|_| true)
    }

    /// As [`Prepared::of`], checking the normals and weights of the inputs `read` names
    /// only (a scan task's own): of the others only the identity is taken (an input whose
    /// scan task has not estimated its normals yet is named by its own path; see
    /// `normals::prepare_inputs_task`), with no weight column.
    fn of_some(
        inputs: &dyn Inputs,
        params: &IngestParams,
        read: &dyn Fn(usize) -> bool,
    ) -> Result<Prepared> {
        let identities = (0..inputs.len())
            .map(|i| inputs.identity(i))
            .collect::<Result<Vec<_>>>()?;
        let mut prepared = Prepared {
            options: JobOptions {
                depth: params.depth,
                confidence: params.confidence.clone(),
            },
            identities,
            colors: false,
            weight_columns: Vec::with_capacity(inputs.len()),
            weight_properties: Vec::with_capacity(inputs.len()),
            memory: params.memory,
        };
        for i in 0..inputs.len() {
            if !read(i) {
                prepared.weight_properties.push(None);
                prepared.weight_columns.push(None);
                continue;
            }
            let source = inputs.open(i)?;
            scan::require_normals(source.as_ref(), &inputs.name(i))?;
            prepared.colors |= source.schema().has_colors;
            let column =
                weights::weight_column(source.schema(), &params.confidence, &inputs.name(i))?;
            let property = column.map(|c| source.schema().extras[c].0.clone());
            prepared.weight_properties.push(property);
            prepared.weight_columns.push(column);
        }
        Ok(prepared)
    }
}

/// Task `task` of `tasks` of the ingest's `phase` (see `tasks`), under `lock` (the job's
/// shared lock, taken by the caller, as the tasks of one array run at once); the job folder
/// is created when missing. A last [`ingest_locked`] (the finish) merges and closes the
/// levels.
///
/// # Errors
/// As [`ingest`]; `Error::InvalidArgument` unless `task < tasks`; `Error::Job` when a spill
/// task finds an input not scanned (naming the scan files).
pub fn ingest_task(
    _lock: &JobLock,
    dir: &Path,
    inputs: &dyn Inputs,
    params: &IngestParams,
    control: &Control,
    phase: IngestPhase,
    (task, tasks): (u64, u64),
) -> Result<IngestTaskReport> {
    check_request(inputs, params)?;
    // A scan task reads only its own inputs; a spill task reads pieces of every input.
    let prepared = match phase {
        IngestPhase::Scan => {
            Prepared::of_some(inputs, params, &|i| i as u64 % tasks.max(1) == task)?
        }
        IngestPhase::Spill | IngestPhase::Merge | IngestPhase::Closure => {
            Prepared::of(inputs, params)?
        }
    };
    let Some(job) = tasks::open_task(dir, &prepared, (task, tasks))? else {
        return Ok(IngestTaskReport {
            finished: true,
            ..IngestTaskReport::default()
        });
    };
    let mut stop = tasks::Stop::new(&job, control.stop_after_units);
    let prepared = &prepared;
    match phase {
        IngestPhase::Scan => tasks::scan_task(&job, inputs, prepared, task, tasks, &mut stop),
        IngestPhase::Spill => tasks::spill_task(&job, inputs, prepared, task, tasks, &mut stop),
        IngestPhase::Merge => merge_tasks::merge_task(&job, prepared, (task, tasks), &mut stop),
        IngestPhase::Closure => merge_tasks::closure_task(&job, prepared, (task, tasks), &mut stop),
    }
}

/// The progress of the ingest's tasks in job `job`, for `info`: the scan and spill tasks'
/// files (`tasks`) and the merge and closure tasks' (`merge_tasks`); `None` when no task ran
/// there.
pub(crate) fn task_progress(job: &JobDir) -> Option<tasks::TaskProgress> {
    let mut progress = tasks::task_progress(job)?;
    (progress.merge_parts, progress.closure_tasks) = merge_tasks::progress(job);
    Some(progress)
}

/// [`ingest`] by a process that already holds the job's exclusive lock (`reconstruct`, and
/// `octosurf ingest`, which estimates normals into the job first, under the same lock).
///
/// # Errors
/// As [`ingest`]; `Error::Job` when `lock` is not the exclusive lock of `dir`.
pub fn ingest_locked(
    lock: &JobLock,
    dir: &Path,
    inputs: &dyn Inputs,
    params: &IngestParams,
    control: &Control,
) -> Result<Outcome> {
    check_request(inputs, params)?;
    if !lock.drives(dir) {
        return Err(Error::Job {
            path: dir.to_path_buf(),
            message: "ingest needs this job's exclusive lock".into(),
        });
    }
    let job = JobDir::new(dir);
    let prepared = Prepared::of(inputs, params)?;
    let (options, identities) = (&prepared.options, &prepared.identities);
    if params.force || never_started(&job)? {
        job.clear()?;
    }
    let mut restarted = None;
    if job.exists() {
        let m = Manifest::load(&job.manifest())?;
        if let Some(difference) = differences(&m, options, identities) {
            return Err(Error::stage(dir, difference));
        }
        restarted = unusable_work(&job, &m);
        match &restarted {
            Some(_) => job.clear()?,
            None if m.ingest.finished => {
                // Asked to be durable now: a store an earlier run left to be flushed later is.
                let store = job.store();
                if control.sync == SyncPolicy::Now && flush::state(&store) != FlushState::Flushed {
                    flush::flush(&store)?;
                }
                return Ok(Outcome::AlreadyDone);
            }
            None => {}
        }
    }
    let manifest = if job.exists() {
        Manifest::load(&job.manifest())?
    } else {
        refuse_foreign_folder(dir)?;
        let m = Manifest {
            options: options.clone(),
            inputs: identities.clone(),
            ingest: IngestState {
                scans: vec![None; inputs.len()],
                levels_done: vec![false; usize::from(params.depth) + 1],
                ..IngestState::default()
            },
        };
        m.save(&job.manifest())?;
        m
    };
    job.create()?;
    job.remove_stale_temporaries()?;
    mark_unflushed(&job, control.sync)?;
    let sampler = PeakSampler::start(Duration::from_millis(5));
    let mut ctx = Context {
        job,
        inputs,
        depth: params.depth,
        memory: params.memory,
        control,
        colors: prepared.colors,
        weight_columns: prepared.weight_columns.clone(),
        weight_properties: prepared.weight_properties.clone(),
        weighted: false,
        sort_seconds: 0.0,
        units: 0,
        started: Instant::now(),
        cpu_at_start: memory::cpu_seconds(),
        base_wall: manifest.ingest.wall_seconds,
        base_cpu: manifest.ingest.cpu_seconds,
        manifest,
    };
    // The tasks' files: the scans and runs, then the merge and closure tasks' parts.
    let mut adopted = tasks::adopt(&mut ctx, &prepared)?;
    adopted.merge_parts = merge_tasks::adopt(&mut ctx, &prepared)?;
    if adopted != tasks::Adopted::default() {
        log::info!(
            "adopted {} inputs' scans, {} runs and {} merge parts from the ingest tasks",
            adopted.scans,
            adopted.runs,
            adopted.merge_parts
        );
    }
    let scan_seconds = timed(|| scan::run(&mut ctx))?;
    require_usable_points(&ctx.job, &ctx.scans())?;
    let mut passes = PassSeconds {
        scan: scan_seconds,
        spill: timed(|| {
            ctx.weighted = ctx.scans_weighted();
            spill::run(&mut ctx)
        })?,
        merge: timed(|| merge::run(&mut ctx))?,
        levels: timed(|| closure::run(&mut ctx))?,
        spill_sort: 0.0,
    };
    passes.spill_sort = ctx.sort_seconds;
    let counts = finish_store(&ctx)?;
    let peak = sampler.finish().max(ctx.manifest.ingest.peak_rss_anon);
    ctx.manifest.ingest.peak_rss_anon = peak;
    ctx.manifest.ingest.finished = true;
    let mut report = report(&ctx, counts, peak);
    report.pass_seconds = passes;
    report.rebuilt_after_restart = restarted;
    report.wall_seconds = ctx.base_wall + ctx.started.elapsed().as_secs_f64();
    report.cpu_seconds = ctx.base_cpu + memory::cpu_seconds() - ctx.cpu_at_start;
    write_stats(&ctx.job, &report)?;
    let work = ctx.job.work();
    std::fs::remove_dir_all(&work).map_err(|e| Error::io(&work, e))?;
    ctx.unit_done()?;
    Ok(Outcome::Built(Box::new(report)))
}

/// Fails when the scan kept no point, saying why each was dropped: the store, the solve and
/// the mesh of no points would be empty.
fn require_usable_points(job: &JobDir, scans: &[InputScan]) -> Result<()> {
    let total = |f: fn(&InputScan) -> u64| scans.iter().map(f).sum::<u64>();
    if total(InputScan::kept) > 0 {
        return Ok(());
    }
    let read = total(|s| s.points);
    let message = if read == 0 {
        "no usable points: the inputs hold no points".to_string()
    } else {
        let reasons = [
            (total(|s| s.bad_positions), "a NaN or infinite coordinate"),
            (
                total(|s| s.bad_normals),
                "a zero or non-finite normal (an estimated normal is zero where a point's \
                 neighbours do not span a plane: identical or collinear points)",
            ),
            (
                total(|s| s.zero_weights),
                "a sample weight of 0 (estimated normals have confidence 0 where a point's \
                 neighbours span no plane: identical or collinear points)",
            ),
        ];
        let why: Vec<String> = reasons
            .iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, what)| format!("{n} with {what}"))
            .collect();
        format!(
            "no usable points: all {read} points read were dropped: {}",
            why.join("; ")
        )
    };
    Err(Error::Job {
        path: job.root().to_path_buf(),
        message,
    })
}

/// Why the job's ingest work cannot be used, if it cannot: after a restart of the machine, a
/// finished store that was never flushed, or unfinished work (unflushed by design) written
/// before the restart; a finished store that is missing or of an older format; unfinished
/// work of a build that writes another store format. `None` when the work can be used.
fn unusable_work(job: &JobDir, m: &Manifest) -> Option<String> {
    let dir = if m.ingest.finished {
        job.store()
    } else {
        job.work()
    };
    if m.ingest.finished && !dir.join(store_files::HEADER).is_file() {
        // The manifest reached the disk and the store's rename did not (nothing orders them
        // unless --sync now), or the store was removed by hand.
        return Some(format!("{}: the finished store is missing", dir.display()));
    }
    if let Some(version) = m.ingest.finished.then(|| outdated_version(&dir)).flatten() {
        // The store is a function of the inputs and options, so a new build remakes it.
        return Some(format!(
            "{}: the store is of format version {version}, this build writes version {STORE_VERSION}",
            dir.display()
        ));
    }
    if let FlushState::Stale { reason } = flush::state(&dir) {
        return Some(format!("{}: {reason}", dir.display()));
    }
    let format = std::fs::read_to_string(dir.join(WORK_FORMAT)).unwrap_or_default();
    if !m.ingest.finished && dir.is_dir() && format != work_format_line() {
        // Levels a build of another format wrote would not match the ones this build adds.
        return Some(format!(
            "{}: the unfinished work is not for store format {STORE_VERSION}, which this build writes",
            dir.display()
        ));
    }
    None
}

/// The file in `work/` naming the store format the unfinished work is for.
const WORK_FORMAT: &str = "store-format";

fn work_format_line() -> String {
    format!("octosurf store format {STORE_VERSION}\n")
}

/// Marks this run's work as for this build's store format, and marks it, and the store it
/// builds unless `policy` is `Now` (then flushed by `finish_store`, which removes a marker
/// an earlier run left), as written in this boot
/// (flushed markers, written before the big files: see `octree::flush`), so that a run
/// after a restart of the machine knows to start over.
fn mark_unflushed(job: &JobDir, policy: SyncPolicy) -> Result<()> {
    mark_work_format(job)?;
    if policy == SyncPolicy::Now {
        return Ok(());
    }
    flush::write_marker(&job.partial_store(), policy)
}

/// Marks `work/` as unfinished work of this build's store format, written in this boot.
fn mark_work_format(job: &JobDir) -> Result<()> {
    flush::write_marker(&job.work(), SyncPolicy::Later)?;
    let mut format = AtomicFile::create(&job.work().join(WORK_FORMAT))?;
    format.write_all(work_format_line().as_bytes())?;
    format.commit_unsynced()
}

/// True when the folder holds an ingest manifest whose first unit never completed (a run
/// that failed or was killed before scanning anything): there is nothing to keep, so it
/// does not hold the job to its inputs and options.
fn never_started(job: &JobDir) -> Result<bool> {
    if !job.exists() || tasks::any_task_files(job) {
        return Ok(false);
    }
    match Manifest::load(&job.manifest()) {
        Ok(m) => Ok(m.ingest.scans.iter().all(Option::is_none) && !m.ingest.finished),
        Err(_) => Ok(false),
    }
}

/// What differs between a job's manifest and what is asked now (options by their field
/// names; the command line words them as its flags).
fn differences(
    m: &Manifest,
    options: &JobOptions,
    inputs: &[crate::job::InputIdentity],
) -> Option<IngestError> {
    let changed = |option, was: &dyn std::fmt::Display, now: &dyn std::fmt::Display| {
        Some(IngestError::OptionChanged {
            option,
            was: was.to_string(),
            now: now.to_string(),
        })
    };
    if m.options.depth != options.depth {
        return changed("depth", &m.options.depth, &options.depth);
    }
    if m.options.confidence != options.confidence {
        return changed("confidence", &m.options.confidence, &options.confidence);
    }
    let difference = if m.inputs.len() != inputs.len() {
        Some(format!(
            "the job was made from {} inputs, not {}",
            m.inputs.len(),
            inputs.len()
        ))
    } else {
        m.inputs
            .iter()
            .zip(inputs)
            .find_map(|(was, now)| was.difference(now))
    };
    difference.map(|difference| IngestError::InputsChanged { difference })
}

/// Refuses to turn a folder holding other things into a job.
fn refuse_foreign_folder(dir: &Path) -> Result<()> {
    let ours = [
        "lock",
        "work",
        "octree.partial",
        "octree",
        "stats.json",
        "normals",
        "input",
        "slurm",
    ];
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !ours.contains(&name.as_str()) && !name.starts_with(".manifest.bin.tmp-") {
            return Err(Error::Job {
                path: dir.to_path_buf(),
                message: format!(
                    "the folder holds {name:?} and no job manifest; pick an empty or new folder"
                ),
            });
        }
    }
    Ok(())
}

/// Writes the header into `octree.partial/` and renames it to `octree/`; returns the
/// level counts.
fn finish_store(ctx: &Context<'_>) -> Result<Vec<u64>> {
    let partial = ctx.job.partial_store();
    let store = ctx.job.store();
    let source =
        if store.join(store_files::HEADER).exists() && !partial.join(store_files::KEYS).exists() {
            // A previous run renamed the store into place and was killed before recording it.
            let _ = std::fs::remove_dir(&partial);
            store.clone()
        } else {
            partial.clone()
        };
    let records_of = |name: String, size: u64| {
        let path = source.join(name);
        std::fs::metadata(&path)
            .map(|m| m.len() / size)
            .map_err(|e| Error::io(&path, e))
    };
    let node_size = std::mem::size_of::<crate::octree::NodeRecord>() as u64;
    // Level 0 is the root alone; below it every group of the group file is eight nodes.
    let counts = (0..=ctx.depth)
        .map(|d| match d {
            0 => Ok(1),
            _ => records_of(store_files::level_groups(d), 8).map(|groups| 8 * groups),
        })
        .collect::<Result<Vec<_>>>()?;
    let occupied = (0..=ctx.depth)
        .map(|d| records_of(store_files::level(d), node_size))
        .collect::<Result<Vec<_>>>()?;
    if source == store {
        return Ok(counts);
    }
    let points: u64 = ctx.manifest.ingest.spill.runs.iter().sum();
    let header = crate::octree::record::header_for(
        ctx.depth,
        points,
        counts.clone(),
        occupied,
        &ctx.frame(),
        ctx.weighted,
    );
    let header_path = partial.join(store_files::HEADER);
    files::write_atomic(&header_path, &header_bytes(&header, &header_path)?)?;
    let policy = ctx.control.sync;
    let marked = partial.join(flush::MARKER).is_file();
    if policy == SyncPolicy::Now || (policy == SyncPolicy::Later && !marked) {
        flush::flush(&partial)?;
    } else if marked {
        // So that a clean restart before the flush costs a read of the store, not a rebuild.
        flush::write_checksums(&partial)?;
    }
    if store.exists() {
        std::fs::remove_dir_all(&store).map_err(|e| Error::io(&store, e))?;
    }
    std::fs::rename(&partial, &store).map_err(|e| Error::io(&store, e))?;
    if policy == SyncPolicy::Now {
        flush::sync_dir(ctx.job.root())?;
    }
    Ok(counts)
}

fn report(ctx: &Context<'_>, nodes_per_level: Vec<u64>, peak: u64) -> IngestReport {
    let scans = ctx.scans();
    IngestReport {
        points_in: scans.iter().map(|s| s.points).sum(),
        points_kept: scans.iter().map(InputScan::kept).sum(),
        dropped_bad_positions: scans.iter().map(|s| s.bad_positions).sum(),
        dropped_bad_normals: scans.iter().map(|s| s.bad_normals).sum(),
        dropped_zero_weights: scans.iter().map(|s| s.zero_weights).sum(),
        weight_properties: ctx.weight_properties.clone(),
        weighted: ctx.weighted,
        nodes_per_level,
        runs: ctx.manifest.ingest.spill.runs.len() as u64,
        wall_seconds: ctx.manifest.ingest.wall_seconds,
        cpu_seconds: ctx.manifest.ingest.cpu_seconds,
        peak_rss_anon: peak,
        vm_hwm: memory::status().vm_hwm,
        io: memory::IoCounters::now(),
        memory_budget: ctx.memory,
        pass_seconds: PassSeconds::default(),
        rebuilt_after_restart: None,
    }
}

/// Sets the `"ingest"` entry of `DIR/stats.json`, keeping other stages' entries.
fn write_stats(job: &JobDir, report: &IngestReport) -> Result<()> {
    let value = serde_json::to_value(report)
        .map_err(|e| Error::format(job.stats(), format!("cannot encode stats: {e}")))?;
    job.set_stats_entry("ingest", value)
}
