//! A job described for people and scripts (`octosurf info DIR`): inputs, points, bounding
//! box, depth, nodes per level, the progress of every stage (`status`) and the disk space
//! used.
//!
//! It only reads the stages' records, the store's header and file sizes.

use std::path::Path;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::job::manifest::Manifest;
use crate::job::JobDir;
use crate::octree::flush::FlushState;
use crate::octree::OctreeStore;
use crate::pipeline::status::{status, JobStatus, StageState};
use crate::progress::Stage;

/// What `octosurf info DIR` prints.
#[derive(Clone, Debug, Serialize)]
pub struct JobSummary {
    /// The job folder.
    pub job: String,
    /// Finest octree depth.
    pub depth: u8,
    /// The inputs, in order.
    pub inputs: Vec<InputSummary>,
    /// Points stored (kept), once the store exists.
    pub points: Option<u64>,
    /// Points read, dropped for a bad position, dropped for a bad normal (after the scan).
    pub points_in: Option<u64>,
    /// Points dropped for a NaN or infinite coordinate.
    pub dropped_bad_positions: Option<u64>,
    /// Points dropped for a zero-length or non-finite normal.
    pub dropped_bad_normals: Option<u64>,
    /// Points dropped for a zero weight, once every input is scanned.
    pub dropped_zero_weights: Option<u64>,
    /// Where sample weights come from (`--confidence`).
    pub confidence: String,
    /// The finished store's normals carry sample weights.
    pub weighted: Option<bool>,
    /// Bounding box of the kept input points (input coordinates), lower corner.
    pub bounds_min: Option<[f64; 3]>,
    /// Upper corner of the same box.
    pub bounds_max: Option<[f64; 3]>,
    /// Unit cube to input coordinates: `origin + u * scale`.
    pub origin: Option<[f64; 3]>,
    /// Edge of the unit cube in input units.
    pub scale: Option<f64>,
    /// Nodes per level, once the store exists.
    pub nodes_per_level: Vec<u64>,
    /// Of those, the nodes holding points (the others are the closure's: see `octree::store`).
    pub occupied_per_level: Vec<u64>,
    /// Stage name to state in words ("not started", "done", or what is in progress).
    pub stages: std::collections::BTreeMap<String, String>,
    /// Every stage's progress, in pipeline order, and the process driving the job.
    pub status: JobStatus,
    /// Where the job is: running or stopped, in which stage, at which unit (`None` when no
    /// stage is in progress).
    pub position: Option<String>,
    /// Bytes of all files under the job folder.
    pub disk_bytes: u64,
    /// Whether the finished store is on stable storage yet (see `octree::flush`).
    pub store_flush: Option<String>,
}

/// One input of a job.
#[derive(Clone, Debug, Serialize)]
pub struct InputSummary {
    /// Absolute path (or synthetic name).
    pub path: String,
    /// Size in bytes when the job was made.
    pub size: u64,
    /// Points read, once scanned.
    pub points: Option<u64>,
}

/// Describes the job in `dir`.
///
/// # Errors
/// `Error::Job` when `dir` holds neither a job manifest nor a normals stage's state, or a
/// corrupt manifest; `Error::Io` or `Error::Format` when a finished store cannot be opened.
pub fn describe(dir: &Path) -> Result<JobSummary> {
    let job = JobDir::new(dir);
    let status = status(dir);
    let position = status.summary();
    let stages = status
        .stages
        .iter()
        .map(|s| (s.stage.name().to_string(), s.detail.clone()))
        .collect();
    if !job.exists() {
        let started = |stage: Stage| {
            status
                .stages
                .iter()
                .any(|s| s.stage == stage && s.state != StageState::NotStarted)
        };
        if started(Stage::Normals) || started(Stage::Ingest) {
            // Killed while estimating normals, or ingest tasks ran: before the ingest's
            // finish made the manifest.
            return Ok(JobSummary {
                job: dir.display().to_string(),
                depth: 0,
                inputs: Vec::new(),
                points: None,
                points_in: None,
                dropped_bad_positions: None,
                dropped_bad_normals: None,
                dropped_zero_weights: None,
                confidence: String::new(),
                weighted: None,
                bounds_min: None,
                bounds_max: None,
                origin: None,
                scale: None,
                nodes_per_level: Vec::new(),
                occupied_per_level: Vec::new(),
                stages,
                status,
                position,
                disk_bytes: disk_use(dir),
                store_flush: None,
            });
        }
        return Err(Error::Job {
            path: dir.to_path_buf(),
            message: "no manifest.bin: not a job directory".into(),
        });
    }
    let m = Manifest::load(&job.manifest())?;
    let scans = &m.ingest.scans;
    let scanned = scans.iter().all(Option::is_some);
    let sum = |f: &dyn Fn(&crate::job::manifest::InputScan) -> u64| {
        scanned.then(|| scans.iter().flatten().map(f).sum())
    };
    let mut summary = JobSummary {
        job: dir.display().to_string(),
        depth: m.options.depth,
        inputs: m
            .inputs
            .iter()
            .zip(scans)
            .map(|(id, scan)| InputSummary {
                path: id.path.clone(),
                size: id.size,
                points: scan.as_ref().map(|s| s.points),
            })
            .collect(),
        points: None,
        points_in: sum(&|s| s.points),
        dropped_bad_positions: sum(&|s| s.bad_positions),
        dropped_bad_normals: sum(&|s| s.bad_normals),
        dropped_zero_weights: sum(&|s| s.zero_weights),
        confidence: m.options.confidence.to_string(),
        weighted: None,
        bounds_min: None,
        bounds_max: None,
        origin: None,
        scale: None,
        nodes_per_level: Vec::new(),
        occupied_per_level: Vec::new(),
        stages,
        status,
        position,
        disk_bytes: disk_use(dir),
        store_flush: None,
    };
    if m.ingest.finished {
        let flush_state = crate::octree::flush::state(&job.store());
        summary.store_flush = Some(
            match &flush_state {
                FlushState::Flushed => "flushed",
                FlushState::Pending { flush_wanted: true } => "pending (the solve flushes it)",
                FlushState::Pending {
                    flush_wanted: false,
                } => "left to the kernel (sync policy: never)",
                FlushState::Stale { .. } => "lost in a restart",
            }
            .to_string(),
        );
        if matches!(flush_state, FlushState::Stale { .. })
            || crate::octree::store::outdated_version(&job.store()).is_some()
        {
            // `status` says why the store cannot be used.
            return Ok(summary);
        }
        let store = OctreeStore::open(&job.store())?;
        let h = store.header();
        summary.points = Some(h.point_count);
        summary.weighted = Some(h.weighted_normals);
        summary.nodes_per_level = h.level_counts.clone();
        summary.occupied_per_level = h.occupied_counts.clone();
        if !h.input_bounds.is_empty() {
            summary.bounds_min = Some(h.input_bounds.min.to_array());
            summary.bounds_max = Some(h.input_bounds.max.to_array());
        }
        summary.origin = Some(h.origin);
        summary.scale = Some(h.scale);
    }
    Ok(summary)
}

/// Total size of the files under `dir` (not following links).
fn disk_use(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.file_type() {
            Ok(t) if t.is_dir() => disk_use(&e.path()),
            Ok(t) if t.is_file() => e.metadata().map_or(0, |m| m.len()),
            _ => 0,
        })
        .sum()
}
