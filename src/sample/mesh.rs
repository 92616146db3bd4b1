//! Area-weighted uniform samples on a polygon mesh's surface.
//!
//! Polygons are fan-triangulated from their first corner; a triangle is chosen with
//! probability proportional to its area (Walker's alias method: one table lookup, no search
//! through a million cumulative areas), then a uniform point in it (square-root barycentric
//! mapping). Normals are the interpolated vertex
//! normals when the mesh has them, the triangle's geometric normal otherwise.
//!
//! The mesh itself is held in memory (`PolyMesh`); the samples are drawn in chunks by
//! `stream`, so the number of samples is unbounded. This module does not read files.
//!
//! # References
//! - A. J. Walker, "An efficient method for generating discrete random variables with general
//!   distributions", ACM TOMS 3(3), 1977; M. D. Vose, "A linear algorithm for generating random
//!   numbers with a given distribution", IEEE TSE 17(9), 1991 (the table construction).
//! - G. Turk, "Generating random points in triangles", Graphics Gems, 1990.

use glam::DVec3;

use crate::core::{Aabb, PointChunk, PolyMesh};
use crate::error::{Error, Result};
use crate::sample::rng::Rng;
use crate::sample::surface::PointSampler;

/// Draws area-uniform points from a borrowed mesh.
#[derive(Clone, Debug)]
pub struct MeshSampler<'a> {
    positions: &'a [DVec3],
    /// Per-vertex normals, when the mesh has one per vertex.
    vertex_normals: Option<&'a [DVec3]>,
    /// Triangles of positive area.
    triangles: Vec<[u32; 3]>,
    /// Alias table over `triangles`: slot `i` keeps `i` with probability `.0`, else `.1`.
    alias: Vec<(f64, u32)>,
    area: f64,
    bounds: Aabb,
}

impl<'a> MeshSampler<'a> {
    /// Prepares sampling of `mesh`'s faces (faces with fewer than three corners are skipped).
    ///
    /// # Errors
    /// `Error::InvalidMesh` when a face refers to a vertex that does not exist, when a
    /// position is not finite, or when no face has positive area.
    pub fn new(mesh: &'a PolyMesh) -> Result<MeshSampler<'a>> {
        let positions = mesh.positions();
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::InvalidMesh(format!(
                "vertex {i} has a non-finite position {}",
                positions[i]
            )));
        }
        let mut triangles = Vec::with_capacity(mesh.faces.corner_count());
        let mut areas = Vec::with_capacity(mesh.faces.corner_count());
        for (f, face) in mesh.faces.iter().enumerate() {
            if let Some(&bad) = face.iter().find(|&&i| i as usize >= positions.len()) {
                return Err(Error::InvalidMesh(format!(
                    "face {f} refers to vertex {bad}, but the mesh has {} vertices",
                    positions.len()
                )));
            }
            for k in 1..face.len().saturating_sub(1) {
                let triangle = [face[0], face[k], face[k + 1]];
                let area = triangle_area(positions, triangle);
                if area > 0.0 {
                    triangles.push(triangle);
                    areas.push(area);
                }
            }
        }
        let total: f64 = areas.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(Error::InvalidMesh(format!(
                "nothing to sample: the {} faces have total area {total}",
                mesh.face_count()
            )));
        }
        let normals = &mesh.vertices.normals;
        Ok(MeshSampler {
            positions,
            vertex_normals: (normals.len() == positions.len()).then_some(normals.as_slice()),
            alias: alias_table(&areas, total),
            triangles,
            area: total,
            bounds: mesh.bounds(),
        })
    }

    /// Total surface area.
    pub fn area(&self) -> f64 {
        self.area
    }

    /// A triangle drawn with probability proportional to its area.
    fn pick_triangle(&self, rng: &mut Rng) -> [u32; 3] {
        let slots = self.alias.len() as u64;
        let slot = ((u128::from(rng.next_u64()) * u128::from(slots)) >> 64) as usize;
        let (keep, alias) = self.alias[slot];
        if rng.uniform() < keep {
            self.triangles[slot]
        } else {
            self.triangles[alias as usize]
        }
    }

    fn corners(&self, triangle: [u32; 3]) -> [DVec3; 3] {
        triangle.map(|i| self.positions[i as usize])
    }
}

/// Vose's construction of Walker's alias table for weights `weights` summing to `total`.
fn alias_table(weights: &[f64], total: f64) -> Vec<(f64, u32)> {
    let n = weights.len();
    let mut scaled: Vec<f64> = weights.iter().map(|w| w * n as f64 / total).collect();
    let mut table: Vec<(f64, u32)> = (0..n as u32).map(|i| (1.0, i)).collect();
    let (mut small, mut large): (Vec<u32>, Vec<u32>) =
        (0..n as u32).partition(|&i| scaled[i as usize] < 1.0);
    while let (Some(&s), Some(&l)) = (small.last(), large.last()) {
        small.pop();
        table[s as usize] = (scaled[s as usize], l);
        scaled[l as usize] -= 1.0 - scaled[s as usize];
        if scaled[l as usize] < 1.0 {
            large.pop();
            small.push(l);
        }
    }
    // Whatever is left is 1 up to rounding: it keeps itself.
    table
}

fn triangle_area(positions: &[DVec3], [a, b, c]: [u32; 3]) -> f64 {
    let (a, b, c) = (
        positions[a as usize],
        positions[b as usize],
        positions[c as usize],
    );
    0.5 * (b - a).cross(c - a).length()
}

impl PointSampler for MeshSampler<'_> {
    fn sample_into(&self, n: usize, rng: &mut Rng, out: &mut PointChunk) {
        for _ in 0..n {
            let triangle = self.pick_triangle(rng);
            let [a, b, c] = self.corners(triangle);
            let s = rng.uniform().sqrt();
            let t = rng.uniform();
            let weights = [1.0 - s, s * (1.0 - t), s * t];
            let position = a * weights[0] + b * weights[1] + c * weights[2];
            let face_normal = (b - a).cross(c - a).normalize_or_zero();
            let normal = match self.vertex_normals {
                Some(normals) => {
                    let [na, nb, nc] = triangle.map(|i| normals[i as usize]);
                    (na * weights[0] + nb * weights[1] + nc * weights[2])
                        .try_normalize()
                        .unwrap_or(face_normal)
                }
                None => face_normal,
            };
            out.positions.push(position);
            out.normals.push(normal);
        }
    }

    fn bounds(&self) -> Aabb {
        self.bounds
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::FaceList;

    fn quad() -> PolyMesh {
        let mut mesh = PolyMesh::from_triangles(
            vec![
                DVec3::ZERO,
                DVec3::new(2.0, 0.0, 0.0),
                DVec3::new(2.0, 1.0, 0.0),
                DVec3::new(0.0, 1.0, 0.0),
            ],
            &[],
        );
        mesh.faces.push(&[0, 1, 2, 3]);
        mesh
    }

    #[test]
    fn polygons_are_fan_triangulated_with_their_area() {
        let mesh = quad();
        let sampler = MeshSampler::new(&mesh).expect("valid mesh");
        assert_eq!(sampler.triangles, [[0, 1, 2], [0, 2, 3]]);
        assert_eq!(sampler.area(), 2.0);
    }

    #[test]
    fn alias_table_reproduces_the_weights() {
        let weights = [1.0, 0.0, 3.0, 0.5, 0.5, 5.0];
        let table = alias_table(&weights, 10.0);
        let mut mass = [0.0; 6];
        for (slot, &(keep, alias)) in table.iter().enumerate() {
            mass[slot] += keep / 6.0;
            mass[alias as usize] += (1.0 - keep) / 6.0;
        }
        for (m, w) in mass.iter().zip(weights) {
            assert!((m - w / 10.0).abs() < 1e-12, "{mass:?}");
        }
    }

    #[test]
    fn bad_index_and_zero_area_are_refused() {
        let mut mesh = quad();
        mesh.faces.push(&[0, 1, 9]);
        let message = MeshSampler::new(&mesh).expect_err("bad index").to_string();
        assert!(message.contains("face 1 refers to vertex 9"), "{message}");
        mesh.faces = FaceList::from_triangles(&[[0, 1, 1]]);
        assert!(MeshSampler::new(&mesh).is_err());
        mesh.faces = FaceList::new();
        assert!(MeshSampler::new(&mesh).is_err());
    }
}
