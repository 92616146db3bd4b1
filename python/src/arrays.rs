//! NumPy arrays to and from the library's point sets and meshes.
//!
//! Positions and normals are `(N, 3)` arrays of any real dtype (kept as `f64`; a `float32`
//! array is written back as `float32`, so a binary round trip is exact); colours `(N, 3)`
//! of `uint8` (an array of floats is taken as values in `[0, 1]`, as Open3D holds them);
//! faces `(F, k)` arrays of vertex indices (triangles `(F, 3)`), returned as `int64`, or a
//! list of 1-D arrays when a mesh mixes polygon sizes.

use glam::DVec3;
use numpy::ndarray::{Array1, Array2, ArrayView2};
use numpy::{AllowTypeChange, IntoPyArray, PyArrayLike2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use octosurf::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};

use crate::errors::value_error;

/// An `(N, 3)` array of reals, any dtype NumPy can turn into `float64`.
pub type Reals<'py> = PyArrayLike2<'py, f64, AllowTypeChange>;

/// An `(F, k)` array of indices.
pub type Indices<'py> = PyArrayLike2<'py, i64, AllowTypeChange>;

/// The view of `array` after checking it has three columns (`what` names it in the error).
fn three_columns<'a, T>(array: ArrayView2<'a, T>, what: &str) -> PyResult<ArrayView2<'a, T>> {
    if array.ncols() != 3 {
        return Err(value_error(format!(
            "{what} must be an (N, 3) array, not of shape {:?}",
            array.shape()
        )));
    }
    Ok(array)
}

/// The rows of an `(N, 3)` array as vectors.
pub fn vectors(array: &Reals<'_>, what: &str) -> PyResult<Vec<DVec3>> {
    let view = three_columns(array.as_array(), what)?;
    Ok(view
        .rows()
        .into_iter()
        .map(|r| DVec3::new(r[0], r[1], r[2]))
        .collect())
}

/// The stored type for a real array given by the caller: `float32` stays `F32`, anything
/// else is `F64`.
pub fn real_type(object: &Bound<'_, PyAny>) -> ScalarType {
    let is_f32 = object
        .getattr("dtype")
        .and_then(|d| d.getattr("name"))
        .and_then(|n| n.extract::<String>())
        .is_ok_and(|name| name == "float32");
    if is_f32 {
        ScalarType::F32
    } else {
        ScalarType::F64
    }
}

/// Colours from an `(N, 3)` array: integers as they are (0..=255), floats as `[0, 1]`.
pub fn colors(object: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[u8; 3]>> {
    let floats = object
        .getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract::<String>())
        .is_ok_and(|kind| kind == "f");
    let array: Reals<'_> = object.extract()?;
    let view = three_columns(array.as_array(), what)?;
    let scale = if floats { 255.0 } else { 1.0 };
    view.rows()
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let mut rgb = [0u8; 3];
            for (c, value) in rgb.iter_mut().zip(r.iter()) {
                let v = (value * scale).round();
                if !(0.0..=255.0).contains(&v) {
                    return Err(value_error(format!(
                        "{what}: row {i} has {value}, outside {}",
                        if floats { "[0, 1]" } else { "0..=255" }
                    )));
                }
                *c = v as u8;
            }
            Ok(rgb)
        })
        .collect()
}

/// Faces from an `(F, k)` array of vertex indices below `vertex_count`.
pub fn faces(array: &Indices<'_>, vertex_count: usize) -> PyResult<FaceList> {
    let view = array.as_array();
    if view.ncols() < 3 {
        return Err(value_error(format!(
            "faces must be an (F, k) array with k >= 3, not of shape {:?}",
            view.shape()
        )));
    }
    let mut list = FaceList::new();
    let mut face = Vec::with_capacity(view.ncols());
    for (f, row) in view.rows().into_iter().enumerate() {
        face.clear();
        for &index in row {
            if index < 0 || index as u64 >= vertex_count as u64 {
                return Err(value_error(format!(
                    "face {f} has vertex index {index}, not in 0..{vertex_count}"
                )));
            }
            face.push(index as u32);
        }
        list.push(&face);
    }
    Ok(list)
}

/// An `(N, 3)` `float64` array of `vectors`.
pub fn vectors_array<'py>(py: Python<'py>, vectors: &[DVec3]) -> Bound<'py, PyAny> {
    let flat: Vec<f64> = vectors.iter().flat_map(|v| v.to_array()).collect();
    Array2::from_shape_vec((vectors.len(), 3), flat)
        .expect("three values per vector")
        .into_pyarray(py)
        .into_any()
}

/// An `(N, 3)` `uint8` array of `colors`.
fn colors_array<'py>(py: Python<'py>, colors: &[[u8; 3]]) -> Bound<'py, PyAny> {
    let flat: Vec<u8> = colors.iter().flatten().copied().collect();
    Array2::from_shape_vec((colors.len(), 3), flat)
        .expect("three values per colour")
        .into_pyarray(py)
        .into_any()
}

/// Faces as an `(F, k)` `int64` array when they all have `k` corners (`(0, 3)` for none),
/// else a list of 1-D `int64` arrays.
pub fn faces_array<'py>(py: Python<'py>, faces: &FaceList) -> PyResult<Bound<'py, PyAny>> {
    let corners = faces.iter().next().map_or(3, <[u32]>::len);
    if faces.iter().all(|f| f.len() == corners) {
        let flat: Vec<i64> = faces.iter().flatten().map(|&i| i64::from(i)).collect();
        let array = Array2::from_shape_vec((faces.len(), corners), flat)
            .expect("the same number of corners per face");
        return Ok(array.into_pyarray(py).into_any());
    }
    let list = PyList::empty(py);
    for face in faces.iter() {
        let array = Array1::from_iter(face.iter().map(|&i| i64::from(i)));
        list.append(array.into_pyarray(py))?;
    }
    Ok(list.into_any())
}

/// A cloud from its columns (`normals` and `colors` optional, each with one row per point).
pub fn point_set(
    points: &Reals<'_>,
    normals: Option<&Reals<'_>>,
    colors: Option<Vec<[u8; 3]>>,
) -> PyResult<PointChunk> {
    let positions = vectors(points, "points")?;
    let normals = match normals {
        Some(n) => vectors(n, "normals")?,
        None => Vec::new(),
    };
    let colors = colors.unwrap_or_default();
    for (what, len) in [("normals", normals.len()), ("colors", colors.len())] {
        if len != 0 && len != positions.len() {
            return Err(value_error(format!(
                "{what} has {len} rows, points has {}",
                positions.len()
            )));
        }
    }
    Ok(PointChunk {
        positions,
        normals,
        colors,
        extras: Vec::new(),
    })
}

/// `(vertices, faces)` of a mesh, taken by value: each part of it is freed as soon as its
/// array is made, so that the mesh and its arrays are never all in memory at once.
pub fn mesh_tuple(py: Python<'_>, mesh: PolyMesh) -> PyResult<Bound<'_, PyAny>> {
    let PolyMesh {
        vertices, faces, ..
    } = mesh;
    let vertex_array = vectors_array(py, &vertices.positions);
    drop(vertices);
    let face_array = faces_array(py, &faces)?;
    drop(faces);
    Ok((vertex_array, face_array).into_pyobject(py)?.into_any())
}

/// A mesh or cloud as a dict: `vertices`, and when present `faces`, `normals`, `colors` and
/// `properties` (a dict of 1-D `float64` arrays by property name).
pub fn mesh_dict<'py>(
    py: Python<'py>,
    mesh: &PolyMesh,
    with_faces: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("vertices", vectors_array(py, mesh.positions()))?;
    if with_faces {
        dict.set_item("faces", faces_array(py, &mesh.faces)?)?;
    }
    if mesh.schema.has_normals() {
        dict.set_item("normals", vectors_array(py, &mesh.vertices.normals))?;
    }
    if mesh.schema.has_colors {
        dict.set_item("colors", colors_array(py, &mesh.vertices.colors))?;
    }
    if !mesh.schema.extras.is_empty() {
        let properties = PyDict::new(py);
        for ((name, _), column) in mesh.schema.extras.iter().zip(&mesh.vertices.extras) {
            properties.set_item(name, column.clone().into_pyarray(py))?;
        }
        dict.set_item("properties", properties)?;
    }
    Ok(dict)
}

/// The schema of a cloud or mesh made of the caller's columns.
pub fn schema_of(
    position_type: ScalarType,
    normal_type: Option<ScalarType>,
    has_colors: bool,
    extras: Vec<(String, ScalarType)>,
) -> PointSchema {
    PointSchema {
        position_type,
        normal_type,
        has_colors,
        extras,
    }
}
