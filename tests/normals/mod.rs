//! `normals`: estimated normals on analytic shapes sampled without normals are within 10° of
//! the truth and consistently oriented; viewpoint orientation faces the sensor; the out-of-core
//! driver gives the in-memory normals bit for bit; the bunny's raw range scans give normals
//! that agree with the scanner-grid normals of `bunny_oriented.ply`; reorientation keeps the
//! input's directions and makes their signs consistent; each input faces its own viewpoint or
//! per-point sensors; the out-of-core path keeps colours and extra properties; a job's
//! companion clouds are estimated again when the options or the input that made them change.

use std::path::Path;

use glam::DVec3;

use crate::common::{octosurf, shared_file};

use octosurf::core::{PointChunk, PointSchema, ScalarType};
use octosurf::io::{self, WriteOptions};
use octosurf::job::JobDir;
use octosurf::normals::{
    bytes_per_point, estimate_chunked, estimate_oriented, output_schema, prepare_inputs, reorient,
    ChunkStats, ChunkedParams, NormalParams, NormalsMode, Orientation, PrepareOptions,
};
use octosurf::sample::{sample_points, Noise, Rng, SampleOptions, Shape};

/// Fractions of normals within 10° of the truth and with the right sign (n · truth > 0).
fn agreement(positions: &[DVec3], normals: &[DVec3], truth: impl Fn(DVec3) -> DVec3) -> (f64, f64) {
    let cos10 = 10f64.to_radians().cos();
    let (mut close, mut right) = (0usize, 0usize);
    for (p, n) in positions.iter().zip(normals) {
        let d = n.dot(truth(*p));
        close += usize::from(d >= cos10);
        right += usize::from(d > 0.0);
    }
    let total = positions.len() as f64;
    (close as f64 / total, right as f64 / total)
}

fn clean_samples(shape: &Shape, n: usize, seed: u64) -> Vec<DVec3> {
    shape.sample(n, &mut Rng::new(seed)).positions
}

#[test]
fn mst_normals_on_closed_shapes_are_accurate_and_all_outward() {
    for (name, scale, n) in [
        ("sphere", 1.0, 20_000),
        ("torus", 1.0, 30_000),
        ("double-torus", 1.0, 50_000),
    ] {
        let shape = Shape::standard(name, scale).expect("shape");
        let positions = clean_samples(&shape, n, 1);
        let estimate = estimate_oriented(&positions, &NormalParams::default(), &Orientation::Mst)
            .expect("estimate");
        let (close, right) = agreement(&positions, &estimate.normals, |p| shape.normal(p));
        eprintln!(
            "{name}: {n} points, {:.4} within 10°, {:.4} outward",
            close, right
        );
        assert!(close >= 0.99, "{name}: only {close} within 10°");
        assert_eq!(right, 1.0, "{name}: orientation not consistent");
        let flat = estimate.confidence.iter().filter(|c| **c > 0.9).count();
        assert!(
            flat as f64 >= 0.99 * n as f64,
            "{name}: low confidence on a smooth surface"
        );
    }
}

#[test]
fn noisy_sphere_gives_a_lower_but_reported_accuracy() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let options = SampleOptions {
        count: 20_000,
        seed: 2,
        noise: Noise {
            position_sigma: 0.01,
            normal_sigma_degrees: 0.0,
            outlier_fraction: 0.0,
        },
    };
    let cloud = sample_points(&shape, &options).expect("samples");
    let mut figures = Vec::new();
    for k in [16, 32] {
        let params = NormalParams { k, radius: None };
        let estimate =
            estimate_oriented(&cloud.positions, &params, &Orientation::Mst).expect("estimate");
        let (close, right) = agreement(&cloud.positions, &estimate.normals, |p| shape.normal(p));
        let confidence = estimate.confidence.iter().sum::<f64>() / cloud.len() as f64;
        eprintln!(
            "noisy sphere (sigma 1% of radius, k {k}): {close:.4} within 10°, {right:.4} outward, mean confidence {confidence:.3}"
        );
        assert!(right >= 0.999, "k {k}: {right} outward");
        assert!(confidence < 0.99, "noise should lower the confidence");
        figures.push(close);
    }
    assert!(figures[0] >= 0.5, "k 16: only {} within 10°", figures[0]);
    assert!(
        figures[1] > figures[0],
        "more neighbours should average the noise out"
    );
}

#[test]
fn viewpoint_orientation_faces_the_sensor_on_a_hemisphere_scan() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions: Vec<DVec3> = clean_samples(&shape, 30_000, 3)
        .into_iter()
        .filter(|p| p.z > 0.3)
        .collect();
    let viewpoint = DVec3::new(0.2, -0.1, 5.0);
    let estimate = estimate_oriented(
        &positions,
        &NormalParams::default(),
        &Orientation::Viewpoint(viewpoint),
    )
    .expect("estimate");
    let (close, right) = agreement(&positions, &estimate.normals, |p| shape.normal(p));
    eprintln!("cap seen from {viewpoint}: {close:.4} within 10°, {right:.4} outward");
    assert!(close >= 0.99);
    assert_eq!(right, 1.0);
    // MST on an open cap: seeded upward, it must agree too.
    let mst =
        estimate_oriented(&positions, &NormalParams::default(), &Orientation::Mst).expect("mst");
    assert_eq!(mst.normals, estimate.normals);
}

fn write_positions(path: &Path, positions: &[DVec3]) {
    let schema = PointSchema::positions(ScalarType::F32);
    let mut sink = io::create_sink(path, &schema, &WriteOptions::default()).expect("sink");
    let chunk = PointChunk {
        positions: positions.to_vec(),
        ..PointChunk::default()
    };
    sink.write_vertices(&chunk).expect("write");
    sink.finish().expect("finish");
}

fn read_cloud(path: &Path) -> PointChunk {
    io::read_mesh(path).expect("read").vertices
}

/// Runs the chunked estimator on `positions` (stored as floats) and the in-memory one on the
/// same floats; returns (positions as read back, in-memory normals, chunked cloud, stats).
fn chunked_and_in_memory(
    positions: &[DVec3],
    memory: u64,
    orientation: Orientation,
) -> (Vec<DVec3>, Vec<DVec3>, Vec<f64>, PointChunk, ChunkStats) {
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("in.ply");
    write_positions(&input, positions);
    let stored = read_cloud(&input).positions;
    let params = ChunkedParams {
        normals: NormalParams::default(),
        orientation: orientation.clone(),
        memory,
        workdir: Some(dir.path().to_path_buf()),
        keep_directions: false,
    };
    let output = dir.path().join("out.ply");
    let schema = output_schema(&PointSchema::positions(ScalarType::F32));
    let sink = io::create_sink(&output, &schema, &WriteOptions::default()).expect("sink");
    let stats = estimate_chunked(&[input], &params, sink).expect("chunked");
    let whole = estimate_oriented(&stored, &params.normals, &orientation).expect("in memory");
    (
        stored,
        whole.normals,
        whole.confidence,
        read_cloud(&output),
        stats,
    )
}

fn key(p: DVec3) -> [u64; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

#[test]
fn chunked_normals_equal_in_memory_normals_bitwise() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions = clean_samples(&shape, 20_000, 4);
    // About 1.3 MB: a few thousand points per chunk.
    let (stored, normals, confidence, cloud, stats) =
        chunked_and_in_memory(&positions, 1_300_000, Orientation::Mst);
    eprintln!("{stats:?}");
    assert!(
        stats.chunks >= 8,
        "{} chunks: budget not applied",
        stats.chunks
    );
    assert_eq!(stats.inexact, 0);
    assert!(!stats.over_budget);
    assert_eq!(cloud.len(), stored.len());
    let by_position: std::collections::HashMap<[u64; 3], usize> = stored
        .iter()
        .enumerate()
        .map(|(i, p)| (key(*p), i))
        .collect();
    for (i, p) in cloud.positions.iter().enumerate() {
        let j = by_position[&key(*p)];
        let (a, b) = (cloud.normals[i], normals[j]);
        assert_eq!(
            a.to_array().map(|v| v as f32),
            b.to_array().map(|v| v as f32),
            "point {p}"
        );
        assert_eq!(cloud.extras[0][i] as f32, confidence[j] as f32);
    }
    let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    assert_eq!(right, 1.0);
}

#[test]
fn chunked_mst_orientation_is_consistent_across_chunks_on_a_double_torus() {
    let shape = Shape::standard("double-torus", 1.0).expect("double torus");
    let positions = clean_samples(&shape, 40_000, 5);
    let (_, _, _, cloud, stats) = chunked_and_in_memory(&positions, 2_000_000, Orientation::Mst);
    eprintln!("{stats:?}");
    assert!(stats.chunks >= 8);
    assert!(
        stats.nodes > stats.chunks,
        "thin shells should split some chunks into components"
    );
    let (close, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    eprintln!("double torus out of core: {close:.4} within 10°, {right:.4} outward");
    assert_eq!(right, 1.0);
    assert!(close >= 0.99);
}

#[test]
fn normals_verb_writes_normals_and_confidence() {
    let dir = tempfile::tempdir().expect("temp dir");
    let shape = Shape::standard("torus", 1.0).expect("torus");
    let positions = clean_samples(&shape, 10_000, 6);
    let input = dir.path().join("in.ply");
    write_positions(&input, &positions);
    for memory in ["1G", "600K"] {
        let output = dir.path().join(format!("out-{memory}.ply"));
        let out = octosurf(&[
            "normals",
            input.to_str().expect("utf-8"),
            "-o",
            output.to_str().expect("utf-8"),
            "--memory",
            memory,
            "--quiet",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mesh = io::read_mesh(&output).expect("read");
        assert_eq!(mesh.vertex_count(), 10_000);
        assert_eq!(mesh.schema.extras[0].0, "confidence");
        let (close, right) = agreement(mesh.positions(), &mesh.vertices.normals, |p| {
            shape.normal(p)
        });
        assert!(
            close > 0.99 && right == 1.0,
            "memory {memory}: {close} {right}"
        );
    }
    let bad = octosurf(&[
        "normals",
        input.to_str().expect("utf-8"),
        "-o",
        "x.ply",
        "--k",
        "2",
    ]);
    assert!(!bad.status.success());
}

#[test]
fn bunny_range_scans_agree_with_the_scanner_grid_normals() {
    let (Some(conf), Some(reference)) = (
        shared_file("scans/bunny_range/bun.conf"),
        shared_file("scans/bunny_oriented.ply"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let output = dir.path().join("bunny.ply");
    let out = octosurf(&[
        "normals",
        "--scans",
        conf.to_str().expect("utf-8"),
        "-o",
        output.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = read_cloud(&output);
    let theirs = read_cloud(&reference);
    assert_eq!(ours.len(), 362_272);
    let coords: Vec<[f64; 3]> = ours.positions.iter().map(|p| p.to_array()).collect();
    let tree = octosurf::normals::PointTree::new_from_slice(&coords);
    let cos10 = 10f64.to_radians().cos();
    let (mut matched, mut close, mut wrong) = (0usize, 0usize, 0usize);
    for (p, n) in theirs.positions.iter().zip(&theirs.normals) {
        let nearest = tree.nearest_one::<kiddo::SquaredEuclidean>(&p.to_array());
        if nearest.distance.sqrt() > 1e-4 {
            continue;
        }
        matched += 1;
        let d = ours.normals[nearest.item as usize].dot(*n);
        close += usize::from(d >= cos10);
        wrong += usize::from(d < 0.0);
    }
    let (close, wrong) = (close as f64 / matched as f64, wrong as f64 / matched as f64);
    eprintln!("bunny: {matched} matched points, {close:.4} within 10°, {wrong:.4} wrong sign");
    assert!(matched as f64 > 0.95 * theirs.len() as f64);
    assert!(close > 0.8, "{close}");
    assert!(wrong < 0.02, "{wrong}");
}

#[test]
fn pcd_viewpoint_orients_normals_toward_the_sensor() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    // A cap seen from below: MST would point it up (+z, inward here), the viewpoint outward.
    let positions: Vec<DVec3> = clean_samples(&shape, 8_000, 7)
        .into_iter()
        .filter(|p| p.z < -0.3)
        .collect();
    let mut text = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n\
         VIEWPOINT 0 0 -5 1 0 0 0\nPOINTS {n}\nDATA ascii\n",
        n = positions.len()
    );
    for p in &positions {
        text.push_str(&format!("{} {} {}\n", p.x as f32, p.y as f32, p.z as f32));
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("cap.pcd");
    std::fs::write(&input, text).expect("write");
    for (extra, outward) in [(None, true), (Some("mst"), false)] {
        let output = dir.path().join("cap.ply");
        let mut args = vec![
            "normals",
            input.to_str().expect("utf-8"),
            "-o",
            output.to_str().expect("utf-8"),
            "--quiet",
        ];
        if let Some(mode) = extra {
            args.extend(["--orient", mode]);
        }
        let out = octosurf(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let cloud = read_cloud(&output);
        let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
        assert_eq!(right, if outward { 1.0 } else { 0.0 }, "orient {extra:?}");
    }
}

#[test]
fn normals_output_does_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().expect("temp dir");
    let shape = Shape::standard("double-torus", 1.0).expect("double torus");
    let input = dir.path().join("in.ply");
    write_positions(&input, &clean_samples(&shape, 8_000, 8));
    let mut outputs = Vec::new();
    for (threads, memory) in [("1", "1G"), ("2", "1G"), ("1", "500K"), ("2", "500K")] {
        let output = dir.path().join(format!("out-{threads}-{memory}.ply"));
        let out = octosurf(&[
            "normals",
            input.to_str().expect("utf-8"),
            "-o",
            output.to_str().expect("utf-8"),
            "--memory",
            memory,
            "--threads",
            threads,
            "--quiet",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        outputs.push(std::fs::read(&output).expect("read"));
    }
    assert_eq!(outputs[0], outputs[1], "in memory");
    assert_eq!(outputs[2], outputs[3], "out of core");
}

#[test]
fn points_with_nan_coordinates_are_left_out_in_both_paths() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions = clean_samples(&shape, 3_000, 9);
    let mut text = format!(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n\
         POINTS {n}\nDATA ascii\n",
        n = positions.len() + 1
    );
    text.push_str("nan nan nan\n");
    for p in &positions {
        text.push_str(&format!("{} {} {}\n", p.x as f32, p.y as f32, p.z as f32));
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("holes.pcd");
    std::fs::write(&input, text).expect("write");
    for memory in ["1G", "200K"] {
        let output = dir.path().join(format!("out-{memory}.ply"));
        let out = octosurf(&[
            "normals",
            input.to_str().expect("utf-8"),
            "-o",
            output.to_str().expect("utf-8"),
            "--memory",
            memory,
            "--quiet",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let cloud = read_cloud(&output);
        assert_eq!(cloud.len(), positions.len(), "memory {memory}");
        let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
        assert_eq!(right, 1.0, "memory {memory}");
    }
}

/// A torus cloud without normals, written as PLY (positions only).
fn torus_without_normals(dir: &std::path::Path, n: usize) -> std::path::PathBuf {
    let with = dir.join("with.ply");
    let run = crate::common::octosurf(&[
        "sample",
        "torus",
        "-n",
        &n.to_string(),
        "-o",
        with.to_str().expect("utf-8"),
        "-q",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mut mesh = octosurf::io::read_mesh(&with).expect("read");
    mesh.vertices.normals.clear();
    mesh.schema.normal_type = None;
    let without = dir.join("without.ply");
    octosurf::io::write_mesh(&without, &mesh, &octosurf::io::WriteOptions::default())
        .expect("write");
    without
}

#[test]
fn reconstruct_estimates_missing_normals_and_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = torus_without_normals(dir.path(), 30_000);
    let input = input.to_str().expect("utf-8");
    let job = dir.path().join("job");
    let job = job.to_str().expect("utf-8");

    let other_job = dir.path().join("refused");
    let other_job = other_job.to_str().expect("utf-8");
    let refused = crate::common::octosurf(&[
        "ingest",
        input,
        "--job",
        other_job,
        "--normals",
        "keep",
        "-q",
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("has no normals"));

    let out = dir.path().join("torus.ply");
    let args = [
        "reconstruct",
        input,
        "-o",
        out.to_str().expect("utf-8"),
        "--job",
        job,
        "--depth",
        "6",
    ];
    let run = crate::common::octosurf(&args);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(stderr.contains("estimated normals for"), "{stderr}");
    let mesh = octosurf::io::read_mesh(&out).expect("mesh");
    let report = octosurf::mesh::check(&mesh);
    assert!(report.watertight && report.oriented, "{report:?}");
    assert_eq!(report.genus, Some(1), "{report:?}");
    assert!(
        report.volume.is_some_and(|v| v > 0.0),
        "outward: {report:?}"
    );

    let first = std::fs::read(&out).expect("first");
    let again = crate::common::octosurf(&args);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("reusing estimated normals"));
    assert_eq!(std::fs::read(&out).expect("again"), first);
}

/// Mean distance from `mesh`'s vertices to the nearest of a dense sample of `truth`, over the
/// diagonal of `truth`'s box (a point-to-surface distance up to the sample spacing).
fn mean_distance_to(mesh: &octosurf::core::PolyMesh, truth: &octosurf::core::PolyMesh) -> f64 {
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use octosurf::sample::{sample_points, MeshSampler, SampleOptions};
    let sampler = MeshSampler::new(truth).expect("sampler");
    let options = SampleOptions {
        count: 400_000,
        ..SampleOptions::default()
    };
    let dense = sample_points(&sampler, &options).expect("samples");
    let coords: Vec<[f64; 3]> = dense.positions.iter().map(|p| p.to_array()).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&coords);
    let total: f64 = mesh
        .positions()
        .iter()
        .map(|p| {
            tree.nearest_one::<SquaredEuclidean>(&p.to_array())
                .distance
                .sqrt()
        })
        .sum();
    total / mesh.vertex_count() as f64 / truth.bounds().diagonal()
}

#[test]
fn the_bunny_from_its_raw_scans_is_as_close_as_from_the_oriented_cloud() {
    let (Some(conf), Some(oriented), Some(truth)) = (
        crate::common::shared_file("scans/bunny_range/bun.conf"),
        crate::common::shared_file("scans/bunny_oriented.ply"),
        crate::common::shared_file("meshes/bunny.off"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let reconstruct = |name: &str, source: &[&str]| {
        let out = dir.path().join(format!("{name}.ply"));
        let mut args = vec![
            "reconstruct",
            "-o",
            out.to_str().expect("utf-8"),
            "--depth",
            "6",
            "-q",
        ];
        args.extend_from_slice(source);
        let run = crate::common::octosurf(&args);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        octosurf::io::read_mesh(&out).expect("mesh")
    };
    let from_scans = reconstruct("scans", &["--scans", conf.to_str().expect("utf-8")]);
    let from_oriented = reconstruct("oriented", &[oriented.to_str().expect("utf-8")]);
    let truth = octosurf::io::read_mesh(&truth).expect("bunny.off");
    for mesh in [&from_scans, &from_oriented] {
        let report = octosurf::mesh::check(mesh);
        assert!(report.watertight && report.oriented, "{report:?}");
        assert_eq!(
            (report.components, report.genus),
            (1, Some(0)),
            "{report:?}"
        );
    }
    let scans = mean_distance_to(&from_scans, &truth);
    let reference = mean_distance_to(&from_oriented, &truth);
    eprintln!(
        "bunny at depth 6: raw scans {scans:.2e}, oriented cloud {reference:.2e} of the diagonal"
    );
    assert!(
        scans < 1.25 * reference + 1e-4,
        "raw scans {scans:.2e} vs oriented {reference:.2e}"
    );
}

/// Writes `cloud` with `schema` (PLY, binary).
fn write_cloud(path: &Path, schema: &PointSchema, cloud: &PointChunk) {
    let mut sink = io::create_sink(path, schema, &WriteOptions::default()).expect("sink");
    sink.write_vertices(cloud).expect("write");
    sink.finish().expect("finish");
}

/// A sphere with its true normals, every second one flipped, stored with float normals.
fn half_flipped_sphere(path: &Path, n: usize) -> PointChunk {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions = clean_samples(&shape, n, 12);
    let normals = positions
        .iter()
        .enumerate()
        .map(|(i, p)| shape.normal(*p) * if i % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let cloud = PointChunk {
        positions,
        normals,
        ..PointChunk::default()
    };
    let schema = PointSchema {
        normal_type: Some(ScalarType::F32),
        ..PointSchema::positions(ScalarType::F32)
    };
    write_cloud(path, &schema, &cloud);
    read_cloud(path)
}

/// Fraction of `normals` parallel (either sign) to `reference`, to float precision.
fn parallel(normals: &[DVec3], reference: &[DVec3]) -> f64 {
    let same = normals
        .iter()
        .zip(reference)
        .filter(|(a, b)| (a.dot(**b).abs() - 1.0).abs() < 1e-6)
        .count();
    same as f64 / normals.len() as f64
}

#[test]
fn reorient_makes_a_sphere_with_half_its_normals_flipped_consistent() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("flipped.ply");
    let stored = half_flipped_sphere(&input, 20_000);
    let (_, before) = agreement(&stored.positions, &stored.normals, |p| shape.normal(p));
    assert!((before - 0.5).abs() < 0.01, "{before} outward before");
    // In memory.
    let fixed = reorient(
        &stored.positions,
        &stored.normals,
        &NormalParams::default(),
        &Orientation::Mst,
    )
    .expect("reorient");
    let (_, right) = agreement(&stored.positions, &fixed.normals, |p| shape.normal(p));
    eprintln!("half-flipped sphere: {before:.4} outward before, {right:.4} after reorient");
    assert_eq!(right, 1.0);
    assert_eq!(parallel(&fixed.normals, &stored.normals), 1.0);
    // The verb, in memory and out of core (whose chunks must agree with each other too).
    for memory in ["1G", "900K"] {
        let output = dir.path().join(format!("fixed-{memory}.ply"));
        let out = octosurf(&[
            "normals",
            input.to_str().expect("utf-8"),
            "-o",
            output.to_str().expect("utf-8"),
            "--reorient",
            "--memory",
            memory,
            "--quiet",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let cloud = read_cloud(&output);
        assert_eq!(cloud.len(), stored.len());
        let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
        assert_eq!(right, 1.0, "memory {memory}");
        let truth: Vec<DVec3> = cloud.positions.iter().map(|p| shape.normal(*p)).collect();
        assert!(
            parallel(&cloud.normals, &truth) > 0.999,
            "directions were not kept"
        );
    }
    let none = dir.path().join("none.ply");
    write_positions(&none, &stored.positions);
    let refused = octosurf(&[
        "normals",
        none.to_str().expect("utf-8"),
        "-o",
        dir.path().join("x.ply").to_str().expect("utf-8"),
        "--reorient",
    ]);
    assert!(!refused.status.success());
}

#[test]
fn ingest_normals_reorient_gives_ingest_consistent_normals() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let dir = tempfile::tempdir().expect("temp dir");
    let input = dir.path().join("flipped.ply");
    half_flipped_sphere(&input, 10_000);
    let job = dir.path().join("job");
    let out = octosurf(&[
        "ingest",
        input.to_str().expect("utf-8"),
        "--job",
        job.to_str().expect("utf-8"),
        "--depth",
        "5",
        "--normals",
        "reorient",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("reoriented normals for"), "{stderr}");
    let companion = job.join("normals/input-000-reoriented.ply");
    let cloud = read_cloud(&companion);
    let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    assert_eq!(right, 1.0);
}

/// The caps z > 0.3 and z < -0.3 of the unit sphere, as two files without normals.
fn two_caps(dir: &Path) -> [std::path::PathBuf; 2] {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions = clean_samples(&shape, 16_000, 13);
    let top: Vec<DVec3> = positions.iter().copied().filter(|p| p.z > 0.3).collect();
    let bottom: Vec<DVec3> = positions.iter().copied().filter(|p| p.z < -0.3).collect();
    let paths = [dir.join("top.ply"), dir.join("bottom.ply")];
    write_positions(&paths[0], &top);
    write_positions(&paths[1], &bottom);
    paths
}

#[test]
fn each_input_faces_its_own_viewpoint() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let dir = tempfile::tempdir().expect("temp dir");
    let inputs = two_caps(dir.path()).to_vec();
    let job = dir.path().join("job");
    let mut options = PrepareOptions {
        mode: NormalsMode::Auto,
        normals: NormalParams::default(),
        viewpoints: vec![DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.3, 0.0, -5.0)],
        memory: 1 << 30,
        force: false,
    };
    let (paths, estimated) = prepare_inputs(&inputs, &job, &options).expect("prepare");
    assert_eq!(estimated.len(), 2);
    for (path, e) in paths.iter().zip(&estimated) {
        assert!(matches!(e.orientation, Orientation::Viewpoint(_)));
        let cloud = read_cloud(path);
        let (close, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
        eprintln!(
            "{}: {close:.4} within 10°, {right:.4} facing its viewpoint",
            e.input.display()
        );
        assert_eq!(right, 1.0, "{}", e.input.display());
    }
    // Without viewpoints the bottom cap is seeded upward by MST: inward.
    options.viewpoints.clear();
    options.force = true;
    let (paths, _) = prepare_inputs(&inputs, &job, &options).expect("prepare");
    let cloud = read_cloud(&paths[1]);
    let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    assert_eq!(right, 0.0);
    options.viewpoints = vec![DVec3::Z; 3];
    assert!(prepare_inputs(&inputs, &job, &options).is_err());
    // The verbs take repeated --viewpoint, one per input.
    let out = octosurf(&[
        "ingest",
        inputs[0].to_str().expect("utf-8"),
        inputs[1].to_str().expect("utf-8"),
        "--job",
        dir.path().join("job2").to_str().expect("utf-8"),
        "--depth",
        "5",
        "--viewpoint",
        "0,0,5",
        "--viewpoint",
        "0,0,-5",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("facing the viewpoint 0,0,-5"), "{stderr}");
}

/// The bottom cap of the unit sphere with a per-point sensor at 3 p (outside, along the
/// radius), a colour and an `intensity` from the position.
fn cap_with_sensors_and_colours(path: &Path, prefix: &str) -> PointChunk {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let positions: Vec<DVec3> = clean_samples(&shape, 20_000, 14)
        .into_iter()
        .filter(|p| p.z < -0.2)
        .collect();
    let mut cloud = PointChunk {
        colors: positions
            .iter()
            .map(|p| [(p.x * 100.0 + 128.0) as u8, (p.y * 100.0 + 128.0) as u8, 7])
            .collect(),
        extras: vec![Vec::new(); 4],
        ..PointChunk::default()
    };
    for p in &positions {
        cloud.extras[0].push((p.x + p.y) as f32 as f64);
        for (axis, column) in cloud.extras[1..].iter_mut().enumerate() {
            column.push((3.0 * p[axis]) as f32 as f64);
        }
    }
    cloud.positions = positions;
    let schema = PointSchema {
        has_colors: true,
        extras: vec![
            ("intensity".into(), ScalarType::F32),
            (format!("{prefix}x"), ScalarType::F32),
            (format!("{prefix}y"), ScalarType::F32),
            (format!("{prefix}z"), ScalarType::F32),
        ],
        ..PointSchema::positions(ScalarType::F32)
    };
    write_cloud(path, &schema, &cloud);
    read_cloud(path)
}

#[test]
fn per_point_sensors_orient_and_every_property_survives_both_paths() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let dir = tempfile::tempdir().expect("temp dir");
    for prefix in ["sensor_", "vp_"] {
        let input = dir.path().join(format!("cap-{prefix}.ply"));
        let stored = cap_with_sensors_and_colours(&input, prefix);
        let by_position: std::collections::HashMap<[u64; 3], usize> = stored
            .positions
            .iter()
            .enumerate()
            .map(|(i, p)| (key(*p), i))
            .collect();
        for memory in ["1G", "400K"] {
            let output = dir.path().join(format!("out-{prefix}-{memory}.ply"));
            let out = octosurf(&[
                "normals",
                input.to_str().expect("utf-8"),
                "-o",
                output.to_str().expect("utf-8"),
                "--memory",
                memory,
            ]);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success(), "{stderr}");
            let mesh = io::read_mesh(&output).expect("read");
            let cloud = &mesh.vertices;
            assert_eq!(cloud.len(), stored.len());
            let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
            assert_eq!(right, 1.0, "{prefix} {memory}: {stderr}");
            let names: Vec<&str> = mesh.schema.extras.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(
                names,
                [
                    "intensity",
                    &format!("{prefix}x"),
                    &format!("{prefix}y"),
                    &format!("{prefix}z"),
                    "confidence"
                ]
            );
            assert!(mesh.schema.has_colors);
            for (i, p) in cloud.positions.iter().enumerate() {
                let j = by_position[&key(*p)];
                assert_eq!(cloud.colors[i], stored.colors[j], "{memory}: colour of {p}");
                for e in 0..4 {
                    assert_eq!(
                        cloud.extras[e][i], stored.extras[e][j],
                        "{memory}: extra {e}"
                    );
                }
            }
        }
    }
}

#[test]
fn out_of_core_regions_stay_within_the_memory_budget() {
    let shape = Shape::standard("torus", 1.0).expect("torus");
    let positions = clean_samples(&shape, 30_000, 15);
    for memory in [600_000u64, 2_000_000] {
        let (_, _, _, cloud, stats) = chunked_and_in_memory(&positions, memory, Orientation::Mst);
        let per_point = bytes_per_point(&NormalParams::default());
        eprintln!(
            "memory {memory}: {stats:?}, largest region {} bytes",
            stats.max_region as u64 * per_point
        );
        assert_eq!(cloud.len(), positions.len());
        assert!(!stats.over_budget);
        assert!(stats.max_region as u64 * per_point <= memory, "{stats:?}");
    }
}

#[test]
fn stale_companions_are_estimated_again_when_their_options_or_input_change() {
    let shape = Shape::standard("sphere", 1.0).expect("sphere");
    let dir = tempfile::tempdir().expect("temp dir");
    let [top, _] = two_caps(dir.path());
    let inputs = vec![top.clone()];
    let job = dir.path().join("job");
    let mut options = PrepareOptions {
        mode: NormalsMode::Auto,
        normals: NormalParams::default(),
        viewpoints: vec![DVec3::new(0.0, 0.0, 5.0)],
        memory: 1 << 30,
        force: false,
    };
    let prepare = |options: &PrepareOptions| {
        let (paths, mut estimated) = prepare_inputs(&inputs, &job, options).expect("prepare");
        let e = estimated.pop().expect("one companion");
        (read_cloud(&paths[0]), e)
    };
    // Made, then reused as long as nothing changes.
    let (cloud, e) = prepare(&options);
    assert!(e.computed_now && e.redone.is_none());
    let record = JobDir::new(&job).normals_record(0, false);
    assert!(record.is_file());
    let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    assert_eq!(right, 1.0, "facing the viewpoint above: outward");
    let (again, e) = prepare(&options);
    assert!(!e.computed_now && e.redone.is_none());
    assert_eq!(again.normals, cloud.normals);

    // Another viewpoint: redone, and the normals now face it (inward on the top cap).
    options.viewpoints = vec![DVec3::new(0.0, 0.0, -5.0)];
    let (cloud, e) = prepare(&options);
    let why = e.redone.expect("redone");
    assert!(
        e.computed_now && why.contains("orientation viewpoint"),
        "{why}"
    );
    let (_, right) = agreement(&cloud.positions, &cloud.normals, |p| shape.normal(p));
    assert_eq!(right, 0.0, "facing the viewpoint below: inward");
    assert!(!prepare(&options).1.computed_now);

    // Another k, another radius, MST instead of a viewpoint, then another budget for MST.
    options.normals.k = 8;
    let why = prepare(&options).1.redone.expect("redone for k");
    assert!(why.contains("k 16 -> 8"), "{why}");
    options.normals.radius = Some(0.25);
    let why = prepare(&options).1.redone.expect("redone for the radius");
    assert!(why.contains("radius none -> 0.25"), "{why}");
    options.viewpoints.clear();
    let (cloud, e) = prepare(&options);
    assert_eq!(e.orientation, Orientation::Mst);
    assert!(e.redone.expect("redone for MST").contains("-> mst"));
    assert!(cloud.normals.iter().all(|n| n.is_finite()));
    options.memory = 1 << 29;
    let why = prepare(&options).1.redone.expect("redone for the budget");
    assert!(why.contains("memory budget"), "{why}");
    assert!(!prepare(&options).1.computed_now);

    // A changed input, and a companion without a record (e.g. from an older octosurf).
    let shape_points = clean_samples(&shape, 4_000, 21);
    let fewer: Vec<DVec3> = shape_points.into_iter().filter(|p| p.z > 0.3).collect();
    write_positions(&top, &fewer);
    let (cloud, e) = prepare(&options);
    assert!(e.redone.expect("redone for the input").contains("changed"));
    assert_eq!(cloud.len(), fewer.len());
    std::fs::remove_file(&record).expect("rm");
    let why = prepare(&options).1.redone.expect("redone without a record");
    assert!(why.contains("no record"), "{why}");
    assert!(!prepare(&options).1.computed_now);

    // Through the verb: a finished job asked for other normals redoes the companion and then
    // refuses to mix it with the octree made from the old one, until --force.
    let job = dir.path().join("job-cli");
    let ingest = |k: &str, force: bool| {
        let mut args = vec![
            "ingest",
            top.to_str().expect("utf-8"),
            "--job",
            job.to_str().expect("utf-8"),
            "--depth",
            "5",
            "--normals-k",
            k,
        ];
        if force {
            args.push("--force");
        }
        octosurf(&args)
    };
    let run = ingest("16", false);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let run = ingest("12", false);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("(k 16 -> 12): redoing them"), "{stderr}");
    assert!(
        !run.status.success() && stderr.contains("--force"),
        "{stderr}"
    );
    let run = ingest("12", true);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    assert!(!stderr.contains("redoing"), "{stderr}");
}
