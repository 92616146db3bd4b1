//! `octosurf solve --job DIR`: the screened Poisson solve over the job's octree store,
//! resumable per level (`octosurf::Job::solve`, which also writes the per-level statistics
//! under `"solve"` in `DIR/stats.json`); this file turns the options into `PoissonParams`
//! and prints the levels. With `--task K --tasks N` it runs slab task K of N of the solve
//! (`octosurf::poisson::slab`); a plain run afterwards assembles the slabs.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::memory;
use octosurf::pipeline::Job;
use octosurf::poisson::{Boundary, Degree, PoissonParams};

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum BoundaryArg {
    Neumann,
    Dirichlet,
    Free,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The job directory (made by `octosurf ingest`); results go to DIR/solve/.
    #[arg(long, value_name = "DIR", help_heading = "Job")]
    pub job: PathBuf,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Memory budget, e.g. 512M or 4G (default: 512M, less on a small machine or in a small cgroup); a level's matrix rows
    /// beyond half of it go to memory-mapped scratch files in DIR/solve/.
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true, help_heading = "Resources")]
    pub memory: Option<u64>,
    /// Keep the octree's topology arrays in DIR/solve/hierarchy/ (about 140 bytes per node),
    /// so that every later `extract` process, each `extract --task` of a cluster array job,
    /// maps them instead of building them from the store again.
    #[arg(long, help_heading = "Job", conflicts_with = "task")]
    pub keep_hierarchy: bool,
    #[command(flatten)]
    pub cluster: super::tasks::TaskArgs,
    /// Only solve the coarse levels the slab tasks share, into DIR/solve/slabs/coarse.bin
    /// (made once for these options), then stop: the step before the slab tasks in a plan,
    /// so that none of them waits for another. Without it the first slab task to come makes
    /// the file while the others wait.
    #[arg(long, conflicts_with_all = ["task", "keep_hierarchy"], help_heading = "Cluster")]
    pub coarse_levels: bool,
    /// With --task: the slabs' halo, in cells of each fine level (every task of a solve
    /// must use the same).
    #[arg(long, value_name = "CELLS", requires = "task", default_value_t = octosurf::poisson::DEFAULT_SLAB_HALO, help_heading = "Cluster")]
    pub slab_halo: u32,
}

/// The solver's options, shared by `solve` and `reconstruct`.
#[derive(Debug, clap::Args)]
pub struct SolverArgs {
    /// B-spline degree of the elements.
    #[arg(long, default_value_t = default_degree(), value_parser = clap::value_parser!(u8).range(1..=2), help_heading = "Solver")]
    pub degree: u8,
    /// Screening weight α (0: unscreened Poisson).
    #[arg(long, default_value_t = PoissonParams::default().point_weight, value_name = "A", value_parser = super::values::non_negative, help_heading = "Solver")]
    pub point_weight: f64,
    /// Gauss–Seidel sweeps per level finer than --full-depth.
    #[arg(long, default_value_t = PoissonParams::default().iters, value_name = "K", value_parser = clap::value_parser!(u32).range(1..=1000), help_heading = "Solver")]
    pub iters: u32,
    /// Levels up to this depth are solved by conjugate gradients.
    #[arg(long, default_value_t = PoissonParams::default().full_depth, value_name = "F", value_parser = clap::value_parser!(u8).range(0..=16), help_heading = "Solver")]
    pub full_depth: u8,
    /// Samples per node when choosing each sample's splatting depth.
    #[arg(long, default_value_t = PoissonParams::default().samples_per_node, value_name = "S", value_parser = super::values::positive, help_heading = "Solver")]
    pub samples_per_node: f64,
    /// Passes over the Gauss–Seidel levels after the cascade, each level re-solved with all
    /// others fixed (0: the plain cascade; 2 fits the bunny scan and clean clouds closer, at
    /// about 2.5× the solve time).
    #[arg(long, default_value_t = PoissonParams::default().refine_passes, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=100), help_heading = "Solver")]
    pub refine_passes: u32,
    /// Boundary condition on the faces of the unit cube.
    #[arg(long, value_enum, default_value_t = BoundaryArg::of(PoissonParams::default().boundary), help_heading = "Solver")]
    pub boundary: BoundaryArg,
}

/// The library's default degree as the option's number.
fn default_degree() -> u8 {
    match PoissonParams::default().degree {
        Degree::Linear => 1,
        Degree::Quadratic => 2,
    }
}

impl BoundaryArg {
    fn of(boundary: Boundary) -> BoundaryArg {
        match boundary {
            Boundary::Neumann => BoundaryArg::Neumann,
            Boundary::Dirichlet => BoundaryArg::Dirichlet,
            Boundary::Free => BoundaryArg::Free,
        }
    }
}

impl SolverArgs {
    /// The solver parameters these options name.
    pub fn params(&self) -> PoissonParams {
        PoissonParams {
            degree: if self.degree == 1 {
                Degree::Linear
            } else {
                Degree::Quadratic
            },
            boundary: match self.boundary {
                BoundaryArg::Neumann => Boundary::Neumann,
                BoundaryArg::Dirichlet => Boundary::Dirichlet,
                BoundaryArg::Free => Boundary::Free,
            },
            point_weight: self.point_weight,
            iters: self.iters,
            full_depth: self.full_depth,
            samples_per_node: self.samples_per_node,
            refine_passes: self.refine_passes,
            ..PoissonParams::default()
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let _interrupt = super::resume::on_interrupt_keep(&args.job, false);
    let params = args.solver.params();
    let budget = super::memory_budget(args.memory);
    if args.coarse_levels {
        let job = Job::open(&args.job)?.with_memory(budget);
        let report = job
            .solve_coarse_levels(&params)
            .with_context(|| format!("the coarse levels of job {}", args.job.display()))?;
        note!(
            "octosurf: the slab tasks' coarse levels {} {} in {:.2} s",
            if report.made {
                "solved into"
            } else {
                "already in"
            },
            report.file.display(),
            report.seconds
        );
        return Ok(ExitCode::SUCCESS);
    }
    if let Some((task, tasks)) = args.cluster.pair()? {
        let tasks = u32::try_from(tasks).map_err(|_| {
            anyhow::anyhow!(
                "--tasks {tasks}: a solve has at most {} slab tasks",
                u32::MAX
            )
        })?;
        // K < N, so K fits too.
        return run_task(args, &params, budget, task as u32, tasks);
    }
    // One lock over the solve and the kept hierarchy.
    let job = Job::open(&args.job)?.with_memory(budget).locked()?;
    let mut report = job
        .solve(&params)
        .with_context(|| format!("solving job {}", args.job.display()))?;
    if args.keep_hierarchy {
        let wrote = job
            .keep_hierarchy(&mut report)
            .with_context(|| format!("keeping the hierarchy of job {}", args.job.display()))?;
        note!(
            "hierarchy {} in {}",
            if wrote { "kept" } else { "already kept" },
            job.dir().hierarchy_dir().display()
        );
    }
    for l in &report.levels {
        note!(
            "level {:2}: {:>9} nodes  {:>12} {:>4}  residual {:.3e} -> {:.3e}  {:.2}s \
             (correct {:.2}s, assemble {:.2}s, relax {:.2}s; read {}, wrote {})",
            l.depth,
            l.nodes,
            l.method,
            l.iterations,
            l.residual_before,
            l.residual_after,
            l.seconds,
            l.seconds_correct,
            l.seconds_assemble,
            l.seconds_relax,
            memory::format_size(l.bytes_read),
            memory::format_size(l.bytes_written)
        );
    }
    for phase in &report.phases {
        note!(
            "{}: {:.2}s (read {}, wrote {})",
            phase.name,
            phase.seconds,
            memory::format_size(phase.bytes_read),
            memory::format_size(phase.bytes_written)
        );
    }
    note!(
        "peak resident set {}, read {}, wrote {}",
        memory::format_size(report.peak_resident_bytes),
        memory::format_size(report.bytes_read),
        memory::format_size(report.bytes_written)
    );
    note!(
        "solved in {:.2}s ({} levels resumed), iso-value {:.6}",
        report.wall_seconds,
        report.levels_resumed,
        report.iso_value
    );
    Ok(ExitCode::SUCCESS)
}

/// `--task K --tasks N`: one slab task.
fn run_task(
    args: &Args,
    params: &PoissonParams,
    budget: u64,
    task: u32,
    tasks: u32,
) -> anyhow::Result<ExitCode> {
    let job = Job::open(&args.job)?.with_memory(budget);
    let report = job
        .solve_task(params, task, tasks, args.slab_halo)
        .with_context(|| format!("slab task {task} of {tasks} of job {}", args.job.display()))?;
    for l in &report.levels {
        note!(
            "level {:2}: {:>9} nodes  residual {:.3e} -> {:.3e} (own nodes)  {:.2}s (correct \
             {:.2}s, relax {:.2}s)",
            l.depth,
            l.nodes,
            l.residual_before,
            l.residual_after,
            l.seconds,
            l.seconds_correct,
            l.seconds_relax
        );
    }
    for phase in &report.phases {
        note!("{}: {:.2}s", phase.name, phase.seconds);
    }
    note!(
        "octosurf: slab task {task} of {tasks} done in {:.2} s (set-up {:.2} s, coarse levels \
         {} {:.2} s, {} fine nodes owned)",
        report.seconds,
        report.setup_seconds,
        if report.coarse_loaded {
            "read in"
        } else {
            "solved in"
        },
        report.coarse_seconds,
        report.owned_nodes
    );
    Ok(ExitCode::SUCCESS)
}
