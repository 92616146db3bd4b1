//! The command line: one clap-derived struct per verb, each in its own file with a `run`
//! function, plus the glue shared by all of them (global options, error printing, exit codes).
//!
//! Verbs never do geometry themselves; they call the library.

/// An informational line on stderr, above any progress bars: `--quiet` silences it, and a
/// closed stderr does not stop the verb. Errors go through `report` instead.
macro_rules! note {
    ($($arg:tt)*) => {
        $crate::cli::bars::note(&format!($($arg)*))
    };
}

mod bars;
mod check;
mod contour;
mod convert;
mod delaunay;
mod extract;
mod fuse;
mod guard;
mod info;
mod ingest;
mod iso;
mod logger;
mod normals;
mod plan;
mod reconstruct;
mod render;
mod resume;
mod sample;
mod solve;
mod subdivide;
mod tasks;
mod values;
mod voronoi;
mod words;

use std::io::Write;
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// octosurf: huge 3-D scans to clean meshes.
#[derive(Debug, Parser)]
#[command(name = "octosurf", version, about, propagate_version = true)]
pub struct Cli {
    #[command(flatten)]
    pub global: GlobalArgs,
    #[command(subcommand)]
    pub command: Command,
}

/// Options every verb accepts.
#[derive(Debug, clap::Args)]
pub struct GlobalArgs {
    /// Print errors only: no progress bars, notes or summaries.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// Worker threads (default: all cores; at most eight per core). Results do not depend
    /// on it.
    #[arg(long, global = true, value_name = "N", value_parser = values::threads)]
    pub threads: Option<usize>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    // The main pipeline: all stages at once, or one at a time in a job directory.
    /// A mesh from point clouds (normals estimated where missing; none: a built-in scan of a
    /// double torus): ingest, solve and extract in one resumable run.
    Reconstruct(reconstruct::Args),
    /// Stream point clouds into a job's on-disk octree, resumably, under a memory budget.
    ///
    /// With --task K --tasks N --scan-tasks: scan task K (the counts and bounds of the inputs
    /// K mod N, each first given estimated normals when it has none and --normals asks);
    /// with --task K --tasks N: spill task K (the pieces of the inputs K mod N, each sorted
    /// into a run; every input scanned first); a last run without --task merges the runs,
    /// closes the levels and finishes the store.
    Ingest(ingest::Args),
    /// Solve the screened Poisson equation over a job's octree (resumable per level).
    ///
    /// With --task K --tasks N: slab task K, the fine levels on the K-th z-slab and a halo,
    /// saved in DIR/solve/slabs/ (the coarse levels read from DIR/solve/slabs/coarse.bin,
    /// made by --coarse-levels or by the first task to need it); a last run without --task
    /// assembles the slabs.
    Solve(solve::Args),
    /// Extract the mesh of a solved job by dual marching cubes over its octree.
    ///
    /// With --task K --tasks N: contour only the chunks at positions K mod N of the job's
    /// list of occupied chunks (saved in DIR/extract/) and write no output; with
    /// --component-tasks, the component tasks of --trim / --min-component instead. A last
    /// run without --task assembles the output.
    Extract(extract::Args),
    /// Plan a job's run as stages of tasks for Slurm (batch scripts chained by dependencies)
    /// or for this machine (shell commands).
    Plan(plan::Args),
    // Files: look, check, convert, make test clouds, draw.
    /// Describe a point or mesh file: format, elements, properties, counts, bounding box.
    Info(info::Args),
    /// Check a mesh: boundary and non-manifold edges, components, Euler characteristic, genus.
    Check(check::Args),
    /// Convert between formats, by extension, streaming.
    Convert(convert::Args),
    /// Make test clouds with exact normals (analytic shapes, or samples of a mesh).
    Sample(sample::Args),
    /// Estimate and orient normals of a cloud (or of registered range scans).
    Normals(normals::Args),
    /// Draw a mesh to a PNG from a few standard views.
    Render(render::Args),
    // The classic toolkit.
    /// Isocontours of a 2-D grid (PGM or CSV) as JSON polylines or SVG.
    Contour(contour::Args),
    /// Isosurfaces of a volume (NIfTI, MetaImage, NRRD, raw) in millimetres.
    Iso(iso::Args),
    /// Fuse depth images with poses into a TSDF and mesh it.
    Fuse(fuse::Args),
    /// Delaunay-triangulate the xy of a point file (terrains keep their z); mesh or SVG out.
    Delaunay(delaunay::Args),
    /// Voronoi cells of the xy of a point file, clipped to a box; SVG or JSON out.
    Voronoi(voronoi::Args),
    /// Subdivide a mesh: Loop, Catmull–Clark or Doo–Sabin, K levels.
    Subdivide(subdivide::Args),
}

/// Exit codes: 0 success, 1 error, 2 bad command line (clap's), 3 an empty result (written,
/// but without triangles or points), 4 `check --require` not met.
pub mod exit {
    pub const EMPTY_RESULT: u8 = 3;
    pub const REQUIREMENT_NOT_MET: u8 = 4;
}

/// The command line as clap parses it, with negative numbers taken as values everywhere
/// (`--level -5`, `--origin -1,0,0`; `--memory -5G` then gets a message about the size).
fn command() -> clap::Command {
    Cli::command()
        .allow_negative_numbers(true)
        .mut_subcommands(|verb| verb.allow_negative_numbers(true))
}

/// Parses the command line, runs the verb and maps the outcome to an exit code.
pub fn main() -> ExitCode {
    let cli = match Cli::from_arg_matches(&command().get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    bars::set_quiet(cli.global.quiet);
    bars::install();
    logger::install();
    resume::handle_interrupts();
    if let Some(n) = cli.global.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            let _ = writeln!(
                std::io::stderr(),
                "octosurf: cannot set up {n} threads: {e}"
            );
            return ExitCode::from(2);
        }
    }
    match run(&cli) {
        Ok(code) => code,
        Err(error) => report(&error),
    }
}

fn run(cli: &Cli) -> anyhow::Result<ExitCode> {
    match &cli.command {
        Command::Reconstruct(args) => reconstruct::run(args),
        Command::Ingest(args) => ingest::run(args),
        Command::Solve(args) => solve::run(args),
        Command::Extract(args) => extract::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Info(args) => info::run(args),
        Command::Check(args) => check::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Sample(args) => sample::run(args),
        Command::Render(args) => render::run(args),
        Command::Contour(args) => contour::run(args),
        Command::Iso(args) => iso::run(args),
        Command::Fuse(args) => fuse::run(args),
        Command::Delaunay(args) => delaunay::run(args),
        Command::Voronoi(args) => voronoi::run(args),
        Command::Subdivide(args) => subdivide::run(args),
        Command::Normals(args) => normals::run(args),
    }
}

/// True when `error` comes from writing to a closed pipe (e.g. `octosurf info F | head`).
fn is_broken_pipe(error: &anyhow::Error) -> bool {
    let broken = Some(std::io::ErrorKind::BrokenPipe);
    error.chain().any(|cause| {
        cause
            .downcast_ref::<octosurf::Error>()
            .is_some_and(octosurf::Error::is_broken_pipe)
            || cause.downcast_ref::<std::io::Error>().map(|e| e.kind()) == broken
            || cause
                .downcast_ref::<serde_json::Error>()
                .and_then(serde_json::Error::io_error_kind)
                == broken
    })
}

/// One cause of an error chain as the command line says it: the library's reasons with
/// flags and commands (`words::said`), others as they are.
fn in_our_words(cause: &(dyn std::error::Error + 'static)) -> String {
    match cause.downcast_ref::<octosurf::Error>() {
        Some(error) => words::said(error),
        None => cause.to_string(),
    }
}

/// Prints an error chain on stderr, each cause once (a cause whose text the line above
/// already ends with is not repeated); a broken pipe is a quiet success.
fn report(error: &anyhow::Error) -> ExitCode {
    if is_broken_pipe(error) {
        return ExitCode::SUCCESS;
    }
    let mut stderr = std::io::stderr().lock();
    let kept = error.downcast_ref::<resume::Kept>();
    let mut chain = error
        .chain()
        .skip(usize::from(kept.is_some()))
        .map(in_our_words);
    let mut shown = chain.next().unwrap_or_default();
    let _ = writeln!(stderr, "octosurf: error: {shown}");
    for text in chain {
        if !shown.ends_with(&text) {
            let _ = writeln!(stderr, "  caused by: {text}");
        }
        shown = text;
    }
    if let Some(kept) = kept {
        let _ = writeln!(stderr, "octosurf: {kept}");
    }
    ExitCode::FAILURE
}

/// The memory budget of `--memory` (default: `memory::default_budget`), which also bounds
/// the process's resident set from now on (`octosurf::resident::bound`: anonymous memory
/// plus the touched pages of the stages' mapped files, what `time -f %M` and `top` show).
pub fn memory_budget(arg: Option<u64>) -> u64 {
    let budget = arg.unwrap_or_else(octosurf::memory::default_budget);
    octosurf::resident::bound(budget);
    budget
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_definition_is_consistent() {
        command().debug_assert();
    }
}
