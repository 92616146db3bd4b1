//! Meshes: the halfedge structure built from an indexed `PolyMesh`, with typed ids, and the
//! checks a reconstruction is judged by (manifold, oriented, Euler characteristic, genus,
//! watertight), normals, area and volume.
//!
//! The indexed mesh type itself lives in `core` (`PolyMesh`); this module owns connectivity
//! and the measures computed from it. It re-exports only; the work is in:
//! - `ids`: `VertexId`, `HalfedgeId`, `EdgeId`, `FaceId` (`twin(h) = h ^ 1`);
//! - `halfedge`: [`HalfedgeMesh`], navigation, iterators, `flip_edge`, `split_edge`,
//!   `split_face`, `validate`, `to_poly`;
//! - `builder`: non-manifold detection and splitting ([`NonManifold`], [`BuildReport`]);
//! - `checks`: [`check`] and [`MeshReport`], on any soup, without halfedges;
//! - `normals`, `measures`: face and vertex normals, area, volume;
//! - `intersect`: [`self_intersections`] with exact predicates;
//! - `split`: splitting pinched vertices so a triangle mesh becomes edge- and vertex-manifold
//!   ([`split_nonmanifold`], [`vertex_fans`]; the extraction and the fusion use it).

mod builder;
mod checks;
mod corners;
mod halfedge;
mod ids;
mod intersect;
mod measures;
mod normals;
pub mod split;

pub use builder::{BuildReport, NonManifold};
pub use checks::{
    check, ComponentReport, MeshReport, PinchedVertex, MAX_COMPONENT_DETAILS, MAX_PINCHED_DETAILS,
};
pub use halfedge::{Circulator, HalfedgeMesh};
pub use ids::{EdgeId, FaceId, HalfedgeId, VertexId};
pub use intersect::{self_intersections, IntersectionReport};
pub use measures::{mesh_area, mesh_volume, signed_volume, surface_area};
pub use normals::NormalWeighting;
pub use normals::{face_normal, face_normals, newell_vector, vertex_normals, vertex_normals_of};
pub use split::{split_nonmanifold, vertex_fans, VertexFans};
