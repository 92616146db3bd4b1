//! A partition of unity of tangent planes: `f(x) = Σ wᵢ(x) (x − pᵢ)·nᵢ / Σ wᵢ(x)` over the
//! `k` samples nearest to `x`, with Wendland's compactly supported weight
//! `w(r) = (1 − r/R)⁴ (4r/R + 1)` for `r < R`. Where no sample lies within `R` the field is
//! unknown (`NaN`).
//!
//! This module owns the field; contouring is `grid::cubes`.
//!
//! # References
//! - H. Wendland, "Piecewise polynomial, positive definite and compactly supported radial
//!   functions of minimal degree", Adv. Comput. Math. 4, 1995.
//! - Y. Ohtake, A. Belyaev, M. Alexa, G. Turk, H.-P. Seidel, "Multi-level partition of unity
//!   implicits", SIGGRAPH 2003 (the blending of local fits).

use glam::DVec3;

use super::samples::{fit_grid, OrientedSamples};
use crate::core::PolyMesh;
use crate::error::{Error, Result};
use crate::grid::{marching_cubes, Inside, IsoParams, Volume};

/// Options of the partition-of-unity reconstruction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PuParams {
    /// Grid cells along the longest side of the cloud's box.
    pub resolution: usize,
    /// Number of nearest samples blended at each grid point.
    pub k: usize,
    /// Support radius R; `None`: four times the typical sample spacing plus two cells.
    pub support: Option<f64>,
    /// Extra cells beyond the cloud's box on every side.
    pub margin: usize,
}

impl Default for PuParams {
    fn default() -> Self {
        PuParams {
            resolution: super::samples::DEFAULT_RESOLUTION,
            k: 12,
            support: None,
            margin: 3,
        }
    }
}

/// Wendland's C² weight with support `radius`: 1 at 0, falling to 0 at `radius`.
pub fn wendland(r: f64, radius: f64) -> f64 {
    let t = r / radius;
    if t >= 1.0 {
        0.0
    } else {
        (1.0 - t).powi(4) * (4.0 * t + 1.0)
    }
}

/// The blended signed-distance grid (unknown samples are `NaN`).
///
/// # Errors
/// `Error::InvalidArgument` for a resolution or `k` of 0 or a non-positive support radius.
pub fn pu_field(samples: &OrientedSamples, params: &PuParams) -> Result<Volume> {
    if params.k == 0 {
        return Err(Error::InvalidArgument("k must be at least 1".into()));
    }
    let (dims, geometry) = fit_grid(samples.bounds(), params.resolution, params.margin)?;
    let cell = geometry.spacing.x;
    let radius = params
        .support
        .unwrap_or_else(|| 4.0 * samples.typical_spacing() + 2.0 * cell);
    if !(radius > 0.0 && radius.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "support radius {radius} must be positive"
        )));
    }
    Volume::from_fn(dims, geometry, |x| blend(samples, x, params.k, radius))
}

fn blend(samples: &OrientedSamples, x: DVec3, k: usize, radius: f64) -> f32 {
    let (mut weighted, mut total) = (0.0, 0.0);
    for (i, r) in samples.k_nearest(x, k) {
        let w = wendland(r, radius);
        if w > 0.0 {
            let (p, n) = samples.sample(i);
            weighted += w * (x - p).dot(n);
            total += w;
        }
    }
    if total > 0.0 {
        (weighted / total) as f32
    } else {
        f32::NAN
    }
}

/// The zero set of the blended field, oriented outward.
///
/// # Errors
/// As [`pu_field`].
pub fn pu_surface(samples: &OrientedSamples, params: &PuParams) -> Result<PolyMesh> {
    let field = pu_field(samples, params)?;
    Ok(marching_cubes(&field, &IsoParams::new(0.0, Inside::Below)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wendland_weight_is_compact_and_decreasing() {
        assert_eq!(wendland(0.0, 2.0), 1.0);
        assert_eq!(wendland(2.0, 2.0), 0.0);
        assert_eq!(wendland(3.0, 2.0), 0.0);
        let samples: Vec<f64> = (0..20).map(|i| wendland(i as f64 * 0.1, 2.0)).collect();
        assert!(samples.windows(2).all(|w| w[0] > w[1]));
    }
}
