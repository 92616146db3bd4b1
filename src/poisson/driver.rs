//! The resumable level-by-level driver of a job's solve over the files of `storage`, and the
//! loading of a finished solve for evaluation.
//!
//! [`solve_job`] loads a finished solve of the same store and parameters, assembles the slab
//! tasks' files when there are some (`slab`), else sets the solver up (recording each phase
//! of the set-up in `setup.bin`), restores the levels a resumable earlier run saved and
//! solves the rest, saving each level's coefficients and then the state. It sits above both
//! `storage` (the files) and `slab` (the tasks, which write the same files), so that neither
//! of those imports the other's caller.

use std::path::Path;

use crate::error::{Error, Result};
use crate::job::JobDir;
use crate::octree::flush::BackgroundFlush;
use crate::octree::OctreeStore;
use crate::poisson::storage::{self, scratch_for, SolveDir, SolveState, STATE_VERSION};
use crate::poisson::{LevelReport, PoissonParams, PoissonSolver, SetupPhase, Solution, TreeInput};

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
    storage::advise_store(&store, memory);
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
    // The set-up's phases are recorded against the state it sets up from (not rewritten
    // until a level is solved).
    let tie = dir.state_checksum();
    let mut enter = |phase: SetupPhase| {
        if let Some(state) = tie {
            dir.enter_setup(state, phase)?;
        }
        on_setup(phase);
        Ok(())
    };
    let mut solver = PoissonSolver::new_in_phases(&input, params, scratch, &mut enter)?;
    dir.end_setup()?;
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
