//! Ingest: the streaming store equals the in-memory reference byte for byte, survives being
//! stopped at every unit and killed at random moments, refuses changed inputs and options,
//! stays within its memory budget, and `octosurf info` describes the job.

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;
use octosurf::core::{PointChunk, PointSchema, ScalarType};
use octosurf::ingest::{self, Control, IngestParams, Outcome, SourceInputs, SyntheticSphere};
use octosurf::io::{PointSource, SourceInfo};
use octosurf::octree::build::{self, Frame};
use octosurf::octree::OctreeStore;

use crate::common::octosurf;

mod restart;
mod tasks;

/// Every file of a store folder, by name, with its bytes; not the marker and checksums of a
/// store not yet flushed to disk (`octree::flush`), which say where the store is, not what.
fn store_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("store folder")
        .filter(|e| {
            e.as_ref().map_or(true, |e| {
                !octosurf::octree::flush::is_bookkeeping(&e.file_name().to_string_lossy())
            })
        })
        .map(|e| {
            let e = e.expect("entry");
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).expect("read"),
            )
        })
        .collect();
    out.sort();
    out
}

fn assert_same_store(a: &Path, b: &Path) {
    let (x, y) = (store_bytes(a), store_bytes(b));
    let names = |v: &[(String, Vec<u8>)]| v.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&x), names(&y));
    for ((name, bx), (_, by)) in x.iter().zip(&y) {
        assert!(
            bx == by,
            "{name} differs ({} vs {} bytes)",
            bx.len(),
            by.len()
        );
    }
}

/// Input `i` of a test cloud: a synthetic sphere per input, of different sizes.
fn spheres(
    sizes: &[u64],
) -> SourceInputs<impl Fn(usize) -> octosurf::Result<Box<dyn PointSource>> + Sync> {
    let sizes = sizes.to_vec();
    let names = sizes
        .iter()
        .map(|n| format!("synthetic:sphere:{n}:bad=97"))
        .collect();
    SourceInputs::new(names, move |i| {
        Ok(Box::new(SyntheticSphere::new(sizes[i], 97)) as Box<dyn PointSource>)
    })
}

fn small_params(depth: u8) -> IngestParams {
    IngestParams {
        depth,
        memory: 1 << 20,
        force: false,
        ..IngestParams::default()
    }
}

fn often() -> Control {
    Control {
        merge_checkpoint_points: Some(2500),
        ..Control::default()
    }
}

/// The points `ingest` keeps, in input order, as `write_store` takes them.
fn reference_points(sizes: &[u64], frame: &Frame) -> Vec<(DVec3, DVec3, u16)> {
    let mut pts = Vec::new();
    for (i, &n) in sizes.iter().enumerate() {
        let s = SyntheticSphere::new(n, 97);
        for k in 0..n {
            let (p, nrm) = s.point(k);
            if build::is_valid_point(p, nrm) {
                pts.push((frame.to_unit(p), nrm, i as u16));
            }
        }
    }
    pts
}

fn frame_of(store: &OctreeStore) -> Frame {
    let h = store.header();
    Frame {
        origin: h.origin,
        scale: h.scale,
        input_bounds: h.input_bounds,
    }
}

#[test]
fn streaming_store_is_byte_identical_to_the_reference_builder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let sizes = [9000, 5000];
    let outcome =
        ingest::ingest(&job, &spheres(&sizes), &small_params(7), &often()).expect("ingest");
    let Outcome::Built(report) = outcome else {
        panic!("a new job is built");
    };
    assert!(report.runs > 1, "the budget forces several runs");
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    build::validate(&store).expect("valid store");
    let dropped = 2 * (9000 / 97 / 2) + 5000 / 97;
    assert!(report.points_in == 14000 && report.points_kept + dropped as u64 >= 14000 - 1);
    assert_eq!(store.point_count(), report.points_kept);
    // Points of the second input carry source 1.
    assert_eq!(
        store.sources().iter().filter(|&&s| s == 1).count() as u64,
        5000 - 5000 / 97
    );
    let reference = dir.path().join("reference");
    let frame = frame_of(&store);
    build::write_store(&reference, &reference_points(&sizes, &frame), 7, &frame)
        .expect("reference");
    assert_same_store(&job.join("octree"), &reference);
    // The frame holds the cloud with the 1.1 margin: the sphere of radius 2 spans 4 units.
    assert!((frame.scale - 4.4).abs() < 1e-3, "scale {}", frame.scale);
}

/// A budget the test clouds fit in, so the spill sorts them in memory without runs.
fn roomy_params(depth: u8) -> IngestParams {
    IngestParams {
        depth,
        memory: 64 << 20,
        force: false,
        ..IngestParams::default()
    }
}

#[test]
fn a_cloud_that_fits_the_budget_is_sorted_in_memory_with_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sizes = [9000, 5000];
    let roomy = dir.path().join("roomy");
    let Outcome::Built(report) =
        ingest::ingest(&roomy, &spheres(&sizes), &roomy_params(7), &often()).expect("ingest")
    else {
        panic!("a new job is built");
    };
    assert_eq!(report.runs, 1, "the whole cloud is one in-memory run");
    let tight = dir.path().join("tight");
    let Outcome::Built(tight_report) =
        ingest::ingest(&tight, &spheres(&sizes), &small_params(7), &often()).expect("ingest")
    else {
        panic!("a new job is built");
    };
    assert!(tight_report.runs > 1, "the small budget spills runs");
    assert_same_store(&roomy.join("octree"), &tight.join("octree"));
    // Pieces of a few hundred points: the in-memory merge writes every level from dozens
    // of pieces at their counted offsets, with the same bytes.
    let pieces = dir.path().join("pieces");
    let small_pieces = Control {
        merge_piece_points: Some(300),
        ..often()
    };
    ingest::ingest(&pieces, &spheres(&sizes), &roomy_params(7), &small_pieces).expect("ingest");
    assert_same_store(&roomy.join("octree"), &pieces.join("octree"));
    let store = OctreeStore::open(&roomy.join("octree")).expect("open");
    let reference = dir.path().join("reference");
    let frame = frame_of(&store);
    build::write_store(&reference, &reference_points(&sizes, &frame), 7, &frame)
        .expect("reference");
    assert_same_store(&roomy.join("octree"), &reference);
}

#[test]
fn stopping_an_in_memory_ingest_after_any_unit_then_resuming_gives_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sizes = [4000, 3000];
    let whole = dir.path().join("whole");
    ingest::ingest(&whole, &spheres(&sizes), &small_params(6), &often()).expect("whole");
    let job = dir.path().join("stopped");
    let mut stops = 0;
    loop {
        let control = Control {
            stop_after_units: Some(1),
            ..often()
        };
        match ingest::ingest(&job, &spheres(&sizes), &roomy_params(6), &control) {
            Ok(_) => break,
            Err(e) => {
                assert!(e.to_string().contains("stopped after"), "{e}");
                stops += 1;
                assert!(stops < 100, "no progress");
            }
        }
    }
    // Two scans, the in-memory spill and merge as one unit, seven levels, the finish.
    assert_eq!(stops, 11);
    assert_same_store(&whole.join("octree"), &job.join("octree"));
}

#[test]
fn depth_sixteen_works_and_matches_the_reference() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let sizes = [3000];
    ingest::ingest(&job, &spheres(&sizes), &small_params(16), &often()).expect("ingest");
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    build::validate(&store).expect("valid");
    assert_eq!(store.depth(), 16);
    let reference = dir.path().join("reference");
    let frame = frame_of(&store);
    build::write_store(&reference, &reference_points(&sizes, &frame), 16, &frame)
        .expect("reference");
    assert_same_store(&job.join("octree"), &reference);
}

#[test]
fn stopping_after_any_unit_then_resuming_gives_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let sizes = [7000, 3000];
    let whole = dir.path().join("whole");
    ingest::ingest(&whole, &spheres(&sizes), &small_params(6), &often()).expect("whole");
    let job = dir.path().join("stopped");
    let mut stops = 0;
    loop {
        let control = Control {
            stop_after_units: Some(1),
            ..often()
        };
        match ingest::ingest(&job, &spheres(&sizes), &small_params(6), &control) {
            Ok(Outcome::Built(_)) => break,
            // Stopped right after the last unit: complete.
            Ok(Outcome::AlreadyDone) => break,
            Err(e) => {
                assert!(e.to_string().contains("stopped after"), "{e}");
                stops += 1;
                assert!(stops < 200, "no progress");
            }
        }
    }
    assert!(stops > 10, "the job has many units ({stops} stops)");
    assert_same_store(&whole.join("octree"), &job.join("octree"));
    let again = ingest::ingest(&job, &spheres(&sizes), &small_params(6), &often()).expect("again");
    assert_eq!(again, Outcome::AlreadyDone);
}

#[test]
fn a_cloud_of_only_invalid_points_is_refused_saying_why_each_was_dropped() {
    let dir = tempfile::tempdir().expect("tempdir");
    let inputs = SourceInputs::new(vec!["synthetic:sphere:1000:bad=1".into()], |_| {
        Ok(Box::new(SyntheticSphere::new(1000, 1)) as Box<dyn PointSource>)
    });
    let outcome = ingest::ingest(dir.path(), &inputs, &small_params(4), &Control::default());
    let Err(octosurf::Error::Job { message, .. }) = outcome else {
        panic!("refused: {outcome:?}");
    };
    assert!(message.contains("no usable points"), "{message}");
    assert!(
        message.contains("500 with a NaN or infinite coordinate"),
        "{message}"
    );
    assert!(
        message.contains("500 with a zero or non-finite normal"),
        "{message}"
    );
    assert!(
        !dir.path().join("octree").exists(),
        "no empty store is built"
    );
}

#[test]
fn changed_inputs_or_options_are_refused_and_force_starts_over() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    ingest::ingest(&job, &spheres(&[2000]), &small_params(5), &often()).expect("first");
    let err =
        ingest::ingest(&job, &spheres(&[2000]), &small_params(6), &often()).expect_err("depth");
    // The library names the option's field; the command line says `--depth` (cli::words).
    assert!(
        err.to_string()
            .contains("made with depth 5, not 6; ingest with force")
            && !err.to_string().contains("--"),
        "{err}"
    );
    let err =
        ingest::ingest(&job, &spheres(&[2001]), &small_params(5), &often()).expect_err("input");
    assert!(
        err.to_string().contains("synthetic:sphere:2000:bad=97"),
        "{err}"
    );
    let err =
        ingest::ingest(&job, &spheres(&[2000, 10]), &small_params(5), &often()).expect_err("count");
    assert!(err.to_string().contains("1 inputs, not 2"), "{err}");
    let forced = IngestParams {
        force: true,
        ..small_params(6)
    };
    let outcome = ingest::ingest(&job, &spheres(&[2001]), &forced, &often()).expect("force");
    assert!(matches!(outcome, Outcome::Built(r) if r.points_in == 2001));
    assert_eq!(
        OctreeStore::open(&job.join("octree"))
            .expect("open")
            .depth(),
        6
    );
}

/// A source with normals whose reading fails.
struct Unreadable(PointSchema);

impl PointSource for Unreadable {
    fn schema(&self) -> &PointSchema {
        &self.0
    }
    fn point_count(&self) -> Option<u64> {
        Some(10)
    }
    fn read_chunk(&mut self, _chunk: &mut PointChunk, _max: usize) -> octosurf::Result<usize> {
        Err(octosurf::Error::format("broken.ply", "truncated body"))
    }
    fn info(&self) -> SourceInfo {
        SourceInfo::default()
    }
}

#[test]
fn a_job_that_failed_before_its_first_unit_does_not_hold_a_rerun_to_its_inputs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let broken = SourceInputs::new(vec!["broken.ply".to_string()], |_| {
        Ok(Box::new(Unreadable(PointSchema {
            normal_type: Some(ScalarType::F32),
            ..PointSchema::positions(ScalarType::F32)
        })) as Box<dyn PointSource>)
    });
    let err = ingest::ingest(dir.path(), &broken, &small_params(5), &often())
        .expect_err("the input cannot be read");
    assert!(err.to_string().contains("truncated body"), "{err}");
    assert!(!dir.path().join("lock").exists(), "the lock is released");
    // Another input and depth: nothing was done, so nothing is refused.
    let outcome =
        ingest::ingest(dir.path(), &spheres(&[1500]), &small_params(6), &often()).expect("rerun");
    assert!(matches!(outcome, Outcome::Built(r) if r.points_in == 1500));
}

/// A source whose points have no normals.
struct NoNormals(PointSchema);

impl PointSource for NoNormals {
    fn schema(&self) -> &PointSchema {
        &self.0
    }
    fn point_count(&self) -> Option<u64> {
        Some(1)
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, _max: usize) -> octosurf::Result<usize> {
        chunk.clear();
        Ok(0)
    }
    fn info(&self) -> SourceInfo {
        SourceInfo::default()
    }
}

#[test]
fn inputs_without_normals_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let inputs = SourceInputs::new(vec!["scan-without-normals.ply".into()], |_| {
        Ok(Box::new(NoNormals(PointSchema::positions(ScalarType::F32))) as Box<dyn PointSource>)
    });
    let err = ingest::ingest(dir.path(), &inputs, &small_params(5), &Control::default())
        .expect_err("refused");
    let text = err.to_string();
    assert!(
        text.contains("scan-without-normals.ply") && text.contains("no normals"),
        "{text}"
    );
}

#[test]
fn a_folder_holding_other_files_is_not_taken_over() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join("thesis.tex"), "keep me").expect("write");
    let err = ingest::ingest(
        dir.path(),
        &spheres(&[10]),
        &small_params(3),
        &Control::default(),
    )
    .expect_err("refused");
    assert!(err.to_string().contains("thesis.tex"), "{err}");
}

/// Fixed overhead above the budget the memory test allows: read chunks, the column writer's
/// batches, per-file write buffers, thread stacks, allocator slack. Measured at about 3 MiB
/// (peaks of 10.6–11.1 MiB for an 8 MiB budget; 30.9 MiB for a 32 MiB budget).
const FIXED_OVERHEAD: u64 = 6 << 20;

#[test]
fn a_cloud_eight_times_the_budget_stays_under_it() {
    // In its own process, so no other test's memory is counted.
    let dir = tempfile::tempdir().expect("tempdir");
    let budget: u64 = 8 << 20;
    let points: u64 = 1_800_000; // 40-byte records: 72 MB, 8.6 × the budget
    assert!(points * 40 >= 8 * budget);
    let out = Command::new(env!("CARGO_BIN_EXE_octosurf"))
        .args(["ingest", &format!("synthetic:sphere:{points}"), "--job"])
        .arg(dir.path())
        .args(["--depth", "8", "--memory", "8M", "--quiet"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stats: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("stats.json")).expect("stats"))
            .expect("json");
    let ingest = &stats["ingest"];
    assert_eq!(ingest["points_kept"], points);
    assert_eq!(ingest["memory_budget"], budget);
    assert!(ingest["runs"].as_u64().expect("runs") > 8);
    let peak = ingest["peak_rss_anon"].as_u64().expect("peak");
    eprintln!("peak RssAnon {peak} bytes with a budget of {budget}");
    assert!(
        peak > 0 && peak < budget + FIXED_OVERHEAD,
        "peak {peak} over budget {budget} + {FIXED_OVERHEAD}"
    );
}

fn ingest_cli(job: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_octosurf"));
    cmd.args(["ingest", "synthetic:sphere:300000:bad=1000", "--job"])
        .arg(job)
        .args(["--depth", "8", "--memory", "2M"])
        .args(extra);
    cmd
}

#[test]
fn killing_the_binary_at_random_moments_then_finishing_gives_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let whole = dir.path().join("whole");
    let started = std::time::Instant::now();
    let out = ingest_cli(&whole, &[]).output().expect("runs");
    let full_run = started.elapsed().as_millis() as u64;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let killed = dir.path().join("killed");
    // Pseudo-random delays from the clock, within the first 60% of an uninterrupted run.
    let mut state = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .subsec_nanos() as u64
        | 1;
    for round in 0..5 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let delay = if round == 0 {
            full_run / 3
        } else {
            full_run / 10 + state % (full_run / 2 + 1)
        };
        let mut child = ingest_cli(&killed, &[]).spawn().expect("spawn");
        std::thread::sleep(std::time::Duration::from_millis(delay));
        let _ = child.kill(); // SIGKILL
        let status = child.wait().expect("wait");
        if round == 0 {
            assert!(!status.success(), "the first kill lands before the end");
        }
    }
    let out = ingest_cli(&killed, &[]).output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_same_store(&whole.join("octree"), &killed.join("octree"));
    let again = ingest_cli(&killed, &[]).output().expect("runs");
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to do"));
}

#[test]
fn the_thread_count_does_not_change_the_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let one = dir.path().join("one");
    let two = dir.path().join("two");
    let out = ingest_cli(&one, &["--threads", "1"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = ingest_cli(&two, &["--threads", "2"])
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_same_store(&one.join("octree"), &two.join("octree"));
}

#[test]
fn info_describes_a_job() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let out = ingest_cli(&job, &[]).output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let job_arg = job.to_str().expect("utf-8 path");
    let out = octosurf(&["info", job_arg, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    assert_eq!(info["points"], store.point_count());
    assert_eq!(info["depth"], 8);
    assert_eq!(
        info["inputs"][0]["path"],
        "synthetic:sphere:300000:bad=1000"
    );
    assert_eq!(info["nodes_per_level"][8], store.level(8).len() as u64);
    assert_eq!(
        info["occupied_per_level"][8],
        store.level(8).occupied().len() as u64
    );
    assert!(store.level(8).occupied().len() < store.level(8).len());
    assert_eq!(info["stages"]["ingest"], "done");
    assert!(info["disk_bytes"].as_u64().expect("disk") > store.point_count() * 34);
    let text = octosurf(&["info", job_arg]);
    assert!(String::from_utf8_lossy(&text.stdout).contains("points:"));
    assert!(String::from_utf8_lossy(&text.stdout).contains("with points"));
}

/// A binary little-endian PLY with float x y z nx ny nz (a private writer, so this test does
/// not depend on the PLY writer).
fn write_ply(path: &PathBuf, points: &[([f32; 3], [f32; 3])]) {
    let mut bytes = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nend_header\n",
        points.len()
    )
    .into_bytes();
    for (p, n) in points {
        for c in p.iter().chain(n) {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).expect("write ply");
}

#[test]
fn ply_colours_reach_the_store_through_the_cli() {
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("colored.ply");
    let n = 2000usize;
    let mut bytes = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    .into_bytes();
    for i in 0..n {
        let z = 2.0 * i as f32 / n as f32 - 1.0;
        let r = (1.0 - z * z).sqrt();
        let a = i as f32 * 2.4;
        let p = [r * a.cos(), r * a.sin(), z];
        for c in p.iter().chain(&p) {
            bytes.extend_from_slice(&c.to_le_bytes());
        }
        // The colour names the point: its index in red and green.
        bytes.extend_from_slice(&[(i % 256) as u8, (i / 256) as u8, 9]);
    }
    std::fs::write(&input, bytes).expect("write ply");
    let job = dir.path().join("job");
    let out = octosurf(&[
        "ingest",
        input.to_str().expect("utf-8"),
        "--job",
        job.to_str().expect("utf-8"),
        "--depth",
        "6",
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    let colors = store.colors().expect("a colour column");
    assert_eq!(colors.len(), n);
    let mut seen: Vec<usize> = colors
        .iter()
        .map(|c| usize::from(c[0]) + 256 * usize::from(c[1]))
        .collect();
    assert!(colors.iter().all(|c| c[2] == 9));
    // Each stored point sits where the input point its colour names was.
    for (k, &i) in seen.iter().enumerate() {
        let [x, y, z] = store.positions()[k].map(f64::from);
        let back = store.header().to_input(DVec3::new(x, y, z));
        let zi = 2.0 * i as f32 / n as f32 - 1.0;
        let ai = i as f32 * 2.4;
        let ri = (1.0 - zi * zi).sqrt();
        let expected = DVec3::new(
            f64::from(ri * ai.cos()),
            f64::from(ri * ai.sin()),
            f64::from(zi),
        );
        assert!((back - expected).length() < 1e-5, "point {k} (colour {i})");
    }
    seen.sort_unstable();
    assert_eq!(
        seen,
        (0..n).collect::<Vec<_>>(),
        "every point keeps its own colour"
    );
}

#[test]
fn ingesting_binary_ply_files_from_the_cli() {
    let dir = tempfile::tempdir().expect("tempdir");
    let s = SyntheticSphere::new(5000, 0);
    let pts: Vec<([f32; 3], [f32; 3])> = (0..5000)
        .map(|i| {
            let (p, n) = s.point(i);
            (p.as_vec3().to_array(), n.as_vec3().to_array())
        })
        .collect();
    let a = dir.path().join("a.ply");
    let b = dir.path().join("b.ply");
    write_ply(&a, &pts[..3000]);
    write_ply(&b, &pts[3000..]);
    let job = dir.path().join("job");
    let args = [
        "ingest",
        a.to_str().expect("utf-8"),
        b.to_str().expect("utf-8"),
        "--job",
        job.to_str().expect("utf-8"),
        "--depth",
        "6",
        "--quiet",
    ];
    let out = octosurf(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    build::validate(&store).expect("valid");
    assert_eq!(store.point_count(), 5000);
    assert_eq!(store.sources().iter().filter(|&&s| s == 1).count(), 2000);
    // Touching an input changes its identity: the job refuses to continue with it.
    write_ply(&b, &pts[3000..4000]);
    let out = octosurf(&args);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("b.ply"));
}

/// Points held in memory, handed out in chunks.
struct VecSource {
    points: Vec<(DVec3, DVec3)>,
    /// One per point, or empty for a source without colours.
    colors: Vec<[u8; 3]>,
    next: usize,
    schema: PointSchema,
}

impl PointSource for VecSource {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }
    fn point_count(&self) -> Option<u64> {
        Some(self.points.len() as u64)
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> octosurf::Result<usize> {
        chunk.clear();
        let end = (self.next + max).min(self.points.len());
        for &(p, n) in &self.points[self.next..end] {
            chunk.positions.push(p);
            chunk.normals.push(n);
        }
        if !self.colors.is_empty() {
            chunk.colors.extend_from_slice(&self.colors[self.next..end]);
        }
        let got = end - self.next;
        self.next = end;
        Ok(got)
    }
    fn info(&self) -> SourceInfo {
        SourceInfo::default()
    }
}

fn vec_inputs(
    clouds: Vec<Vec<(DVec3, DVec3)>>,
) -> SourceInputs<impl Fn(usize) -> octosurf::Result<Box<dyn PointSource>> + Sync> {
    colored_inputs(clouds.into_iter().map(|c| (c, Vec::new())).collect())
}

/// A cloud's points (position, normal) and a colour per point, or none (an empty list).
type ColoredCloud = (Vec<(DVec3, DVec3)>, Vec<[u8; 3]>);

/// Inputs held in memory, each with a colour per point or none.
fn colored_inputs(
    clouds: Vec<ColoredCloud>,
) -> SourceInputs<impl Fn(usize) -> octosurf::Result<Box<dyn PointSource>> + Sync> {
    let names = (0..clouds.len()).map(|i| format!("cloud-{i}")).collect();
    SourceInputs::new(names, move |i| {
        let (points, colors) = clouds[i].clone();
        Ok(Box::new(VecSource {
            points,
            schema: PointSchema {
                normal_type: Some(ScalarType::F32),
                has_colors: !colors.is_empty(),
                ..PointSchema::positions(ScalarType::F32)
            },
            colors,
            next: 0,
        }) as Box<dyn PointSource>)
    })
}

#[test]
fn colours_are_kept_and_inputs_without_them_get_grey_whether_sorted_in_memory_or_not() {
    let sphere = |n: u64| -> Vec<(DVec3, DVec3)> {
        let s = SyntheticSphere::new(n, 97);
        (0..n).map(|k| s.point(k)).collect()
    };
    let a = sphere(6000);
    let a_colors: Vec<[u8; 3]> = (0..a.len())
        .map(|k| [(k % 251) as u8, (k / 251) as u8, 200])
        .collect();
    let b: Vec<(DVec3, DVec3)> = sphere(2500)
        .into_iter()
        .map(|(p, n)| (p * 0.5, n))
        .collect();
    let clouds = vec![(a.clone(), a_colors.clone()), (b.clone(), Vec::new())];
    let dir = tempfile::tempdir().expect("tempdir");
    let mut jobs = Vec::new();
    for (name, params) in [("tight", small_params(6)), ("roomy", roomy_params(6))] {
        let job = dir.path().join(name);
        let Outcome::Built(report) =
            ingest::ingest(&job, &colored_inputs(clouds.clone()), &params, &often())
                .expect("ingest")
        else {
            panic!("a new job is built");
        };
        assert_eq!(report.runs > 1, name == "tight");
        jobs.push(job);
    }
    assert_same_store(&jobs[0].join("octree"), &jobs[1].join("octree"));
    let store = OctreeStore::open(&jobs[0].join("octree")).expect("open");
    build::validate(&store).expect("valid");
    let stored = store.colors().expect("a colour column");
    let grey = stored.iter().filter(|&&c| c == build::NO_COLOR).count();
    let from_b = store.sources().iter().filter(|&&s| s == 1).count();
    assert_eq!(
        grey, from_b,
        "exactly the points of the input without colours are grey"
    );
    let frame = frame_of(&store);
    let mut kept = Vec::new();
    let mut kept_colors = Vec::new();
    for (i, (cloud, colors)) in [(&a, Some(&a_colors)), (&b, None)].into_iter().enumerate() {
        for (k, &(p, n)) in cloud.iter().enumerate() {
            if build::is_valid_point(p, n) {
                kept.push((frame.to_unit(p), n, i as u16));
                kept_colors.push(colors.map_or(build::NO_COLOR, |c| c[k]));
            }
        }
    }
    let reference = dir.path().join("reference");
    build::write_store_with_colors(&reference, &kept, Some(&kept_colors), 6, &frame)
        .expect("reference");
    assert_same_store(&jobs[0].join("octree"), &reference);
}

/// A cloud: clustered points on a small grid (many duplicates and shared cells), some
/// scattered, some invalid.
fn arbitrary_cloud() -> impl proptest::strategy::Strategy<Value = Vec<(DVec3, DVec3)>> {
    use proptest::prelude::*;
    let point = (
        0u8..6,
        0u8..6,
        0u8..6,
        -3i8..=3,
        -3i8..=3,
        -3i8..=3,
        0u8..20,
    )
        .prop_map(|(x, y, z, nx, ny, nz, kind)| {
            let p = DVec3::new(f64::from(x), f64::from(y), f64::from(z)) * 0.37
                + DVec3::splat(f64::from(kind) * 1e-3);
            let n = DVec3::new(f64::from(nx), f64::from(ny), f64::from(nz));
            match kind {
                0 => (DVec3::new(f64::INFINITY, 0.0, 1.0), DVec3::Z),
                _ => (p, n),
            }
        });
    proptest::collection::vec(point, 0..400)
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(16))]
    #[test]
    fn streaming_equals_the_reference_on_arbitrary_clouds(
        a in arbitrary_cloud(),
        b in arbitrary_cloud(),
        depth in 0u8..=9,
        stop in 0u64..6,
    ) {
        let dir = tempfile::tempdir().expect("tempdir");
        let job = dir.path().join("job");
        let clouds = vec![a, b];
        let inputs = vec_inputs(clouds.clone());
        // Stop once after `stop` units (0: never), then finish.
        if stop > 0 {
            let control = Control { stop_after_units: Some(stop), merge_checkpoint_points: Some(97), ..Control::default() };
            let _ = ingest::ingest(&job, &inputs, &small_params(depth), &control);
        }
        let control = Control { merge_checkpoint_points: Some(97), ..Control::default() };
        let outcome = ingest::ingest(&job, &inputs, &small_params(depth), &control).expect("ingest");
        proptest::prop_assert!(matches!(outcome, Outcome::Built(_) | Outcome::AlreadyDone));
        let store = OctreeStore::open(&job.join("octree")).expect("open");
        build::validate(&store).expect("valid");
        let frame = frame_of(&store);
        let kept: Vec<(DVec3, DVec3, u16)> = clouds
            .iter()
            .enumerate()
            .flat_map(|(i, c)| {
                c.iter()
                    .filter(|(p, n)| build::is_valid_point(*p, *n))
                    .map(move |&(p, n)| (frame.to_unit(p), n, i as u16))
            })
            .collect();
        let reference = dir.path().join("reference");
        build::write_store(&reference, &kept, depth, &frame).expect("reference");
        assert_same_store(&job.join("octree"), &reference);
    }
}

#[test]
fn solving_a_missing_job_names_the_folder_and_what_to_do() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("no-such-job");
    let run = crate::common::octosurf(&["solve", "--job", missing.to_str().expect("utf-8")]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(
        stderr.contains("no such job directory") && stderr.contains("no-such-job"),
        "{stderr}"
    );
    assert!(
        !missing.exists(),
        "a failed solve must not create the folder"
    );
}

/// A binary little-endian PLY whose vertex records start with a `uchar tag` (so the
/// coordinates sit at odd offsets), then `x y z nx ny nz` as `float` or, when `double`, as
/// `double`, after a `face` element of zero instances placed before the vertices.
fn write_tagged_ply(path: &Path, points: &[(DVec3, DVec3)], double: bool) {
    let ty = if double { "double" } else { "float" };
    let mut bytes = format!(
        "ply\nformat binary_little_endian 1.0\nelement face 0\nproperty list uchar int vertex_indices\nelement vertex {}\nproperty uchar tag\nproperty {ty} x\nproperty {ty} y\nproperty {ty} z\nproperty {ty} nx\nproperty {ty} ny\nproperty {ty} nz\nend_header\n",
        points.len()
    )
    .into_bytes();
    for (i, (p, n)) in points.iter().enumerate() {
        bytes.push(i as u8);
        for c in p.to_array().iter().chain(&n.to_array()) {
            if double {
                bytes.extend_from_slice(&c.to_le_bytes());
            } else {
                bytes.extend_from_slice(&(*c as f32).to_le_bytes());
            }
        }
    }
    std::fs::write(path, bytes).expect("write ply");
}

#[test]
fn mapped_binary_ply_inputs_give_the_bytes_of_the_reader_path_and_the_reference() {
    // Two inputs (float and double), with invalid points, large enough that the in-memory
    // path buckets and sorts them from the mapped files; the small budget reads them through
    // the PLY reader into spilled runs.
    let dir = tempfile::tempdir().expect("tempdir");
    let sizes = [30_000u64, 12_000];
    let mut clouds = Vec::new();
    for (i, &n) in sizes.iter().enumerate() {
        let s = SyntheticSphere::new(n, 97);
        let mut pts: Vec<(DVec3, DVec3)> = (0..n).map(|k| s.point(k)).collect();
        // Duplicated points (equal keys from both inputs and within one) keep input order.
        pts[10] = pts[11];
        pts[n as usize - 1] = SyntheticSphere::new(sizes[0], 97).point(5);
        let path = dir.path().join(format!("in-{i}.ply"));
        write_tagged_ply(&path, &pts, i == 1);
        let stored: Vec<(DVec3, DVec3)> = if i == 1 {
            pts
        } else {
            let f = |v: DVec3| v.as_vec3().as_dvec3();
            pts.iter().map(|&(p, n)| (f(p), f(n))).collect()
        };
        clouds.push((path, stored));
    }
    let inputs = ingest::FileInputs::new(clouds.iter().map(|c| c.0.clone()).collect());
    let roomy = dir.path().join("roomy");
    let Outcome::Built(report) =
        ingest::ingest(&roomy, &inputs, &roomy_params(8), &often()).expect("ingest")
    else {
        panic!("a new job is built");
    };
    assert_eq!(report.runs, 1, "sorted in memory");
    let dropped = sizes.iter().map(|n| n / 97).sum::<u64>();
    assert_eq!(report.points_kept, sizes.iter().sum::<u64>() - dropped);
    let tight = dir.path().join("tight");
    let Outcome::Built(tight_report) =
        ingest::ingest(&tight, &inputs, &small_params(8), &often()).expect("ingest")
    else {
        panic!("a new job is built");
    };
    assert!(tight_report.runs > 1, "the small budget spills runs");
    assert_same_store(&roomy.join("octree"), &tight.join("octree"));
    let pieces = dir.path().join("pieces");
    let small_pieces = Control {
        merge_piece_points: Some(1000),
        ..often()
    };
    ingest::ingest(&pieces, &inputs, &roomy_params(8), &small_pieces).expect("ingest");
    assert_same_store(&roomy.join("octree"), &pieces.join("octree"));
    let store = OctreeStore::open(&roomy.join("octree")).expect("open");
    build::validate(&store).expect("valid store");
    let frame = frame_of(&store);
    let points: Vec<(DVec3, DVec3, u16)> = clouds
        .iter()
        .enumerate()
        .flat_map(|(i, c)| {
            c.1.iter()
                .filter(|(p, n)| build::is_valid_point(*p, *n))
                .map(move |&(p, n)| (p, n, i as u16))
        })
        .map(|(p, n, i)| (frame.to_unit(p), n, i))
        .collect();
    let reference = dir.path().join("reference");
    build::write_store(&reference, &points, 8, &frame).expect("reference");
    assert_same_store(&roomy.join("octree"), &reference);
}

/// `--force` on a job that was solved and extracted starts over: the solve and the chunks
/// made from the old store go with it (they used to make the folder look foreign).
#[test]
fn force_on_a_solved_and_extracted_job_starts_over() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let out_arg = dir.path().join("out.ply");
    let run = crate::common::octosurf_ok;
    let ingest = |cloud: &str, extra: &[&str]| {
        let args = ["ingest", cloud, "--job", job_arg, "--depth", "5"];
        run(&[&args[..], extra].concat());
    };
    ingest("synthetic:sphere:3000", &[]);
    run(&["solve", "--job", job_arg]);
    run(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        out_arg.to_str().expect("utf-8"),
    ]);
    assert!(job.join("solve").is_dir() && job.join("extract").is_dir());
    ingest("synthetic:sphere:4000", &["--force"]);
    assert!(!job.join("solve").exists() && !job.join("extract").exists());
    let store = OctreeStore::open(&job.join("octree")).expect("open");
    assert_eq!(store.point_count(), 4000);
}
