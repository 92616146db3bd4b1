//! Normal estimation by local plane fitting: the k nearest neighbours of each point (the
//! uniform grid of `grid.rs`, and the kiddo kd-tree of `kdtree.rs` for what it cannot settle
//! and as the reference), and the plane fit of each neighbourhood (`fit.rs`: the covariance
//! of their positions and its eigenvector of smallest eigenvalue). Each normal comes with a
//! confidence from the eigenvalues that a solver can use as a weight.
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

use glam::DVec3;
use rayon::prelude::*;

use super::fit::plane_fit;
use super::kdtree::{check_positions, morton3, tree_neighbours, PointTree};
use crate::error::{Error, Result};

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

#[cfg(test)]
mod tests {
    use super::*;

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
