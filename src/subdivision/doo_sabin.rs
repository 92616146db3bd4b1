//! One step of Doo–Sabin subdivision, the dual scheme: every corner of every face becomes a
//! new vertex inside that face, and the new faces are one per old face (F-faces), one per
//! edge (quads, E-faces) and one per vertex (V-faces, as many corners as the vertex has faces).
//!
//! The corner `i` of a face with corners `v_0 … v_{k−1}` moves to `Σ_j α_{i−j} v_j` with Doo
//! and Sabin's weights `α_0 = (k + 5) / 4k`, `α_m = (3 + 2 cos(2πm/k)) / 4k`.
//!
//! Boundary rule: the boundary polygon is cut like a quadratic B-spline (Chaikin): each
//! boundary edge `a b` gets the points `3/4 a + 1/4 b` and `1/4 a + 3/4 b`; its E-face joins
//! them to the face's two new corners, and a boundary vertex's V-face is closed through the
//! two points beside it. Isolated vertices are dropped.
//!
//! Output numbering: face corners in face order (the corner at halfedge `h` of face `f`
//! comes from `f`'s `face_halfedges` order), then two points per boundary edge. Faces: all
//! F-faces, then E-faces in edge order, then V-faces in vertex order.
//!
//! # References
//! - D. Doo, M. Sabin, "Behaviour of recursive division surfaces near extraordinary points",
//!   Computer-Aided Design 10(6), 1978.
//! - A. H. Nasri, "Polyhedral subdivision methods for free-form surfaces", ACM TOG 6(1),
//!   1987 (boundary curves).

use std::f64::consts::TAU;

use glam::DVec3;

use super::output::poly_mesh;
use crate::core::{FaceList, PolyMesh};
use crate::mesh::{HalfedgeId, HalfedgeMesh, VertexId};

const UNSET: u32 = u32::MAX;

/// New vertex indices: one per face corner (by halfedge), two per boundary edge.
struct Numbering {
    corner: Vec<u32>,
    /// For the interior halfedge `h` of a boundary edge: the Chaikin point near
    /// `origin(h)` is `chaikin[h]`, the one near `target(h)` is `chaikin[h] + 1`.
    chaikin: Vec<u32>,
}

/// One Doo–Sabin step. Any polygon mesh is accepted.
pub fn doo_sabin_step(mesh: &HalfedgeMesh) -> PolyMesh {
    let (numbering, positions) = new_vertices(mesh);
    let mut faces = FaceList::new();
    let mut face = Vec::new();
    for f in mesh.faces() {
        face.clear();
        face.extend(mesh.face_halfedges(f).map(|h| numbering.corner[h.index()]));
        faces.push(&face);
    }
    for e in mesh.edges() {
        let [h, t] = e.halfedges();
        let at_origin = |x: HalfedgeId| numbering.corner[x.index()];
        let at_target = |x: HalfedgeId| numbering.corner[mesh.next(x).index()];
        match (mesh.is_boundary_halfedge(h), mesh.is_boundary_halfedge(t)) {
            (false, false) => faces.push(&[at_target(h), at_origin(h), at_target(t), at_origin(t)]),
            (false, true) | (true, false) => {
                let inner = if mesh.is_boundary_halfedge(h) { t } else { h };
                let q = numbering.chaikin[inner.index()];
                faces.push(&[at_target(inner), at_origin(inner), q, q + 1]);
            }
            (true, true) => {}
        }
    }
    for v in mesh.vertices() {
        vertex_face(mesh, v, &numbering, &mut face);
        if face.len() >= 3 {
            faces.push(&face);
        }
    }
    poly_mesh(positions, faces)
}

fn new_vertices(mesh: &HalfedgeMesh) -> (Numbering, Vec<DVec3>) {
    let mut numbering = Numbering {
        corner: vec![UNSET; mesh.halfedge_count()],
        chaikin: vec![UNSET; mesh.halfedge_count()],
    };
    let mut positions = Vec::new();
    let mut corners = Vec::new();
    for f in mesh.faces() {
        corners.clear();
        corners.extend(
            mesh.face_halfedges(f)
                .map(|h| (h, mesh.position(mesh.origin(h)))),
        );
        let k = corners.len();
        let weight = |m: usize| {
            if m == 0 {
                (k as f64 + 5.0) / (4.0 * k as f64)
            } else {
                (3.0 + 2.0 * (TAU * m as f64 / k as f64).cos()) / (4.0 * k as f64)
            }
        };
        for (i, &(h, _)) in corners.iter().enumerate() {
            let p = corners
                .iter()
                .enumerate()
                .map(|(j, &(_, q))| weight((i + k - j) % k) * q)
                .sum();
            numbering.corner[h.index()] = positions.len() as u32;
            positions.push(p);
        }
    }
    for e in mesh.edges() {
        let [h, t] = e.halfedges();
        let inner = match (mesh.is_boundary_halfedge(h), mesh.is_boundary_halfedge(t)) {
            (false, true) => h,
            (true, false) => t,
            _ => continue,
        };
        let a = mesh.position(mesh.origin(inner));
        let b = mesh.position(mesh.target(inner));
        numbering.chaikin[inner.index()] = positions.len() as u32;
        positions.push(0.75 * a + 0.25 * b);
        positions.push(0.25 * a + 0.75 * b);
    }
    (numbering, positions)
}

/// The V-face of `v` into `face`: the new corners of `v`'s faces, visited so that each edge
/// runs opposite to the E-faces beside it; at a boundary vertex, closed through the two
/// Chaikin points beside it. Empty for an isolated vertex.
fn vertex_face(mesh: &HalfedgeMesh, v: VertexId, numbering: &Numbering, face: &mut Vec<u32>) {
    face.clear();
    let Some(out) = mesh.vertex_halfedge(v) else {
        return;
    };
    if !mesh.is_boundary_halfedge(out) {
        let mut h = out;
        loop {
            face.push(numbering.corner[h.index()]);
            h = mesh.prev(h).twin();
            if h == out {
                return;
            }
        }
    }
    // `out` leaves v along the boundary loop; the face-side halfedge leaving v along the
    // other boundary edge is the twin of the boundary halfedge coming into v.
    let first = mesh.prev(out).twin();
    face.push(numbering.chaikin[first.index()]);
    let mut h = first;
    loop {
        face.push(numbering.corner[h.index()]);
        let incoming = mesh.prev(h);
        if mesh.is_boundary_halfedge(incoming.twin()) {
            face.push(numbering.chaikin[incoming.index()] + 1);
            return;
        }
        h = incoming.twin();
    }
}
