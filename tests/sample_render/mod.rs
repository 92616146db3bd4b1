//! `sample` and `render`: analytic and mesh samples lie on their surfaces with the right
//! normals and are uniform by area; clouds repeat byte for byte; pictures show what they
//! should.

use std::f64::consts::PI;

use glam::DVec3;

use crate::common::octosurf;

use octosurf::core::{FaceList, PointChunk, PolyMesh};
use octosurf::render::{render, Image, RenderOptions, View};
use octosurf::sample::{
    sample_points, stream_samples, Cuboid, DoubleTorus, MeshSampler, Noise, PointSampler, Rng,
    SampleOptions, Shape, Sphere, Surface, Torus, SAMPLE_CHUNK,
};

fn options(count: u64, seed: u64) -> SampleOptions {
    SampleOptions {
        count,
        seed,
        noise: Noise::NONE,
    }
}

fn test_shapes() -> Vec<Shape> {
    vec![
        Shape::Sphere(Sphere::new(DVec3::new(1.0, -2.0, 0.5), 2.5).expect("sphere")),
        Shape::Torus(Torus::new(DVec3::new(0.0, 1.0, -1.0), 3.0, 0.75).expect("torus")),
        Shape::DoubleTorus(DoubleTorus::standard().scaled(1.5).expect("double torus")),
        Shape::Cuboid(Cuboid::new(DVec3::splat(0.25), DVec3::new(1.0, 0.5, 2.0)).expect("box")),
    ]
}

/// Fraction of `chunk`'s points for which `predicate(position, normal)` holds.
fn fraction(chunk: &PointChunk, predicate: impl Fn(DVec3, DVec3) -> bool) -> f64 {
    let hits = chunk
        .positions
        .iter()
        .zip(&chunk.normals)
        .filter(|(&p, &n)| predicate(p, n))
        .count();
    hits as f64 / chunk.len() as f64
}

/// Asserts an observed fraction of `n` Bernoulli draws is within 4 standard errors of `p`.
fn assert_fraction(observed: f64, p: f64, n: usize, what: &str) {
    let sigma = (p * (1.0 - p) / n as f64).sqrt();
    assert!(
        (observed - p).abs() < 4.0 * sigma,
        "{what}: observed {observed}, expected {p} (sigma {sigma})"
    );
}

/// Pearson's chi-square statistic of `counts` against equal expected counts.
fn chi_square_uniform(counts: &[usize]) -> f64 {
    let total: usize = counts.iter().sum();
    let expected = total as f64 / counts.len() as f64;
    counts
        .iter()
        .map(|&c| (c as f64 - expected).powi(2) / expected)
        .sum()
}

#[test]
fn analytic_samples_lie_on_the_surface_with_analytic_normals() {
    for shape in test_shapes() {
        let chunk = sample_points(&shape, &options(20_000, 1)).expect("samples");
        assert_eq!(chunk.len(), 20_000);
        assert_eq!(chunk.normals.len(), 20_000);
        let scale = shape.bounds().diagonal();
        for (&p, &n) in chunk.positions.iter().zip(&chunk.normals) {
            let d = shape.signed_distance(p);
            assert!(d.abs() < 1e-12 * scale, "{shape:?}: sdf {d} at {p}");
            assert!(
                (n.length() - 1.0).abs() < 1e-12,
                "{shape:?}: |n| = {}",
                n.length()
            );
            let analytic = shape.normal(p);
            assert!(
                (n - analytic).length() < 1e-9,
                "{shape:?}: n {n} vs {analytic}"
            );
            // The normal is the distance gradient: a small step outwards gains that distance.
            let h = 1e-5 * scale;
            let step = shape.signed_distance(p + h * n) - shape.signed_distance(p - h * n);
            assert!((step / (2.0 * h) - 1.0).abs() < 1e-6, "{shape:?} at {p}");
        }
    }
}

#[test]
fn closest_points_are_on_the_surface_at_the_signed_distance() {
    let mut rng = Rng::new(31);
    for shape in test_shapes() {
        let bounds = shape.bounds();
        let margin = DVec3::splat(0.5);
        for _ in 0..2000 {
            let p = DVec3::new(
                rng.range(bounds.min.x - margin.x, bounds.max.x + margin.x),
                rng.range(bounds.min.y - margin.y, bounds.max.y + margin.y),
                rng.range(bounds.min.z - margin.z, bounds.max.z + margin.z),
            );
            let d = shape.signed_distance(p);
            let q = shape.closest_point(p);
            assert!(
                shape.signed_distance(q).abs() < 1e-12,
                "{shape:?}: {p} -> {q}"
            );
            assert!(
                ((p - q).length() - d.abs()).abs() < 1e-12,
                "{shape:?} at {p}"
            );
        }
    }
}

#[test]
fn shapes_report_their_genus() {
    let genera: Vec<u32> = test_shapes().iter().map(Shape::genus).collect();
    assert_eq!(genera, [0, 1, 2, 0]);
}

#[test]
fn torus_outer_half_holds_its_exact_area_fraction() {
    // Area element (R + r cos v) r du dv: the outer half (cos v > 0) has
    // (pi R + 2 r) / (2 pi R) of the area.
    let (major, minor) = (2.0, 0.8);
    let torus = Torus::new(DVec3::ZERO, major, minor).expect("torus");
    let n = 200_000;
    let chunk = sample_points(&torus, &options(n as u64, 5)).expect("samples");
    let outer = fraction(&chunk, |p, _| p.truncate().length() > major);
    assert_fraction(outer, 0.5 + minor / (PI * major), n, "torus outer half");
    let top = fraction(&chunk, |p, _| p.z > 0.0);
    assert_fraction(top, 0.5, n, "torus upper half");
}

#[test]
fn sphere_zones_of_equal_height_hold_equal_area() {
    // Archimedes: a zone's area is proportional to its height.
    let sphere = Sphere::new(DVec3::ZERO, 1.0).expect("sphere");
    let chunk = sample_points(&sphere, &options(100_000, 9)).expect("samples");
    let mut counts = [0usize; 10];
    for p in &chunk.positions {
        let zone = (((p.z + 1.0) * 5.0) as usize).min(9);
        counts[zone] += 1;
    }
    // 9 degrees of freedom: P(chi2 > 27.9) = 0.001.
    let chi2 = chi_square_uniform(&counts);
    assert!(chi2 < 27.9, "chi-square {chi2} for zone counts {counts:?}");
}

/// Area and volume of the double torus from Federer's tube formula for a planar region `D`
/// of area `|D|`, perimeter `L` and Euler characteristic -1, offset by `r`: computed here
/// independently of the sampler's patch decomposition.
fn double_torus_area_and_volume(shape: &DoubleTorus) -> (f64, f64, f64) {
    let (c, a, b, r) = (
        shape.half_spacing,
        shape.outer_radius,
        shape.hole_radius,
        shape.thickness_radius,
    );
    let region = 4.0 * c * a + PI * a * a - 2.0 * PI * b * b;
    let perimeter = 4.0 * c + 2.0 * PI * a + 4.0 * PI * b;
    let chi = -1.0;
    let area = 2.0 * region + PI * perimeter * r + 4.0 * PI * chi * r * r;
    let volume = 2.0 * region * r + PI / 2.0 * perimeter * r * r + 4.0 / 3.0 * PI * chi * r.powi(3);
    (region, area, volume)
}

#[test]
fn double_torus_area_and_flat_fraction_match_the_tube_formula() {
    let shape = DoubleTorus::standard();
    let (region, area, volume) = double_torus_area_and_volume(&shape);
    assert!((shape.area() - area).abs() < 1e-12 * area);
    assert!((shape.volume() - volume).abs() < 1e-12 * volume);
    let n = 200_000;
    let chunk = sample_points(&shape, &options(n as u64, 13)).expect("samples");
    let flat = fraction(&chunk, |_, normal| normal.z.abs() == 1.0);
    assert_fraction(flat, 2.0 * region / area, n, "double torus flat faces");
    let inside_holes = fraction(&chunk, |p, _| {
        let from_east = (p.truncate() - glam::DVec2::new(shape.half_spacing, 0.0)).length();
        let from_west = (p.truncate() + glam::DVec2::new(shape.half_spacing, 0.0)).length();
        from_east < shape.hole_radius || from_west < shape.hole_radius
    });
    let (b, r) = (shape.hole_radius, shape.thickness_radius);
    let hole_walls = 2.0 * 2.0 * PI * r * (PI * b - 2.0 * r);
    assert_fraction(
        inside_holes,
        hole_walls / area,
        n,
        "double torus hole walls",
    );
}

#[test]
fn divergence_theorem_holds_for_every_shape() {
    // For area-uniform samples, mean(p . n) * area = 3 * volume (with p relative to any origin).
    for shape in test_shapes() {
        let (area, volume) = match shape {
            Shape::Sphere(s) => (
                4.0 * PI * s.radius.powi(2),
                4.0 / 3.0 * PI * s.radius.powi(3),
            ),
            Shape::Torus(t) => (
                4.0 * PI * PI * t.major * t.minor,
                2.0 * PI * PI * t.major * t.minor * t.minor,
            ),
            Shape::DoubleTorus(d) => {
                let (_, area, volume) = double_torus_area_and_volume(&d);
                (area, volume)
            }
            Shape::Cuboid(c) => {
                let h = c.half_extents;
                (
                    8.0 * (h.x * h.y + h.y * h.z + h.x * h.z),
                    8.0 * h.x * h.y * h.z,
                )
            }
        };
        let n = 100_000;
        let chunk = sample_points(&shape, &options(n as u64, 17)).expect("samples");
        let origin = shape.bounds().min;
        let values: Vec<f64> = chunk
            .positions
            .iter()
            .zip(&chunk.normals)
            .map(|(&p, &normal)| (p - origin).dot(normal))
            .collect();
        let mean = values.iter().sum::<f64>() / n as f64;
        let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let tolerance = 4.0 * (variance / n as f64).sqrt() + 1e-12;
        let expected = 3.0 * volume / area;
        assert!(
            (mean - expected).abs() < tolerance,
            "{shape:?}: mean p.n {mean}, expected {expected} +- {tolerance}"
        );
    }
}

fn bit_pattern(chunk: &PointChunk) -> Vec<u64> {
    chunk
        .positions
        .iter()
        .chain(&chunk.normals)
        .flat_map(|v| v.to_array())
        .map(f64::to_bits)
        .collect()
}

#[test]
fn same_seed_gives_the_same_bits_whatever_the_thread_count() {
    let shape = Shape::standard("double-torus", 1.0).expect("shape");
    let noisy = SampleOptions {
        count: 3 * SAMPLE_CHUNK as u64 + 17,
        seed: 99,
        noise: Noise {
            position_sigma: 0.01,
            normal_sigma_degrees: 3.0,
            outlier_fraction: 0.01,
        },
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| sample_points(&shape, &noisy).expect("samples"))
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one.len(), noisy.count as usize);
    assert_eq!(bit_pattern(&one), bit_pattern(&two));
    let other_seed = sample_points(&shape, &SampleOptions { seed: 100, ..noisy }).expect("samples");
    assert_ne!(bit_pattern(&one), bit_pattern(&other_seed));
}

#[test]
fn streaming_hands_out_bounded_chunks_in_order() {
    let shape = Shape::standard("sphere", 1.0).expect("shape");
    let all = sample_points(&shape, &options(2 * SAMPLE_CHUNK as u64 + 5, 4)).expect("samples");
    let mut sizes = Vec::new();
    let mut joined = PointChunk::default();
    let count = stream_samples(&shape, &options(2 * SAMPLE_CHUNK as u64 + 5, 4), &mut |c| {
        sizes.push(c.len());
        joined.extend_from(c);
        Ok(())
    })
    .expect("stream");
    assert_eq!(count, all.len() as u64);
    assert_eq!(sizes, [SAMPLE_CHUNK, SAMPLE_CHUNK, 5]);
    assert_eq!(bit_pattern(&joined), bit_pattern(&all));
}

#[test]
fn position_noise_and_outliers_have_the_asked_amounts() {
    let sphere = Sphere::new(DVec3::ZERO, 1.0).expect("sphere");
    let sigma = 0.01;
    let noisy = SampleOptions {
        count: 50_000,
        seed: 21,
        noise: Noise {
            position_sigma: sigma,
            ..Noise::NONE
        },
    };
    let chunk = sample_points(&sphere, &noisy).expect("samples");
    let n = chunk.len() as f64;
    let rms = (chunk
        .positions
        .iter()
        .map(|&p| sphere.signed_distance(p).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    assert!((rms / sigma - 1.0).abs() < 0.03, "radial rms {rms}");

    let with_outliers = SampleOptions {
        noise: Noise {
            outlier_fraction: 0.1,
            ..Noise::NONE
        },
        ..noisy
    };
    let chunk = sample_points(&sphere, &with_outliers).expect("samples");
    let off_surface = fraction(&chunk, |p, _| sphere.signed_distance(p).abs() > 1e-9);
    assert_fraction(off_surface, 0.1, chunk.len(), "outliers");
    let bounds = sphere.bounds();
    assert!(chunk
        .positions
        .iter()
        .all(|&p| p.cmpge(bounds.min - 0.4).all() && p.cmple(bounds.max + 0.4).all()));

    let bad = SampleOptions {
        noise: Noise {
            outlier_fraction: 2.0,
            ..Noise::NONE
        },
        ..noisy
    };
    assert!(sample_points(&sphere, &bad).is_err());
}

/// The cube `[0, 1]^3` as six outward-oriented quads.
fn unit_cube_mesh() -> PolyMesh {
    let corners = (0..8)
        .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
        .collect();
    let mut mesh = PolyMesh::from_triangles(corners, &[]);
    let quads: [[u32; 4]; 6] = [
        [0, 2, 3, 1], // z = 0, normal -z
        [4, 5, 7, 6], // z = 1, normal +z
        [0, 1, 5, 4], // y = 0, normal -y
        [2, 6, 7, 3], // y = 1, normal +y
        [0, 4, 6, 2], // x = 0, normal -x
        [1, 3, 7, 5], // x = 1, normal +x
    ];
    let mut faces = FaceList::new();
    for quad in &quads {
        faces.push(quad);
    }
    mesh.faces = faces;
    mesh
}

/// Index (0..6, in `unit_cube_mesh`'s face order) of the face whose outward normal is `n`.
fn cube_face_of_normal(n: DVec3) -> Option<usize> {
    [
        DVec3::NEG_Z,
        DVec3::Z,
        DVec3::NEG_Y,
        DVec3::Y,
        DVec3::NEG_X,
        DVec3::X,
    ]
    .iter()
    .position(|&axis| (n - axis).length() < 1e-12)
}

#[test]
fn cube_mesh_samples_lie_on_its_faces_with_face_normals() {
    let mesh = unit_cube_mesh();
    let sampler = MeshSampler::new(&mesh).expect("sampler");
    assert!((sampler.area() - 6.0).abs() < 1e-12);
    let n = 60_000;
    let chunk = sample_points(&sampler, &options(n as u64, 2)).expect("samples");
    let mut counts = [0usize; 6];
    for (&p, &normal) in chunk.positions.iter().zip(&chunk.normals) {
        let face = cube_face_of_normal(normal).unwrap_or_else(|| panic!("normal {normal}"));
        let axis = 2 - face / 2;
        let expected_coordinate = if face % 2 == 0 { 0.0 } else { 1.0 };
        assert!(
            (p[axis] - expected_coordinate).abs() < 1e-12,
            "{p} off face {face}"
        );
        assert!(p.cmpge(DVec3::splat(-1e-12)).all() && p.cmple(DVec3::splat(1.0 + 1e-12)).all());
        counts[face] += 1;
    }
    // 5 degrees of freedom: P(chi2 > 20.5) = 0.001.
    let chi2 = chi_square_uniform(&counts);
    assert!(chi2 < 20.5, "chi-square {chi2} for face counts {counts:?}");
    // Both fan triangles of the quad z = 1 are used evenly (x > y versus x < y).
    let upper: Vec<DVec3> = chunk
        .positions
        .iter()
        .copied()
        .filter(|p| p.z == 1.0)
        .collect();
    let above_diagonal = upper.iter().filter(|p| p.y > p.x).count() as f64 / upper.len() as f64;
    assert_fraction(above_diagonal, 0.5, upper.len(), "quad halves");
}

/// A virtual scan of a mesh sees what the rays hit: every point lies on a face of the cube
/// with that face's outward normal, facing the sensor; six views see all six faces; the
/// occluded inside of a torus mesh's hole is seen less by three views than by twelve.
#[test]
fn scans_of_a_mesh_lie_on_its_faces_and_miss_what_no_view_sees() {
    use octosurf::sample::{virtual_scan, MeshRayCaster, ScanOptions};
    let cube = unit_cube_mesh();
    let caster = MeshRayCaster::new(&cube).expect("caster");
    let options = ScanOptions {
        views: 6,
        rays: 60,
        ..ScanOptions::default()
    };
    let cloud = virtual_scan(&caster, &options).expect("scan");
    assert!(cloud.len() > 6 * 60 * 60 / 10, "{} points", cloud.len());
    let mut seen = [0usize; 6];
    for (&p, &n) in cloud.positions.iter().zip(&cloud.normals) {
        let face = cube_face_of_normal(n).unwrap_or_else(|| panic!("normal {n}"));
        let axis = 2 - face / 2;
        let expected = if face % 2 == 0 { 0.0 } else { 1.0 };
        assert!((p[axis] - expected).abs() < 1e-9, "{p} off face {face}");
        seen[face] += 1;
    }
    assert!(seen.iter().all(|&c| c > 0), "faces seen {seen:?}");
    let torus = torus_mesh(1.0, 0.4, 64, 32);
    let caster = MeshRayCaster::new(&torus).expect("caster");
    let inner = |views: usize| {
        let scan = virtual_scan(
            &caster,
            &ScanOptions {
                views,
                ..ScanOptions::default()
            }
            .with_total_rays(120_000),
        )
        .expect("scan");
        let near_hole = scan
            .positions
            .iter()
            .filter(|p| p.truncate().length() < 0.8)
            .count();
        near_hole as f64 / scan.len() as f64
    };
    let (three, twelve) = (inner(3), inner(12));
    assert!(
        three < twelve,
        "inner side seen by 3 views {three}, by 12 {twelve}"
    );
}

#[test]
fn sample_cli_scans_meshes_and_thins_one_half() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mesh = dir.path().join("cube.off");
    octosurf::io::write_mesh(&mesh, &unit_cube_mesh(), &Default::default()).expect("write");
    let scan = dir.path().join("scan.ply");
    let run = |args: &[&str]| {
        let output = octosurf(args);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    };
    let mesh_arg = mesh.to_str().expect("utf-8");
    let scan_arg = scan.to_str().expect("utf-8");
    run(&[
        "sample",
        "--mesh",
        mesh_arg,
        "--scan-views",
        "6",
        "-n",
        "20000",
        "-o",
        scan_arg,
    ]);
    let cloud = octosurf::io::read_mesh(&scan).expect("scan").vertices;
    assert!(cloud.len() > 2000, "{} points", cloud.len());
    assert!(cloud
        .positions
        .iter()
        .all(|p| p.min_element() > -1e-6 && p.max_element() < 1.0 + 1e-6));
    let uneven = dir.path().join("uneven.ply");
    let uneven_arg = uneven.to_str().expect("utf-8");
    run(&[
        "sample", "sphere", "--uneven", "10", "-n", "44000", "-o", uneven_arg,
    ]);
    let cloud = octosurf::io::read_mesh(&uneven).expect("uneven").vertices;
    assert_eq!(cloud.len(), 44_000);
    let sparse = cloud.positions.iter().filter(|p| p.x < 0.0).count() as f64;
    let ratio = (cloud.len() as f64 - sparse) / sparse;
    assert!(
        (8.5..11.5).contains(&ratio),
        "dense half / sparse half {ratio}"
    );
    let refused = octosurf(&["sample", "sphere", "--uneven", "0.5", "-o", uneven_arg]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("density ratio"));
}

#[test]
fn mesh_vertex_normals_are_interpolated() {
    let mut mesh = PolyMesh::from_triangles(vec![DVec3::ZERO, DVec3::X, DVec3::Y], &[[0, 1, 2]]);
    mesh.vertices.normals = vec![DVec3::X, DVec3::Y, DVec3::Z];
    let sampler = MeshSampler::new(&mesh).expect("sampler");
    let mut rng = Rng::new(8);
    let mut chunk = PointChunk::default();
    sampler.sample_into(1000, &mut rng, &mut chunk);
    for (&p, &n) in chunk.positions.iter().zip(&chunk.normals) {
        // Barycentric weights of p: (1 - x - y, x, y); the normal is their normalised blend.
        let blend = DVec3::new(1.0 - p.x - p.y, p.x, p.y).normalize();
        assert!((n - blend).length() < 1e-9, "{n} vs {blend} at {p}");
    }
}

/// A torus around z as `nu x nv` quads, outward oriented.
fn torus_mesh(major: f64, minor: f64, nu: u32, nv: u32) -> PolyMesh {
    let mut positions = Vec::new();
    for i in 0..nu {
        for j in 0..nv {
            let u = f64::from(i) / f64::from(nu) * 2.0 * PI;
            let v = f64::from(j) / f64::from(nv) * 2.0 * PI;
            let ring = major + minor * v.cos();
            positions.push(DVec3::new(ring * u.cos(), ring * u.sin(), minor * v.sin()));
        }
    }
    let id = |i: u32, j: u32| (i % nu) * nv + (j % nv);
    let mut mesh = PolyMesh::from_triangles(positions, &[]);
    for i in 0..nu {
        for j in 0..nv {
            mesh.faces
                .push(&[id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    mesh
}

fn reversed(mesh: &PolyMesh) -> PolyMesh {
    let mut faces = FaceList::new();
    for face in mesh.faces.iter() {
        let mut face = face.to_vec();
        face.reverse();
        faces.push(&face);
    }
    PolyMesh {
        faces,
        ..mesh.clone()
    }
}

const WHITE: [u8; 3] = [255, 255, 255];

fn single_view(view: View, width: u32, height: u32) -> RenderOptions {
    RenderOptions {
        width,
        height,
        views: vec![view],
        ..RenderOptions::default()
    }
}

/// Pixels (column, row, colour) that are not background.
fn lit_pixels(image: &Image) -> Vec<(u32, u32, [u8; 3])> {
    let mut lit = Vec::new();
    for y in 0..image.height() {
        for x in 0..image.width() {
            let color = image.pixel(x, y).expect("inside the image");
            if color != WHITE {
                lit.push((x, y, color));
            }
        }
    }
    lit
}

#[test]
fn cube_from_the_front_is_a_filled_square_of_the_fitted_size() {
    // The camera fits the unit cube into the picture less a 5% margin on each side: 100 px
    // gives the square [5, 95) x [5, 95), 90 x 90 pixel centres.
    let image = render(&unit_cube_mesh(), &single_view(View::Front, 100, 100)).expect("render");
    assert_eq!((image.width(), image.height()), (100, 100));
    let lit = lit_pixels(&image);
    assert_eq!(lit.len(), 90 * 90);
    for &(x, y, color) in &lit {
        assert!(
            (5..95).contains(&x) && (5..95).contains(&y),
            "lit at {x},{y}"
        );
        // The face z = 1 is seen from outside: front colour (bluish), one flat shade.
        assert!(color[2] > color[0], "front face colour {color:?}");
        assert_eq!(color, lit[0].2);
    }
}

#[test]
fn inside_out_faces_are_tinted() {
    let image = render(
        &reversed(&unit_cube_mesh()),
        &single_view(View::Iso, 80, 80),
    )
    .expect("render");
    let lit = lit_pixels(&image);
    assert!(lit.len() > 1000);
    assert!(
        lit.iter().all(|&(_, _, c)| c[0] > c[2]),
        "back faces are reddish"
    );
    let outside = render(&unit_cube_mesh(), &single_view(View::Iso, 80, 80)).expect("render");
    // The silhouette is the same either way; only the colours differ.
    let positions = |pixels: &[(u32, u32, [u8; 3])]| -> Vec<(u32, u32)> {
        pixels.iter().map(|&(x, y, _)| (x, y)).collect()
    };
    assert_eq!(positions(&lit_pixels(&outside)), positions(&lit));
    // An iso view shows three faces with three different shades.
    let mut shades: Vec<[u8; 3]> = lit_pixels(&outside).iter().map(|p| p.2).collect();
    shades.sort_unstable();
    shades.dedup();
    assert_eq!(shades.len(), 3, "{shades:?}");
}

#[test]
fn meshes_with_nothing_to_draw_or_bad_faces_are_refused() {
    let empty = PolyMesh::default();
    let message = render(&empty, &RenderOptions::default())
        .expect_err("empty mesh")
        .to_string();
    assert!(message.contains("no vertices"), "{message}");
    let mut bad = unit_cube_mesh();
    bad.faces.push(&[0, 1, 42]);
    let message = render(&bad, &RenderOptions::default())
        .expect_err("bad index")
        .to_string();
    assert!(message.contains("face 6 refers to vertex 42"), "{message}");
    let zero = RenderOptions {
        width: 0,
        ..RenderOptions::default()
    };
    assert!(render(&unit_cube_mesh(), &zero).is_err());
}

#[test]
fn all_views_are_side_by_side() {
    let mesh = torus_mesh(1.0, 0.3, 32, 16);
    let options = RenderOptions {
        width: 64,
        height: 48,
        ..RenderOptions::default()
    };
    assert_eq!(options.views, View::ALL);
    let image = render(&mesh, &options).expect("render");
    assert_eq!((image.width(), image.height()), (256, 48));
    for (panel, view) in View::ALL.iter().enumerate() {
        let x0 = panel as u32 * 64;
        let lit = lit_pixels(&image)
            .iter()
            .filter(|&&(x, _, _)| (x0..x0 + 64).contains(&x))
            .count();
        assert!(lit > 200, "{view:?} panel has {lit} lit pixels");
        let centre = image.pixel(x0 + 32, 24).expect("centre");
        // Looking along the axis (front) shows the hole; from the side, the tube.
        match view {
            View::Front => assert_eq!(centre, WHITE, "the hole"),
            View::Side | View::Top => assert_ne!(centre, WHITE, "the tube"),
            View::Iso => {}
        }
    }
}

#[test]
fn rendering_is_deterministic_whatever_the_thread_count() {
    let mesh = torus_mesh(1.0, 0.4, 64, 32);
    let options = RenderOptions {
        width: 120,
        height: 90,
        edges: true,
        ..RenderOptions::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool")
            .install(|| render(&mesh, &options).expect("render"))
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one, two);
    assert_eq!(
        one.to_png().expect("png"),
        two.to_png().expect("png"),
        "same PNG bytes"
    );
}

#[test]
fn edges_overlay_draws_polygon_edges_but_not_fan_diagonals() {
    let mesh = unit_cube_mesh();
    let plain = render(&mesh, &single_view(View::Front, 100, 100)).expect("render");
    let options = RenderOptions {
        edges: true,
        ..single_view(View::Front, 100, 100)
    };
    let edged = render(&mesh, &options).expect("render");
    let face = plain.pixel(50, 50).expect("inside");
    // The square's border (the quad's edges) is darkened...
    for (x, y) in [(5, 50), (94, 50), (50, 5), (50, 94)] {
        let c = edged.pixel(x, y).expect("inside");
        assert!(
            c[0] < face[0] / 2,
            "edge pixel {x},{y} is {c:?}, face {face:?}"
        );
    }
    // ...its inside is not, even along the diagonals where the fan split cuts the quad.
    for k in 10..90 {
        assert_eq!(edged.pixel(k, k), Some(face), "diagonal pixel {k}");
        assert_eq!(
            edged.pixel(k, 99 - k),
            Some(face),
            "anti-diagonal pixel {k}"
        );
    }
}

#[test]
fn clouds_are_drawn_as_splats_inside_their_silhouette() {
    let sphere = Shape::standard("sphere", 1.0).expect("sphere");
    let chunk = sample_points(&sphere, &options(20_000, 6)).expect("samples");
    let cloud = PolyMesh {
        vertices: chunk,
        ..PolyMesh::default()
    };
    let image = render(&cloud, &single_view(View::Front, 100, 100)).expect("render");
    let lit = lit_pixels(&image);
    // The disc of radius 45 px around (50, 50) has about 6360 pixels; splats cover most.
    assert!(lit.len() > 5000, "{} lit pixels", lit.len());
    for (x, y, _) in lit {
        let r = ((f64::from(x) + 0.5 - 50.0).powi(2) + (f64::from(y) + 0.5 - 50.0).powi(2)).sqrt();
        assert!(r < 47.0, "splat at {x},{y} outside the disc");
    }
}

#[test]
fn png_written_to_disk_decodes_to_the_same_pixels() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("torus.png");
    let image = render(&torus_mesh(1.0, 0.3, 24, 12), &RenderOptions::default()).expect("render");
    image.write_png(&path).expect("write");
    let decoder = png::Decoder::new(std::fs::File::open(&path).expect("open"));
    let mut reader = decoder.read_info().expect("png header");
    let mut buffer = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buffer).expect("png frame");
    assert_eq!((info.width, info.height), (image.width(), image.height()));
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(&buffer[..info.buffer_size()], image.pixels().as_flattened());
    assert_eq!(
        std::fs::read_dir(dir.path()).expect("ls").count(),
        1,
        "no temp left"
    );
}

#[test]
fn sample_cli_refuses_bad_options_before_writing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("cloud.ply");
    let out = out.to_str().expect("utf-8 path");
    let run = octosurf(&["sample", "torus", "-o", out, "--outliers", "2"]);
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("--outliers") && stderr.contains("fraction from 0 to 1"),
        "{stderr}"
    );
    let run = octosurf(&["sample", "-o", out]);
    assert!(!run.status.success(), "a shape or --mesh is required");
    let run = octosurf(&["sample", "torus", "--mesh", "m.ply", "-o", out]);
    assert!(!run.status.success(), "not both");
    assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 0);
}

#[test]
fn sample_cli_writes_the_same_cloud_twice_on_the_surface() {
    let dir = tempfile::tempdir().expect("tempdir");
    let paths = ["a.ply", "b.ply"].map(|name| dir.path().join(name));
    for (path, threads) in paths.iter().zip(["1", "2"]) {
        let path = path.to_str().expect("utf-8 path");
        let args = [
            "sample",
            "double-torus",
            "-o",
            path,
            "-n",
            "70000",
            "--seed",
            "5",
        ];
        let run = octosurf(&[&args[..], &["--f64", "--threads", threads]].concat());
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let bytes = paths.each_ref().map(|p| std::fs::read(p).expect("read"));
    assert_eq!(bytes[0], bytes[1]);
    let cloud = octosurf::io::read_mesh(&paths[0]).expect("read back");
    assert_eq!(cloud.vertex_count(), 70_000);
    let shape = Shape::standard("double-torus", 1.0).expect("shape");
    for (&p, &n) in cloud.positions().iter().zip(&cloud.vertices.normals) {
        assert!(shape.signed_distance(p).abs() < 1e-12);
        assert!((n - shape.normal(p)).length() < 1e-6, "f32 normals");
    }
}

#[test]
fn render_cli_writes_a_png() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mesh = dir.path().join("torus.ply");
    octosurf::io::write_mesh(&mesh, &torus_mesh(1.0, 0.3, 24, 12), &Default::default())
        .expect("write mesh");
    let picture = dir.path().join("torus.png");
    let run = octosurf(&[
        "render",
        mesh.to_str().expect("utf-8"),
        "-o",
        picture.to_str().expect("utf-8"),
        "--size",
        "64x48",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let bytes = std::fs::read(&picture).expect("picture");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&bytes[16..24], &[0, 0, 1, 0, 0, 0, 0, 48], "4 x 64 by 48");
}
