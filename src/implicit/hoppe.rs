//! Hoppe et al.'s signed distance from oriented points: `f(x) = (x − q)·n` for the sample
//! `q` nearest to `x` and its normal `n`, undefined where the samples say nothing about `x`.
//!
//! As in the paper, `x` is unknown when the projection `z = x − f(x) n` of `x` onto the
//! tangent plane is farther than `ρ` from every sample (`ρ` covers sampling density and
//! noise). The samples' own normals serve as the tangent planes (the paper estimates them
//! from neighbourhoods and orients them; octosurf's inputs are already oriented).
//! This module owns the field; contouring is `grid::cubes`.
//!
//! # References
//! - H. Hoppe, T. DeRose, T. Duchamp, J. McDonald, W. Stuetzle, "Surface reconstruction from
//!   unorganized points", SIGGRAPH 1992.

use glam::DVec3;

use super::samples::{fit_grid, OrientedSamples};
use crate::core::PolyMesh;
use crate::error::Result;
use crate::grid::{marching_cubes, Inside, IsoParams, Volume};

/// Options of the Hoppe reconstruction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoppeParams {
    /// Grid cells along the longest side of the cloud's box.
    pub resolution: usize,
    /// Unknown-region distance ρ; `None`: twice the typical sample spacing plus one cell.
    pub rho: Option<f64>,
    /// Extra cells beyond the cloud's box on every side.
    pub margin: usize,
}

impl Default for HoppeParams {
    fn default() -> Self {
        HoppeParams {
            resolution: super::samples::DEFAULT_RESOLUTION,
            rho: None,
            margin: 3,
        }
    }
}

/// The signed-distance grid (unknown samples are `NaN`).
///
/// # Errors
/// `Error::InvalidArgument` for a resolution of 0 or a non-positive ρ.
pub fn hoppe_field(samples: &OrientedSamples, params: &HoppeParams) -> Result<Volume> {
    let (dims, geometry) = fit_grid(samples.bounds(), params.resolution, params.margin)?;
    let cell = geometry.spacing.x;
    let rho = params
        .rho
        .unwrap_or_else(|| 2.0 * samples.typical_spacing() + cell);
    if !(rho > 0.0 && rho.is_finite()) {
        return Err(crate::Error::InvalidArgument(format!(
            "rho {rho} must be positive"
        )));
    }
    Volume::from_fn(dims, geometry, |x| signed_distance(samples, x, rho))
}

fn signed_distance(samples: &OrientedSamples, x: DVec3, rho: f64) -> f32 {
    let (nearest, _) = samples.nearest(x);
    let (q, n) = samples.sample(nearest);
    let f = (x - q).dot(n);
    let projected = x - f * n;
    if samples.nearest(projected).1 > rho {
        f32::NAN
    } else {
        f as f32
    }
}

/// The zero set of the Hoppe field, oriented outward (normals along the samples' normals).
///
/// # Errors
/// As [`hoppe_field`].
pub fn hoppe_surface(samples: &OrientedSamples, params: &HoppeParams) -> Result<PolyMesh> {
    let field = hoppe_field(samples, params)?;
    Ok(marching_cubes(&field, &IsoParams::new(0.0, Inside::Below)))
}
