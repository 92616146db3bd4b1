//! `octosurf solve --job DIR`: the screened Poisson solve over the job's octree store,
//! resumable per level, with a progress bar over the levels and per-level statistics written
//! under `"solve"` in `DIR/stats.json`. The work is `octosurf::poisson::solve_job`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;

use octosurf::job::JobDir;
use octosurf::memory;
use octosurf::poisson::{self, Boundary, Degree, LevelReport, PoissonParams};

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
    /// Memory budget, e.g. 512M or 4G (default: a quarter of RAM); a level's matrix rows
    /// beyond half of it go to memory-mapped scratch files in DIR/solve/.
    #[arg(long, value_name = "SIZE", help_heading = "Resources")]
    pub memory: Option<String>,
    /// Keep the octree's topology arrays in DIR/solve/hierarchy/ (about 140 bytes per node),
    /// so that every later `extract` process, each `extract --task` of a cluster array job,
    /// maps them instead of building them from the store again.
    #[arg(long, help_heading = "Job")]
    pub keep_hierarchy: bool,
}

/// The solver's options, shared by `solve` and `reconstruct`.
#[derive(Debug, clap::Args)]
pub struct SolverArgs {
    /// B-spline degree of the elements.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(1..=2), help_heading = "Solver")]
    pub degree: u8,
    /// Screening weight α (0: unscreened Poisson).
    #[arg(long, default_value_t = 4.0, value_name = "A", help_heading = "Solver")]
    pub point_weight: f64,
    /// Gauss–Seidel sweeps per level finer than --full-depth.
    #[arg(long, default_value_t = 8, value_name = "K", help_heading = "Solver")]
    pub iters: u32,
    /// Levels up to this depth are solved by conjugate gradients.
    #[arg(long, default_value_t = 5, value_name = "F", help_heading = "Solver")]
    pub full_depth: u8,
    /// Samples per node when choosing each sample's splatting depth.
    #[arg(long, default_value_t = 1.5, value_name = "S", help_heading = "Solver")]
    pub samples_per_node: f64,
    /// Passes over the Gauss–Seidel levels after the cascade, each level re-solved with all
    /// others fixed (0: the plain cascade; 2 fits the bunny scan and clean clouds closer, at
    /// about 2.5× the solve time).
    #[arg(long, default_value_t = 0, value_name = "N", help_heading = "Solver")]
    pub refine_passes: u32,
    /// Boundary condition on the faces of the unit cube.
    #[arg(long, value_enum, default_value_t = BoundaryArg::Neumann, help_heading = "Solver")]
    pub boundary: BoundaryArg,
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

#[derive(Serialize)]
struct SolveStats {
    params: PoissonParams,
    levels: Vec<LevelReport>,
    levels_resumed: usize,
    /// Wall seconds of the phases outside the levels (set-up, iso-value).
    phase_seconds: Vec<(String, f64)>,
    iso_value: f64,
    /// Seconds to write the kept hierarchy (`--keep-hierarchy`).
    keep_hierarchy_seconds: Option<f64>,
    wall_seconds: f64,
    cpu_seconds: f64,
    peak_anonymous_bytes: u64,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let job = JobDir::new(&args.job);
    let _lock = job.lock()?;
    let params = args.solver.params();
    let budget = match &args.memory {
        Some(text) => memory::parse_size(text)?,
        None => memory::default_budget(),
    };
    let start = Instant::now();
    let cpu_start = memory::cpu_seconds();
    let sampler = memory::PeakSampler::start(Duration::from_millis(20));
    let bar = octosurf::progress::bar(0, "solve");
    let mut levels = Vec::new();
    let mut resumed = 0;
    let solution = poisson::solve_job(job.root(), &params, Some(budget), |report, restored| {
        if restored {
            resumed += 1;
        }
        bar.set_length(u64::from(report.depth) + 1);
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
    })
    .with_context(|| format!("solving job {}", args.job.display()))?;
    bar.finish_and_clear();
    let kept_seconds = if args.keep_hierarchy {
        let kept_start = Instant::now();
        let wrote = poisson::keep_hierarchy(job.root(), &solution)
            .with_context(|| format!("keeping the hierarchy of job {}", args.job.display()))?;
        let seconds = kept_start.elapsed().as_secs_f64();
        eprintln!(
            "hierarchy {} in {}",
            if wrote { "kept" } else { "already kept" },
            poisson::kept::kept_dir(job.root()).display()
        );
        Some(seconds)
    } else {
        None
    };
    let stats = SolveStats {
        params,
        levels,
        levels_resumed: resumed,
        phase_seconds: solution.phase_seconds().to_vec(),
        iso_value: solution.iso_value(),
        keep_hierarchy_seconds: kept_seconds,
        wall_seconds: start.elapsed().as_secs_f64(),
        cpu_seconds: memory::cpu_seconds() - cpu_start,
        peak_anonymous_bytes: sampler.finish(),
    };
    write_stats(&job, &stats)?;
    for l in &stats.levels {
        eprintln!(
            "level {:2}: {:>9} nodes  {:>12} {:>4}  residual {:.3e} -> {:.3e}  {:.2}s \
             (correct {:.2}s, assemble {:.2}s, relax {:.2}s)",
            l.depth,
            l.nodes,
            l.method,
            l.iterations,
            l.residual_before,
            l.residual_after,
            l.seconds,
            l.seconds_correct,
            l.seconds_assemble,
            l.seconds_relax
        );
    }
    for (phase, seconds) in &stats.phase_seconds {
        eprintln!("{phase}: {seconds:.2}s");
    }
    eprintln!(
        "solved in {:.2}s ({} levels resumed), iso-value {:.6}",
        stats.wall_seconds, stats.levels_resumed, stats.iso_value
    );
    Ok(ExitCode::SUCCESS)
}

/// Sets the `"solve"` entry of `DIR/stats.json`, keeping other stages' entries. A run that
/// solved nothing (every level restored) keeps the entry of the run that solved them and
/// writes its own under `"solve_rerun"`.
fn write_stats(job: &JobDir, stats: &SolveStats) -> anyhow::Result<()> {
    let rerun = stats.levels_resumed == stats.levels.len() && job.has_stats_entry("solve");
    let key = if rerun { "solve_rerun" } else { "solve" };
    job.set_stats_entry(key, serde_json::to_value(stats)?)?;
    Ok(())
}
