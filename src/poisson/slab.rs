//! The solve as slab tasks of a cluster array job (domain decomposition): the coarse levels
//! `0..=full_depth` (conjugate gradients) are solved whole, the finer Gauss–Seidel levels are
//! cut into z-slabs, and task `K` of `N` solves the cascade of the fine levels on its slab
//! and a halo, keeping only its own slab's coefficients. A finish step assembles the slabs
//! into the one coefficient field per level that `extract` reads, so the mesh cannot crack
//! across slabs: there is one global field, not one per slab.
//!
//! ```text
//! DIR/solve/slabs/coarse.bin        the coarse levels (written by the first task to finish
//!                                   them; any task that finds none or a damaged one solves
//!                                   them itself: they are deterministic, so every copy has
//!                                   the same bytes and a rename over another is harmless)
//! DIR/solve/slabs/slab-K-of-N.bin   task K's fine levels: per level the indices of the nodes
//!                                   it owns and their coefficients (`job::columns`), with
//!                                   the options' fingerprint and the slab plan; FNV-1a at the end
//! DIR/solve/slabs/scratch-K/        task K's scratch arrays under a memory budget
//! ```
//!
//! The slab plan: level `full_depth + 1`'s z-cells (the *bins*) are split into `N` runs
//! holding about the same number of finest-level nodes; at every finer level a node belongs
//! to the slab of its bin, so each node has exactly one owner. At level `d` a task relaxes
//! the nodes whose z-cell is within its slab widened by `halo` cells of that level (so the
//! halo widens toward the coarse levels, in finest cells); nodes outside stay zero, fixed
//! boundary values of its region, and its coarser fine levels (solved on wider regions)
//! correct its constraints as in the one-process cascade. With `N = 1` the region is the
//! whole level and the result is the plain solve's, bit for bit.
//!
//! Every task builds the whole hierarchy, splat and constraints (as a one-process solve
//! does: they are not cut by slab), so what the tasks share out is the relaxation of the
//! fine levels. A task's file depends only on the store, the options, `K` and `N`: a task
//! run again, in any order, at once with the others or on another thread count, writes the
//! same bytes.
//!
//! # References
//! - M. Kazhdan, H. Hoppe, "Distributed Poisson Surface Reconstruction", Computer Graphics
//!   Forum 2023 (slabs of the fine levels with overlapping halos, coarse levels solved once).

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::job::columns::{ColumnReader, ColumnWriter};
use crate::job::identity::{fnv1a, FNV_OFFSET};
use crate::job::JobDir;
use crate::octree::OctreeStore;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::storage::{self, SolveDir, SolveState};
use crate::poisson::{iso_value, LevelReport, PoissonParams, PoissonSolver, Solution, TreeInput};

/// Halo of a slab at each fine level, in cells of that level (measured in
/// `benches/results/2026-12-24-slab-solve.md`).
pub const DEFAULT_HALO: u32 = 8;

/// First word of a slab file.
const SLAB_MAGIC: u64 = u64::from_le_bytes(*b"OCTSLAB1");
/// First word of the coarse levels' file.
const COARSE_MAGIC: u64 = u64::from_le_bytes(*b"OCTCOAR1");
/// Version of both layouts.
const SLAB_VERSION: u64 = 1;

/// How the fine levels are cut into slabs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SlabPlan {
    /// Number of slabs `N`.
    pub tasks: u32,
    /// Levels `0..=coarse_depth` are solved whole.
    pub coarse_depth: u8,
    /// The finest depth.
    pub depth: u8,
    /// Halo in cells of each fine level.
    pub halo: u32,
    /// Slab `k` owns the bins `bounds[k]..bounds[k + 1]` (z-cells of `coarse_depth + 1`).
    pub bounds: Vec<u32>,
}

impl SlabPlan {
    /// The plan of `tasks` slabs over `tree`'s fine levels (those above `full_depth`),
    /// balanced by the finest level's nodes.
    pub(crate) fn new(tree: &super::Hierarchy, full_depth: u8, tasks: u32, halo: u32) -> SlabPlan {
        let depth = tree.depth();
        let coarse_depth = full_depth.min(depth);
        let mut bounds = vec![0u32; tasks as usize + 1];
        if coarse_depth < depth {
            let bins = 1u32 << (coarse_depth + 1);
            let shift = depth - (coarse_depth + 1);
            let mut histogram = vec![0u64; bins as usize];
            for c in tree.level(depth).coords.iter() {
                histogram[(c[2] >> shift) as usize] += 1;
            }
            let total: u64 = histogram.iter().sum();
            let (mut running, mut k) = (0u64, 1usize);
            for (bin, count) in histogram.iter().enumerate() {
                while k < tasks as usize && running * u64::from(tasks) >= k as u64 * total {
                    bounds[k] = bin as u32;
                    k += 1;
                }
                running += count;
            }
            for bound in &mut bounds[k..] {
                *bound = bins;
            }
        }
        SlabPlan {
            tasks,
            coarse_depth,
            depth,
            halo,
            bounds,
        }
    }

    /// The levels cut into slabs.
    pub fn fine_levels(&self) -> std::ops::RangeInclusive<u8> {
        (self.coarse_depth + 1)..=self.depth
    }

    /// The z-cells `lo..hi` of level `depth` (a fine level) that slab `task` owns.
    pub fn owned_z(&self, task: u32, depth: u8) -> (u32, u32) {
        let shift = depth - (self.coarse_depth + 1);
        let k = task as usize;
        (self.bounds[k] << shift, self.bounds[k + 1] << shift)
    }

    /// The z-cells of level `depth` that slab `task` relaxes: its own, widened by the halo
    /// (an empty slab relaxes nothing).
    pub fn region_z(&self, task: u32, depth: u8) -> (u32, u32) {
        let (lo, hi) = self.owned_z(task, depth);
        if lo == hi {
            return (lo, lo);
        }
        let side = 1u32 << depth;
        (
            lo.saturating_sub(self.halo),
            hi.saturating_add(self.halo).min(side),
        )
    }
}

/// What one slab task did.
#[derive(Clone, Debug)]
pub struct SlabTaskReport {
    /// Task `K` of `tasks`.
    pub task: u32,
    /// `N`.
    pub tasks: u32,
    /// The plan the task followed.
    pub plan: SlabPlan,
    /// True when the coarse levels were read from `coarse.bin`, false when solved here.
    pub coarse_loaded: bool,
    /// Seconds of the set-up (hierarchy, splat, constraints), the same in every task.
    pub setup_seconds: f64,
    /// Seconds solving (or reading) the coarse levels.
    pub coarse_seconds: f64,
    /// The fine levels as this task solved them (its region only).
    pub levels: Vec<LevelReport>,
    /// Nodes of the fine levels this task owns.
    pub owned_nodes: u64,
    /// Wall time of the task, seconds.
    pub seconds: f64,
}

/// An error about job `job`.
fn job_error(job: &Path, message: String) -> Error {
    Error::Job {
        path: job.to_path_buf(),
        message,
    }
}

/// What a slab file must match: the options, the store's point count and level sizes.
fn fingerprint(params: &PoissonParams, store: &OctreeStore) -> u64 {
    let mut hash = fnv1a(FNV_OFFSET, format!("{params:?}").as_bytes());
    hash = fnv1a(hash, &store.point_count().to_le_bytes());
    for d in 0..=store.depth() {
        hash = fnv1a(hash, &(store.level(d).len() as u64).to_le_bytes());
    }
    hash
}

/// Checks the task numbers and the options a slab solve supports.
fn check_task(job: &Path, params: &PoissonParams, task: u32, tasks: u32) -> Result<()> {
    if tasks == 0 || task >= tasks {
        return Err(Error::InvalidArgument(format!(
            "--task {task} --tasks {tasks}: K must be below N"
        )));
    }
    if params.refine_passes > 0 {
        return Err(job_error(
            job,
            "--refine-passes is not available with slab tasks (--task K --tasks N); \
             solve in one process for it"
                .into(),
        ));
    }
    Ok(())
}

/// Runs slab task `task` of `tasks` of job `job`'s solve (see the module doc) with a halo of
/// `halo` cells, writing `solve/slabs/slab-K-of-N.bin` (and `coarse.bin` when it is missing).
///
/// # Errors
/// `Error::InvalidArgument` unless `task < tasks`; `Error::Job` with `--refine-passes`; the
/// errors of the solve and of the files.
pub fn solve_slab_task(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
    task: u32,
    tasks: u32,
    halo: u32,
) -> Result<SlabTaskReport> {
    let start = Instant::now();
    check_task(job, params, task, tasks)?;
    let dir = JobDir::new(job);
    let store = OctreeStore::open(&dir.store())?;
    let slabs = dir.solve_slabs_dir();
    std::fs::create_dir_all(&slabs).map_err(|e| Error::io(&slabs, e))?;
    let scratch = match memory {
        None => Scratch::in_memory(),
        Some(budget) => Scratch::files(
            &dir.solve_slab_scratch(task),
            budget / storage::SCRATCH_SHARE,
        )?,
    };
    let input = TreeInput::from_store(&store);
    let mut solver = PoissonSolver::new_in(&input, params, scratch)?;
    let setup_seconds = start.elapsed().as_secs_f64();
    let plan = SlabPlan::new(solver.tree(), params.full_depth, tasks, halo);
    let print = fingerprint(params, &store);
    let coarse_start = Instant::now();
    let coarse_loaded = restore_coarse(&dir.solve_coarse(), &mut solver, &plan, print)?;
    if !coarse_loaded {
        for _ in 0..=plan.coarse_depth {
            solver.solve_next_level()?;
        }
        save_coarse(&dir.solve_coarse(), &solver, &plan, print)?;
    }
    let coarse_seconds = coarse_start.elapsed().as_secs_f64();
    let mut levels = Vec::new();
    for d in plan.fine_levels() {
        levels.push(solver.solve_next_level_within(Some(plan.region_z(task, d)))?);
    }
    let owned_nodes = save_slab(
        &dir.solve_slab(task, tasks),
        &solver,
        &plan,
        task,
        print,
        &levels,
    )?;
    Ok(SlabTaskReport {
        task,
        tasks,
        plan,
        coarse_loaded,
        setup_seconds,
        coarse_seconds,
        levels,
        owned_nodes,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Appends the FNV-1a of `body` and writes it to `path` atomically.
fn write_checked(path: &Path, body: Vec<u8>) -> Result<()> {
    let sum = fnv1a(FNV_OFFSET, &body);
    let mut file = AtomicFile::create(path)?;
    file.write_all(&body)?;
    file.write_all(&sum.to_le_bytes())?;
    file.commit()
}

/// The body of the file `path` when its checksum holds (`None`: missing); an error for a
/// damaged one.
fn read_checked(path: &Path) -> Result<Option<Vec<u8>>> {
    let mut bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(path, e)),
    };
    let Some(split) = bytes.len().checked_sub(8) else {
        return Err(Error::format(path, "too short for a slab solve file"));
    };
    let mut sum = [0u8; 8];
    sum.copy_from_slice(&bytes[split..]);
    bytes.truncate(split);
    if fnv1a(FNV_OFFSET, &bytes) != u64::from_le_bytes(sum) {
        return Err(Error::format(path, "checksum mismatch (a damaged file)"));
    }
    Ok(Some(bytes))
}

/// A level's report as words (only what does not depend on the run: no times).
fn report_words(w: &mut ColumnWriter, r: &LevelReport) {
    w.word(u64::from(r.iterations))
        .word(r.nonzeros)
        .word(r.residual_before.to_bits())
        .word(r.residual_after.to_bits());
}

/// The report of level `depth` of `nodes` nodes read back from [`report_words`].
fn read_report(
    r: &mut ColumnReader<'_>,
    depth: u8,
    nodes: usize,
    method: &str,
) -> Option<LevelReport> {
    Some(LevelReport {
        depth,
        nodes: nodes as u64,
        iterations: u32::try_from(r.word()?).ok()?,
        nonzeros: r.word()?,
        residual_before: f64::from_bits(r.word()?),
        residual_after: f64::from_bits(r.word()?),
        method: method.to_string(),
        ..LevelReport::default()
    })
}

/// Writes the solved coarse levels of `solver` to `path`.
fn save_coarse(path: &Path, solver: &PoissonSolver, plan: &SlabPlan, print: u64) -> Result<()> {
    let mut w = ColumnWriter::new();
    w.word(COARSE_MAGIC)
        .word(SLAB_VERSION)
        .word(print)
        .word(u64::from(plan.coarse_depth));
    for (d, report) in (0..=plan.coarse_depth).zip(&solver.reports) {
        let x = solver
            .level_solution(d)
            .ok_or_else(|| Error::InvalidArgument(format!("coarse level {d} is not solved")))?;
        w.column(x);
        report_words(&mut w, report);
    }
    write_checked(path, w.finish())
}

/// A coarse level's coefficients and report.
type CoarseLevel = (Vec<f64>, LevelReport);

/// The coarse levels and their reports from `path` when it holds those of this plan and
/// fingerprint; `None` when it is missing or made for something else.
fn read_coarse(
    path: &Path,
    tree: &super::Hierarchy,
    plan: &SlabPlan,
    print: u64,
) -> Result<Option<Vec<CoarseLevel>>> {
    let Some(body) = read_checked(path)? else {
        return Ok(None);
    };
    let mut r = ColumnReader::new(&body);
    let head = [r.word(), r.word(), r.word(), r.word()];
    if head
        != [
            Some(COARSE_MAGIC),
            Some(SLAB_VERSION),
            Some(print),
            Some(u64::from(plan.coarse_depth)),
        ]
    {
        return Ok(None);
    }
    let mut levels = Vec::new();
    for d in 0..=plan.coarse_depth {
        let n = tree.len(d);
        let level = r
            .column_of::<f64>(n)
            .and_then(|x| read_report(&mut r, d, n, "cg").map(|rep| (x, rep)));
        match level {
            Some(level) => levels.push(level),
            None => {
                return Err(Error::format(
                    path,
                    format!("level {d} does not fit the tree"),
                ))
            }
        }
    }
    Ok(Some(levels))
}

/// Installs the coarse levels of `path` into `solver`; false (nothing installed) when the
/// file is missing, damaged (logged) or of other options.
fn restore_coarse(
    path: &Path,
    solver: &mut PoissonSolver,
    plan: &SlabPlan,
    print: u64,
) -> Result<bool> {
    let levels = match read_coarse(path, solver.tree(), plan, print) {
        Ok(Some(levels)) => levels,
        Ok(None) => return Ok(false),
        Err(e) => {
            log::warn!("{e}; solving the coarse levels again");
            return Ok(false);
        }
    };
    for (x, report) in levels {
        solver.restore_next_level(x, report)?;
    }
    Ok(true)
}

/// Writes slab `task`'s owned coefficients of every fine level to `path`; returns how many.
fn save_slab(
    path: &Path,
    solver: &PoissonSolver,
    plan: &SlabPlan,
    task: u32,
    print: u64,
    levels: &[LevelReport],
) -> Result<u64> {
    let mut w = ColumnWriter::new();
    w.word(SLAB_MAGIC)
        .word(SLAB_VERSION)
        .word(print)
        .word(u64::from(task))
        .word(u64::from(plan.tasks))
        .word(u64::from(plan.coarse_depth))
        .word(u64::from(plan.halo));
    w.column(&plan.bounds);
    let mut owned = 0;
    for (d, report) in plan.fine_levels().zip(levels) {
        let x = solver
            .level_solution(d)
            .ok_or_else(|| Error::InvalidArgument(format!("fine level {d} is not solved")))?;
        let (lo, hi) = plan.owned_z(task, d);
        let coords = &solver.tree().level(d).coords;
        let mine: Vec<u32> = (0..coords.len() as u32)
            .filter(|&i| (lo..hi).contains(&coords[i as usize][2]))
            .collect();
        let values: Vec<f64> = mine.iter().map(|&i| x[i as usize]).collect();
        owned += mine.len() as u64;
        w.column(&mine).column(&values);
        report_words(&mut w, report);
    }
    write_checked(path, w.finish())?;
    Ok(owned)
}

/// The slab files in `slabs`: `(K, N, path)` of each `slab-K-of-N.bin`, by N then K.
fn slab_files(slabs: &Path) -> Vec<(u32, u32, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(slabs) else {
        return Vec::new();
    };
    let mut found: Vec<(u32, u32, PathBuf)> = entries
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let (k, n) = name
                .strip_prefix("slab-")?
                .strip_suffix(".bin")?
                .split_once("-of-")?;
            Some((k.parse().ok()?, n.parse().ok()?, e.path()))
        })
        .collect();
    found.sort_by_key(|&(k, n, _)| (n, k));
    found
}

/// How many slab task files of how many tasks job `job` holds (the largest `N` when files of
/// several are there); `None` without any.
pub(crate) fn tasks_saved(job: &JobDir) -> Option<(usize, u32)> {
    let files = slab_files(&job.solve_slabs_dir());
    let tasks = files.last()?.1;
    Some((files.iter().filter(|f| f.1 == tasks).count(), tasks))
}

/// The finish step: when job `job` has slab files, assembles them (and the coarse levels)
/// into the solve's files (`level-DD.coef`, a finished `state.bin` with the iso-value) and
/// returns the solution; `None` when there are no slab files (the solve runs in one
/// process). The slab folder is removed once the solve is saved.
///
/// # Errors
/// `Error::Job` naming the missing slab files, or those made with other options, another
/// store or another number of tasks; `Error::Format` for a damaged file.
pub(crate) fn assemble(
    job: &Path,
    store: &OctreeStore,
    params: &PoissonParams,
    memory: Option<u64>,
    mut on_level: impl FnMut(&LevelReport, bool),
) -> Result<Option<Solution>> {
    let dir = JobDir::new(job);
    let slabs = dir.solve_slabs_dir();
    let files = slab_files(&slabs);
    let Some(&(_, tasks, _)) = files.first() else {
        return Ok(None);
    };
    let rerun = |what: String| {
        job_error(
            job,
            format!(
                "{what}: run `octosurf solve --job {} --task K --tasks N` for every K with \
                 these options, or remove {} to solve in one process",
                job.display(),
                slabs.display()
            ),
        )
    };
    if let Some((_, other, _)) = files.iter().find(|f| f.1 != tasks) {
        return Err(rerun(format!(
            "{} holds slab files of {tasks} and of {other} tasks",
            slabs.display()
        )));
    }
    let missing: Vec<String> = (0..tasks)
        .filter(|&k| !files.iter().any(|f| f.0 == k))
        .map(|k| dir.solve_slab(k, tasks).display().to_string())
        .collect();
    if !missing.is_empty() {
        return Err(job_error(
            job,
            format!(
                "{} of the {tasks} slab tasks have not finished; missing {}: run \
                 `octosurf solve --job {} --task K --tasks {tasks}` for them, then this again",
                missing.len(),
                missing.join(", "),
                job.display()
            ),
        ));
    }
    check_task(job, params, 0, tasks)?;
    let sdir = SolveDir::in_job(job);
    let scratch = storage::scratch_for(&sdir, memory)?;
    let input = TreeInput::from_store(store);
    let tree = super::Hierarchy::build_in(&input.level_keys(), &scratch)?;
    let print = fingerprint(params, store);
    let first_halo = read_slab_head(&dir.solve_slab(0, tasks))?.halo;
    let plan = SlabPlan::new(&tree, params.full_depth, tasks, first_halo);
    let Some(coarse) = read_coarse(&dir.solve_coarse(), &tree, &plan, print)? else {
        return Err(rerun(format!(
            "{} is missing or was made with other options",
            dir.solve_coarse().display()
        )));
    };
    let mut coefficients: Vec<MappedVec<f64>> = Vec::new();
    let mut reports = Vec::new();
    for (x, report) in coarse {
        let mut mapped = scratch.zeroed(x.len(), "coefficients")?;
        mapped.copy_from_slice(&x);
        coefficients.push(mapped);
        reports.push(report);
    }
    let mut seen: Vec<Vec<bool>> = Vec::new();
    for d in plan.fine_levels() {
        coefficients.push(scratch.zeroed(tree.len(d), "coefficients")?);
        seen.push(vec![false; tree.len(d)]);
        reports.push(LevelReport {
            depth: d,
            nodes: tree.len(d) as u64,
            method: "gauss-seidel/slabs".into(),
            iterations: params.iters,
            ..LevelReport::default()
        });
    }
    for k in 0..tasks {
        let path = dir.solve_slab(k, tasks);
        fill_from_slab(
            &path,
            &plan,
            k,
            print,
            &mut coefficients,
            &mut seen,
            &mut reports,
        )
        .map_err(|e| match e {
            SlabProblem::Stale(what) => rerun(format!("{}: {what}", path.display())),
            SlabProblem::Damaged(what) => Error::format(&path, what),
        })?;
    }
    for (d, seen) in plan.fine_levels().zip(&seen) {
        if let Some(i) = seen.iter().position(|s| !s) {
            return Err(rerun(format!(
                "node {i} of level {d} is in no slab file of {}",
                slabs.display()
            )));
        }
    }
    let basis = super::bspline::Basis1d {
        degree: params.degree,
        boundary: params.boundary,
    };
    let elements = super::elements::Elements::new(basis, tree.depth());
    let mut solution = Solution {
        tree,
        elements,
        coefficients,
        iso: 0.0,
        reports: reports.clone(),
        phases: Vec::new(),
    };
    solution.iso = iso_value(&solution, &input);
    save_assembled(&sdir, store, params, &solution, reports, &mut on_level)?;
    std::fs::remove_dir_all(&slabs).map_err(|e| Error::io(&slabs, e))?;
    Ok(Some(solution))
}

/// Writes the assembled levels and a finished state (the same files as a one-process solve).
fn save_assembled(
    sdir: &SolveDir,
    store: &OctreeStore,
    params: &PoissonParams,
    solution: &Solution,
    reports: Vec<LevelReport>,
    on_level: &mut impl FnMut(&LevelReport, bool),
) -> Result<()> {
    std::fs::create_dir_all(sdir.root()).map_err(|e| Error::io(sdir.root(), e))?;
    for (d, x) in solution.coefficients.iter().enumerate() {
        sdir.save_level(d as u8, x)?;
    }
    for report in &reports {
        on_level(report, false);
    }
    let state = SolveState {
        version: storage::STATE_VERSION,
        params: params.clone(),
        point_count: store.point_count(),
        level_counts: (0..=store.depth())
            .map(|d| store.level(d).len() as u64)
            .collect(),
        levels_done: store.depth() + 1,
        reports,
        iso_bits: Some(solution.iso.to_bits()),
        refined: false,
    };
    sdir.save_state(&state)
}

/// Why a slab file cannot be assembled.
enum SlabProblem {
    /// Made for other options, another store, another plan.
    Stale(String),
    /// Not a slab file of this layout.
    Damaged(String),
}

/// The first words of a slab file.
struct SlabHead {
    print: u64,
    task: u64,
    tasks: u64,
    coarse_depth: u64,
    halo: u32,
}

/// Reads the head of a slab file from `r`.
fn slab_head(r: &mut ColumnReader<'_>) -> Option<SlabHead> {
    if r.word()? != SLAB_MAGIC || r.word()? != SLAB_VERSION {
        return None;
    }
    Some(SlabHead {
        print: r.word()?,
        task: r.word()?,
        tasks: r.word()?,
        coarse_depth: r.word()?,
        halo: u32::try_from(r.word()?).ok()?,
    })
}

/// The head of the slab file `path`.
fn read_slab_head(path: &Path) -> Result<SlabHead> {
    let body = read_checked(path)?.ok_or_else(|| Error::format(path, "missing"))?;
    slab_head(&mut ColumnReader::new(&body))
        .ok_or_else(|| Error::format(path, "not a slab solve file of this version"))
}

/// Copies slab `task`'s coefficients from `path` into `coefficients` (index = depth),
/// marking them in `seen` (index = fine level) and folding its residuals into `reports`.
fn fill_from_slab(
    path: &Path,
    plan: &SlabPlan,
    task: u32,
    print: u64,
    coefficients: &mut [MappedVec<f64>],
    seen: &mut [Vec<bool>],
    reports: &mut [LevelReport],
) -> std::result::Result<(), SlabProblem> {
    let damaged = |what: &str| SlabProblem::Damaged(what.to_string());
    let body = read_checked(path)
        .map_err(|e| SlabProblem::Damaged(e.to_string()))?
        .ok_or_else(|| damaged("missing"))?;
    let mut r = ColumnReader::new(&body);
    let head = slab_head(&mut r).ok_or_else(|| damaged("not a slab solve file of this version"))?;
    if head.print != print || head.coarse_depth != u64::from(plan.coarse_depth) {
        return Err(SlabProblem::Stale(
            "made with other solver options or on another octree".into(),
        ));
    }
    if head.task != u64::from(task) || head.tasks != u64::from(plan.tasks) {
        return Err(SlabProblem::Stale(format!(
            "holds task {} of {}",
            head.task, head.tasks
        )));
    }
    if head.halo != plan.halo || r.column::<u32>().as_deref() != Some(&plan.bounds[..]) {
        return Err(SlabProblem::Stale(
            "made with another slab plan than the other tasks'".into(),
        ));
    }
    for (i, d) in plan.fine_levels().enumerate() {
        let x = &mut coefficients[usize::from(d)];
        let indices = r.column::<u32>().ok_or_else(|| damaged("cut short"))?;
        let values = r
            .column_of::<f64>(indices.len())
            .ok_or_else(|| damaged("cut short"))?;
        for (&n, &v) in indices.iter().zip(&values) {
            let n = n as usize;
            if n >= x.len() || seen[i][n] {
                return Err(damaged(&format!("node {n} of level {d} out of place")));
            }
            x[n] = v;
            seen[i][n] = true;
        }
        let level = read_report(&mut r, d, 0, "").ok_or_else(|| damaged("cut short"))?;
        let report = &mut reports[usize::from(d)];
        report.residual_before = report.residual_before.max(level.residual_before);
        report.residual_after = report.residual_after.max(level.residual_after);
    }
    if !r.is_done() {
        return Err(damaged("longer than its levels"));
    }
    Ok(())
}
