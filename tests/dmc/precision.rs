//! The precision of the extracted mesh's coordinates (`dmc::precision`): floats by default,
//! doubles on request. A sphere far from the origin (at 40000 on every axis, where a float
//! step is 1/256 and a finest cell about 1/30) makes crossings round onto the same float, so the
//! test sees the guard at work: the float mesh reads back with every triangle's corners apart,
//! watertight, manifold and free of self-intersections (also when a reader welds equal
//! positions), each vertex within a few float steps of one of the double mesh's, which has
//! one vertex and two faces more for each edge the guard collapsed, with the plain and the
//! trimmed assembly alike, and the same bytes from assembly tasks and their finish; and its
//! bytes survive a read and a write.

use std::path::{Path, PathBuf};

use glam::DVec3;
use octosurf::core::{PointSchema, PolyMesh, ScalarType};
use octosurf::dmc::Precision;
use octosurf::io::{create_sink, read_mesh, write_mesh};
use octosurf::mesh::check;
use octosurf::pipeline::{ExtractParams, Job};

use crate::common::octosurf_ok;

/// Where the sphere sits: far enough from the origin that floats are coarse.
const OFFSET: DVec3 = DVec3::splat(40_000.0);

/// A 3000-point sphere of radius 1 around `OFFSET`, with exact normals, as a PLY of doubles.
fn far_sphere(dir: &Path) -> PathBuf {
    let shape = octosurf::sample::Shape::standard("sphere", 1.0).expect("sphere");
    let options = octosurf::sample::SampleOptions {
        count: 3000,
        seed: 5,
        ..Default::default()
    };
    let mut cloud = octosurf::sample::sample_points(&shape, &options).expect("samples");
    for p in &mut cloud.positions {
        *p += OFFSET;
    }
    let path = dir.join("far.ply");
    let schema = PointSchema {
        normal_type: Some(ScalarType::F32),
        ..PointSchema::positions(ScalarType::F64)
    };
    let mut sink = create_sink(&path, &schema, &Default::default()).expect("sink");
    sink.write_vertices(&cloud).expect("write");
    sink.finish().expect("finish");
    path
}

/// A job over `cloud`, ingested at depth 6 and solved.
fn solved(dir: &Path, cloud: &Path) -> Job {
    let job = Job::create(&dir.join("job"))
        .expect("job")
        .with_memory(128 << 20);
    let params = octosurf::Params::default();
    job.ingest(&[cloud.to_path_buf()], 6, &params.confidence)
        .expect("ingest");
    job.solve(&params.solver).expect("solve");
    job
}

/// Faces two of whose corners are at the same position.
fn faces_with_equal_corners(mesh: &PolyMesh) -> usize {
    let p = &mesh.vertices.positions;
    mesh.faces
        .iter()
        .filter(|f| {
            let [a, b, c] = [f[0], f[1], f[2]].map(|i| p[i as usize]);
            a == b || b == c || a == c
        })
        .count()
}

/// `mesh` with the vertices at equal positions made one (the first of them), as a reader
/// that welds by position sees it.
fn welded(mesh: &PolyMesh) -> PolyMesh {
    let mut first: std::collections::HashMap<[u64; 3], u32> = Default::default();
    let mut positions = Vec::new();
    let index: Vec<u32> = mesh
        .vertices
        .positions
        .iter()
        .map(|p| {
            *first
                .entry(p.to_array().map(f64::to_bits))
                .or_insert_with(|| {
                    positions.push(*p);
                    positions.len() as u32 - 1
                })
        })
        .collect();
    let triangles: Vec<[u32; 3]> = mesh
        .faces
        .iter()
        .map(|f| [f[0], f[1], f[2]].map(|i| index[i as usize]))
        .collect();
    PolyMesh::from_triangles(positions, &triangles)
}

/// A float step at `OFFSET`.
fn step() -> f64 {
    f64::from(f32::from_bits((OFFSET.x as f32).to_bits() + 1)) - OFFSET.x
}

/// The largest distance on an axis from a vertex of `a` to the nearest vertex of `b`, in
/// float steps at `OFFSET`.
fn max_steps_to_nearest(a: &PolyMesh, b: &PolyMesh) -> f64 {
    a.vertices
        .positions
        .iter()
        .map(|p| {
            b.vertices
                .positions
                .iter()
                .map(|q| (*p - *q).abs().max_element())
                .fold(f64::INFINITY, f64::min)
                / step()
        })
        .fold(0.0, f64::max)
}

/// One vertex and two faces fewer in `float` than in `double` for each collapsed edge.
fn collapses(float: &PolyMesh, double: &PolyMesh) -> usize {
    let merged = double.vertex_count() - float.vertex_count();
    assert_eq!(double.faces.len() - float.faces.len(), 2 * merged);
    merged
}

fn extract(job: &Job, params: &ExtractParams, out: &Path) -> octosurf::pipeline::ExtractReport {
    job.extract_to(params, out, &Default::default())
        .expect("extract")
}

#[test]
fn float_meshes_keep_every_triangle_apart_and_read_back_watertight() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = far_sphere(dir.path());
    let job = solved(dir.path(), &cloud);
    // The plain assembly (no component removal) and the trimmed one (the default removal of
    // small components goes through the component tasks).
    let plain = ExtractParams {
        min_component: 0.0,
        ..ExtractParams::default()
    };
    for (name, params) in [("plain", plain), ("trimmed", ExtractParams::default())] {
        let float_path = dir.path().join(format!("{name}.ply"));
        let report = extract(&job, &params, &float_path);
        let double_path = dir.path().join(format!("{name}-double.ply"));
        let double_params = ExtractParams {
            precision: Precision::Double,
            ..params
        };
        let double_report = extract(&job, &double_params, &double_path);
        let float = read_mesh(&float_path).expect("float mesh");
        let double = read_mesh(&double_path).expect("double mesh");
        assert_eq!(float.schema.position_type, ScalarType::F32, "{name}");
        assert_eq!(double.schema.position_type, ScalarType::F64, "{name}");
        assert_eq!(double_report.float_moved + double_report.float_merged, 0);

        // Rounding alone would join corners: the case exercises the guard.
        let mut rounded = double.clone();
        for p in &mut rounded.vertices.positions {
            *p = p.as_vec3().as_dvec3();
        }
        let joined = faces_with_equal_corners(&rounded);
        assert!(joined > 0, "{name}: no triangle's corners round together");
        assert_eq!(
            collapses(&float, &double) as u64,
            report.float_merged,
            "{name}"
        );
        assert!(report.float_merged > 0, "{name}: nothing collapsed");

        // Assembly tasks (three, run out of order) and their finish make the same
        // collapses: the bytes of one process's assembly.
        let chunks = report.chunks.contoured + report.chunks.reused;
        assert!(
            chunks >= 3,
            "{name}: {chunks} chunks, too few for three pieces"
        );
        for k in [2, 0, 1] {
            job.assembly_task(&params, k, 3).expect("assembly task");
        }
        let tasks_path = dir.path().join(format!("{name}-tasks.ply"));
        let from_pieces = extract(&job, &params, &tasks_path);
        assert_eq!(from_pieces.float_merged, report.float_merged, "{name}");
        assert_eq!(from_pieces.float_moved, report.float_moved, "{name}");
        assert!(
            std::fs::read(&tasks_path).expect("tasks") == std::fs::read(&float_path).expect("ply"),
            "{name}: the assembly tasks' mesh differs from one process's"
        );

        // What the guard gives: corners apart, no crossing, near the double vertices.
        assert_eq!(faces_with_equal_corners(&float), 0, "{name}");
        assert!(max_steps_to_nearest(&float, &double) <= 3.0, "{name}");
        let report = check(&float);
        assert!(
            report.watertight && report.genus == Some(0),
            "{name}: {report:?}"
        );
        assert_eq!(report.degenerate_faces, 0);
        let crossing = octosurf::mesh::self_intersections(&float);
        assert_eq!(crossing.pairs, 0, "{name}: {crossing:?}");
        let welded = welded(&float);
        let report = check(&welded);
        assert!(
            report.watertight && report.degenerate_faces == 0,
            "{name}: {report:?}"
        );

        // The float PLY's bytes survive a read and a write; an OFF holds the same floats.
        let again = dir.path().join(format!("{name}-again.ply"));
        write_mesh(&again, &float, &Default::default()).expect("write again");
        assert!(std::fs::read(&again).expect("again") == std::fs::read(&float_path).expect("ply"));
        let off = dir.path().join(format!("{name}.off"));
        extract(&job, &params, &off);
        let from_off = read_mesh(&off).expect("off");
        assert_eq!(from_off.faces, float.faces);
        let as_float = |m: &PolyMesh| -> Vec<[u32; 3]> {
            let p = &m.vertices.positions;
            p.iter()
                .map(|p| p.as_vec3().to_array().map(f32::to_bits))
                .collect()
        };
        assert_eq!(as_float(&from_off), as_float(&float), "{name}: OFF floats");
        let off_again = dir.path().join(format!("{name}-again.off"));
        write_mesh(&off_again, &from_off, &Default::default()).expect("write again");
        assert!(std::fs::read(&off_again).expect("again") == std::fs::read(&off).expect("off"));
    }
}

/// The command line writes floats by default and doubles with `--double`, and says so in
/// the header.
#[test]
fn cli_extract_writes_floats_and_doubles_with_double() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cloud = far_sphere(dir.path());
    let job = solved(dir.path(), &cloud);
    drop(job);
    let job = dir.path().join("job");
    let job = job.to_str().expect("utf-8");
    let header = |path: &Path| -> String {
        let bytes = std::fs::read(path).expect("mesh");
        let end = bytes
            .windows(10)
            .position(|w| w == b"end_header")
            .expect("a header");
        String::from_utf8_lossy(&bytes[..end]).into_owned()
    };
    let float = dir.path().join("f.ply");
    octosurf_ok(&[
        "-q",
        "extract",
        "--job",
        job,
        "-o",
        float.to_str().expect("utf-8"),
    ]);
    assert!(
        header(&float).contains("property float x"),
        "{}",
        header(&float)
    );
    let double = dir.path().join("d.ply");
    let double_path = double.to_str().expect("utf-8");
    octosurf_ok(&["-q", "extract", "--job", job, "-o", double_path, "--double"]);
    assert!(
        header(&double).contains("property double x"),
        "{}",
        header(&double)
    );
    let (f, d) = (
        read_mesh(&float).expect("f"),
        read_mesh(&double).expect("d"),
    );
    collapses(&f, &d);
    assert!(max_steps_to_nearest(&f, &d) <= 3.0);
}
