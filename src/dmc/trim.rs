//! Density trimming (after PoissonRecon's SurfaceTrimmer): drops the parts of an extracted
//! mesh that lie where there were no samples (the closing caps a Poisson surface puts over the
//! holes of an open scan), then the islands smaller than a fraction of the area.
//!
//! This module owns trimming a mesh that carries the `density` vertex extra written by the
//! extraction. It does not compute densities (`contour` does).
//!
//! # Rule
//! A triangle is kept when every corner's density (samples per finest-cell volume) is at
//! least the threshold. The kept triangles' components (joined by shared vertices) smaller
//! than `min_island` times the kept area are dropped; unused vertices are removed (the others
//! keep their order) and pinched vertices left by the cut are split, so the result is a
//! manifold mesh with boundary.
//!
//! # References
//! - M. Kazhdan, H. Hoppe, "Screened Poisson Surface Reconstruction", ACM TOG 2013 (the
//!   trimming tool that ships with PoissonRecon).

use glam::DVec3;

use super::split::split_nonmanifold;
use super::DENSITY;
use crate::core::{FaceList, PolyMesh};
use crate::error::{Error, Result};

/// Options of [`trim`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimOptions {
    /// Minimum density of a kept triangle's corners.
    pub threshold: f64,
    /// Components with less than this fraction of the kept area are dropped.
    pub min_island: f64,
}

/// What [`trim`] removed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrimReport {
    /// Triangles dropped for low density.
    pub low_density_faces: usize,
    /// Components dropped as small islands.
    pub islands: usize,
    /// Triangles in those islands.
    pub island_faces: usize,
}

/// Trims `mesh` (triangles with a `density` extra) in place.
///
/// # Errors
/// `Error::InvalidArgument` when the mesh has no `density` property or a face is not a
/// triangle.
pub fn trim(mesh: &mut PolyMesh, options: &TrimOptions) -> Result<TrimReport> {
    let column = mesh
        .schema
        .extras
        .iter()
        .position(|(name, _)| name == DENSITY)
        .ok_or_else(|| Error::InvalidArgument("the mesh has no density property".into()))?;
    let density = &mesh.vertices.extras[column];
    let mut triangles = Vec::with_capacity(mesh.faces.len());
    for (f, face) in mesh.faces.iter().enumerate() {
        let t = <[u32; 3]>::try_from(face).map_err(|_| {
            Error::InvalidArgument(format!("face {f} has {} corners, not 3", face.len()))
        })?;
        triangles.push(t);
    }
    let dense = |t: &[u32; 3]| {
        t.iter().all(|&v| {
            density
                .get(v as usize)
                .is_some_and(|&d| d >= options.threshold)
        })
    };
    let before = triangles.len();
    triangles.retain(dense);
    let mut report = TrimReport {
        low_density_faces: before - triangles.len(),
        ..TrimReport::default()
    };
    let positions = &mesh.vertices.positions;
    let component = components(&triangles, positions.len());
    let mut area = vec![0.0; positions.len()];
    let mut total = 0.0;
    for (t, &c) in triangles.iter().zip(&component) {
        let a = triangle_area(t.map(|v| positions[v as usize]));
        area[c as usize] += a;
        total += a;
    }
    let small = |c: u32| area[c as usize] < options.min_island * total;
    let mut islands: Vec<u32> = component.iter().copied().filter(|&c| small(c)).collect();
    report.island_faces = islands.len();
    islands.sort_unstable();
    islands.dedup();
    report.islands = islands.len();
    let kept: Vec<[u32; 3]> = triangles
        .iter()
        .zip(&component)
        .filter(|(_, &c)| !small(c))
        .map(|(t, _)| *t)
        .collect();
    compact(mesh, &kept);
    split_nonmanifold(mesh);
    Ok(report)
}

/// For each triangle, a component label (the smallest vertex of its component).
fn components(triangles: &[[u32; 3]], vertices: usize) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..vertices as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for t in triangles {
        for i in 1..3 {
            let (a, b) = (root(&mut parent, t[0]), root(&mut parent, t[i]));
            let (lo, hi) = (a.min(b), a.max(b));
            parent[hi as usize] = lo;
        }
    }
    triangles.iter().map(|t| root(&mut parent, t[0])).collect()
}

fn triangle_area([a, b, c]: [DVec3; 3]) -> f64 {
    0.5 * (b - a).cross(c - a).length()
}

/// Keeps the vertices `kept` uses (in order) and makes `kept` the faces.
fn compact(mesh: &mut PolyMesh, kept: &[[u32; 3]]) {
    let count = mesh.vertices.positions.len();
    let mut used = vec![false; count];
    for &v in kept.iter().flatten() {
        used[v as usize] = true;
    }
    let mut new_index = vec![u32::MAX; count];
    let mut next = 0u32;
    for (v, &u) in used.iter().enumerate() {
        if u {
            new_index[v] = next;
            next += 1;
        }
    }
    let points = &mut mesh.vertices;
    retain_used(&mut points.positions, &used);
    retain_used(&mut points.normals, &used);
    retain_used(&mut points.colors, &used);
    for column in &mut points.extras {
        retain_used(column, &used);
    }
    let faces: Vec<[u32; 3]> = kept
        .iter()
        .map(|t| t.map(|v| new_index[v as usize]))
        .collect();
    mesh.faces = FaceList::from_triangles(&faces);
}

/// Keeps the entries of `column` whose `used` flag is set (an empty column stays empty).
fn retain_used<T>(column: &mut Vec<T>, used: &[bool]) {
    if column.is_empty() {
        return;
    }
    let mut flags = used.iter();
    column.retain(|_| flags.next().copied().unwrap_or(false));
}
