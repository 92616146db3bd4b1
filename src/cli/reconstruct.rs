//! `octosurf reconstruct`: a mesh from oriented point clouds.
//!
//! The default method is `poisson`: normals → ingest → screened Poisson solve → dual
//! marching cubes, run by the library (`octosurf::pipeline::run`), each stage resumable in the
//! job directory (`--job`; without it a temporary job is used and removed). With no input it
//! reconstructs a built-in virtual scan of a genus-2 double torus. Every stage is measured
//! into `JOB/stats.json`. The classic grid methods stay:
//! Hoppe et al.'s signed distance and a partition of unity (`octosurf::implicit`),
//! contoured by marching cubes, on a single input. This file only turns arguments into
//! parameters.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use octosurf::core::PointChunk;
use octosurf::implicit::{hoppe_surface, pu_surface, HoppeParams, OrientedSamples, PuParams};
use octosurf::io::{open_points, write_mesh, WriteOptions, DEFAULT_CHUNK};
use octosurf::octree::flush::SyncPolicy;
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
    /// Point clouds (any point format; normals estimated when missing; Hoppe and PU take one
    /// oriented cloud). None: a built-in virtual scan of a double torus.
    #[arg(value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// Output mesh, by extension.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Registered range scans instead of INPUT: a `.conf` of `bmesh FILE tx ty tz qx qy qz qw`
    /// lines (p_world = R(q)⁻¹·p + t); normals are estimated in each scan's frame and turned
    /// toward its sensor (+z).
    #[arg(long, value_name = "CONF", conflicts_with = "inputs")]
    pub scans: Option<PathBuf>,
    /// Reconstruction method.
    #[arg(long, value_enum, default_value_t = Method::default())]
    pub method: Method,
    /// Poisson: the job directory (resumable); default a temporary one, removed on success.
    #[arg(long, value_name = "DIR", help_heading = "Poisson")]
    pub job: Option<PathBuf>,
    /// Poisson: finest octree depth (default 10, or 7 for the built-in sphere).
    #[arg(long, short, value_name = "D", help_heading = "Poisson")]
    pub depth: Option<u8>,
    /// Poisson: memory budget, e.g. 512M or 4G (default: a quarter of RAM).
    #[arg(long, value_name = "SIZE", help_heading = "Poisson")]
    pub memory: Option<String>,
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
    #[arg(long, value_name = "T", help_heading = "Poisson")]
    pub trim: Option<f64>,
    /// Poisson: with --trim, drop components with less than this fraction of the kept area.
    #[arg(
        long,
        default_value_t = DEFAULT_MIN_ISLAND,
        value_name = "FRACTION",
        help_heading = "Poisson"
    )]
    pub min_island: f64,
    /// Poisson: drop whole components with less than this fraction of the largest one's area
    /// (as `extract --min-component`); 0 keeps them all.
    #[arg(
        long,
        default_value_t = DEFAULT_MIN_COMPONENT,
        value_name = "FRACTION",
        help_heading = "Poisson"
    )]
    pub min_component: f64,
    #[command(flatten)]
    pub input_normals: super::ingest::NormalsArgs,
    /// Grid cells along the longest side of the cloud's box (Hoppe, PU).
    #[arg(long, default_value_t = 128)]
    pub resolution: usize,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,
    /// Hoppe: distance beyond which the field is unknown (default: 2 × sample spacing + 1 cell).
    #[arg(long, help_heading = "Hoppe")]
    pub rho: Option<f64>,
    /// Partition of unity: neighbours blended per grid point.
    #[arg(long, default_value_t = 12, help_heading = "Partition of unity")]
    pub k: usize,
    /// Partition of unity: support radius (default: 4 × sample spacing + 2 cells).
    #[arg(long, help_heading = "Partition of unity")]
    pub support: Option<f64>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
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
                resolution: args.resolution,
                rho: args.rho,
                ..HoppeParams::default()
            },
        )?,
        Method::Pu => pu_surface(
            &samples,
            &PuParams {
                resolution: args.resolution,
                k: args.k,
                support: args.support,
                ..PuParams::default()
            },
        )?,
    };
    write_mesh(&args.output, &mesh, &WriteOptions { ascii: args.ascii })?;
    if super::bars::enabled() {
        eprintln!(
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
    let memory = super::memory_budget(args.memory.as_deref())?;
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
    let job = Job::create(&dir)?.with_memory(memory).with_sync(sync);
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
            ..ExtractParams::default()
        },
        sync,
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
    let report = report?;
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
    Ok(ExitCode::SUCCESS)
}
