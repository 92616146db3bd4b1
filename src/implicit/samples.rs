//! Oriented samples in a k-d tree (kiddo), their typical spacing, and the grid placed
//! around them. Shared by the Hoppe and partition-of-unity fields.
//!
//! This module owns the neighbour queries and the sampling-density estimate; it evaluates
//! no field.

use std::num::NonZero;

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::grid::VoxelGeometry;

/// Grid cells along the longest side of the cloud's box when none is given (both methods;
/// `octosurf reconstruct --resolution`).
pub const DEFAULT_RESOLUTION: usize = 128;

/// Oriented points (unit normals) indexed for nearest-neighbour queries.
pub struct OrientedSamples {
    positions: Vec<DVec3>,
    normals: Vec<DVec3>,
    tree: ImmutableKdTree<f64, 3>,
    bounds: Aabb,
}

impl OrientedSamples {
    /// Indexes the points of `chunk`, which must have normals; normals are normalised.
    ///
    /// # Errors
    /// `Error::InvalidArgument` when there are no points, no normals, or a position or
    /// normal is not finite or a normal is zero (naming the point).
    pub fn new(chunk: &PointChunk) -> Result<OrientedSamples> {
        if chunk.is_empty() {
            return Err(Error::InvalidArgument(
                "no points to reconstruct from".into(),
            ));
        }
        if chunk.normals.len() != chunk.len() {
            return Err(Error::InvalidArgument(
                "the points have no normals; an oriented cloud is needed".into(),
            ));
        }
        let mut normals = Vec::with_capacity(chunk.len());
        for (i, (p, n)) in chunk.positions.iter().zip(&chunk.normals).enumerate() {
            let unit = n.normalize_or_zero();
            if !p.is_finite() || unit == DVec3::ZERO || !unit.is_finite() {
                return Err(Error::InvalidArgument(format!(
                    "point {i}: position {p} or normal {n} is not usable"
                )));
            }
            normals.push(unit);
        }
        let coords: Vec<[f64; 3]> = chunk.positions.iter().map(|p| p.to_array()).collect();
        Ok(OrientedSamples {
            tree: ImmutableKdTree::new_from_slice(&coords),
            positions: chunk.positions.clone(),
            normals,
            bounds: Aabb::from_points(&chunk.positions),
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Always false: construction rejects empty clouds.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The box of the sample positions.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// Position and unit normal of sample `i`.
    pub fn sample(&self, i: usize) -> (DVec3, DVec3) {
        (self.positions[i], self.normals[i])
    }

    /// The nearest sample to `q` and its distance.
    pub fn nearest(&self, q: DVec3) -> (usize, f64) {
        let n = self.tree.nearest_one::<SquaredEuclidean>(&q.to_array());
        (n.item as usize, n.distance.sqrt())
    }

    /// The `k` nearest samples to `q` (index, distance), nearest first.
    pub fn k_nearest(&self, q: DVec3, k: usize) -> Vec<(usize, f64)> {
        let k = NonZero::new(k.max(1)).expect("k is at least 1");
        self.tree
            .nearest_n::<SquaredEuclidean>(&q.to_array(), k)
            .into_iter()
            .map(|n| (n.item as usize, n.distance.sqrt()))
            .collect()
    }

    /// The median distance from a sample to its nearest other sample, over at most about a
    /// thousand evenly spread samples (deterministic); 0 for a single sample.
    pub fn typical_spacing(&self) -> f64 {
        let step = self.len().div_ceil(1000).max(1);
        let mut gaps: Vec<f64> = (0..self.len())
            .step_by(step)
            .filter_map(|i| {
                self.k_nearest(self.positions[i], 2)
                    .into_iter()
                    .find(|&(j, _)| j != i)
                    .map(|(_, d)| d)
            })
            .collect();
        if gaps.is_empty() {
            return 0.0;
        }
        gaps.sort_by(f64::total_cmp);
        gaps[gaps.len() / 2]
    }
}

/// A grid around `bounds` with `resolution` cells along its longest side and `margin` more
/// cells beyond each face: the dims and the geometry (cubic voxels).
///
/// # Errors
/// `Error::InvalidArgument` for an empty box or a resolution of 0.
pub fn fit_grid(
    bounds: Aabb,
    resolution: usize,
    margin: usize,
) -> Result<([usize; 3], VoxelGeometry)> {
    if resolution == 0 || bounds.is_empty() || !bounds.min.is_finite() || !bounds.max.is_finite() {
        return Err(Error::InvalidArgument(format!(
            "cannot place a grid of resolution {resolution} around {bounds:?}"
        )));
    }
    let size = bounds.size();
    let longest = size.max_element();
    let cell = if longest > 0.0 {
        longest / resolution as f64
    } else {
        1.0
    };
    let cells = (size / cell - 1e-9).ceil().max(DVec3::ZERO).as_uvec3();
    let dims = [cells.x, cells.y, cells.z].map(|c| c as usize + 1 + 2 * margin);
    let origin = bounds.center() - DVec3::from_array(dims.map(|d| (d - 1) as f64)) * cell * 0.5;
    Ok((dims, VoxelGeometry::aligned(origin, DVec3::splat(cell))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_holds_the_box_with_margin() {
        let bounds = Aabb {
            min: DVec3::new(-1.0, 0.0, 0.0),
            max: DVec3::new(1.0, 0.5, 0.1),
        };
        let (dims, g) = fit_grid(bounds, 20, 2).expect("valid");
        assert_eq!(g.spacing, DVec3::splat(0.1));
        assert_eq!(dims[0], 25);
        let top = g.to_world(DVec3::from_array(dims.map(|d| (d - 1) as f64)));
        assert!(g.origin.cmple(bounds.min - 0.19).all() && top.cmpge(bounds.max + 0.19).all());
    }

    #[test]
    fn spacing_of_a_regular_line_is_its_step() {
        let chunk = PointChunk {
            positions: (0..50)
                .map(|i| DVec3::new(i as f64 * 0.25, 0.0, 0.0))
                .collect(),
            normals: vec![DVec3::Y; 50],
            ..PointChunk::default()
        };
        let s = OrientedSamples::new(&chunk).expect("valid");
        assert!((s.typical_spacing() - 0.25).abs() < 1e-12);
        assert_eq!(s.nearest(DVec3::new(1.1, 3.0, 0.0)).0, 4);
    }

    #[test]
    fn clouds_without_normals_are_rejected() {
        let chunk = PointChunk {
            positions: vec![DVec3::ZERO],
            ..PointChunk::default()
        };
        assert!(OrientedSamples::new(&chunk).is_err());
        assert!(OrientedSamples::new(&PointChunk::default()).is_err());
    }
}
