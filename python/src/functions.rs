//! The module's functions: `reconstruct`, `read`, `write`, `check`, `iso`, `fuse` and
//! `normals`. Each converts its arguments with the GIL held, then runs the library with the
//! GIL released.

use std::path::PathBuf;

use glam::DVec3;
use numpy::{AllowTypeChange, PyArrayLike3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use octosurf::core::{PolyMesh, ScalarType};
use octosurf::grid::{closed_isosurface, marching_cubes, Inside, IsoParams, Volume, VoxelGeometry};
use octosurf::io::{self, WriteOptions};
use octosurf::normals::{NormalParams, Orientation};
use octosurf::pipeline::params::{DEFAULT_DEPTH, DEFAULT_NORMALS_K};
use octosurf::pipeline::StageStats;
use octosurf::progress;
use octosurf::tsdf::{self, FuseOptions, FusionParams, DEFAULT_VOXEL};

use crate::arrays::{self, Indices, Reals};
use crate::errors::{value_error, OrRaise};
use crate::observer::Callback;
use crate::options::{self, Extract};
use crate::values::to_python;

// The signatures spell the library's default depth, so that Python's help shows it.
const _: () = assert!(DEFAULT_DEPTH == 10);

/// A watertight mesh of the surface sampled by `points`, an (N, 3) array, by screened
/// Poisson over an adaptive octree of finest depth `depth` and dual marching cubes: the
/// pipeline of `octosurf reconstruct`, in a temporary job. `normals` (N, 3) are estimated
/// (k = `normals_k` neighbours, oriented towards `viewpoint` or by a spanning tree) when not
/// given. `memory` is a budget in bytes or text ("4G"; default 512M, less on a small machine),
/// which also bounds the process's resident set while the call works (see `resident_bound`);
/// `point_weight` and `samples_per_node` are the solver's; `trim`, `min_island` and
/// `min_component` as for the command line; `progress` an optional callable given each
/// progress event as a dict; `stats` a path where the stages' measurements are written as
/// JSON (`{"stages": [...]}`: each stage's wall and CPU seconds, peak memory, bytes read
/// and written, counts, as the command line's `reconstruct --stats` records them). Returns
/// (vertices (V, 3) float64, faces (F, 3) int64).
#[pyfunction]
#[pyo3(signature = (points, normals=None, depth=10, *, colors=None, memory=None,
    point_weight=None, samples_per_node=None, normals_k=None, viewpoint=None, trim=None,
    min_island=None, min_component=None, progress=None, stats=None))]
#[allow(clippy::too_many_arguments)]
pub fn reconstruct<'py>(
    py: Python<'py>,
    points: Reals<'py>,
    normals: Option<Reals<'py>>,
    depth: u8,
    colors: Option<Bound<'py, PyAny>>,
    memory: Option<Bound<'py, PyAny>>,
    point_weight: Option<f64>,
    samples_per_node: Option<f64>,
    normals_k: Option<usize>,
    viewpoint: Option<[f64; 3]>,
    trim: Option<f64>,
    min_island: Option<f64>,
    min_component: Option<f64>,
    progress: Option<Py<PyAny>>,
    stats: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let colors = colors.map(|c| arrays::colors(&c, "colors")).transpose()?;
    let cloud = arrays::point_set(&points, normals.as_ref(), colors)?;
    let extract = Extract {
        vertex_normals: false,
        density: false,
        colors: false,
        trim,
        min_island,
        min_component,
        double: false,
    };
    let params = options::params(
        depth,
        options::memory(memory.as_ref())?,
        point_weight,
        samples_per_node,
        normals_k,
        viewpoint,
        "auto",
        "auto",
        extract,
    )?;
    let observer = Callback::new(progress);
    let listener = observer.clone();
    let report = py.detach(move || {
        let _observed = progress::observe(listener.map(|o| o as _));
        let report = octosurf::pipeline::reconstruct_report(cloud, &params)?;
        if let Some(path) = &stats {
            write_stats(path, &report.stages)?;
        }
        Ok::<_, octosurf::Error>(report)
    });
    if let Some(observer) = observer {
        observer.raise()?;
    }
    let mesh = report
        .or_raise()?
        .mesh
        .ok_or_else(|| value_error("the run made no mesh"))?;
    arrays::mesh_tuple(py, mesh)
}

/// Writes `{"stages": [...]}` to `path` (replaced only once complete).
fn write_stats(path: &std::path::Path, stages: &[StageStats]) -> octosurf::Result<()> {
    let text = serde_json::to_vec_pretty(&serde_json::json!({ "stages": stages }))
        .map_err(|e| octosurf::Error::format(path, format!("cannot encode stats: {e}")))?;
    let mut file = io::AtomicFile::create(path)?;
    file.write_all(&text)?;
    file.commit()
}

/// The bound in bytes that the library keeps this process's resident set within now, or
/// None: while a call with a `memory` budget works (`reconstruct`, `fuse`, a `Job`'s
/// stages: every call has one, 512M by default), that budget, as the command
/// line's `--memory`; none between calls.
#[pyfunction]
pub fn resident_bound() -> Option<u64> {
    octosurf::resident::current_bound()
}

/// Reads a point cloud or mesh in any supported format (.ply .off .obj .xyz .pcd .las .laz)
/// into a dict: "vertices" (N, 3) float64, and when the file has some "faces" ((F, k) int64,
/// or a list of arrays for mixed polygons), "normals" (N, 3), "colors" (N, 3) uint8 and
/// "properties" (name -> 1-D float64 array).
#[pyfunction]
pub fn read<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let mesh = py.detach(|| io::read_mesh(&path)).or_raise()?;
    arrays::mesh_dict(py, &mesh, mesh.face_count() > 0)
}

/// Writes a cloud or mesh, format by extension; float32 positions and normals are stored as
/// float32, others as float64. `colors` are uint8 (floats are taken as [0, 1]);
/// `properties` a dict of name -> 1-D array (stored as float64). The file appears only when
/// complete.
#[pyfunction]
#[pyo3(signature = (path, vertices, faces=None, *, normals=None, colors=None,
    properties=None, ascii=false))]
#[allow(clippy::too_many_arguments)]
pub fn write<'py>(
    py: Python<'py>,
    path: PathBuf,
    vertices: Bound<'py, PyAny>,
    faces: Option<Indices<'py>>,
    normals: Option<Bound<'py, PyAny>>,
    colors: Option<Bound<'py, PyAny>>,
    properties: Option<Bound<'py, PyDict>>,
    ascii: bool,
) -> PyResult<()> {
    let position_type = arrays::real_type(&vertices);
    let normal_type = normals.as_ref().map(arrays::real_type);
    let vertex_array: Reals<'py> = vertices.extract()?;
    let normal_array: Option<Reals<'py>> = normals.as_ref().map(|n| n.extract()).transpose()?;
    let colors = colors.map(|c| arrays::colors(&c, "colors")).transpose()?;
    let has_colors = colors.is_some();
    let mut cloud = arrays::point_set(&vertex_array, normal_array.as_ref(), colors)?;
    let mut extras = Vec::new();
    for (name, column) in properties.iter().flat_map(|p| p.iter()) {
        let name: String = name.extract()?;
        let values: Vec<f64> = column.extract().map_err(|_| {
            value_error(format!("property {name:?} must be a 1-D array of numbers"))
        })?;
        if values.len() != cloud.len() {
            return Err(value_error(format!(
                "property {name:?} has {} values, vertices has {}",
                values.len(),
                cloud.len()
            )));
        }
        extras.push((name, ScalarType::F64));
        cloud.extras.push(values);
    }
    let faces = match &faces {
        Some(f) => arrays::faces(f, cloud.len())?,
        None => Default::default(),
    };
    let mesh = PolyMesh {
        vertices: cloud,
        schema: arrays::schema_of(position_type, normal_type, has_colors, extras),
        faces,
    };
    py.detach(|| io::write_mesh(&path, &mesh, &WriteOptions { ascii }))
        .or_raise()
}

/// The checks of `octosurf check` as a dict (vertices, faces, edges, boundary_edges,
/// nonmanifold_edges, nonmanifold_vertices, components, euler, genus, watertight, oriented,
/// area, volume, component_details, ...): `mesh` is a path, or the (V, 3) vertices with
/// `faces` (F, k).
#[pyfunction]
#[pyo3(signature = (mesh, faces=None))]
pub fn check<'py>(
    py: Python<'py>,
    mesh: Bound<'py, PyAny>,
    faces: Option<Indices<'py>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mesh = match (mesh.extract::<PathBuf>(), faces) {
        (Ok(path), None) => py.detach(|| io::read_mesh(&path)).or_raise()?,
        (Ok(_), Some(_)) => return Err(value_error("check takes a path, or vertices and faces")),
        (Err(_), faces) => {
            let vertices: Reals<'py> = mesh.extract()?;
            let positions = arrays::vectors(&vertices, "vertices")?;
            let faces = match &faces {
                Some(f) => arrays::faces(f, positions.len())?,
                None => return Err(value_error("check of vertices needs their faces")),
            };
            PolyMesh {
                vertices: octosurf::core::PointChunk {
                    positions,
                    ..Default::default()
                },
                schema: Default::default(),
                faces,
            }
        }
    };
    let report = py.detach(|| octosurf::mesh::check(&mesh));
    to_python(py, &report)
}

/// The isosurface of a volume at `level` by marching cubes, as (vertices, faces): `volume`
/// is a path (.nii, .nii.gz, .mhd, .mha, .nrrd, .nhdr, in the file's world frame) or a 3-D
/// array indexed [x, y, z] with its voxel `spacing` and `origin`. `inside` says which side
/// of the level is the object ("above": values at or above, as CT and MRI; "below": signed
/// distances); with `pad` the volume is closed by an outside layer, so the surface is.
#[pyfunction]
#[pyo3(signature = (volume, level, *, spacing=[1.0, 1.0, 1.0], origin=[0.0, 0.0, 0.0],
    inside="above", pad=true))]
pub fn iso<'py>(
    py: Python<'py>,
    volume: Bound<'py, PyAny>,
    level: f64,
    spacing: [f64; 3],
    origin: [f64; 3],
    inside: &str,
    pad: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let inside = match inside {
        "above" => Inside::Above,
        "below" => Inside::Below,
        other => {
            return Err(value_error(format!(
                "inside {other:?}: expected \"above\" or \"below\""
            )))
        }
    };
    let volume = match volume.extract::<PathBuf>() {
        Ok(path) => py
            .detach(|| octosurf::volume_io::read_volume(&path))
            .or_raise()?,
        Err(_) => {
            let samples: PyArrayLike3<'py, f32, AllowTypeChange> = volume.extract()?;
            let view = samples.as_array();
            let (nx, ny, nz) = view.dim();
            // The library's samples run x fastest: the array's transpose in C order.
            let values: Vec<f32> = view.t().iter().copied().collect();
            let geometry =
                VoxelGeometry::aligned(DVec3::from_array(origin), DVec3::from_array(spacing));
            Volume::new([nx, ny, nz], values, geometry).or_raise()?
        }
    };
    let params = IsoParams::new(level, inside);
    let mesh = py.detach(|| {
        if pad {
            closed_isosurface(&volume, &params)
        } else {
            marching_cubes(&volume, &params)
        }
    });
    arrays::mesh_tuple(py, mesh)
}

/// Fuses a folder of depth frames with poses (7-Scenes or TUM RGB-D layout) into a sparse
/// truncated signed distance field of `voxel` metres and returns its surface as (vertices,
/// faces), as `octosurf fuse`. With `job` (a folder) the fusion is resumable there.
#[pyfunction]
#[pyo3(signature = (frames, *, voxel=DEFAULT_VOXEL, truncation=None, depth_scale=None, max_depth=None,
    max_weight=None, max_frames=None, job=None, memory=None, color=true))]
#[allow(clippy::too_many_arguments)]
pub fn fuse<'py>(
    py: Python<'py>,
    frames: PathBuf,
    voxel: f64,
    truncation: Option<f64>,
    depth_scale: Option<f64>,
    max_depth: Option<f64>,
    max_weight: Option<f32>,
    max_frames: Option<usize>,
    job: Option<PathBuf>,
    memory: Option<Bound<'py, PyAny>>,
    color: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let defaults = FuseOptions::with_voxel(voxel);
    let fusion = FusionParams {
        truncation: truncation.unwrap_or(defaults.params.truncation),
        max_depth: max_depth.unwrap_or(defaults.params.max_depth),
        max_weight: max_weight.unwrap_or(defaults.params.max_weight),
        ..defaults.params
    };
    if !(fusion.voxel > 0.0 && fusion.truncation > 0.0) {
        return Err(value_error("voxel and truncation must be positive"));
    }
    let options = FuseOptions {
        params: fusion,
        depth_scale,
        memory: options::memory(memory.as_ref())?.unwrap_or(defaults.memory),
        job,
        max_frames,
        color,
        ..defaults
    };
    let mesh = py
        .detach(|| tsdf::fuse(&frames, &options).map(|fused| fused.mesh))
        .or_raise()?;
    arrays::mesh_tuple(py, mesh)
}

/// Unit normals (N, 3) of `points` (N, 3) by plane fits to the `k` nearest neighbours
/// (within `radius` when given), turned to face `viewpoint` (a sensor position) or
/// `direction`, else oriented by propagation over a minimum spanning tree (`orient=False`:
/// left unoriented).
#[pyfunction]
#[pyo3(signature = (points, *, k=DEFAULT_NORMALS_K, radius=None, viewpoint=None,
    direction=None, orient=true))]
pub fn normals<'py>(
    py: Python<'py>,
    points: Reals<'py>,
    k: usize,
    radius: Option<f64>,
    viewpoint: Option<[f64; 3]>,
    direction: Option<[f64; 3]>,
    orient: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let positions = arrays::vectors(&points, "points")?;
    let orientation = match (viewpoint, direction) {
        (Some(_), Some(_)) => return Err(value_error("give a viewpoint or a direction, not both")),
        (Some(v), None) => Orientation::Viewpoint(DVec3::from_array(v)),
        (None, Some(d)) => Orientation::Direction(DVec3::from_array(d)),
        (None, None) if orient => Orientation::Mst,
        (None, None) => Orientation::None,
    };
    let params = NormalParams { k, radius };
    let estimate = py
        .detach(|| {
            params.validate()?;
            octosurf::normals::estimate_oriented(&positions, &params, &orientation)
        })
        .or_raise()?;
    Ok(arrays::vectors_array(py, &estimate.normals))
}
