//! The solve as slab tasks of a cluster array job (domain decomposition): the coarse levels
//! `0..=full_depth` (conjugate gradients) are solved whole, the finer Gauss–Seidel levels are
//! cut into z-slabs, and task `K` of `N` solves the cascade of the fine levels on its slab
//! and a halo, keeping only its own slab's coefficients. A finish step assembles the slabs
//! into the one coefficient field per level that `extract` reads, so the mesh cannot crack
//! across slabs: there is one global field, not one per slab.
//!
//! ```text
//! DIR/solve/slabs/coarse.bin        what the tasks share (below), made by the coarse step
//!                                   (`solve_coarse_levels`, a plan's job before the slab
//!                                   tasks), else by the first task to come, under
//!                                   solve/slabs/coarse.lock, which the others wait on before
//!                                   they allocate anything; a task that finds it missing or
//!                                   damaged once it holds the lock (its maker was killed)
//!                                   makes it itself
//! DIR/solve/slabs/scratch-coarse/   the coarse step's scratch arrays under a memory budget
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
//! What the tasks share, made once with the whole set-up (`coarse.bin`, written straight
//! from the set-up's arrays, which its maker drops before a task's own set-up): the solved coarse
//! levels; of every level up to the *shared depth* (two above the finest, at least the
//! coarse depth; together about a sixteenth of the finest level's nodes) the splatted
//! field, the samples' density counts and the constraints; the cloud's surface area and
//! splat histogram. A task's own set-up is then cut to its slab: it splats, at the two
//! finest levels only, the samples of the finest nodes within its region of the shallower
//! of them plus a margin (`SETUP_MARGIN`: every sample whose splat meets a region node's
//! support), computes those two levels' constraints for its region's nodes only, and
//! corrects and relaxes each fine level over its region only. Every number a task computes
//! for its region is the number the whole set-up gives there, bit for bit (tested: the slab
//! files are those of tasks that set up the whole tree), so the cut changes the cost, not
//! the result. What stays whole in every task is the tree's topology (`Hierarchy`), the
//! samples' noise scatter (`noise::leaf_scatter`, which bounds the splatting depths and
//! weighs the screening samples) and the screening samples.
//!
//! With `--refine-passes P` a task makes, after its cascade, the P passes over its regions
//! (each fine level re-solved on its region with every other level fixed, the finer ones'
//! regions narrower) and keeps its own nodes' refined coefficients too; the assembly saves
//! them as the solve's `refined-DD.coef`.
//!
//! A task's file depends only on the store, the options, `K` and `N`: a task run again, in
//! any order, at once with the others or on another thread count, writes the same bytes.
//!
//! The residuals a task reports are those of its own nodes (with its halo's values); the
//! assembled level's are their root sum of squares over the tasks, a whole-level figure of
//! the patchwork, not recomputed on the assembled field.
//!
//! # References
//! - M. Kazhdan, H. Hoppe, "Distributed Poisson Surface Reconstruction", Computer Graphics
//!   Forum 2023 (slabs of the fine levels with overlapping halos, coarse levels solved once).

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{Error, Result, SolveError};
use crate::io::atomic::AtomicFile;
use crate::job::columns::{ColumnReader, ColumnWriter};
use crate::job::identity::{fnv1a, FNV_OFFSET};
use crate::job::{JobDir, StateGate};
use crate::octree::OctreeStore;
use crate::poisson::density::Splat;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::storage::{self, SolveDir, SolveState};
use crate::poisson::{
    iso_value, LevelReport, PhaseReport, PoissonParams, PoissonSolver, Solution, TreeInput,
};

/// Halo of a slab at each fine level, in cells of that level (measured in
/// `benches/results/2026-12-24-slab-solve.md`).
pub const DEFAULT_HALO: u32 = 8;

/// Cells of level `shared_depth + 1` by which a task's samples reach beyond its region there
/// (the widest of the levels it sets up): every sample whose splat at those levels meets the
/// support of a region node's function is splatted (a splat reaches 1.5 cells of its depth
/// beyond the sample, moved by at most half a cell, `median.rs`; a function's support 1.5
/// cells beyond its node).
const SETUP_MARGIN: u32 = 6;

/// First word of a slab file.
const SLAB_MAGIC: u64 = u64::from_le_bytes(*b"OCTSLAB1");
/// First word of the coarse levels' file.
const COARSE_MAGIC: u64 = u64::from_le_bytes(*b"OCTCOAR1");
/// Version of both layouts.
const SLAB_VERSION: u64 = 2;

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
        let coarse_depth = SharedLevels::of(full_depth, depth).coarse_depth;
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
        self.widened(task, depth, self.halo)
    }

    /// Slab `task`'s own z-cells of level `depth` widened by `cells` (empty for an empty slab).
    fn widened(&self, task: u32, depth: u8, cells: u32) -> (u32, u32) {
        let (lo, hi) = self.owned_z(task, depth);
        if lo == hi {
            return (lo, lo);
        }
        let side = 1u32 << depth;
        (lo.saturating_sub(cells), hi.saturating_add(cells).min(side))
    }

    /// Slab `task`'s region and own nodes at fine level `depth`.
    pub(crate) fn region(&self, task: u32, depth: u8) -> Region {
        Region {
            relaxed: self.region_z(task, depth),
            owned: self.owned_z(task, depth),
        }
    }

    /// The deepest level whose field, densities and constraints the tasks share (solved once
    /// with the whole set-up): two above the finest, at least the coarse depth. The levels
    /// below hold about a sixteenth of the finest level's nodes.
    pub fn shared_depth(&self) -> u8 {
        shared_depth_of(self.coarse_depth, self.depth)
    }

    /// The levels of the tasks' shared file.
    fn shared_levels(&self) -> SharedLevels {
        SharedLevels {
            coarse_depth: self.coarse_depth,
            shared_depth: self.shared_depth(),
        }
    }

    /// What slab `task`'s set-up computes: the regions of the levels below the shared depth,
    /// from the samples of the finest nodes within [`SETUP_MARGIN`] cells of the widest of
    /// them (the shallowest's).
    pub(crate) fn window(&self, task: u32) -> SetupWindow {
        let shared_depth = self.shared_depth();
        let levels = (0..=self.depth)
            .map(|d| {
                if d > shared_depth {
                    self.region_z(task, d)
                } else {
                    (0, 0)
                }
            })
            .collect();
        let leaves = if shared_depth < self.depth {
            let widest = shared_depth + 1;
            let (lo, hi) = self.widened(task, widest, self.halo.saturating_add(SETUP_MARGIN));
            let shift = self.depth - widest;
            (lo << shift, hi << shift)
        } else {
            (0, 0)
        };
        SetupWindow {
            leaves,
            shared_depth,
            levels,
        }
    }
}

/// [`SlabPlan::shared_depth`] of a tree of depth `depth` whose levels up to `coarse_depth`
/// are solved whole.
fn shared_depth_of(coarse_depth: u8, depth: u8) -> u8 {
    coarse_depth.max(depth.saturating_sub(2)).min(depth)
}

/// The levels of the tasks' shared file (`coarse.bin`): solved whole up to `coarse_depth`,
/// set up whole up to `shared_depth`. They depend only on the store's depth and the options,
/// not on the tree or the number of tasks, so the file can be made before either is known.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct SharedLevels {
    coarse_depth: u8,
    shared_depth: u8,
}

impl SharedLevels {
    /// The shared levels of a store of depth `depth` solved with `--full-depth full_depth`.
    fn of(full_depth: u8, depth: u8) -> SharedLevels {
        let coarse_depth = full_depth.min(depth);
        SharedLevels {
            coarse_depth,
            shared_depth: shared_depth_of(coarse_depth, depth),
        }
    }
}

/// What a slab task's solver set-up computes (`PoissonSolver::new_within`).
#[derive(Clone, Debug)]
pub(crate) struct SetupWindow {
    /// The finest z-cells `lo..hi` of the nodes whose samples are splatted.
    pub leaves: (u32, u32),
    /// The levels `0..=shared_depth` come from the tasks' shared file.
    pub shared_depth: u8,
    /// Per depth, the z-cells `lo..hi` whose constraints are computed (`lo == hi`: none).
    levels: Vec<(u32, u32)>,
}

impl SetupWindow {
    /// The z-cells of level `depth` whose constraints are computed.
    pub(crate) fn level(&self, depth: u8) -> (u32, u32) {
        self.levels
            .get(usize::from(depth))
            .copied()
            .unwrap_or((0, 0))
    }

    /// True when some constraints of level `depth` are computed.
    pub(crate) fn wants_level(&self, depth: u8) -> bool {
        let (lo, hi) = self.level(depth);
        lo < hi
    }
}

/// A slab task's part of a fine level: the z-cells it relaxes and those it owns.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Region {
    /// Relaxed: its own widened by the halo.
    pub relaxed: (u32, u32),
    /// Its own (the nodes whose coefficients it keeps and whose residuals it reports).
    pub owned: (u32, u32),
}

impl Region {
    /// `‖v‖₂` over the owned nodes of `level` (`v`: a value per node), summed in node order.
    pub(crate) fn owned_norm(&self, level: &super::tree::Level, v: &[f64]) -> f64 {
        let (lo, hi) = self.owned;
        level
            .coords
            .iter()
            .zip(v)
            .filter(|(c, _)| (lo..hi).contains(&c[2]))
            .map(|(_, x)| x * x)
            .sum::<f64>()
            .sqrt()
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
    /// Seconds of the set-up (hierarchy, then splat and constraints of the task's window).
    pub setup_seconds: f64,
    /// Seconds solving (with the whole set-up), reading or waiting for the coarse levels.
    pub coarse_seconds: f64,
    /// The set-up's phases (hierarchy, then the window's splat, screening samples and
    /// constraints), wall time each.
    pub phases: Vec<PhaseReport>,
    /// The fine levels as this task solved them (its region only; the residuals are its own
    /// nodes').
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

/// What the coarse step of the slab tasks did (`solve_coarse_levels`).
#[derive(Clone, Debug)]
pub struct CoarseReport {
    /// True when this call made `coarse.bin`, false when it was there already.
    pub made: bool,
    /// The file, `solve/slabs/coarse.bin`.
    pub file: PathBuf,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// The step before the slab tasks of job `job`'s solve: makes what they share,
/// `solve/slabs/coarse.bin` (the coarse levels solved and the shared levels set up, with the
/// whole set-up), unless it is there for these options and this store. A plan runs it as
/// its own job so that no slab task waits for another; a slab task that finds the file
/// missing makes it itself.
///
/// # Errors
/// The errors of the solve and of the files.
pub fn solve_coarse_levels(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
) -> Result<CoarseReport> {
    let start = Instant::now();
    params.validate()?;
    let dir = JobDir::new(job);
    let (store, scratch) = open_for_slabs(&dir, memory, &dir.solve_coarse_scratch())?;
    let input = TreeInput::from_store(&store);
    let file = SharedFile::of(&dir, params, &store);
    let made = file.make_unless_ready(&input, params, &scratch)?;
    Ok(CoarseReport {
        made,
        file: file.path,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Job `dir`'s store, its slab folder (made when missing) and scratch arrays in
/// `scratch_dir` under `memory` (in memory without a budget).
fn open_for_slabs(
    dir: &JobDir,
    memory: Option<u64>,
    scratch_dir: &Path,
) -> Result<(OctreeStore, Scratch)> {
    let store = OctreeStore::open(&dir.store())?;
    storage::advise_store(&store, memory);
    let slabs = dir.solve_slabs_dir();
    std::fs::create_dir_all(&slabs).map_err(|e| Error::io(&slabs, e))?;
    let scratch = match memory {
        None => Scratch::in_memory(),
        Some(budget) => Scratch::files(scratch_dir, budget / storage::SCRATCH_SHARE)?,
    };
    Ok((store, scratch))
}

/// Runs slab task `task` of `tasks` of job `job`'s solve (see the module doc) with a halo of
/// `halo` cells, writing `solve/slabs/slab-K-of-N.bin` (and `coarse.bin` when it is missing:
/// the first task to come makes it while the others wait for it, before they allocate
/// anything).
///
/// # Errors
/// `Error::InvalidArgument` unless `task < tasks`; the errors of the solve and of the files.
pub fn solve_slab_task(
    job: &Path,
    params: &PoissonParams,
    memory: Option<u64>,
    task: u32,
    tasks: u32,
    halo: u32,
) -> Result<SlabTaskReport> {
    let start = Instant::now();
    crate::job::check_task(u64::from(task), u64::from(tasks))?;
    let dir = JobDir::new(job);
    let (store, scratch) = open_for_slabs(&dir, memory, &dir.solve_slab_scratch(task))?;
    let input = TreeInput::from_store(&store);
    let file = SharedFile::of(&dir, params, &store);
    // The shared levels first, before this task allocates anything of its own: the first
    // task to come makes them (and drops that whole set-up before its slab's), the others
    // wait for its file holding nothing but the store's map.
    let clock = Instant::now();
    let coarse_loaded = !file.make_unless_ready(&input, params, &scratch)?;
    let coarse_seconds = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let tree = super::Hierarchy::build_in(&input.level_keys(), &scratch)?;
    let plan = SlabPlan::new(&tree, params.full_depth, tasks, halo);
    let hierarchy_seconds = clock.elapsed().as_secs_f64();
    let share = file.read(&tree)?.ok_or_else(|| {
        job_error(
            job,
            format!(
                "{} does not fit the store's tree: remove it and run the slab tasks again",
                file.path.display()
            ),
        )
    })?;
    let clock = Instant::now();
    let window = plan.window(task);
    let mut solver =
        PoissonSolver::new_within(&input, params, scratch.clone(), tree, (&window, share))?;
    let setup_seconds = hierarchy_seconds + clock.elapsed().as_secs_f64();
    let mut phases = vec![PhaseReport {
        name: "hierarchy".into(),
        seconds: hierarchy_seconds,
        bytes_read: 0,
        bytes_written: 0,
    }];
    phases.extend(solver.setup_phases().iter().cloned());
    let mut levels = Vec::new();
    for d in plan.fine_levels() {
        levels.push(solver.solve_next_level_within(Some(plan.region(task, d)))?);
    }
    let mut owned = plan
        .fine_levels()
        .map(|d| {
            let indices = owned_indices(solver.tree(), &plan, task, d);
            let values = pick(&solver, d, &indices)?;
            Ok(OwnedLevel {
                indices,
                values,
                refined: Vec::new(),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    if params.refine_passes > 0 {
        solver.refine_within(|l| Some(plan.region(task, l)))?;
        for (level, d) in owned.iter_mut().zip(plan.fine_levels()) {
            level.refined = pick(&solver, d, &level.indices)?;
        }
    }
    let owned_nodes = save_slab(
        &dir.solve_slab(task, tasks),
        &owned,
        &plan,
        task,
        file.print,
        &levels,
    )?;
    Ok(SlabTaskReport {
        task,
        tasks,
        plan,
        coarse_loaded,
        setup_seconds,
        coarse_seconds,
        phases,
        levels,
        owned_nodes,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A coarse level's coefficients and report.
type CoarseLevel = (Vec<f64>, LevelReport);

/// What the slab tasks of a plan share (`coarse.bin`), made once with the whole set-up: the
/// solved coarse levels, and of every level up to the shared depth the splatted field, the
/// density counts (kernel levels) and the constraints, with the whole cloud's area and
/// splat histogram. A task's own set-up then needs only the samples near its slab.
pub(crate) struct Shared {
    /// Levels `0..=coarse_depth`, solved.
    pub coarse: Vec<CoarseLevel>,
    area: f64,
    histogram: Vec<u64>,
    /// Per level `0..=shared_depth`.
    field: Vec<Vec<[f64; 3]>>,
    /// Per level `0..=shared_depth` (empty where no sample's kernel is).
    counts: Vec<Vec<f64>>,
    /// Per level `coarse_depth + 1..=shared_depth`.
    constraints: Vec<Vec<f64>>,
    coarse_depth: u8,
}

impl Shared {
    /// The density counts (every level; empty past the shared depth), placed by `scratch`.
    pub(crate) fn counts(&mut self, scratch: &Scratch) -> Result<Vec<MappedVec<f64>>> {
        std::mem::take(&mut self.counts)
            .iter()
            .map(|c| placed(scratch, c, "counts"))
            .collect()
    }

    /// Replaces the levels of `splat` up to the shared depth with the whole cloud's, and its
    /// area and histogram.
    pub(crate) fn install_field(&mut self, splat: &mut Splat, scratch: &Scratch) -> Result<()> {
        for (d, field) in std::mem::take(&mut self.field).into_iter().enumerate() {
            splat.field[d] = placed(scratch, &field, "field")?;
        }
        splat.area = self.area;
        splat.level_used = self.histogram.iter().map(|&h| h > 0).collect();
        splat.depth_histogram = std::mem::take(&mut self.histogram);
        Ok(())
    }

    /// Sets the constraints of the fine levels up to the shared depth.
    pub(crate) fn install_constraints(
        &mut self,
        constraints: &mut [MappedVec<f64>],
        scratch: &Scratch,
    ) -> Result<()> {
        let first = usize::from(self.coarse_depth) + 1;
        for (i, b) in std::mem::take(&mut self.constraints)
            .into_iter()
            .enumerate()
        {
            constraints[first + i] = placed(scratch, &b, "constraints")?;
        }
        Ok(())
    }
}

/// `values` in an array placed by `scratch`.
fn placed<T: bytemuck::Pod>(scratch: &Scratch, values: &[T], what: &str) -> Result<MappedVec<T>> {
    let mut mapped = scratch.zeroed(values.len(), what)?;
    mapped.copy_from_slice(values);
    Ok(mapped)
}

/// The tasks' shared file (`coarse.bin`) of a solve's options and store, and its gate
/// (`coarse.lock`).
struct SharedFile {
    path: PathBuf,
    gate: PathBuf,
    levels: SharedLevels,
    print: u64,
}

impl SharedFile {
    /// The shared file of job `dir`'s slab tasks with `params` over `store`.
    fn of(dir: &JobDir, params: &PoissonParams, store: &OctreeStore) -> SharedFile {
        SharedFile {
            path: dir.solve_coarse(),
            gate: dir.solve_coarse_gate(),
            levels: SharedLevels::of(params.full_depth, store.depth()),
            print: fingerprint(params, store),
        }
    }

    /// The shared levels when the file holds this solve's (`None`: missing, made for
    /// something else, or damaged: logged).
    fn read(&self, tree: &super::Hierarchy) -> Result<Option<Shared>> {
        match read_shared(&self.path, tree, self.levels, self.print) {
            Ok(shared) => Ok(shared),
            Err(e) => {
                log::warn!("{e}; solving the coarse levels again");
                Ok(None)
            }
        }
    }

    /// True when the file is there, whole (its checksum holds), and made for this solve.
    fn ready(&self) -> bool {
        match read_checked(&self.path) {
            Ok(Some(body)) => {
                shared_head_matches(&mut ColumnReader::new(&body), self.levels, self.print)
            }
            _ => false,
        }
    }

    /// Makes the file unless it is ready; true when this call made it. Callers wait here,
    /// one at a time, while another makes it (a killed maker's gate is released by the
    /// kernel, and the next one makes it).
    fn make_unless_ready(
        &self,
        input: &TreeInput<'_>,
        params: &PoissonParams,
        scratch: &Scratch,
    ) -> Result<bool> {
        if self.ready() {
            return Ok(false);
        }
        let _gate = StateGate::enter(&self.gate)?;
        if self.ready() {
            return Ok(false);
        }
        self.make(input, params, scratch)?;
        Ok(true)
    }

    /// Makes the shared levels with the whole set-up (every sample splatted, every
    /// constraint), solves the coarse levels and writes the file straight from the set-up's
    /// arrays (no copy of them is held); all of it is dropped on return.
    fn make(&self, input: &TreeInput<'_>, params: &PoissonParams, scratch: &Scratch) -> Result<()> {
        let SharedLevels {
            coarse_depth,
            shared_depth,
        } = self.levels;
        let mut whole = PoissonSolver::new_in(input, params, scratch.clone())?;
        let counts = super::density::smoothed_counts(
            &whole.tree,
            &whole.elements,
            input,
            params.samples_per_node,
            scratch,
        )?;
        for _ in 0..=coarse_depth {
            whole.solve_next_level()?;
        }
        let mut w = ColumnWriter::new();
        shared_head(&mut w, self.levels, self.print);
        w.word(whole.splat.area.to_bits());
        w.column(&whole.splat.depth_histogram);
        for (d, report) in (0..=coarse_depth).zip(&whole.reports) {
            w.column(whole.level_solution(d).unwrap_or_default());
            report_words(&mut w, report);
        }
        let shared = 0..=usize::from(shared_depth);
        for field in &whole.splat.field[shared.clone()] {
            w.column(field);
        }
        for c in &counts[shared] {
            w.column(c);
        }
        for b in &whole.constraints[usize::from(coarse_depth) + 1..=usize::from(shared_depth)] {
            w.column(b);
        }
        write_checked(&self.path, w.finish())
    }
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

/// The first words of the tasks' shared file.
fn shared_head(w: &mut ColumnWriter, levels: SharedLevels, print: u64) {
    w.word(COARSE_MAGIC)
        .word(SLAB_VERSION)
        .word(print)
        .word(u64::from(levels.coarse_depth))
        .word(u64::from(levels.shared_depth));
}

/// True when `r` starts with the head [`shared_head`] writes for `levels` and `print`.
fn shared_head_matches(r: &mut ColumnReader<'_>, levels: SharedLevels, print: u64) -> bool {
    let head = [r.word(), r.word(), r.word(), r.word(), r.word()];
    head == [
        Some(COARSE_MAGIC),
        Some(SLAB_VERSION),
        Some(print),
        Some(u64::from(levels.coarse_depth)),
        Some(u64::from(levels.shared_depth)),
    ]
}

/// The shared levels from `path` when it holds those of `levels` and fingerprint; `None`
/// when it is missing or made for something else.
fn read_shared(
    path: &Path,
    tree: &super::Hierarchy,
    levels: SharedLevels,
    print: u64,
) -> Result<Option<Shared>> {
    let Some(body) = read_checked(path)? else {
        return Ok(None);
    };
    let mut r = ColumnReader::new(&body);
    if !shared_head_matches(&mut r, levels, print) {
        return Ok(None);
    }
    let misfit = |what: String| Error::format(path, format!("{what} does not fit the tree"));
    let area = r.word().map(f64::from_bits);
    let histogram = r.column_of::<u64>(usize::from(tree.depth()) + 1);
    let (Some(area), Some(histogram)) = (area, histogram) else {
        return Err(misfit("the head".into()));
    };
    let SharedLevels {
        coarse_depth,
        shared_depth,
    } = levels;
    let mut coarse = Vec::new();
    for d in 0..=coarse_depth {
        let n = tree.len(d);
        let level = r
            .column_of::<f64>(n)
            .and_then(|x| read_report(&mut r, d, n, "cg").map(|rep| (x, rep)));
        coarse.push(level.ok_or_else(|| misfit(format!("coarse level {d}")))?);
    }
    let mut field = Vec::new();
    for d in 0..=shared_depth {
        field.push(
            r.column_of::<[f64; 3]>(tree.len(d))
                .ok_or_else(|| misfit(format!("the field of level {d}")))?,
        );
    }
    let mut counts = Vec::new();
    for d in 0..=shared_depth {
        let c = r
            .column::<f64>()
            .filter(|c| c.is_empty() || c.len() == tree.len(d))
            .ok_or_else(|| misfit(format!("the counts of level {d}")))?;
        counts.push(c);
    }
    let mut constraints = Vec::new();
    for d in (coarse_depth + 1)..=shared_depth {
        constraints.push(
            r.column_of::<f64>(tree.len(d))
                .ok_or_else(|| misfit(format!("the constraints of level {d}")))?,
        );
    }
    if !r.is_done() {
        return Err(misfit("the end".into()));
    }
    Ok(Some(Shared {
        coarse,
        area,
        histogram,
        field,
        counts,
        constraints,
        coarse_depth,
    }))
}

/// A task's own nodes of a fine level and their coefficients: after the cascade, and after
/// the refinement passes (empty without).
struct OwnedLevel {
    indices: Vec<u32>,
    values: Vec<f64>,
    refined: Vec<f64>,
}

/// The nodes of fine level `depth` that slab `task` owns, ascending.
fn owned_indices(tree: &super::Hierarchy, plan: &SlabPlan, task: u32, depth: u8) -> Vec<u32> {
    let (lo, hi) = plan.owned_z(task, depth);
    let coords = &tree.level(depth).coords;
    (0..coords.len() as u32)
        .filter(|&i| (lo..hi).contains(&coords[i as usize][2]))
        .collect()
}

/// The coefficients of `indices` of solved level `depth`.
fn pick(solver: &PoissonSolver, depth: u8, indices: &[u32]) -> Result<Vec<f64>> {
    let x = solver
        .level_solution(depth)
        .ok_or_else(|| Error::InvalidArgument(format!("fine level {depth} is not solved")))?;
    Ok(indices.iter().map(|&i| x[i as usize]).collect())
}

/// Writes slab `task`'s owned coefficients of every fine level to `path`; returns how many.
fn save_slab(
    path: &Path,
    owned: &[OwnedLevel],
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
    for (level, report) in owned.iter().zip(levels) {
        w.column(&level.indices).column(&level.values);
        report_words(&mut w, report);
        w.column(&level.refined);
    }
    write_checked(path, w.finish())?;
    Ok(owned.iter().map(|l| l.indices.len() as u64).sum())
}

/// The slab files in `slabs`: `(K, N, path)` of each `slab-K-of-N.bin`, by N then K.
fn slab_files(slabs: &Path) -> Vec<(u32, u32, PathBuf)> {
    crate::job::task_files(slabs, "slab")
        .into_iter()
        .filter_map(|(k, n, path)| Some((u32::try_from(k).ok()?, u32::try_from(n).ok()?, path)))
        .collect()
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
/// The stage error (`SolveError`) naming the missing slab files, or those made with other
/// options, another store or another number of tasks; `Error::Format` for a damaged file.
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
    let rerun = |reason: String| {
        Error::stage(
            job,
            SolveError::SlabsUnusable {
                reason,
                folder: slabs.clone(),
            },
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
        return Err(Error::stage(
            job,
            SolveError::SlabsMissing { tasks, missing },
        ));
    }
    crate::job::check_task(0, u64::from(tasks))?;
    let sdir = SolveDir::in_job(job);
    let scratch = storage::scratch_for(&sdir, memory)?;
    let input = TreeInput::from_store(store);
    let tree = super::Hierarchy::build_in(&input.level_keys(), &scratch)?;
    let print = fingerprint(params, store);
    let first_halo = read_slab_head(&dir.solve_slab(0, tasks))?.halo;
    let plan = SlabPlan::new(&tree, params.full_depth, tasks, first_halo);
    let Some(shared) = read_shared(&dir.solve_coarse(), &tree, plan.shared_levels(), print)? else {
        return Err(rerun(format!(
            "{} is missing or was made with other options",
            dir.solve_coarse().display()
        )));
    };
    let mut coefficients: Vec<MappedVec<f64>> = Vec::new();
    let mut reports = Vec::new();
    for (x, report) in shared.coarse {
        let mut mapped = scratch.zeroed(x.len(), "coefficients")?;
        mapped.copy_from_slice(&x);
        coefficients.push(mapped);
        reports.push(report);
    }
    let refining = params.refine_passes > 0;
    let mut seen: Vec<Vec<bool>> = Vec::new();
    let mut refined: Vec<MappedVec<f64>> = Vec::new();
    for d in plan.fine_levels() {
        coefficients.push(scratch.zeroed(tree.len(d), "coefficients")?);
        if refining {
            refined.push(scratch.zeroed(tree.len(d), "coefficients")?);
        }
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
        let into = SlabTargets {
            coefficients: &mut coefficients,
            refined: &mut refined,
            seen: &mut seen,
            reports: &mut reports,
        };
        fill_from_slab(&path, &plan, k, print, into).map_err(|e| match e {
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
    // The cascade's levels are saved as `level-DD.coef`; the field is the refined one.
    std::fs::create_dir_all(sdir.root()).map_err(|e| Error::io(sdir.root(), e))?;
    for (d, x) in coefficients.iter().enumerate() {
        sdir.save_level(d as u8, x)?;
    }
    let first_fine = usize::from(plan.coarse_depth) + 1;
    for (i, x) in refined.into_iter().enumerate() {
        let d = (first_fine + i) as u8;
        sdir.save_coefficients(&sdir.refined_path(d), &x)?;
        coefficients[first_fine + i] = x;
    }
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

/// Writes a finished state for the assembled levels (saved already: the same files as a
/// one-process solve).
fn save_assembled(
    sdir: &SolveDir,
    store: &OctreeStore,
    params: &PoissonParams,
    solution: &Solution,
    reports: Vec<LevelReport>,
    on_level: &mut impl FnMut(&LevelReport, bool),
) -> Result<()> {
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
        refined: params.refine_passes > 0 && params.full_depth < store.depth(),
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

/// Where [`fill_from_slab`] puts a slab file's values: the coefficients by depth, the
/// refined ones by fine level (empty without refinement), per fine level which nodes are
/// filled, and the reports by depth.
struct SlabTargets<'a> {
    coefficients: &'a mut [MappedVec<f64>],
    refined: &'a mut [MappedVec<f64>],
    seen: &'a mut [Vec<bool>],
    reports: &'a mut [LevelReport],
}

/// Copies slab `task`'s coefficients from `path` into `into`, folding its residuals into the
/// reports.
fn fill_from_slab(
    path: &Path,
    plan: &SlabPlan,
    task: u32,
    print: u64,
    into: SlabTargets<'_>,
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
        let x = &mut into.coefficients[usize::from(d)];
        let indices = r.column::<u32>().ok_or_else(|| damaged("cut short"))?;
        let values = r
            .column_of::<f64>(indices.len())
            .ok_or_else(|| damaged("cut short"))?;
        for (&n, &v) in indices.iter().zip(&values) {
            let n = n as usize;
            if n >= x.len() || into.seen[i][n] {
                return Err(damaged(&format!("node {n} of level {d} out of place")));
            }
            x[n] = v;
            into.seen[i][n] = true;
        }
        let level = read_report(&mut r, d, 0, "").ok_or_else(|| damaged("cut short"))?;
        let refined = r.column::<f64>().ok_or_else(|| damaged("cut short"))?;
        match into.refined.get_mut(i) {
            Some(y) if refined.len() == indices.len() => {
                for (&n, &v) in indices.iter().zip(&refined) {
                    y[n as usize] = v;
                }
            }
            None if refined.is_empty() => {}
            _ => return Err(damaged(&format!("refined level {d} does not fit"))),
        }
        // Each task's residuals are its own nodes'; the level's is their root sum of squares.
        let report = &mut into.reports[usize::from(d)];
        report.residual_before = report.residual_before.hypot(level.residual_before);
        report.residual_after = report.residual_after.hypot(level.residual_after);
    }
    if !r.is_done() {
        return Err(damaged("longer than its levels"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::build::{write_store, Frame};
    use glam::DVec3;

    /// A job folder holding the store of `n` samples of a torus at `depth`, their positions
    /// perturbed by `noise`.
    fn torus_job(n: u64, depth: u8, noise: crate::sample::Noise) -> tempfile::TempDir {
        let shape = crate::sample::Shape::standard("torus", 1.0).expect("torus");
        let options = crate::sample::SampleOptions {
            count: n,
            seed: 5,
            noise,
        };
        let cloud = crate::sample::sample_points(&shape, &options).expect("samples");
        let points: Vec<(DVec3, DVec3, u16)> = cloud
            .positions
            .iter()
            .zip(&cloud.normals)
            .map(|(p, n)| (*p * 0.35 + DVec3::splat(0.5), *n, 0))
            .collect();
        let dir = tempfile::tempdir().expect("tempdir");
        let store = JobDir::new(dir.path()).store();
        std::fs::create_dir_all(&store).expect("folder");
        write_store(&store, &points, depth, &Frame::identity()).expect("store");
        dir
    }

    /// Slab task `task`'s owned coefficients per fine level, from its file.
    fn owned_values(path: &Path, levels: usize) -> Vec<(Vec<u32>, Vec<f64>)> {
        let body = read_checked(path).expect("read").expect("present");
        let mut r = ColumnReader::new(&body);
        slab_head(&mut r).expect("head");
        r.column::<u32>().expect("bounds");
        (0..levels)
            .map(|_| {
                let indices = r.column::<u32>().expect("indices");
                let values = r.column_of::<f64>(indices.len()).expect("values");
                read_report(&mut r, 0, 0, "").expect("report");
                r.column::<f64>().expect("refined values");
                (indices, values)
            })
            .collect()
    }

    /// A task's set-up cut to its slab (only the samples near it splatted, only its region's
    /// constraints, the shared levels read from `coarse.bin`) gives the coefficients that the
    /// whole set-up relaxed over the same regions gives, bit for bit, on every fine level;
    /// and the cut leaves out samples (the window is narrower than the level).
    #[test]
    fn a_task_cut_to_its_slab_computes_what_the_whole_set_up_gives_there() {
        let depth = 8;
        let dir = torus_job(20_000, depth, crate::sample::Noise::NONE);
        cut_and_whole_agree(dir.path(), depth);
    }

    /// The same with noise whose scatter bounds the splatting depths (`noise`, σ about 2^-6.6
    /// of the cube): no sample splats at the finest level any more (19 of the clean cloud's
    /// do), some splat at depth 5, and the task's share at its coarser fine level is bounded
    /// as in the whole set-up.
    #[test]
    fn a_task_cut_to_its_slab_splats_noisy_samples_at_the_whole_set_up_s_depths() {
        let depth = 8;
        let noise = crate::sample::Noise {
            position_sigma: 0.03,
            ..crate::sample::Noise::NONE
        };
        let dir = torus_job(20_000, depth, noise);
        let whole = cut_and_whole_agree(dir.path(), depth);
        let splats = whole.splat_depths();
        assert!(
            splats[5] > 0 && splats[7] > 0 && splats[8] == 0,
            "{splats:?}"
        );
    }

    /// Runs slab tasks 1 and 0 of 3 on the job at `dir` and checks their files against the
    /// whole set-up relaxed over their regions; returns that whole set-up.
    fn cut_and_whole_agree(dir: &Path, depth: u8) -> PoissonSolver {
        let params = PoissonParams::default();
        let (tasks, halo) = (3, 2);
        for task in [1, 0] {
            solve_slab_task(dir, &params, None, task, tasks, halo).expect("slab task");
        }
        let store = OctreeStore::open(&JobDir::new(dir).store()).expect("store");
        let input = TreeInput::from_store(&store);
        let mut whole = PoissonSolver::new(&input, &params).expect("whole set-up");
        let plan = SlabPlan::new(whole.tree(), params.full_depth, tasks, halo);
        let (lo, hi) = plan.window(1).leaves;
        assert!(
            lo > 0 || hi < 1 << depth,
            "window {lo}..{hi} is the whole level"
        );
        for _ in 0..=plan.coarse_depth {
            whole.solve_next_level().expect("coarse level");
        }
        let checkpoint: Vec<Vec<f64>> = (0..=plan.coarse_depth)
            .map(|d| whole.level_solution(d).expect("solved").to_vec())
            .collect();
        for task in [0, 1] {
            let mut solver = PoissonSolver::new(&input, &params).expect("whole set-up");
            for (x, report) in checkpoint.iter().zip(&whole.reports) {
                solver
                    .restore_next_level(x.clone(), report.clone())
                    .expect("restore");
            }
            for d in plan.fine_levels() {
                solver
                    .solve_next_level_within(Some(plan.region(task, d)))
                    .expect("fine level");
            }
            let path = JobDir::new(dir).solve_slab(task, tasks);
            let levels = plan.fine_levels().count();
            for ((indices, values), d) in owned_values(&path, levels).iter().zip(plan.fine_levels())
            {
                let x = solver.level_solution(d).expect("solved");
                assert!(!indices.is_empty(), "task {task} owns nodes of level {d}");
                for (&i, &v) in indices.iter().zip(values) {
                    assert_eq!(
                        x[i as usize].to_bits(),
                        v.to_bits(),
                        "task {task}, level {d}, node {i}"
                    );
                }
            }
        }
        whole
    }
}
