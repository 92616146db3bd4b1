//! Halfedge mesh and mesh checks on shapes built in code with known topology: Platonic
//! solids, an icosphere, tori, a plate with two holes, open grids, a Möbius strip and
//! non-manifold configurations; plus property tests on random soups and grids.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use glam::DVec3;
use proptest::prelude::*;

use octosurf::core::{FaceList, PolyMesh};
use octosurf::mesh::{
    check, mesh_area, mesh_volume, vertex_normals, EdgeId, FaceId, HalfedgeMesh, MeshReport,
    NonManifold, NormalWeighting, PinchedVertex, VertexId,
};

// ----- shapes -----

fn poly(positions: Vec<DVec3>, faces: &[Vec<u32>]) -> PolyMesh {
    let mut mesh = PolyMesh::from_triangles(positions, &[]);
    for f in faces {
        mesh.faces.push(f);
    }
    mesh
}

/// Orients every face of a convex solid around the origin outward.
fn orient_outward(positions: &[DVec3], faces: &mut [Vec<u32>]) {
    for f in faces.iter_mut() {
        let p: Vec<DVec3> = f.iter().map(|&v| positions[v as usize]).collect();
        let centroid = p.iter().copied().sum::<DVec3>() / p.len() as f64;
        if (p[1] - p[0]).cross(p[2] - p[0]).dot(centroid) < 0.0 {
            f.reverse();
        }
    }
}

/// The triangles of a convex solid whose edges all have length `edge`.
fn triangles_with_edge(positions: &[DVec3], edge: f64) -> Vec<Vec<u32>> {
    let n = positions.len() as u32;
    let close = |a: u32, b: u32| {
        (positions[a as usize].distance(positions[b as usize]) - edge).abs() < 1e-9
    };
    let mut faces = Vec::new();
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                if close(a, b) && close(b, c) && close(a, c) {
                    faces.push(vec![a, b, c]);
                }
            }
        }
    }
    orient_outward(positions, &mut faces);
    faces
}

fn tetrahedron() -> PolyMesh {
    let p = vec![
        DVec3::new(1.0, 1.0, 1.0),
        DVec3::new(1.0, -1.0, -1.0),
        DVec3::new(-1.0, 1.0, -1.0),
        DVec3::new(-1.0, -1.0, 1.0),
    ];
    let faces = triangles_with_edge(&p, 8f64.sqrt());
    poly(p, &faces)
}

fn icosahedron() -> PolyMesh {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut p = Vec::new();
    for a in [-1.0, 1.0] {
        for b in [-phi, phi] {
            p.push(DVec3::new(0.0, a, b));
            p.push(DVec3::new(a, b, 0.0));
            p.push(DVec3::new(b, 0.0, a));
        }
    }
    let faces = triangles_with_edge(&p, 2.0);
    poly(p, &faces)
}

/// The icosahedron subdivided `levels` times, projected to the unit sphere.
fn icosphere(levels: usize) -> PolyMesh {
    let ico = icosahedron();
    let mut positions: Vec<DVec3> = ico.positions().iter().map(|p| p.normalize()).collect();
    let mut triangles = ico.triangles().expect("triangles");
    for _ in 0..levels {
        let mut midpoints = BTreeMap::new();
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<DVec3>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let m = (positions[a as usize] + positions[b as usize]).normalize();
                positions.push(m);
                positions.len() as u32 - 1
            })
        };
        let mut finer = Vec::new();
        for [a, b, c] in triangles {
            let ab = midpoint(a, b, &mut positions);
            let bc = midpoint(b, c, &mut positions);
            let ca = midpoint(c, a, &mut positions);
            finer.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        triangles = finer;
    }
    PolyMesh::from_triangles(positions, &triangles)
}

fn unit_cube_quads() -> PolyMesh {
    let p = (0..8)
        .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
        .collect::<Vec<_>>();
    let faces = vec![
        vec![0, 2, 3, 1], // z = 0, facing -z
        vec![4, 5, 7, 6], // z = 1
        vec![0, 1, 5, 4], // y = 0
        vec![2, 6, 7, 3], // y = 1
        vec![0, 4, 6, 2], // x = 0
        vec![1, 3, 7, 5], // x = 1
    ];
    poly(p, &faces)
}

fn triangulate(mesh: &PolyMesh) -> PolyMesh {
    let mut faces = FaceList::new();
    for f in mesh.faces.iter() {
        for i in 1..f.len() - 1 {
            faces.push(&[f[0], f[i], f[i + 1]]);
        }
    }
    PolyMesh {
        faces,
        ..mesh.clone()
    }
}

/// A parametric torus (radii `big`, `small`) as an `n` by `m` grid of triangles.
fn torus(n: u32, m: u32, big: f64, small: f64) -> PolyMesh {
    let mut p = Vec::new();
    for i in 0..n {
        for j in 0..m {
            let (u, v) = (
                2.0 * PI * i as f64 / n as f64,
                2.0 * PI * j as f64 / m as f64,
            );
            let ring = big + small * v.cos();
            p.push(DVec3::new(ring * u.cos(), ring * u.sin(), small * v.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % n) * m + (j % m);
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..m {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            triangles.extend([[a, b, c], [a, c, d]]);
        }
    }
    PolyMesh::from_triangles(p, &triangles)
}

/// The outer surface of a set of unit voxels, as outward quads with welded corners.
fn voxel_surface(cells: &[[i32; 3]]) -> PolyMesh {
    let filled: std::collections::BTreeSet<[i32; 3]> = cells.iter().copied().collect();
    let mut ids = BTreeMap::new();
    let mut positions = Vec::new();
    let mut corner = |c: [i32; 3]| -> u32 {
        *ids.entry(c).or_insert_with(|| {
            positions.push(DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64));
            positions.len() as u32 - 1
        })
    };
    let mut faces = Vec::new();
    for &cell in &filled {
        for axis in 0..3 {
            let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
            for positive in [false, true] {
                let mut neighbour = cell;
                neighbour[axis] += if positive { 1 } else { -1 };
                if filled.contains(&neighbour) {
                    continue;
                }
                let mut base = cell;
                base[axis] += i32::from(positive);
                let step = |db: i32, dc: i32| {
                    let mut q = base;
                    q[b] += db;
                    q[c] += dc;
                    q
                };
                let mut quad: Vec<u32> = [step(0, 0), step(1, 0), step(1, 1), step(0, 1)]
                    .into_iter()
                    .map(&mut corner)
                    .collect();
                if !positive {
                    quad.reverse();
                }
                faces.push(quad);
            }
        }
    }
    poly(positions, &faces)
}

/// Cells of a one-voxel-thick `w` by `h` plate without the `holes`.
fn plate(w: i32, h: i32, holes: &[[i32; 2]]) -> Vec<[i32; 3]> {
    let mut cells = Vec::new();
    for x in 0..w {
        for y in 0..h {
            if !holes.contains(&[x, y]) {
                cells.push([x, y, 0]);
            }
        }
    }
    cells
}

/// A flat `w` by `h` grid of unit quads in the plane z = 0, without the quads in `holes`.
fn grid(w: u32, h: u32, holes: &[[u32; 2]]) -> PolyMesh {
    let mut p = Vec::new();
    for y in 0..=h {
        for x in 0..=w {
            p.push(DVec3::new(x as f64, y as f64, 0.0));
        }
    }
    let id = |x: u32, y: u32| y * (w + 1) + x;
    let mut faces = Vec::new();
    for y in 0..h {
        for x in 0..w {
            if !holes.contains(&[x, y]) {
                faces.push(vec![id(x, y), id(x + 1, y), id(x + 1, y + 1), id(x, y + 1)]);
            }
        }
    }
    poly(p, &faces)
}

/// A Möbius strip of `n` quads: the last quad joins the first with its sides swapped.
fn mobius(n: u32) -> PolyMesh {
    let mut p = Vec::new();
    for i in 0..n {
        let u = 2.0 * PI * i as f64 / n as f64;
        for side in [-0.3, 0.3] {
            let r = 1.0 + side * (u / 2.0).cos();
            p.push(DVec3::new(r * u.cos(), r * u.sin(), side * (u / 2.0).sin()));
        }
    }
    let id = |i: u32, side: u32| 2 * i + side;
    let mut faces: Vec<Vec<u32>> = (0..n - 1)
        .map(|i| vec![id(i, 0), id(i + 1, 0), id(i + 1, 1), id(i, 1)])
        .collect();
    faces.push(vec![id(n - 1, 0), id(0, 1), id(0, 0), id(n - 1, 1)]);
    poly(p, &faces)
}

// ----- assertions -----

/// Checks the report of a closed, manifold, oriented mesh with the given counts.
fn assert_closed(report: &MeshReport, v: usize, e: usize, f: usize, genus: i64) {
    assert_eq!(
        (report.vertices, report.edges, report.faces),
        (v, e, f),
        "{report:?}"
    );
    assert_eq!(report.euler, v as i64 - e as i64 + f as i64);
    assert_eq!(report.euler, 2 - 2 * genus);
    assert_eq!(report.genus, Some(genus));
    assert_eq!(report.boundary_edges, 0);
    assert_eq!(report.nonmanifold_edges, 0);
    assert_eq!(report.nonmanifold_vertices, 0);
    assert_eq!(report.components, 1);
    assert!(report.watertight && report.oriented, "{report:?}");
}

/// Builds the halfedge mesh refusing non-manifold input, validates it and checks that it
/// gives back the same faces.
fn build_exact(mesh: &PolyMesh) -> HalfedgeMesh {
    let (he, report) = HalfedgeMesh::from_poly(mesh, NonManifold::Refuse).expect("manifold");
    he.validate().expect("valid halfedge mesh");
    assert!(report.is_manifold() && report.dropped_faces.is_empty());
    assert_eq!(he.to_poly().faces, mesh.faces);
    he
}

/// The report of a manifold mesh must agree with its halfedge structure.
fn assert_report_matches_halfedges(report: &MeshReport, he: &HalfedgeMesh) {
    assert_eq!(report.edges, he.edge_count());
    assert_eq!(report.faces, he.face_count());
    let boundary = he.edges().filter(|&e| he.is_boundary_edge(e)).count();
    assert_eq!(report.boundary_edges, boundary);
}

// ----- closed shapes -----

#[test]
fn tetrahedron_is_an_oriented_sphere_with_exact_area_and_volume() {
    let mesh = tetrahedron();
    let report = check(&mesh);
    assert_closed(&report, 4, 6, 4, 0);
    assert!((report.area - 8.0 * 3f64.sqrt()).abs() < 1e-12);
    assert!((report.volume.expect("closed") - 8.0 / 3.0).abs() < 1e-12);
    let he = build_exact(&mesh);
    assert_report_matches_halfedges(&report, &he);
    assert!(he.vertices().all(|v| he.vertex_degree(v) == 3));
}

#[test]
fn unit_cube_as_quads_and_as_triangles_has_volume_one() {
    let quads = unit_cube_quads();
    let report = check(&quads);
    assert_closed(&report, 8, 12, 6, 0);
    assert!((report.volume.expect("closed") - 1.0).abs() < 1e-12);
    assert!((report.area - 6.0).abs() < 1e-12);
    let he = build_exact(&quads);
    assert!(he.faces().all(|f| he.face_degree(f) == 4));
    assert!((he.volume() - 1.0).abs() < 1e-12);

    let triangles = triangulate(&quads);
    let report = check(&triangles);
    assert_closed(&report, 8, 18, 12, 0);
    assert!((mesh_volume(&triangles) - 1.0).abs() < 1e-12);
    assert!((mesh_area(&triangles) - 6.0).abs() < 1e-12);
    build_exact(&triangles);
}

#[test]
fn icosahedron_has_twelve_vertices_of_degree_five() {
    let mesh = icosahedron();
    let report = check(&mesh);
    assert_closed(&report, 12, 30, 20, 0);
    let he = build_exact(&mesh);
    assert!(he.vertices().all(|v| he.vertex_degree(v) == 5));
    assert!(he.vertices().all(|v| !he.is_boundary_vertex(v)));
    assert!(he.boundary_loops().is_empty());
}

#[test]
fn icosphere_volume_and_area_approach_the_unit_ball() {
    let mesh = icosphere(3);
    let report = check(&mesh);
    assert_closed(&report, 642, 1920, 1280, 0);
    let volume = report.volume.expect("closed");
    let ball = 4.0 / 3.0 * PI;
    assert!(volume < ball && volume > 0.98 * ball, "volume {volume}");
    assert!(report.area < 4.0 * PI && report.area > 0.98 * 4.0 * PI);
}

#[test]
fn area_and_angle_weighted_normals_of_a_sphere_point_outward() {
    let mesh = icosphere(2);
    for weighting in [NormalWeighting::Area, NormalWeighting::Angle] {
        let normals = vertex_normals(&mesh, weighting);
        for (n, p) in normals.iter().zip(mesh.positions()) {
            assert!((n.length() - 1.0).abs() < 1e-12);
            assert!(n.dot(*p) > 0.99, "{weighting:?}: normal {n} at {p}");
        }
    }
    let he = build_exact(&mesh);
    let normals = he.vertex_normals(NormalWeighting::Area);
    assert!(normals
        .iter()
        .zip(he.positions())
        .all(|(n, p)| n.dot(*p) > 0.99));
    let f = FaceId(0);
    let centroid = he.face_points(f).iter().copied().sum::<DVec3>() / 3.0;
    assert!(he.face_normal(f).dot(centroid.normalize()) > 0.99);
}

#[test]
fn torus_grid_has_genus_one_and_its_volume() {
    let mesh = torus(24, 12, 2.0, 0.5);
    let report = check(&mesh);
    assert_closed(&report, 288, 864, 576, 1);
    let he = build_exact(&mesh);
    assert_report_matches_halfedges(&report, &he);
    assert!(he.vertices().all(|v| he.vertex_degree(v) == 6));

    // Inscribed in the true torus, a fine grid has a little less than 2 pi^2 R r^2.
    let exact = 2.0 * PI * PI * 2.0 * 0.25;
    let volume = check(&torus(64, 32, 2.0, 0.5)).volume.expect("closed");
    assert!(
        volume < exact && volume > 0.99 * exact,
        "volume {volume} vs {exact}"
    );
}

#[test]
fn voxel_ring_has_genus_one_and_plate_with_two_holes_genus_two() {
    let ring = voxel_surface(&plate(3, 3, &[[1, 1]]));
    let report = check(&ring);
    assert_eq!(report.genus, Some(1), "{report:?}");
    assert_eq!(report.euler, 0);
    assert!(report.watertight && report.oriented);
    assert!((report.volume.expect("closed") - 8.0).abs() < 1e-12);
    build_exact(&ring);

    let double = voxel_surface(&plate(3, 5, &[[1, 1], [1, 3]]));
    let report = check(&double);
    assert_eq!(report.euler, -2);
    assert_eq!(report.genus, Some(2));
    assert!(report.watertight && report.oriented);
    assert!((report.volume.expect("closed") - 13.0).abs() < 1e-12);
    let he = build_exact(&triangulate(&double));
    assert_eq!(
        he.vertex_count() as i64 - he.edge_count() as i64 + he.face_count() as i64,
        -2
    );
    assert_eq!(check(&he.to_poly()).genus, Some(2));
}

#[test]
fn two_separate_spheres_and_a_torus_add_up_their_genera() {
    let mut mesh = tetrahedron();
    let torus = torus(8, 6, 3.0, 1.0);
    mesh.vertices.extend_from(&torus.vertices);
    mesh.faces.extend_from(&torus.faces, 4);
    let cube = unit_cube_quads();
    let offset = mesh.vertex_count() as u32;
    mesh.vertices.extend_from(&cube.vertices);
    mesh.faces.extend_from(&cube.faces, offset);
    let report = check(&mesh);
    assert_eq!(report.components, 3);
    assert_eq!(report.euler, 4, "two spheres (2 + 2) and a torus (0)");
    assert_eq!(report.genus, Some(1));
    let genera: Vec<_> = report.component_details.iter().map(|c| c.genus).collect();
    assert_eq!(genera, [Some(0), Some(1), Some(0)]);
}

// ----- open shapes -----

#[test]
fn open_square_is_a_disc_with_one_boundary_loop() {
    let mesh = grid(2, 2, &[]);
    let report = check(&mesh);
    assert_eq!((report.vertices, report.edges, report.faces), (9, 12, 4));
    assert_eq!(report.euler, 1);
    assert_eq!(report.boundary_edges, 8);
    assert_eq!(report.genus, None);
    assert!(!report.watertight && report.oriented);
    assert_eq!(report.volume, None);
    let he = build_exact(&mesh);
    let loops = he.boundary_loops();
    assert_eq!(loops.len(), 1);
    assert_eq!(loops[0].len(), 8);
    let centre = VertexId(4);
    assert!(!he.is_boundary_vertex(centre));
    assert_eq!(he.vertex_degree(centre), 4);
    assert_eq!(
        he.vertices().filter(|&v| he.is_boundary_vertex(v)).count(),
        8
    );
}

#[test]
fn square_with_a_hole_has_two_boundary_loops_of_twelve_and_four() {
    let mesh = grid(3, 3, &[[1, 1]]);
    let report = check(&mesh);
    assert_eq!((report.vertices, report.edges, report.faces), (16, 24, 8));
    assert_eq!(report.euler, 0);
    assert_eq!(report.boundary_edges, 16);
    let he = build_exact(&mesh);
    let mut lengths: Vec<usize> = he.boundary_loops().iter().map(Vec::len).collect();
    lengths.sort_unstable();
    assert_eq!(lengths, [4, 12]);
    for boundary in he.boundary_loops() {
        for pair in boundary.windows(2) {
            assert_eq!(he.target(pair[0]), he.origin(pair[1]));
            assert_eq!(he.face(pair[0]), None);
        }
    }
    // The hole's loop runs around the unit square [1, 2]^2.
    let hole = he
        .boundary_loops()
        .into_iter()
        .find(|l| l.len() == 4)
        .expect("hole");
    let mut corners: Vec<u32> = hole.iter().map(|&h| he.origin(h).0).collect();
    corners.sort_unstable();
    assert_eq!(corners, [5, 6, 9, 10]);
}

/// A hexagonal fan around vertex 0: faces (0, i, i + 1) for i in 1..=5, closed by (0, 6, 1)
/// when `closed`.
fn hexagon_fan(closed: bool) -> PolyMesh {
    let mut p = vec![DVec3::ZERO];
    for i in 0..6 {
        let a = PI / 3.0 * i as f64;
        p.push(DVec3::new(a.cos(), a.sin(), 0.0));
    }
    let mut triangles: Vec<[u32; 3]> = (1..6).map(|i| [0, i, i + 1]).collect();
    if closed {
        triangles.push([0, 6, 1]);
    }
    PolyMesh::from_triangles(p, &triangles)
}

/// True when `ring` is a rotation of `expected`.
fn is_rotation(ring: &[u32], expected: &[u32]) -> bool {
    ring.len() == expected.len()
        && (0..ring.len()).any(|k| ring.iter().cycle().skip(k).take(ring.len()).eq(expected))
}

#[test]
fn one_ring_of_an_interior_vertex_runs_counter_clockwise() {
    let he = build_exact(&hexagon_fan(true));
    let ring: Vec<u32> = he.neighbors(VertexId(0)).map(|v| v.0).collect();
    assert!(is_rotation(&ring, &[1, 2, 3, 4, 5, 6]), "{ring:?}");
    let faces: Vec<FaceId> = he.vertex_faces(VertexId(0)).collect();
    assert_eq!(faces.len(), 6);
    for (h, f) in he.outgoing(VertexId(0)).zip(&faces) {
        assert_eq!(he.origin(h), VertexId(0));
        assert_eq!(he.face(h), Some(*f));
    }
    // Rim vertex 3 sits at (-1, 0): its boundary halfedge (to 2) comes first, then the ring
    // turns counter-clockwise across the outside to 4, then to the centre.
    let rim: Vec<u32> = he.neighbors(VertexId(3)).map(|v| v.0).collect();
    assert_eq!(rim, [2, 4, 0]);
}

#[test]
fn one_ring_of_a_boundary_vertex_starts_at_the_gap_and_sweeps_every_face() {
    let he = build_exact(&hexagon_fan(false));
    let v = VertexId(0);
    assert!(he.is_boundary_vertex(v));
    let outgoing: Vec<_> = he.outgoing(v).collect();
    assert_eq!(he.face(outgoing[0]), None);
    let ring: Vec<u32> = outgoing.iter().map(|&h| he.target(h).0).collect();
    assert_eq!(ring, [6, 1, 2, 3, 4, 5]);
    let faces: Vec<u32> = he.vertex_faces(v).map(|f| f.0).collect();
    assert_eq!(faces, [0, 1, 2, 3, 4]);
    let face_loop: Vec<u32> = he.face_vertices(FaceId(2)).map(|v| v.0).collect();
    assert_eq!(face_loop, [0, 3, 4]);
    let loops = he.boundary_loops();
    assert_eq!(loops.len(), 1);
    assert_eq!(loops[0].len(), 7);
}

#[test]
fn navigation_identities_hold_on_every_halfedge() {
    let he = build_exact(&torus(6, 5, 2.0, 0.7));
    for h in he.halfedges() {
        assert_eq!(he.twin(he.twin(h)), h);
        assert_eq!(he.twin(h).0, h.0 ^ 1);
        assert_eq!(he.prev(he.next(h)), h);
        assert_eq!(he.origin(he.next(h)), he.target(h));
        assert_eq!(he.origin(he.twin(h)), he.target(h));
        assert_eq!(he.edge(h), he.edge(he.twin(h)));
        assert_eq!(he.find_halfedge(he.origin(h), he.target(h)), Some(h));
    }
}

// ----- non-orientable and non-manifold input -----

#[test]
fn mobius_strip_is_manifold_but_not_oriented() {
    let mesh = mobius(8);
    let report = check(&mesh);
    assert_eq!((report.vertices, report.edges, report.faces), (16, 24, 8));
    assert_eq!(report.euler, 0);
    assert_eq!(report.boundary_edges, 16);
    assert_eq!(report.nonmanifold_edges + report.nonmanifold_vertices, 0);
    assert!(!report.oriented);
    assert_eq!(report.inconsistent_edges, 1);
    assert_eq!(report.genus, None);

    let refused = HalfedgeMesh::from_poly(&mesh, NonManifold::Refuse).expect_err("refused");
    assert!(refused.to_string().contains("same direction"), "{refused}");
    let (he, built) = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect("split");
    he.validate().expect("valid");
    assert_eq!(built.inconsistent_edges, [[0, 1]]);
    assert_eq!(he.vertex_count(), 18);
    let cut = check(&he.to_poly());
    assert!(cut.oriented && cut.nonmanifold_vertices == 0);
    assert_eq!(cut.euler, 1, "cut open, the strip is a disc");
    assert_eq!(he.boundary_loops().len(), 1);
}

#[test]
fn two_cubes_sharing_a_vertex_are_split_into_two_spheres() {
    let mut cells = voxel_surface(&[[0, 0, 0], [1, 1, 1]]);
    let report = check(&cells);
    assert_eq!(report.vertices, 15);
    assert_eq!(report.nonmanifold_vertices, 1);
    assert_eq!(report.nonmanifold_edges, 0);
    assert_eq!(report.components, 1);
    assert_eq!(report.euler, 15 - 24 + 12);
    assert!(!report.watertight);
    assert_eq!(report.genus, None);
    let corner = (0..15u32)
        .find(|&v| cells.positions()[v as usize] == DVec3::ONE)
        .expect("shared corner");
    assert_eq!(
        report.pinched_vertices,
        [PinchedVertex {
            vertex: corner,
            position: [1.0, 1.0, 1.0],
            fans: 2
        }]
    );

    let shared = (0..15u32)
        .find(|&v| cells.positions()[v as usize] == DVec3::ONE)
        .expect("shared corner");
    let refused = HalfedgeMesh::from_poly(&cells, NonManifold::Refuse).expect_err("refused");
    assert!(
        refused
            .to_string()
            .contains(&format!("more than one fan: {shared}")),
        "{refused}"
    );
    let (he, built) = HalfedgeMesh::from_poly(&cells, NonManifold::Split).expect("split");
    he.validate().expect("valid");
    assert_eq!(he.vertex_count(), 16);
    assert_eq!(built.nonmanifold_vertices, [shared]);
    assert_eq!(built.split_vertices, [(shared, VertexId(15))]);
    assert_eq!(he.position(VertexId(15)), DVec3::ONE);
    let split = check(&he.to_poly());
    assert_eq!(split.components, 2);
    assert_eq!(split.euler, 4);
    assert_eq!(split.genus, Some(0));
    assert!(split.watertight && split.oriented);
    cells.faces.clear();
    assert_eq!(check(&cells).isolated_vertices, 15);
}

/// Two open squares that touch at one corner (as the sheets of a fused scan meet where its
/// observed part ends): `check` names the pinch, and `split_nonmanifold` gives each sheet its
/// own copy of the vertex, leaving an open, oriented, manifold mesh of two components.
#[test]
fn open_sheets_touching_at_a_corner_are_named_and_split_apart() {
    let p = vec![
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::Y,
        DVec3::new(2.0, 1.0, 0.5),
        DVec3::new(2.0, 2.0, 0.5),
        DVec3::new(1.0, 2.0, 0.5),
    ];
    let mut mesh = PolyMesh::from_triangles(p, &[[0, 1, 2], [0, 2, 3], [2, 4, 5], [2, 5, 6]]);
    let report = check(&mesh);
    assert_eq!(report.nonmanifold_vertices, 1);
    assert_eq!(report.components, 1);
    assert_eq!(report.pinched_vertices.len(), 1);
    assert_eq!(report.pinched_vertices[0].vertex, 2);
    assert_eq!(report.pinched_vertices[0].fans, 2);
    assert_eq!(octosurf::mesh::split_nonmanifold(&mut mesh), 1);
    let split = check(&mesh);
    assert_eq!(split.nonmanifold_vertices + split.nonmanifold_edges, 0);
    assert!(split.pinched_vertices.is_empty());
    assert!(split.oriented && !split.watertight);
    assert_eq!(split.components, 2);
    assert_eq!(split.boundary_edges, 8);
    assert_eq!(mesh.positions()[7], DVec3::new(1.0, 1.0, 0.0));
}

#[test]
fn check_cli_lists_the_pinched_vertices() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("cubes.ply");
    octosurf::io::write_mesh(
        &path,
        &voxel_surface(&[[0, 0, 0], [1, 1, 1]]),
        &Default::default(),
    )
    .expect("write PLY");
    let output = crate::common::octosurf(&["check", path.to_str().expect("utf-8")]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{text}");
    assert!(
        text.contains("pinched vertex ") && text.contains(" at (1, 1, 1): 2 fans"),
        "{text}"
    );
    let output = crate::common::octosurf(&["check", "--json", path.to_str().expect("utf-8")]);
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).expect("one JSON object");
    let pinched = json["pinched_vertices"].as_array().expect("a list");
    assert_eq!(pinched.len(), 1);
    assert_eq!(pinched[0]["fans"], 2);
    assert_eq!(pinched[0]["position"], serde_json::json!([1.0, 1.0, 1.0]));
}

#[test]
fn three_triangles_on_one_edge_are_refused_by_name_and_split() {
    let p = vec![
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(0.5, 1.0, 0.0),
        DVec3::new(0.5, -1.0, 0.0),
        DVec3::new(0.5, 0.0, 1.0),
    ];
    let mesh = PolyMesh::from_triangles(p, &[[0, 1, 2], [1, 0, 3], [0, 1, 4]]);
    let report = check(&mesh);
    assert_eq!(report.edges, 7);
    assert_eq!(report.nonmanifold_edges, 1);
    assert_eq!(report.boundary_edges, 6);
    assert!(!report.watertight);

    let refused = HalfedgeMesh::from_poly(&mesh, NonManifold::Refuse).expect_err("refused");
    let message = refused.to_string();
    assert!(
        message.contains("shared by more than two faces: (0, 1)"),
        "{message}"
    );
    let (he, built) = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect("split");
    he.validate().expect("valid");
    assert_eq!(built.nonmanifold_edges, [[0, 1]]);
    assert_eq!(he.face_count(), 3);
    let split = check(&he.to_poly());
    assert_eq!(split.nonmanifold_edges + split.nonmanifold_vertices, 0);
    assert!(split.oriented);
}

#[test]
fn a_flipped_face_makes_a_closed_cube_unoriented() {
    let mut triangles = triangulate(&unit_cube_quads())
        .triangles()
        .expect("triangles");
    triangles[0].reverse();
    let mesh = PolyMesh::from_triangles(unit_cube_quads().positions().to_vec(), &triangles);
    let report = check(&mesh);
    assert!(report.watertight);
    assert!(!report.oriented);
    assert_eq!(report.inconsistent_edges, 3);
    assert_eq!(report.genus, None);
    assert_eq!(report.volume, None);
    assert!(HalfedgeMesh::from_poly(&mesh, NonManifold::Refuse).is_err());
    let (he, _) = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect("split");
    he.validate().expect("valid");
    assert!(check(&he.to_poly()).oriented);
}

#[test]
fn degenerate_duplicate_and_out_of_range_faces_are_counted() {
    let mut mesh = tetrahedron();
    mesh.faces.push(&[0, 1, 1]);
    mesh.faces.push(&[2, 3]);
    let first = mesh.faces.face(0).to_vec();
    mesh.faces.push(&[first[1], first[2], first[0]]);
    let report = check(&mesh);
    assert_eq!(report.degenerate_faces, 2);
    assert_eq!(report.duplicate_faces, 1);
    assert!(
        !report.oriented,
        "a duplicate face traverses its edges twice the same way"
    );

    let (he, built) = HalfedgeMesh::from_poly(&tetrahedron_with_degenerates(), NonManifold::Refuse)
        .expect("degenerate faces are dropped, not refused");
    assert_eq!(built.dropped_faces, [4, 5]);
    assert_eq!(he.face_count(), 4);
    he.validate().expect("valid");

    mesh.faces.push(&[0, 1, 99]);
    assert_eq!(check(&mesh).out_of_range_faces, 1);
    let error = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect_err("out of range");
    assert!(error.to_string().contains("vertex 99"), "{error}");
}

fn tetrahedron_with_degenerates() -> PolyMesh {
    let mut mesh = tetrahedron();
    mesh.faces.push(&[0, 1, 1]);
    mesh.faces.push(&[2, 3]);
    mesh
}

#[test]
fn an_empty_mesh_checks_without_faces() {
    let report = check(&PolyMesh::default());
    assert_eq!((report.vertices, report.faces, report.edges), (0, 0, 0));
    assert!(!report.watertight);
    assert_eq!(report.genus, None);
    assert_eq!(report.components, 0);
}

// ----- editing -----

#[test]
fn flipping_the_diagonal_of_a_square_keeps_the_mesh_valid() {
    let p = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
    let mesh = PolyMesh::from_triangles(p, &[[0, 1, 2], [0, 2, 3]]);
    let mut he = build_exact(&mesh);
    let diagonal = he
        .find_halfedge(VertexId(0), VertexId(2))
        .expect("diagonal")
        .edge();
    he.flip_edge(diagonal).expect("flippable");
    he.validate().expect("valid after flip");
    assert!(he.find_halfedge(VertexId(0), VertexId(2)).is_none());
    assert!(he.find_halfedge(VertexId(1), VertexId(3)).is_some());
    let flipped = he.to_poly();
    let report = check(&flipped);
    assert_eq!(
        (report.edges, report.boundary_edges, report.faces),
        (5, 4, 2)
    );
    assert!(report.oriented);
    assert!((mesh_area(&flipped) - 1.0).abs() < 1e-12);
    assert!(he.faces().all(|f| he.face_normal(f).z > 0.99));
    he.flip_edge(diagonal).expect("flips back");
    he.validate().expect("valid");
    assert!(he.find_halfedge(VertexId(0), VertexId(2)).is_some());

    let boundary = he
        .edges()
        .find(|&e| he.is_boundary_edge(e))
        .expect("boundary");
    assert!(he.flip_edge(boundary).is_err());
    assert!(he.flip_edge(EdgeId(99)).is_err());
}

#[test]
fn flips_on_a_closed_mesh_keep_euler_and_refuse_duplicate_edges() {
    let mut he = build_exact(&icosphere(1));
    let mut flipped = 0;
    for e in he.edges().step_by(7).collect::<Vec<_>>() {
        if he.flip_edge(e).is_ok() {
            flipped += 1;
        }
        he.validate().expect("valid");
    }
    assert!(flipped > 0);
    assert_closed(&check(&he.to_poly()), 42, 120, 80, 0);

    // In a tetrahedron the two far vertices of every edge are already joined.
    let mut tet = build_exact(&tetrahedron());
    assert!(tet.flip_edge(EdgeId(0)).is_err());
    tet.validate().expect("untouched");
}

// ----- properties -----

fn soup_strategy() -> impl Strategy<Value = PolyMesh> {
    (1usize..12).prop_flat_map(|n| {
        let face = prop::collection::vec(0..n as u32, 1..6);
        prop::collection::vec(face, 0..30).prop_map(move |faces| {
            let positions = (0..n)
                .map(|i| DVec3::new(i as f64, (i * i % 7) as f64, (i % 3) as f64))
                .collect();
            poly(positions, &faces)
        })
    })
}

/// A `w` by `h` grid of triangles with some removed.
fn holey_grid_strategy() -> impl Strategy<Value = PolyMesh> {
    (1u32..6, 1u32..6).prop_flat_map(|(w, h)| {
        prop::collection::vec(any::<bool>(), (2 * w * h) as usize).prop_map(move |keep| {
            let grid = triangulate(&grid(w, h, &[]));
            let triangles: Vec<[u32; 3]> = grid
                .triangles()
                .expect("triangles")
                .into_iter()
                .zip(&keep)
                .filter_map(|(t, &k)| k.then_some(t))
                .collect();
            PolyMesh::from_triangles(grid.positions().to_vec(), &triangles)
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_soups_check_and_split_into_valid_manifolds(mesh in soup_strategy()) {
        let report = check(&mesh);
        prop_assert_eq!(report.faces, mesh.face_count());
        prop_assert!(report.boundary_edges + report.nonmanifold_edges <= report.edges);
        let (he, built) = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect("split");
        prop_assert!(he.validate().is_ok(), "{:?}", he.validate());
        prop_assert_eq!(built.dropped_faces.len(), report.degenerate_faces);
        prop_assert_eq!(built.nonmanifold_edges.len(), report.nonmanifold_edges);
        let after = check(&he.to_poly());
        prop_assert_eq!(after.nonmanifold_edges, 0);
        prop_assert_eq!(after.nonmanifold_vertices, 0);
        prop_assert!(after.oriented);
        prop_assert_eq!(after.edges, he.edge_count());
        prop_assert_eq!(after.faces, report.faces - report.degenerate_faces);

        let mut broken = mesh.clone();
        broken.faces.push(&[0, mesh.vertex_count() as u32, 0]);
        prop_assert_eq!(check(&broken).out_of_range_faces, 1);
        prop_assert!(HalfedgeMesh::from_poly(&broken, NonManifold::Split).is_err());
    }

    #[test]
    fn manifold_grids_round_trip_through_halfedges(mesh in holey_grid_strategy()) {
        let report = check(&mesh);
        let refused = HalfedgeMesh::from_poly(&mesh, NonManifold::Refuse);
        if report.nonmanifold_vertices == 0 {
            let (he, _) = refused.expect("manifold grid builds");
            prop_assert!(he.validate().is_ok());
            prop_assert_eq!(&he.to_poly().faces, &mesh.faces);
            prop_assert_eq!(he.edge_count(), report.edges);
            let boundary: usize = he.boundary_loops().iter().map(Vec::len).sum();
            prop_assert_eq!(boundary, report.boundary_edges);
        } else {
            prop_assert!(refused.is_err());
            let (he, built) = HalfedgeMesh::from_poly(&mesh, NonManifold::Split).expect("split");
            prop_assert!(he.validate().is_ok());
            prop_assert_eq!(built.nonmanifold_vertices.len(), report.nonmanifold_vertices);
            prop_assert_eq!(&he.to_poly().faces.len(), &mesh.faces.len());
        }
    }
}

// ----- the CLI -----

#[test]
fn check_cli_fails_only_when_the_file_cannot_be_read() {
    let dir = tempfile::tempdir().expect("temp dir");
    let missing = dir.path().join("missing.ply");
    let output = crate::common::octosurf(&["check", missing.to_str().expect("utf-8")]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("missing.ply"), "{stderr}");
}

#[test]
fn check_cli_prints_one_json_object_with_the_documented_keys() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("torus.ply");
    octosurf::io::write_mesh(&path, &torus(12, 8, 2.0, 0.5), &Default::default())
        .expect("write PLY");
    let output = crate::common::octosurf(&["check", "--json", path.to_str().expect("utf-8")]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).expect("one JSON object");
    for key in [
        "vertices",
        "faces",
        "edges",
        "boundary_edges",
        "nonmanifold_edges",
        "nonmanifold_vertices",
        "pinched_vertices",
        "components",
        "euler",
        "genus",
        "watertight",
        "oriented",
    ] {
        assert!(json.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(json["vertices"], 96);
    assert_eq!(json["edges"], 288);
    assert_eq!(json["euler"], 0);
    assert_eq!(json["genus"], 1);
    assert_eq!(json["watertight"], true);

    let mut open = torus(12, 8, 2.0, 0.5);
    let mut triangles = open.triangles().expect("triangles");
    triangles.pop();
    open.faces = FaceList::from_triangles(&triangles);
    let open_path = dir.path().join("open.ply");
    octosurf::io::write_mesh(&open_path, &open, &Default::default()).expect("write PLY");
    let output = crate::common::octosurf(&["check", open_path.to_str().expect("utf-8")]);
    assert!(output.status.success(), "a bad mesh still exits 0");
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(text.contains("boundary edges:       3"), "{text}");
}

#[test]
fn splitting_interior_and_boundary_edges_keeps_the_mesh_valid() {
    let p = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
    let mesh = PolyMesh::from_triangles(p, &[[0, 1, 2], [0, 2, 3]]);
    let mut he = build_exact(&mesh);
    let diagonal = he
        .find_halfedge(VertexId(0), VertexId(2))
        .expect("diagonal")
        .edge();
    let m = he
        .split_edge(diagonal, DVec3::new(0.5, 0.5, 0.0))
        .expect("split");
    he.validate().expect("valid after interior split");
    assert_eq!(m, VertexId(4));
    assert_eq!(
        (he.vertex_count(), he.edge_count(), he.face_count()),
        (5, 8, 4)
    );
    assert!(!he.is_boundary_vertex(m));
    let mut ring: Vec<u32> = he.neighbors(m).map(|v| v.0).collect();
    ring.sort_unstable();
    assert_eq!(ring, [0, 1, 2, 3]);

    let bottom = he
        .find_halfedge(VertexId(0), VertexId(1))
        .expect("bottom")
        .edge();
    let b = he
        .split_edge(bottom, DVec3::new(0.5, 0.0, 0.0))
        .expect("split");
    he.validate().expect("valid after boundary split");
    assert!(he.is_boundary_vertex(b));
    assert_eq!(he.vertex_degree(b), 3);
    assert_eq!(he.boundary_loops()[0].len(), 5);
    let report = check(&he.to_poly());
    assert_eq!(report.euler, 1);
    assert!(report.oriented && report.nonmanifold_vertices == 0);
    assert!((he.area() - 1.0).abs() < 1e-12);
    assert!(he.faces().all(|f| he.face_normal(f).z > 0.99));
}

#[test]
fn splitting_faces_of_a_closed_mesh_keeps_it_a_sphere() {
    let mut he = build_exact(&unit_cube_quads());
    for f in 0..6 {
        let centre = he.face_points(FaceId(f)).iter().copied().sum::<DVec3>() / 4.0;
        he.split_face(FaceId(f), centre).expect("split");
        he.validate().expect("valid");
    }
    assert_eq!((he.vertex_count(), he.face_count()), (14, 24));
    assert!((he.volume() - 1.0).abs() < 1e-12);
    assert_closed(&check(&he.to_poly()), 14, 36, 24, 0);
    let mut tet = build_exact(&tetrahedron());
    let e = EdgeId(2);
    let mid = {
        let [h, _] = e.halfedges();
        (tet.position(tet.origin(h)) + tet.position(tet.target(h))) / 2.0
    };
    tet.split_edge(e, mid).expect("split");
    tet.validate().expect("valid");
    assert_closed(&check(&tet.to_poly()), 5, 9, 6, 0);
    assert!((tet.volume() - 8.0 / 3.0).abs() < 1e-12);
    assert!(build_exact(&unit_cube_quads())
        .split_edge(EdgeId(0), DVec3::ZERO)
        .is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn random_edits_keep_a_sphere_a_sphere(ops in prop::collection::vec((0u8..3, any::<u32>()), 1..40)) {
        let mut he = build_exact(&icosphere(1));
        let mut open = build_exact(&grid(3, 2, &[]));
        for (op, pick) in ops {
            for mesh in [&mut he, &mut open] {
                let e = EdgeId(pick % mesh.edge_count() as u32);
                let f = FaceId(pick % mesh.face_count() as u32);
                let midpoint = {
                    let h = e.halfedge();
                    (mesh.position(mesh.origin(h)) + mesh.position(mesh.target(h))) / 2.0
                };
                let outcome = match op {
                    0 => mesh.flip_edge(e).map(|_| ()),
                    1 => mesh.split_edge(e, midpoint).map(|_| ()),
                    _ => mesh.split_face(f, DVec3::ZERO).map(|_| ()),
                };
                prop_assert!(mesh.validate().is_ok(), "{:?} after op {}: {:?}", mesh.validate(), op, outcome);
            }
        }
        let sphere = check(&he.to_poly());
        prop_assert_eq!(sphere.genus, Some(0));
        prop_assert!(sphere.watertight && sphere.oriented);
        let disc = check(&open.to_poly());
        prop_assert_eq!(disc.euler, 1);
        prop_assert_eq!(disc.nonmanifold_vertices + disc.nonmanifold_edges, 0);
        prop_assert!(disc.oriented);
    }
}

#[test]
fn isolated_vertices_survive_the_round_trip_without_a_ring() {
    let mut mesh = tetrahedron();
    mesh.vertices.positions.push(DVec3::splat(9.0));
    let report = check(&mesh);
    assert_eq!(report.isolated_vertices, 1);
    assert_eq!(report.genus, Some(0));
    let (he, _) = HalfedgeMesh::from_poly(&mesh, NonManifold::Refuse).expect("manifold");
    he.validate().expect("valid");
    let lonely = VertexId(4);
    assert!(he.is_isolated(lonely) && !he.is_boundary_vertex(lonely));
    assert_eq!(he.outgoing(lonely).count(), 0);
    assert_eq!(he.to_poly().vertices.positions, mesh.vertices.positions);
}
