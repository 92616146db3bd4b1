//! The kd-tree over a cloud's positions and the canonical order of neighbours: what the
//! uniform grid of `grid.rs` falls back to for the points it cannot settle, and the
//! reference search `estimate.rs` offers (`neighbourhoods_in`). Both searches order their
//! candidates here (`canonical_cmp`, by squared distance summed x, y, z, then coordinates),
//! so that which neighbours are chosen never depends on the search, the indices or the
//! threads. Below both, so that neither imports the other for it.

use std::cmp::Ordering;
use std::num::NonZeroUsize;

use glam::DVec3;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

use crate::error::{Error, Result};

/// Points per kd-tree leaf.
const LEAF: usize = 16;

/// The kd-tree type used for neighbour queries: positions as `f64`, items are indices.
pub type PointTree = ImmutableKdTree<f64, u32, 3, LEAF>;

/// Checks that `positions` can be searched: fewer than 2^32 points, all finite.
///
/// # Errors
/// `Error::InvalidArgument` when there are more than `u32::MAX` points or a coordinate is
/// not finite (naming the point).
pub fn check_positions(positions: &[DVec3]) -> Result<()> {
    if u32::try_from(positions.len()).is_err() {
        return Err(Error::InvalidArgument(format!(
            "{} points in one neighbour search; the limit is {}",
            positions.len(),
            u32::MAX
        )));
    }
    if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "point {i} has a coordinate that is not finite: {:?}",
            positions[i]
        )));
    }
    Ok(())
}

/// Builds the kd-tree over `positions`.
///
/// # Errors
/// As `check_positions`.
pub fn build_tree(positions: &[DVec3]) -> Result<PointTree> {
    check_positions(positions)?;
    let coords: Vec<[f64; 3]> = positions.iter().map(|p| p.to_array()).collect();
    Ok(ImmutableKdTree::new_from_slice(&coords))
}

/// Interleaves the low 21 bits of `x`, `y` and `z`.
pub(crate) fn morton3(x: u64, y: u64, z: u64) -> u64 {
    fn spread(v: u64) -> u64 {
        let mut v = v & 0x1f_ffff;
        v = (v | (v << 32)) & 0x1f_0000_0000_ffff;
        v = (v | (v << 16)) & 0x1f_0000_ff00_00ff;
        v = (v | (v << 8)) & 0x100f_00f0_0f00_f00f;
        v = (v | (v << 4)) & 0x10c3_0c30_c30c_30c3;
        v = (v | (v << 2)) & 0x1249_2492_4924_9249;
        v
    }
    spread(x) | (spread(y) << 1) | (spread(z) << 2)
}

/// Squared Euclidean distance, summed x, y, z in that order (as everywhere in the searches).
pub(crate) fn squared_distance(a: DVec3, b: DVec3) -> f64 {
    let d = a - b;
    d.x * d.x + d.y * d.y + d.z * d.z
}

/// Relative slack on kd-tree search bounds, so that a rounding difference between kiddo's
/// distances and ours never hides a point; candidates are then filtered with our distances.
const BOUND_SLACK: f64 = 1e-12;

/// One point's neighbours from the kd-tree in canonical order (the k smallest by squared
/// distance, then coordinates, ties at the k-th distance included before choosing), and the
/// reach of the search.
pub(crate) fn tree_neighbours(
    tree: &PointTree,
    positions: &[DVec3],
    query: DVec3,
    k: usize,
    radius: Option<f64>,
) -> (Vec<u32>, f64) {
    let q = query.to_array();
    let count = NonZeroUsize::new(k.max(1)).expect("k is at least 1");
    let r2 = radius.map(|r| r * r);
    let first = match r2 {
        Some(r2) => {
            tree.nearest_n_within::<SquaredEuclidean>(&q, r2 * (1.0 + BOUND_SLACK), count, false)
        }
        None => tree.nearest_n::<SquaredEuclidean>(&q, count),
    };
    let found = if first.len() == k {
        let bound = first.iter().map(|n| n.distance).fold(0.0, f64::max);
        tree.within_unsorted::<SquaredEuclidean>(
            &q,
            bound * (1.0 + BOUND_SLACK) + f64::MIN_POSITIVE,
        )
    } else {
        first
    };
    let mut keyed: Vec<(f64, DVec3, u32)> = found
        .iter()
        .map(|n| {
            let p = positions[n.item as usize];
            (squared_distance(query, p), p, n.item)
        })
        .filter(|(d2, _, _)| !matches!(r2, Some(r2) if *d2 > r2))
        .collect();
    keyed.sort_by(|a, b| canonical_cmp(*a, *b));
    keyed.truncate(k);
    let farthest = keyed.last().map_or(0.0, |n| n.0.sqrt());
    let reach = match radius {
        Some(r) if keyed.len() < k => r,
        _ => farthest,
    };
    (keyed.iter().map(|n| n.2).collect(), reach)
}

/// The canonical order of neighbours: by squared distance, then by coordinates, so that which
/// positions are chosen does not depend on indices (which differ between the in-memory and
/// the chunked runs); only copies of one position are ordered by index.
pub(crate) fn canonical_cmp(a: (f64, DVec3, u32), b: (f64, DVec3, u32)) -> Ordering {
    a.0.total_cmp(&b.0).then_with(|| {
        a.1.x
            .total_cmp(&b.1.x)
            .then(a.1.y.total_cmp(&b.1.y))
            .then(a.1.z.total_cmp(&b.1.z))
            .then(a.2.cmp(&b.2))
    })
}

/// `canonical_cmp(a, b) == Less`, with a fast path when the distances differ.
#[inline]
pub(crate) fn canonical_key_less(a: (f64, DVec3, u32), b: (f64, DVec3, u32)) -> bool {
    if a.0 != b.0 {
        return a.0 < b.0;
    }
    canonical_cmp(a, b) == Ordering::Less
}
