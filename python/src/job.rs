//! `octosurf.Job`: a resumable job directory for clouds larger than RAM, stage by stage
//! (`normals`, `ingest`, `solve`, `extract`) or in one call (`reconstruct`), with `status()`.
//! Each method runs `octosurf::Job`'s with the GIL released; a stage interrupted (killed,
//! out of disk) goes on from where it stopped when called again. With `task=K, tasks=N`
//! `ingest`, `solve` and `extract` run one task of a cluster array job, as the command
//! line's `--task K --tasks N` (each process its own `Job` on the shared folder).

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use octosurf::ingest::{FileInputs, Outcome};
use octosurf::io::WriteOptions;
use octosurf::pipeline::params::{DEFAULT_DEPTH, DEFAULT_NORMALS_K};
use octosurf::pipeline::{self, NormalsOptions, RunInput, RunOutput};
use octosurf::poisson::DEFAULT_SLAB_HALO;

use crate::arrays;
use crate::errors::{value_error, OrRaise};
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
    ///
    /// With `task=K, tasks=N`: task K of N of the ingest array `phase` (`scan`, `spill`, the
    /// default, `merge` or `closure`, as `octosurf ingest --task K --tasks N` with
    /// `--scan-tasks`, none, `--merge-tasks` or `--closure-tasks`); a scan task first
    /// estimates the normals of its own inputs that have none. Returns the task's report
    /// (`done`, `reused`, `points_read`, `finished`); a last call without a task finishes the
    /// ingest, merging and closing what no task did.
    #[pyo3(signature = (inputs, depth=10, *, confidence="auto", task=None, tasks=None,
        phase="spill"))]
    #[allow(clippy::too_many_arguments)]
    fn ingest<'py>(
        &self,
        py: Python<'py>,
        inputs: Bound<'py, PyAny>,
        depth: u8,
        confidence: &str,
        task: Option<u64>,
        tasks: Option<u64>,
        phase: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let inputs = options::paths(&inputs)?;
        let confidence = options::confidence(confidence)?;
        let phase = options::ingest_phase(phase)?;
        if let Some((task, tasks)) = options::task_pair(task, tasks)? {
            let own = (phase == octosurf::ingest::IngestPhase::Scan).then_some((task, tasks));
            let report = self.run(py, |job| {
                let paths = job.normals_task(&inputs, &NormalsOptions::default(), own)?;
                job.ingest_task(
                    &FileInputs::new(paths),
                    depth,
                    &confidence,
                    phase,
                    (task, tasks),
                )
            })?;
            let value = serde_json::json!({
                "phase": phase.name(),
                "task": task,
                "tasks": tasks,
                "done": report.done,
                "reused": report.reused,
                "points_read": report.points_read,
                "finished": report.finished,
            });
            return json_to_python(py, &value);
        }
        match self.run(py, |job| job.ingest(&inputs, depth, &confidence))? {
            Outcome::Built(report) => to_python(py, &*report),
            Outcome::AlreadyDone => Ok(py.None().into_bound(py)),
        }
    }

    /// Solves the screened Poisson equation over the ingested octree, level by level
    /// (resuming saved levels); returns the report as a dict (`levels`, `iso_value`, ...).
    ///
    /// With `coarse_levels=True`: only the coarse levels the slab tasks share, once (the step
    /// before them, `octosurf solve --coarse-levels`). With `task=K, tasks=N`: slab task K of
    /// N with a halo of `halo` cells (default the command line's), writing only its own
    /// files; a last `solve()` assembles the slabs. Both return their report as a dict.
    #[pyo3(signature = (*, point_weight=None, samples_per_node=None, task=None, tasks=None,
        halo=None, coarse_levels=false))]
    #[allow(clippy::too_many_arguments)]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        point_weight: Option<f64>,
        samples_per_node: Option<f64>,
        task: Option<u64>,
        tasks: Option<u64>,
        halo: Option<u32>,
        coarse_levels: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let params = options::solver(point_weight, samples_per_node);
        let pair = options::task_pair(task, tasks)?;
        if coarse_levels {
            if pair.is_some() {
                return Err(value_error(
                    "coarse_levels is the step before the slab tasks, not one of them: give it \
                     without task and tasks"
                        .to_string(),
                ));
            }
            let report = self.run(py, |job| job.solve_coarse_levels(&params))?;
            let value = serde_json::json!({
                "made": report.made,
                "file": report.file,
                "seconds": report.seconds,
            });
            return json_to_python(py, &value);
        }
        if let Some((task, tasks)) = pair {
            let (Ok(task), Ok(tasks)) = (u32::try_from(task), u32::try_from(tasks)) else {
                return Err(value_error(format!(
                    "tasks {tasks}: a solve has at most {} slab tasks",
                    u32::MAX
                )));
            };
            let halo = halo.unwrap_or(DEFAULT_SLAB_HALO);
            let report = self.run(py, |job| job.solve_task(&params, task, tasks, halo))?;
            let value = serde_json::json!({
                "task": report.task,
                "tasks": report.tasks,
                "coarse_loaded": report.coarse_loaded,
                "owned_nodes": report.owned_nodes,
                "levels": report.levels,
                "setup_seconds": report.setup_seconds,
                "coarse_seconds": report.coarse_seconds,
                "seconds": report.seconds,
            });
            return json_to_python(py, &value);
        }
        if halo.is_some() {
            return Err(value_error(
                "halo is the slab tasks' (give task and tasks with it)".to_string(),
            ));
        }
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
    ///
    /// With `task=K, tasks=N` (and no output): task K of N of the extraction array `phase`:
    /// `contour` (the default: the chunks K mod N), `components` (the component files of
    /// `trim` / `min_component`, after every chunk is contoured) or `assembly` (the K-th of
    /// N ranges of chunks into a piece), as `octosurf extract --task K --tasks N` with none,
    /// `--component-tasks` or `--assembly-tasks`; every task of a job takes the same options,
    /// and a last call with `output` writes the mesh. Returns the task's report as a dict.
    #[pyo3(signature = (output=None, *, vertex_normals=false, density=false, colors=false,
        trim=None, min_island=None, min_component=None, ascii=false, double=false, task=None,
        tasks=None, phase="contour"))]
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
        task: Option<u64>,
        tasks: Option<u64>,
        phase: &str,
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
        if let Some((task, tasks)) = options::task_pair(task, tasks)? {
            if output.is_some() {
                return Err(value_error(
                    "an extraction task writes no mesh: give output to the last call, \
                     without task and tasks"
                        .to_string(),
                ));
            }
            let value = match phase {
                "contour" | "components" => {
                    let report = self.run(py, |job| match phase {
                        "contour" => job.extract_task(&params, task, tasks),
                        _ => job.component_task(&params, task, tasks),
                    })?;
                    serde_json::json!({
                        "contoured": report.contoured,
                        "reused": report.reused,
                        "damaged": report.damaged,
                    })
                }
                "assembly" => {
                    to_value(&self.run(py, |job| job.assembly_task(&params, task, tasks))?)?
                }
                other => {
                    return Err(value_error(format!(
                        "extraction phase {other:?}: expected contour, components or assembly"
                    )))
                }
            };
            let mut value = value;
            value["phase"] = phase.into();
            value["task"] = task.into();
            value["tasks"] = tasks.into();
            return json_to_python(py, &value);
        }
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

/// A report as JSON.
fn to_value<T: serde::Serialize>(report: &T) -> PyResult<serde_json::Value> {
    serde_json::to_value(report)
        .map_err(|e| crate::errors::Error::new_err(format!("cannot convert a report: {e}")))
}
