//! The chunk seams on sparse, adaptive trees: random clouds of every kind that makes a tree
//! lopsided (one point, identical points, tight clusters, far-apart islands, lines, planes,
//! shells of very different radii; 1 to 100k points) at depths 4–19, extracted in chunks of
//! every depth 1–6 through the job folder (chunk files, component tasks, streamed assembly):
//! the extraction succeeds, the mesh is closed and manifold, and it is the bytes of a
//! single-chunk extraction, with one thread or two. A second property runs the same on the
//! screened Poisson field of the cloud itself, where the degenerate clouds put the surface
//! through large coarse leaves far from the samples (the case that failed with "a face uses
//! vertex …, which chunk … does not list").
//!
//! `PROPTEST_CASES=N` runs more cases than CI's 8 (and 3 Poisson ones), and
//! `OCTOSURF_SPARSE_FULL=1` takes clouds up to 100k points at every depth instead of CI's
//! smaller ones (see the README's Tests section); a release build runs them fast:
//! `OCTOSURF_SPARSE_FULL=1 PROPTEST_CASES=200 cargo test --release --test tests dmc::sparse`.

use glam::DVec3;
use octosurf::dmc::TrimOptions;
use octosurf::dmc::{extract, ExtractOptions, ImplicitField};
use octosurf::octree::OctreeStore;
use octosurf::poisson::{solve, PoissonParams};
use octosurf::sample::Rng;
use proptest::prelude::*;

use super::stream::job_bytes;
use super::trim::chunked_bytes;
use super::{assert_closed_manifold, options, ply_bytes, store_of};

/// The kinds of cloud that make a sparse, lopsided tree.
#[derive(Clone, Copy, Debug)]
enum CloudKind {
    /// The same point repeated.
    Identical,
    /// A few tight clusters (a few finest cells wide).
    Clusters,
    /// Clusters in far-apart corners of the cube, nothing between them.
    Islands,
    /// Points on a segment.
    Line,
    /// Points on a planar patch.
    Plane,
    /// Points on two concentric spheres, one a few cells wide, one a third of the cube.
    Shells,
}

const KINDS: [CloudKind; 6] = [
    CloudKind::Identical,
    CloudKind::Clusters,
    CloudKind::Islands,
    CloudKind::Line,
    CloudKind::Plane,
    CloudKind::Shells,
];

/// A random unit vector.
fn direction(rng: &mut Rng) -> DVec3 {
    loop {
        let v = DVec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian());
        if v.length() > 1e-6 {
            return v.normalize();
        }
    }
}

/// `count` points of `kind` in the unit cube (normals +z; the stores are unweighted).
fn cloud(kind: CloudKind, count: usize, depth: u8, rng: &mut Rng) -> Vec<(DVec3, DVec3, u16)> {
    let cell = 0.5f64.powi(i32::from(depth));
    let inside = |p: DVec3| p.clamp(DVec3::splat(0.001), DVec3::splat(0.999));
    let centre = DVec3::new(
        rng.range(0.3, 0.7),
        rng.range(0.3, 0.7),
        rng.range(0.3, 0.7),
    );
    let points: Vec<DVec3> = match kind {
        CloudKind::Identical => vec![centre; count],
        CloudKind::Clusters | CloudKind::Islands => {
            let clusters = 1 + (rng.next_u64() % 4) as usize;
            let centres: Vec<DVec3> = (0..clusters)
                .map(|i| match kind {
                    CloudKind::Islands => {
                        // Opposite corners, then anywhere near the faces.
                        let corner = if i % 2 == 0 { 0.03 } else { 0.97 };
                        DVec3::new(corner, rng.range(0.02, 0.98), 1.0 - corner)
                    }
                    _ => DVec3::new(
                        rng.range(0.3, 0.7),
                        rng.range(0.3, 0.7),
                        rng.range(0.3, 0.7),
                    ),
                })
                .collect();
            let spread = cell * rng.range(0.5, 6.0);
            (0..count)
                .map(|i| {
                    let c = centres[i % clusters];
                    inside(c + DVec3::new(rng.gaussian(), rng.gaussian(), rng.gaussian()) * spread)
                })
                .collect()
        }
        CloudKind::Line => {
            let d = direction(rng) * rng.range(0.05, 0.3);
            (0..count)
                .map(|_| inside(centre + d * rng.range(-1.0, 1.0)))
                .collect()
        }
        CloudKind::Plane => {
            let n = direction(rng);
            let u = n.any_orthonormal_vector();
            let v = n.cross(u);
            let size = rng.range(0.05, 0.3);
            (0..count)
                .map(|_| {
                    inside(centre + (u * rng.range(-1.0, 1.0) + v * rng.range(-1.0, 1.0)) * size)
                })
                .collect()
        }
        CloudKind::Shells => {
            let radii = [cell * rng.range(1.0, 4.0), rng.range(0.1, 0.3)];
            (0..count)
                .map(|i| inside(centre + direction(rng) * radii[i % 2]))
                .collect()
        }
    };
    points.into_iter().map(|p| (p, DVec3::Z, 0u16)).collect()
}

/// The most points a case at `depth` takes: the range (100k points) with
/// `OCTOSURF_SPARSE_FULL=1`, else a range that keeps CI's cases to seconds in a debug
/// build (the reference builder's closure, hence the tree, grows with points × depth).
fn max_points(depth: u8) -> usize {
    let full = std::env::var_os("OCTOSURF_SPARSE_FULL").is_some_and(|v| v == "1");
    match (depth, full) {
        (0..=8, true) => 100_000,
        (9..=12, true) => 20_000,
        (_, true) => 5_000,
        (0..=6, false) => 20_000,
        (7..=9, false) => 2_000,
        (10..=12, false) => 300,
        (_, false) => 100,
    }
}

/// Balls, as a signed distance: closed surfaces through fine and coarse leaves alike. Their
/// centres lie in the middle of the cube (some on the cloud's points, where the tree is
/// fine), their radii span a few finest cells to a coarse leaf; they stay clear of every
/// leaf that touches the cube's faces (depth ≥ 1 leaves there have a centre within a
/// quarter of a face), so the mesh is closed.
struct Balls(Vec<(DVec3, f64)>);

impl Balls {
    fn around(points: &[(DVec3, DVec3, u16)], depth: u8, rng: &mut Rng) -> Balls {
        let cell = 0.5f64.powi(i32::from(depth));
        let middle =
            |p: DVec3| p.cmpge(DVec3::splat(0.34)).all() && p.cmple(DVec3::splat(0.66)).all();
        let mut centres: Vec<DVec3> = points
            .iter()
            .map(|(p, _, _)| *p)
            .filter(|&p| middle(p))
            .take(4)
            .collect();
        centres.push(DVec3::new(
            rng.range(0.34, 0.66),
            rng.range(0.34, 0.66),
            rng.range(0.34, 0.66),
        ));
        let balls = centres
            .into_iter()
            .map(|c| {
                let radius = (2.0 * cell) * (0.07 / (2.0 * cell)).max(1.0).powf(rng.uniform());
                (c, radius.min(0.07))
            })
            .collect();
        Balls(balls)
    }
}

impl ImplicitField for Balls {
    fn value(&self, p: DVec3) -> f64 {
        self.0
            .iter()
            .map(|&(c, r)| (p - c).length() - r)
            .fold(f64::INFINITY, f64::min)
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        let nearest = self
            .0
            .iter()
            .min_by(|a, b| ((p - a.0).length() - a.1).total_cmp(&((p - b.0).length() - b.1)));
        nearest.map_or(DVec3::Z, |&(c, _)| (p - c).normalize_or_zero())
    }
}

/// The small-component removal `octosurf extract` runs by default.
fn default_cleaning() -> TrimOptions {
    TrimOptions {
        threshold: None,
        min_island: 0.0,
        min_component: 1e-4,
    }
}

/// The job extraction of `field` over `store` in chunks of every depth 1..=6 (at most the
/// store's depth), plain and with the default component removal, is the bytes of the
/// single-chunk extraction; `threads` runs it in a pool of that many threads.
fn assert_every_chunk_depth_gives_single_chunk_bytes<F: ImplicitField>(
    store: &OctreeStore,
    field: &F,
    base: ExtractOptions,
    what: &str,
) -> Vec<u8> {
    let plain = |c: u8, threads: usize| {
        let job = tempfile::tempdir().expect("tempdir");
        let opts = ExtractOptions {
            chunk_depth: c,
            ..base
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| job_bytes(job.path(), store, field, &opts))
    };
    let cleaned = |c: u8| {
        let job = tempfile::tempdir().expect("tempdir");
        let opts = ExtractOptions {
            chunk_depth: c,
            ..base
        };
        chunked_bytes(
            job.path(),
            store,
            field,
            &opts,
            &default_cleaning(),
            &|_| true,
        )
        .unwrap_or_else(|e| panic!("{what}: cleaning at chunk depth {c}: {e}"))
        .0
    };
    let single = plain(0, 2);
    let single_cleaned = cleaned(0);
    for c in 1..=store.depth().min(6) {
        assert!(
            plain(c, 2) == single,
            "{what}: chunk depth {c} changed the bytes"
        );
        assert!(
            cleaned(c) == single_cleaned,
            "{what}: chunk depth {c} changed the cleaned bytes"
        );
    }
    let c = store.depth().min(3);
    assert!(
        plain(c, 1) == single,
        "{what}: one thread changed the bytes"
    );
    single
}

fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(8);
    ProptestConfig {
        cases,
        max_shrink_iters: 64,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    /// Closed balls over sparse trees: every chunk depth gives the single chunk's bytes, and
    /// the mesh is closed, manifold and outward.
    #[test]
    fn sparse_trees_extract_closed_and_the_same_in_every_chunking(
        kind in 0..KINDS.len(),
        depth in 4u8..=19,
        size in 0.0f64..1.0,
        seed in any::<u64>(),
    ) {
        let mut rng = Rng::new(seed);
        let count = (max_points(depth) as f64).powf(size).round().max(1.0) as usize;
        let points = cloud(KINDS[kind], count, depth, &mut rng);
        let what = format!("{:?}, {count} points at depth {depth}", KINDS[kind]);
        let (_dir, store) = store_of(&points, depth);
        let field = Balls::around(&points, depth, &mut rng);
        let bytes = assert_every_chunk_depth_gives_single_chunk_bytes(&store, &field, options(0), &what);
        let mesh = extract(&store, &field, &options(0)).expect("extract in memory");
        prop_assert!(ply_bytes(&mesh) == bytes, "{}: the job and in-memory meshes differ", what);
        assert_closed_manifold(&mesh, &what);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: config().cases.div_ceil(3), ..config() })]

    /// The screened Poisson field of degenerate and sparse clouds (its iso-surface crosses
    /// large coarse leaves far from the samples): extraction succeeds in every chunking and
    /// gives the single chunk's bytes.
    #[test]
    fn poisson_fields_of_sparse_clouds_extract_the_same_in_every_chunking(
        kind in 0..KINDS.len(),
        depth in 4u8..=8,
        size in 0.0f64..1.0,
        seed in any::<u64>(),
    ) {
        let mut rng = Rng::new(seed);
        let count = (max_points(depth).min(500) as f64).powf(size).round().max(1.0) as usize;
        let mut points = cloud(KINDS[kind], count, depth, &mut rng);
        for (_, n, _) in &mut points {
            *n = direction(&mut rng);
        }
        let what = format!("Poisson, {:?}, {count} points at depth {depth}", KINDS[kind]);
        let (_dir, store) = store_of(&points, depth);
        let solution = solve(&store, &PoissonParams::default()).expect("solve");
        let base = ExtractOptions {
            iso: solution.iso_value(),
            inside_below: false,
            ..options(0)
        };
        assert_every_chunk_depth_gives_single_chunk_bytes(&store, &solution, base, &what);
    }
}
