//! The data types every stage shares: point chunks and their schema, polygon meshes, bounding
//! boxes and scalar types.
//!
//! This module owns plain data and the small operations on it (push, iterate, extend a box).
//! It does no I/O and knows nothing of file formats, octrees or solvers: readers fill these
//! types, algorithms consume them, writers drain them.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A scalar type as a file stores it. PLY's names (and their aliases) map onto these; other
/// formats use the subset they know.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ScalarType {
    /// Signed 8-bit integer.
    I8,
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 16-bit integer.
    I16,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 32-bit integer.
    U32,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl ScalarType {
    /// Size in bytes of one value.
    pub fn size(self) -> usize {
        match self {
            ScalarType::I8 | ScalarType::U8 => 1,
            ScalarType::I16 | ScalarType::U16 => 2,
            ScalarType::I32 | ScalarType::U32 | ScalarType::F32 => 4,
            ScalarType::F64 => 8,
        }
    }

    /// True for `F32` and `F64`.
    pub fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }

    /// The canonical PLY name (`char`, `uchar`, ..., `double`).
    pub fn ply_name(self) -> &'static str {
        match self {
            ScalarType::I8 => "char",
            ScalarType::U8 => "uchar",
            ScalarType::I16 => "short",
            ScalarType::U16 => "ushort",
            ScalarType::I32 => "int",
            ScalarType::U32 => "uint",
            ScalarType::F32 => "float",
            ScalarType::F64 => "double",
        }
    }

    /// Parses a PLY type name or its alias (`int8`, `uint8`, ..., `float64`).
    pub fn from_ply_name(name: &str) -> Option<ScalarType> {
        Some(match name {
            "char" | "int8" => ScalarType::I8,
            "uchar" | "uint8" => ScalarType::U8,
            "short" | "int16" => ScalarType::I16,
            "ushort" | "uint16" => ScalarType::U16,
            "int" | "int32" => ScalarType::I32,
            "uint" | "uint32" => ScalarType::U32,
            "float" | "float32" => ScalarType::F32,
            "double" | "float64" => ScalarType::F64,
            _ => return None,
        })
    }
}

/// What a point (or mesh vertex) stream carries besides positions.
///
/// The schema remembers the scalar type the file used for positions and normals, so that a
/// writer can store them back the same way and a binary round trip is exact. In memory,
/// positions and normals are always `f64`: every `f32` converts to `f64` and back exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointSchema {
    /// How the source stored positions (`F32` or `F64`); writers keep it.
    pub position_type: ScalarType,
    /// `Some(type)` when the stream has normals, with the stored type.
    pub normal_type: Option<ScalarType>,
    /// True when the stream has 8-bit RGB colours.
    pub has_colors: bool,
    /// Names and stored types of any further scalar properties, in file order.
    pub extras: Vec<(String, ScalarType)>,
}

impl Default for PointSchema {
    fn default() -> Self {
        PointSchema {
            position_type: ScalarType::F32,
            normal_type: None,
            has_colors: false,
            extras: Vec::new(),
        }
    }
}

impl PointSchema {
    /// A schema with positions only, of the given type.
    pub fn positions(position_type: ScalarType) -> Self {
        PointSchema {
            position_type,
            ..PointSchema::default()
        }
    }

    /// True when normals are present.
    pub fn has_normals(&self) -> bool {
        self.normal_type.is_some()
    }
}

/// A batch of points in structure-of-arrays form. Optional columns are empty when the schema
/// does not have them; when present they have exactly `len()` entries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointChunk {
    /// Positions, one per point.
    pub positions: Vec<DVec3>,
    /// Normals, one per point (empty when the schema has none).
    pub normals: Vec<DVec3>,
    /// RGB colours, one per point (empty when the schema has none).
    pub colors: Vec<[u8; 3]>,
    /// One column per `PointSchema::extras` entry, in the same order.
    pub extras: Vec<Vec<f64>>,
}

impl PointChunk {
    /// An empty chunk whose extra columns match `schema`.
    pub fn for_schema(schema: &PointSchema) -> Self {
        PointChunk {
            extras: vec![Vec::new(); schema.extras.len()],
            ..PointChunk::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when the chunk holds no point.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Empties every column, keeping capacity (and the number of extra columns).
    pub fn clear(&mut self) {
        self.positions.clear();
        self.normals.clear();
        self.colors.clear();
        for column in &mut self.extras {
            column.clear();
        }
    }

    /// Appends all points of `other` (same schema).
    pub fn extend_from(&mut self, other: &PointChunk) {
        self.positions.extend_from_slice(&other.positions);
        self.normals.extend_from_slice(&other.normals);
        self.colors.extend_from_slice(&other.colors);
        if self.extras.len() < other.extras.len() {
            self.extras.resize(other.extras.len(), Vec::new());
        }
        for (mine, theirs) in self.extras.iter_mut().zip(&other.extras) {
            mine.extend_from_slice(theirs);
        }
    }
}

/// Polygon faces as one flat index array plus offsets: face `f` is
/// `indices[offsets[f]..offsets[f + 1]]`. Vertex indices are 0-based.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaceList {
    offsets: Vec<u64>,
    indices: Vec<u32>,
}

impl Default for FaceList {
    fn default() -> Self {
        FaceList {
            offsets: vec![0],
            indices: Vec::new(),
        }
    }
}

impl FaceList {
    /// An empty list.
    pub fn new() -> Self {
        FaceList::default()
    }

    /// Triangles from index triples.
    pub fn from_triangles(triangles: &[[u32; 3]]) -> Self {
        let mut faces = FaceList::new();
        for t in triangles {
            faces.push(t);
        }
        faces
    }

    /// Appends one face.
    pub fn push(&mut self, face: &[u32]) {
        self.indices.extend_from_slice(face);
        self.offsets.push(self.indices.len() as u64);
    }

    /// Number of faces.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// True when there is no face.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Total number of corner indices over all faces.
    pub fn corner_count(&self) -> usize {
        self.indices.len()
    }

    /// Face `f`'s vertex indices.
    pub fn face(&self, f: usize) -> &[u32] {
        &self.indices[self.offsets[f] as usize..self.offsets[f + 1] as usize]
    }

    /// Iterates over faces in order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &[u32]> + '_ {
        self.offsets
            .windows(2)
            .map(move |w| &self.indices[w[0] as usize..w[1] as usize])
    }

    /// True when every face has three corners.
    pub fn is_triangles(&self) -> bool {
        self.iter().all(|f| f.len() == 3)
    }

    /// Empties the list, keeping capacity.
    pub fn clear(&mut self) {
        self.offsets.truncate(1);
        self.indices.clear();
    }

    /// Appends every face of `other`, adding `index_offset` to its indices.
    pub fn extend_from(&mut self, other: &FaceList, index_offset: u32) {
        for face in other.iter() {
            self.indices.extend(face.iter().map(|&i| i + index_offset));
            self.offsets.push(self.indices.len() as u64);
        }
    }

    /// The largest vertex index used, if any.
    pub fn max_index(&self) -> Option<u32> {
        self.indices.iter().copied().max()
    }
}

/// An indexed polygon mesh held in memory, with optional per-vertex normals and colours.
///
/// This is the exchange type for meshes small enough to hold (tests, the toolkit, one
/// extraction chunk). Large meshes flow through `io::MeshSink` instead.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolyMesh {
    /// Vertex positions, normals, colours and extras (a `PointChunk` of vertices).
    pub vertices: PointChunk,
    /// The vertex schema (stored types, extras' names).
    pub schema: PointSchema,
    /// The polygons, by vertex index.
    pub faces: FaceList,
}

impl PolyMesh {
    /// A mesh from positions and triangles, positions stored as `f64`.
    pub fn from_triangles(positions: Vec<DVec3>, triangles: &[[u32; 3]]) -> Self {
        PolyMesh {
            vertices: PointChunk {
                positions,
                ..PointChunk::default()
            },
            schema: PointSchema::positions(ScalarType::F64),
            faces: FaceList::from_triangles(triangles),
        }
    }

    /// Vertex positions.
    pub fn positions(&self) -> &[DVec3] {
        &self.vertices.positions
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    /// Number of faces.
    pub fn face_count(&self) -> usize {
        self.faces.len()
    }

    /// The faces as triangles, or `None` when some face is not a triangle.
    pub fn triangles(&self) -> Option<Vec<[u32; 3]>> {
        self.faces
            .iter()
            .map(|f| <[u32; 3]>::try_from(f).ok())
            .collect()
    }

    /// Bounding box of the vertices.
    pub fn bounds(&self) -> Aabb {
        Aabb::from_points(self.positions())
    }
}

/// An axis-aligned box; `Aabb::EMPTY` contains nothing and grows with `include`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// The lower corner.
    pub min: DVec3,
    /// The upper corner.
    pub max: DVec3,
}

impl Aabb {
    /// The empty box (min = +inf, max = -inf).
    pub const EMPTY: Aabb = Aabb {
        min: DVec3::splat(f64::INFINITY),
        max: DVec3::splat(f64::NEG_INFINITY),
    };

    /// The smallest box holding all `points`.
    pub fn from_points(points: &[DVec3]) -> Aabb {
        let mut b = Aabb::EMPTY;
        for &p in points {
            b.include(p);
        }
        b
    }

    /// Grows the box to hold `p`.
    pub fn include(&mut self, p: DVec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    /// Grows the box to hold `other`.
    pub fn union(&mut self, other: &Aabb) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// True when the box holds no point.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }

    /// Edge lengths (zero for an empty box).
    pub fn size(&self) -> DVec3 {
        if self.is_empty() {
            DVec3::ZERO
        } else {
            self.max - self.min
        }
    }

    /// Length of the diagonal.
    pub fn diagonal(&self) -> f64 {
        self.size().length()
    }

    /// Centre of the box.
    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn face_list_keeps_polygons_in_order() {
        let mut faces = FaceList::new();
        faces.push(&[0, 1, 2]);
        faces.push(&[2, 3, 4, 5]);
        assert_eq!(faces.len(), 2);
        assert_eq!(faces.face(1), &[2, 3, 4, 5]);
        assert_eq!(faces.iter().map(<[u32]>::len).collect::<Vec<_>>(), [3, 4]);
        assert!(!faces.is_triangles());
        assert_eq!(faces.max_index(), Some(5));
    }

    #[test]
    fn ply_type_aliases_parse_to_the_same_type() {
        for (a, b) in [
            ("char", "int8"),
            ("uchar", "uint8"),
            ("short", "int16"),
            ("ushort", "uint16"),
            ("int", "int32"),
            ("uint", "uint32"),
            ("float", "float32"),
            ("double", "float64"),
        ] {
            let t = ScalarType::from_ply_name(a).expect("canonical name");
            assert_eq!(Some(t), ScalarType::from_ply_name(b));
            assert_eq!(t.ply_name(), a);
        }
        assert_eq!(ScalarType::from_ply_name("int64"), None);
    }

    #[test]
    fn empty_box_grows_to_hold_points() {
        let mut b = Aabb::EMPTY;
        assert!(b.is_empty());
        b.include(DVec3::new(1.0, 2.0, 3.0));
        b.include(DVec3::new(-1.0, 0.0, 5.0));
        assert_eq!(b.min, DVec3::new(-1.0, 0.0, 3.0));
        assert_eq!(b.size(), DVec3::new(2.0, 2.0, 2.0));
    }
}
