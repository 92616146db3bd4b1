//! One step of Loop subdivision: every triangle splits into four; old ("even") vertices are
//! smoothed with Loop's weights, new ("odd") vertices sit on the edges.
//!
//! Masks (`n` = valence, `β = (5/8 − (3/8 + cos(2π/n)/4)²) / n`):
//! - interior even vertex: `(1 − nβ) v + β Σ neighbours`;
//! - interior edge `a b` with opposite corners `c`, `d`: `3/8 (a + b) + 1/8 (c + d)`;
//! - boundary edge: its midpoint; smooth boundary vertex: `(before + 6 v + after) / 8`
//!   (the boundary becomes a cubic B-spline curve); corner (one face): unchanged.
//!
//! Output numbering: old vertex `i` keeps index `i`; the vertex on edge `e` is `V + e`.
//! Triangle `(a, b, c)` becomes `(a, ab, ca)`, `(b, bc, ab)`, `(c, ca, bc)`, `(ab, bc, ca)`.
//!
//! # References
//! - C. Loop, "Smooth Subdivision Surfaces Based on Triangles", M.S. thesis, University of
//!   Utah, 1987.
//! - H. Hoppe et al., "Piecewise Smooth Surface Reconstruction", SIGGRAPH 1994 (boundary
//!   and corner rules).

use std::f64::consts::TAU;

use glam::DVec3;
use rayon::prelude::*;

use super::boundary::{boundary_curve_point, boundary_role, BoundaryRole};
use super::output::poly_mesh;
use crate::core::{FaceList, PolyMesh};
use crate::error::{Error, Result};
use crate::mesh::{EdgeId, HalfedgeMesh, VertexId};

/// One Loop step.
///
/// # Errors
/// `Error::InvalidMesh` naming the first face that is not a triangle.
pub fn loop_step(mesh: &HalfedgeMesh) -> Result<PolyMesh> {
    if let Some(f) = mesh.faces().find(|&f| mesh.face_degree(f) != 3) {
        return Err(Error::InvalidMesh(format!(
            "Loop subdivision needs triangles; face {f} has {} corners",
            mesh.face_degree(f)
        )));
    }
    let vertex_count = mesh.vertex_count();
    let mut positions: Vec<DVec3> = (0..vertex_count)
        .into_par_iter()
        .map(|v| even_vertex(mesh, VertexId::from_index(v)))
        .collect();
    positions.par_extend(
        (0..mesh.edge_count())
            .into_par_iter()
            .map(|e| odd_vertex(mesh, EdgeId::from_index(e))),
    );
    let mut faces = FaceList::new();
    for f in mesh.faces() {
        let mut h = [mesh.face_halfedge(f); 3];
        h[1] = mesh.next(h[0]);
        h[2] = mesh.next(h[1]);
        let [a, b, c] = h.map(|h| mesh.origin(h).0);
        let [ab, bc, ca] = h.map(|h| (vertex_count + mesh.edge(h).index()) as u32);
        faces.push(&[a, ab, ca]);
        faces.push(&[b, bc, ab]);
        faces.push(&[c, ca, bc]);
        faces.push(&[ab, bc, ca]);
    }
    Ok(poly_mesh(positions, faces))
}

/// Loop's weight per neighbour for an interior vertex of valence `n`.
fn loop_beta(n: usize) -> f64 {
    let n = n as f64;
    let c = 3.0 / 8.0 + (TAU / n).cos() / 4.0;
    (5.0 / 8.0 - c * c) / n
}

fn even_vertex(mesh: &HalfedgeMesh, v: VertexId) -> DVec3 {
    let p = mesh.position(v);
    match boundary_role(mesh, v) {
        BoundaryRole::Corner => p,
        BoundaryRole::Smooth { before, after } => boundary_curve_point(p, before, after),
        BoundaryRole::Interior => {
            let (mut sum, mut n) = (DVec3::ZERO, 0usize);
            for w in mesh.neighbors(v) {
                sum += mesh.position(w);
                n += 1;
            }
            if n == 0 {
                return p;
            }
            let beta = loop_beta(n);
            (1.0 - n as f64 * beta) * p + beta * sum
        }
    }
}

fn odd_vertex(mesh: &HalfedgeMesh, e: EdgeId) -> DVec3 {
    let [h, t] = e.halfedges();
    let (a, b) = (mesh.position(mesh.origin(h)), mesh.position(mesh.origin(t)));
    if mesh.is_boundary_edge(e) {
        return (a + b) * 0.5;
    }
    let c = mesh.position(mesh.origin(mesh.prev(h)));
    let d = mesh.position(mesh.origin(mesh.prev(t)));
    (a + b) * (3.0 / 8.0) + (c + d) * (1.0 / 8.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_weights_of_a_regular_vertex_are_one_sixteenth() {
        assert!((loop_beta(6) - 1.0 / 16.0).abs() < 1e-15);
        assert!((loop_beta(3) - 3.0 / 16.0).abs() < 1e-15);
    }
}
