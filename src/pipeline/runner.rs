//! A whole reconstruction in one job: normals → ingest → solve → extract, each stage
//! measured (wall, CPU, peak anonymous memory, counts) into `DIR/stats.json` under
//! `"reconstruct"`, and [`reconstruct`], the one call for a cloud held in memory.
//!
//! This is the stage order, the iso-value's hand-over (the solve's `Solution` goes straight to
//! the extraction) and the store's flushing policy for a throw-away job, in one place: the
//! command line's `reconstruct`, the Python package and library callers all run it.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::core::{PointChunk, PolyMesh};
use crate::error::{Error, Result};
use crate::ingest::{FileInputs, Outcome};
use crate::io::{create_sink, WriteOptions};
use crate::octree::flush::SyncPolicy;
use crate::pipeline::job::{
    BuiltinReport, ExtractReport, Job, NormalsReport, ScansReport, SolveReport,
};
use crate::pipeline::params::Params;
use crate::pipeline::stats::{StageMeter, StageStats};
use crate::poisson::PoissonParams;

/// A cloud held in memory: positions, and optionally normals, colours and extra properties
/// (structure of arrays).
pub type PointSet = PointChunk;

/// A polygon mesh held in memory.
pub type Mesh = PolyMesh;

/// What a run reconstructs from.
#[derive(Clone, Debug, PartialEq)]
pub enum RunInput {
    /// Point files (any format), merged into one cloud; normals are estimated where missing.
    Files(Vec<PathBuf>),
    /// Registered range scans listed in a `.conf` file.
    Scans(PathBuf),
    /// The built-in virtual scan of a genus-2 double torus.
    Builtin,
}

/// Where a run's mesh goes.
#[derive(Clone, Debug)]
pub enum RunOutput<'a> {
    /// A file, by extension.
    File(&'a Path, WriteOptions),
    /// A mesh in memory, returned in the report.
    Memory,
}

/// What the first stage did with the inputs.
#[derive(Clone, Debug, PartialEq)]
pub enum Prepared {
    /// Point files, some given companions with estimated normals.
    Files(NormalsReport),
    /// Registered scans merged into one cloud.
    Scans(ScansReport),
    /// The built-in virtual scan.
    Builtin(BuiltinReport),
}

/// What a run did.
#[derive(Debug)]
pub struct RunReport {
    /// The normals stage.
    pub prepared: Prepared,
    /// The ingest.
    pub ingest: Outcome,
    /// The solve.
    pub solve: SolveReport,
    /// The extraction.
    pub extract: ExtractReport,
    /// The mesh, for [`RunOutput::Memory`].
    pub mesh: Option<Mesh>,
    /// Each stage's measurements, as in `stats.json`.
    pub stages: Vec<StageStats>,
}

impl RunReport {
    /// Wall seconds over all stages.
    pub fn wall_seconds(&self) -> f64 {
        self.stages.iter().map(|s| s.wall_seconds).sum()
    }
}

/// What `stats.json`'s `"reconstruct"` entry records about the run.
#[derive(Serialize)]
struct RunRecord<'a> {
    version: &'static str,
    inputs: Vec<String>,
    depth: u8,
    memory_budget: u64,
    /// The process's cgroup memory limit, when it has one.
    memory_limit: Option<u64>,
    /// The read-ahead of the job folder's device (`memory::readahead_bytes`): what a
    /// memory map's page fault reads there, which decides a capped run's reads.
    readahead_bytes: Option<u64>,
    point_weight: f64,
    /// Every solver option.
    solver: &'a PoissonParams,
    normals: String,
    vertex_normals: bool,
    stages: &'a [StageStats],
    wall_seconds: f64,
    cpu_seconds: f64,
    peak_anonymous_bytes: u64,
    /// The largest peak resident set of a stage (file-backed map pages included).
    peak_resident_bytes: u64,
    /// Bytes read from and written to storage by all stages.
    bytes_read: u64,
    bytes_written: u64,
}

/// Runs normals → ingest → solve → extract in `job` (continuing whatever an earlier run of
/// the same inputs and options left), writing the mesh to `output`; each stage is measured
/// into `DIR/stats.json` under `"reconstruct"` as soon as it ends.
///
/// # Errors
/// The stages' errors (see [`Job`]).
pub fn run(
    job: &Job,
    input: &RunInput,
    params: &Params,
    output: RunOutput<'_>,
) -> Result<RunReport> {
    // Between the stages too (each stage bounds itself: `Job`), the job's budget holds.
    let _bounded = crate::resident::bounded(job.memory());
    let record_inputs: Vec<String> = match input {
        RunInput::Files(paths) => paths.iter().map(|p| p.display().to_string()).collect(),
        RunInput::Scans(_) | RunInput::Builtin => Vec::new(),
    };
    let mut stages: Vec<StageStats> = Vec::new();
    let record = |stages: &[StageStats]| -> Result<()> {
        let run = RunRecord {
            version: env!("CARGO_PKG_VERSION"),
            inputs: record_inputs.clone(),
            depth: params.depth,
            memory_budget: job.memory(),
            memory_limit: crate::memory::cgroup_limit(),
            readahead_bytes: crate::memory::readahead_bytes(job.path()),
            point_weight: params.solver.point_weight,
            solver: &params.solver,
            normals: format!("{:?}", params.normals.mode).to_lowercase(),
            vertex_normals: params.extract.normals,
            stages,
            wall_seconds: stages.iter().map(|s| s.wall_seconds).sum(),
            cpu_seconds: stages.iter().map(|s| s.cpu_seconds).sum(),
            peak_anonymous_bytes: stages
                .iter()
                .map(|s| s.peak_anonymous_bytes)
                .max()
                .unwrap_or(0),
            peak_resident_bytes: stages
                .iter()
                .map(|s| s.peak_resident_bytes)
                .max()
                .unwrap_or(0),
            bytes_read: stages.iter().map(|s| s.bytes_read).sum(),
            bytes_written: stages.iter().map(|s| s.bytes_written).sum(),
        };
        let value = serde_json::to_value(&run)
            .map_err(|e| Error::format(job.dir().stats(), format!("cannot encode stats: {e}")))?;
        job.dir().set_stats_entry("reconstruct", value)
    };

    let meter = StageMeter::start("normals");
    let (prepared, inputs) = match input {
        RunInput::Scans(conf) => {
            let report = job.scans(conf, params.normals.k, &params.confidence)?;
            let cloud = report.cloud.clone();
            (Prepared::Scans(report), vec![cloud])
        }
        RunInput::Builtin => {
            let report = job.builtin_input()?;
            if let Some((points, sensors)) = report.made {
                log::info!(
                    "no input given: reconstructing a virtual scan of a double torus ({points} \
                     points from {sensors} sensors)"
                );
            }
            let cloud = report.cloud.clone();
            (Prepared::Builtin(report), vec![cloud])
        }
        RunInput::Files(paths) => {
            let report = job.normals(paths, &params.normals, &params.confidence, params.force)?;
            let paths = report.paths.clone();
            (Prepared::Files(report), paths)
        }
    };
    stages.push(meter.finish(false, serde_json::json!({ "inputs": inputs.len() })));

    let meter = StageMeter::start("ingest");
    let ingest = job.ingest_from(
        &FileInputs::new(inputs),
        params.depth,
        &params.confidence,
        params.force,
    )?;
    let counts = match &ingest {
        Outcome::Built(report) => serde_json::json!({
            "points": report.points_kept,
            "dropped": report.dropped_bad_positions + report.dropped_bad_normals + report.dropped_zero_weights,
            "dropped_zero_weights": report.dropped_zero_weights,
            "weight_properties": report.weight_properties,
            "weighted": report.weighted,
            "nodes_per_level": report.nodes_per_level,
        }),
        Outcome::AlreadyDone => serde_json::json!({}),
    };
    stages.push(meter.finish(ingest == Outcome::AlreadyDone, counts));
    record(&stages)?;

    let meter = StageMeter::start("solve");
    let solve = job.solve(&params.solver)?;
    let counts = serde_json::json!({
        "levels": solve.levels,
        "levels_resumed": solve.levels_resumed,
        "phases": solve.phases,
        "iso_value": solve.iso_value,
    });
    stages.push(meter.finish(solve.levels_resumed == solve.levels.len(), counts));
    record(&stages)?;

    let meter = StageMeter::start("extract");
    let (extract, mesh) = match output {
        RunOutput::File(path, write) => (job.extract_to(&params.extract, path, &write)?, None),
        RunOutput::Memory => {
            let (mesh, report) = job.extract_mesh(&params.extract)?;
            (report, Some(mesh))
        }
    };
    let counts = serde_json::json!({
        "vertices": extract.vertices,
        "triangles": extract.triangles,
    });
    stages.push(meter.finish(false, counts));
    record(&stages)?;
    Ok(RunReport {
        prepared,
        ingest,
        solve,
        extract,
        mesh,
        stages,
    })
}

/// Reconstructs the surface of a cloud held in memory: a watertight mesh (positions in the
/// cloud's coordinates) by screened Poisson over an adaptive octree and dual marching cubes.
/// The cloud is written once into a temporary job, which is removed afterwards; normals are
/// estimated when `points` has none (`params.normals`).
///
/// ```
/// use octosurf::sample::{sample_points, SampleOptions, Shape};
///
/// # fn main() -> octosurf::Result<()> {
/// // 20,000 points with exact normals on the standard torus.
/// let torus = Shape::standard("torus", 1.0)?;
/// let options = SampleOptions { count: 20_000, ..Default::default() };
/// let points = sample_points(&torus, &options)?;
/// let params = octosurf::Params { depth: 6, ..Default::default() };
/// let mesh = octosurf::reconstruct(&points, &params)?;
/// let report = octosurf::mesh::check(&mesh);
/// assert!(report.watertight && report.genus == Some(1));
/// # Ok(())
/// # }
/// ```
///
/// # Errors
/// `Error::InvalidArgument` for an empty cloud; the stages' errors (e.g. a point without a
/// finite position is dropped, a cloud whose normals cannot be estimated is refused).
pub fn reconstruct(points: &PointSet, params: &Params) -> Result<Mesh> {
    let _bounded = crate::resident::bounded(params.memory_budget());
    let temporary = TemporaryJob::with_cloud(points, params)?;
    temporary
        .run(params)?
        .mesh
        .ok_or_else(|| Error::InvalidArgument("the run made no mesh".into()))
}

/// [`reconstruct`] with the run's report: the mesh (in [`RunReport::mesh`]) and what each
/// stage did and took ([`RunReport::stages`], as the command line's `reconstruct --stats`
/// records them), for a caller that measures or logs the run. The cloud is taken by value
/// and dropped once it is written into the job, so that the run does not hold it in memory
/// beside its own working set (the Python package hands over its copy of the arrays).
///
/// # Errors
/// As [`reconstruct`].
pub fn reconstruct_report(points: PointSet, params: &Params) -> Result<RunReport> {
    let _bounded = crate::resident::bounded(params.memory_budget());
    let temporary = TemporaryJob::with_cloud(&points, params)?;
    drop(points);
    temporary.run(params)
}

/// A throw-away job holding a cloud given in memory, removed when dropped.
struct TemporaryJob {
    job: Job,
    cloud: PathBuf,
    /// Removes the folder when dropped (after `job`).
    _folder: tempfile::TempDir,
}

impl TemporaryJob {
    /// A temporary job with `points` written into it once (a PLY of doubles).
    fn with_cloud(points: &PointSet, params: &Params) -> Result<TemporaryJob> {
        if points.is_empty() {
            return Err(Error::InvalidArgument(
                "an empty cloud has no surface".into(),
            ));
        }
        let folder = tempfile::tempdir().map_err(|e| Error::io(std::env::temp_dir(), e))?;
        // A temporary job is removed at the end: flushing its store would only cost time.
        let job = Job::create(&folder.path().join("job"))?
            .with_memory(params.memory_budget())
            .with_sync(SyncPolicy::Never);
        let cloud = job.dir().given_input();
        let dir = job.dir().input_dir();
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        let mut schema = crate::core::PointSchema::positions(crate::core::ScalarType::F64);
        if !points.normals.is_empty() {
            schema.normal_type = Some(crate::core::ScalarType::F64);
        }
        schema.has_colors = !points.colors.is_empty();
        let mut sink = create_sink(&cloud, &schema, &WriteOptions::default())?;
        if points.extras.is_empty() {
            sink.write_vertices(points)?;
        } else {
            // Extra properties have no names here: the cloud is written without them.
            sink.write_vertices(&PointChunk {
                positions: points.positions.clone(),
                normals: points.normals.clone(),
                colors: points.colors.clone(),
                extras: Vec::new(),
            })?;
        }
        sink.finish()?;
        Ok(TemporaryJob {
            job,
            cloud,
            _folder: folder,
        })
    }

    /// The pipeline on the job's cloud, the mesh kept in memory.
    fn run(&self, params: &Params) -> Result<RunReport> {
        run(
            &self.job,
            &RunInput::Files(vec![self.cloud.clone()]),
            params,
            RunOutput::Memory,
        )
    }
}
