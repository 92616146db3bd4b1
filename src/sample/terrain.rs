//! A synthetic airborne-lidar terrain with buildings: an open surface spanning its box, the
//! kind of input that airborne scans of cities and landscapes give (no closed shape, most of
//! the area sampled from above, walls sparsely).
//!
//! # How it is made
//! - The ground is a smooth height field over a square of side `400 s` (`s` the scale, in
//!   metres by convention): three products of sines of wavelengths 61–230 `s`, about `8 s` of
//!   relief from the lowest point to the highest.
//! - Buildings stand on a grid of 50 `s` blocks (8 × 8, each built on with probability 0.6,
//!   a fixed layout that does not depend on the sampling seed): axis-aligned boxes of 12–35
//!   `s` per side, flat roofs 4–25 `s` above the highest ground under them, so the roof of a
//!   building is flat and its walls vertical.
//! - Points come as an airborne scanner sees them: positions uniform over the square seen
//!   from above (a roof where a building stands, else the ground), with the exact normal of
//!   the surface hit (the ground's from its gradient, `+z` on roofs), plus a few points on
//!   the walls (`WALL_SHARE` of their area's worth, the oblique rays of a real scan), with
//!   horizontal outward normals.
//!
//! [`Terrain::height`] is the surface seen from above at any `(x, y)`, for measuring a
//! reconstruction against it. This module does no I/O.

use glam::{DVec2, DVec3};

use crate::core::{Aabb, PointChunk};
use crate::sample::rng::Rng;
use crate::sample::surface::PointSampler;

/// Wall points per unit of wall area, relative to the ground's points per unit of area seen
/// from above: airborne scans hit walls only with their oblique rays.
const WALL_SHARE: f64 = 0.1;

/// Side of the terrain's square in units of the scale.
const SIDE: f64 = 400.0;

/// Blocks per side of the building grid.
const BLOCKS: usize = 8;

/// One building: its footprint (min and max corner in xy) and its roof's height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Building {
    /// Minimal corner of the footprint.
    pub min: DVec2,
    /// Maximal corner of the footprint.
    pub max: DVec2,
    /// Height of the flat roof.
    pub roof: f64,
}

impl Building {
    fn contains(&self, p: DVec2) -> bool {
        p.cmpge(self.min).all() && p.cmplt(self.max).all()
    }

    fn perimeter(&self) -> f64 {
        2.0 * ((self.max.x - self.min.x) + (self.max.y - self.min.y))
    }
}

/// The terrain (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    scale: f64,
    buildings: Vec<Building>,
    /// Per building, the ground height at the foot of its walls is below its roof by at most
    /// this; the wall share of each building, cumulated (for picking one by wall area).
    wall_area_cumulated: Vec<f64>,
}

impl Terrain {
    /// The standard terrain at `scale` (side `400 · scale`, centred on the origin in xy).
    pub fn standard(scale: f64) -> Terrain {
        let mut layout = Rng::new(0x7e22a1);
        let block = SIDE / BLOCKS as f64 * scale;
        let mut buildings = Vec::new();
        for by in 0..BLOCKS {
            for bx in 0..BLOCKS {
                if layout.uniform() >= 0.6 {
                    continue;
                }
                let size = DVec2::new(layout.range(12.0, 35.0), layout.range(12.0, 35.0)) * scale;
                let corner =
                    DVec2::new(bx as f64, by as f64) * block - DVec2::splat(0.5 * SIDE * scale);
                let room = DVec2::splat(block) - size;
                let min = corner + DVec2::new(layout.uniform() * room.x, layout.uniform() * room.y);
                let max = min + size;
                let ground = Terrain::highest_ground(scale, min, max);
                let roof = ground + layout.range(4.0, 25.0) * scale;
                buildings.push(Building { min, max, roof });
            }
        }
        let mut total = 0.0;
        let wall_area_cumulated = buildings
            .iter()
            .map(|b| {
                total +=
                    b.perimeter() * (b.roof - Terrain::ground_at(scale, (b.min + b.max) / 2.0));
                total
            })
            .collect();
        Terrain {
            scale,
            buildings,
            wall_area_cumulated,
        }
    }

    /// The buildings.
    pub fn buildings(&self) -> &[Building] {
        &self.buildings
    }

    /// The ground's height at `p` (without buildings).
    pub fn ground(&self, p: DVec2) -> f64 {
        Terrain::ground_at(self.scale, p)
    }

    /// The surface seen from above at `(x, y)`: a roof where a building stands, else the
    /// ground.
    pub fn height(&self, p: DVec2) -> f64 {
        self.building_at(p)
            .map_or_else(|| self.ground(p), |b| b.roof)
    }

    fn building_at(&self, p: DVec2) -> Option<&Building> {
        self.buildings.iter().find(|b| b.contains(p))
    }

    /// `4 s` times a sum of three products of sines with weights 0.5, 0.3 and 0.2: at most
    /// `4 s` from zero, about `8 s` from the lowest point to the highest.
    fn ground_at(scale: f64, p: DVec2) -> f64 {
        Terrain::ground_and_gradient(scale, p).0
    }

    /// The ground's height and its gradient at `p`.
    fn ground_and_gradient(scale: f64, p: DVec2) -> (f64, DVec2) {
        use std::f64::consts::TAU;
        let q = p / scale;
        // (weight, wave vector, phase) of each term `w sin(k1·q + a) cos(k2·q + b)`.
        let terms = [
            (
                0.5,
                DVec2::new(TAU / 180.0, 0.0),
                0.3,
                DVec2::new(0.0, TAU / 230.0),
                1.1,
            ),
            (
                0.3,
                DVec2::new(TAU / 97.0, TAU / 97.0),
                2.0,
                DVec2::new(0.0, 0.0),
                0.0,
            ),
            (
                0.2,
                DVec2::new(TAU / 61.0, -2.0 * TAU / 61.0),
                0.7,
                DVec2::new(TAU / 143.0, TAU / 211.0),
                0.4,
            ),
        ];
        let mut h = 0.0;
        let mut g = DVec2::ZERO;
        for (w, k1, a, k2, b) in terms {
            let (s, c) = (k1.dot(q) + a).sin_cos();
            let (s2, c2) = (k2.dot(q) + b).sin_cos();
            h += w * s * c2;
            g += w * (k1 * c * c2 - k2 * s * s2);
        }
        (4.0 * scale * h, 4.0 * g)
    }

    /// The highest ground over a footprint, on a 9 × 9 grid of it (the roof stands this much
    /// above, so no ground pokes through it).
    fn highest_ground(scale: f64, min: DVec2, max: DVec2) -> f64 {
        let mut top = f64::NEG_INFINITY;
        for j in 0..9 {
            for i in 0..9 {
                let t = DVec2::new(i as f64, j as f64) / 8.0;
                top = top.max(Terrain::ground_at(scale, min + (max - min) * t));
            }
        }
        top
    }

    /// The share of points that fall on walls: their weighted area against the square's.
    fn wall_fraction(&self) -> f64 {
        let walls = self.wall_area_cumulated.last().copied().unwrap_or(0.0) * WALL_SHARE;
        let square = (SIDE * self.scale).powi(2);
        walls / (walls + square)
    }

    /// A point from above: a roof or the ground, with its normal.
    fn seen_from_above(&self, rng: &mut Rng) -> (DVec3, DVec3) {
        let half = 0.5 * SIDE * self.scale;
        let p = DVec2::new(rng.range(-half, half), rng.range(-half, half));
        if let Some(b) = self.building_at(p) {
            return (p.extend(b.roof), DVec3::Z);
        }
        let (h, g) = Terrain::ground_and_gradient(self.scale, p);
        (p.extend(h), DVec3::new(-g.x, -g.y, 1.0).normalize())
    }

    /// A point on a wall, the building picked by wall area, with its outward normal.
    fn on_a_wall(&self, rng: &mut Rng) -> (DVec3, DVec3) {
        let total = self.wall_area_cumulated.last().copied().unwrap_or(0.0);
        let pick = rng.uniform() * total;
        let index = self
            .wall_area_cumulated
            .partition_point(|&c| c <= pick)
            .min(self.buildings.len() - 1);
        let b = self.buildings[index];
        let size = b.max - b.min;
        // Along the perimeter: the four sides in turn (−y, +x, +y, −x).
        let t = rng.uniform() * b.perimeter();
        let (w, h) = (size.x, size.y);
        let (foot, normal) = if t < w {
            (DVec2::new(b.min.x + t, b.min.y), DVec3::NEG_Y)
        } else if t < w + h {
            (DVec2::new(b.max.x, b.min.y + (t - w)), DVec3::X)
        } else if t < 2.0 * w + h {
            (DVec2::new(b.max.x - (t - w - h), b.max.y), DVec3::Y)
        } else {
            let along = (t - 2.0 * w - h).min(h);
            (DVec2::new(b.min.x, b.max.y - along), DVec3::NEG_X)
        };
        let ground = self.ground(foot);
        (foot.extend(rng.range(ground, b.roof)), normal)
    }
}

impl PointSampler for Terrain {
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        let walls = if self.buildings.is_empty() {
            0.0
        } else {
            self.wall_fraction()
        };
        for _ in 0..n {
            let (p, normal) = if rng.uniform() < walls {
                self.on_a_wall(rng)
            } else {
                self.seen_from_above(rng)
            };
            out.positions.push(p);
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        let half = 0.5 * SIDE * self.scale;
        let top = self
            .buildings
            .iter()
            .map(|b| b.roof)
            .fold(4.0 * self.scale, f64::max);
        Aabb {
            min: DVec3::new(-half, -half, -4.0 * self.scale),
            max: DVec3::new(half, half, top),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::{sample_points, SampleOptions};

    /// Every sample lies on the surface it claims: from above at the surface's height with
    /// the ground's exact normal or +z on a roof, or on a wall between the ground and the
    /// roof with a horizontal normal; all inside the bounds; and walls get a small share.
    #[test]
    fn samples_lie_on_the_ground_roofs_and_walls_with_their_normals() {
        let terrain = Terrain::standard(1.0);
        assert!(
            terrain.buildings().len() > 20,
            "{} buildings",
            terrain.buildings().len()
        );
        let cloud = sample_points(
            &terrain,
            &SampleOptions {
                count: 20_000,
                seed: 3,
                ..SampleOptions::default()
            },
        )
        .expect("sample");
        let bounds = terrain.bounds();
        let (mut walls, mut roofs) = (0, 0);
        for (&p, &n) in cloud.positions.iter().zip(&cloud.normals) {
            assert!((n.length() - 1.0).abs() < 1e-12);
            assert!(
                p.cmpge(bounds.min).all() && p.cmple(bounds.max).all(),
                "{p}"
            );
            if n.z.abs() < 1e-12 {
                walls += 1;
                let b = terrain
                    .buildings()
                    .iter()
                    .find(|b| {
                        let q = p.truncate();
                        q.cmpge(b.min - 1e-9).all() && q.cmple(b.max + 1e-9).all()
                    })
                    .expect("a wall point on a building's outline");
                assert!(p.z <= b.roof + 1e-9 && p.z >= terrain.ground(p.truncate()) - 1e-9);
            } else {
                assert!((p.z - terrain.height(p.truncate())).abs() < 1e-9, "{p}");
                if n == DVec3::Z && terrain.building_at(p.truncate()).is_some() {
                    roofs += 1;
                } else {
                    // The ground's normal is its gradient's: check it against differences.
                    let q = p.truncate();
                    let e = 1e-5;
                    let hx = (terrain.ground(q + DVec2::X * e) - terrain.ground(q - DVec2::X * e))
                        / (2.0 * e);
                    let hy = (terrain.ground(q + DVec2::Y * e) - terrain.ground(q - DVec2::Y * e))
                        / (2.0 * e);
                    let expected = DVec3::new(-hx, -hy, 1.0).normalize();
                    assert!((n - expected).length() < 1e-6, "{n} against {expected}");
                }
            }
        }
        let share = f64::from(walls) / cloud.len() as f64;
        assert!(share > 0.005 && share < 0.1, "wall share {share}");
        assert!(roofs > 500, "{roofs} roof points");
        // About 8 units of relief.
        let (lo, hi) = (-200..=200)
            .step_by(4)
            .flat_map(|x| {
                (-200..=200)
                    .step_by(4)
                    .map(move |y| DVec2::new(f64::from(x), f64::from(y)))
            })
            .map(|q| terrain.ground(q))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), h| {
                (lo.min(h), hi.max(h))
            });
        assert!((6.0..=8.5).contains(&(hi - lo)), "relief {}", hi - lo);
    }
}
