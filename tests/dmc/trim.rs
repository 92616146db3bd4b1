//! Trimming and small-component removal chunk by chunk (`dmc::components`, through the job
//! folder's component tasks): the same bytes as the in-memory `dmc::trim::trim` of the
//! assembled mesh for every chunk depth and thread count, pinches cut across chunk borders
//! split alike, a stopped run resumes to the same bytes, and `min_component` drops exactly a
//! small closed component next to a big one, leaving a closed manifold mesh.

use std::path::Path;

use glam::DVec3;
use octosurf::dmc::CleanReport;
use octosurf::dmc::{extract, DualGrid, ExtractOptions, ImplicitField};
use octosurf::dmc::{output_schema, Precision};
use octosurf::dmc::{trim, TrimOptions};
use octosurf::dmc::{CacheStats, ExtractDir, ExtractState};
use octosurf::io::create_sink;
use octosurf::mesh::check;
use octosurf::octree::OctreeStore;
use octosurf::sample::Rng;

use super::{assert_closed_manifold, options, ply_bytes, store_of, ShapeField};

/// The chunks of `store` contoured into a job folder in `job`, their components found, and
/// the kept mesh streamed to PLY bytes; with the report. `select` limits the component tasks
/// of a first run (a stopped run); the assembly then needs them all.
pub(super) fn chunked_bytes<F: ImplicitField>(
    job: &Path,
    store: &OctreeStore,
    field: &F,
    opts: &ExtractOptions,
    trim: &TrimOptions,
    select: &(dyn Fn(u64) -> bool + Sync),
) -> octosurf::Result<(Vec<u8>, CleanReport)> {
    chunked_bytes_cached(job, store, field, opts, trim, select, 0).map(|(b, r, _)| (b, r))
}

/// [`chunked_bytes`] with the chunk parts read through a cache of `cache` bytes (none when
/// 0), and what the cache did.
fn chunked_bytes_cached<F: ImplicitField>(
    job: &Path,
    store: &OctreeStore,
    field: &F,
    opts: &ExtractOptions,
    trim: &TrimOptions,
    select: &(dyn Fn(u64) -> bool + Sync),
    cache: u64,
) -> octosurf::Result<(Vec<u8>, CleanReport, Option<CacheStats>)> {
    let state = ExtractState::new(opts, store.depth(), 42);
    let dir = ExtractDir::prepare(job, state, store)?;
    dir.run_chunks(&DualGrid::new(store), field, |_| true)?;
    let components = dir.components(trim.threshold)?.with_part_cache(cache);
    components.run_tasks(&|p| p, select)?;
    let out_dir = tempfile::tempdir().expect("tempdir");
    let path = out_dir.path().join("trimmed.ply");
    let mut sink = create_sink(
        &path,
        &output_schema(opts, Precision::Double),
        &Default::default(),
    )?;
    let (report, _) = components.assemble_into(
        trim.min_island,
        trim.min_component,
        opts.density,
        Precision::Double,
        &|p| p,
        &mut sink,
    )?;
    sink.finish()?;
    Ok((
        std::fs::read(&path).expect("read"),
        report,
        components.cache_stats(),
    ))
}

/// The part cache changes how often the chunk parts are decoded, never the output: the same
/// bytes without a cache, with one that holds a few parts (evicting) and with one that holds
/// them all; the last decodes each part once (one thread), where the component tasks and
/// the assembly without it decode each up to 27 times.
#[test]
fn the_part_cache_gives_the_same_bytes_and_decodes_each_part_once() {
    let (field, _dir, store) = ragged_sphere();
    let opts = ExtractOptions {
        density: true,
        ..options(2)
    };
    let t = TrimOptions {
        threshold: Some(5.0),
        min_island: 0.01,
        min_component: 0.0,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let run = |cache: u64| {
        let job = tempfile::tempdir().expect("tempdir");
        pool.install(|| {
            chunked_bytes_cached(job.path(), &store, &field, &opts, &t, &|_| true, cache)
        })
        .expect("chunked trim")
    };
    let (plain, _, none) = run(0);
    assert_eq!(none, None);
    let (small_bytes, _, small) = run(64 << 10);
    let (all_bytes, _, all) = run(1 << 30);
    assert!(small_bytes == plain, "a small cache changed the bytes");
    assert!(all_bytes == plain, "a large cache changed the bytes");
    let (small, all) = (small.expect("stats"), all.expect("stats"));
    let chunks = 1u64 << (3 * 2);
    assert!(all.decoded <= chunks, "{all:?}");
    assert!(all.hits > 4 * all.decoded, "{all:?}");
    assert!(small.decoded > all.decoded, "{small:?} against {all:?}");
    assert!(small.peak_bytes <= 64 << 10, "{small:?}");
}

/// The upper half of a sphere sampled densely, the lower half by a sparse scatter: the trim
/// leaves a ragged border, islands and pinches. The store has depth 6: the dense part's
/// sampling depth is about 6.8, the scatter's about 4.5: thresholds of 5 to 6 cut it away,
/// thresholds near 4.5 leave patches of it (islands, small components, pinches).
fn ragged_sphere() -> (ShapeField, tempfile::TempDir, OctreeStore) {
    let field = ShapeField::new("sphere", 0.36);
    let mut rng = Rng::new(11);
    let points: Vec<_> = field
        .samples(30000, 9)
        .into_iter()
        .filter(|(p, _, _)| p.z > 0.45 || rng.next_u64() % 100 < 4)
        .collect();
    let (dir, store) = store_of(&points, 6);
    (field, dir, store)
}

#[test]
fn chunked_trim_equals_in_memory_trim_bytes_for_chunk_depths_and_threads() {
    let (field, _dir, store) = ragged_sphere();
    let opts = ExtractOptions {
        density: true,
        ..options(0)
    };
    let untrimmed = extract(&store, &field, &opts).expect("extract");
    let mut seen = CleanReport::default();
    for (threshold, min_island, min_component) in [
        (4.4, 0.001, 0.0),
        (4.6, 0.01, 0.0),
        (4.7, 0.0, 0.05),
        (4.9, 0.0, 0.05),
    ] {
        let t = TrimOptions {
            threshold: Some(threshold),
            min_island,
            min_component,
        };
        let mut mesh = untrimmed.clone();
        let reference_report = trim(&mut mesh, &t).expect("trim");
        let r = check(&mesh);
        assert!(r.boundary_edges > 0, "{t:?}: the trimmed mesh is open");
        assert_eq!(r.nonmanifold_edges, 0, "{t:?}: {r:?}");
        assert_eq!(r.nonmanifold_vertices, 0, "{t:?}: {r:?}");
        assert_eq!(r.isolated_vertices, 0, "{t:?}: {r:?}");
        let reference = ply_bytes(&mesh);
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            for chunk_depth in [1, 2, 3] {
                let job = tempfile::tempdir().expect("tempdir");
                let (bytes, report) = pool
                    .install(|| {
                        chunked_bytes(
                            job.path(),
                            &store,
                            &field,
                            &ExtractOptions {
                                chunk_depth,
                                ..opts
                            },
                            &t,
                            &|_| true,
                        )
                    })
                    .expect("chunked trim");
                assert!(
                    bytes == reference,
                    "{t:?}, chunk depth {chunk_depth}, {threads} threads: the bytes differ \
                     from the in-memory trim ({report:?} against {reference_report:?})"
                );
                assert_eq!(
                    report.low_density_faces as usize,
                    reference_report.low_density_faces
                );
                assert_eq!(report.islands as usize, reference_report.islands);
                assert_eq!(report.island_faces as usize, reference_report.island_faces);
                assert_eq!(
                    report.small_components as usize,
                    reference_report.small_components
                );
                seen.islands += report.islands;
                seen.small_components += report.small_components;
                seen.split_vertices += report.split_vertices;
            }
        }
    }
    println!("over all cases: {seen:?}");
    // The cases exercise what they are meant to: islands, small components, cut pinches.
    assert!(seen.islands > 0, "{seen:?}");
    assert!(seen.small_components > 0, "{seen:?}");
    assert!(seen.split_vertices > 0, "{seen:?}");
}

#[test]
fn stopped_component_tasks_resume_to_the_same_bytes_damaged_redone_missing_refused() {
    let (field, _dir, store) = ragged_sphere();
    let opts = ExtractOptions {
        density: true,
        ..options(2)
    };
    let t = TrimOptions {
        threshold: Some(5.0),
        min_island: 0.001,
        min_component: 0.0,
    };
    let whole = tempfile::tempdir().expect("tempdir");
    let (reference, _) =
        chunked_bytes(whole.path(), &store, &field, &opts, &t, &|_| true).expect("trim");
    let job = tempfile::tempdir().expect("tempdir");
    // A run stopped after the even chunks' tasks cannot assemble.
    let stopped = chunked_bytes(job.path(), &store, &field, &opts, &t, &|k| k % 2 == 0);
    assert!(stopped.is_err(), "assembled with missing component files");
    let comp = job.path().join("extract/components");
    assert!(comp.join("chunk-0000000.comp").exists());
    assert!(!comp.join("chunk-0000001.comp").exists());
    // Damage a saved one: it is redone, not used.
    let damaged = comp.join("chunk-0000002.comp");
    let mut bytes = std::fs::read(&damaged).expect("read");
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&damaged, bytes).expect("write");
    let (resumed, _) =
        chunked_bytes(job.path(), &store, &field, &opts, &t, &|_| true).expect("resume");
    assert!(resumed == reference, "the resumed run differs");
    // Another threshold makes the saved component files stale.
    let other = TrimOptions {
        threshold: Some(6.0),
        ..t
    };
    let (changed, _) =
        chunked_bytes(job.path(), &store, &field, &opts, &other, &|_| true).expect("rerun");
    assert!(changed != reference, "the threshold changed nothing");
}

/// The smaller of two spheres' signed distances: a big sphere and a small one apart.
struct TwoSpheres;

const BIG: (DVec3, f64) = (DVec3::new(0.4, 0.5, 0.5), 0.25);
const SMALL: (DVec3, f64) = (DVec3::new(0.8, 0.5, 0.5), 0.05);

impl ImplicitField for TwoSpheres {
    fn value(&self, p: DVec3) -> f64 {
        ((p - BIG.0).length() - BIG.1).min((p - SMALL.0).length() - SMALL.1)
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        let (c, _) = if (p - BIG.0).length() - BIG.1 < (p - SMALL.0).length() - SMALL.1 {
            BIG
        } else {
            SMALL
        };
        (p - c).normalize_or_zero()
    }
}

#[test]
fn min_component_drops_exactly_the_small_sphere_and_stays_closed_manifold() {
    let mut rng = Rng::new(5);
    let mut points = Vec::new();
    for (centre, radius, n) in [(BIG.0, BIG.1, 20000), (SMALL.0, SMALL.1, 2000)] {
        for _ in 0..n {
            let d = DVec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            )
            .normalize_or_zero();
            points.push((centre + radius * d, d, 0));
        }
    }
    let (_dir, store) = store_of(&points, 6);
    let opts = options(2);
    let mesh = extract(&store, &TwoSpheres, &opts).expect("extract");
    assert_eq!(check(&mesh).components, 2, "two spheres");
    let on_small = |p: &DVec3| (*p - SMALL.0).length() < 2.0 * SMALL.1;
    let small_faces = mesh
        .faces
        .iter()
        .filter(|f| on_small(&mesh.vertices.positions[f[0] as usize]))
        .count();
    assert!(small_faces > 50, "the small sphere is meshed");
    let t = TrimOptions {
        threshold: None,
        min_island: 0.0,
        min_component: 0.2,
    };
    let mut cleaned = mesh.clone();
    let report = trim(&mut cleaned, &t).expect("min_component");
    assert_eq!(report.small_components, 1);
    assert_eq!(report.small_component_faces, small_faces);
    assert_eq!(cleaned.faces.len(), mesh.faces.len() - small_faces);
    assert_eq!(
        assert_closed_manifold(&cleaned, "without the small sphere"),
        0
    );
    assert_eq!(check(&cleaned).components, 1);
    assert!(cleaned.vertices.positions.iter().all(|p| !on_small(p)));
    // The chunked run gives the same bytes for every chunk depth.
    let reference = ply_bytes(&cleaned);
    for chunk_depth in [1, 2, 3] {
        let job = tempfile::tempdir().expect("tempdir");
        let (bytes, chunked) = chunked_bytes(
            job.path(),
            &store,
            &TwoSpheres,
            &options(chunk_depth),
            &t,
            &|_| true,
        )
        .expect("chunked");
        assert_eq!(chunked.small_components, 1);
        assert!(bytes == reference, "chunk depth {chunk_depth} differs");
    }
    // A threshold below the small sphere's share keeps both.
    let mut both = mesh.clone();
    let kept = trim(
        &mut both,
        &TrimOptions {
            min_component: 0.01,
            ..t
        },
    )
    .expect("trim");
    assert_eq!(kept.small_components, 0);
    assert!(
        ply_bytes(&both) == ply_bytes(&mesh),
        "nothing dropped, same mesh"
    );
}
