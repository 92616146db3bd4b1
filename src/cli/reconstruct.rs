//! `octosurf reconstruct`: a mesh from oriented point clouds.
//!
//! The default method is `poisson`: ingest into a job's octree → screened Poisson solve →
//! dual marching cubes (`octosurf::ingest`, `octosurf::poisson`, `octosurf::dmc`), each stage
//! resumable in the job directory (`--job`; without it a temporary job is used and removed).
//! With no input it reconstructs a built-in virtual scan of a genus-2 double torus.
//! Every stage is measured into `JOB/stats.json` (see `stages`). The classic grid methods stay:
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
use octosurf::octree::flush::SyncPolicy;
use octosurf::poisson::{solve_job, PoissonParams};

use super::stages::{set_stats_entry, StageMeter, StageStats};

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
        default_value_t = 0.001,
        value_name = "FRACTION",
        help_heading = "Poisson"
    )]
    pub min_island: f64,
    /// Poisson: drop whole components with less than this fraction of the largest one's area
    /// (as `extract --min-component`); 0 keeps them all.
    #[arg(
        long,
        default_value_t = super::extract::DEFAULT_MIN_COMPONENT,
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
fn scans_cloud(
    conf: &Path,
    job: &Path,
    k: usize,
    confidence: &ingest::Confidence,
) -> anyhow::Result<PathBuf> {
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
        let weight = match confidence {
            ingest::Confidence::None => "",
            _ => "; their confidence is the sample weight",
        };
        eprintln!(
            "octosurf: {} scans, {points} points, normals estimated and turned toward each sensor{weight}",
            set.scans.len()
        );
    }
    Ok(cloud)
}

/// The built-in default input: a virtual range scan of the genus-2 double torus (12 sensors,
/// occluded parts unsampled, exact normals), written once into `JOB/input/`.
fn builtin_scan(job: &Path) -> anyhow::Result<PathBuf> {
    let path = job.join("input").join("virtual-scan.ply");
    if path.is_file() {
        return Ok(path);
    }
    let dir = job.join("input");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let shape = octosurf::sample::Shape::standard("double-torus", 1.0)?;
    let options = octosurf::sample::ScanOptions::default().with_total_rays(BUILTIN_RAYS);
    let cloud = octosurf::sample::virtual_scan(shape.surface(), &options)?;
    let schema = octosurf::core::PointSchema {
        normal_type: Some(octosurf::core::ScalarType::F32),
        ..octosurf::core::PointSchema::default()
    };
    let mut sink = octosurf::io::create_sink(&path, &schema, &WriteOptions::default())?;
    sink.write_vertices(&cloud)?;
    sink.finish()?;
    octosurf::progress::note(&format!(
        "octosurf: no input given: reconstructing a virtual scan of a double torus ({} points from {} sensors)",
        cloud.len(),
        options.views
    ));
    Ok(path)
}

/// Rays of the built-in virtual scan (about half of them hit the shape).
const BUILTIN_RAYS: u64 = 200_000;

/// What `stats.json`'s `"reconstruct"` entry records about the run.
#[derive(serde::Serialize)]
struct RunRecord<'a> {
    version: &'static str,
    inputs: Vec<String>,
    depth: u8,
    memory_budget: u64,
    point_weight: f64,
    /// Every solver option.
    solver: PoissonParams,
    normals: String,
    vertex_normals: bool,
    stages: &'a [StageStats],
    wall_seconds: f64,
    cpu_seconds: f64,
    peak_anonymous_bytes: u64,
}

/// Ingest → solve → extract in a job directory (given, or temporary and removed on success),
/// each stage measured into `JOB/stats.json` under `"reconstruct"`.
fn run_poisson(args: &Args) -> anyhow::Result<ExitCode> {
    let builtin = args.inputs.is_empty() && args.scans.is_none();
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
    std::fs::create_dir_all(&job).with_context(|| format!("creating {}", job.display()))?;
    let stage_bar = octosurf::progress::bar(3, "reconstruct");
    let mut stages: Vec<StageStats> = Vec::new();
    let record = |stages: &[StageStats]| -> anyhow::Result<()> {
        let run = RunRecord {
            version: env!("CARGO_PKG_VERSION"),
            inputs: args
                .inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect(),
            depth,
            memory_budget: memory,
            point_weight: args.solver.point_weight,
            solver: args.solver.params(),
            normals: format!("{:?}", args.input_normals.normals).to_lowercase(),
            vertex_normals: args.vertex_normals,
            stages,
            wall_seconds: stages.iter().map(|s| s.wall_seconds).sum(),
            cpu_seconds: stages.iter().map(|s| s.cpu_seconds).sum(),
            peak_anonymous_bytes: stages
                .iter()
                .map(|s| s.peak_anonymous_bytes)
                .max()
                .unwrap_or(0),
        };
        set_stats_entry(&job, "reconstruct", serde_json::to_value(&run)?)
    };

    stage_bar.set_message("normals");
    let meter = StageMeter::start("normals");
    let inputs = match (&args.scans, builtin) {
        (Some(conf), _) => vec![scans_cloud(
            conf,
            &job,
            args.input_normals.normals_k,
            &args.input_normals.confidence,
        )?],
        (None, true) => vec![builtin_scan(&job)?],
        (None, false) => args
            .input_normals
            .prepare(&args.inputs, &job, memory, false)?,
    };
    stages.push(meter.finish(false, serde_json::json!({ "inputs": inputs.len() })));

    stage_bar.set_message("ingest");
    let meter = StageMeter::start("ingest");
    let params = IngestParams {
        depth,
        memory,
        force: false,
        confidence: args.input_normals.confidence.clone(),
    };
    // A temporary job is removed on success: flushing its store would only cost time.
    let control = Control {
        sync: if temporary.is_some() {
            SyncPolicy::Never
        } else {
            SyncPolicy::Later
        },
        ..Control::default()
    };
    let outcome = ingest::ingest(&job, &FileInputs::new(inputs), &params, &control)?;
    if let ingest::Outcome::Built(report) = &outcome {
        super::ingest::say_if_started_over(report);
    }
    let counts = match &outcome {
        ingest::Outcome::Built(report) => serde_json::json!({
            "points": report.points_kept,
            "dropped": report.dropped_bad_positions + report.dropped_bad_normals + report.dropped_zero_weights,
            "dropped_zero_weights": report.dropped_zero_weights,
            "weight_properties": report.weight_properties,
            "weighted": report.weighted,
            "nodes_per_level": report.nodes_per_level,
        }),
        ingest::Outcome::AlreadyDone => serde_json::json!({}),
    };
    stages.push(meter.finish(outcome == ingest::Outcome::AlreadyDone, counts));
    record(&stages)?;
    stage_bar.inc(1);

    stage_bar.set_message("solve");
    let meter = StageMeter::start("solve");
    let solve = args.solver.params();
    let level_bar = octosurf::progress::bar(u64::from(depth) + 1, "solve");
    let mut levels = Vec::new();
    let mut resumed = 0u32;
    let solution = solve_job(&job, &solve, Some(memory), |report, restored| {
        resumed += u32::from(restored);
        level_bar.set_position(u64::from(report.depth) + 1);
        level_bar.set_message(format!("level {} ({} nodes)", report.depth, report.nodes));
        levels.push(report.clone());
    })?;
    level_bar.finish_and_clear();
    let counts = serde_json::json!({
        "levels": levels,
        "levels_resumed": resumed,
        "phase_seconds": solution.phase_seconds(),
        "iso_value": solution.iso_value(),
    });
    stages.push(meter.finish(resumed as usize == levels.len(), counts));
    record(&stages)?;
    stage_bar.inc(1);

    stage_bar.set_message("extract");
    let meter = StageMeter::start("extract");
    let (vertices, triangles, _, _) = super::extract::extract_job_to(
        &job,
        None,
        super::extract::Extras {
            normals: args.vertex_normals,
            colors: args.colors,
            memory: Some(memory),
            trim: super::extract::trim_options(args.trim, args.min_island, args.min_component),
            ..Default::default()
        },
        &args.output,
        &WriteOptions { ascii: args.ascii },
        super::extract::SolutionSource::Given(Box::new(solution)),
    )?;
    let counts = serde_json::json!({
        "vertices": vertices,
        "triangles": triangles,
    });
    stages.push(meter.finish(false, counts));
    record(&stages)?;
    stage_bar.finish_and_clear();
    if let Some(path) = &args.stats {
        let from = job.join("stats.json");
        std::fs::copy(&from, path)
            .with_context(|| format!("copying {} to {}", from.display(), path.display()))?;
    }
    let total: f64 = stages.iter().map(|s| s.wall_seconds).sum();
    octosurf::progress::note(&format!(
        "octosurf: {vertices} vertices, {triangles} triangles to {} in {total:.2} s",
        args.output.display()
    ));
    Ok(ExitCode::SUCCESS)
}
