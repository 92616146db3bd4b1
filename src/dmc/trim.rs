//! Density trimming (after PoissonRecon's SurfaceTrimmer) of a mesh in memory: drops the parts
//! of an extracted mesh that lie where there were no samples (the closing caps a Poisson
//! surface puts over the holes of an open scan), then the islands smaller than a fraction of
//! the area, and the components smaller than a fraction of the largest one (the bubbles).
//!
//! This module owns the rule and its in-memory reference on a whole mesh that carries the
//! `density` vertex extra written by the extraction. The extraction's chunk-by-chunk
//! trimming (`components`), which never holds the mesh, gives the same mesh, byte for byte
//! (tested). It does not compute densities (`contour` does, with `sampling_depth`).
//!
//! # Rule
//! A triangle is kept when every corner's density (the sampling depth there, PoissonRecon's
//! `--density` value, so a threshold means what SurfaceTrimmer's `--trim` means) is at
//! least the threshold (no threshold: every triangle). The kept triangles' components
//! (joined by shared vertices) with less than `min_island` times the kept area, or less than
//! `min_component` times the largest component's area, are dropped; areas are exact sums
//! rounded once (`components::ExactSum`), so no decision depends on the order of the
//! triangles. Unused vertices are removed (the others keep their order) and pinched vertices
//! left by the cut are split (copies appended, by vertex then fan), so the result is a
//! manifold mesh with boundary; without a threshold whole components go, and a closed
//! manifold mesh stays so.
//!
//! # References
//! - M. Kazhdan, H. Hoppe, "Screened Poisson Surface Reconstruction", ACM TOG 2013 (the
//!   trimming tool that ships with PoissonRecon).

use std::collections::HashMap;

use super::components::{triangle_area, ExactSum};
use super::DENSITY;
use crate::core::{FaceList, PolyMesh};
use crate::error::{Error, Result};
use crate::mesh::split::split_nonmanifold;

/// Options of [`trim`] (and of the chunked `components` trim, which gives the same mesh).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrimOptions {
    /// Minimum density of a kept triangle's corners; `None` keeps every triangle (only
    /// whole components are then dropped, and the mesh stays closed).
    pub threshold: Option<f64>,
    /// Components with less than this fraction of the kept area are dropped (islands).
    pub min_island: f64,
    /// Components with less than this fraction of the largest component's area are dropped
    /// (the small closed "bubbles" of sparse regions).
    pub min_component: f64,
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
    /// Further components dropped as small against the largest.
    pub small_components: usize,
    /// Triangles in those.
    pub small_component_faces: usize,
}

/// Trims `mesh` (triangles, with a `density` extra when `options.threshold` is given) in
/// place.
///
/// # Errors
/// `Error::InvalidArgument` when a threshold is given and the mesh has no `density`
/// property, or a face is not a triangle.
pub fn trim(mesh: &mut PolyMesh, options: &TrimOptions) -> Result<TrimReport> {
    let density = match options.threshold {
        Some(_) => {
            let column = mesh
                .schema
                .extras
                .iter()
                .position(|(name, _)| name == DENSITY)
                .ok_or_else(|| Error::InvalidArgument("the mesh has no density property".into()))?;
            Some(&mesh.vertices.extras[column])
        }
        None => None,
    };
    let mut triangles = Vec::with_capacity(mesh.faces.len());
    for (f, face) in mesh.faces.iter().enumerate() {
        let t = <[u32; 3]>::try_from(face).map_err(|_| {
            Error::InvalidArgument(format!("face {f} has {} corners, not 3", face.len()))
        })?;
        triangles.push(t);
    }
    let dense = |t: &[u32; 3]| match (density, options.threshold) {
        (Some(density), Some(threshold)) => t
            .iter()
            .all(|&v| density.get(v as usize).is_some_and(|&d| d >= threshold)),
        _ => true,
    };
    let before = triangles.len();
    triangles.retain(dense);
    let mut report = TrimReport {
        low_density_faces: before - triangles.len(),
        ..TrimReport::default()
    };
    let positions = &mesh.vertices.positions;
    let component = components(&triangles, positions.len());
    // Exact sums, so that the decisions do not depend on the order of the triangles.
    let mut sums: HashMap<u32, ExactSum> = HashMap::new();
    let mut faces: HashMap<u32, usize> = HashMap::new();
    let mut total = ExactSum::default();
    for (t, &c) in triangles.iter().zip(&component) {
        let a = triangle_area(t.map(|v| positions[v as usize]));
        sums.entry(c).or_default().add(a);
        *faces.entry(c).or_default() += 1;
        total.add(a);
    }
    let total = total.value();
    let area: HashMap<u32, f64> = sums.iter().map(|(&c, s)| (c, s.value())).collect();
    let largest = area.values().copied().fold(0.0, f64::max);
    let mut labels: Vec<u32> = area.keys().copied().collect();
    labels.sort_unstable();
    let mut dropped: HashMap<u32, bool> = HashMap::new();
    for c in labels {
        let drop = if area[&c] < options.min_island * total {
            report.islands += 1;
            report.island_faces += faces[&c];
            true
        } else if area[&c] < options.min_component * largest {
            report.small_components += 1;
            report.small_component_faces += faces[&c];
            true
        } else {
            false
        };
        dropped.insert(c, drop);
    }
    let kept: Vec<[u32; 3]> = triangles
        .iter()
        .zip(&component)
        .filter(|(_, c)| !dropped[c])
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
