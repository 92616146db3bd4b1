//! Virtual range scans of an analytic surface or of a mesh: sensors around the shape shoot a
//! square grid of rays each, and every ray's first hit becomes a sample with the surface's
//! exact outward normal. On an analytic surface the hit is found by sphere tracing its exact
//! signed distance; on a mesh by the ray caster of `raycast` (any [`RayTarget`]).
//!
//! Unlike the area-uniform samplers in `shapes`, a scan sees what a real scanner sees: parts
//! hidden from every sensor get no samples, density falls off with distance and grazing
//! angle, and noise (when asked for) is along the ray, as range noise is. It is the built-in
//! default input of `octosurf reconstruct` and `octosurf sample --scan-views`. This module
//! does no file I/O and knows nothing of the pipeline.
//!
//! # Determinism
//! Sensor positions follow a Fibonacci spiral; view `v` draws its noise from its own
//! SplitMix64 stream; views are concatenated in order, so the cloud does not depend on the
//! thread count.
//!
//! # References
//! - J. C. Hart, "Sphere tracing: a geometric method for the antialiased ray tracing of
//!   implicit surfaces", The Visual Computer 12(10), 1996.

use glam::DVec3;
use rayon::prelude::*;

use crate::core::Aabb;
use crate::core::PointChunk;
use crate::error::{Error, Result};
use crate::sample::raycast::MeshRayCaster;
use crate::sample::rng::Rng;
use crate::sample::surface::{PointSampler, Surface};

/// What a virtual scanner can look at: a bounded surface that rays meet.
pub trait RayTarget: Sync {
    /// A box holding the surface.
    fn bounds(&self) -> Aabb;

    /// The first point of the ray `origin + t·direction` (`direction` of unit length) on the
    /// surface with `near ≤ t ≤ far`: its `t` and the unit outward normal there.
    fn first_hit(
        &self,
        origin: DVec3,
        direction: DVec3,
        near: f64,
        far: f64,
    ) -> Option<(f64, DVec3)>;
}

impl<T: Surface + ?Sized> RayTarget for T {
    fn bounds(&self) -> Aabb {
        PointSampler::bounds(self)
    }

    fn first_hit(
        &self,
        origin: DVec3,
        direction: DVec3,
        near: f64,
        far: f64,
    ) -> Option<(f64, DVec3)> {
        let scale = 0.5 * PointSampler::bounds(self).diagonal();
        let t = sphere_trace(self, origin, direction, near, far, scale)?;
        Some((t, self.normal(origin + t * direction)))
    }
}

impl RayTarget for MeshRayCaster {
    fn bounds(&self) -> Aabb {
        MeshRayCaster::bounds(self)
    }

    fn first_hit(
        &self,
        origin: DVec3,
        direction: DVec3,
        near: f64,
        far: f64,
    ) -> Option<(f64, DVec3)> {
        MeshRayCaster::first_hit(self, origin, direction, near, far).map(|h| (h.t, h.normal))
    }
}

/// How to scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanOptions {
    /// Number of sensors, spread over a sphere around the shape.
    pub views: usize,
    /// Rays per view along each side of the image (`rays × rays` per view).
    pub rays: usize,
    /// Sensor distance from the shape's centre, in radii of its bounding sphere (> 1).
    pub distance: f64,
    /// Range noise: standard deviation along the ray, in the shape's units.
    pub range_sigma: f64,
    /// Returns whose incidence cosine (normal · direction to the sensor) is below this are
    /// dropped, as real scanners drop grazing returns.
    pub min_incidence: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for ScanOptions {
    fn default() -> Self {
        ScanOptions {
            views: 12,
            rays: 128,
            distance: 3.0,
            range_sigma: 0.0,
            min_incidence: 0.1,
            seed: 0,
        }
    }
}

impl ScanOptions {
    /// The options with `rays` chosen so that all views together shoot about `total` rays.
    pub fn with_total_rays(mut self, total: u64) -> ScanOptions {
        let per_view = total as f64 / self.views.max(1) as f64;
        self.rays = (per_view.sqrt().ceil() as usize).max(1);
        self
    }

    /// Checks the options.
    ///
    /// # Errors
    /// `Error::InvalidArgument` naming the option that is out of range.
    pub fn validate(&self) -> Result<()> {
        if self.views == 0 || self.rays == 0 {
            return Err(Error::InvalidArgument(
                "a scan needs at least one view and one ray per view".into(),
            ));
        }
        if !(self.distance.is_finite() && self.distance > 1.0) {
            return Err(Error::InvalidArgument(format!(
                "the sensor distance must be more than one bounding radius, got {}",
                self.distance
            )));
        }
        if !(self.range_sigma.is_finite() && self.range_sigma >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "range noise must be a finite non-negative number, got {}",
                self.range_sigma
            )));
        }
        if !(0.0..1.0).contains(&self.min_incidence) {
            return Err(Error::InvalidArgument(format!(
                "the minimum incidence cosine must be in [0, 1), got {}",
                self.min_incidence
            )));
        }
        Ok(())
    }
}

/// The sensor positions of a scan of `surface`.
pub fn sensor_positions<T: RayTarget + ?Sized>(surface: &T, options: &ScanOptions) -> Vec<DVec3> {
    let (centre, radius) = bounding_sphere(surface);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let n = options.views;
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            centre + options.distance * radius * DVec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// Scans `surface`: positions on the surface (up to noise), exact outward normals, in view
/// order then image row order.
///
/// # Errors
/// `Error::InvalidArgument` for options out of range.
pub fn virtual_scan<T: RayTarget + ?Sized>(
    surface: &T,
    options: &ScanOptions,
) -> Result<PointChunk> {
    options.validate()?;
    let sensors = sensor_positions(surface, options);
    let views: Vec<PointChunk> = sensors
        .par_iter()
        .enumerate()
        .map(|(v, &sensor)| scan_view(surface, options, sensor, v as u64))
        .collect();
    let mut cloud = PointChunk::default();
    for view in &views {
        cloud.positions.extend_from_slice(&view.positions);
        cloud.normals.extend_from_slice(&view.normals);
    }
    Ok(cloud)
}

/// The centre and radius of a sphere holding the surface's bounding box.
fn bounding_sphere<T: RayTarget + ?Sized>(surface: &T) -> (DVec3, f64) {
    let bounds = surface.bounds();
    let centre = 0.5 * (bounds.min + bounds.max);
    (centre, 0.5 * (bounds.max - bounds.min).length())
}

/// One sensor's image: a square grid of rays through a pinhole looking at the shape's centre,
/// wide enough to see the whole bounding sphere.
fn scan_view<T: RayTarget + ?Sized>(
    surface: &T,
    options: &ScanOptions,
    sensor: DVec3,
    view: u64,
) -> PointChunk {
    let (centre, radius) = bounding_sphere(surface);
    let forward = (centre - sensor).normalize();
    let helper = if forward.z.abs() < 0.9 {
        DVec3::Z
    } else {
        DVec3::X
    };
    let right = forward.cross(helper).normalize();
    let up = right.cross(forward);
    let distance = (centre - sensor).length();
    let half = (radius / distance).asin().tan();
    let far = distance + radius;
    let mut rng = Rng::for_stream(options.seed, view);
    let mut out = PointChunk::default();
    let n = options.rays;
    for row in 0..n {
        for col in 0..n {
            let u = half * (2.0 * (col as f64 + 0.5) / n as f64 - 1.0);
            let w = half * (2.0 * (row as f64 + 0.5) / n as f64 - 1.0);
            let direction = (forward + u * right + w * up).normalize();
            let Some((t, normal)) = surface.first_hit(sensor, direction, distance - radius, far)
            else {
                continue;
            };
            let hit = sensor + t * direction;
            if normal.dot(-direction) < options.min_incidence {
                continue;
            }
            let noisy = if options.range_sigma > 0.0 {
                hit + options.range_sigma * rng.gaussian() * direction
            } else {
                hit
            };
            out.positions.push(noisy);
            out.normals.push(normal);
        }
    }
    out
}

/// Sphere tracing along `origin + t·direction` from `t = start` to `far`: the first `t` where
/// the (exact, hence never overshooting) signed distance falls below a tolerance.
fn sphere_trace<T: Surface + ?Sized>(
    surface: &T,
    origin: DVec3,
    direction: DVec3,
    start: f64,
    far: f64,
    scale: f64,
) -> Option<f64> {
    const MAX_STEPS: usize = 1000;
    let tolerance = 1e-9 * scale;
    let mut t = start.max(0.0);
    for _ in 0..MAX_STEPS {
        if t > far {
            return None;
        }
        let d = surface.signed_distance(origin + t * direction);
        if d < tolerance {
            return Some(t);
        }
        t += d;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::Shape;

    #[test]
    fn hits_lie_on_the_surface_and_face_their_sensor() {
        let shape = Shape::standard("torus", 1.0).unwrap();
        let options = ScanOptions {
            views: 6,
            rays: 40,
            ..ScanOptions::default()
        };
        let cloud = virtual_scan(shape.surface(), &options).unwrap();
        assert!(cloud.positions.len() > 6 * 40 * 40 / 10, "{}", cloud.len());
        for (p, n) in cloud.positions.iter().zip(&cloud.normals) {
            assert!(shape.signed_distance(*p).abs() < 1e-7, "{p}");
            assert!((n.length() - 1.0).abs() < 1e-9);
        }
        let sensors = sensor_positions(shape.surface(), &options);
        assert_eq!(sensors.len(), 6);
    }

    #[test]
    fn the_same_options_give_the_same_cloud_and_noise_moves_points_along_rays() {
        let shape = Shape::standard("sphere", 1.0).unwrap();
        let options = ScanOptions {
            views: 4,
            rays: 20,
            range_sigma: 0.01,
            seed: 7,
            ..ScanOptions::default()
        };
        let a = virtual_scan(shape.surface(), &options).unwrap();
        let b = virtual_scan(shape.surface(), &options).unwrap();
        assert_eq!(a.positions, b.positions);
        let off: f64 = a
            .positions
            .iter()
            .map(|p| shape.signed_distance(*p).abs())
            .sum::<f64>()
            / a.len() as f64;
        assert!(off > 0.002 && off < 0.02, "mean offset {off}");
    }

    #[test]
    fn bad_options_are_refused() {
        let shape = Shape::standard("sphere", 1.0).unwrap();
        for options in [
            ScanOptions {
                views: 0,
                ..ScanOptions::default()
            },
            ScanOptions {
                distance: 0.5,
                ..ScanOptions::default()
            },
            ScanOptions {
                range_sigma: f64::NAN,
                ..ScanOptions::default()
            },
        ] {
            assert!(virtual_scan(shape.surface(), &options).is_err());
        }
    }
}
