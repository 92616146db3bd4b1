//! Vertex splitting: makes a consistently oriented triangle mesh, closed or open, edge- and
//! vertex-manifold by giving every fan of faces around a vertex its own copy of the vertex.
//!
//! This module owns the repair of pinches: the rare ones that degenerate dual cells make in
//! the extraction (two sheets of the surface meeting at one vertex or along one edge), and
//! those at the edge of the observed part of a fused depth scan, where two sheets of marching
//! cubes triangles meet at one vertex of an unobserved cell. It does not make triangles.
//!
//! # Method
//! Around a vertex `u`, two faces are neighbours when they share an edge `u – w` that is
//! manifold (one face each way); non-manifold edges (more than one face each way) cut. The
//! neighbour relation splits the faces around `u` into fans (cycles, or paths where a cut
//! was made); the first fan (in face order) keeps `u`, every further fan gets a new vertex at
//! the same position, appended in order. Two sheets touching along an edge or at a vertex
//! come apart: each sheet's faces around the pinch form their own fan at both ends of the
//! edge. Deterministic: only face order is used. `vertex_fans` decides the fans of any subset
//! of vertices from the faces around them alone, which is what lets a chunk of the streamed
//! extraction split its own vertices.

use crate::core::{FaceList, PolyMesh};

/// The fans around one vertex that has more than one: which faces go to which further copy.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexFans {
    /// The vertex.
    pub vertex: u32,
    /// Number of fans (at least 2); fan 0 keeps the vertex.
    pub fans: u32,
    /// `(face, fan)` for every face around the vertex in fans `1..fans`, in face order.
    pub moved: Vec<(u32, u32)>,
}

/// The fans of every vertex `wanted` accepts that has more than one, by vertex. Faces are
/// indices into `triangles`, whose order decides which fan is first; the faces around a
/// wanted vertex must all be in `triangles` (others may be missing).
pub fn vertex_fans(triangles: &[[u32; 3]], wanted: impl Fn(u32) -> bool) -> Vec<VertexFans> {
    // Directed edges `(from, to, face, corner)`, sorted; `edge_of[3·face + corner]` is the
    // sorted position of the edge leaving that corner.
    let mut directed: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(triangles.len() * 3);
    let mut corners: Vec<(u32, u32)> = Vec::with_capacity(triangles.len() * 3);
    for (f, t) in triangles.iter().enumerate() {
        for i in 0..3 {
            directed.push((t[i], t[(i + 1) % 3], f as u32, i as u8));
            if wanted(t[i]) {
                corners.push((t[i], f as u32));
            }
        }
    }
    directed.sort_unstable();
    corners.sort_unstable();
    let mut edge_of = vec![0u32; triangles.len() * 3];
    for (e, &(_, _, f, i)) in directed.iter().enumerate() {
        edge_of[3 * f as usize + usize::from(i)] = e as u32;
    }
    // The face across each directed edge `a → b` when that edge is manifold (one face each
    // way, `NO_FACE` otherwise); non-manifold edges cut the fans. Found once per run of
    // equal edges.
    const NO_FACE: u32 = u32::MAX;
    let mut twin = vec![NO_FACE; directed.len()];
    let mut start = 0;
    while start < directed.len() {
        let (a, b) = (directed[start].0, directed[start].1);
        let end = start + directed[start..].partition_point(|e| (e.0, e.1) == (a, b));
        if end - start == 1 {
            let lo = directed.partition_point(|e| (e.0, e.1) < (b, a));
            let hi = lo + directed[lo..].partition_point(|e| (e.0, e.1) == (b, a));
            if hi - lo == 1 {
                twin[start] = directed[lo].2;
            }
        }
        start = end;
    }
    let across = |face: u32, corner: usize| -> Option<u32> {
        let t = twin[edge_of[3 * face as usize + corner] as usize];
        (t != NO_FACE).then_some(t)
    };
    let mut result = Vec::new();
    let mut start = 0;
    while start < corners.len() {
        let u = corners[start].0;
        let end = start + corners[start..].partition_point(|c| c.0 == u);
        let faces: Vec<u32> = corners[start..end].iter().map(|c| c.1).collect();
        let mut fan_of = vec![usize::MAX; faces.len()];
        let mut fans = 0;
        for first in 0..faces.len() {
            if fan_of[first] != usize::MAX {
                continue;
            }
            // Forward across outgoing edges `u → w`, then backward across incoming `x → u`.
            for forward in [true, false] {
                let mut current = faces[first];
                while let Ok(slot) = faces.binary_search(&current) {
                    if fan_of[slot] != usize::MAX && current != faces[first] {
                        break;
                    }
                    fan_of[slot] = fans;
                    let t = triangles[current as usize];
                    let Some(i) = t.iter().position(|&v| v == u) else {
                        break;
                    };
                    // Forward: the edge `u → t[i+1]` leaves corner `i`; backward: the edge
                    // `t[i+2] → u` leaves corner `i + 2`.
                    let next = if forward {
                        across(current, i)
                    } else {
                        across(current, (i + 2) % 3)
                    };
                    match next {
                        Some(g) if g != faces[first] => current = g,
                        _ => break,
                    }
                }
            }
            fans += 1;
        }
        if fans > 1 {
            let moved = faces
                .iter()
                .zip(&fan_of)
                .filter(|(_, &fan)| fan > 0)
                .map(|(&f, &fan)| (f, fan as u32))
                .collect();
            result.push(VertexFans {
                vertex: u,
                fans: fans as u32,
                moved,
            });
        }
        start = end;
    }
    result
}

/// Splits the vertices of `mesh` (triangles) that have more than one fan, appending the
/// copies after the existing vertices (by vertex, then fan); returns how many vertices were
/// added.
pub fn split_nonmanifold(mesh: &mut PolyMesh) -> usize {
    let triangles: Vec<[u32; 3]> = mesh
        .faces
        .iter()
        .filter_map(|f| <[u32; 3]>::try_from(f).ok())
        .collect();
    if triangles.len() != mesh.faces.len() {
        return 0;
    }
    let before = mesh.vertices.positions.len();
    let mut out = triangles;
    let mut next_vertex = before as u32;
    for split in vertex_fans(&out, |_| true) {
        for fan in 1..split.fans {
            for &(f, _) in split.moved.iter().filter(|m| m.1 == fan) {
                for corner in &mut out[f as usize] {
                    if *corner == split.vertex {
                        *corner = next_vertex;
                    }
                }
            }
            next_vertex += 1;
            copy_vertex(mesh, split.vertex as usize);
        }
    }
    let added = next_vertex as usize - before;
    mesh.faces = FaceList::from_triangles(&out);
    added
}

fn copy_vertex(mesh: &mut PolyMesh, v: usize) {
    let points = &mut mesh.vertices;
    points.positions.push(points.positions[v]);
    if !points.normals.is_empty() {
        points.normals.push(points.normals[v]);
    }
    if !points.colors.is_empty() {
        points.colors.push(points.colors[v]);
    }
    for column in &mut points.extras {
        if !column.is_empty() {
            column.push(column[v]);
        }
    }
}
