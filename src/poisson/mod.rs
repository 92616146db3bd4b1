//! Screened Poisson reconstruction over the adaptive octree: the indicator function χ whose
//! gradient best matches the oriented samples, pulled toward zero at the samples, with one
//! B-spline per node at every level, solved coarse to fine by a cascadic multigrid.
//!
//! Entry points: [`solve`] (one call) and [`PoissonSolver`] (keeps the hierarchy, solves level
//! by level, can start from levels already solved). The result is a [`Solution`] that
//! evaluates χ and ∇χ anywhere and knows the iso-value. The inputs are the octree store's
//! node arrays and point columns ([`TreeInput`]); this module never sees a file path.
//!
//! Files: `bspline` (1-D splines and exact integral tables), `elements` (3-D tensor
//! products), `tree` (topology and neighbour rings), `density` (splatting depths, area
//! weights, the normal field, screening samples), `median` (where a sample splats from, so
//! the field's profile has its median on it), `noise` (the screening samples' weights and
//! the splatting depth's bound under noise), `system` (rows of the coarse levels,
//! constraints, coarse-level correction), `multigrid` (CG over stored rows), `relax`
//! (matrix-free block Gauss–Seidel on the fine levels), `evaluate` (the solution),
//! `fast_eval` (χ at cell centres for extraction), `scratch` (where per-node arrays live),
//! `storage` (the job's `solve/` folder: per-level results, the state), `driver` (the
//! resumable driver of a job's solve over them, and the slab tasks' assembly: `slab`).
//!
//! After the cascade, `--refine-passes N` (default 0) passes of block Gauss–Seidel over the
//! levels above `full_depth` re-solve each with all others fixed ([`PoissonSolver::refine`]),
//! for what the cascade leaves of the coarser levels' errors (small since the splat's median
//! correction, `median.rs`, removed the terraces where the surface is parallel to a grid
//! plane).
//!
//! Out of core: under a memory budget every per-node array of at least 1/64 of it
//! (topology, neighbour rings, splatted field, constraints, coefficients, screening samples,
//! each level's work arrays) is a memory-mapped scratch file in `JOB/solve/scratch/`, so the
//! anonymous memory stays small however large the tree, and the kernel pages the files in
//! and out as the solver walks them in Z-order (levels, then 8×8×8-cell blocks). Fine levels
//! store no matrix at all (`relax`); only the coarse CG levels assemble rows. Finished levels
//! are saved to the job and a killed solve resumes from them.
//!
//! Measured (see `tools/runs/`): at depth 8 the zero set of χ − iso lies within a mean of
//! 0.008 and a max of 0.06 finest cells of the true sphere and torus.
//!
//! # References
//! - M. Kazhdan, M. Bolitho, H. Hoppe, "Poisson Surface Reconstruction", SGP 2006.
//! - M. Kazhdan, H. Hoppe, "Screened Poisson Surface Reconstruction", ACM TOG 32(3), 2013.
//! - M. Bolitho, M. Kazhdan, R. Burns, H. Hoppe, "Multilevel Streaming for Out-of-Core
//!   Surface Reconstruction", SGP 2007.

pub mod bspline;
mod density;
pub(crate) mod driver;
pub mod elements;
mod evaluate;
mod fast_eval;
pub(crate) mod kept;
mod median;
mod multigrid;
mod noise;
pub mod params;
mod prolong;
mod relax;
pub(crate) mod scratch;
pub(crate) mod slab;
pub(crate) mod storage;
mod system;
mod tree;

use std::time::Instant;

pub use bspline::{Boundary, Degree};
pub use driver::{keep_hierarchy, load_solution, load_solution_within, solve_job};
pub use evaluate::{LevelReport, PhaseReport, Solution};
pub use params::PoissonParams;
pub use scratch::Scratch;
pub use slab::{CoarseReport, SlabTaskReport, DEFAULT_HALO as DEFAULT_SLAB_HALO};
pub use storage::{SolveDir, SolveState};
pub use tree::Hierarchy;

use crate::error::{Error, Result};
use crate::memory::IoCounters;
use crate::octree::store::{LevelKeys, LevelView};
use crate::octree::OctreeStore;
use crate::poisson::bspline::Basis1d;
use crate::poisson::density::{ScreenSamples, Splat};
use crate::poisson::elements::{Elements, RingFactors};
use crate::poisson::scratch::MappedVec;

/// The solver's input: the nodes of every level (index = depth, sorted by key) and the
/// point columns they index, as the octree store holds them.
#[derive(Clone, Debug)]
pub struct TreeInput<'a> {
    /// The store's levels, root first.
    pub levels: Vec<LevelView<'a>>,
    /// The points' unit-cube positions, in store order.
    pub positions: &'a [[f32; 3]],
    /// The points' normals, in store order.
    pub normals: &'a [[f32; 3]],
}

impl<'a> TreeInput<'a> {
    /// The arrays of an opened store.
    pub fn from_store(store: &'a OctreeStore) -> TreeInput<'a> {
        TreeInput {
            levels: (0..=store.depth()).map(|d| store.level(d)).collect(),
            positions: store.positions(),
            normals: store.normals(),
        }
    }

    /// The keys of every level (what the hierarchy is built from).
    pub fn level_keys(&self) -> Vec<LevelKeys<'a>> {
        self.levels.iter().map(LevelView::keys).collect()
    }
}

/// Solves the screened Poisson equation over an opened store.
///
/// # Errors
/// `Error::InvalidArgument` for unusable parameters or a store that breaks its invariants
/// (unsorted keys, missing parents, point ranges past the columns, non-finite samples).
pub fn solve(store: &OctreeStore, params: &PoissonParams) -> Result<Solution> {
    solve_input(&TreeInput::from_store(store), params)
}

/// Solves over in-memory arrays (what [`solve`] does after mapping the store).
///
/// # Errors
/// As [`solve`].
pub fn solve_input(input: &TreeInput<'_>, params: &PoissonParams) -> Result<Solution> {
    let mut solver = PoissonSolver::new(input, params)?;
    while solver.next_level().is_some() {
        solver.solve_next_level()?;
    }
    solver.refine()?;
    Ok(solver.finish(input))
}

/// The cascadic solver: the hierarchy, the constraints and the levels solved so far.
pub struct PoissonSolver {
    params: PoissonParams,
    tree: Hierarchy,
    elements: Elements,
    splat: Splat,
    screen: ScreenSamples,
    constraints: Vec<MappedVec<f64>>,
    solution: Vec<MappedVec<f64>>,
    solved: u8,
    reports: Vec<LevelReport>,
    scratch: Scratch,
    setup_phases: Vec<PhaseReport>,
}

impl PoissonSolver {
    /// Builds the hierarchy, splats the normals and computes every level's constraints.
    ///
    /// # Errors
    /// As [`solve`].
    pub fn new(input: &TreeInput<'_>, params: &PoissonParams) -> Result<PoissonSolver> {
        PoissonSolver::new_in(input, params, Scratch::in_memory())
    }

    /// As [`PoissonSolver::new`], with the per-node arrays (topology, field, constraints,
    /// coefficients, per-level work arrays) placed by `scratch`.
    ///
    /// # Errors
    /// As [`solve`], and `Error::Io` from the scratch files.
    pub fn new_in(
        input: &TreeInput<'_>,
        params: &PoissonParams,
        scratch: Scratch,
    ) -> Result<PoissonSolver> {
        PoissonSolver::new_in_phases(input, params, scratch, &mut |_| Ok(()))
    }

    /// As [`PoissonSolver::new_in`], calling `on_phase` as the set-up enters each of its
    /// phases (what the job's solve records, `storage`); an error from it ends the set-up.
    pub(crate) fn new_in_phases(
        input: &TreeInput<'_>,
        params: &PoissonParams,
        scratch: Scratch,
        on_phase: &mut dyn FnMut(SetupPhase) -> Result<()>,
    ) -> Result<PoissonSolver> {
        params.validate()?;
        let mut clock = PhaseClock::default();
        on_phase(SetupPhase::Hierarchy)?;
        let tree = Hierarchy::build_in(&input.level_keys(), &scratch)?;
        clock.lap("hierarchy");
        PoissonSolver::with_tree(input, params, scratch, tree, None, clock, on_phase)
    }

    /// A slab task's solver (`slab`) on the built `tree`: the set-up of
    /// [`PoissonSolver::new_in`] cut to `window` (its leaves' samples splatted at its fine
    /// depths, its z-cells' constraints of those depths), the rest taken from what the tasks
    /// `share` (the coarser field, densities, constraints and the solved coarse levels).
    pub(crate) fn new_within(
        input: &TreeInput<'_>,
        params: &PoissonParams,
        scratch: Scratch,
        tree: Hierarchy,
        (window, share): (&slab::SetupWindow, slab::Shared),
    ) -> Result<PoissonSolver> {
        params.validate()?;
        let clock = PhaseClock::default();
        let window = Some((window, share));
        PoissonSolver::with_tree(input, params, scratch, tree, window, clock, &mut |_| Ok(()))
    }

    /// The set-up after the hierarchy (a slab task's with `slab`), calling `on_phase` as it
    /// enters each phase.
    fn with_tree(
        input: &TreeInput<'_>,
        params: &PoissonParams,
        scratch: Scratch,
        tree: Hierarchy,
        slab: Option<(&slab::SetupWindow, slab::Shared)>,
        mut clock: PhaseClock,
        on_phase: &mut dyn FnMut(SetupPhase) -> Result<()>,
    ) -> Result<PoissonSolver> {
        let (window, mut share) = slab.unzip();
        let basis = Basis1d {
            degree: params.degree,
            boundary: params.boundary,
        };
        on_phase(SetupPhase::Elements)?;
        let elements = Elements::new(basis, tree.depth());
        clock.lap("elements");
        on_phase(SetupPhase::Noise)?;
        let scatter = noise::leaf_scatter(&tree, input, &scratch)?;
        clock.lap("noise");
        on_phase(SetupPhase::Splat)?;
        let counts = share.as_mut().map(|s| s.counts(&scratch)).transpose()?;
        let cut = window
            .zip(counts.as_deref())
            .map(|(w, counts)| density::SplatCut {
                leaves: w.leaves,
                from_depth: w.shared_depth + 1,
                counts,
            });
        let mut splat = density::splat_normals_within(
            &tree,
            &elements,
            input,
            params.samples_per_node,
            &scatter,
            &scratch,
            cut.as_ref(),
        )?;
        drop(counts);
        if let Some(share) = share.as_mut() {
            share.install_field(&mut splat, &scratch)?;
        }
        clock.lap("splat");
        on_phase(SetupPhase::ScreeningSamples)?;
        let screen = density::screen_samples(&tree, input, &scatter, &scratch)?;
        clock.lap("screening samples");
        on_phase(SetupPhase::Divergence)?;
        let mut constraints = system::divergence(&tree, &elements, &splat, &scratch, window)?;
        if let Some(share) = share.as_mut() {
            share.install_constraints(&mut constraints, &scratch)?;
        }
        clock.lap("divergence");
        let solution = (0..=tree.depth())
            .map(|d| scratch.zeroed(tree.len(d), "coefficients"))
            .collect::<Result<Vec<_>>>()?;
        let mut solver = PoissonSolver {
            params: params.clone(),
            tree,
            elements,
            splat,
            screen,
            constraints,
            solution,
            solved: 0,
            reports: Vec::new(),
            scratch,
            setup_phases: clock.laps,
        };
        if let Some(share) = share {
            for (x, report) in share.coarse {
                solver.restore_next_level(x, report)?;
            }
        }
        Ok(solver)
    }

    /// Each set-up phase (hierarchy, splatting, constraints...), in order: wall time and
    /// the bytes it read and wrote.
    pub fn setup_phases(&self) -> &[PhaseReport] {
        &self.setup_phases
    }

    /// The hierarchy.
    pub fn tree(&self) -> &Hierarchy {
        &self.tree
    }

    /// Samples splatted at each depth.
    pub fn splat_depths(&self) -> &[u64] {
        &self.splat.depth_histogram
    }

    /// The next level to solve, or `None` when all are done.
    pub fn next_level(&self) -> Option<u8> {
        (usize::from(self.solved) < self.solution.len()).then_some(self.solved)
    }

    /// The coefficients of a solved level.
    pub fn level_solution(&self, depth: u8) -> Option<&[f64]> {
        (depth < self.solved).then(|| &self.solution[usize::from(depth)][..])
    }

    /// Installs the coefficients of the next level, solved earlier (resuming).
    ///
    /// # Errors
    /// `Error::InvalidArgument` when all levels are solved or the length is not the level's
    /// node count.
    pub fn restore_next_level(
        &mut self,
        coefficients: Vec<f64>,
        report: LevelReport,
    ) -> Result<()> {
        let mut mapped = self.scratch.zeroed(coefficients.len(), "coefficients")?;
        mapped.copy_from_slice(&coefficients);
        self.restore_next_level_mapped(mapped, report)
    }

    /// As [`PoissonSolver::restore_next_level`], with the coefficients already placed.
    pub(crate) fn restore_next_level_mapped(
        &mut self,
        coefficients: MappedVec<f64>,
        report: LevelReport,
    ) -> Result<()> {
        let Some(d) = self.next_level() else {
            return Err(Error::InvalidArgument(
                "every level is already solved".into(),
            ));
        };
        if coefficients.len() != self.tree.len(d) {
            return Err(Error::InvalidArgument(format!(
                "level {d} has {} nodes, the saved solution {} coefficients",
                self.tree.len(d),
                coefficients.len()
            )));
        }
        self.solution[usize::from(d)] = coefficients;
        self.reports.push(report);
        self.solved += 1;
        Ok(())
    }

    /// Where the per-node arrays are placed.
    pub(crate) fn scratch(&self) -> &Scratch {
        &self.scratch
    }

    /// An upper bound on the bytes of level `depth`'s rows.
    pub fn row_bytes_bound(&self, depth: u8) -> u64 {
        let side = 2 * u64::from(self.params.degree.order()) + 1;
        self.tree.len(depth) as u64 * (side * side * side - 1) * self.precision(depth).entry_bytes()
    }

    /// Matrix precision of level `depth`: f64 where conjugate gradients solve to a tight
    /// tolerance, f32 on the Gauss–Seidel levels.
    fn precision(&self, depth: u8) -> system::Precision {
        if depth <= self.params.full_depth {
            system::Precision::Double
        } else {
            system::Precision::Single
        }
    }

    /// Screening weight of `depth`.
    fn alpha(&self, depth: u8) -> f64 {
        system::screening_weight(
            self.params.point_weight,
            depth,
            self.splat.area,
            self.screen.total_weight,
        )
    }

    /// The ring factors of level `depth`'s samples that the rows and constraints of the
    /// nodes in `z_cells` read (those within two cells; all without a region).
    fn sample_rings_near(
        &self,
        depth: u8,
        z_cells: Option<(u32, u32)>,
    ) -> Result<MappedVec<RingFactors>> {
        let near = z_cells.map(|(lo, hi)| (lo.saturating_sub(2), hi.saturating_add(2)));
        system::sample_rings_within(
            &self.tree,
            &self.elements,
            &self.screen,
            depth,
            &self.scratch,
            near,
        )
    }

    /// Solves the next level given all coarser ones and returns its report.
    ///
    /// # Errors
    /// `Error::Io` when the rows' memory map or scratch file cannot be made.
    ///
    /// # Panics
    /// When every level is solved already (check [`PoissonSolver::next_level`]).
    pub fn solve_next_level(&mut self) -> Result<LevelReport> {
        self.solve_next_level_within(None)
    }

    /// As [`PoissonSolver::solve_next_level`], on a Gauss–Seidel level correcting and
    /// relaxing only the nodes of a slab task's region (`slab`); the others stay zero, and
    /// the residuals are those of the region's owned nodes. `None` (or the whole level) is
    /// the plain solve, bit for bit.
    pub(crate) fn solve_next_level_within(
        &mut self,
        region: Option<slab::Region>,
    ) -> Result<LevelReport> {
        let d = self
            .next_level()
            .expect("solve_next_level called with every level solved");
        let region = region.filter(|_| d > self.params.full_depth);
        let z_cells = region.map(|r| r.relaxed);
        let start = Instant::now();
        let mut clock = PhaseClock::default();
        let alpha = self.alpha(d);
        // Without refinement passes the level's constraints are used once, here: take them
        // as the right-hand side. The passes re-solve the levels above `full_depth` and need
        // them again.
        let mut rhs = if self.params.refine_passes > 0 && d > self.params.full_depth {
            let kept = &self.constraints[usize::from(d)];
            let mut copy: MappedVec<f64> = self.scratch.zeroed(kept.len(), "constraints")?;
            copy.copy_from_slice(kept);
            copy
        } else {
            let empty = self.scratch.zeroed(0, "constraints")?;
            std::mem::replace(&mut self.constraints[usize::from(d)], empty)
        };
        let rings = self.sample_rings_near(d, z_cells)?;
        clock.lap("sample rings");
        system::correct_for_coarser_within(
            &self.tree,
            &self.elements,
            &self.screen,
            &rings,
            alpha,
            d,
            &self.solution,
            &mut rhs,
            z_cells,
        );
        clock.lap("correct");
        let before = match region {
            Some(r) => r.owned_norm(self.tree.level(d), &rhs),
            None => multigrid::dot(&rhs, &rhs).sqrt(),
        };
        let mut x: MappedVec<f64> = self.scratch.zeroed(self.tree.len(d), "coefficients")?;
        let (method, iterations, nonzeros, on_disk, after) = if d <= self.params.full_depth {
            let scratch = self.scratch.dir_for(self.row_bytes_bound(d));
            let rows = system::assemble(
                &self.tree,
                &self.elements,
                &self.screen,
                &rings,
                alpha,
                d,
                system::RowLayout {
                    scratch,
                    precision: self.precision(d),
                },
            )?;
            clock.lap("assemble");
            let it = multigrid::conjugate_gradients(
                &rows,
                &rhs,
                &mut x,
                self.params.cg_tolerance,
                self.params.cg_max_iters,
            );
            let after = multigrid::residual_norm(&rows, &x, &rhs);
            ("cg", it, rows.nonzeros() as u64, scratch.is_some(), after)
        } else {
            let operator = relax::LevelOperator::new(
                &self.tree,
                &self.elements,
                d,
                alpha,
                &self.screen.samples[usize::from(d)],
                &self.screen.index_of[usize::from(d)],
                &rings,
            );
            let operator = match region {
                Some(r) => operator
                    .within_z(r.relaxed.0, r.relaxed.1)
                    .measuring_z(r.owned.0, r.owned.1),
                None => operator,
            };
            clock.lap("operator");
            // The sweeps and the residual's pass, fused into walks along z.
            let (_, after) =
                operator.relax(&rhs, &mut x, self.params.iters, true, &self.scratch)?;
            let after = after.unwrap_or(0.0);
            clock.lap("relax");
            ("gauss-seidel", self.params.iters, 0, false, after)
        };
        clock.lap("relax");
        let nodes = x.len() as u64;
        self.solution[usize::from(d)] = x;
        self.solved += 1;
        let report = LevelReport {
            depth: d,
            nodes,
            nonzeros,
            rows_on_disk: on_disk,
            method: method.to_string(),
            iterations,
            residual_before: before,
            residual_after: after,
            seconds: start.elapsed().as_secs_f64(),
            seconds_correct: clock.seconds("sample rings") + clock.seconds("correct"),
            seconds_assemble: clock.seconds("assemble"),
            seconds_relax: clock.seconds("operator")
                + clock.seconds("relax")
                + clock.seconds("residual"),
            bytes_read: clock.io().read_bytes,
            bytes_written: clock.io().write_bytes,
            phases: clock.laps.clone(),
        };
        self.reports.push(report.clone());
        Ok(report)
    }

    /// The levels the refinement passes re-solve: those above `full_depth` (relaxed by
    /// Gauss–Seidel), when there are passes.
    pub fn refined_levels(&self) -> std::ops::RangeInclusive<u8> {
        if self.params.refine_passes == 0 {
            #[allow(clippy::reversed_empty_ranges)]
            return 1..=0;
        }
        (self.params.full_depth + 1)..=self.tree.depth()
    }

    /// The refinement passes (`--refine-passes`), once every level is solved: each pass
    /// re-solves the levels above `full_depth`, coarse to fine, each with every other level
    /// fixed (its constraints corrected for the coarser *and* the finer levels' solution, then
    /// `iters` Gauss–Seidel sweeps from its current coefficients): block Gauss–Seidel over
    /// the levels. The cascade alone leaves each level's fit to the coarser levels' terraces:
    /// on a clean sphere at depth 8 the zero set sits up to 0.05 cells in or out with the
    /// parity of the finest cell within its parent where the surface is parallel to a grid
    /// plane; two passes cut that patch's error 2.9e-5 → 1.4e-5 (see
    /// `benches/results/2026-12-17-refine-passes.md`).
    ///
    /// # Errors
    /// `Error::InvalidArgument` when some level is not solved yet; `Error::Io` from scratch
    /// files.
    pub fn refine(&mut self) -> Result<()> {
        self.refine_within(|_| None)
    }

    /// [`PoissonSolver::refine`], each level re-solved on `region(level)` only (a slab task's,
    /// `slab`; `None`: the whole level).
    pub(crate) fn refine_within(
        &mut self,
        region: impl Fn(u8) -> Option<slab::Region>,
    ) -> Result<()> {
        if self.next_level().is_some() {
            return Err(Error::InvalidArgument(
                "the refinement passes need every level solved".into(),
            ));
        }
        if self.refined_levels().is_empty() {
            return Ok(());
        }
        let mut clock = PhaseClock::default();
        for _ in 0..self.params.refine_passes {
            for l in self.refined_levels() {
                self.resolve_level(l, region(l))?;
            }
        }
        clock.lap("refine");
        self.setup_phases.append(&mut clock.laps);
        Ok(())
    }

    /// Replaces the coefficients of refined level `depth` with saved ones (resuming a solve
    /// whose refinement passes were finished).
    ///
    /// # Errors
    /// `Error::InvalidArgument` when `depth` is not a refined level or the length is not its
    /// node count.
    pub(crate) fn restore_refined_level(
        &mut self,
        depth: u8,
        coefficients: MappedVec<f64>,
    ) -> Result<()> {
        if !self.refined_levels().contains(&depth) || coefficients.len() != self.tree.len(depth) {
            return Err(Error::InvalidArgument(format!(
                "level {depth}: {} saved refined coefficients do not fit",
                coefficients.len()
            )));
        }
        self.solution[usize::from(depth)] = coefficients;
        Ok(())
    }

    /// Re-solves level `l` (above `full_depth`) with every other level fixed (on `region`
    /// only, when given).
    fn resolve_level(&mut self, l: u8, region: Option<slab::Region>) -> Result<()> {
        let kept = &self.constraints[usize::from(l)];
        let mut rhs: MappedVec<f64> = self.scratch.zeroed(kept.len(), "constraints")?;
        rhs.copy_from_slice(kept);
        let alpha = self.alpha(l);
        let z_cells = region.map(|r| r.relaxed);
        let rings = self.sample_rings_near(l, z_cells)?;
        system::correct_for_coarser_within(
            &self.tree,
            &self.elements,
            &self.screen,
            &rings,
            alpha,
            l,
            &self.solution,
            &mut rhs,
            z_cells,
        );
        system::correct_for_finer(
            &self.tree,
            &self.elements,
            &self.screen,
            &rings,
            alpha,
            l,
            &self.solution,
            &mut rhs,
            z_cells,
        );
        let empty = self.scratch.zeroed(0, "coefficients")?;
        let mut x = std::mem::replace(&mut self.solution[usize::from(l)], empty);
        let operator = relax::LevelOperator::new(
            &self.tree,
            &self.elements,
            l,
            alpha,
            &self.screen.samples[usize::from(l)],
            &self.screen.index_of[usize::from(l)],
            &rings,
        );
        let operator = match z_cells {
            Some((lo, hi)) => operator.within_z(lo, hi),
            None => operator,
        };
        let relaxed = operator.gauss_seidel(&rhs, &mut x, self.params.iters, &self.scratch);
        self.solution[usize::from(l)] = x;
        relaxed.map(|_| ())
    }

    /// The solution so far (levels not yet solved contribute nothing), with its iso-value
    /// computed at the samples of `input`.
    pub fn finish(self, input: &TreeInput<'_>) -> Solution {
        let mut clock = PhaseClock::default();
        let mut phases = self.setup_phases;
        let mut solution = Solution {
            tree: self.tree,
            elements: self.elements,
            coefficients: self.solution,
            iso: 0.0,
            reports: self.reports,
            phases: Vec::new(),
        };
        solution.iso = iso_value(&solution, input);
        clock.lap("iso-value");
        phases.append(&mut clock.laps);
        solution.phases = phases;
        solution
    }
}

/// The phases of the solver's set-up ([`PoissonSolver::new_in`]), in the order it enters
/// them: what a job's solve records while it sets up (`storage`), so that `octosurf info`
/// names the phase a solve killed before its first level stopped in. Its laps in
/// [`PoissonSolver::setup_phases`] have the same names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub(crate) enum SetupPhase {
    /// Building the hierarchy (topology and neighbour rings) from the store's keys.
    Hierarchy,
    /// The B-spline integral tables.
    Elements,
    /// The scatter of the samples per finest node (`noise`).
    Noise,
    /// Splatting the normals into the vector field (`density`).
    Splat,
    /// The screening samples.
    ScreeningSamples,
    /// The divergence of the field: every level's constraints (`system`).
    Divergence,
}

impl SetupPhase {
    /// Every phase, in order.
    pub(crate) const ALL: [SetupPhase; 6] = [
        SetupPhase::Hierarchy,
        SetupPhase::Elements,
        SetupPhase::Noise,
        SetupPhase::Splat,
        SetupPhase::ScreeningSamples,
        SetupPhase::Divergence,
    ];

    /// The phase's place in the set-up, from 1.
    pub(crate) fn number(self) -> usize {
        SetupPhase::ALL
            .iter()
            .position(|&p| p == self)
            .map_or(0, |i| i + 1)
    }

    /// What the set-up does in this phase, in words.
    pub(crate) fn words(self) -> &'static str {
        match self {
            SetupPhase::Hierarchy => "building the hierarchy",
            SetupPhase::Elements => "tabulating the B-spline integrals",
            SetupPhase::Noise => "estimating the samples' noise",
            SetupPhase::Splat => "splatting the normals",
            SetupPhase::ScreeningSamples => "placing the screening samples",
            SetupPhase::Divergence => "computing the constraints from the divergence",
        }
    }
}

impl std::fmt::Display for SetupPhase {
    /// `the set-up, phase 4 of 6: splatting the normals`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the set-up, phase {} of {}: {}",
            self.number(),
            SetupPhase::ALL.len(),
            self.words()
        )
    }
}

/// Wall time of consecutive phases.
struct PhaseClock {
    last: Instant,
    last_io: IoCounters,
    laps: Vec<PhaseReport>,
}

impl Default for PhaseClock {
    fn default() -> PhaseClock {
        PhaseClock {
            last: Instant::now(),
            last_io: IoCounters::now(),
            laps: Vec::new(),
        }
    }
}

impl PhaseClock {
    /// Ends phase `name` now.
    fn lap(&mut self, name: &str) {
        let now = Instant::now();
        let io = IoCounters::now();
        let delta = io.since(self.last_io);
        self.laps.push(PhaseReport {
            name: name.to_string(),
            seconds: (now - self.last).as_secs_f64(),
            bytes_read: delta.read_bytes,
            bytes_written: delta.write_bytes,
        });
        self.last = now;
        self.last_io = io;
    }

    /// Seconds spent in phase `name`.
    fn seconds(&self, name: &str) -> f64 {
        self.laps
            .iter()
            .filter(|p| p.name == name)
            // A fold from +0.0: an empty f64 `sum()` is −0.0, printed as "-0.00s".
            .fold(0.0, |total, p| total + p.seconds)
    }

    /// Bytes read and written over every phase.
    fn io(&self) -> IoCounters {
        IoCounters {
            read_bytes: self.laps.iter().map(|p| p.bytes_read).sum(),
            write_bytes: self.laps.iter().map(|p| p.bytes_written).sum(),
        }
    }
}

/// The weighted average of χ over all samples (each finest node's weight shared equally among
/// its samples).
pub(crate) fn iso_value(solution: &Solution, input: &TreeInput<'_>) -> f64 {
    use rayon::prelude::*;
    let depth = solution.tree.depth();
    let finest = input.levels[usize::from(depth)];
    let sums: Vec<(f64, f64)> = finest
        .occupied()
        .par_iter()
        .enumerate()
        .filter(|(_, r)| r.point_count > 0 && r.weight_sum > 0.0)
        .map(|(slot, r)| {
            let leaf = finest.node_of_slot(slot);
            let start = r.point_start as usize;
            let end = (start + r.point_count as usize).min(input.positions.len());
            let w = r.weight_sum / r.point_count as f64;
            let total: f64 = input.positions[start.min(end)..end]
                .iter()
                .map(|p| solution.value_in_leaf(leaf as u32, p.map(f64::from)))
                .sum();
            (w * total, w * (end - start.min(end)) as f64)
        })
        .collect();
    let (num, den) = sums
        .iter()
        .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d));
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}
