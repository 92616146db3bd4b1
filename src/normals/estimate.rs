//! Normal estimation by local plane fitting: the k nearest neighbours of each point (the
//! uniform grid of `grid.rs`, and a kiddo kd-tree for what it cannot settle and as the
//! reference), the covariance of their positions, and its eigenvector of smallest eigenvalue
//! (in closed form, with a Jacobi solver for 3 x 3 symmetric matrices written here for nearly
//! repeated eigenvalues). Each normal comes with a confidence from
//! the eigenvalues that a solver can use as a weight.
//!
//! This module owns the neighbour graph and the unoriented normals. It does not orient them
//! (that is `orient.rs`) and does no I/O. Results depend only on the positions of each point's
//! neighbours, never on their indices or on the thread count: neighbours are put in a canonical
//! order (distance, then coordinates) before the covariance is summed, so the out-of-core driver
//! reproduces the in-memory result bit for bit.
//!
//! # References
//! Hugues Hoppe, Tony DeRose, Tom Duchamp, John McDonald, Werner Stuetzle, "Surface
//! reconstruction from unorganized points", SIGGRAPH 1992 (tangent planes by PCA).
//! Mark Pauly, Markus Gross, Leif Kobbelt, "Efficient simplification of point-sampled
//! surfaces", IEEE Visualization 2002 (surface variation λ0 / (λ0 + λ1 + λ2)).

use std::cmp::Ordering;
use std::num::NonZeroUsize;

use glam::DVec3;
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rayon::prelude::*;

use crate::error::{Error, Result};

/// Points per kd-tree leaf.
const LEAF: usize = 16;

/// The kd-tree type used for neighbour queries: positions as `f64`, items are indices.
pub type PointTree = ImmutableKdTree<f64, u32, 3, LEAF>;

/// Neighbours per plane fit, the point included, when none is given (`--normals-k` of
/// `octosurf normals`, `ingest` and `reconstruct`; Python's `k`/`normals_k`).
pub const DEFAULT_K: usize = 16;

/// How the neighbourhood of a point is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalParams {
    /// Number of nearest neighbours, the point itself included (at least 3).
    pub k: usize,
    /// When set, only neighbours within this distance are used (still at most `k`).
    pub radius: Option<f64>,
}

impl Default for NormalParams {
    fn default() -> Self {
        NormalParams {
            k: DEFAULT_K,
            radius: None,
        }
    }
}

impl NormalParams {
    /// Checks that the parameters can be used.
    ///
    /// # Errors
    /// `Error::InvalidArgument` when `k < 3` or `k` is absurdly large (> 1024), or when the
    /// radius is not a positive finite number.
    pub fn validate(&self) -> Result<()> {
        if !(3..=1024).contains(&self.k) {
            return Err(Error::InvalidArgument(format!(
                "k = {} neighbours: a plane fit needs between 3 and 1024",
                self.k
            )));
        }
        if let Some(r) = self.radius {
            if !(r.is_finite() && r > 0.0) {
                return Err(Error::InvalidArgument(format!(
                    "radius {r}: expected a positive distance"
                )));
            }
        }
        Ok(())
    }
}

/// The neighbour lists of a set of points in compressed rows: the neighbours of point `i` are
/// `indices[offsets[i]..offsets[i + 1]]`, the point itself first, in canonical order
/// (increasing distance, ties by coordinates).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Neighbourhoods {
    offsets: Vec<usize>,
    indices: Vec<u32>,
    /// Distance to the farthest neighbour found, or the radius when fewer than `k` were found.
    reach: Vec<f64>,
    /// The points in Morton order: the order in which work is done, for cache locality.
    order: Vec<u32>,
}

impl Neighbourhoods {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// True when there is no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The neighbours of point `i` (itself first).
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }

    /// How far the search for point `i` had to look: the distance of its farthest neighbour,
    /// or the radius when fewer than `k` neighbours lie within it. Any point closer than this
    /// could have changed the neighbourhood.
    pub fn reach(&self, i: usize) -> f64 {
        self.reach[i]
    }
}

/// An unoriented normal per point and its confidence in `[0, 1]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Estimate {
    /// Unit normals, sign canonical (largest component positive) until oriented.
    pub normals: Vec<DVec3>,
    /// `1 - 3 σ` with σ = λ0 / (λ0 + λ1 + λ2) the surface variation: 1 on a plane, 0 for
    /// isotropic neighbourhoods; 0 when fewer than 3 neighbours were found.
    pub confidence: Vec<f64>,
}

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

/// The neighbourhoods of every point, in parallel, by the uniform grid of `grid.rs` (with the
/// kd-tree for the points the grid cannot answer exactly).
///
/// # Errors
/// As `NormalParams::validate` and `check_positions`.
pub fn neighbourhoods(positions: &[DVec3], params: &NormalParams) -> Result<Neighbourhoods> {
    params.validate()?;
    check_positions(positions)?;
    let want = super::grid::Want {
        lists: true,
        fits: false,
    };
    let rows = super::grid::neighbour_rows(positions, params.k, params.radius, want);
    Ok(assemble(positions.len(), rows))
}

/// The neighbourhoods of every point and the plane fits of them, in one search: the same
/// result as `neighbourhoods` and `estimate_from`, without walking the lists twice.
///
/// # Errors
/// As `neighbourhoods`.
pub fn neighbourhoods_and_fits(
    positions: &[DVec3],
    params: &NormalParams,
) -> Result<(Neighbourhoods, Estimate)> {
    params.validate()?;
    check_positions(positions)?;
    let want = super::grid::Want {
        lists: true,
        fits: true,
    };
    let mut rows = super::grid::neighbour_rows(positions, params.k, params.radius, want);
    let fits = std::mem::take(&mut rows.fits);
    let estimate = scatter_fits(positions.len(), &rows.order, &fits);
    Ok((assemble(positions.len(), rows), estimate))
}

/// Normals, confidences and search reaches of every point, in the input's order, without
/// neighbour lists (for orientations that do not need the graph): the same normals and
/// confidences as `estimate_normals`, the same reaches as `neighbourhoods`.
pub(crate) fn fits_and_reach(
    positions: &[DVec3],
    params: &NormalParams,
) -> Result<(Estimate, Vec<f64>)> {
    params.validate()?;
    check_positions(positions)?;
    let want = super::grid::Want {
        lists: false,
        fits: true,
    };
    let rows = super::grid::neighbour_rows(positions, params.k, params.radius, want);
    let estimate = scatter_fits(positions.len(), &rows.order, &rows.fits);
    let mut reach = vec![0.0; positions.len()];
    for (&i, &r) in rows.order.iter().zip(&rows.reach) {
        reach[i as usize] = r;
    }
    Ok((estimate, reach))
}

/// Puts fits given in processing order (`order[s]` is the input index of the `s`-th) into the
/// input's order.
fn scatter_fits(n: usize, order: &[u32], fits: &[(DVec3, f64)]) -> Estimate {
    let mut estimate = Estimate {
        normals: vec![DVec3::Z; n],
        confidence: vec![0.0; n],
    };
    for (&i, &(normal, confidence)) in order.iter().zip(fits) {
        estimate.normals[i as usize] = normal;
        estimate.confidence[i as usize] = confidence;
    }
    estimate
}

/// The neighbourhoods of every point of `positions`, searched in `tree` (built from the same
/// positions) in Morton order: the reference the grid search is tested against; the same
/// result as `neighbourhoods`. `params` must be valid.
pub fn neighbourhoods_in(
    tree: &PointTree,
    positions: &[DVec3],
    params: &NormalParams,
) -> Neighbourhoods {
    let order = spatial_order(positions);
    // Queries run in Morton order: consecutive queries touch the same leaves and points.
    let found: Vec<(Vec<u32>, f64)> = order
        .par_iter()
        .map(|&i| {
            tree_neighbours(
                tree,
                positions,
                positions[i as usize],
                params.k,
                params.radius,
            )
        })
        .collect();
    let mut rows = super::grid::Rows {
        order,
        counts: Vec::with_capacity(found.len()),
        flat: Vec::new(),
        reach: Vec::with_capacity(found.len()),
        fallbacks: 0,
        fits: Vec::new(),
    };
    for (row, reach) in found {
        rows.counts.push(row.len() as u32);
        rows.flat.extend(row);
        rows.reach.push(reach);
    }
    assemble(positions.len(), rows)
}

/// Puts rows given in processing order into compressed rows by input index.
fn assemble(n: usize, rows: super::grid::Rows) -> Neighbourhoods {
    let mut counts = vec![0usize; n];
    let mut reach = vec![0.0; n];
    for ((&i, &count), &r) in rows.order.iter().zip(&rows.counts).zip(&rows.reach) {
        counts[i as usize] = count as usize;
        reach[i as usize] = r;
    }
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0usize);
    for c in &counts {
        offsets.push(offsets.last().copied().unwrap_or(0) + c);
    }
    let mut indices = vec![0u32; offsets.last().copied().unwrap_or(0)];
    let mut from = 0usize;
    for (&i, &count) in rows.order.iter().zip(&rows.counts) {
        let (i, count) = (i as usize, count as usize);
        indices[offsets[i]..offsets[i + 1]].copy_from_slice(&rows.flat[from..from + count]);
        from += count;
    }
    Neighbourhoods {
        offsets,
        indices,
        reach,
        order: rows.order,
    }
}

/// The indices of `positions` sorted by the Morton code of their position (21 bits per
/// axis over the bounding box), ties by index.
pub fn spatial_order(positions: &[DVec3]) -> Vec<u32> {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    for p in positions {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let extent = (hi - lo).max_element();
    let scale = if extent > 0.0 {
        ((1u64 << 21) - 1) as f64 / extent
    } else {
        0.0
    };
    let mut keyed: Vec<(u64, u32)> = positions
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = ((*p - lo) * scale).max(DVec3::ZERO);
            (morton3(q.x as u64, q.y as u64, q.z as u64), i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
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
            (super::grid::squared_distance(query, p), p, n.item)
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

/// Normals and confidences of every point from its neighbourhood, in parallel.
pub fn estimate_from(positions: &[DVec3], graph: &Neighbourhoods) -> Estimate {
    let fits: Vec<(DVec3, f64)> = graph
        .order
        .par_iter()
        .map(|&i| plane_fit(positions, graph.of(i as usize)))
        .collect();
    let n = graph.len();
    let mut estimate = Estimate {
        normals: vec![DVec3::Z; n],
        confidence: vec![0.0; n],
    };
    for (&i, (normal, confidence)) in graph.order.iter().zip(fits) {
        estimate.normals[i as usize] = normal;
        estimate.confidence[i as usize] = confidence;
    }
    estimate
}

/// Estimates unoriented normals for all points (neighbour search plus plane fits).
///
/// # Errors
/// As `neighbourhoods`.
pub fn estimate_normals(positions: &[DVec3], params: &NormalParams) -> Result<Estimate> {
    Ok(fits_and_reach(positions, params)?.0)
}

/// The plane fit of one neighbourhood (first entry: the point itself): normal and confidence.
pub fn plane_fit(positions: &[DVec3], neighbours: &[u32]) -> (DVec3, f64) {
    fit_by(neighbours.len(), |t| positions[neighbours[t] as usize])
}

/// The plane fit of the neighbour positions `points` (canonical order, the point itself
/// first): the same arithmetic, so the same bits, as `plane_fit` on their indices.
pub(crate) fn fit_points(points: &[DVec3]) -> (DVec3, f64) {
    fit_by(points.len(), |t| points[t])
}

/// The plane fit of `count` neighbour positions, the `t`-th given by `at(t)`.
#[inline]
fn fit_by(count: usize, at: impl Fn(usize) -> DVec3) -> (DVec3, f64) {
    if count < 3 {
        return (DVec3::Z, 0.0);
    }
    // Coordinates relative to the point itself keep the sums well conditioned far from the
    // origin (LiDAR coordinates in the millions).
    let origin = at(0);
    let mut mean = DVec3::ZERO;
    for t in 0..count {
        mean += at(t) - origin;
    }
    mean /= count as f64;
    let mut c = [0.0f64; 6]; // xx xy xz yy yz zz
    for t in 0..count {
        let d = at(t) - origin - mean;
        c[0] += d.x * d.x;
        c[1] += d.x * d.y;
        c[2] += d.x * d.z;
        c[3] += d.y * d.y;
        c[4] += d.y * d.z;
        c[5] += d.z * d.z;
    }
    let matrix = [[c[0], c[1], c[2]], [c[1], c[3], c[4]], [c[2], c[4], c[5]]];
    let total = c[0] + c[3] + c[5];
    let Some((smallest, normal)) = smallest_eigenpair(matrix) else {
        return (DVec3::Z, 0.0);
    };
    if total.partial_cmp(&0.0) != Some(Ordering::Greater) || !normal.is_finite() {
        return (DVec3::Z, 0.0);
    }
    let variation = smallest.max(0.0) / total;
    let confidence = (1.0 - 3.0 * variation).clamp(0.0, 1.0);
    (canonical_sign(normal), confidence)
}

/// The smallest eigenvalue of a symmetric 3 x 3 matrix and a unit eigenvector of it, in
/// closed form: the eigenvalues by the trigonometric solution of the characteristic cubic
/// (Smith 1961), the eigenvector as the largest cross product of two rows of `m - λ I`. Falls
/// back to the Jacobi solver when the two smallest eigenvalues are too close for the cross
/// product to be accurate; `None` when the matrix is a multiple of the identity (every
/// direction is an eigenvector: no plane) or not finite.
pub fn smallest_eigenpair(m: [[f64; 3]; 3]) -> Option<(f64, DVec3)> {
    let off = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let (d0, d1, d2) = (m[0][0] - q, m[1][1] - q, m[2][2] - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off;
    if !p2.is_finite() || p2 <= 0.0 {
        return None;
    }
    let p = (p2 / 6.0).sqrt();
    let b = [
        [d0 / p, m[0][1] / p, m[0][2] / p],
        [m[1][0] / p, d1 / p, m[1][2] / p],
        [m[2][0] / p, m[2][1] / p, d2 / p],
    ];
    let det = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1])
        - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
        + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    // The cross product loses accuracy as the gap to the middle eigenvalue closes.
    if middle - smallest < 1e-6 * (largest - smallest) {
        let (values, vectors) = symmetric_eigen3(m);
        return Some((values[0], vectors[0]));
    }
    let row = |i: usize| {
        DVec3::new(m[i][0], m[i][1], m[i][2])
            - DVec3::new(
                f64::from(u8::from(i == 0)),
                f64::from(u8::from(i == 1)),
                f64::from(u8::from(i == 2)),
            ) * smallest
    };
    let (r0, r1, r2) = (row(0), row(1), row(2));
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = candidates
        .iter()
        .copied()
        .max_by(|a, b| a.length_squared().total_cmp(&b.length_squared()))
        .unwrap_or(DVec3::ZERO);
    let length = best.length();
    if !(length.is_finite() && length > 0.0) {
        let (values, vectors) = symmetric_eigen3(m);
        return Some((values[0], vectors[0]));
    }
    Some((smallest, best / length))
}

/// Flips `n` so that its component of largest magnitude is positive (a deterministic sign
/// before orientation).
pub fn canonical_sign(n: DVec3) -> DVec3 {
    let a = n.abs();
    let major = if a.x >= a.y && a.x >= a.z {
        n.x
    } else if a.y >= a.z {
        n.y
    } else {
        n.z
    };
    if major < 0.0 {
        -n
    } else {
        n
    }
}

/// Eigen decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations: eigenvalues in
/// increasing order and their unit eigenvectors.
pub fn symmetric_eigen3(m: [[f64; 3]; 3]) -> ([f64; 3], [DVec3; 3]) {
    let mut a = m;
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..32 {
        if a[0][1] == 0.0 && a[0][2] == 0.0 && a[1][2] == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            rotate(&mut a, &mut v, p, q);
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[i][i].total_cmp(&a[j][j]).then(i.cmp(&j)));
    let column = |c: usize| DVec3::new(v[0][c], v[1][c], v[2][c]);
    (
        [
            a[order[0]][order[0]],
            a[order[1]][order[1]],
            a[order[2]][order[2]],
        ],
        [column(order[0]), column(order[1]), column(order[2])],
    )
}

/// One Jacobi rotation zeroing `a[p][q]`, accumulated into the eigenvector columns `v`.
fn rotate(a: &mut [[f64; 3]; 3], v: &mut [[f64; 3]; 3], p: usize, q: usize) {
    let apq = a[p][q];
    // An off-diagonal entry below the rounding of its diagonal pair is zero for good (this
    // is what ends the sweeps).
    if apq.abs() <= 0.5 * f64::EPSILON * (a[p][p].abs() + a[q][q].abs()) {
        a[p][q] = 0.0;
        a[q][p] = 0.0;
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    a[p][p] -= t * apq;
    a[q][q] += t * apq;
    a[p][q] = 0.0;
    a[q][p] = 0.0;
    let r = 3 - p - q;
    let (arp, arq) = (a[r][p], a[r][q]);
    a[r][p] = c * arp - s * arq;
    a[p][r] = a[r][p];
    a[r][q] = s * arp + c * arq;
    a[q][r] = a[r][q];
    for row in v.iter_mut() {
        let (vp, vq) = (row[p], row[q]);
        row[p] = c * vp - s * vq;
        row[q] = s * vp + c * vq;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat_vec(m: &[[f64; 3]; 3], v: DVec3) -> DVec3 {
        DVec3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }

    #[test]
    fn jacobi_recovers_eigenpairs_of_random_symmetric_matrices() {
        let mut rng = crate::sample::Rng::new(7);
        for _ in 0..200 {
            let mut m = [[0.0; 3]; 3];
            for (i, j) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)] {
                m[i][j] = rng.range(-2.0, 2.0);
                m[j][i] = m[i][j];
            }
            let (values, vectors) = symmetric_eigen3(m);
            assert!(values[0] <= values[1] && values[1] <= values[2]);
            for (lambda, v) in values.iter().zip(&vectors) {
                assert!((v.length() - 1.0).abs() < 1e-12);
                let residual = mat_vec(&m, *v) - *v * *lambda;
                assert!(residual.length() < 1e-10, "residual {residual:?}");
            }
            assert!(vectors[0].dot(vectors[1]).abs() < 1e-10);
            let trace = m[0][0] + m[1][1] + m[2][2];
            assert!((values.iter().sum::<f64>() - trace).abs() < 1e-10);
        }
    }

    #[test]
    fn closed_form_smallest_eigenpair_matches_jacobi() {
        let mut rng = crate::sample::Rng::new(8);
        for round in 0..500 {
            // Flat covariances (a plane with some thickness) and arbitrary ones.
            let thickness = if round % 2 == 0 { 1e-4 } else { 1.0 };
            let axes = [
                DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ),
                DVec3::new(
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                ),
            ];
            let normal = axes[0].cross(axes[1]).normalize();
            let u = axes[0].normalize();
            let w = normal.cross(u);
            let (lu, lw, ln) = (
                rng.range(1.0, 3.0),
                rng.range(0.5, 2.0),
                thickness * rng.range(0.0, 0.4),
            );
            let mut m = [[0.0; 3]; 3];
            for (l, v) in [(lu, u), (lw, w), (ln, normal)] {
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] += l * v[i] * v[j];
                    }
                }
            }
            let (value, vector) = smallest_eigenpair(m).expect("not isotropic");
            let (values, vectors) = symmetric_eigen3(m);
            assert!((value - values[0]).abs() < 1e-9, "{value} vs {}", values[0]);
            assert!(
                vector.dot(vectors[0]).abs() > 1.0 - 1e-9,
                "{vector} vs {}",
                vectors[0]
            );
            let residual = mat_vec(&m, vector) - vector * value;
            assert!(residual.length() < 1e-9);
        }
        assert!(smallest_eigenpair([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]]).is_none());
        let (value, vector) =
            smallest_eigenpair([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]).expect("diag");
        assert!((value - 1.0).abs() < 1e-12 && vector.y.abs() > 1.0 - 1e-12);
    }

    #[test]
    fn jacobi_handles_diagonal_and_repeated_eigenvalues() {
        let (values, vectors) =
            symmetric_eigen3([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(values, [1.0, 2.0, 3.0]);
        assert_eq!(vectors[0], DVec3::Y);
        let (values, _) = symmetric_eigen3([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(values, [1.0, 1.0, 1.0]);
    }

    #[test]
    fn plane_points_give_the_plane_normal_with_full_confidence() {
        let normal = DVec3::new(1.0, 2.0, 2.0) / 3.0;
        let u = normal.any_orthonormal_vector();
        let w = normal.cross(u);
        let mut rng = crate::sample::Rng::new(3);
        let positions: Vec<DVec3> = (0..500)
            .map(|_| {
                DVec3::new(1e6, -2e6, 5e5) + u * rng.range(-1.0, 1.0) + w * rng.range(-1.0, 1.0)
            })
            .collect();
        let estimate = estimate_normals(&positions, &NormalParams::default()).expect("valid");
        for (n, c) in estimate.normals.iter().zip(&estimate.confidence) {
            assert!(n.dot(normal) > 0.999_999, "normal {n:?}");
            assert!(*c > 0.99, "confidence {c}");
        }
    }

    #[test]
    fn neighbourhoods_start_with_the_point_and_respect_the_radius() {
        let positions: Vec<DVec3> = (0..100).map(|i| DVec3::new(i as f64, 0.0, 0.0)).collect();
        let params = NormalParams {
            k: 8,
            radius: Some(2.5),
        };
        let graph = neighbourhoods(&positions, &params).expect("valid");
        assert_eq!(graph.of(50), &[50, 49, 51, 48, 52]);
        assert_eq!(graph.reach(50), 2.5);
        let graph =
            neighbourhoods(&positions, &NormalParams { k: 3, radius: None }).expect("valid");
        assert_eq!(graph.of(0), &[0, 1, 2]);
        assert_eq!(graph.reach(0), 2.0);
    }

    #[test]
    fn morton_codes_interleave_bits_and_order_points_spatially() {
        assert_eq!(morton3(1, 0, 0), 1);
        assert_eq!(morton3(0, 1, 0), 2);
        assert_eq!(morton3(0, 0, 1), 4);
        assert_eq!(morton3(3, 0, 0), 0b1001);
        assert_eq!(morton3(0x1f_ffff, 0x1f_ffff, 0x1f_ffff), (1u64 << 63) - 1);
        let positions = [DVec3::splat(1.0), DVec3::ZERO, DVec3::new(1.0, 0.0, 0.0)];
        assert_eq!(spatial_order(&positions), vec![1, 2, 0]);
    }

    #[test]
    fn tiny_clouds_give_zero_confidence_instead_of_failing() {
        for n in 0..5 {
            let positions: Vec<DVec3> = (0..n)
                .map(|i| DVec3::new(i as f64, (i * i) as f64, 0.0))
                .collect();
            let estimate = crate::normals::estimate_oriented(
                &positions,
                &NormalParams::default(),
                &crate::normals::Orientation::Mst,
            )
            .expect("tiny clouds are fine");
            assert_eq!(estimate.normals.len(), n);
            if n < 3 {
                assert!(estimate.confidence.iter().all(|c| *c == 0.0));
            }
        }
        let same = vec![DVec3::ONE; 40];
        let estimate = estimate_normals(&same, &NormalParams::default()).expect("duplicates");
        assert!(estimate.confidence.iter().all(|c| *c == 0.0));
    }

    #[test]
    fn bad_parameters_and_coordinates_are_rejected() {
        let p = [DVec3::ZERO; 4];
        assert!(estimate_normals(&p, &NormalParams { k: 2, radius: None }).is_err());
        let params = NormalParams {
            k: 8,
            radius: Some(-1.0),
        };
        assert!(estimate_normals(&p, &params).is_err());
        let bad = [DVec3::ZERO, DVec3::new(f64::NAN, 0.0, 0.0)];
        assert!(estimate_normals(&bad, &NormalParams::default()).is_err());
    }
}
