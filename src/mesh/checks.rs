//! `check`: the report a mesh is judged by, computed straight from an indexed `PolyMesh` of
//! any kind (a triangle soup, non-manifold, badly oriented), without building halfedges.
//!
//! One (linear-time) sort of the directed edges by undirected key gives, per edge, the faces
//! around it: one face is a boundary edge, more than two a non-manifold edge, two in the same
//! direction an orientation conflict. Corners meeting across two-face edges are joined
//! (union-find); a vertex whose corners form more than one group (fan) is a non-manifold
//! vertex. Vertices joined by face edges form the components; each gets its own Euler
//! characteristic and, when closed, manifold and oriented, its genus `g = (2 - χ) / 2`.
//!
//! Faces with fewer than 3 corners, a repeated vertex or a vertex index out of range are
//! counted and left out of every topological count (edges, components, Euler, genus).
//!
//! This file owns the report; it does not repair anything (see `HalfedgeMesh::from_poly`
//! with `NonManifold::Split`).

use rayon::slice::ParallelSliceMut;
use serde::Serialize;

use super::corners::{edge_groups, has_repeated_vertex, link_corners_across, sorted_edges};
use super::corners::{Corners, EdgeRef, UnionFind};
use super::measures::{signed_volume, surface_area};
use crate::core::PolyMesh;

/// How many components [`MeshReport::component_details`] lists at most.
pub const MAX_COMPONENT_DETAILS: usize = 1000;

/// How many non-manifold vertices [`MeshReport::pinched_vertices`] lists at most.
pub const MAX_PINCHED_DETAILS: usize = 1000;

/// The checks of one mesh. Counts are over the whole mesh; see the module documentation for
/// which faces take part.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MeshReport {
    /// Number of vertices, isolated ones included.
    pub vertices: usize,
    /// Number of faces, degenerate ones included.
    pub faces: usize,
    /// Number of distinct undirected edges of the usable faces.
    pub edges: usize,
    /// Edges with exactly one face.
    pub boundary_edges: usize,
    /// Edges with more than two faces.
    pub nonmanifold_edges: usize,
    /// Vertices whose faces form more than one fan (their link is not one path or cycle).
    pub nonmanifold_vertices: usize,
    /// Edges whose faces do not traverse them in opposite directions: two faces in the same
    /// direction, or (on a non-manifold edge) unequal numbers of faces each way.
    pub inconsistent_edges: usize,
    /// Connected components of the vertices used by faces (joined by face edges).
    pub components: usize,
    /// Vertices used by no usable face.
    pub isolated_vertices: usize,
    /// Faces with fewer than 3 corners or a repeated vertex.
    pub degenerate_faces: usize,
    /// Faces with a vertex index not below `vertices`.
    pub out_of_range_faces: usize,
    /// Usable faces with the same vertex set as an earlier face.
    pub duplicate_faces: usize,
    /// Euler characteristic V - E + F over the used vertices, edges and usable faces.
    pub euler: i64,
    /// Total genus (sum over components) when every component is closed, manifold and
    /// oriented, and there is at least one face; `None` otherwise.
    pub genus: Option<i64>,
    /// No boundary edge, no non-manifold edge or vertex, and at least one usable face.
    pub watertight: bool,
    /// Every edge is traversed in opposite directions by its faces (no inconsistent edge).
    pub oriented: bool,
    /// Total area of the usable faces.
    pub area: f64,
    /// Enclosed volume (positive when faces wind counter-clockwise seen from outside), when
    /// the mesh is watertight and oriented.
    pub volume: Option<f64>,
    /// Per component, ordered by lowest vertex, at most `MAX_COMPONENT_DETAILS` of them.
    pub component_details: Vec<ComponentReport>,
    /// The non-manifold vertices (pinches), by index, at most `MAX_PINCHED_DETAILS` of them.
    pub pinched_vertices: Vec<PinchedVertex>,
}

/// A vertex whose faces form more than one fan: where it is and how many fans meet there.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PinchedVertex {
    /// Its index.
    pub vertex: u32,
    /// Its position.
    pub position: [f64; 3],
    /// The number of fans of faces around it (at least 2).
    pub fans: u32,
}

/// The counts of one connected component.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct ComponentReport {
    /// Its lowest vertex index.
    pub first_vertex: u32,
    /// Vertices of the component.
    pub vertices: usize,
    /// Edges of the component.
    pub edges: usize,
    /// Usable faces of the component.
    pub faces: usize,
    /// Its edges with one face.
    pub boundary_edges: usize,
    /// Its edges with more than two faces.
    pub nonmanifold_edges: usize,
    /// Its vertices with more than one fan.
    pub nonmanifold_vertices: usize,
    /// Its edges not traversed in opposite directions.
    pub inconsistent_edges: usize,
    /// V - E + F of the component.
    pub euler: i64,
    /// No boundary edge and manifold.
    pub closed: bool,
    /// `(2 - euler) / 2` when closed and oriented.
    pub genus: Option<i64>,
}

/// Checks `mesh`: edges, boundary, manifoldness, orientation, components, Euler
/// characteristic, genus, area and volume. Never fails and never panics, whatever the faces.
pub fn check(mesh: &PolyMesh) -> MeshReport {
    let vertex_count = mesh.vertex_count();
    let mut report = MeshReport {
        vertices: vertex_count,
        faces: mesh.face_count(),
        ..MeshReport::default()
    };
    let corners = usable_corners(mesh, &mut report);
    report.duplicate_faces = count_duplicate_faces(&corners);
    let edges = sorted_edges(&corners);
    let mut components = Components::new(vertex_count, &corners);
    let mut fans = UnionFind::new(corners.len());
    for group in edge_groups(&edges) {
        let kind = classify(&corners, group);
        if let [a, b] = group {
            link_corners_across(&corners, &mut fans, a.corner, b.corner);
        }
        let part = components.of_vertex(group[0].vertices().0);
        report.edges += 1;
        part.edges += 1;
        match kind {
            EdgeKind::Boundary => {
                report.boundary_edges += 1;
                part.boundary_edges += 1;
            }
            EdgeKind::Interior => {}
            EdgeKind::Inconsistent => {
                report.inconsistent_edges += 1;
                part.inconsistent_edges += 1;
            }
            EdgeKind::NonManifold { balanced } => {
                report.nonmanifold_edges += 1;
                part.nonmanifold_edges += 1;
                if !balanced {
                    report.inconsistent_edges += 1;
                    part.inconsistent_edges += 1;
                }
            }
        }
    }
    count_fans(mesh, &corners, &mut fans, &mut components, &mut report);
    components.finish(&mut report);
    report.oriented = report.inconsistent_edges == 0;
    report.watertight = corners.face_count() > 0
        && report.boundary_edges == 0
        && report.nonmanifold_edges == 0
        && report.nonmanifold_vertices == 0;
    let usable = corners_as_mesh_faces(&corners);
    report.area = surface_area(mesh.positions(), usable.clone());
    report.volume =
        (report.watertight && report.oriented).then(|| signed_volume(mesh.positions(), usable));
    report
}

fn corners_as_mesh_faces(corners: &Corners) -> impl Iterator<Item = &[u32]> + Clone {
    (0..corners.face_count()).map(|f| corners.face_vertices(f))
}

/// What the faces around one edge say.
enum EdgeKind {
    Boundary,
    Interior,
    Inconsistent,
    NonManifold { balanced: bool },
}

fn classify(corners: &Corners, group: &[EdgeRef]) -> EdgeKind {
    let tail = |r: &EdgeRef| corners.vertex[r.corner];
    match group {
        [_] => EdgeKind::Boundary,
        [a, b] if tail(a) != tail(b) => EdgeKind::Interior,
        [_, _] => EdgeKind::Inconsistent,
        _ => {
            let low = group[0].vertices().0;
            let forward = group.iter().filter(|r| tail(r) == low).count();
            EdgeKind::NonManifold {
                balanced: 2 * forward == group.len(),
            }
        }
    }
}

/// The corner table of the usable faces; counts the others in `report`.
fn usable_corners(mesh: &PolyMesh, report: &mut MeshReport) -> Corners {
    let vertex_count = mesh.vertex_count();
    let mut corners = Corners::from_faces(std::iter::empty());
    for face in mesh.faces.iter() {
        if face.iter().any(|&v| v as usize >= vertex_count) {
            report.out_of_range_faces += 1;
        } else if face.len() < 3 || has_repeated_vertex(face) {
            report.degenerate_faces += 1;
        } else if corners.face_count() >= u32::MAX as usize {
            report.out_of_range_faces += 1;
        } else {
            corners.push(face);
        }
    }
    corners
}

/// Number of usable faces whose vertex set equals an earlier face's.
fn count_duplicate_faces(corners: &Corners) -> usize {
    if corners.len() == 3 * corners.face_count() {
        let mut keys: Vec<[u32; 3]> = corners
            .vertex
            .chunks_exact(3)
            .map(|t| {
                let mut key = [t[0], t[1], t[2]];
                key.sort_unstable();
                key
            })
            .collect();
        keys.par_sort_unstable();
        return keys.windows(2).filter(|w| w[0] == w[1]).count();
    }
    let mut sorted = corners.vertex.clone();
    for f in 0..corners.face_count() {
        sorted[corners.start[f]..corners.start[f + 1]].sort_unstable();
    }
    let face_keys = |f: &u32| {
        let f = *f as usize;
        &sorted[corners.start[f]..corners.start[f + 1]]
    };
    let mut order: Vec<u32> = (0..corners.face_count() as u32).collect();
    order.par_sort_unstable_by(|a, b| face_keys(a).cmp(face_keys(b)));
    order
        .windows(2)
        .filter(|w| face_keys(&w[0]) == face_keys(&w[1]))
        .count()
}

/// Counts the fans at every vertex (the distinct corner groups standing there) and lists the
/// first `MAX_PINCHED_DETAILS` vertices with more than one.
fn count_fans(
    mesh: &PolyMesh,
    corners: &Corners,
    fans: &mut UnionFind,
    components: &mut Components,
    report: &mut MeshReport,
) {
    let mut root_seen = vec![false; corners.len()];
    let mut fans_at = vec![0u32; report.vertices];
    for c in 0..corners.len() {
        let root = fans.find(c);
        if !std::mem::replace(&mut root_seen[root], true) {
            let v = corners.vertex[c];
            fans_at[v as usize] += 1;
            if fans_at[v as usize] == 2 {
                report.nonmanifold_vertices += 1;
                components.of_vertex(v).nonmanifold_vertices += 1;
            }
        }
    }
    report.pinched_vertices = fans_at
        .iter()
        .enumerate()
        .filter(|(_, &f)| f >= 2)
        .take(MAX_PINCHED_DETAILS)
        .map(|(v, &fans)| PinchedVertex {
            vertex: v as u32,
            position: mesh.positions()[v].to_array(),
            fans,
        })
        .collect();
}

/// Connected components of the used vertices, with their running counts.
struct Components {
    /// Component of each vertex (`u32::MAX` for unused vertices).
    of: Vec<u32>,
    parts: Vec<ComponentReport>,
}

impl Components {
    /// Components of the vertices joined by the faces' edges, numbered by lowest vertex, with
    /// their vertex and face counts filled in.
    fn new(vertex_count: usize, corners: &Corners) -> Components {
        let mut joined = UnionFind::new(vertex_count);
        let mut used = vec![false; vertex_count];
        for c in 0..corners.len() {
            let (a, b) = corners.edge(c);
            joined.union(a as usize, b as usize);
            used[a as usize] = true;
        }
        let mut of = vec![u32::MAX; vertex_count];
        let mut parts = Vec::new();
        for v in 0..vertex_count {
            if !used[v] {
                continue;
            }
            let root = joined.find(v);
            if of[root] == u32::MAX {
                of[root] = parts.len() as u32;
                parts.push(ComponentReport {
                    first_vertex: v as u32,
                    ..ComponentReport::default()
                });
            }
            of[v] = of[root];
            parts[of[v] as usize].vertices += 1;
        }
        for f in 0..corners.face_count() {
            let v = corners.vertex[corners.start[f]];
            parts[of[v as usize] as usize].faces += 1;
        }
        Components { of, parts }
    }

    /// The component of a used vertex.
    fn of_vertex(&mut self, v: u32) -> &mut ComponentReport {
        &mut self.parts[self.of[v as usize] as usize]
    }

    /// Fills in Euler characteristics, genera and the totals of `report`.
    fn finish(self, report: &mut MeshReport) {
        let mut used = 0;
        let mut faces = 0;
        let mut genus_total = Some(0i64);
        report.components = self.parts.len();
        for mut part in self.parts {
            part.euler = part.vertices as i64 - part.edges as i64 + part.faces as i64;
            part.closed = part.boundary_edges == 0
                && part.nonmanifold_edges == 0
                && part.nonmanifold_vertices == 0;
            part.genus = (part.closed && part.inconsistent_edges == 0 && part.euler % 2 == 0)
                .then_some((2 - part.euler) / 2);
            genus_total = genus_total.zip(part.genus).map(|(a, b)| a + b);
            used += part.vertices;
            faces += part.faces;
            if report.component_details.len() < MAX_COMPONENT_DETAILS {
                report.component_details.push(part);
            }
        }
        report.isolated_vertices = report.vertices - used;
        report.euler = used as i64 - report.edges as i64 + faces as i64;
        report.genus = genus_total.filter(|_| faces > 0);
    }
}
