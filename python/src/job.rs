//! `octosurf.Job`: a resumable job directory for clouds larger than RAM, stage by stage
//! (`normals`, `ingest`, `solve`, `extract`) or in one call (`reconstruct`), with `status()`.
//! Each method runs `octosurf::Job`'s with the GIL released; a stage interrupted (killed,
//! out of disk) goes on from where it stopped when called again.

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use octosurf::ingest::Outcome;
use octosurf::io::WriteOptions;
use octosurf::pipeline::params::{DEFAULT_DEPTH, DEFAULT_NORMALS_K};
use octosurf::pipeline::{self, NormalsOptions, RunInput, RunOutput};

use crate::arrays;
use crate::errors::OrRaise;
use crate::observer::Callback;
use crate::options::{self, Extract};
use crate::values::{json_to_python, to_python};

// The signatures spell the library's default depth, so that Python's help shows it.
const _: () = assert!(DEFAULT_DEPTH == 10);

/// A job directory: created when missing, continued when it holds an earlier run's work.
///
/// `Job(path, *, memory=None, progress=None)`: `memory` is the budget of every stage in
/// bytes or text ("4G"; default 512M, less on a small machine), which also bounds the
/// process's resident set while a stage runs (as the command line's `--memory`); `progress` an
/// optional callable given each progress event as a dict.
#[pyclass(module = "octosurf", frozen)]
pub struct Job {
    job: octosurf::Job,
    observer: Option<Arc<Callback>>,
}

impl Job {
    /// Runs `work` on the job with the GIL released, then raises the callback's exception
    /// if it had one, else the library's error.
    fn run<T: Send>(
        &self,
        py: Python<'_>,
        work: impl FnOnce(&octosurf::Job) -> octosurf::Result<T> + Send,
    ) -> PyResult<T> {
        let outcome = py.detach(|| work(&self.job));
        if let Some(observer) = &self.observer {
            observer.raise()?;
        }
        outcome.or_raise()
    }
}

#[pymethods]
impl Job {
    #[new]
    #[pyo3(signature = (path, *, memory=None, progress=None))]
    fn new(
        path: PathBuf,
        memory: Option<Bound<'_, PyAny>>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Job> {
        let mut job = octosurf::Job::create(&path).or_raise()?;
        if let Some(bytes) = options::memory(memory.as_ref())? {
            job = job.with_memory(bytes);
        }
        let observer = Callback::new(progress);
        if let Some(observer) = &observer {
            job = job.with_observer(observer.clone());
        }
        Ok(Job { job, observer })
    }

    /// The job's folder.
    #[getter]
    fn path(&self) -> PathBuf {
        self.job.path().to_path_buf()
    }

    /// Every stage's progress, as `octosurf info DIR` shows it: a dict with `stages` (each
    /// with `stage`, `state` and its units done and in all) and `current`, the stage a rerun
    /// would continue, with `summary`, the same in words.
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let status = py.detach(|| self.job.status());
        let value = to_python(py, &status)?;
        let dict = value.cast::<PyDict>()?;
        dict.set_item("current", status.current().map(|s| s.stage.name()))?;
        dict.set_item("summary", status.summary())?;
        Ok(value)
    }

    /// Gives the inputs without normals (or all, as `mode` says: auto, estimate, keep,
    /// reorient) companions with estimated normals in the job; returns the paths to ingest.
    #[pyo3(signature = (inputs, *, k=DEFAULT_NORMALS_K, mode="auto", viewpoint=None,
        confidence="auto", force=false))]
    #[allow(clippy::too_many_arguments)]
    fn normals(
        &self,
        py: Python<'_>,
        inputs: Bound<'_, PyAny>,
        k: usize,
        mode: &str,
        viewpoint: Option<[f64; 3]>,
        confidence: &str,
        force: bool,
    ) -> PyResult<Vec<PathBuf>> {
        let inputs = options::paths(&inputs)?;
        let normals = NormalsOptions {
            mode: options::normals_mode(mode)?,
            k,
            viewpoints: viewpoint.map(glam::DVec3::from_array).into_iter().collect(),
        };
        let confidence = options::confidence(confidence)?;
        let report = self.run(py, |job| job.normals(&inputs, &normals, &confidence, force))?;
        Ok(report.paths)
    }

    /// Streams point files (any format, with normals) into the job's octree of finest depth
    /// `depth`; returns the ingest's report as a dict, or None when the job was already
    /// ingested with these inputs and options.
    #[pyo3(signature = (inputs, depth=10, *, confidence="auto"))]
    fn ingest<'py>(
        &self,
        py: Python<'py>,
        inputs: Bound<'py, PyAny>,
        depth: u8,
        confidence: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let inputs = options::paths(&inputs)?;
        let confidence = options::confidence(confidence)?;
        match self.run(py, |job| job.ingest(&inputs, depth, &confidence))? {
            Outcome::Built(report) => to_python(py, &*report),
            Outcome::AlreadyDone => Ok(py.None().into_bound(py)),
        }
    }

    /// Solves the screened Poisson equation over the ingested octree, level by level
    /// (resuming saved levels); returns the report as a dict (`levels`, `iso_value`, ...).
    #[pyo3(signature = (*, point_weight=None, samples_per_node=None))]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        point_weight: Option<f64>,
        samples_per_node: Option<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let params = options::solver(point_weight, samples_per_node);
        let report = self.run(py, |job| job.solve(&params))?;
        let value = serde_json::json!({
            "levels": report.levels,
            "levels_resumed": report.levels_resumed,
            "iso_value": report.iso_value,
            "wall_seconds": report.wall_seconds,
            "cpu_seconds": report.cpu_seconds,
            "peak_anonymous_bytes": report.peak_anonymous_bytes,
        });
        json_to_python(py, &value)
    }

    /// Extracts the solved surface: into the file `output` (format by extension, written
    /// chunk by chunk, coordinates as floats, as doubles with `double=True`; returns the
    /// report as a dict), or with `output=None` into memory as (vertices, faces), float64.
    #[pyo3(signature = (output=None, *, vertex_normals=false, density=false, colors=false,
        trim=None, min_island=None, min_component=None, ascii=false, double=false))]
    #[allow(clippy::too_many_arguments)]
    fn extract<'py>(
        &self,
        py: Python<'py>,
        output: Option<PathBuf>,
        vertex_normals: bool,
        density: bool,
        colors: bool,
        trim: Option<f64>,
        min_island: Option<f64>,
        min_component: Option<f64>,
        ascii: bool,
        double: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let params = Extract {
            vertex_normals,
            density,
            colors,
            trim,
            min_island,
            min_component,
            double,
        }
        .params();
        let Some(output) = output else {
            let (mesh, _report) = self.run(py, |job| job.extract_mesh(&params))?;
            return arrays::mesh_tuple(py, mesh);
        };
        let write = WriteOptions { ascii };
        let report = self.run(py, |job| job.extract_to(&params, &output, &write))?;
        let value = serde_json::json!({
            "vertices": report.vertices,
            "triangles": report.triangles,
            "split_vertices": report.split_vertices,
            "peak_anonymous_bytes": report.peak_anonymous_bytes,
        });
        json_to_python(py, &value)
    }

    /// The whole pipeline (normals, ingest, solve, extract) from point files into the mesh
    /// file `output`, as `octosurf reconstruct --job` (coordinates as floats, as doubles with
    /// `double=True`); returns each stage's measurements (the `stages` of the job's
    /// stats.json).
    #[pyo3(signature = (inputs, output, depth=10, *, point_weight=None,
        samples_per_node=None, normals_k=None, viewpoint=None, normals="auto",
        confidence="auto", vertex_normals=false, density=false, colors=false, trim=None,
        min_island=None, min_component=None, ascii=false, double=false))]
    #[allow(clippy::too_many_arguments)]
    fn reconstruct<'py>(
        &self,
        py: Python<'py>,
        inputs: Bound<'py, PyAny>,
        output: PathBuf,
        depth: u8,
        point_weight: Option<f64>,
        samples_per_node: Option<f64>,
        normals_k: Option<usize>,
        viewpoint: Option<[f64; 3]>,
        normals: &str,
        confidence: &str,
        vertex_normals: bool,
        density: bool,
        colors: bool,
        trim: Option<f64>,
        min_island: Option<f64>,
        min_component: Option<f64>,
        ascii: bool,
        double: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let input = RunInput::Files(options::paths(&inputs)?);
        let extract = Extract {
            vertex_normals,
            density,
            colors,
            trim,
            min_island,
            min_component,
            double,
        };
        let params = options::params(
            depth,
            Some(self.job.memory()),
            point_weight,
            samples_per_node,
            normals_k,
            viewpoint,
            normals,
            confidence,
            extract,
        )?;
        let write = WriteOptions { ascii };
        let report = self.run(py, |job| {
            pipeline::run(job, &input, &params, RunOutput::File(&output, write))
        })?;
        to_python(py, &report.stages)
    }

    fn __repr__(&self) -> String {
        format!("octosurf.Job({:?})", self.job.path().display().to_string())
    }
}
