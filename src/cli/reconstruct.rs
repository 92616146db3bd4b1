//! `octosurf reconstruct`: a mesh from oriented point clouds.
//!
//! The default method is `poisson`: ingest into a job's octree → screened Poisson solve →
//! dual marching cubes (`octosurf::ingest`, `octosurf::poisson`, `octosurf::dmc`), each stage
//! resumable in the job directory (`--job`; without it a temporary job is used and removed).
//! With no input it reconstructs a built-in synthetic sphere. The classic grid methods stay:
//! Hoppe et al.'s signed distance and a partition of unity (`octosurf::implicit`),
//! contoured by marching cubes, on a single input. This file only turns arguments into
//! parameters.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use octosurf::core::PointChunk;
use octosurf::implicit::{hoppe_surface, pu_surface, HoppeParams, OrientedSamples, PuParams};
use octosurf::ingest::{self, Control, FileInputs, IngestParams};
use octosurf::io::{open_points, write_mesh, WriteOptions, DEFAULT_CHUNK};
use octosurf::memory;
use octosurf::normals;
use octosurf::poisson::{solve_job, PoissonParams};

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
    /// Oriented point clouds (any point format with normals; Hoppe and PU take one). None: a
    /// built-in synthetic sphere (`synthetic:sphere:100000`).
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
    /// Poisson: screening weight α.
    #[arg(
        long,
        default_value_t = 4.0,
        value_name = "A",
        help_heading = "Poisson"
    )]
    pub point_weight: f64,
    /// Poisson: write per-vertex normals from ∇χ.
    #[arg(long, help_heading = "Poisson")]
    pub vertex_normals: bool,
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
    if octosurf::progress::enabled() {
        eprintln!(
            "{} points -> {} vertices, {} triangles",
            samples.len(),
            mesh.vertex_count(),
            mesh.face_count()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The registered scans of `conf` as one cloud with sensor-oriented normals, in
/// `JOB/normals/scans.ply` (made once; reused by a rerun).
fn scans_cloud(conf: &Path, job: &Path, k: usize) -> anyhow::Result<PathBuf> {
    let dir = job.join("normals");
    let cloud = dir.join("scans.ply");
    if !cloud.is_file() {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let set = normals::read_conf(conf)?;
        let sink = octosurf::io::create_sink(
            &cloud,
            &normals::scans::scan_schema(),
            &WriteOptions::default(),
        )?;
        let params = normals::NormalParams {
            k,
            ..normals::NormalParams::default()
        };
        let points = normals::scans::estimate_scans(&set, &params, sink)
            .with_context(|| format!("estimating normals of the scans in {}", conf.display()))?;
        eprintln!(
            "octosurf: {} scans, {points} points, normals estimated and turned toward each sensor",
            set.scans.len()
        );
    }
    Ok(cloud)
}

/// Ingest → solve → extract in a job directory (given, or temporary and removed on success).
fn run_poisson(args: &Args) -> anyhow::Result<ExitCode> {
    let builtin = args.inputs.is_empty() && args.scans.is_none();
    let inputs = if builtin {
        vec![PathBuf::from("synthetic:sphere:100000")]
    } else {
        args.inputs.clone()
    };
    let memory = match &args.memory {
        Some(text) => memory::parse_size(text)?,
        None => memory::default_budget(),
    };
    let depth = args
        .depth
        .unwrap_or(if builtin { 7 } else { ingest::DEFAULT_DEPTH });
    let temporary = match &args.job {
        Some(_) => None,
        None => Some(tempfile::tempdir().context("making a temporary job directory")?),
    };
    let job = match (&args.job, &temporary) {
        (Some(dir), _) => dir.clone(),
        (None, Some(dir)) => dir.path().join("job"),
        (None, None) => anyhow::bail!("no job directory"),
    };
    let params = IngestParams {
        depth,
        memory,
        force: false,
    };
    let inputs = match &args.scans {
        Some(conf) => vec![scans_cloud(conf, &job, args.input_normals.normals_k)?],
        None => args.input_normals.prepare(&inputs, &job, memory, false)?,
    };
    ingest::ingest(&job, &FileInputs::new(inputs), &params, &Control::default())?;
    let solve = PoissonParams {
        point_weight: args.point_weight,
        ..PoissonParams::default()
    };
    solve_job(&job, &solve, Some(memory), |_, _| {})?;
    let (vertices, triangles, _, _) = super::extract::extract_job_to(
        &job,
        3,
        super::extract::Extras {
            normals: args.vertex_normals,
            ..Default::default()
        },
        &args.output,
        &WriteOptions { ascii: args.ascii },
    )?;
    if octosurf::progress::enabled() {
        eprintln!(
            "{vertices} vertices, {triangles} triangles to {}",
            args.output.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
