//! What every test surface offers, the `PointSampler` and `Surface` traits, and the checks
//! and draws the shapes share (`positive`, `tube_angle`). It sits below the shapes
//! (`shapes`, `double_torus`, `terrain`, ...), which implement the traits, so that no two of
//! them import each other.

use std::f64::consts::{FRAC_PI_2, PI};

use glam::DVec3;

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::sample::rng::Rng;

/// Anything that can draw points with normals from a surface.
pub trait PointSampler: Sync {
    /// Appends `n` points with unit outward normals to `out.positions` and `out.normals`.
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk);

    /// A box holding the whole surface.
    fn bounds(&self) -> Aabb;
}

/// An analytic closed surface: a sampler that also knows its distance field and topology.
pub trait Surface: PointSampler {
    /// Signed distance from `p` to the surface, negative inside. Exact for every shape here.
    fn signed_distance(&self, p: DVec3) -> f64;

    /// The unit outward normal of the surface point nearest to `p` (the gradient of the signed
    /// distance). Where the nearest point is not unique (e.g. a sphere's centre) a fixed
    /// choice among them is returned.
    fn normal(&self, p: DVec3) -> DVec3;

    /// The surface point nearest to `p`: `p - signed_distance(p) * normal(p)` (exact, since
    /// the distances are exact and the normal is their gradient).
    fn closest_point(&self, p: DVec3) -> DVec3 {
        p - self.signed_distance(p) * self.normal(p)
    }

    /// Genus of the (connected, closed) surface.
    fn genus(&self) -> u32;

    /// Exact surface area.
    fn area(&self) -> f64;

    /// Exact enclosed volume.
    fn volume(&self) -> f64;
}

/// Checks that a shape parameter is a finite, strictly positive number.
pub(crate) fn positive(name: &str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidArgument(format!(
            "{name} must be a finite positive number, got {value}"
        )))
    }
}

/// Draws an angle in `[-pi/2, pi/2]` with density proportional to `base + amplitude cos(phi)`
/// (`base > |amplitude|`), by rejection. Used for tube angles of torus-like patches.
pub(crate) fn tube_angle(rng: &mut Rng, base: f64, amplitude: f64, full_turn: bool) -> f64 {
    let bound = base + amplitude.abs();
    loop {
        let phi = if full_turn {
            rng.range(-PI, PI)
        } else {
            rng.range(-FRAC_PI_2, FRAC_PI_2)
        };
        if rng.uniform() * bound < base + amplitude * phi.cos() {
            return phi;
        }
    }
}
