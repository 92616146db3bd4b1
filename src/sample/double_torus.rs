//! A genus-2 "double torus" with an exact signed distance, exact normals and exactly
//! area-uniform sampling, built as the offset surface of a flat region with two holes.
//!
//! Let `D` be the planar region (in the plane `z = 0`, centred on `center`)
//!
//! ```text
//!   D = { q : dist(q, segment [(-c,0), (c,0)]) <= a }   (a stadium of half-width a)
//!       minus the open discs |q - (-c,0)| < b and |q - (c,0)| < b   (the two holes)
//!
//!          ____________________________
//!        /    ___               ___     \        y
//!       |   /     \           /     \    |       ^
//!       |  |   o   |         |   o   |   |       |
//!       |   \ ___ /           \ ___ /    |       +--> x
//!        \____________________________ /
//!            (-c,0)             (c,0)
//! ```
//!
//! and `S = { p : dist(p, D) = r }` with `0 < r < b < a` and `b < c`. The implicit function
//! `f(p) = sqrt(delta(p.x, p.y)^2 + p.z^2) - r`, with `delta` the planar distance to `D`, is the
//! exact signed distance to `S`: `D`'s reach is `b` (the holes' radius), so for `r < b` the
//! nearest point of `D` is unique within distance `r` and no shortcut exists. `S` is a `C^1,1`
//! surface of genus 2 (a thickened disc with two holes), made of eight patches, each sampled
//! exactly by area:
//!
//! - the two flat faces `D x {+-r}` (area `|D| = 4ca + pi a^2 - 2 pi b^2` each);
//! - two half-cylinders along the straight sides (area `2c pi r` each);
//! - two outer half-torus caps at the round ends (area `pi r (pi a + 2r)` each);
//! - two inner torus walls lining the holes (area `2 pi r (pi b - 2r)` each).
//!
//! This owns the shape only; seeding, streaming and noise are in `stream` and `noise`.
//!
//! # References
//! - H. Federer, "Curvature measures", Trans. AMS 93, 1959 (tube formula for sets of positive
//!   reach: area `2|D| + pi L r + 4 pi chi r^2`, which the tests use as an independent check).

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use glam::{DVec2, DVec3};

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::sample::rng::Rng;
use crate::sample::surface::{positive, tube_angle, PointSampler, Surface};

/// The genus-2 offset surface described in the module documentation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DoubleTorus {
    /// Centre of the shape; the flat faces are parallel to the xy plane.
    pub center: DVec3,
    /// `c`: the hole centres are at `center +- (c, 0, 0)`.
    pub half_spacing: f64,
    /// `a`: half-width of the stadium around the segment between the hole centres.
    pub outer_radius: f64,
    /// `b`: radius of the holes cut out of the stadium.
    pub hole_radius: f64,
    /// `r`: offset distance (half the thickness).
    pub thickness_radius: f64,
}

/// The eight patches of the surface, in the order of `DoubleTorus::patch_areas`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Patch {
    Flat { top: bool },
    Side { north: bool },
    Cap { east: bool },
    Hole { east: bool },
}

const PATCHES: [Patch; 8] = [
    Patch::Flat { top: true },
    Patch::Flat { top: false },
    Patch::Side { north: true },
    Patch::Side { north: false },
    Patch::Cap { east: true },
    Patch::Cap { east: false },
    Patch::Hole { east: true },
    Patch::Hole { east: false },
];

impl DoubleTorus {
    /// The standard shape: `c = 0.8, a = 0.8, b = 0.5, r = 0.2` around the origin (about
    /// 3.6 x 2.0 x 0.4, holes open with radius 0.3).
    pub fn standard() -> DoubleTorus {
        DoubleTorus {
            center: DVec3::ZERO,
            half_spacing: 0.8,
            outer_radius: 0.8,
            hole_radius: 0.5,
            thickness_radius: 0.2,
        }
    }

    /// A shape with the given parameters (see the module documentation).
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless all are finite and `0 < r < b < a`, `b < c`.
    pub fn new(
        center: DVec3,
        half_spacing: f64,
        outer_radius: f64,
        hole_radius: f64,
        thickness_radius: f64,
    ) -> Result<DoubleTorus> {
        let c = positive("double torus half spacing", half_spacing)?;
        let a = positive("double torus outer radius", outer_radius)?;
        let b = positive("double torus hole radius", hole_radius)?;
        let r = positive("double torus thickness radius", thickness_radius)?;
        if !center.is_finite() {
            return Err(Error::InvalidArgument(format!(
                "double torus centre must be finite, got {center}"
            )));
        }
        if !(r < b && b < a && b < c) {
            return Err(Error::InvalidArgument(format!(
                "double torus needs r < b < a and b < c, got r={r} b={b} a={a} c={c}"
            )));
        }
        Ok(DoubleTorus {
            center,
            half_spacing: c,
            outer_radius: a,
            hole_radius: b,
            thickness_radius: r,
        })
    }

    /// The same shape scaled by `s` about its centre.
    ///
    /// # Errors
    /// As `new`.
    pub fn scaled(&self, s: f64) -> Result<DoubleTorus> {
        DoubleTorus::new(
            self.center,
            self.half_spacing * s,
            self.outer_radius * s,
            self.hole_radius * s,
            self.thickness_radius * s,
        )
    }

    /// Area of the planar region `D`.
    pub fn region_area(&self) -> f64 {
        let (c, a, b) = (self.half_spacing, self.outer_radius, self.hole_radius);
        4.0 * c * a + PI * a * a - 2.0 * PI * b * b
    }

    fn hole_center(&self, east: bool) -> DVec2 {
        DVec2::new(
            if east {
                self.half_spacing
            } else {
                -self.half_spacing
            },
            0.0,
        )
    }

    /// Areas of the patches, in the order of `PATCHES`.
    fn patch_areas(&self) -> [f64; 8] {
        let (c, a, b, r) = (
            self.half_spacing,
            self.outer_radius,
            self.hole_radius,
            self.thickness_radius,
        );
        let flat = self.region_area();
        let side = 2.0 * c * PI * r;
        let cap = PI * r * (PI * a + 2.0 * r);
        let hole = TAU * r * (PI * b - 2.0 * r);
        [flat, flat, side, side, cap, cap, hole, hole]
    }

    /// The nearest point of `D` to the planar point `q` (local coordinates) and the distance.
    fn nearest_in_region(&self, q: DVec2) -> (DVec2, f64) {
        let (c, a, b) = (self.half_spacing, self.outer_radius, self.hole_radius);
        let on_segment = DVec2::new(q.x.clamp(-c, c), 0.0);
        let from_segment = q - on_segment;
        let segment_distance = from_segment.length();
        if segment_distance > a {
            let nearest = on_segment + from_segment * (a / segment_distance);
            return (nearest, segment_distance - a);
        }
        for east in [true, false] {
            let centre = self.hole_center(east);
            let from_centre = q - centre;
            let centre_distance = from_centre.length();
            if centre_distance < b {
                let direction = from_centre.try_normalize().unwrap_or(DVec2::X);
                return (centre + direction * b, b - centre_distance);
            }
        }
        (q, 0.0)
    }

    /// True when the planar point `q` (local coordinates) lies in `D`.
    fn region_contains(&self, q: DVec2) -> bool {
        self.nearest_in_region(q).1 == 0.0
    }

    /// One sample (local position, normal) on `patch`.
    fn sample_patch(&self, patch: Patch, rng: &mut Rng) -> (DVec3, DVec3) {
        let (c, a, b, r) = (
            self.half_spacing,
            self.outer_radius,
            self.hole_radius,
            self.thickness_radius,
        );
        match patch {
            Patch::Flat { top } => loop {
                let q = DVec2::new(rng.range(-c - a, c + a), rng.range(-a, a));
                if self.region_contains(q) {
                    let z = if top { r } else { -r };
                    return (q.extend(z), DVec3::new(0.0, 0.0, z.signum()));
                }
            },
            Patch::Side { north } => {
                let m = if north { DVec2::Y } else { DVec2::NEG_Y };
                let base = DVec2::new(rng.range(-c, c), 0.0) + m * a;
                let phi = rng.range(-FRAC_PI_2, FRAC_PI_2);
                tube_point(base, m, phi, r)
            }
            Patch::Cap { east } => {
                let theta = rng.range(-FRAC_PI_2, FRAC_PI_2);
                let (s, co) = theta.sin_cos();
                let m = if east {
                    DVec2::new(co, s)
                } else {
                    DVec2::new(-co, s)
                };
                let phi = tube_angle(rng, a, r, false);
                tube_point(self.hole_center(east) + m * a, m, phi, r)
            }
            Patch::Hole { east } => {
                let theta = rng.range(0.0, TAU);
                let (s, co) = theta.sin_cos();
                let outward_from_centre = DVec2::new(co, s);
                let phi = tube_angle(rng, b, -r, false);
                let base = self.hole_center(east) + outward_from_centre * b;
                tube_point(base, -outward_from_centre, phi, r)
            }
        }
    }
}

/// The point at tube angle `phi` on the half-tube of radius `r` around the boundary point
/// `base` whose outward (away from `D`) planar normal is `m`; returns (position, normal).
fn tube_point(base: DVec2, m: DVec2, phi: f64, r: f64) -> (DVec3, DVec3) {
    let (s, co) = phi.sin_cos();
    let normal = (m * co).extend(s);
    (base.extend(0.0) + normal * r, normal)
}

impl PointSampler for DoubleTorus {
    /// Picks a patch with probability proportional to its exact area, then an area-uniform
    /// point on it (rejection in the bounding rectangle for the flat faces, rejection on the
    /// tube angle for the curved ones).
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        let areas = self.patch_areas();
        let total: f64 = areas.iter().sum();
        for _ in 0..n {
            let mut pick = rng.uniform() * total;
            let mut chosen = PATCHES[7];
            for (patch, area) in PATCHES.iter().zip(areas) {
                if pick < area {
                    chosen = *patch;
                    break;
                }
                pick -= area;
            }
            let (local, normal) = self.sample_patch(chosen, rng);
            out.positions.push(self.center + local);
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        let reach_x = self.half_spacing + self.outer_radius + self.thickness_radius;
        let reach_y = self.outer_radius + self.thickness_radius;
        let half = DVec3::new(reach_x, reach_y, self.thickness_radius);
        Aabb {
            min: self.center - half,
            max: self.center + half,
        }
    }
}

impl Surface for DoubleTorus {
    fn signed_distance(&self, p: DVec3) -> f64 {
        let d = p - self.center;
        let (_, planar) = self.nearest_in_region(d.truncate());
        (planar * planar + d.z * d.z).sqrt() - self.thickness_radius
    }

    fn normal(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let (nearest, _) = self.nearest_in_region(d.truncate());
        let away = d - nearest.extend(0.0);
        away.try_normalize().unwrap_or(DVec3::Z)
    }

    fn genus(&self) -> u32 {
        2
    }

    fn area(&self) -> f64 {
        self.patch_areas().iter().sum()
    }

    /// `2 r |D| + (pi / 2) L r^2 - (4 / 3) pi r^3` (slab, half-cylinders along the boundary,
    /// and the Euler-characteristic term with `chi(D) = -1`).
    fn volume(&self) -> f64 {
        let (c, a, b, r) = (
            self.half_spacing,
            self.outer_radius,
            self.hole_radius,
            self.thickness_radius,
        );
        let perimeter = 4.0 * c + TAU * a + 2.0 * TAU * b;
        2.0 * r * self.region_area() + FRAC_PI_2 * perimeter * r * r - 4.0 / 3.0 * PI * r.powi(3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_at_known_points() {
        let shape = DoubleTorus::standard();
        // Above the bridge between the holes: straight up to the flat face.
        assert!((shape.signed_distance(DVec3::new(0.0, 0.0, 1.0)) - 0.8).abs() < 1e-15);
        // The centre of a hole: planar distance b to D, then minus r.
        assert!((shape.signed_distance(DVec3::new(0.8, 0.0, 0.0)) - 0.3).abs() < 1e-15);
        // Inside the slab.
        assert!((shape.signed_distance(DVec3::new(0.0, 0.0, 0.0)) + 0.2).abs() < 1e-15);
        // Beyond the east end on the x axis: 0.8 + 0.8 + 0.2 is the surface.
        assert!((shape.signed_distance(DVec3::new(2.0, 0.0, 0.0)) - 0.2).abs() < 1e-15);
        assert_eq!(shape.normal(DVec3::new(2.0, 0.0, 0.0)), DVec3::X);
        assert_eq!(shape.normal(DVec3::new(0.8, 0.0, 0.0)), DVec3::NEG_X);
    }

    #[test]
    fn holes_must_stay_open() {
        assert!(DoubleTorus::new(DVec3::ZERO, 0.8, 0.8, 0.5, 0.5).is_err());
        assert!(DoubleTorus::new(DVec3::ZERO, 0.4, 0.8, 0.5, 0.2).is_err());
        assert!(DoubleTorus::new(DVec3::ZERO, 0.8, 0.5, 0.5, 0.2).is_err());
        assert!(DoubleTorus::standard().scaled(2.0).is_ok());
    }
}
