//! `octosurf extract --job DIR -o OUT`: the mesh of χ = iso over the job's octree, by dual
//! marching cubes (`octosurf::dmc`), after `octosurf ingest` and `octosurf solve`; each chunk
//! saved in `DIR/extract/` (resumable), then streamed into the output's writer.
//! `--task K --tasks N` only contours chunks `K mod N` (one task of an array job;
//! `--assembly-tasks`: assembles the K-th of N ranges of chunks into a piece, and the run with
//! `-o` streams the pieces). With
//! `--trim` or `--min-component`, a component task per chunk (`octosurf::dmc::components`,
//! saved in `DIR/extract/components/`) follows, then the kept mesh is streamed: never held
//! whole. This file only turns arguments into calls; the output goes through the writers'
//! atomic files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use octosurf::dmc::Precision;
use octosurf::io::WriteOptions;
use octosurf::memory;
use octosurf::pipeline::params::{DEFAULT_MIN_COMPONENT, DEFAULT_MIN_ISLAND};
use octosurf::pipeline::{ExtractParams, Job};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The job directory (ingested and solved).
    #[arg(long, value_name = "DIR")]
    pub job: PathBuf,
    /// Output mesh, by extension (not with --task).
    #[arg(short, long, required_unless_present = "task", conflicts_with = "task")]
    pub output: Option<PathBuf>,
    /// Depth of the parallel chunks, at most the octree's depth (the output does not depend
    /// on it); default: the depth whose chunks hold about 1536 nodes each, from the tree's
    /// level sizes (chunks about 64 finest cells wide on a densely sampled surface, a few
    /// chunks for a sparse tree). Only chunks holding leaves exist.
    #[arg(long, value_name = "C")]
    pub chunk_depth: Option<u8>,
    /// Write per-vertex normals from ∇χ (as `reconstruct --vertex-normals`; `--normals` is
    /// the old name).
    #[arg(long = "vertex-normals", alias = "normals")]
    pub normals: bool,
    /// Write each vertex's sampling density as a `density` property: the sampling depth there,
    /// PoissonRecon's `--density` value (about the depth the samples around it splat at).
    #[arg(long)]
    pub density: bool,
    /// Write vertex colours (red, green, blue): the mean colour of the samples around each
    /// vertex. The job's inputs must have had colours.
    #[arg(long)]
    pub colors: bool,
    /// Drop the triangles with a corner of density below T (caps over unsampled holes); T
    /// means what SurfaceTrimmer's `--trim` does (e.g. 7 at depth 9).
    /// Done chunk by chunk (components joined across chunks), the mesh is never held whole.
    #[arg(long, value_name = "T", value_parser = super::values::non_negative)]
    pub trim: Option<f64>,
    /// With --trim: drop components with less than this fraction of the kept area.
    #[arg(long, default_value_t = DEFAULT_MIN_ISLAND, value_name = "FRACTION", value_parser = super::values::fraction)]
    pub min_island: f64,
    /// Drop whole components with less than this fraction of the largest component's area
    /// (the small closed bubbles sparse regions make); 0 keeps them all. Without --trim the
    /// mesh stays closed and manifold.
    #[arg(long, default_value_t = DEFAULT_MIN_COMPONENT, value_name = "FRACTION", value_parser = super::values::fraction)]
    pub min_component: f64,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,
    /// Write the mesh's coordinates as doubles (f64). By default they are floats (f32), as
    /// PoissonRecon writes them and viewers expect, in half the bytes; a vertex that would
    /// round onto another corner of one of its triangles is moved one float step, so no
    /// triangle degenerates.
    #[arg(long)]
    pub double: bool,
    /// Write the output even when it is one of the job's inputs.
    #[arg(long)]
    pub force: bool,
    /// Memory budget, e.g. 512M or 4G (default: 512M, less on a small machine or in a small cgroup); the solution's big
    /// per-node arrays go to scratch files in DIR/solve/scratch/ to stay within it.
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true)]
    pub memory: Option<u64>,
    #[command(flatten)]
    pub cluster: super::tasks::TaskArgs,
    /// With --task: run the component tasks of --trim / --min-component (chunks K mod N)
    /// instead of the contouring tasks; every chunk must be contoured first (a second
    /// array job after the first), and a last run without --task assembles.
    #[arg(long, requires = "task", help_heading = "Cluster")]
    pub component_tasks: bool,
    /// With --task: run the assembly tasks (the K-th of N contiguous ranges of the chunks,
    /// each into DIR/extract/pieces/piece-K-of-N.bin) instead of the contouring tasks; every
    /// chunk (and, with --trim / --min-component, its components) must be done first, and
    /// a last run with -o OUT streams the pieces into OUT: the bytes of one process's
    /// assembly. Give them --double when the last run has it.
    #[arg(
        long,
        requires = "task",
        conflicts_with = "component_tasks",
        help_heading = "Cluster"
    )]
    pub assembly_tasks: bool,
}

impl Args {
    /// The library's extraction parameters these options name.
    fn params(&self) -> ExtractParams {
        ExtractParams {
            chunk_depth: self.chunk_depth,
            normals: self.normals,
            density: self.density,
            colors: self.colors,
            trim: self.trim,
            min_island: self.min_island,
            min_component: self.min_component,
            precision: precision(self.double),
        }
    }
}

/// The output precision `--double` asks for.
pub fn precision(double: bool) -> Precision {
    if double {
        Precision::Double
    } else {
        Precision::Single
    }
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let task = args.cluster.pair()?;
    let _interrupt = super::resume::on_interrupt_keep(&args.job, false);
    let memory = super::memory_budget(args.memory);
    let job = Job::open(&args.job)?.with_memory(memory);
    if let Some(output) = &args.output {
        let inputs = job.inputs();
        let inputs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        super::guard::check_output(output, &inputs, args.force)?;
    }
    let params = args.params();
    Ok(extract(args, &job, &params, task)?)
}

fn extract(
    args: &Args,
    job: &Job,
    params: &ExtractParams,
    task: Option<(u64, u64)>,
) -> octosurf::Result<ExitCode> {
    let start = Instant::now();
    if let Some((task, tasks)) = task {
        if args.component_tasks {
            let report = job.component_task(params, task, tasks)?;
            note!(
                "octosurf: component task {task} of {tasks} done in {:.2} s ({} chunks, {} \
                 already done)",
                start.elapsed().as_secs_f64(),
                report.contoured,
                report.reused
            );
            return Ok(ExitCode::SUCCESS);
        }
        if args.assembly_tasks {
            let report = job.assembly_task(params, task, tasks)?;
            note!(
                "octosurf: assembly task {task} of {tasks} done in {:.2} s ({} chunks: {} \
                 vertices, {} triangles)",
                start.elapsed().as_secs_f64(),
                report.chunks,
                report.vertices,
                report.triangles
            );
            return Ok(ExitCode::SUCCESS);
        }
        job.extract_task(params, task, tasks)?;
        note!(
            "octosurf: task {task} of {tasks} done in {:.2} s",
            start.elapsed().as_secs_f64()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let Some(output) = &args.output else {
        return Err(octosurf::Error::InvalidArgument(
            "give -o OUT (or --task K --tasks N)".into(),
        ));
    };
    let report = job.extract_to(params, output, &WriteOptions { ascii: args.ascii })?;
    note!(
        "octosurf: {} vertices, {} triangles to {} in {:.2} s",
        report.vertices,
        report.triangles,
        output.display(),
        start.elapsed().as_secs_f64()
    );
    let (loaded, peak) = (report.loaded_anonymous_bytes, report.peak_anonymous_bytes);
    note!(
        "octosurf: anonymous memory {} once the solution was loaded, peak {} while contouring \
         and writing ({} more)",
        memory::format_size(loaded),
        memory::format_size(peak),
        memory::format_size(peak.saturating_sub(loaded))
    );
    if report.triangles == 0 {
        return Ok(super::guard::empty_result(
            output,
            &empty_mesh_reason(params),
        ));
    }
    Ok(ExitCode::SUCCESS)
}

/// Why an extraction can come out empty, for the message.
pub fn empty_mesh_reason(params: &ExtractParams) -> String {
    match params.trim {
        Some(t) => format!(
            "no triangle is left after --trim {t} and the small-component removal (a lower \
             --trim keeps more)"
        ),
        None => "the solved field has no surface inside the octree (too few usable points, or \
                 points that span no surface)"
            .into(),
    }
}
