//! Keyword arguments to the library's parameters. Every default is the library's
//! (`octosurf::Params::default()` and the constants of `octosurf::pipeline::params`); an
//! argument left at `None` keeps it.

use std::path::PathBuf;

use glam::DVec3;
use octosurf::dmc::Precision;
use octosurf::ingest::{Confidence, IngestPhase};
use octosurf::normals::NormalsMode;
use octosurf::pipeline::{ExtractParams, Params};
use octosurf::poisson::PoissonParams;
use pyo3::prelude::*;

use crate::errors::{value_error, OrRaise};

/// A memory budget: bytes, or text such as `"512M"` or `"4G"`.
pub fn memory(value: Option<&Bound<'_, PyAny>>) -> PyResult<Option<u64>> {
    let Some(value) = value else {
        return Ok(None);
    };
    if let Ok(bytes) = value.extract::<u64>() {
        return Ok(Some(bytes));
    }
    let text: String = value
        .extract()
        .map_err(|_| value_error("memory must be a number of bytes or text such as \"4G\""))?;
    octosurf::memory::parse_size(&text).or_raise().map(Some)
}

/// The solver's options.
pub fn solver(point_weight: Option<f64>, samples_per_node: Option<f64>) -> PoissonParams {
    let defaults = PoissonParams::default();
    PoissonParams {
        point_weight: point_weight.unwrap_or(defaults.point_weight),
        samples_per_node: samples_per_node.unwrap_or(defaults.samples_per_node),
        ..defaults
    }
}

/// What the extraction writes and trims.
#[derive(Clone, Copy, Debug)]
pub struct Extract {
    /// Per-vertex normals from ∇χ.
    pub vertex_normals: bool,
    /// A `density` property per vertex.
    pub density: bool,
    /// Vertex colours from the samples.
    pub colors: bool,
    /// Density trimming threshold.
    pub trim: Option<f64>,
    /// Islands dropped by trimming, as a fraction of the kept area.
    pub min_island: Option<f64>,
    /// Components dropped, as a fraction of the largest one's area.
    pub min_component: Option<f64>,
    /// Write coordinates as doubles (f64) rather than floats (f32).
    pub double: bool,
}

impl Extract {
    /// The library's extraction parameters.
    pub fn params(&self) -> ExtractParams {
        let defaults = ExtractParams::default();
        ExtractParams {
            normals: self.vertex_normals,
            density: self.density,
            colors: self.colors,
            trim: self.trim,
            min_island: self.min_island.unwrap_or(defaults.min_island),
            min_component: self.min_component.unwrap_or(defaults.min_component),
            precision: if self.double {
                Precision::Double
            } else {
                Precision::Single
            },
            ..defaults
        }
    }
}

/// The normals stage's mode by name: `auto`, `estimate`, `keep` or `reorient`.
pub fn normals_mode(name: &str) -> PyResult<NormalsMode> {
    Ok(match name {
        "auto" => NormalsMode::Auto,
        "estimate" => NormalsMode::Estimate,
        "keep" => NormalsMode::Keep,
        "reorient" => NormalsMode::Reorient,
        other => {
            return Err(value_error(format!(
                "normals mode {other:?}: expected auto, estimate, keep or reorient"
            )))
        }
    })
}

/// A task's place in its array, `(task, tasks)`, when `task` or `tasks` is given: both must
/// be, with `task < tasks`.
pub fn task_pair(task: Option<u64>, tasks: Option<u64>) -> PyResult<Option<(u64, u64)>> {
    match (task, tasks) {
        (None, None) => Ok(None),
        (Some(k), Some(n)) if k < n => Ok(Some((k, n))),
        (Some(k), Some(n)) => Err(value_error(format!(
            "task {k} of {n}: a task is numbered from 0 to tasks - 1"
        ))),
        _ => Err(value_error(
            "task and tasks go together: give both (task K of tasks N) or neither".to_string(),
        )),
    }
}

/// The ingest array a task belongs to by name: `scan`, `spill`, `merge` or `closure`.
pub fn ingest_phase(name: &str) -> PyResult<IngestPhase> {
    Ok(match name {
        "scan" => IngestPhase::Scan,
        "spill" => IngestPhase::Spill,
        "merge" => IngestPhase::Merge,
        "closure" => IngestPhase::Closure,
        other => {
            return Err(value_error(format!(
                "ingest phase {other:?}: expected scan, spill, merge or closure"
            )))
        }
    })
}

/// The sample weights' source: `auto`, `none` or a vertex property's name.
pub fn confidence(name: &str) -> PyResult<Confidence> {
    Confidence::parse(name).map_err(|e| value_error(format!("confidence {name:?}: {e}")))
}

/// Everything a reconstruction takes.
#[allow(clippy::too_many_arguments)]
pub fn params(
    depth: u8,
    memory_bytes: Option<u64>,
    point_weight: Option<f64>,
    samples_per_node: Option<f64>,
    normals_k: Option<usize>,
    viewpoint: Option<[f64; 3]>,
    normals: &str,
    confidence_name: &str,
    extract: Extract,
) -> PyResult<Params> {
    let mut params = Params {
        depth,
        memory: memory_bytes,
        confidence: confidence(confidence_name)?,
        solver: solver(point_weight, samples_per_node),
        extract: extract.params(),
        ..Params::default()
    };
    params.normals.mode = normals_mode(normals)?;
    if let Some(k) = normals_k {
        params.normals.k = k;
    }
    if let Some(v) = viewpoint {
        params.normals.viewpoints = vec![DVec3::from_array(v)];
    }
    Ok(params)
}

/// Input paths from a path or a list of paths.
pub fn paths(inputs: &Bound<'_, PyAny>) -> PyResult<Vec<PathBuf>> {
    if let Ok(path) = inputs.extract::<PathBuf>() {
        return Ok(vec![path]);
    }
    inputs
        .extract::<Vec<PathBuf>>()
        .map_err(|_| value_error("inputs must be a path or a list of paths"))
}
