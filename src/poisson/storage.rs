//! The solve's files in a job directory, and the resumable level-by-level driver over them.
//!
//! ```text
//! DIR/solve/state.bin       params, store fingerprint, levels finished, their reports
//! DIR/solve/setup.bin       the set-up phase being worked on, while the solver sets up
//! DIR/solve/level-DD.coef   little-endian f64 coefficients of level DD, store order
//! DIR/solve/refined-DD.coef the same after the refinement passes (levels above full depth)
//! DIR/solve/slabs/          the slab tasks' files, assembled into the above (`slab`)
//! ```
//!
//! The refinement passes (`PoissonSolver::refine`) are one unit after the last level: their
//! levels are written as `refined-DD.coef` and only then does the state say `refined`; a
//! solve killed during them redoes them from the cascade's levels (the same bytes).
//!
//! After each level its coefficients are written (temporary name, then rename) and only then
//! is `state.bin` replaced, so a killed solve restarts at the level it was in; a state whose
//! parameters or store fingerprint differ from the current ones is ignored (the solve starts
//! over). The solver's set-up (the hierarchy, the splat, the constraints) is no unit: every
//! run that solves sets up again before its next level. While it sets up, `setup.bin` names
//! the phase it has entered (`SetupPhase`, written atomically at each, tied to the bytes of
//! the `state.bin` it works from, removed once the solver is set up), so that `octosurf info`
//! says where a killed solve stopped; nothing reads it to resume. Under a memory budget the
//! solver's big per-node arrays are scratch files in `DIR/solve/scratch/` (see `scratch`),
//! removed when the solve or the extraction that made them ends. This module does not decide
//! what is solved (that is `PoissonSolver`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::job::identity::{fnv1a, FNV_OFFSET};
use crate::job::state::StateKind;
use crate::job::JobDir;
use crate::octree::flush::BackgroundFlush;
use crate::octree::OctreeStore;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::{LevelReport, PoissonParams, PoissonSolver, SetupPhase, Solution, TreeInput};

/// Version of the files above (3: the state in the job's one state format, `job::state`,
/// instead of `state.json`; 4: level reports with the bytes each level read and wrote).
pub(crate) const STATE_VERSION: u32 = 4;

/// The solve's state record (`job::state`).
pub const SOLVE_KIND: StateKind = StateKind {
    magic: *b"OCTSOLVE",
    version: STATE_VERSION,
    what: "solve state",
};

/// What `state.bin` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolveState {
    /// The state's version (also in its record's header).
    pub version: u32,
    /// The parameters of the solve.
    pub params: PoissonParams,
    /// Points and nodes per level of the store solved.
    pub point_count: u64,
    /// Nodes per level of the store solved.
    pub level_counts: Vec<u64>,
    /// Levels `0..levels_done` are solved and saved.
    pub levels_done: u8,
    /// The reports of the levels solved, in order.
    pub reports: Vec<LevelReport>,
    /// The iso-value's bits (`f64::to_bits`, exact through JSON) once every level is solved.
    #[serde(default)]
    pub iso_bits: Option<u64>,
    /// True once the refinement passes' levels are saved (`refined-DD.coef`).
    #[serde(default)]
    pub refined: bool,
}

/// The set-up marker's record (`job::state`).
pub(crate) const SETUP_KIND: StateKind = StateKind {
    magic: *b"OCTSETUP",
    version: 1,
    what: "solve set-up marker",
};

/// What `setup.bin` records while the solver sets up.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct SetupMarker {
    /// FNV-1a of the bytes of the `state.bin` the solve set up from: the marker says
    /// nothing beside another state (one a later solve or another build wrote).
    state: u64,
    /// The phase entered last.
    phase: SetupPhase,
}

/// FNV-1a of the bytes of the job's solve state, when it has one.
fn state_checksum(job: &JobDir) -> Option<u64> {
    std::fs::read(job.solve_state())
        .ok()
        .map(|bytes| fnv1a(FNV_OFFSET, &bytes))
}

/// The set-up phase the solve of `job` is in (running) or was killed in, when `setup.bin`
/// belongs to its current `state.bin`.
pub(crate) fn setup_phase(job: &JobDir) -> Option<SetupPhase> {
    let marker: SetupMarker = SETUP_KIND.read_ok(&job.solve_setup())?;
    (state_checksum(job) == Some(marker.state)).then_some(marker.phase)
}

/// The solve's folder inside a job.
#[derive(Clone, Debug)]
pub struct SolveDir {
    job: JobDir,
    root: PathBuf,
}

impl SolveDir {
    /// `job/solve/` (not created).
    pub fn in_job(job: &Path) -> SolveDir {
        let job = JobDir::new(job);
        SolveDir {
            root: job.solve_dir(),
            job,
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `state.bin`.
    pub fn state_path(&self) -> PathBuf {
        self.job.solve_state()
    }

    /// The coefficient file of `depth`.
    pub fn level_path(&self, depth: u8) -> PathBuf {
        self.job.solve_level(depth)
    }

    /// The coefficient file of `depth` after the refinement passes.
    pub fn refined_path(&self, depth: u8) -> PathBuf {
        self.job.solve_refined(depth)
    }

    /// The saved state, if there is a readable one of this build's version.
    pub fn load_state(&self) -> Option<SolveState> {
        SOLVE_KIND.read_ok(&self.state_path())
    }

    /// Writes `state.bin` atomically (flushed to stable storage).
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_state(&self, state: &SolveState) -> Result<()> {
        SOLVE_KIND.write(&self.state_path(), state, true)
    }

    /// Writes the coefficients of `depth` atomically.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be written.
    pub fn save_level(&self, depth: u8, coefficients: &[f64]) -> Result<()> {
        self.save_coefficients(&self.level_path(depth), coefficients)
    }

    /// Writes the coefficients of `path` atomically.
    pub(crate) fn save_coefficients(&self, path: &Path, coefficients: &[f64]) -> Result<()> {
        let mut file = AtomicFile::create(path)?;
        for chunk in coefficients.chunks(1 << 16) {
            let bytes: Vec<u8> = chunk.iter().flat_map(|c| c.to_le_bytes()).collect();
            file.write_all(&bytes)?;
        }
        file.commit()
    }

    /// Reads the coefficients of `depth`, expecting `count` of them.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read, `Error::Format` when its length is wrong.
    pub fn load_level(&self, depth: u8, count: usize) -> Result<Vec<f64>> {
        Ok(self
            .load_level_in(depth, count, &Scratch::in_memory())?
            .to_vec())
    }

    /// As [`SolveDir::load_level`], into an array placed by `scratch`, read in pieces.
    ///
    /// # Errors
    /// As [`SolveDir::load_level`].
    pub(crate) fn load_level_in(
        &self,
        depth: u8,
        count: usize,
        scratch: &Scratch,
    ) -> Result<MappedVec<f64>> {
        self.load_coefficients(&self.level_path(depth), depth, count, scratch)
    }

    /// Reads the `count` coefficients of level `depth` from `path`.
    fn load_coefficients(
        &self,
        path: &Path,
        depth: u8,
        count: usize,
        scratch: &Scratch,
    ) -> Result<MappedVec<f64>> {
        use std::io::Read;
        let path = path.to_path_buf();
        let mut file = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
        let len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        if len != count as u64 * 8 {
            return Err(Error::format(
                &path,
                format!("holds {len} bytes, level {depth} needs {count} coefficients"),
            ));
        }
        let mut out: MappedVec<f64> = scratch.zeroed(count, "coefficients")?;
        let mut buf = vec![0u8; 8 << 16];
        for piece in out.chunks_mut(1 << 16) {
            let bytes = &mut buf[..piece.len() * 8];
            file.read_exact(bytes).map_err(|e| Error::io(&path, e))?;
            for (c, b) in piece.iter_mut().zip(bytes.chunks_exact(8)) {
                *c = f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]);
            }
        }
        Ok(out)
    }
}

/// Solves the store of job `job`, resuming from the levels a previous run saved, saving each
/// level as it is finished; `on_level` sees each level's report (fresh or restored, flagged).
/// With a `memory` budget, a level whose rows would exceed half of it keeps them in a
/// memory-mapped scratch file in `DIR/solve/` instead of anonymous memory. A store that
/// ingest left unflushed is flushed on a background thread meanwhile.
///
/// # Errors
/// `Error::Io`/`Error::Format` from the store or the solve files, `Error::Job` for a store
/// lost in a restart, and the errors of [`crate::poisson::solve`].
pub fn solve_job(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
    on_level: impl FnMut(&LevelReport, bool),
) -> Result<Solution> {
    solve_job_phases(job, params, memory, |_| {}, on_level)
}

/// As [`solve_job`]; `on_setup` hears each phase of the solver's set-up as it enters it,
/// once `setup.bin` names it (not for a finished solve, which is loaded, nor for the
/// assembly of slab tasks).
///
/// # Errors
/// As [`solve_job`].
pub(crate) fn solve_job_phases(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
    mut on_setup: impl FnMut(SetupPhase),
    mut on_level: impl FnMut(&LevelReport, bool),
) -> Result<Solution> {
    let store = OctreeStore::open(&JobDir::new(job).store())?;
    // An ingest that left its store unflushed leaves the flush to this stage: the disk is idle
    // while the solver computes (see `octree::flush`).
    let store_flush = BackgroundFlush::start(&JobDir::new(job).store())?;
    let dir = SolveDir::in_job(job);
    std::fs::create_dir_all(dir.root()).map_err(|e| Error::io(dir.root(), e))?;
    let mut state = SolveState {
        version: STATE_VERSION,
        params: params.clone(),
        point_count: store.point_count(),
        level_counts: (0..=store.depth())
            .map(|d| store.level(d).len() as u64)
            .collect(),
        levels_done: 0,
        reports: Vec::new(),
        iso_bits: None,
        refined: false,
    };
    // A finished solve of the same store and parameters is loaded, not set up again (the
    // splatting and the systems of every level): the same `Solution`.
    if let Some(saved) = dir.load_state().filter(|s| finished(s, &state)) {
        for report in &saved.reports {
            on_level(report, true);
        }
        let solution = load_finished(job, &store, saved, memory)?;
        store_flush.finish()?;
        return Ok(solution);
    }
    // The finish step of slab tasks (`slab`): their files, when there are any, are the solve.
    if let Some(solution) = super::slab::assemble(job, &store, params, memory, &mut on_level)? {
        store_flush.finish()?;
        return Ok(solution);
    }
    // A solve that cannot resume says so at once, before the set-up, so that a job killed
    // during it reads as a solve at level 0 (`octosurf info`), not as one never started.
    if !dir.load_state().is_some_and(|s| resumable(&s, &state)) {
        dir.save_state(&state)?;
    }
    let input = TreeInput::from_store(&store);
    let scratch = scratch_for(&dir, memory)?;
    // The marker of the set-up's phase, tied to the state it sets up from (not rewritten
    // until a level is solved); flushing it is not needed, nothing resumes from it.
    let marker = dir.job.solve_setup();
    let tie = state_checksum(&dir.job);
    let mut enter = |phase: SetupPhase| {
        if let Some(state) = tie {
            SETUP_KIND.write(&marker, &SetupMarker { state, phase }, false)?;
        }
        on_setup(phase);
        Ok(())
    };
    let mut solver = PoissonSolver::new_in_phases(&input, params, scratch, &mut enter)?;
    match std::fs::remove_file(&marker) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(&marker, e)),
    }
    // True when a resumable earlier run finished every level and the refinement passes.
    let mut was_refined = false;
    if let Some(saved) = dir.load_state() {
        if resumable(&saved, &state) {
            was_refined =
                saved.refined && usize::from(saved.levels_done) == state.level_counts.len();
            for (d, report) in saved
                .reports
                .iter()
                .take(usize::from(saved.levels_done))
                .enumerate()
            {
                let coefficients =
                    dir.load_level_in(d as u8, solver.tree().len(d as u8), solver.scratch())?;
                solver.restore_next_level_mapped(coefficients, report.clone())?;
                on_level(report, true);
                state.reports.push(report.clone());
                state.levels_done += 1;
            }
        }
    }
    while let Some(d) = solver.next_level() {
        let report = solver.solve_next_level()?;
        let coefficients = solver
            .level_solution(d)
            .expect("a level just solved has coefficients");
        dir.save_level(d, coefficients)?;
        state.levels_done = d + 1;
        state.reports.push(report.clone());
        dir.save_state(&state)?;
        on_level(&report, false);
    }
    let refined = solver.refined_levels();
    if !refined.is_empty() {
        if was_refined {
            for d in refined {
                let c = dir.load_coefficients(
                    &dir.refined_path(d),
                    d,
                    solver.tree().len(d),
                    solver.scratch(),
                )?;
                solver.restore_refined_level(d, c)?;
            }
        } else {
            solver.refine()?;
            for d in refined {
                let c = solver
                    .level_solution(d)
                    .expect("a refined level has coefficients");
                dir.save_coefficients(&dir.refined_path(d), c)?;
            }
        }
        state.refined = true;
        dir.save_state(&state)?;
    }
    let solution = solver.finish(&input);
    let iso_bits = Some(solution.iso_value().to_bits());
    if dir.load_state().map(|s| s.iso_bits) != Some(iso_bits) {
        state.iso_bits = iso_bits;
        dir.save_state(&state)?;
    }
    store_flush.finish()?;
    Ok(solution)
}

/// Keeps the hierarchy of `solution`, the finished solve of job `job`, in the job for later
/// extractions (see `poisson::kept`); returns false when the job already keeps it.
///
/// # Errors
/// `Error::Io` from the store or the kept files.
pub fn keep_hierarchy(job: &Path, solution: &Solution) -> Result<bool> {
    let store = OctreeStore::open(&JobDir::new(job).store())?;
    super::kept::keep(job, &store, &solution.tree)
}

/// Loads the finished solve of job `job` for evaluation (extraction): the hierarchy (mapped
/// from the job when the solve kept it, else built from the store), the saved
/// coefficients and the saved iso-value, without the solver's splatting, constraints or
/// rows. Gives the same `Solution` as [`solve_job`] on a finished job.
///
/// # Errors
/// `Error::Job` when the solve is missing, unfinished or made on another store;
/// `Error::Io`/`Error::Format` from the files.
pub fn load_solution(job: &Path) -> Result<Solution> {
    load_solution_within(job, None)
}

/// As [`load_solution`], with the per-node arrays of a big tree in scratch files under
/// `DIR/solve/scratch/` so that the anonymous memory stays within a `memory` budget.
///
/// # Errors
/// As [`load_solution`].
pub fn load_solution_within(job: &Path, memory: Option<u64>) -> Result<Solution> {
    let store = OctreeStore::open(&JobDir::new(job).store())?;
    let dir = SolveDir::in_job(job);
    let unfinished = |why: &str| Error::Job {
        path: job.to_path_buf(),
        message: format!("{why}; solve the job (again) first"),
    };
    let state = dir
        .load_state()
        .ok_or_else(|| unfinished("the job has no readable solve state"))?;
    let counts: Vec<u64> = (0..=store.depth())
        .map(|d| store.level(d).len() as u64)
        .collect();
    if state.version != STATE_VERSION
        || state.point_count != store.point_count()
        || state.level_counts != counts
    {
        return Err(unfinished("the saved solve was made on another octree"));
    }
    if usize::from(state.levels_done) != counts.len() {
        return Err(unfinished("the solve is not finished"));
    }
    load_finished(job, &store, state, memory)
}

/// The `Solution` of the finished solve `state` of job `job` over `store` (checked by the
/// caller to be this store's, with every level saved).
fn load_finished(
    job: &Path,
    store: &OctreeStore,
    state: SolveState,
    memory: Option<u64>,
) -> Result<Solution> {
    let dir = SolveDir::in_job(job);
    let unfinished = |why: &str| Error::Job {
        path: job.to_path_buf(),
        message: format!("{why}; solve the job (again) first"),
    };
    let input = TreeInput::from_store(store);
    let scratch = scratch_for(&dir, memory)?;
    // A tree the solve kept for this store is mapped; one that cannot be (a file lost or
    // cut short) is built again, as without one.
    let tree = match super::kept::open_kept(job, store) {
        Ok(Some(tree)) => tree,
        Ok(None) | Err(_) => super::Hierarchy::build_in(&input.level_keys(), &scratch)?,
    };
    let basis = super::bspline::Basis1d {
        degree: state.params.degree,
        boundary: state.params.boundary,
    };
    let elements = super::elements::Elements::new(basis, tree.depth());
    let refined = state.params.refine_passes > 0 && state.params.full_depth < tree.depth();
    if refined && !state.refined {
        return Err(unfinished("the solve's refinement passes are not finished"));
    }
    let coefficients = (0..=tree.depth())
        .map(|d| {
            if refined && d > state.params.full_depth {
                dir.load_coefficients(&dir.refined_path(d), d, tree.len(d), &scratch)
            } else {
                dir.load_level_in(d, tree.len(d), &scratch)
            }
        })
        .collect::<Result<Vec<_>>>()?;
    let mut solution = Solution {
        tree,
        elements,
        coefficients,
        iso: 0.0,
        reports: state.reports,
        phases: Vec::new(),
    };
    // A solve saved before the iso-value was recorded: compute it (same function, same bits).
    solution.iso = match state.iso_bits {
        Some(bits) => f64::from_bits(bits),
        None => super::iso_value(&solution, &input),
    };
    Ok(solution)
}

/// Arrays of at least this share of the budget go to scratch files (so that the many
/// per-node arrays together stay well inside it).
pub(crate) const SCRATCH_SHARE: u64 = 64;

/// The placement of a solve's per-node arrays under a `memory` budget: files in
/// `DIR/solve/scratch/` for every array of at least 1/64 of the budget.
pub(crate) fn scratch_for(dir: &SolveDir, memory: Option<u64>) -> Result<Scratch> {
    match memory {
        None => Ok(Scratch::in_memory()),
        Some(budget) => Scratch::files(&dir.job.solve_scratch(), budget / SCRATCH_SHARE),
    }
}

/// True when `saved` is a finished solve (every level, the refinement passes when asked
/// for, the iso-value) resumable into `now`.
fn finished(saved: &SolveState, now: &SolveState) -> bool {
    let levels = now.level_counts.len();
    let refines = now.params.refine_passes > 0 && usize::from(now.params.full_depth) + 1 < levels;
    resumable(saved, now)
        && usize::from(saved.levels_done) == levels
        && saved.reports.len() == levels
        && saved.iso_bits.is_some()
        && (saved.refined || !refines)
}

/// True when `saved` was made with the same parameters on the same store.
fn resumable(saved: &SolveState, now: &SolveState) -> bool {
    saved.version == now.version
        && saved.params == now.params
        && saved.point_count == now.point_count
        && saved.level_counts == now.level_counts
        && saved.reports.len() >= usize::from(saved.levels_done)
}
