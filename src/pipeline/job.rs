//! [`Job`]: a reconstruction's job directory driven stage by stage from a program: normals for
//! inputs without them, the ingest into the octree store, the screened Poisson solve, the
//! extraction into any mesh sink (a file, a mesh in memory) or as cluster tasks, and the
//! progress of every stage. Each stage is resumable: a `Job` opened on a directory a killed
//! process left continues where it stopped and writes the same bytes.
//!
//! This module chains the stages' public functions (`normals::prepare_inputs`,
//! `ingest::ingest`, `poisson::solve_job`, `dmc::job::ExtractDir`); it holds no stage's
//! internals and prints nothing (it returns reports; the caller says what it wants).

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::core::{PointSchema, PolyMesh};
use crate::dmc::components::CleanReport;
use crate::dmc::job::{fingerprint, CacheStats, ExtractDir, ExtractState, TaskReport};
use crate::dmc::pieces::{assemble_pieces, find_pieces, pieces_fingerprint, Piece, PieceWriter};
use crate::dmc::stream::{output_schema, MeshOut};
use crate::dmc::{default_chunk_depth, DualGrid, ExtractOptions, Precision};
use crate::error::{Error, ExtractError, Result};
use crate::ingest::{self, Confidence, Control, FileInputs, IngestParams, Inputs, Outcome};
use crate::io::{create_sink, WriteOptions};
use crate::job::{JobDir, JobLock, Manifest};
use crate::memory;
use crate::normals::{self, Estimated, NormalParams};
use crate::octree::flush::SyncPolicy;
use crate::octree::store::OctreeStore;
use crate::pipeline::params::{ExtractParams, NormalsOptions};
use crate::pipeline::record::AssemblyRecord;
use crate::pipeline::status::{status, JobStatus};
use crate::poisson::{self, LevelReport, PoissonParams, Solution, SolveDir};
use crate::progress::{self, Observer, Stage};

/// A job directory and the resources its stages may use.
///
/// ```
/// use octosurf::pipeline::{ExtractParams, Job};
/// use octosurf::poisson::PoissonParams;
///
/// # fn main() -> octosurf::Result<()> {
/// let dir = tempfile::tempdir().expect("a temporary folder");
/// let job = Job::create(&dir.path().join("job"))?.with_memory(256 << 20);
/// // A test cloud of 20,000 points on a sphere, with exact normals.
/// job.ingest(&["synthetic:sphere:20000".into()], 6, &Default::default())?;
/// let solve = job.solve(&PoissonParams::default())?;
/// assert_eq!(solve.levels.len(), 7);
/// let (mesh, report) = job.extract_mesh(&ExtractParams::default())?;
/// assert_eq!(mesh.face_count() as u64, report.triangles);
/// assert!(job.status().current().is_none(), "every stage is done");
/// # Ok(())
/// # }
/// ```
pub struct Job {
    dir: JobDir,
    memory: u64,
    sync: SyncPolicy,
    /// The solve this `Job` ran, handed to the next extraction instead of loading it again.
    solution: Mutex<Option<Solution>>,
    /// Hears the stages and tasks this `Job` runs (`None`: the process-wide observer).
    observer: Option<Arc<dyn Observer>>,
    /// The job's exclusive lock, held for this `Job`'s life (`Job::locked`); without it each
    /// stage takes the lock for its own span.
    lock: Option<JobLock>,
}

/// The lock a stage runs under: the one its `Job` holds, or one taken for the stage.
enum StageLock<'a> {
    Held(&'a JobLock),
    Taken(JobLock),
}

impl StageLock<'_> {
    fn lock(&self) -> &JobLock {
        match self {
            StageLock::Held(lock) => lock,
            StageLock::Taken(lock) => lock,
        }
    }
}

/// What a task of a stage's array job holds while it runs: the job's lock shared with the
/// other tasks, the observer and the memory bound, and the stage's progress (`Job::task_run`).
struct TaskRun<'a> {
    lock: StageLock<'a>,
    _observed: (progress::ObserveGuard, crate::resident::Bounded),
    _stage: progress::StageGuard,
}

impl std::fmt::Debug for Job {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Job")
            .field("dir", &self.dir.root())
            .field("memory", &self.memory)
            .finish_non_exhaustive()
    }
}

/// What [`Job::normals`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalsReport {
    /// What the ingest should read, in order: each input, or its companion with estimated
    /// normals.
    pub paths: Vec<PathBuf>,
    /// The inputs that were given a companion (now, or by an earlier run).
    pub estimated: Vec<Estimated>,
}

/// What [`Job::scans`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct ScansReport {
    /// The merged cloud the ingest reads.
    pub cloud: PathBuf,
    /// Scans and points merged now (`None`: the cloud was there from an earlier run).
    pub merged: Option<(usize, u64)>,
}

/// What [`Job::builtin_input`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct BuiltinReport {
    /// The virtual scan the ingest reads.
    pub cloud: PathBuf,
    /// Points and sensors of a scan made now (`None`: it was there from an earlier run).
    pub made: Option<(usize, usize)>,
}

/// What [`Job::solve`] did, also written to `DIR/stats.json` under `"solve"`.
#[derive(Clone, Debug, Serialize)]
pub struct SolveReport {
    /// Every solver option.
    pub params: PoissonParams,
    /// Each level's report, fresh or restored.
    pub levels: Vec<LevelReport>,
    /// Levels restored from an earlier run.
    pub levels_resumed: usize,
    /// The phases outside the levels (set-up, iso-value): wall seconds, bytes read and
    /// written.
    pub phases: Vec<crate::poisson::PhaseReport>,
    /// The iso-value of the surface.
    pub iso_value: f64,
    /// Seconds to write the kept hierarchy (`Job::keep_hierarchy`).
    pub keep_hierarchy_seconds: Option<f64>,
    /// Wall seconds of this call.
    pub wall_seconds: f64,
    /// CPU seconds of this call (all threads).
    pub cpu_seconds: f64,
    /// Peak anonymous memory sampled during this call.
    pub peak_anonymous_bytes: u64,
    /// Peak resident set sampled during this call (anonymous plus the touched pages of
    /// memory-mapped files: what `/usr/bin/time -f %M` reports).
    pub peak_resident_bytes: u64,
    /// Bytes this call read from and wrote to storage (`/proc/self/io`: memory-map faults
    /// included, page-cache hits not).
    pub bytes_read: u64,
    /// See `bytes_read`.
    pub bytes_written: u64,
}

/// What [`Job::extract_to`] and its siblings did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExtractReport {
    /// Vertices written (split copies included).
    pub vertices: u64,
    /// Triangles written.
    pub triangles: u64,
    /// Vertices added by splitting pinches.
    pub split_vertices: u64,
    /// Vertices written off their own rounded position: merged by a collapse, or moved a
    /// float step so that every triangle's corners stay apart (`dmc::precision`; 0 with
    /// doubles).
    pub float_moved: u64,
    /// Vertices removed by collapsing edges too short for floats, two faces each
    /// (`dmc::precision`; 0 with doubles).
    pub float_merged: u64,
    /// The contouring tasks: chunks contoured now, reused, recomputed for damage.
    pub chunks: TaskReport,
    /// The component tasks, with trimming or small-component removal.
    pub components: Option<TaskReport>,
    /// What trimming and component removal dropped.
    pub clean: Option<CleanReport>,
    /// What the cache of decoded chunk parts did, with trimming.
    pub part_cache: Option<CacheStats>,
    /// Anonymous memory in use once the solution was loaded (before any chunk was
    /// contoured), and its peak while contouring and writing.
    pub loaded_anonymous_bytes: u64,
    /// Peak anonymous memory while contouring and writing.
    pub peak_anonymous_bytes: u64,
}

/// What an assembly task ([`Job::assembly_task`]) put in its piece.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct AssemblyTaskReport {
    /// Chunks assembled.
    pub chunks: u64,
    /// Vertices (and pinch copies) in the piece.
    pub vertices: u64,
    /// Triangles in the piece.
    pub triangles: u64,
}

/// A solved job, ready to extract from (`solution` is `None` when it was not loaded).
struct Solved {
    solution: Option<Solution>,
    store: OctreeStore,
    dir: ExtractDir,
}

/// Whether an extraction needs the solution (contouring does; the component tasks and the
/// assembly work from the chunk files).
#[derive(Clone, Copy, PartialEq, Eq)]
enum NeedsField {
    Yes,
    No,
}

impl Job {
    /// The job in `dir`, created (with its parents) if missing; an existing job is
    /// continued by the stages.
    ///
    /// # Errors
    /// `Error::Io` when the folder cannot be created.
    pub fn create(dir: &Path) -> Result<Job> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Job::at(dir))
    }

    /// The existing job in `dir`.
    ///
    /// # Errors
    /// `Error::Job` when `dir` is not a folder.
    pub fn open(dir: &Path) -> Result<Job> {
        if !dir.is_dir() {
            return Err(Error::stage(dir, crate::error::JobError::Missing));
        }
        Ok(Job::at(dir))
    }

    fn at(dir: &Path) -> Job {
        Job {
            dir: JobDir::new(dir),
            memory: memory::default_budget(),
            sync: SyncPolicy::default(),
            solution: Mutex::new(None),
            observer: None,
            lock: None,
        }
    }

    /// The same job, driven by this process alone for as long as the `Job` lives: its
    /// exclusive lock is taken now and held, so that no other process starts a stage
    /// between this one's (a whole `pipeline::run`, a solve and its kept hierarchy).
    /// Without it every stage takes the lock for its own span; extraction tasks share it.
    ///
    /// # Errors
    /// `Error::Job` when another process holds the job's lock.
    pub fn locked(mut self) -> Result<Job> {
        self.lock = Some(self.dir.lock()?);
        Ok(self)
    }

    /// The exclusive lock for a stage that writes the job's shared state.
    fn exclusive(&self) -> Result<StageLock<'_>> {
        match &self.lock {
            Some(lock) => Ok(StageLock::Held(lock)),
            None => Ok(StageLock::Taken(self.dir.lock()?)),
        }
    }

    /// The lock for a task of an array job, which writes only its own units' files: shared
    /// with other tasks, exclusive of every other stage.
    fn shared(&self) -> Result<StageLock<'_>> {
        match &self.lock {
            Some(lock) => Ok(StageLock::Held(lock)),
            None => Ok(StageLock::Taken(self.dir.lock_shared()?)),
        }
    }

    /// The same job with `observer` hearing the stages and tasks it runs (see
    /// [`crate::progress`]): a caller's progress bars or callback.
    pub fn with_observer(mut self, observer: Arc<dyn Observer>) -> Job {
        self.observer = Some(observer);
        self
    }

    /// Makes this job's observer hear what the calling thread starts, and bounds the
    /// process's resident set to the job's memory budget (`resident::bounded`), until the
    /// guard drops: every stage runs under it.
    fn observed(&self) -> (progress::ObserveGuard, crate::resident::Bounded) {
        (
            progress::observe(self.observer.clone()),
            crate::resident::bounded(self.memory),
        )
    }

    /// The same job with a memory budget of `bytes` for every stage (default:
    /// [`memory::default_budget`], 512M or less on a small machine or in a small cgroup).
    pub fn with_memory(mut self, bytes: u64) -> Job {
        self.memory = bytes;
        self
    }

    /// The same job with the finished store flushed to stable storage as `sync` says
    /// (default [`SyncPolicy::Later`]: by the solve, in the background).
    pub fn with_sync(mut self, sync: SyncPolicy) -> Job {
        self.sync = sync;
        self
    }

    /// The job's folder.
    pub fn path(&self) -> &Path {
        self.dir.root()
    }

    /// The job's paths.
    pub fn dir(&self) -> &JobDir {
        &self.dir
    }

    /// The memory budget in bytes.
    pub fn memory(&self) -> u64 {
        self.memory
    }

    /// Every stage's progress (what `octosurf info DIR` shows).
    pub fn status(&self) -> JobStatus {
        status(self.path())
    }

    /// The input files the job's ingest was given, in order, as they were named (none
    /// before an ingest began, or when the job's manifest is unreadable).
    pub fn inputs(&self) -> Vec<PathBuf> {
        Manifest::load(&self.dir.manifest())
            .map(|m| m.inputs.iter().map(|i| PathBuf::from(&i.path)).collect())
            .unwrap_or_default()
    }

    /// True when the job's ingest has finished: its octree store is made, and a rerun
    /// continues from it (or from a later stage) instead of ingesting again.
    pub fn ingest_finished(&self) -> bool {
        Manifest::load(&self.dir.manifest()).is_ok_and(|m| m.ingest.finished)
    }

    /// Gives the inputs without normals (or all of them, as `options.mode` says) companions
    /// with estimated and oriented normals in `DIR/normals/`, reusing the companions an
    /// earlier run made with the same options; `force` discards them first. `confidence`
    /// (the ingest's) only words the messages: under `auto`, the plane fits' confidence
    /// becomes the sample weight.
    ///
    /// # Errors
    /// As [`normals::prepare_inputs`].
    pub fn normals(
        &self,
        inputs: &[PathBuf],
        options: &NormalsOptions,
        confidence: &Confidence,
        force: bool,
    ) -> Result<NormalsReport> {
        let prepare = self.prepare_options(options, force);
        let _lock = self.exclusive()?;
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Normals);
        let (paths, estimated) = normals::prepare_inputs(inputs, self.path(), &prepare)?;
        for e in &estimated {
            if let Some(why) = &e.redone {
                log::warn!(
                    "the normals of {} in {} were made otherwise ({why}): redoing them",
                    e.input.display(),
                    e.companion.display()
                );
            }
            let what = match (e.computed_now, e.reoriented) {
                (true, false) => "estimated",
                (true, true) => "reoriented",
                (false, false) => "reusing estimated",
                (false, true) => "reusing reoriented",
            };
            log::info!(
                "{what} normals for {} (k = {}, {}) in {}{}",
                e.input.display(),
                options.k,
                e.orientation,
                e.companion.display(),
                weight_note(confidence)
            );
        }
        Ok(NormalsReport { paths, estimated })
    }

    /// What the normals stage is asked to do, from the job's options and budget.
    fn prepare_options(&self, options: &NormalsOptions, force: bool) -> normals::PrepareOptions {
        normals::PrepareOptions {
            mode: options.mode,
            normals: NormalParams {
                k: options.k,
                ..NormalParams::default()
            },
            viewpoints: options.viewpoints.clone(),
            memory: self.memory,
            force,
        }
    }

    /// The normals of an ingest task (`ingest --task K --tasks N`), under the job's shared
    /// lock: every input's path for the ingest (an input without normals: its companion in
    /// `DIR/normals/`), the companions of the inputs `K mod N` made first when `own` is
    /// `Some((K, N))` (a scan task's; the spill tasks and the finish find them made). See
    /// [`normals::prepare_inputs_task`].
    ///
    /// # Errors
    /// As [`normals::prepare_inputs_task`].
    pub fn normals_task(
        &self,
        inputs: &[PathBuf],
        options: &NormalsOptions,
        own: Option<(u64, u64)>,
    ) -> Result<Vec<PathBuf>> {
        let prepare = self.prepare_options(options, false);
        let _run = self.task_run(Stage::Normals, own)?;
        let (paths, estimated) = normals::prepare_inputs_task(inputs, self.path(), &prepare, own)?;
        for e in estimated.iter().filter(|e| e.computed_now) {
            log::info!(
                "estimated normals for {} (k = {}, {}) in {}",
                e.input.display(),
                options.k,
                e.orientation,
                e.companion.display()
            );
        }
        Ok(paths)
    }

    /// Merges the registered range scans of `conf` (a `.conf` of `bmesh FILE tx ty tz qx qy
    /// qz qw` lines) into one cloud with normals estimated in each scan's frame (`k`
    /// neighbours) and turned toward its sensor, in `DIR/normals/scans.ply` (made once).
    ///
    /// # Errors
    /// As [`normals::read_conf`] and [`normals::scans::estimate_scans`].
    pub fn scans(&self, conf: &Path, k: usize, confidence: &Confidence) -> Result<ScansReport> {
        let _lock = self.exclusive()?;
        let cloud = self.dir.scans_cloud();
        if cloud.is_file() {
            return Ok(ScansReport {
                cloud,
                merged: None,
            });
        }
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Normals);
        let dir = self.dir.normals_dir();
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let set = normals::read_conf(conf)?;
        let sink = create_sink(
            &cloud,
            &normals::scans::scan_schema(),
            &WriteOptions::default(),
        )?;
        let params = NormalParams {
            k,
            ..NormalParams::default()
        };
        let points = normals::scans::estimate_scans(&set, &params, sink)?;
        let weight = match confidence {
            Confidence::None => "",
            _ => "; their confidence is the sample weight",
        };
        log::info!(
            "{} scans, {points} points, normals estimated and turned toward each sensor{weight}",
            set.scans.len()
        );
        Ok(ScansReport {
            cloud,
            merged: Some((set.scans.len(), points)),
        })
    }

    /// The built-in input: a virtual range scan of the genus-2 double torus (12 sensors,
    /// occluded parts unsampled, exact normals), written once into `DIR/input/`.
    ///
    /// # Errors
    /// `Error::Io` when the cloud cannot be written.
    pub fn builtin_input(&self) -> Result<BuiltinReport> {
        let _lock = self.exclusive()?;
        let cloud = self.dir.builtin_input();
        if cloud.is_file() {
            return Ok(BuiltinReport { cloud, made: None });
        }
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Normals);
        let dir = self.dir.input_dir();
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let shape = crate::sample::Shape::standard("double-torus", 1.0)?;
        let options = crate::sample::ScanOptions::default().with_total_rays(BUILTIN_RAYS);
        let points = crate::sample::virtual_scan(shape.surface(), &options)?;
        let schema = PointSchema {
            normal_type: Some(crate::core::ScalarType::F32),
            ..PointSchema::default()
        };
        let mut sink = create_sink(&cloud, &schema, &WriteOptions::default())?;
        sink.write_vertices(&points)?;
        sink.finish()?;
        Ok(BuiltinReport {
            cloud,
            made: Some((points.len(), options.views)),
        })
    }

    /// Streams the point files `inputs` (or `synthetic:sphere:N` test clouds) into the job's
    /// octree store at finest depth `depth`, with each point's sample weight from
    /// `confidence`; continues an unfinished ingest of the same inputs and options.
    ///
    /// # Errors
    /// As [`ingest::ingest`]: a job of other inputs or options (naming what differs), bad
    /// input files, I/O errors.
    pub fn ingest(
        &self,
        inputs: &[PathBuf],
        depth: u8,
        confidence: &Confidence,
    ) -> Result<Outcome> {
        self.ingest_from(&FileInputs::new(inputs.to_vec()), depth, confidence, false)
    }

    /// As [`Job::ingest`], from any [`Inputs`]; `force` discards an existing job first.
    ///
    /// # Errors
    /// As [`ingest::ingest`].
    pub fn ingest_from(
        &self,
        inputs: &dyn Inputs,
        depth: u8,
        confidence: &Confidence,
        force: bool,
    ) -> Result<Outcome> {
        let params = IngestParams {
            depth,
            memory: self.memory,
            force,
            confidence: confidence.clone(),
        };
        let control = Control {
            sync: self.sync,
            ..Control::default()
        };
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Ingest);
        let lock = self.exclusive()?;
        let outcome = ingest::ingest_locked(lock.lock(), self.path(), inputs, &params, &control)?;
        if let Outcome::Built(report) = &outcome {
            if let Some(why) = &report.rebuilt_after_restart {
                log::warn!("started the ingest over, since {why}");
            }
        }
        Ok(outcome)
    }

    /// One task of the ingest's cluster array jobs on a shared job directory: `phase`'s
    /// units `task` modulo `tasks` (inputs to scan, pieces of the inputs to spill as
    /// sorted runs, ranges of keys to merge, levels to close; see `ingest::tasks` and
    /// `ingest::merge_tasks`). Tasks of one array may run at once (they share the job's
    /// lock and write only their own files); a last [`Job::ingest`] merges and closes what
    /// no task did and writes the store, refusing while a task's file is missing.
    ///
    /// # Errors
    /// As [`Job::ingest`]; `Error::InvalidArgument` unless `task < tasks`; `Error::Job` when
    /// a spill task finds an input not scanned yet (naming the scan tasks' files).
    pub fn ingest_task(
        &self,
        inputs: &dyn Inputs,
        depth: u8,
        confidence: &Confidence,
        phase: ingest::IngestPhase,
        (task, tasks): (u64, u64),
    ) -> Result<ingest::IngestTaskReport> {
        let params = IngestParams {
            depth,
            memory: self.memory,
            force: false,
            confidence: confidence.clone(),
        };
        let run = self.task_run(Stage::Ingest, Some((task, tasks)))?;
        ingest::ingest_task(
            run.lock.lock(),
            self.path(),
            inputs,
            &params,
            &Control::default(),
            phase,
            (task, tasks),
        )
    }

    /// Solves the screened Poisson equation over the job's store, level by level, resuming
    /// from the levels an earlier run saved (a finished solve of the same options is
    /// loaded); records the report under `"solve"` in `DIR/stats.json` (a run that solved
    /// nothing under `"solve_rerun"`). The solution stays with this `Job` for the next
    /// extraction.
    ///
    /// # Errors
    /// As [`poisson::solve_job`]: no finished store, a store lost in a restart, bad
    /// parameters, I/O errors.
    pub fn solve(&self, params: &PoissonParams) -> Result<SolveReport> {
        let _lock = self.exclusive()?;
        self.warn_if_degenerate();
        self.warn_if_readahead_thrashes();
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Solve);
        let start = Instant::now();
        let cpu_start = memory::cpu_seconds();
        let sampler = memory::PeakSampler::start(Duration::from_millis(20));
        let io_start = memory::IoCounters::now();
        let levels_in_all = OctreeStore::open(&self.dir.store())
            .ok()
            .map(|s| u64::from(s.depth()) + 1);
        let bar = progress::task("solve", levels_in_all);
        let mut levels = Vec::new();
        let mut resumed = 0;
        let solution = poisson::driver::solve_job_phases(
            self.path(),
            params,
            Some(self.memory),
            |phase| bar.set_message(phase.to_string()),
            |report, restored| {
                resumed += usize::from(restored);
                // The bar's length is every level of the store, known up front; only a store
                // that could not be opened above leaves it to grow with the levels.
                if levels_in_all.is_none() {
                    bar.set_length(u64::from(report.depth) + 1);
                }
                bar.set_position(u64::from(report.depth) + 1);
                bar.set_message(format!(
                    "level {} ({} nodes{}): residual {:.3e} -> {:.3e}",
                    report.depth,
                    report.nodes,
                    if restored { ", resumed" } else { "" },
                    report.residual_before,
                    report.residual_after
                ));
                levels.push(report.clone());
            },
        )?;
        bar.finish_and_clear();
        let peaks = sampler.finish_peaks();
        let io = memory::IoCounters::now().since(io_start);
        let report = SolveReport {
            params: params.clone(),
            levels,
            levels_resumed: resumed,
            phases: solution.phases().to_vec(),
            iso_value: solution.iso_value(),
            keep_hierarchy_seconds: None,
            wall_seconds: start.elapsed().as_secs_f64(),
            cpu_seconds: memory::cpu_seconds() - cpu_start,
            peak_anonymous_bytes: peaks.anonymous,
            peak_resident_bytes: peaks.resident,
            bytes_read: io.read_bytes,
            bytes_written: io.write_bytes,
        };
        self.record_solve(&report)?;
        *self.lock_solution() = Some(solution);
        Ok(report)
    }

    /// One slab task of the solve for a cluster array job (`poisson::slab`): solves the
    /// coarse levels (or reads them when another task saved them) and the fine levels on
    /// slab `task` of `tasks` with a halo of `halo` cells, writing only its own files under
    /// `DIR/solve/slabs/`; tasks may run at once, and a plain [`Job::solve`] afterwards
    /// assembles them.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `task < tasks`; the errors of the solve and of the
    /// files.
    pub fn solve_task(
        &self,
        params: &PoissonParams,
        task: u32,
        tasks: u32,
        halo: u32,
    ) -> Result<poisson::SlabTaskReport> {
        let _run = self.task_run(Stage::Solve, Some((u64::from(task), u64::from(tasks))))?;
        self.warn_if_readahead_thrashes();
        poisson::slab::solve_slab_task(self.path(), params, Some(self.memory), task, tasks, halo)
    }

    /// The step before the slab tasks (`poisson::slab`): the coarse levels they share,
    /// solved once into `DIR/solve/slabs/coarse.bin` (unless it is there for these options
    /// and this store), under the job's shared lock (as a task).
    ///
    /// # Errors
    /// The errors of the solve and of the files.
    pub fn solve_coarse_levels(&self, params: &PoissonParams) -> Result<poisson::CoarseReport> {
        let _run = self.task_run(Stage::Solve, None)?;
        poisson::slab::solve_coarse_levels(self.path(), params, Some(self.memory))
    }

    /// Keeps the solved tree's topology arrays in `DIR/solve/hierarchy/`, so that every later
    /// extraction (each task of a cluster array job) maps them instead of building them;
    /// false when the job already keeps them. Adds the seconds it took to `report` and
    /// records it again.
    ///
    /// # Errors
    /// `Error::Job` when this `Job` has not solved; `Error::Io` from the kept files.
    pub fn keep_hierarchy(&self, report: &mut SolveReport) -> Result<bool> {
        let _lock = self.exclusive()?;
        let start = Instant::now();
        let solution = self.lock_solution();
        let Some(solution) = solution.as_ref() else {
            return Err(self.error("keeping the hierarchy needs the solve of this job first"));
        };
        let wrote = poisson::keep_hierarchy(self.path(), solution)?;
        report.keep_hierarchy_seconds = Some(start.elapsed().as_secs_f64());
        self.record_solve(report)?;
        Ok(wrote)
    }

    /// Sets the `"solve"` entry of `stats.json`; a run that solved nothing (every level
    /// restored) keeps the entry of the run that solved them and writes its own under
    /// `"solve_rerun"`.
    fn record_solve(&self, report: &SolveReport) -> Result<()> {
        let rerun =
            report.levels_resumed == report.levels.len() && self.dir.has_stats_entry("solve");
        let key = if rerun { "solve_rerun" } else { "solve" };
        let value = serde_json::to_value(report)
            .map_err(|e| Error::format(self.dir.stats(), format!("cannot encode stats: {e}")))?;
        self.dir.set_stats_entry(key, value)
    }

    /// Before a fresh solve, warns when the store's points span no surface (see `spread`).
    fn warn_if_degenerate(&self) {
        if SolveDir::in_job(self.path()).load_state().is_some() {
            return;
        }
        let Ok(store) = OctreeStore::open(&self.dir.store()) else {
            return;
        };
        let spread = super::spread::spread(&store);
        if let Some(warning) =
            super::spread::degenerate_warning(spread, store.point_count(), store.depth())
        {
            log::warn!("{warning}");
        }
    }

    /// Warns, once per process, when the process has a memory limit and the job folder's
    /// device reads ahead so much that the stages' memory maps would thrash under it
    /// (`memory::readahead_warning`).
    fn warn_if_readahead_thrashes(&self) {
        static WARNED: std::sync::Once = std::sync::Once::new();
        let Some(cap) = memory::cgroup_limit() else {
            return;
        };
        let Some(readahead) = memory::readahead_bytes(self.path()) else {
            return;
        };
        if let Some(warning) = memory::readahead_warning(readahead, cap) {
            WARNED.call_once(|| log::warn!("{warning}"));
        }
    }

    fn lock_solution(&self) -> std::sync::MutexGuard<'_, Option<Solution>> {
        // A panic elsewhere cannot leave the option half-set.
        self.solution.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn extract_error(&self, error: ExtractError) -> Error {
        Error::stage(self.path(), error)
    }

    /// The preamble of every stage's task (`task`: `(K, N)`, checked): the job's shared
    /// lock, then the observer and the stage's progress, held while the returned value lives.
    fn task_run(&self, stage: Stage, task: Option<(u64, u64)>) -> Result<TaskRun<'_>> {
        if let Some((task, tasks)) = task {
            crate::job::check_task(task, tasks)?;
        }
        let lock = self.shared()?;
        Ok(TaskRun {
            lock,
            _observed: self.observed(),
            _stage: progress::stage(stage),
        })
    }

    fn error(&self, message: &str) -> Error {
        Error::Job {
            path: self.path().to_path_buf(),
            message: message.into(),
        }
    }

    /// Extracts the surface of the solved job into the file `output` (format by extension),
    /// streamed chunk by chunk (with trimming, after the component tasks); the output appears
    /// only when complete.
    ///
    /// # Errors
    /// `Error::Job` for a job without a finished solve or colours asked of points without
    /// them; the writer's and the chunk files' errors.
    pub fn extract_to(
        &self,
        params: &ExtractParams,
        output: &Path,
        write: &WriteOptions,
    ) -> Result<ExtractReport> {
        let _lock = self.exclusive()?;
        let meter = super::stats::StageMeter::start("extract");
        let (sink, report) =
            self.extract_into(params, output, |schema| create_sink(output, schema, write))?;
        sink.finish()?;
        self.finish_assembly(output, &report)?;
        let counts = serde_json::json!({
            "vertices": report.vertices,
            "triangles": report.triangles,
            "chunks_contoured": report.chunks.contoured,
            "chunks_reused": report.chunks.reused,
        });
        self.record_stage(&meter.finish(false, counts))?;
        Ok(report)
    }

    /// Sets the stage's entry of `stats.json` (`"extract"` for a stand-alone extraction;
    /// a whole run records its stages under `"reconstruct"` too).
    fn record_stage(&self, stats: &super::stats::StageStats) -> Result<()> {
        let value = serde_json::to_value(stats)
            .map_err(|e| Error::format(self.dir.stats(), format!("cannot encode stats: {e}")))?;
        self.dir.set_stats_entry(stats.name, value)
    }

    /// Extracts the surface into a mesh in memory (positions in input coordinates).
    ///
    /// # Errors
    /// As [`Job::extract_to`].
    pub fn extract_mesh(&self, params: &ExtractParams) -> Result<(PolyMesh, ExtractReport)> {
        let _lock = self.exclusive()?;
        let name = Path::new("(in memory)");
        let params = &ExtractParams {
            precision: Precision::Double,
            ..*params
        };
        let (mesh, report) = self.extract_into(params, name, |schema| {
            Ok(PolyMesh {
                schema: schema.clone(),
                ..PolyMesh::default()
            })
        })?;
        self.finish_assembly(name, &report)?;
        Ok((mesh, report))
    }

    /// Extracts the surface into the sink `open` makes for the output's schema (any
    /// [`MeshOut`]: a file's [`crate::io::MeshSink`], a [`PolyMesh`], a caller's own), returned with
    /// the report for the caller to finish. `output` names it in the job's assembly record.
    ///
    /// # Errors
    /// As [`Job::extract_to`], and `open`'s errors.
    pub fn extract_with<S: MeshOut>(
        &self,
        params: &ExtractParams,
        output: &Path,
        open: impl FnOnce(&PointSchema) -> Result<S>,
    ) -> Result<(S, ExtractReport)> {
        let _lock = self.exclusive()?;
        self.extract_into(params, output, open)
    }

    /// [`Job::extract_with`] under the exclusive lock its caller holds.
    fn extract_into<S: MeshOut>(
        &self,
        params: &ExtractParams,
        output: &Path,
        open: impl FnOnce(&PointSchema) -> Result<S>,
    ) -> Result<(S, ExtractReport)> {
        if let Some(found) = self.finished_pieces(params)? {
            return self.extract_from_pieces(params, output, found, open);
        }
        let given = self.lock_solution().take();
        self.warn_if_readahead_thrashes();
        let _observed = self.observed();
        let extract_stage = progress::stage(Stage::Extract);
        // A rerun whose chunk files are all there and sound contours nothing: the solution
        // (its coefficients and hierarchy) is loaded only when some chunk needs it, and only
        // the chunks without a sound file are contoured (each file is read once here).
        let (solved, sound) = match given {
            Some(solution) => (
                self.open_solved(params, NeedsField::Yes, Some(solution), false)?,
                None,
            ),
            None => {
                let without = self.open_solved(params, NeedsField::No, None, false)?;
                let sound = without.dir.sound_parts();
                if sound.iter().all(|&s| s) {
                    (without, Some(sound))
                } else {
                    drop(without);
                    let with = self.open_solved(params, NeedsField::Yes, None, false)?;
                    (with, Some(sound))
                }
            }
        };
        let loaded = memory::status().rss_anon;
        let sampler = memory::PeakSampler::start(Duration::from_millis(10));
        let kept = sound
            .as_ref()
            .map_or(0, |s| s.iter().filter(|&&s| s).count()) as u64;
        let chunks = match solved.solution {
            Some(_) => {
                let to_contour = |i: u64| sound.as_ref().map_or(true, |s| !s[i as usize]);
                let mut report = run_chunks(&solved, to_contour)?;
                report.reused += kept;
                report
            }
            None => TaskReport {
                reused: kept,
                ..TaskReport::default()
            },
        };
        drop(extract_stage);
        // The chunk files hold everything the rest needs: free the solution for the parts.
        let solved = Solved {
            solution: None,
            ..solved
        };
        let header = solved.store.header();
        let map = |p| header.to_input(p);
        AssemblyRecord::start(&self.dir, output)?;
        let mut report = ExtractReport {
            chunks,
            loaded_anonymous_bytes: loaded,
            ..ExtractReport::default()
        };
        let sink = match params.trim_options() {
            None => {
                let _stage = progress::stage(Stage::Assembly);
                let options = solved.dir.state().options;
                let mut sink = open(&output_schema(&options, params.precision))?;
                let assembly = solved
                    .dir
                    .assemble_into(params.precision, &map, &mut sink)?;
                report.vertices = assembly.vertices;
                report.triangles = assembly.triangles;
                report.split_vertices = assembly.split_vertices;
                report.float_moved = assembly.float_moved;
                report.float_merged = assembly.float_merged;
                sink
            }
            Some(trim) => {
                let components = solved
                    .dir
                    .components(trim.threshold)?
                    .with_part_cache(part_cache_bytes(self.memory));
                let tasks = {
                    let _stage = progress::stage(Stage::Components);
                    components.run_tasks(&map, |_| true)?
                };
                log::debug!(
                    "{} chunks' components found, {} already done",
                    tasks.contoured,
                    tasks.reused
                );
                report.components = Some(tasks);
                let _stage = progress::stage(Stage::Assembly);
                let mut options = solved.dir.state().options;
                options.density = params.density;
                let mut sink = open(&output_schema(&options, params.precision))?;
                let (clean, assembly) = components.assemble_into(
                    trim.min_island,
                    trim.min_component,
                    params.density,
                    params.precision,
                    &map,
                    &mut sink,
                )?;
                report.vertices = assembly.vertices;
                report.triangles = assembly.triangles;
                report.split_vertices = assembly.split_vertices;
                report.float_moved = assembly.float_moved;
                report.float_merged = assembly.float_merged;
                log_clean(&clean, trim.threshold.is_some());
                report.clean = Some(clean);
                report.part_cache = components.cache_stats();
                if let Some(stats) = &report.part_cache {
                    log::debug!(
                        "chunk parts decoded {} times, {} reads from memory (at most {})",
                        stats.decoded,
                        stats.hits,
                        memory::format_size(stats.peak_bytes)
                    );
                }
                sink
            }
        };
        report.peak_anonymous_bytes = sampler.finish();
        log_assembly(&report);
        Ok((sink, report))
    }

    /// The assembly tasks' pieces of this extraction when every task's is there (`None`
    /// without any of these options: one process assembles).
    fn finished_pieces(&self, params: &ExtractParams) -> Result<Option<(Solved, Vec<Piece>)>> {
        if !self.dir.assembly_pieces_dir().is_dir() {
            return Ok(None);
        }
        let solved = self.open_solved(params, NeedsField::No, None, false)?;
        let print = self.pieces_fingerprint(&solved, params)?;
        Ok(find_pieces(&self.dir, print)?.map(|pieces| (solved, pieces)))
    }

    /// The fingerprint of the assembly pieces of `params` over `solved`'s chunk files: their
    /// state, the component files' state and the trimming with it, the output's columns.
    fn pieces_fingerprint(&self, solved: &Solved, params: &ExtractParams) -> Result<u64> {
        let read = |path: PathBuf| std::fs::read(&path).map_err(|e| Error::io(&path, e));
        let extract = read(self.dir.extract_state())?;
        let (components, trim) = match params.trim_options() {
            Some(trim) => {
                solved.dir.components(trim.threshold)?;
                let words = [trim.min_island.to_bits(), trim.min_component.to_bits()];
                let words: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
                (read(self.dir.components_state())?, words)
            }
            None => (Vec::new(), Vec::new()),
        };
        let precision = match params.precision {
            Precision::Single => 0u8,
            Precision::Double => 1,
        };
        let output = [u8::from(params.density), precision];
        Ok(pieces_fingerprint(&[&extract, &components, &trim, &output]))
    }

    /// The finish of the assembly tasks: their pieces streamed into the sink `open` makes.
    fn extract_from_pieces<S: MeshOut>(
        &self,
        params: &ExtractParams,
        output: &Path,
        (solved, mut pieces): (Solved, Vec<Piece>),
        open: impl FnOnce(&PointSchema) -> Result<S>,
    ) -> Result<(S, ExtractReport)> {
        let _observed = self.observed();
        let _stage = progress::stage(Stage::Assembly);
        let sampler = memory::PeakSampler::start(Duration::from_millis(10));
        AssemblyRecord::start(&self.dir, output)?;
        let mut options = solved.dir.state().options;
        if params.trim_options().is_some() {
            options.density = params.density;
        }
        let schema = output_schema(&options, params.precision);
        let mut sink = open(&schema)?;
        let made = assemble_pieces(
            &mut pieces,
            &schema,
            params.precision,
            self.path(),
            &mut sink,
        )?;
        let report = ExtractReport {
            vertices: made.assembly.vertices,
            triangles: made.assembly.triangles,
            split_vertices: made.assembly.split_vertices,
            float_moved: made.assembly.float_moved,
            float_merged: made.assembly.float_merged,
            clean: made.clean,
            peak_anonymous_bytes: sampler.finish(),
            ..ExtractReport::default()
        };
        log::debug!("assembled from {} pieces of assembly tasks", pieces.len());
        log_assembly(&report);
        Ok((sink, report))
    }

    /// Removes the assembly tasks' pieces once their mesh is written.
    fn remove_pieces(&self) -> Result<()> {
        let dir = self.dir.assembly_pieces_dir();
        match std::fs::remove_dir_all(&dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(&dir, e)),
            _ => Ok(()),
        }
    }

    /// Records that the assembly into `output` is complete; the assembly tasks' pieces, if
    /// any, are no longer needed.
    fn finish_assembly(&self, output: &Path, report: &ExtractReport) -> Result<()> {
        let state = std::fs::read(self.dir.extract_state()).unwrap_or_default();
        AssemblyRecord {
            output: output.display().to_string(),
            extract_fingerprint: fingerprint(&state),
            finished: false,
            vertices: 0,
            triangles: 0,
        }
        .finish(&self.dir, report.vertices, report.triangles)?;
        self.remove_pieces()
    }

    /// One task of a cluster array job: contours the chunks at positions `task` modulo
    /// `tasks` of the job's list of occupied chunks (saved in `DIR/extract/`), writes no
    /// output; tasks may run at once, and a last extraction assembles.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `task < tasks`; as [`Job::extract_to`].
    pub fn extract_task(
        &self,
        params: &ExtractParams,
        task: u64,
        tasks: u64,
    ) -> Result<TaskReport> {
        let _run = self.task_run(Stage::Extract, Some((task, tasks)))?;
        let solved = self.open_solved(params, NeedsField::Yes, None, true)?;
        run_chunks(&solved, |k| k % tasks == task)
    }

    /// One assembly task of a cluster array job: the chunks of the `task`-th of `tasks`
    /// contiguous ranges of the occupied list assembled into `DIR/extract/pieces/` (the kept
    /// mesh's with trimming); every chunk (and component) file must be saved first, and a last
    /// extraction (`extract_to`) streams the pieces into the output: the bytes of one
    /// process's assembly.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `task < tasks`; as [`Job::extract_to`], for the
    /// assembly.
    pub fn assembly_task(
        &self,
        params: &ExtractParams,
        task: u64,
        tasks: u64,
    ) -> Result<AssemblyTaskReport> {
        let _run = self.task_run(Stage::Assembly, Some((task, tasks)))?;
        let solved = self.open_solved(params, NeedsField::No, None, true)?;
        let print = self.pieces_fingerprint(&solved, params)?;
        let header = solved.store.header();
        let map = |p| header.to_input(p);
        let range = solved.dir.assembly_range(task, tasks);
        let path = self.dir.assembly_piece(task, tasks);
        let mut out = PieceWriter::create(&path, print, task, tasks)?;
        let piece = match params.trim_options() {
            None => {
                let made = solved.dir.assemble_range_into(
                    params.precision,
                    &map,
                    range.clone(),
                    &mut out,
                )?;
                out.finish(made.vertices, made.split_vertices, None)?
            }
            Some(trim) => {
                let (vertices, clean) = solved
                    .dir
                    .components(trim.threshold)?
                    .with_part_cache(part_cache_bytes(self.memory))
                    .assemble_range_into(
                        trim.min_island,
                        trim.min_component,
                        params.density,
                        params.precision,
                        &map,
                        range.clone(),
                        &mut out,
                    )?;
                out.finish(vertices, 0, Some(clean))?
            }
        };
        Ok(AssemblyTaskReport {
            chunks: range.len() as u64,
            vertices: piece.vertices,
            triangles: piece.triangles,
        })
    }

    /// One component task of a cluster array job (trimming or small-component removal):
    /// the components of the chunks at positions `task` modulo `tasks` of the occupied list;
    /// every chunk must be contoured first, and a last extraction assembles.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `task < tasks`, or when `params` ask for no trimming;
    /// as [`Job::extract_to`].
    pub fn component_task(
        &self,
        params: &ExtractParams,
        task: u64,
        tasks: u64,
    ) -> Result<TaskReport> {
        let _run = self.task_run(Stage::Components, Some((task, tasks)))?;
        let Some(trim) = params.trim_options() else {
            return Err(self.extract_error(ExtractError::NoComponentTasks));
        };
        let solved = self.open_solved(params, NeedsField::No, None, true)?;
        let header = solved.store.header();
        let map = |p| header.to_input(p);
        let components = solved
            .dir
            .components(trim.threshold)?
            .with_part_cache(part_cache_bytes(self.memory));
        components.run_tasks(&map, |k| k % tasks == task)
    }

    /// Opens the solved job's extraction, with the solution (`given`, else loaded) when
    /// `needs` says so; `shared` for a task beside others (`ExtractDir::prepare_shared`).
    fn open_solved(
        &self,
        params: &ExtractParams,
        needs: NeedsField,
        given: Option<Solution>,
        shared: bool,
    ) -> Result<Solved> {
        let solve_dir = SolveDir::in_job(self.path());
        let Some(state) = solve_dir.load_state() else {
            return Err(self.extract_error(ExtractError::NotSolved));
        };
        if usize::from(state.levels_done) < state.level_counts.len() {
            return Err(self.extract_error(ExtractError::SolveUnfinished {
                done: state.levels_done,
                levels: state.level_counts.len(),
            }));
        }
        let state_bytes = std::fs::read(solve_dir.state_path())
            .map_err(|e| Error::io(solve_dir.state_path(), e))?;
        let solution = match (needs, given) {
            (NeedsField::No, _) => None,
            (NeedsField::Yes, Some(solution)) => Some(solution),
            (NeedsField::Yes, None) => Some(poisson::load_solution_within(
                self.path(),
                Some(self.memory),
            )?),
        };
        let iso = match (&solution, state.iso_bits) {
            (Some(solution), _) => solution.iso_value(),
            (None, Some(bits)) => f64::from_bits(bits),
            (None, None) => return Err(self.extract_error(ExtractError::NoIsoValue)),
        };
        let store = OctreeStore::open(&self.dir.store())?;
        // Contouring looks the store and the solution up chunk by chunk, not in file order:
        // when the budget is small against the device's read-ahead, a miss should read its
        // page alone, else the read-ahead around it serves the chunk's next lookups.
        if memory::maps_under_read_at_random(self.path(), self.memory) {
            store.advise_random_access();
            if let Some(solution) = &solution {
                solution.advise_random_access();
            }
        }
        if let Some(asked) = params.chunk_depth.filter(|&c| c > store.depth()) {
            return Err(self.extract_error(ExtractError::ChunkDepthTooDeep {
                asked,
                max: store.depth(),
            }));
        }
        if let Some(error) = params
            .chunk_depth
            .and_then(|asked| crate::dmc::too_many_chunks(&store, asked))
        {
            return Err(self.extract_error(error));
        }
        let options = ExtractOptions {
            iso,
            inside_below: false,
            chunk_depth: params
                .chunk_depth
                .unwrap_or_else(|| default_chunk_depth(&store)),
            normals: params.normals,
            density: params.density || params.trim.is_some(),
            colors: params.colors,
        };
        if params.colors && store.colors().is_none() {
            return Err(self.extract_error(ExtractError::NoColours));
        }
        let state = ExtractState::new(&options, store.depth(), fingerprint(&state_bytes));
        let dir = if shared {
            ExtractDir::prepare_shared(self.path(), state, &store)?
        } else {
            ExtractDir::prepare(self.path(), state, &store)?
        };
        Ok(Solved {
            solution,
            store,
            dir,
        })
    }
}

/// Rays of the built-in virtual scan (about half of them hit the shape).
const BUILTIN_RAYS: u64 = 200_000;

/// Contours the chunks `select` accepts that are not saved yet.
fn run_chunks(solved: &Solved, select: impl Fn(u64) -> bool + Sync) -> Result<TaskReport> {
    let Some(solution) = &solved.solution else {
        return Err(Error::InvalidArgument(
            "contouring needs the solution, which was not loaded".into(),
        ));
    };
    let grid = DualGrid::new(&solved.store);
    let report = solved.dir.run_chunks(&grid, solution, select)?;
    if report.damaged > 0 {
        log::warn!(
            "{} damaged chunk files in {} were recomputed",
            report.damaged,
            solved.dir.root().display()
        );
    }
    log::debug!(
        "{} chunks contoured, {} already done",
        report.contoured,
        report.reused
    );
    Ok(report)
}

/// What the weights of estimated normals are, for the messages (`auto` weighs the points by
/// the plane fits' confidence).
fn weight_note(confidence: &Confidence) -> &'static str {
    match confidence {
        Confidence::Auto => "; their confidence is the sample weight",
        Confidence::Property(p) if p == ingest::weights::AUTO_PROPERTY => {
            "; their confidence is the sample weight"
        }
        _ => "",
    }
}

/// Logs what an assembly did to the mesh: pinches split, float collapses and moves.
fn log_assembly(report: &ExtractReport) {
    if report.split_vertices > 0 {
        log::info!("split {} pinched vertices", report.split_vertices);
    }
    if report.float_merged > 0 {
        log::info!(
            "collapsed {} edges too short for float coordinates ({} faces fewer)",
            report.float_merged,
            2 * report.float_merged
        );
    }
    if report.float_moved > 0 {
        log::info!(
            "wrote {} vertices off their rounded position, to keep every triangle's corners \
             apart and on its side",
            report.float_moved
        );
    }
}

/// Says what trimming and component removal dropped.
fn log_clean(clean: &CleanReport, trimmed: bool) {
    if trimmed {
        log::info!(
            "trimmed {} low-density triangles and {} islands ({} triangles)",
            clean.low_density_faces,
            clean.islands,
            clean.island_faces
        );
    }
    log::info!(
        "{} components kept, {} small ones dropped ({} triangles); graph of {} chunk \
         components and {} links",
        clean.kept_components,
        clean.small_components,
        clean.small_component_faces,
        clean.graph_nodes,
        clean.graph_links
    );
}

/// The decoded chunk parts the component tasks and their assembly may hold: a quarter of
/// the memory budget (the solution is freed before them).
fn part_cache_bytes(memory: u64) -> u64 {
    memory / 4
}
