//! Sample weights (`--confidence`): a cloud whose weights are all 1 gives the store and solve
//! bytes of one without weights; node weight sums are the sums of the confidences, in the
//! streaming ingest as in the reference builder; zero weights are dropped and counted, bad
//! ones refused naming the file and vertex; and the weights matter: low-confidence outliers
//! pull a weighted reconstruction less off the true sphere than an unweighted one.

use std::path::{Path, PathBuf};

use glam::DVec3;
use octosurf::core::{PointChunk, PointSchema, PolyMesh, ScalarType};
use octosurf::ingest::{self, Confidence, Control, FileInputs, IngestParams, Outcome};
use octosurf::io::{write_mesh, WriteOptions};
use octosurf::octree::build::{self, Frame};
use octosurf::octree::OctreeStore;
use octosurf::sample::Rng;

use crate::common::{octosurf, octosurf_ok};

/// A cloud: positions, normals (or none) and an optional `confidence` column.
struct Cloud {
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
    confidence: Option<Vec<f64>>,
}

impl Cloud {
    /// `n` points on the unit sphere with exact normals, all of weight `weight` (`None`: no
    /// confidence column).
    fn sphere(n: usize, weight: Option<f64>, seed: u64) -> Cloud {
        let mut rng = Rng::new(seed);
        let normals: Vec<DVec3> = (0..n).map(|_| rng.unit_vector()).collect();
        Cloud {
            positions: normals.clone(),
            confidence: weight.map(|w| vec![w; n]),
            normals,
        }
    }

    /// The unit sphere (`n` points, confidence 1) plus `outliers` points up to 25% off it
    /// radially with random normals and confidence `low`, shuffled in.
    fn with_outliers(n: usize, outliers: usize, low: f64, seed: u64) -> Cloud {
        let mut cloud = Cloud::sphere(n, Some(1.0), seed);
        let mut rng = Rng::new(seed + 1000);
        for _ in 0..outliers {
            let r = 1.0 + rng.range(-0.25, 0.25);
            let at = (rng.uniform() * cloud.positions.len() as f64) as usize;
            let p = rng.unit_vector() * r;
            let n = rng.unit_vector();
            cloud.positions.insert(at, p);
            cloud.normals.insert(at, n);
            if let Some(c) = &mut cloud.confidence {
                c.insert(at, low);
            }
        }
        cloud
    }

    /// Writes the cloud as a binary PLY (with normals when `normals`).
    fn write(&self, path: &Path, normals: bool) {
        let mut schema = PointSchema::positions(ScalarType::F32);
        let mut vertices = PointChunk {
            positions: self.positions.clone(),
            ..PointChunk::default()
        };
        if normals {
            schema.normal_type = Some(ScalarType::F32);
            vertices.normals = self.normals.clone();
        }
        if let Some(c) = &self.confidence {
            schema.extras.push(("confidence".into(), ScalarType::F32));
            vertices.extras.push(c.clone());
        }
        let mesh = PolyMesh {
            vertices,
            schema,
            ..PolyMesh::default()
        };
        write_mesh(path, &mesh, &WriteOptions::default()).expect("write the cloud");
    }
}

/// Every file under `dir` (recursively, by relative path) with its bytes, leaving out
/// `state.bin` files (which hold timings), the solver's scratch folder and the marker and
/// checksums of a store not yet flushed to disk (`octree::flush`: where the store is, not
/// what).
fn tree_bytes(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("folder") {
            let path = e.expect("entry").path();
            let name = path
                .file_name()
                .expect("name")
                .to_string_lossy()
                .into_owned();
            if path.is_dir() {
                if name != "scratch" {
                    stack.push(path);
                }
            } else if name != "state.bin" && !octosurf::octree::flush::is_bookkeeping(&name) {
                let bytes = std::fs::read(&path).expect("read");
                out.push((path.strip_prefix(dir).expect("inside").to_path_buf(), bytes));
            }
        }
    }
    out.sort();
    out
}

fn assert_same_tree(a: &Path, b: &Path) {
    let (x, y) = (tree_bytes(a), tree_bytes(b));
    let names = |v: &[(PathBuf, Vec<u8>)]| v.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&x), names(&y));
    for ((name, bx), (_, by)) in x.iter().zip(&y) {
        assert!(bx == by, "{} differs", name.display());
    }
}

fn ingest_and_solve(input: &Path, job: &Path, extra: &[&str]) -> String {
    let (input, job) = (input.to_str().expect("utf-8"), job.to_str().expect("utf-8"));
    let mut args = vec!["ingest", input, "--job", job, "--depth", "6"];
    args.extend_from_slice(extra);
    let said = octosurf_ok(&args);
    octosurf_ok(&["--quiet", "solve", "--job", job]);
    said
}

#[test]
fn weights_all_one_give_the_store_and_solve_bytes_of_no_weights() {
    let dir = tempfile::tempdir().expect("tempdir");
    let plain = dir.path().join("plain.ply");
    let ones = dir.path().join("ones.ply");
    let halves = dir.path().join("halves.ply");
    Cloud::sphere(6000, None, 7).write(&plain, true);
    Cloud::sphere(6000, Some(1.0), 7).write(&ones, true);
    Cloud::sphere(6000, Some(0.5), 7).write(&halves, true);
    let jobs = ["plain", "ones", "ones-none", "halves"].map(|n| dir.path().join(n));
    ingest_and_solve(&plain, &jobs[0], &[]);
    let said = ingest_and_solve(&ones, &jobs[1], &["--confidence", "confidence"]);
    assert!(said.contains("is 1 for every kept point"), "{said}");
    ingest_and_solve(&ones, &jobs[2], &["--confidence", "none"]);
    ingest_and_solve(&halves, &jobs[3], &[]);
    for job in &jobs[1..3] {
        assert_same_tree(&jobs[0].join("octree"), &job.join("octree"));
        assert_same_tree(&jobs[0].join("solve"), &job.join("solve"));
    }
    // Weights of 0.5 everywhere do make a weighted store (normals of length 0.5).
    let half = OctreeStore::open(&jobs[3].join("octree")).expect("open");
    let one = OctreeStore::open(&jobs[0].join("octree")).expect("open");
    build::validate(&half).expect("valid weighted store");
    assert!(half.weighted_normals() && !one.weighted_normals());
    let root = half.record(0, 0);
    assert!((root.weight_sum - 3000.0).abs() < 1e-3, "{root:?}");
}

#[test]
fn node_weight_sums_are_the_sums_of_the_confidences_and_ingest_equals_the_reference() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("cloud.ply");
    let mut cloud = Cloud::sphere(5000, Some(1.0), 11);
    let mut rng = Rng::new(12);
    let confidence: Vec<f64> = (0..5000)
        .map(|i| match i % 50 {
            0 => 0.0,
            _ => (0.05 + 0.95 * rng.uniform()) as f32 as f64,
        })
        .collect();
    cloud.confidence = Some(confidence.clone());
    cloud.write(&input, true);
    let inputs = FileInputs::new(vec![input.clone()]);
    // A tight budget (sorted runs merged from disk) and a roomy one (sorted in memory).
    for (name, memory) in [("runs", 1u64 << 20), ("memory", 64 << 20)] {
        let job = dir.path().join(name);
        let params = IngestParams {
            depth: 6,
            memory,
            force: false,
            confidence: Confidence::Auto,
        };
        let control = Control {
            merge_checkpoint_points: Some(700),
            ..Control::default()
        };
        let Outcome::Built(report) =
            ingest::ingest(&job, &inputs, &params, &control).expect("ingest")
        else {
            panic!("a new job is built");
        };
        assert_eq!(report.dropped_zero_weights, 100);
        assert_eq!(report.points_kept, 4900);
        assert!(report.weighted);
        let store = OctreeStore::open(&job.join("octree")).expect("open");
        build::validate(&store).expect("valid");
        let expected: f64 = confidence.iter().sum();
        for d in 0..=6 {
            let total: f64 = store.level(d).iter().map(|n| n.weight_sum).sum();
            assert!(
                (total - expected).abs() < 1e-5 * expected,
                "level {d}: {total} vs Σ confidence {expected}"
            );
        }
        // Each stored normal's length is its point's confidence.
        let mut lengths: Vec<f64> = store
            .normals()
            .iter()
            .map(|n| n.iter().map(|&c| f64::from(c).powi(2)).sum::<f64>().sqrt())
            .collect();
        let mut kept: Vec<f64> = confidence.iter().copied().filter(|&c| c > 0.0).collect();
        lengths.sort_by(f64::total_cmp);
        kept.sort_by(f64::total_cmp);
        for (l, c) in lengths.iter().zip(&kept) {
            assert!((l - c).abs() < 1e-6, "normal length {l} for confidence {c}");
        }
        // The reference builder makes the same bytes from the same weighted points.
        let h = store.header();
        let frame = Frame {
            origin: h.origin,
            scale: h.scale,
            input_bounds: h.input_bounds,
        };
        let (mut points, mut weights) = (Vec::new(), Vec::new());
        for i in (0..5000).filter(|&i| confidence[i] > 0.0) {
            let p = cloud.positions[i].as_vec3().as_dvec3();
            let n = cloud.normals[i].as_vec3().as_dvec3();
            points.push((frame.to_unit(p), n, 0u16));
            weights.push(confidence[i]);
        }
        let reference = dir.path().join(format!("{name}-reference"));
        build::write_store_with(&reference, &points, None, Some(&weights), 6, &frame)
            .expect("reference");
        assert_same_tree(&reference, &job.join("octree"));
    }
}

#[test]
fn bad_weights_missing_properties_and_changed_options_are_refused_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (name, bad) in [("negative", -0.5), ("nan", f64::NAN)] {
        let input = dir.path().join(format!("{name}.ply"));
        let mut cloud = Cloud::sphere(500, Some(1.0), 3);
        if let Some(c) = &mut cloud.confidence {
            c[37] = bad;
        }
        cloud.write(&input, true);
        let job = dir.path().join(format!("job-{name}"));
        let out = octosurf(&[
            "--quiet",
            "ingest",
            input.to_str().expect("utf-8"),
            "--job",
            job.to_str().expect("utf-8"),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "a {name} weight is refused");
        assert!(
            stderr.contains(&format!("{name}.ply")) && stderr.contains("vertex 37"),
            "names the file and vertex: {stderr}"
        );
    }
    let input = dir.path().join("good.ply");
    Cloud::sphere(500, Some(0.8), 3).write(&input, true);
    let (input, job) = (
        input.to_str().expect("utf-8").to_string(),
        dir.path().join("job"),
    );
    let job = job.to_str().expect("utf-8");
    let out = octosurf(&[
        "--quiet",
        "ingest",
        &input,
        "--job",
        job,
        "--confidence",
        "quality",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("good.ply") && stderr.contains("\"quality\""),
        "{stderr}"
    );
    octosurf_ok(&["--quiet", "ingest", &input, "--job", job, "--depth", "5"]);
    let out = octosurf(&[
        "--quiet",
        "ingest",
        &input,
        "--job",
        job,
        "--depth",
        "5",
        "--confidence",
        "none",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("--confidence auto, not none") && stderr.contains("--force"),
        "{stderr}"
    );
    octosurf_ok(&[
        "--quiet",
        "ingest",
        &input,
        "--job",
        job,
        "--depth",
        "5",
        "--confidence",
        "none",
        "--force",
    ]);
    let store = OctreeStore::open(&Path::new(job).join("octree")).expect("open");
    assert!(!store.weighted_normals());
    let info = octosurf(&["info", job]);
    assert!(String::from_utf8_lossy(&info.stdout).contains("--confidence none"));
}

/// Mean distance of a mesh's vertices to the unit sphere.
fn mean_sphere_distance(mesh: &Path) -> f64 {
    let mesh = octosurf::io::read_mesh(mesh).expect("read the mesh");
    let p = &mesh.vertices.positions;
    assert!(p.len() > 1000, "a real surface: {} vertices", p.len());
    p.iter().map(|v| (v.length() - 1.0).abs()).sum::<f64>() / p.len() as f64
}

/// Reconstructs `input` at depth 6 with `--confidence confidence`, returns the mesh's mean
/// distance to the unit sphere.
fn reconstruct_distance(dir: &Path, input: &Path, confidence: &str) -> f64 {
    let out = dir.join(format!("{confidence}.ply"));
    let job = dir.join(format!("job-{confidence}"));
    let said = octosurf_ok(&[
        "--quiet",
        "reconstruct",
        input.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--job",
        job.to_str().expect("utf-8"),
        "--depth",
        "6",
        "--confidence",
        confidence,
    ]);
    if said.contains("estimated normals") && confidence == "auto" {
        assert!(said.contains("confidence is the sample weight"), "{said}");
    }
    mean_sphere_distance(&out)
}

#[test]
fn low_confidence_outliers_pull_a_weighted_reconstruction_less() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("outliers.ply");
    // 15% of the points are off the surface with random normals and confidence 0.05.
    Cloud::with_outliers(8000, 1200, 0.05, 5).write(&input, true);
    let weighted = reconstruct_distance(dir.path(), &input, "auto");
    let unweighted = reconstruct_distance(dir.path(), &input, "none");
    eprintln!("mean distance to the sphere: weighted {weighted:.6}, unweighted {unweighted:.6}");
    // Measured: 0.00040 against 0.00117 (cells are 0.021 wide).
    assert!(
        weighted < 0.6 * unweighted,
        "weighted {weighted} vs unweighted {unweighted}"
    );
}

#[test]
fn estimated_confidences_make_a_noisy_cloud_no_worse() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("noisy.ply");
    // No normals: they are estimated, and points off the surface get lower confidence.
    let mut cloud = Cloud::with_outliers(8000, 800, 1.0, 9);
    cloud.confidence = None;
    cloud.write(&input, false);
    let weighted = reconstruct_distance(dir.path(), &input, "auto");
    let unweighted = reconstruct_distance(dir.path(), &input, "none");
    eprintln!("mean distance to the sphere: weighted {weighted:.6}, unweighted {unweighted:.6}");
    assert!(
        weighted <= unweighted,
        "weighted {weighted} vs unweighted {unweighted}"
    );
}
