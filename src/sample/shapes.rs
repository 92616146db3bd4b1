//! Analytic surfaces with exact signed distances, exact outward normals and area-uniform
//! sampling: sphere, torus, axis-aligned box, and (in `double_torus`) a genus-2 surface.
//!
//! These are the ground truth later stages are measured against, so every formula here is
//! exact (up to floating-point rounding) and every sampler draws from the uniform distribution
//! on the surface's area, not an approximation. The streaming, seeding and noise live in
//! `stream` and `noise`; mesh surfaces in `mesh`; the traits they implement in `surface`.

use std::f64::consts::{PI, TAU};

use glam::DVec3;

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::sample::double_torus::DoubleTorus;
use crate::sample::rng::Rng;
use crate::sample::surface::{positive, tube_angle, PointSampler, Surface};

fn finite_point(name: &str, p: DVec3) -> Result<DVec3> {
    if p.is_finite() {
        Ok(p)
    } else {
        Err(Error::InvalidArgument(format!(
            "{name} must be finite, got {p}"
        )))
    }
}

/// A sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// The centre.
    pub center: DVec3,
    /// The radius.
    pub radius: f64,
}

impl Sphere {
    /// A sphere of the given centre and radius.
    ///
    /// # Errors
    /// `Error::InvalidArgument` for a non-finite centre or a radius that is not positive.
    pub fn new(center: DVec3, radius: f64) -> Result<Sphere> {
        Ok(Sphere {
            center: finite_point("sphere centre", center)?,
            radius: positive("sphere radius", radius)?,
        })
    }
}

impl PointSampler for Sphere {
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        for _ in 0..n {
            let normal = rng.unit_vector();
            out.positions.push(self.center + self.radius * normal);
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        Aabb {
            min: self.center - DVec3::splat(self.radius),
            max: self.center + DVec3::splat(self.radius),
        }
    }
}

impl Surface for Sphere {
    fn signed_distance(&self, p: DVec3) -> f64 {
        (p - self.center).length() - self.radius
    }

    fn normal(&self, p: DVec3) -> DVec3 {
        (p - self.center).try_normalize().unwrap_or(DVec3::Z)
    }

    fn genus(&self) -> u32 {
        0
    }

    fn area(&self) -> f64 {
        4.0 * PI * self.radius * self.radius
    }

    fn volume(&self) -> f64 {
        4.0 / 3.0 * PI * self.radius.powi(3)
    }
}

/// A ring torus around the z axis through `center`: the points at distance `minor` from the
/// circle of radius `major` in the plane `z = center.z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Torus {
    /// The centre.
    pub center: DVec3,
    /// Radius of the tube's centre circle.
    pub major: f64,
    /// Radius of the tube.
    pub minor: f64,
}

impl Torus {
    /// A torus with tube radius `minor` around a circle of radius `major`.
    ///
    /// # Errors
    /// `Error::InvalidArgument` unless `0 < minor < major` (a ring torus) and all is finite.
    pub fn new(center: DVec3, major: f64, minor: f64) -> Result<Torus> {
        let major = positive("torus major radius", major)?;
        let minor = positive("torus minor radius", minor)?;
        if minor >= major {
            return Err(Error::InvalidArgument(format!(
                "torus minor radius {minor} must be smaller than the major radius {major}"
            )));
        }
        Ok(Torus {
            center: finite_point("torus centre", center)?,
            major,
            minor,
        })
    }

    /// Offset of `p` from the nearest point of the centre circle, as a 3-D vector.
    fn offset_from_core(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let radial = d.truncate().try_normalize().unwrap_or(glam::DVec2::X);
        let core = (radial * self.major).extend(0.0);
        d - core
    }
}

impl PointSampler for Torus {
    /// Area element `(R + r cos v) r du dv`: `u` uniform, `v` by rejection.
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        for _ in 0..n {
            let u = rng.range(0.0, TAU);
            let v = tube_angle(rng, self.major, self.minor, true);
            let (su, cu) = u.sin_cos();
            let (sv, cv) = v.sin_cos();
            let normal = DVec3::new(cv * cu, cv * su, sv);
            let ring = self.major + self.minor * cv;
            out.positions
                .push(self.center + DVec3::new(ring * cu, ring * su, self.minor * sv));
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        let reach = self.major + self.minor;
        let half = DVec3::new(reach, reach, self.minor);
        Aabb {
            min: self.center - half,
            max: self.center + half,
        }
    }
}

impl Surface for Torus {
    fn signed_distance(&self, p: DVec3) -> f64 {
        let d = p - self.center;
        let q = glam::DVec2::new(d.truncate().length() - self.major, d.z);
        q.length() - self.minor
    }

    fn normal(&self, p: DVec3) -> DVec3 {
        self.offset_from_core(p).try_normalize().unwrap_or(DVec3::Z)
    }

    fn genus(&self) -> u32 {
        1
    }

    fn area(&self) -> f64 {
        4.0 * PI * PI * self.major * self.minor
    }

    fn volume(&self) -> f64 {
        2.0 * PI * PI * self.major * self.minor * self.minor
    }
}

/// An axis-aligned box with the given centre and half edge lengths; normals are the face
/// normals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cuboid {
    /// The centre.
    pub center: DVec3,
    /// Half the edge lengths.
    pub half_extents: DVec3,
}

impl Cuboid {
    /// A box of half edge lengths `half_extents` around `center`.
    ///
    /// # Errors
    /// `Error::InvalidArgument` for a non-positive or non-finite half extent.
    pub fn new(center: DVec3, half_extents: DVec3) -> Result<Cuboid> {
        for (axis, value) in ["x", "y", "z"].iter().zip(half_extents.to_array()) {
            positive(&format!("box half extent along {axis}"), value)?;
        }
        Ok(Cuboid {
            center: finite_point("box centre", center)?,
            half_extents,
        })
    }

    /// Areas of the faces normal to x, y and z (one face each).
    fn face_areas(&self) -> [f64; 3] {
        let h = self.half_extents;
        [4.0 * h.y * h.z, 4.0 * h.x * h.z, 4.0 * h.x * h.y]
    }
}

impl PointSampler for Cuboid {
    /// Picks one of the six faces with probability proportional to its area, then a uniform
    /// point on it.
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        let areas = self.face_areas();
        let total = 2.0 * (areas[0] + areas[1] + areas[2]);
        for _ in 0..n {
            let mut pick = rng.uniform() * total;
            let mut face = 5;
            for (i, &area) in areas.iter().chain(areas.iter()).enumerate() {
                if pick < area {
                    face = i;
                    break;
                }
                pick -= area;
            }
            let axis = face % 3;
            let sign = if face < 3 { 1.0 } else { -1.0 };
            let mut local = DVec3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            );
            local[axis] = sign;
            let mut normal = DVec3::ZERO;
            normal[axis] = sign;
            out.positions.push(self.center + local * self.half_extents);
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        Aabb {
            min: self.center - self.half_extents,
            max: self.center + self.half_extents,
        }
    }
}

impl Surface for Cuboid {
    fn signed_distance(&self, p: DVec3) -> f64 {
        let q = (p - self.center).abs() - self.half_extents;
        q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
    }

    fn normal(&self, p: DVec3) -> DVec3 {
        let d = p - self.center;
        let q = d.abs() - self.half_extents;
        let sign = DVec3::select(d.cmplt(DVec3::ZERO), DVec3::NEG_ONE, DVec3::ONE);
        let outside = q.max(DVec3::ZERO);
        if let Some(direction) = outside.try_normalize() {
            return direction * sign;
        }
        let axis = if q.x >= q.y && q.x >= q.z {
            0
        } else if q.y >= q.z {
            1
        } else {
            2
        };
        let mut normal = DVec3::ZERO;
        normal[axis] = sign[axis];
        normal
    }

    fn genus(&self) -> u32 {
        0
    }

    fn area(&self) -> f64 {
        2.0 * self.face_areas().iter().sum::<f64>()
    }

    fn volume(&self) -> f64 {
        8.0 * self.half_extents.x * self.half_extents.y * self.half_extents.z
    }
}

/// The analytic shapes by name, for the CLI and for tests that want "a shape".
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// A sphere.
    Sphere(Sphere),
    /// A torus around the z axis.
    Torus(Torus),
    /// A genus-2 double torus.
    DoubleTorus(DoubleTorus),
    /// An axis-aligned box.
    Cuboid(Cuboid),
}

/// The names `Shape::standard` accepts.
pub const SHAPE_NAMES: [&str; 4] = ["sphere", "torus", "double-torus", "cube"];

impl Shape {
    /// A standard shape scaled by `scale` around the origin:
    /// - `sphere`: radius `scale`;
    /// - `torus`: major radius `scale`, minor radius `0.3 scale`, around the z axis;
    /// - `double-torus`: `DoubleTorus::standard` scaled (genus 2, about 3.6 x 2 x 0.4);
    /// - `cube`: the cube `[-scale, scale]^3`.
    ///
    /// # Errors
    /// `Error::InvalidArgument` for an unknown name or a scale that is not positive.
    pub fn standard(name: &str, scale: f64) -> Result<Shape> {
        let s = positive("shape scale", scale)?;
        Ok(match name {
            "sphere" => Shape::Sphere(Sphere::new(DVec3::ZERO, s)?),
            "torus" => Shape::Torus(Torus::new(DVec3::ZERO, s, 0.3 * s)?),
            "double-torus" => Shape::DoubleTorus(DoubleTorus::standard().scaled(s)?),
            "cube" => Shape::Cuboid(Cuboid::new(DVec3::ZERO, DVec3::splat(s))?),
            _ => {
                return Err(Error::InvalidArgument(format!(
                    "unknown shape {name:?}; expected one of {}",
                    SHAPE_NAMES.join(", ")
                )))
            }
        })
    }

    /// The shape as a `Surface` trait object.
    pub fn surface(&self) -> &dyn Surface {
        match self {
            Shape::Sphere(s) => s,
            Shape::Torus(t) => t,
            Shape::DoubleTorus(d) => d,
            Shape::Cuboid(c) => c,
        }
    }

    /// Signed distance (exact), negative inside.
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        self.surface().signed_distance(p)
    }

    /// Unit outward normal of the nearest surface point.
    pub fn normal(&self, p: DVec3) -> DVec3 {
        self.surface().normal(p)
    }

    /// The surface point nearest to `p`.
    pub fn closest_point(&self, p: DVec3) -> DVec3 {
        self.surface().closest_point(p)
    }

    /// Genus of the surface.
    pub fn genus(&self) -> u32 {
        self.surface().genus()
    }

    /// Exact surface area.
    pub fn area(&self) -> f64 {
        self.surface().area()
    }

    /// Exact enclosed volume.
    pub fn volume(&self) -> f64 {
        self.surface().volume()
    }

    /// A box holding the surface.
    pub fn bounds(&self) -> Aabb {
        self.surface().bounds()
    }

    /// `n` area-uniform samples with exact normals, drawn from `rng`.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> PointChunk {
        let mut chunk = PointChunk::default();
        chunk.positions.reserve(n);
        chunk.normals.reserve(n);
        self.surface().sample_into(n, rng, &mut chunk);
        chunk
    }
}

impl PointSampler for Shape {
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        self.surface().sample_into(n, rng, out);
    }

    fn bounds(&self) -> Aabb {
        self.surface().bounds()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_distance_and_normal_at_known_points() {
        let cube = Cuboid::new(DVec3::ZERO, DVec3::splat(1.0)).expect("valid box");
        assert_eq!(cube.signed_distance(DVec3::new(3.0, 0.0, 0.0)), 2.0);
        assert_eq!(cube.signed_distance(DVec3::new(0.0, -0.25, 0.0)), -0.75);
        assert_eq!(cube.signed_distance(DVec3::new(2.0, 2.0, 1.0)), 2f64.sqrt());
        assert_eq!(cube.normal(DVec3::new(0.0, -0.25, 0.0)), DVec3::NEG_Y);
        assert_eq!(cube.normal(DVec3::new(0.1, 0.2, 5.0)), DVec3::Z);
    }

    #[test]
    fn torus_distance_at_known_points() {
        let torus = Torus::new(DVec3::ZERO, 2.0, 0.5).expect("valid torus");
        assert_eq!(torus.signed_distance(DVec3::new(2.0, 0.0, 0.0)), -0.5);
        assert_eq!(torus.signed_distance(DVec3::ZERO), 1.5);
        assert_eq!(torus.signed_distance(DVec3::new(0.0, 3.0, 0.0)), 0.5);
        assert_eq!(torus.normal(DVec3::new(0.0, -3.0, 0.0)), DVec3::NEG_Y);
        assert_eq!(torus.normal(DVec3::new(2.0, 0.0, 1.0)), DVec3::Z);
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert!(Sphere::new(DVec3::ZERO, -1.0).is_err());
        assert!(Torus::new(DVec3::ZERO, 1.0, 1.0).is_err());
        assert!(Cuboid::new(DVec3::ZERO, DVec3::new(1.0, 0.0, 1.0)).is_err());
        assert!(Shape::standard("teapot", 1.0).is_err());
        assert!(Shape::standard("sphere", f64::NAN).is_err());
    }
}
