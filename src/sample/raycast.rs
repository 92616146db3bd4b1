//! First hits of rays on a triangle mesh, for virtual range scans of meshes (`scan`): a
//! bounding-volume hierarchy over the mesh's triangles (median split along the longest axis
//! of the centroids' box, leaves of a few triangles) walked front to back, with the
//! Möller–Trumbore ray–triangle test.
//!
//! A hit carries the triangle's normal: the interpolated vertex normal when the mesh has one
//! per vertex, else the geometric normal of the triangle (its winding's, which is the
//! outward normal of a consistently oriented closed mesh). This module does no file I/O.
//!
//! # References
//! - T. Möller, B. Trumbore, "Fast, minimum storage ray-triangle intersection", Journal of
//!   Graphics Tools 2(1), 1997.
//! - I. Wald, "On fast construction of SAH-based bounding volume hierarchies", 2007 (the
//!   front-to-back walk; this hierarchy splits at the median, not by the SAH).

use glam::DVec3;

use crate::core::{Aabb, PolyMesh};
use crate::error::{Error, Result};

/// Triangles per leaf of the hierarchy (at most).
const LEAF_TRIANGLES: usize = 4;

/// A triangle mesh prepared for ray casting.
#[derive(Clone, Debug)]
pub struct MeshRayCaster {
    positions: Vec<DVec3>,
    vertex_normals: Option<Vec<DVec3>>,
    triangles: Vec<[u32; 3]>,
    nodes: Vec<BvhNode>,
    bounds: Aabb,
}

/// A node of the hierarchy: a box and either two children or a run of triangles.
#[derive(Clone, Copy, Debug)]
struct BvhNode {
    min: DVec3,
    max: DVec3,
    /// Leaf: index of the first triangle; inner node: index of the second child (the first
    /// child follows the node).
    start: u32,
    /// Leaf: number of triangles (> 0); inner node: 0.
    count: u32,
}

/// Where a ray first meets the mesh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) ray direction.
    pub t: f64,
    /// Unit normal of the surface there.
    pub normal: DVec3,
}

impl MeshRayCaster {
    /// Builds the hierarchy over `mesh`'s faces (polygons fan-triangulated from their first
    /// corner; faces of zero area skipped).
    ///
    /// # Errors
    /// `Error::InvalidMesh` when a face refers to a vertex that does not exist, a position is
    /// not finite, or no face has positive area.
    pub fn new(mesh: &PolyMesh) -> Result<MeshRayCaster> {
        let positions = mesh.positions().to_vec();
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::InvalidMesh(format!(
                "vertex {i} has a non-finite position {}",
                positions[i]
            )));
        }
        let mut triangles = Vec::new();
        for (f, face) in mesh.faces.iter().enumerate() {
            if let Some(&bad) = face.iter().find(|&&i| i as usize >= positions.len()) {
                return Err(Error::InvalidMesh(format!(
                    "face {f} refers to vertex {bad}, but the mesh has {} vertices",
                    positions.len()
                )));
            }
            for k in 1..face.len().saturating_sub(1) {
                let triangle = [face[0], face[k], face[k + 1]];
                let [a, b, c] = triangle.map(|i| positions[i as usize]);
                if (b - a).cross(c - a).length_squared() > 0.0 {
                    triangles.push(triangle);
                }
            }
        }
        if triangles.is_empty() {
            return Err(Error::InvalidMesh(format!(
                "nothing to scan: none of the {} faces has positive area",
                mesh.face_count()
            )));
        }
        let normals = &mesh.vertices.normals;
        let vertex_normals = (normals.len() == positions.len()).then(|| normals.clone());
        let mut caster = MeshRayCaster {
            bounds: mesh.bounds(),
            positions,
            vertex_normals,
            triangles,
            nodes: Vec::new(),
        };
        caster.build();
        Ok(caster)
    }

    /// A box holding the mesh.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// The first hit of the ray `origin + t·direction` (`direction` of unit length) with
    /// `near ≤ t ≤ far`, if any.
    pub fn first_hit(
        &self,
        origin: DVec3,
        direction: DVec3,
        near: f64,
        far: f64,
    ) -> Option<RayHit> {
        let inverse = direction.recip();
        let mut best: Option<(f64, usize, f64, f64)> = None;
        let mut limit = far;
        let mut stack = vec![0u32];
        while let Some(n) = stack.pop() {
            let node = self.nodes[n as usize];
            let Some(enter) = slab_entry(node.min, node.max, origin, inverse, near, limit) else {
                continue;
            };
            if enter > limit {
                continue;
            }
            if node.count > 0 {
                let first = node.start as usize;
                for tri in first..first + node.count as usize {
                    let corners = self.triangles[tri].map(|i| self.positions[i as usize]);
                    if let Some((t, u, v)) = ray_triangle(origin, direction, corners) {
                        if t >= near && t <= limit {
                            limit = t;
                            best = Some((t, tri, u, v));
                        }
                    }
                }
            } else {
                // Walk the nearer child first: push the farther one below it.
                let (a, b) = (n + 1, node.start);
                let da = self.entry_of(a, origin, inverse, near, limit);
                let db = self.entry_of(b, origin, inverse, near, limit);
                let (first, second) = if da <= db { (a, b) } else { (b, a) };
                stack.push(second);
                stack.push(first);
            }
        }
        best.map(|(t, tri, u, v)| RayHit {
            t,
            normal: self.normal_at(tri, u, v),
        })
    }

    fn entry_of(&self, n: u32, origin: DVec3, inverse: DVec3, near: f64, far: f64) -> f64 {
        let node = &self.nodes[n as usize];
        slab_entry(node.min, node.max, origin, inverse, near, far).unwrap_or(f64::INFINITY)
    }

    /// The normal of triangle `tri` at barycentric `(u, v)` (weights `1 − u − v`, `u`, `v`).
    fn normal_at(&self, tri: usize, u: f64, v: f64) -> DVec3 {
        let triangle = self.triangles[tri];
        let [a, b, c] = triangle.map(|i| self.positions[i as usize]);
        let geometric = (b - a).cross(c - a).normalize_or_zero();
        match &self.vertex_normals {
            Some(normals) => {
                let [na, nb, nc] = triangle.map(|i| normals[i as usize]);
                (na * (1.0 - u - v) + nb * u + nc * v)
                    .try_normalize()
                    .unwrap_or(geometric)
            }
            None => geometric,
        }
    }

    /// Builds the hierarchy, reordering `triangles` so every leaf's run is contiguous.
    fn build(&mut self) {
        let centroids: Vec<DVec3> = self
            .triangles
            .iter()
            .map(|t| t.map(|i| self.positions[i as usize]))
            .map(|[a, b, c]| (a + b + c) / 3.0)
            .collect();
        let mut order: Vec<u32> = (0..self.triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * self.triangles.len() / LEAF_TRIANGLES + 1);
        self.build_range(&mut order, 0, &centroids, &mut nodes);
        self.triangles = order.iter().map(|&i| self.triangles[i as usize]).collect();
        self.nodes = nodes;
    }

    /// Appends the subtree over `order` (triangles `offset..offset + order.len()` once
    /// reordered) to `nodes` and returns its index.
    fn build_range(
        &self,
        order: &mut [u32],
        offset: usize,
        centroids: &[DVec3],
        nodes: &mut Vec<BvhNode>,
    ) -> u32 {
        let (mut min, mut max) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let (mut cmin, mut cmax) = (min, max);
        for &t in order.iter() {
            for i in self.triangles[t as usize] {
                let p = self.positions[i as usize];
                min = min.min(p);
                max = max.max(p);
            }
            cmin = cmin.min(centroids[t as usize]);
            cmax = cmax.max(centroids[t as usize]);
        }
        let index = nodes.len() as u32;
        nodes.push(BvhNode {
            min,
            max,
            start: offset as u32,
            count: order.len() as u32,
        });
        let extent = cmax - cmin;
        if order.len() <= LEAF_TRIANGLES || extent.max_element() <= 0.0 {
            return index;
        }
        let axis = if extent.x >= extent.y && extent.x >= extent.z {
            0
        } else if extent.y >= extent.z {
            1
        } else {
            2
        };
        let mid = order.len() / 2;
        order.select_nth_unstable_by(mid, |&a, &b| {
            centroids[a as usize][axis]
                .total_cmp(&centroids[b as usize][axis])
                .then(a.cmp(&b))
        });
        let (left, right) = order.split_at_mut(mid);
        self.build_range(left, offset, centroids, nodes);
        let second = self.build_range(right, offset + mid, centroids, nodes);
        nodes[index as usize].start = second;
        nodes[index as usize].count = 0;
        index
    }
}

/// Where the ray enters the box within `[near, far]`, if it does (slab test).
fn slab_entry(
    min: DVec3,
    max: DVec3,
    origin: DVec3,
    inverse: DVec3,
    near: f64,
    far: f64,
) -> Option<f64> {
    let (mut enter, mut exit) = (near, far);
    for axis in 0..3 {
        let a = (min[axis] - origin[axis]) * inverse[axis];
        let b = (max[axis] - origin[axis]) * inverse[axis];
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        // NaN (a zero direction component on the slab's plane) leaves the bounds unchanged.
        if lo > enter {
            enter = lo;
        }
        if hi < exit {
            exit = hi;
        }
        if enter > exit {
            return None;
        }
    }
    Some(enter)
}

/// Möller–Trumbore: `(t, u, v)` where the ray meets the triangle (either side), if it does.
fn ray_triangle(origin: DVec3, direction: DVec3, [a, b, c]: [DVec3; 3]) -> Option<(f64, f64, f64)> {
    let e1 = b - a;
    let e2 = c - a;
    let p = direction.cross(e2);
    let det = e1.dot(p);
    if det.abs() <= f64::EPSILON * e1.length() * e2.length() {
        return None;
    }
    let inv = 1.0 / det;
    let s = origin - a;
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = direction.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some((e2.dot(q) * inv, u, v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sample::{PointSampler, Rng, Shape};

    /// An octahedron of "radius" 1 around the origin, outward winding.
    fn octahedron() -> PolyMesh {
        let v = vec![
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ];
        let faces = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        PolyMesh::from_triangles(v, &faces)
    }

    #[test]
    fn rays_hit_the_near_face_with_its_outward_normal() {
        let caster = MeshRayCaster::new(&octahedron()).expect("mesh");
        let origin = DVec3::new(0.1, 0.2, 5.0);
        let hit = caster
            .first_hit(origin, -DVec3::Z, 0.0, 100.0)
            .expect("hit");
        // The face x + y + z = 1 is met at z = 0.7.
        assert!((hit.t - 4.3).abs() < 1e-12, "{hit:?}");
        let n = DVec3::ONE.normalize();
        assert!((hit.normal - n).length() < 1e-12, "{hit:?}");
        assert!(caster
            .first_hit(DVec3::new(2.0, 2.0, 5.0), -DVec3::Z, 0.0, 100.0)
            .is_none());
        // Beyond `far` nothing is hit.
        assert!(caster.first_hit(origin, -DVec3::Z, 0.0, 4.0).is_none());
    }

    /// On a finely triangulated sphere (samples of the analytic one, hit by rays from many
    /// directions), the hierarchy finds the nearest of all triangles: the same as testing
    /// every triangle.
    #[test]
    fn the_hierarchy_finds_what_testing_every_triangle_finds() {
        let sphere = Shape::standard("sphere", 1.0).expect("sphere");
        let mut rng = Rng::for_stream(3, 0);
        let mut points = crate::core::PointChunk::default();
        sphere.sample_into(400, &mut rng, &mut points);
        // A soup of small triangles around the samples: enough to exercise every level.
        let mut positions = Vec::new();
        let mut faces = Vec::new();
        for p in &points.positions {
            let (u, v) = p.any_orthonormal_pair();
            let base = positions.len() as u32;
            positions.extend([*p, *p + 0.2 * u, *p + 0.2 * v]);
            faces.push([base, base + 1, base + 2]);
        }
        let mesh = PolyMesh::from_triangles(positions, &faces);
        let caster = MeshRayCaster::new(&mesh).expect("mesh");
        for k in 0..300 {
            let dir = points.positions[k % points.len()].normalize();
            let origin = 3.0 * points.positions[(k * 7 + 1) % points.len()];
            let direction = (dir * 0.5 - origin).normalize();
            let brute = caster
                .triangles
                .iter()
                .filter_map(|t| {
                    ray_triangle(origin, direction, t.map(|i| caster.positions[i as usize]))
                })
                .map(|(t, _, _)| t)
                .filter(|&t| t >= 0.0)
                .fold(f64::INFINITY, f64::min);
            let found = caster
                .first_hit(origin, direction, 0.0, f64::INFINITY)
                .map_or(f64::INFINITY, |h| h.t);
            assert_eq!(found, brute, "ray {k}");
        }
    }

    #[test]
    fn meshes_without_area_or_with_bad_indices_are_refused() {
        let mut mesh = octahedron();
        mesh.faces.push(&[0, 1, 9]);
        assert!(MeshRayCaster::new(&mesh)
            .expect_err("bad index")
            .to_string()
            .contains("face 8 refers to vertex 9"));
        let flat = PolyMesh::from_triangles(vec![DVec3::ZERO, DVec3::X, DVec3::X], &[[0, 1, 2]]);
        assert!(MeshRayCaster::new(&flat).is_err());
    }
}
