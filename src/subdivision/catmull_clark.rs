//! One step of Catmull–Clark subdivision: every face with `k` corners becomes `k` quads
//! joining a face point, two edge points and a vertex point.
//!
//! Rules (`n` = valence, `S` the old position, `Q` the mean of the adjacent face points, `R`
//! the mean of the midpoints of the incident edges):
//! - face point: the centroid of the face's corners;
//! - interior edge point: the mean of its two ends and the two adjacent face points;
//! - interior vertex point: `(Q + 2 R + (n − 3) S) / n`;
//! - boundary edge point: the midpoint; smooth boundary vertex: `(before + 6 S + after) / 8`
//!   (the boundary becomes a cubic B-spline curve); corner (one face): unchanged.
//!
//! Output numbering: old vertex `i` keeps index `i` (so positions of one level can be
//! compared with the next), edge `e` gives `V + e`, face `f` gives `V + E + f`.
//!
//! # References
//! - E. Catmull, J. Clark, "Recursively generated B-spline surfaces on arbitrary topological
//!   meshes", Computer-Aided Design 10(6), 1978.
//! - H. Biermann, A. Levin, D. Zorin, "Piecewise Smooth Subdivision Surfaces with Normal
//!   Control", SIGGRAPH 2000 (boundary rules).

use glam::DVec3;
use rayon::prelude::*;

use super::boundary::{boundary_curve_point, boundary_role, BoundaryRole};
use super::output::poly_mesh;
use crate::core::{FaceList, PolyMesh};
use crate::mesh::{EdgeId, FaceId, HalfedgeMesh, VertexId};

/// One Catmull–Clark step. Any polygon mesh is accepted; the result is all quads.
pub fn catmull_clark_step(mesh: &HalfedgeMesh) -> PolyMesh {
    let (vertex_count, edge_count) = (mesh.vertex_count(), mesh.edge_count());
    let face_points: Vec<DVec3> = (0..mesh.face_count())
        .into_par_iter()
        .map(|f| centroid(mesh, FaceId::from_index(f)))
        .collect();
    let mut positions: Vec<DVec3> = (0..vertex_count)
        .into_par_iter()
        .map(|v| vertex_point(mesh, VertexId::from_index(v), &face_points))
        .collect();
    positions.par_extend(
        (0..edge_count)
            .into_par_iter()
            .map(|e| edge_point(mesh, EdgeId::from_index(e), &face_points)),
    );
    positions.extend_from_slice(&face_points);
    let mut faces = FaceList::new();
    for f in mesh.faces() {
        let centre = (vertex_count + edge_count + f.index()) as u32;
        let halfedges: Vec<_> = mesh.face_halfedges(f).collect();
        for (i, &h) in halfedges.iter().enumerate() {
            let before = halfedges[(i + halfedges.len() - 1) % halfedges.len()];
            faces.push(&[
                mesh.origin(h).0,
                (vertex_count + mesh.edge(h).index()) as u32,
                centre,
                (vertex_count + mesh.edge(before).index()) as u32,
            ]);
        }
    }
    poly_mesh(positions, faces)
}

fn centroid(mesh: &HalfedgeMesh, f: FaceId) -> DVec3 {
    let (mut sum, mut n) = (DVec3::ZERO, 0.0);
    for v in mesh.face_vertices(f) {
        sum += mesh.position(v);
        n += 1.0;
    }
    sum / n
}

fn edge_point(mesh: &HalfedgeMesh, e: EdgeId, face_points: &[DVec3]) -> DVec3 {
    let [h, t] = e.halfedges();
    let ends = mesh.position(mesh.origin(h)) + mesh.position(mesh.origin(t));
    match (mesh.face(h), mesh.face(t)) {
        (Some(f), Some(g)) => (ends + face_points[f.index()] + face_points[g.index()]) * 0.25,
        _ => ends * 0.5,
    }
}

fn vertex_point(mesh: &HalfedgeMesh, v: VertexId, face_points: &[DVec3]) -> DVec3 {
    let s = mesh.position(v);
    match boundary_role(mesh, v) {
        BoundaryRole::Corner => s,
        BoundaryRole::Smooth { before, after } => boundary_curve_point(s, before, after),
        BoundaryRole::Interior => {
            let (mut q, mut r, mut n) = (DVec3::ZERO, DVec3::ZERO, 0usize);
            for h in mesh.outgoing(v) {
                r += (s + mesh.position(mesh.target(h))) * 0.5;
                if let Some(f) = mesh.face(h) {
                    q += face_points[f.index()];
                }
                n += 1;
            }
            if n == 0 {
                return s;
            }
            let n = n as f64;
            (q / n + 2.0 * r / n + (n - 3.0) * s) / n
        }
    }
}
