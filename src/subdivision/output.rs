//! The indexed mesh every scheme's step returns, made here so that the schemes import it and
//! not the driver (`levels`), which imports them.

use glam::DVec3;

use crate::core::{FaceList, PointChunk, PointSchema, PolyMesh, ScalarType};

/// An indexed mesh from positions and faces, positions stored as `f64`.
pub(super) fn poly_mesh(positions: Vec<DVec3>, faces: FaceList) -> PolyMesh {
    PolyMesh {
        vertices: PointChunk {
            positions,
            ..PointChunk::default()
        },
        schema: PointSchema::positions(ScalarType::F64),
        faces,
    }
}
