//! The streamed, resumable job extraction (`dmc::job`, `dmc::stream`): its bytes equal the
//! in-memory extraction's whatever the chunk depth or thread count, a run stopped after some
//! chunks resumes to the same bytes, damaged chunk files are recomputed and missing ones
//! refused, and chunk tasks run as separate processes assemble to the single-process bytes.

use std::path::Path;

use octosurf::dmc::{extract, extract_with_report, DualGrid, ExtractOptions, ImplicitField};
use octosurf::dmc::{output_schema, Precision};
use octosurf::dmc::{ExtractDir, ExtractState};
use octosurf::io::create_sink;
use octosurf::octree::OctreeStore;
use octosurf::sample::Rng;

use super::{assert_closed_manifold, options, ply_bytes, store_of, Blobs, ShapeField};

/// A job-directory extraction folder for `options` over `store`, in `job`.
fn job_dir(job: &Path, store: &OctreeStore, options: &ExtractOptions) -> ExtractDir {
    let state = ExtractState::new(options, store.depth(), 42);
    ExtractDir::prepare(job, state, store).expect("prepare the extract folder")
}

/// The binary PLY bytes the saved chunks of `dir` assemble to.
fn assembled_bytes(dir: &ExtractDir) -> octosurf::Result<Vec<u8>> {
    let out_dir = tempfile::tempdir().expect("tempdir");
    let path = out_dir.path().join("streamed.ply");
    let schema = output_schema(&dir.state().options, Precision::Double);
    let mut sink = create_sink(&path, &schema, &Default::default())?;
    dir.assemble_into(Precision::Double, &|p| p, &mut sink)?;
    sink.finish()?;
    Ok(std::fs::read(&path).expect("read the streamed output"))
}

/// Every chunk contoured into `job`, then assembled.
pub(super) fn job_bytes<F: ImplicitField>(
    job: &Path,
    store: &OctreeStore,
    field: &F,
    opts: &ExtractOptions,
) -> Vec<u8> {
    let dir = job_dir(job, store, opts);
    dir.run_chunks(&DualGrid::new(store), field, |_| true)
        .expect("run the chunks");
    assembled_bytes(&dir).expect("assemble")
}

#[test]
fn streamed_job_output_equals_in_memory_extract_bytes() {
    let field = ShapeField::new("torus", 0.36);
    let (_dir, store) = store_of(&field.samples(8000, 3), 5);
    let opts = ExtractOptions {
        normals: true,
        density: true,
        ..options(2)
    };
    let in_memory = ply_bytes(&extract(&store, &field, &opts).expect("extract"));
    let job = tempfile::tempdir().expect("tempdir");
    let streamed = job_bytes(job.path(), &store, &field, &opts);
    assert!(in_memory.len() > 10_000, "a real mesh");
    assert!(
        in_memory == streamed,
        "the streamed output differs from the in-memory one"
    );
}

#[test]
fn job_output_is_identical_for_chunk_depths_1_2_3_and_one_or_two_threads() {
    let field = ShapeField::new("double-torus", 0.36);
    let (_dir, store) = store_of(&field.samples(8000, 5), 5);
    let reference = ply_bytes(&extract(&store, &field, &options(0)).expect("extract"));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        for chunk_depth in [1, 2, 3] {
            let job = tempfile::tempdir().expect("tempdir");
            let bytes =
                pool.install(|| job_bytes(job.path(), &store, &field, &options(chunk_depth)));
            assert!(
                bytes == reference,
                "chunk depth {chunk_depth} with {threads} threads changed the bytes"
            );
        }
    }
}

#[test]
fn stopped_job_resumes_to_the_same_bytes_damaged_chunks_are_redone_missing_refused() {
    let field = ShapeField::new("sphere", 0.36);
    let (_dir, store) = store_of(&field.samples(6000, 11), 5);
    let opts = options(2);
    let whole = tempfile::tempdir().expect("tempdir");
    let uninterrupted = job_bytes(whole.path(), &store, &field, &opts);

    let job = tempfile::tempdir().expect("tempdir");
    let grid = DualGrid::new(&store);
    let dir = job_dir(job.path(), &store, &opts);
    // Stopped after a third of the chunks.
    let first = dir.run_chunks(&grid, &field, |k| k % 3 == 0).expect("run");
    assert_eq!(first.contoured, 22, "chunks 0, 3, …, 63");
    assert!(
        assembled_bytes(&dir).is_err(),
        "assembling with missing chunks must be refused"
    );
    // Started again: only the missing chunks are contoured.
    let dir = job_dir(job.path(), &store, &opts);
    let second = dir.run_chunks(&grid, &field, |_| true).expect("run");
    assert_eq!(
        (second.contoured, second.reused, second.damaged),
        (42, 22, 0)
    );
    assert!(assembled_bytes(&dir).expect("assemble") == uninterrupted);

    // A flipped byte and a truncation: detected, recomputed, same bytes.
    let busiest = (0..64)
        .max_by_key(|&k| std::fs::metadata(dir.chunk_path(k)).map_or(0, |m| m.len()))
        .expect("chunks");
    let path = dir.chunk_path(busiest);
    let mut bytes = std::fs::read(&path).expect("read chunk");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x10;
    std::fs::write(&path, &bytes).expect("damage chunk");
    assert!(dir.load_part(busiest).is_err(), "a flipped byte is seen");
    let truncated = dir.chunk_path(busiest ^ 1);
    let len = std::fs::metadata(&truncated).expect("chunk").len();
    let file = std::fs::OpenOptions::new()
        .write(true)
        .open(&truncated)
        .expect("open chunk");
    file.set_len(len - 3).expect("truncate");
    drop(file);
    let third = dir.run_chunks(&grid, &field, |_| true).expect("run");
    assert_eq!((third.contoured, third.damaged), (2, 2));
    assert!(assembled_bytes(&dir).expect("assemble") == uninterrupted);

    // Other options make the saved chunks stale: they are removed.
    let normals = ExtractOptions {
        normals: true,
        ..opts
    };
    let dir = job_dir(job.path(), &store, &normals);
    assert!(!dir.chunk_path(0).exists(), "stale chunk files are removed");
}

#[test]
fn random_octrees_give_the_same_bytes_for_every_chunk_depth_and_split_across_chunks() {
    let mut rng = Rng::new(31);
    let mut split_cases = 0;
    let mut surfaces = 0;
    for case in 0..80 {
        let depth = 2 + (rng.next_u64() % 5) as u8;
        let count = 1 + (rng.next_u64() % 30) as usize;
        let points: Vec<_> = (0..count)
            .map(|_| {
                let p = glam::DVec3::new(rng.uniform(), rng.uniform(), rng.uniform());
                (p, glam::DVec3::Z, 0u16)
            })
            .collect();
        let field = Blobs::random(&mut rng);
        let (_dir, store) = store_of(&points, depth);
        let (mesh, report) = extract_with_report(&store, &field, &options(0)).expect("extract");
        assert_closed_manifold(&mesh, &format!("case {case}"));
        let reference = ply_bytes(&mesh);
        for chunk_depth in 1..=depth.min(3) {
            let (chunked, _) =
                extract_with_report(&store, &field, &options(chunk_depth)).expect("extract");
            assert!(
                ply_bytes(&chunked) == reference,
                "case {case}: chunk depth {chunk_depth} changed the bytes"
            );
        }
        split_cases += usize::from(report.split_vertices > 0);
        surfaces += usize::from(!mesh.faces.is_empty());
    }
    println!("{split_cases} of {surfaces} surfaces had split vertices");
    assert!(surfaces > 30, "only {surfaces} surfaces");
}

#[test]
fn cli_tasks_in_separate_processes_then_assembly_equal_one_process_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let run = crate::common::octosurf_ok;
    run(&[
        "ingest",
        "synthetic:sphere:8000",
        "--job",
        job_arg,
        "--depth",
        "5",
    ]);
    run(&["solve", "--job", job_arg]);
    let single = dir.path().join("single.ply");
    run(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        single.to_str().expect("utf-8"),
        "--chunk-depth",
        "2",
    ]);
    std::fs::remove_dir_all(job.join("extract")).expect("remove the chunk files");
    for task in ["0", "1", "2"] {
        run(&[
            "extract",
            "--job",
            job_arg,
            "--task",
            task,
            "--tasks",
            "3",
            "--chunk-depth",
            "2",
        ]);
    }
    let parts = std::fs::read_dir(job.join("extract"))
        .expect("extract folder")
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().ends_with(".part"))
        })
        .count();
    assert_eq!(parts, 64, "every chunk saved by some task");
    let assembled = dir.path().join("assembled.ply");
    run(&[
        "extract",
        "--job",
        job_arg,
        "-o",
        assembled.to_str().expect("utf-8"),
        "--chunk-depth",
        "2",
    ]);
    let bytes = std::fs::read(&single).expect("read");
    assert!(bytes.len() > 1000);
    assert!(bytes == std::fs::read(&assembled).expect("read"));
    let mesh = octosurf::io::read_mesh(&assembled).expect("read mesh");
    assert_eq!(assert_closed_manifold(&mesh, "assembled sphere"), 0);
}

/// A solve that keeps its hierarchy (`solve --keep-hierarchy`) lets extraction tasks map it
/// instead of building it: the same bytes as a plain extraction. A kept tree that no longer
/// matches the store (the job was ingested again) or is damaged is not used.
#[test]
fn tasks_on_a_kept_hierarchy_give_the_same_bytes_and_a_stale_or_damaged_one_is_not_used() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = crate::common::octosurf_ok;
    let extract_to = |job: &str, name: &str| {
        let path = dir.path().join(name);
        let out = path.to_str().expect("utf-8").to_owned();
        run(&["extract", "--job", job, "-o", &out, "--chunk-depth", "2"]);
        std::fs::read(&path).expect("read")
    };
    let job = dir.path().join("job");
    let job_arg = job.to_str().expect("utf-8 path");
    let ingest = |job: &str, cloud: &str, force: bool| {
        let mut args = vec!["ingest", cloud, "--job", job, "--depth", "5"];
        if force {
            args.push("--force");
        }
        run(&args);
    };
    ingest(job_arg, "synthetic:sphere:8000", false);
    run(&["solve", "--job", job_arg]);
    let single = extract_to(job_arg, "single.ply");
    std::fs::remove_dir_all(job.join("extract")).expect("remove the chunk files");
    let said = run(&["solve", "--job", job_arg, "--keep-hierarchy"]);
    assert!(said.contains("hierarchy kept"), "{said}");
    let kept = job.join("solve/hierarchy");
    assert!(kept.join("manifest.bin").is_file());
    let again = run(&["solve", "--job", job_arg, "--keep-hierarchy"]);
    assert!(again.contains("already kept"), "{again}");
    for task in ["0", "1", "2"] {
        let args = ["extract", "--job", job_arg, "--task", task, "--tasks", "3"];
        run(&[&args[..], &["--chunk-depth", "2"]].concat());
    }
    assert!(extract_to(job_arg, "assembled.ply") == single);
    // Damaged: a ring file cut short is not mapped; the tree is built from the store.
    std::fs::remove_dir_all(job.join("extract")).expect("remove the chunk files");
    let ring = kept.join("level-05.ring");
    let bytes = std::fs::read(&ring).expect("ring");
    std::fs::write(&ring, &bytes[..bytes.len() / 2]).expect("cut");
    assert!(extract_to(job_arg, "damaged.ply") == single);
    // Stale: the kept tree of this store in a job of another cloud (another tree: a torus)
    // is not used there.
    std::fs::write(&ring, &bytes).expect("mend");
    let torus = dir.path().join("torus.ply");
    let torus_arg = torus.to_str().expect("utf-8 path");
    run(&["sample", "torus", "-n", "6000", "-o", torus_arg]);
    let other = dir.path().join("other");
    let other_arg = other.to_str().expect("utf-8 path");
    ingest(other_arg, torus_arg, false);
    run(&["solve", "--job", other_arg]);
    let fresh = extract_to(other_arg, "fresh.ply");
    assert!(fresh != single, "another cloud, another mesh");
    std::fs::remove_dir_all(other.join("extract")).expect("remove the chunk files");
    let copy = other.join("solve/hierarchy");
    std::fs::create_dir_all(&copy).expect("folder");
    for entry in std::fs::read_dir(&kept).expect("list") {
        let entry = entry.expect("entry");
        std::fs::copy(entry.path(), copy.join(entry.file_name())).expect("copy");
    }
    assert!(extract_to(other_arg, "stale.ply") == fresh);
    // Ingesting again with --force starts over, the solve and its kept tree included.
    ingest(job_arg, torus_arg, true);
    assert!(!job.join("solve").exists() && !job.join("extract").exists());
    run(&["solve", "--job", job_arg]);
    assert!(extract_to(job_arg, "restarted.ply") == fresh);
}

/// The iso-value of the bunny scan's solve at depth 10, which serde_json's default parser
/// reads back one ulp off: the saved state must still be taken as the same, or every run
/// recontours every chunk.
#[test]
fn extract_state_with_an_iso_value_that_json_does_not_round_trip_keeps_the_chunk_files() {
    let job = tempfile::tempdir().expect("tempdir");
    let opts = ExtractOptions {
        iso: -0.000_141_105_366_744_866_01,
        inside_below: false,
        density: true,
        ..options(3)
    };
    let (_store_dir, store) = store_of(&[(glam::DVec3::splat(0.3), glam::DVec3::Z, 0)], 10);
    let state = ExtractState::new(&opts, 10, 7);
    let dir = ExtractDir::prepare(job.path(), state.clone(), &store).expect("prepare");
    let chunk = dir.chunk_path(5);
    std::fs::write(&chunk, b"a saved chunk").expect("write");
    let comp = dir.components(Some(0.25)).expect("components");
    let comp_file = comp.path(5);
    std::fs::write(&comp_file, b"saved components").expect("write");
    let again = ExtractDir::prepare(job.path(), state, &store).expect("prepare again");
    assert!(chunk.exists(), "the same state threw the chunk files away");
    again.components(Some(0.25)).expect("components again");
    assert!(
        comp_file.exists(),
        "the same state threw the component files away"
    );
    // Another iso-value does make them stale.
    let other = ExtractState::new(&ExtractOptions { iso: 0.5, ..opts }, 10, 7);
    ExtractDir::prepare(job.path(), other, &store).expect("prepare another");
    assert!(!chunk.exists(), "a stale chunk file survived");
}
