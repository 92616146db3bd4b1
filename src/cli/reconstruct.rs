//! `octosurf reconstruct`: a mesh from point clouds (normals estimated where missing).
//!
//! The default method is `poisson`: normals → ingest → screened Poisson solve → dual
//! marching cubes, run by the library (`octosurf::pipeline::run`), each stage resumable in the
//! job directory, all under one job lock (`--job`; without it a temporary job is used, removed
//! on success and kept, with the command to resume, when a run that got far enough fails or is
//! interrupted: see `resume`). With no input it
//! reconstructs a built-in virtual scan of a genus-2 double torus. Every stage is measured
//! into `JOB/stats.json`. The classic grid methods stay:
//! Hoppe et al.'s signed distance and a partition of unity (`octosurf::implicit`),
//! contoured by marching cubes, on a single input. This file only turns arguments into
//! parameters.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use octosurf::core::PointChunk;
use octosurf::implicit::{hoppe_surface, pu_surface, HoppeParams, OrientedSamples, PuParams};
use octosurf::io::{open_points, write_mesh, WriteOptions, DEFAULT_CHUNK};
use octosurf::octree::SyncPolicy;
use octosurf::pipeline::params::{
    BUILTIN_DEPTH, DEFAULT_DEPTH, DEFAULT_MIN_COMPONENT, DEFAULT_MIN_ISLAND,
};
use octosurf::pipeline::{self, ExtractParams, Job, Params, RunInput, RunOutput};

/// Reconstruction methods.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Screened Poisson over an adaptive octree, extracted by dual marching cubes (default).
    #[default]
    Poisson,
    /// Hoppe et al. 1992: signed distance to the nearest sample's tangent plane.
    Hoppe,
    /// Partition of unity: Wendland-weighted blend of the k nearest tangent planes.
    Pu,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point clouds (any point format; normals are estimated where missing; Hoppe and PU take
    /// one oriented cloud). None: a built-in virtual scan of a genus-2 double torus.
    #[arg(value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Output mesh, by extension.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Registered range scans instead of INPUT: a Stanford `.conf` of `bmesh FILE tx ty tz qx
    /// qy qz qw` lines (p_world = R(q)⁻¹·p + t; `mesh` and `camera` lines name no scan);
    /// normals are estimated in each scan's frame and turned toward its sensor (+z).
    #[arg(long, value_name = "CONF", conflicts_with = "inputs")]
    pub scans: Option<PathBuf>,
    /// Reconstruction method.
    #[arg(long, value_enum, default_value_t = Method::default())]
    pub method: Method,
    /// Poisson: the job directory (resumable); default a temporary one, removed on success
    /// and kept, with the command to resume, when the run fails late or is interrupted.
    #[arg(long, value_name = "DIR", help_heading = "Poisson")]
    pub job: Option<PathBuf>,
    /// Poisson: finest octree depth, 1 to 19 (default 10, or 7 for the built-in double
    /// torus).
    #[arg(long, short, value_name = "D", value_parser = super::ingest::depth_parser(), help_heading = "Poisson")]
    pub depth: Option<u8>,
    /// Poisson: memory budget, e.g. 512M or 4G (default: 512M, less on a small machine or in a small cgroup).
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true, help_heading = "Poisson")]
    pub memory: Option<u64>,
    /// Start the job over when it was made with other inputs or options, and write the
    /// output even when it is one of the inputs (replaced once the mesh is complete).
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub solver: super::solve::SolverArgs,
    /// Poisson: copy the job's `stats.json` (per-stage wall and CPU time, peak memory, counts,
    /// options, version) here when done; useful without --job, whose temporary job is removed.
    #[arg(long, value_name = "FILE", help_heading = "Poisson")]
    pub stats: Option<PathBuf>,
    /// Poisson: write vertex colours from the samples around each vertex (inputs with colours).
    #[arg(long, help_heading = "Poisson")]
    pub colors: bool,
    /// Poisson: write per-vertex normals from ∇χ.
    #[arg(long, help_heading = "Poisson")]
    pub vertex_normals: bool,
    /// Poisson: drop the triangles with a corner of sampling density below T (as `extract
    /// --trim`).
    #[arg(long, value_name = "T", value_parser = super::values::non_negative, help_heading = "Poisson")]
    pub trim: Option<f64>,
    /// Poisson: with --trim, drop components with less than this fraction of the kept area.
    #[arg(
        long,
        default_value_t = DEFAULT_MIN_ISLAND,
        value_name = "FRACTION",
        value_parser = super::values::fraction,
        help_heading = "Poisson"
    )]
    pub min_island: f64,
    /// Poisson: drop whole components with less than this fraction of the largest one's area
    /// (as `extract --min-component`); 0 keeps them all.
    #[arg(
        long,
        default_value_t = DEFAULT_MIN_COMPONENT,
        value_name = "FRACTION",
        value_parser = super::values::fraction,
        help_heading = "Poisson"
    )]
    pub min_component: f64,
    #[command(flatten)]
    pub input_normals: super::ingest::NormalsArgs,
    /// Grid cells along the longest side of the cloud's box (Hoppe, PU), 2 to 1024.
    #[arg(long, default_value_t = octosurf::implicit::DEFAULT_RESOLUTION as u64, value_parser = super::values::whole(2, 1024))]
    pub resolution: u64,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,
    /// Write the mesh's coordinates as doubles (f64). By default they are floats (f32), as
    /// PoissonRecon writes them and viewers expect, in half the bytes; a vertex that would
    /// round onto another corner of one of its triangles is moved one float step, so no
    /// triangle degenerates. (Poisson; hoppe and pu write doubles.)
    #[arg(long)]
    pub double: bool,
    /// Hoppe: distance beyond which the field is unknown (default: 2 × sample spacing + 1 cell).
    #[arg(long, value_parser = super::values::positive, help_heading = "Hoppe")]
    pub rho: Option<f64>,
    /// Partition of unity: neighbours blended per grid point, 1 to 1024 (`--k` is the old
    /// name).
    #[arg(long = "pu-k", alias = "k", default_value_t = PuParams::default().k as u64, value_parser = super::values::whole(1, 1024), help_heading = "Partition of unity")]
    pub pu_k: u64,
    /// Partition of unity: support radius (default: 4 × sample spacing + 2 cells).
    #[arg(long, value_parser = super::values::positive, help_heading = "Partition of unity")]
    pub support: Option<f64>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let inputs: Vec<&Path> = args
        .inputs
        .iter()
        .map(PathBuf::as_path)
        .chain(args.scans.as_deref())
        .collect();
    // A missing input stops the run here, before a (temporary) job is made for it.
    super::guard::check_inputs(&inputs)?;
    super::guard::check_output(&args.output, &inputs, args.force)?;
    if let Some(stats) = &args.stats {
        super::guard::check_output(stats, &inputs, args.force)?;
    }
    if args.method == Method::Poisson {
        return run_poisson(args);
    }
    let [input] = args.inputs.as_slice() else {
        anyhow::bail!("--method hoppe and pu take exactly one input");
    };
    let mut source = open_points(input)?;
    let mut cloud = PointChunk::for_schema(source.schema());
    let mut chunk = PointChunk::for_schema(source.schema());
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        cloud.extend_from(&chunk);
    }
    let samples = OrientedSamples::new(&cloud)
        .with_context(|| format!("reading oriented points from {}", input.display()))?;
    let mesh = match args.method {
        Method::Poisson => anyhow::bail!("the Poisson method runs in its own pipeline"),
        Method::Hoppe => hoppe_surface(
            &samples,
            &HoppeParams {
                resolution: args.resolution as usize,
                rho: args.rho,
                ..HoppeParams::default()
            },
        )?,
        Method::Pu => pu_surface(
            &samples,
            &PuParams {
                resolution: args.resolution as usize,
                k: args.pu_k as usize,
                support: args.support,
                ..PuParams::default()
            },
        )?,
    };
    write_mesh(&args.output, &mesh, &WriteOptions { ascii: args.ascii })?;
    if mesh.face_count() == 0 {
        return Ok(super::guard::empty_result(
            &args.output,
            "the field has no zero crossing on the grid (too few or too spread samples for \
             --resolution?)",
        ));
    }
    if super::bars::enabled() {
        note!(
            "{} points -> {} vertices, {} triangles",
            samples.len(),
            mesh.vertex_count(),
            mesh.face_count()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Normals → ingest → solve → extract in a job directory (given, or temporary and removed
/// on success), each stage measured into `JOB/stats.json` under `"reconstruct"`.
fn run_poisson(args: &Args) -> anyhow::Result<ExitCode> {
    let builtin = args.inputs.is_empty() && args.scans.is_none();
    let memory = super::memory_budget(args.memory);
    let temporary = match &args.job {
        Some(_) => None,
        None => Some(tempfile::tempdir().context("making a temporary job directory")?),
    };
    let dir = match (&args.job, &temporary) {
        (Some(dir), _) => dir.clone(),
        (None, Some(dir)) => dir.path().join("job"),
        (None, None) => anyhow::bail!("no job directory"),
    };
    // A temporary job is removed on success: flushing its store would only cost time.
    let sync = if temporary.is_some() {
        SyncPolicy::Never
    } else {
        SyncPolicy::Later
    };
    // One lock for every stage, so that a second run on this job stops at once.
    let job = Job::create(&dir)?
        .with_memory(memory)
        .with_sync(sync)
        .locked()?;
    let _interrupt = super::resume::on_interrupt_keep(&dir, temporary.is_some());
    let params = Params {
        depth: args.depth.unwrap_or(if builtin {
            BUILTIN_DEPTH
        } else {
            DEFAULT_DEPTH
        }),
        memory: Some(memory),
        confidence: args.input_normals.confidence.clone(),
        normals: args.input_normals.options(),
        solver: args.solver.params(),
        extract: ExtractParams {
            normals: args.vertex_normals,
            colors: args.colors,
            trim: args.trim,
            min_island: args.min_island,
            min_component: args.min_component,
            precision: super::extract::precision(args.double),
            ..ExtractParams::default()
        },
        force: args.force,
    };
    let input = match &args.scans {
        Some(conf) => RunInput::Scans(conf.clone()),
        None if builtin => RunInput::Builtin,
        None => RunInput::Files(args.inputs.clone()),
    };
    let output = RunOutput::File(&args.output, WriteOptions { ascii: args.ascii });
    // The stages the run announces: normals, ingest, solve, extract, [components], assembly.
    let stages = 5 + u64::from(params.extract.trim_options().is_some());
    super::bars::show_stages(stages, "reconstruct");
    let report = pipeline::run(&job, &input, &params, output);
    super::bars::hide_stages();
    let report = match report {
        Ok(report) => report,
        Err(error) => {
            let error = anyhow::Error::from(error);
            if !super::resume::worth_resuming(&dir, &error) {
                // The inputs or options are at fault: a rerun would stop the same way (a
                // temporary job is removed).
                return Err(error);
            }
            // A temporary job is resumable like any other: keep it and say how to go on.
            let temporary = temporary.map(tempfile::TempDir::keep).is_some();
            let kept = super::resume::resume_message(&dir, temporary);
            return Err(error.context(super::resume::Kept(kept)));
        }
    };
    if let octosurf::ingest::Outcome::Built(ingested) = &report.ingest {
        super::ingest::say_dropped(ingested);
    }
    if let Some(path) = &args.stats {
        let from = job.dir().stats();
        std::fs::copy(&from, path)
            .with_context(|| format!("copying {} to {}", from.display(), path.display()))?;
    }
    super::bars::note(&format!(
        "octosurf: {} vertices, {} triangles to {} in {:.2} s",
        report.extract.vertices,
        report.extract.triangles,
        args.output.display(),
        report.wall_seconds()
    ));
    if report.extract.triangles == 0 {
        return Ok(super::guard::empty_result(
            &args.output,
            &super::extract::empty_mesh_reason(&params.extract),
        ));
    }
    Ok(ExitCode::SUCCESS)
}
