//! Self-intersection: pairs of faces of a mesh that cross or touch anywhere but along what
//! they share, found with exact orientation predicates.
//!
//! This module owns the test; `checks` owns the combinatorial report. Polygons are fanned
//! into triangles from their first corner (triangles of one polygon are never compared).
//!
//! # Method
//! Broad phase: a uniform grid with cells of about twice the mean triangle size; each
//! triangle's bounding box is entered into the cells it covers; each triangle gathers the
//! higher-numbered triangles of its cells (deduplicated) whose boxes overlap its own.
//! Narrow phase, all signs from `robust::orient3d`/`orient2d` (Shewchuk's adaptive exact
//! predicates), so the answer does not depend on rounding:
//! - no shared vertex: two non-coplanar triangles meet iff an edge of one meets the other;
//!   coplanar ones iff an edge of one crosses an edge of the other or a corner lies inside;
//! - one shared vertex `v`: they meet elsewhere iff the edge of either opposite `v` meets the
//!   other triangle, or they are coplanar and overlap beyond `v`;
//! - a shared edge: only when folded onto each other (coplanar, same side of the edge).
//!
//! Touching counts as intersecting (a vertex lying on another face is a defect of a mesh
//! that should be closed and embedded).
//!
//! # References
//! - J. R. Shewchuk, "Adaptive Precision Floating-Point Arithmetic and Fast Robust
//!   Geometric Predicates", Discrete & Computational Geometry 18, 1997.

use glam::DVec3;
use rayon::prelude::*;
use robust::{Coord, Coord3D};
use rustc_hash::FxHashMap;
use serde::Serialize;

use crate::core::PolyMesh;

/// What the search found.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct IntersectionReport {
    /// Triangles tested (polygons fanned).
    pub triangles: usize,
    /// Intersecting pairs of triangles.
    pub pairs: usize,
    /// The first few pairs, as face indices of the input mesh, in increasing order.
    pub examples: Vec<(u32, u32)>,
}

/// Pairs listed in `IntersectionReport::examples`.
pub const MAX_EXAMPLES: usize = 10;

/// One triangle of the fanned mesh.
#[derive(Clone, Copy, Debug)]
struct Tri {
    face: u32,
    v: [u32; 3],
}

/// Finds the self-intersections of `mesh`. Faces with an out-of-range index or fewer than
/// three corners are skipped.
pub fn self_intersections(mesh: &PolyMesh) -> IntersectionReport {
    let positions = &mesh.vertices.positions;
    let tris = fan_triangles(mesh);
    if tris.is_empty() {
        return IntersectionReport::default();
    }
    let boxes: Vec<(DVec3, DVec3)> = tris.iter().map(|t| tri_box(positions, t)).collect();
    let grid = Grid::new(&boxes);
    let cells = grid.fill(&boxes);
    let mut found: Vec<(u32, u32)> = tris
        .par_iter()
        .enumerate()
        .flat_map_iter(|(i, a)| {
            let mut hits = Vec::new();
            let mut candidates: Vec<u32> = Vec::new();
            for cell in grid.cells_of(&boxes[i]) {
                if let Some(list) = cells.get(&cell) {
                    candidates.extend(list.iter().copied().filter(|&j| j as usize > i));
                }
            }
            candidates.sort_unstable();
            candidates.dedup();
            for j in candidates {
                let b = &tris[j as usize];
                if a.face == b.face || !overlap(&boxes[i], &boxes[j as usize]) {
                    continue;
                }
                if triangles_meet(positions, a, b) {
                    hits.push((a.face.min(b.face), a.face.max(b.face)));
                }
            }
            hits
        })
        .collect();
    found.sort_unstable();
    IntersectionReport {
        triangles: tris.len(),
        pairs: found.len(),
        examples: found.iter().take(MAX_EXAMPLES).copied().collect(),
    }
}

fn fan_triangles(mesh: &PolyMesh) -> Vec<Tri> {
    let n = mesh.vertices.positions.len();
    let mut tris = Vec::new();
    for (f, face) in mesh.faces.iter().enumerate() {
        if face.len() < 3 || face.iter().any(|&v| v as usize >= n) {
            continue;
        }
        for k in 1..face.len() - 1 {
            let v = [face[0], face[k], face[k + 1]];
            if v[0] != v[1] && v[1] != v[2] && v[0] != v[2] {
                tris.push(Tri { face: f as u32, v });
            }
        }
    }
    tris
}

fn tri_box(positions: &[DVec3], t: &Tri) -> (DVec3, DVec3) {
    let [a, b, c] = t.v.map(|i| positions[i as usize]);
    (a.min(b).min(c), a.max(b).max(c))
}

fn overlap(a: &(DVec3, DVec3), b: &(DVec3, DVec3)) -> bool {
    a.0.cmple(b.1).all() && b.0.cmple(a.1).all()
}

/// The broad-phase grid.
struct Grid {
    origin: DVec3,
    cell: f64,
}

impl Grid {
    fn new(boxes: &[(DVec3, DVec3)]) -> Grid {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        let mut size = 0.0;
        for (a, b) in boxes {
            lo = lo.min(*a);
            hi = hi.max(*b);
            size += (*b - *a).max_element();
        }
        let mean = size / boxes.len() as f64;
        let extent = (hi - lo).max_element();
        // At most ~2^20 cells per axis, and never zero-sized.
        let cell = (2.0 * mean)
            .max(extent / f64::from(1u32 << 20))
            .max(f64::MIN_POSITIVE);
        Grid { origin: lo, cell }
    }

    fn coord(&self, p: DVec3) -> [i64; 3] {
        ((p - self.origin) / self.cell)
            .floor()
            .to_array()
            .map(|c| c as i64)
    }

    fn cells_of(&self, b: &(DVec3, DVec3)) -> impl Iterator<Item = [i64; 3]> {
        let lo = self.coord(b.0);
        let hi = self.coord(b.1);
        (lo[2]..=hi[2]).flat_map(move |z| {
            (lo[1]..=hi[1]).flat_map(move |y| (lo[0]..=hi[0]).map(move |x| [x, y, z]))
        })
    }

    fn fill(&self, boxes: &[(DVec3, DVec3)]) -> FxHashMap<[i64; 3], Vec<u32>> {
        let mut cells: FxHashMap<[i64; 3], Vec<u32>> = FxHashMap::default();
        for (i, b) in boxes.iter().enumerate() {
            for cell in self.cells_of(b) {
                cells.entry(cell).or_default().push(i as u32);
            }
        }
        cells
    }
}

fn c3(p: DVec3) -> Coord3D<f64> {
    Coord3D {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// The sign of the orientation of `d` against the plane through `a, b, c`.
fn orient(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> i8 {
    sign(robust::orient3d(c3(a), c3(b), c3(c), c3(d)))
}

fn sign(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// Whether triangles `a` and `b` (distinct faces) meet anywhere but along shared corners.
fn triangles_meet(positions: &[DVec3], a: &Tri, b: &Tri) -> bool {
    let pa = a.v.map(|i| positions[i as usize]);
    let pb = b.v.map(|i| positions[i as usize]);
    let shared: Vec<(usize, usize)> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .filter(|&(i, j)| a.v[i] == b.v[j])
        .collect();
    match shared.as_slice() {
        [] => disjoint_pair_meets(pa, pb),
        [(i, j)] => vertex_pair_meets(pa, pb, *i, *j),
        [(i0, j0), (i1, j1)] => {
            let ra = 3 - i0 - i1;
            let rb = 3 - j0 - j1;
            folded(pa[*i0], pa[*i1], pa[ra], pb[rb])
        }
        // Three shared corners: the same triangle twice (a duplicate face).
        _ => true,
    }
}

fn disjoint_pair_meets(pa: [DVec3; 3], pb: [DVec3; 3]) -> bool {
    let sb = pb.map(|p| orient(pa[0], pa[1], pa[2], p));
    if sb.iter().all(|&s| s > 0) || sb.iter().all(|&s| s < 0) {
        return false;
    }
    let sa = pa.map(|p| orient(pb[0], pb[1], pb[2], p));
    if sa.iter().all(|&s| s > 0) || sa.iter().all(|&s| s < 0) {
        return false;
    }
    if sb.iter().all(|&s| s == 0) {
        return coplanar_meet(pa, pb);
    }
    (0..3).any(|k| segment_meets_triangle(pb[k], pb[(k + 1) % 3], pa))
        || (0..3).any(|k| segment_meets_triangle(pa[k], pa[(k + 1) % 3], pb))
}

/// Triangles sharing only corner `pa[i] == pb[j]`.
fn vertex_pair_meets(pa: [DVec3; 3], pb: [DVec3; 3], i: usize, j: usize) -> bool {
    let a1 = pa[(i + 1) % 3];
    let a2 = pa[(i + 2) % 3];
    let b1 = pb[(j + 1) % 3];
    let b2 = pb[(j + 2) % 3];
    let coplanar = orient(pa[0], pa[1], pa[2], b1) == 0 && orient(pa[0], pa[1], pa[2], b2) == 0;
    if coplanar {
        return coplanar_vertex_overlap(pa[i], a1, a2, b1, b2);
    }
    segment_meets_triangle(b1, b2, pa) || segment_meets_triangle(a1, a2, pb)
}

/// Triangles `(v, w, a)` and `(v, w, b)` sharing edge `v w`: they overlap iff `b` lies in the
/// plane of the first on the same side of `v w` as `a`.
fn folded(v: DVec3, w: DVec3, a: DVec3, b: DVec3) -> bool {
    if orient(v, w, a, b) != 0 {
        return false;
    }
    let axis = dominant_axis(v, w, a);
    let s = |p: DVec3| sign(robust::orient2d(c2(v, axis), c2(w, axis), c2(p, axis)));
    let sa = s(a);
    sa != 0 && sa == s(b)
}

/// Whether segment `p q` meets triangle `t` (closed), for a segment not in the triangle's
/// plane or with at most an endpoint in it.
fn segment_meets_triangle(p: DVec3, q: DVec3, t: [DVec3; 3]) -> bool {
    let sp = orient(t[0], t[1], t[2], p);
    let sq = orient(t[0], t[1], t[2], q);
    if sp == sq {
        // Both on one side, or both in the plane (handled by the coplanar tests).
        return false;
    }
    let s0 = orient(p, q, t[0], t[1]);
    let s1 = orient(p, q, t[1], t[2]);
    let s2 = orient(p, q, t[2], t[0]);
    let positive = s0 >= 0 && s1 >= 0 && s2 >= 0;
    let negative = s0 <= 0 && s1 <= 0 && s2 <= 0;
    positive || negative
}

/// The axis along which the triangle's normal is largest (drop it to project to 2-D).
fn dominant_axis(a: DVec3, b: DVec3, c: DVec3) -> usize {
    let n = (b - a).cross(c - a).abs();
    if n.x >= n.y && n.x >= n.z {
        0
    } else if n.y >= n.z {
        1
    } else {
        2
    }
}

fn c2(p: DVec3, drop: usize) -> Coord<f64> {
    match drop {
        0 => Coord { x: p.y, y: p.z },
        1 => Coord { x: p.z, y: p.x },
        _ => Coord { x: p.x, y: p.y },
    }
}

fn orient2(a: Coord<f64>, b: Coord<f64>, c: Coord<f64>) -> i8 {
    sign(robust::orient2d(a, b, c))
}

/// Closed 2-D segments `a b` and `c d` meet.
fn segments_meet(a: Coord<f64>, b: Coord<f64>, c: Coord<f64>, d: Coord<f64>) -> bool {
    let d1 = orient2(a, b, c);
    let d2 = orient2(a, b, d);
    let d3 = orient2(c, d, a);
    let d4 = orient2(c, d, b);
    if d1 != d2 && d3 != d4 && d1 * d2 <= 0 && d3 * d4 <= 0 {
        if d1 == 0 && d2 == 0 {
            return collinear_overlap(a, b, c, d);
        }
        return true;
    }
    (d1 == 0 && on_segment(a, b, c))
        || (d2 == 0 && on_segment(a, b, d))
        || (d3 == 0 && on_segment(c, d, a))
        || (d4 == 0 && on_segment(c, d, b))
}

fn on_segment(a: Coord<f64>, b: Coord<f64>, p: Coord<f64>) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

fn collinear_overlap(a: Coord<f64>, b: Coord<f64>, c: Coord<f64>, d: Coord<f64>) -> bool {
    on_segment(a, b, c) || on_segment(a, b, d) || on_segment(c, d, a) || on_segment(c, d, b)
}

/// `p` inside or on triangle `t` (2-D).
fn point_in_triangle(p: Coord<f64>, t: [Coord<f64>; 3]) -> bool {
    let s = [
        orient2(t[0], t[1], p),
        orient2(t[1], t[2], p),
        orient2(t[2], t[0], p),
    ];
    s.iter().all(|&x| x >= 0) || s.iter().all(|&x| x <= 0)
}

fn coplanar_meet(pa: [DVec3; 3], pb: [DVec3; 3]) -> bool {
    let axis = dominant_axis(pa[0], pa[1], pa[2]);
    let a = pa.map(|p| c2(p, axis));
    let b = pb.map(|p| c2(p, axis));
    for i in 0..3 {
        for j in 0..3 {
            if segments_meet(a[i], a[(i + 1) % 3], b[j], b[(j + 1) % 3]) {
                return true;
            }
        }
    }
    point_in_triangle(a[0], b) || point_in_triangle(b[0], a)
}

/// Coplanar triangles `(v, a1, a2)` and `(v, b1, b2)`: overlap beyond `v`.
fn coplanar_vertex_overlap(v: DVec3, a1: DVec3, a2: DVec3, b1: DVec3, b2: DVec3) -> bool {
    let axis = dominant_axis(v, a1, a2);
    let [v, a1, a2, b1, b2] = [v, a1, a2, b1, b2].map(|p| c2(p, axis));
    // The wedge of one contains an edge of the other near v, or opposite edges cross.
    let inside = |p: Coord<f64>, t: [Coord<f64>; 3]| {
        // The wedge at t[0] is the side of both of its edges that the triangle is on; the
        // opposite cone (both signs flipped) lies outside it.
        let turn = orient2(t[0], t[1], t[2]);
        turn != 0 && orient2(t[0], t[1], p) == turn && orient2(t[2], t[0], p) == turn
    };
    inside(b1, [v, a1, a2])
        || inside(b2, [v, a1, a2])
        || inside(a1, [v, b1, b2])
        || inside(a2, [v, b1, b2])
        || segments_meet(a1, a2, b1, b2)
        || segments_meet(v, b1, a1, a2)
        || segments_meet(v, b2, a1, a2)
        || segments_meet(v, a1, b1, b2)
        || segments_meet(v, a2, b1, b2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::{FaceList, PointChunk, PointSchema, ScalarType};

    fn mesh(positions: &[[f64; 3]], faces: &[&[u32]]) -> PolyMesh {
        let mut list = FaceList::new();
        for f in faces {
            list.push(f);
        }
        PolyMesh {
            vertices: PointChunk {
                positions: positions.iter().map(|p| DVec3::from_array(*p)).collect(),
                ..PointChunk::default()
            },
            schema: PointSchema::positions(ScalarType::F64),
            faces: list,
        }
    }

    fn octahedron() -> PolyMesh {
        mesh(
            &[
                [1.0, 0.0, 0.0],
                [-1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
            ],
            &[
                &[0, 2, 4],
                &[2, 1, 4],
                &[1, 3, 4],
                &[3, 0, 4],
                &[2, 0, 5],
                &[1, 2, 5],
                &[3, 1, 5],
                &[0, 3, 5],
            ],
        )
    }

    #[test]
    fn a_convex_closed_mesh_has_none() {
        let r = self_intersections(&octahedron());
        assert_eq!(r.triangles, 8);
        assert_eq!(r.pairs, 0, "{r:?}");
    }

    #[test]
    fn two_crossing_triangles_are_found() {
        let m = mesh(
            &[
                [0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [0.0, 2.0, 0.0],
                [0.5, 0.5, -1.0],
                [0.5, 0.5, 1.0],
                [3.0, 3.0, 0.0],
            ],
            &[&[0, 1, 2], &[3, 4, 5]],
        );
        assert_eq!(self_intersections(&m).examples, vec![(0, 1)]);
    }

    /// Two octahedra, the second shifted along x by `shift`.
    fn two_octahedra(shift: f64) -> PolyMesh {
        let one = octahedron();
        let mut positions: Vec<[f64; 3]> = one
            .vertices
            .positions
            .iter()
            .map(|p| p.to_array())
            .collect();
        positions.extend(
            one.vertices
                .positions
                .iter()
                .map(|p| [p.x + shift, p.y, p.z]),
        );
        let mut faces: Vec<Vec<u32>> = one.faces.iter().map(|f| f.to_vec()).collect();
        faces.extend(
            one.faces
                .iter()
                .map(|f| f.iter().map(|v| v + 6).collect::<Vec<u32>>()),
        );
        let refs: Vec<&[u32]> = faces.iter().map(|f| f.as_slice()).collect();
        mesh(&positions, &refs)
    }

    #[test]
    fn overlapping_closed_meshes_intersect_and_apart_they_do_not() {
        let r = self_intersections(&two_octahedra(0.5));
        assert!(r.pairs >= 4, "{r:?}");
        assert!(r.examples.iter().all(|&(a, b)| a < 8 && b >= 8), "{r:?}");
        assert_eq!(self_intersections(&two_octahedra(2.5)).pairs, 0);
    }

    #[test]
    fn neighbours_sharing_an_edge_or_a_vertex_do_not_count_unless_folded() {
        // A flat strip: two triangles sharing an edge, one sharing a vertex.
        let flat = mesh(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [1.0, 1.0, 0.0],
                [2.0, 0.0, 0.0],
            ],
            &[&[0, 1, 2], &[1, 3, 2], &[1, 4, 3]],
        );
        assert_eq!(self_intersections(&flat).pairs, 0);
        // Folded: the second triangle lies on top of the first.
        let folded = mesh(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.3, 0.3, 0.0],
            ],
            &[&[0, 1, 2], &[1, 0, 3]],
        );
        assert_eq!(self_intersections(&folded).pairs, 1);
        // Sharing vertex 0, the second triangle's far edge pierces the first.
        let pierced = mesh(
            &[
                [0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [0.0, 2.0, 0.0],
                [0.5, 0.5, -1.0],
                [0.5, 0.5, 1.0],
            ],
            &[&[0, 1, 2], &[0, 3, 4]],
        );
        assert_eq!(self_intersections(&pierced).pairs, 1);
    }

    #[test]
    fn coplanar_triangles_sharing_a_vertex_count_only_when_their_wedges_overlap() {
        // Two flat triangles meeting at the origin, opening in opposite directions (the
        // pattern of flat marching-cubes triangles in one plane): apart, in either winding.
        let positions = [
            [0.0, 0.0, 0.0],
            [-1.0, -1.2, 0.0],
            [-1.3, -0.5, 0.0],
            [1.3, -0.4, 0.0],
            [0.1, 0.1, 0.0],
        ];
        for faces in [
            [[0u32, 1, 2], [3, 4, 0]],
            [[0, 2, 1], [3, 4, 0]],
            [[0, 1, 2], [4, 3, 0]],
            [[0, 2, 1], [4, 3, 0]],
        ] {
            let m = mesh(&positions, &[&faces[0], &faces[1]]);
            assert_eq!(self_intersections(&m).pairs, 0, "{faces:?}");
        }
        // The second one turned into the first one's wedge: they overlap beyond the vertex.
        let overlapping = [
            [0.0, 0.0, 0.0],
            [-1.0, -1.2, 0.0],
            [-1.3, -0.5, 0.0],
            [-1.3, -0.9, 0.0],
            [-0.2, -2.0, 0.0],
        ];
        for faces in [[[0u32, 1, 2], [0, 3, 4]], [[0, 2, 1], [0, 4, 3]]] {
            let m = mesh(&overlapping, &[&faces[0], &faces[1]]);
            assert_eq!(self_intersections(&m).pairs, 1, "{faces:?}");
        }
    }

    #[test]
    fn a_vertex_touching_another_face_counts() {
        let m = mesh(
            &[
                [0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [0.0, 2.0, 0.0],
                [0.5, 0.5, 0.0],
                [0.5, 0.5, 1.0],
                [1.0, 0.5, 1.0],
            ],
            &[&[0, 1, 2], &[3, 4, 5]],
        );
        assert_eq!(self_intersections(&m).pairs, 1);
    }
}
