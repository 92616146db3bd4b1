//! The Voronoi diagram as the dual of a Delaunay triangulation: one cell per distinct site,
//! its vertices the circumcentres of the triangles around the site in counter-clockwise
//! order, clipped to a rectangle.
//!
//! Cells of hull sites are unbounded: they are closed by the two rays along the
//! perpendicular bisectors of the hull edges at the site (plus a far point between them),
//! far enough away that clipping against the rectangle (Sutherland–Hodgman) gives exactly
//! the cell's part inside it. A triangulation without triangles (collinear sites) has cells
//! that are strips between parallel bisectors; those are cut from the rectangle directly.
//!
//! This module does not triangulate (see [`super::triangulation`]) and draws nothing.
//!
//! # References
//! - G. Voronoi, "Nouvelles applications des paramètres continus à la théorie des formes
//!   quadratiques", J. reine angew. Math. 134, 1908.
//! - I. E. Sutherland, G. W. Hodgman, "Reentrant polygon clipping", CACM 17(1), 1974.

use glam::DVec2;

use super::predicates::circumcentre;
use super::triangulation::Triangulation;
use crate::error::{Error, Result};

/// An axis-aligned rectangle that Voronoi cells are clipped to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    /// The lower corner.
    pub min: DVec2,
    /// The upper corner.
    pub max: DVec2,
}

impl Rect {
    /// The rectangle with these corners.
    ///
    /// # Errors
    /// `Error::InvalidArgument` when a coordinate is not finite or `min` is not strictly
    /// below `max` on both axes.
    pub fn new(min: DVec2, max: DVec2) -> Result<Rect> {
        if !min.is_finite() || !max.is_finite() || min.x >= max.x || min.y >= max.y {
            return Err(Error::InvalidArgument(format!(
                "a clipping rectangle needs finite corners with min < max, got {min} and {max}"
            )));
        }
        Ok(Rect { min, max })
    }

    /// The bounding box of `points` grown by `margin` times its larger side on every side
    /// (a unit square around a single point or an empty set).
    pub fn around(points: &[DVec2], margin: f64) -> Rect {
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for &p in points {
            lo = lo.min(p);
            hi = hi.max(p);
        }
        if points.is_empty() {
            (lo, hi) = (DVec2::ZERO, DVec2::ZERO);
        }
        let side = (hi - lo).max_element();
        let pad = margin.max(0.0) * side;
        let (mut min, mut max) = (lo - DVec2::splat(pad), hi + DVec2::splat(pad));
        // A flat set (or a single point) still needs a rectangle with area.
        let fallback = if side > 0.0 { 0.5 * side } else { 0.5 };
        for axis in 0..2 {
            if max[axis] <= min[axis] {
                min[axis] -= fallback;
                max[axis] += fallback;
            }
        }
        Rect { min, max }
    }

    /// Area.
    pub fn area(&self) -> f64 {
        let s = self.max - self.min;
        s.x * s.y
    }

    /// True when `p` is inside or on the border.
    pub fn contains(&self, p: DVec2) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// Corners counter-clockwise from `min`.
    pub fn corners(&self) -> [DVec2; 4] {
        [
            self.min,
            DVec2::new(self.max.x, self.min.y),
            self.max,
            DVec2::new(self.min.x, self.max.y),
        ]
    }
}

/// One site's cell.
#[derive(Clone, Debug, PartialEq)]
pub struct VoronoiCell {
    /// The site (a triangulation vertex).
    pub site: DVec2,
    /// Its index among the triangulation's vertices.
    pub vertex: usize,
    /// The cell inside the rectangle, counter-clockwise; empty when the cell misses it.
    pub polygon: Vec<DVec2>,
    /// True when the unclipped cell is bounded (the site is not on the convex hull).
    pub bounded: bool,
}

/// The cells of all distinct sites, in vertex order, clipped to `bounds`.
#[derive(Clone, Debug, PartialEq)]
pub struct VoronoiDiagram {
    /// One cell per site, in site order.
    pub cells: Vec<VoronoiCell>,
    /// The box the cells are clipped to.
    pub bounds: Rect,
}

/// The Voronoi diagram of `t`'s vertices, clipped to `bounds`.
pub fn voronoi(t: &Triangulation, bounds: Rect) -> VoronoiDiagram {
    let cells = if t.is_degenerate() {
        collinear_cells(t, bounds)
    } else {
        let fans = vertex_fans(t);
        (0..t.vertices().len())
            .map(|v| cell_of(t, v, fans[v], bounds))
            .collect()
    };
    VoronoiDiagram { cells, bounds }
}

/// For every vertex, a triangle and corner where it sits; for hull vertices the first
/// triangle counter-clockwise after the hull edge leaving the vertex.
fn vertex_fans(t: &Triangulation) -> Vec<(usize, usize)> {
    let mut fans = vec![(usize::MAX, 0); t.vertices().len()];
    for (i, tri) in t.triangles().iter().enumerate() {
        for (k, &v) in tri.iter().enumerate() {
            let hull_start = t.neighbour(i, (k + 2) % 3).is_none();
            let slot = &mut fans[v as usize];
            if slot.0 == usize::MAX || hull_start {
                *slot = (i, k);
            }
        }
    }
    fans
}

fn cell_of(
    t: &Triangulation,
    v: usize,
    (start, corner): (usize, usize),
    bounds: Rect,
) -> VoronoiCell {
    let p = t.vertices();
    let site = p[v];
    let mut centres = Vec::new();
    let (mut tri, mut k) = (start, corner);
    let bounded = loop {
        let corners = t.triangles()[tri].map(|i| p[i as usize]);
        centres.push(
            circumcentre(corners[0], corners[1], corners[2])
                .expect("Delaunay triangles are not degenerate"),
        );
        match t.neighbour(tri, (k + 1) % 3) {
            None => break false,
            Some(next) if next == start => break true,
            Some(next) => {
                k = t.triangles()[next]
                    .iter()
                    .position(|&i| i as usize == v)
                    .expect("the next triangle around a vertex contains it");
                tri = next;
            }
        }
    };
    let polygon = if bounded {
        centres
    } else {
        let first = t.triangles()[start];
        let w = p[first[(corner + 1) % 3] as usize];
        let last = t.triangles()[tri];
        let u = p[last[(k + 2) % 3] as usize];
        close_hull_cell(site, u, w, centres, bounds)
    };
    VoronoiCell {
        site,
        vertex: v,
        polygon: clean(clip_to_rect(polygon, bounds), bounds),
        bounded,
    }
}

/// Closes the cell of hull vertex `v` (hull edges `u -> v -> w`, circumcentres `centres`
/// counter-clockwise) with rays along the outward bisectors and a far point between them.
fn close_hull_cell(
    v: DVec2,
    u: DVec2,
    w: DVec2,
    mut centres: Vec<DVec2>,
    bounds: Rect,
) -> Vec<DVec2> {
    let right_normal = |d: DVec2| DVec2::new(d.y, -d.x).normalize_or_zero();
    let n_uv = right_normal(v - u);
    let n_vw = right_normal(w - v);
    // The outward bisector, from whichever of two equivalent formulas is well conditioned.
    let by_normals = n_uv + n_vw;
    let by_edges = -((u - v).normalize_or_zero() + (w - v).normalize_or_zero());
    let mid = if by_normals.length_squared() >= by_edges.length_squared() {
        by_normals
    } else {
        by_edges
    }
    .normalize_or_zero();
    let reach = bounds
        .corners()
        .iter()
        .chain(&centres)
        .map(|c| c.distance(v))
        .fold(0.0, f64::max);
    let far = 8.0 * reach + 1.0;
    let first = centres[0];
    let last = *centres.last().expect("a hull fan has a triangle");
    centres.extend([last + far * n_uv, v + far * mid, first + far * n_vw]);
    centres
}

/// Cells of collinear sites: the rectangle cut by the bisectors with the neighbours along
/// the line.
fn collinear_cells(t: &Triangulation, bounds: Rect) -> Vec<VoronoiCell> {
    let p = t.vertices();
    let Some(&origin) = p.first() else {
        return Vec::new();
    };
    let direction = p.iter().map(|&q| q - origin).fold(DVec2::ZERO, |best, d| {
        if d.length_squared() > best.length_squared() {
            d
        } else {
            best
        }
    });
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by(|&a, &b| {
        (p[a] - origin)
            .dot(direction)
            .total_cmp(&(p[b] - origin).dot(direction))
    });
    let mut cells: Vec<VoronoiCell> = Vec::with_capacity(p.len());
    for (rank, &v) in order.iter().enumerate() {
        let mut polygon = bounds.corners().to_vec();
        let neighbours = [rank.checked_sub(1), Some(rank + 1)];
        for other in neighbours
            .into_iter()
            .flatten()
            .filter_map(|r| order.get(r))
        {
            polygon = clip_closer_to(polygon, p[v], p[*other]);
        }
        cells.push(VoronoiCell {
            site: p[v],
            vertex: v,
            polygon: clean(polygon, bounds),
            bounded: false,
        });
    }
    cells.sort_by_key(|c| c.vertex);
    cells
}

/// Keeps the part of `polygon` at least as close to `site` as to `other`.
fn clip_closer_to(polygon: Vec<DVec2>, site: DVec2, other: DVec2) -> Vec<DVec2> {
    let normal = other - site;
    let offset = normal.dot((site + other) * 0.5);
    clip_half_plane(&polygon, normal, offset, None)
}

/// Sutherland–Hodgman against the four sides of `bounds`; points made on a side get that
/// side's coordinate exactly.
fn clip_to_rect(polygon: Vec<DVec2>, bounds: Rect) -> Vec<DVec2> {
    let sides = [
        (DVec2::new(-1.0, 0.0), -bounds.min.x, (0, bounds.min.x)),
        (DVec2::new(1.0, 0.0), bounds.max.x, (0, bounds.max.x)),
        (DVec2::new(0.0, -1.0), -bounds.min.y, (1, bounds.min.y)),
        (DVec2::new(0.0, 1.0), bounds.max.y, (1, bounds.max.y)),
    ];
    sides.iter().fold(polygon, |poly, &(n, c, snap)| {
        clip_half_plane(&poly, n, c, Some(snap))
    })
}

/// Keeps the part of `polygon` where `normal · x <= offset`. With `snap = (axis, value)`,
/// crossing points get exactly `value` on `axis` (for axis-aligned lines).
fn clip_half_plane(
    polygon: &[DVec2],
    normal: DVec2,
    offset: f64,
    snap: Option<(usize, f64)>,
) -> Vec<DVec2> {
    let mut out = Vec::with_capacity(polygon.len() + 2);
    let Some(&last) = polygon.last() else {
        return out;
    };
    let mut prev = last;
    let mut prev_d = normal.dot(prev) - offset;
    for &cur in polygon {
        let cur_d = normal.dot(cur) - offset;
        if (prev_d <= 0.0) != (cur_d <= 0.0) {
            let s = prev_d / (prev_d - cur_d);
            let mut crossing = prev + (cur - prev) * s;
            if let Some((axis, value)) = snap {
                crossing[axis] = value;
            }
            out.push(crossing);
        }
        if cur_d <= 0.0 {
            out.push(cur);
        }
        prev = cur;
        prev_d = cur_d;
    }
    out
}

/// Drops consecutive vertices closer than a tiny fraction of the rectangle's size (repeated
/// circumcentres of cocircular sites, clipping at corners); fewer than 3 left is empty.
fn clean(polygon: Vec<DVec2>, bounds: Rect) -> Vec<DVec2> {
    let tolerance = 1e-12 * (bounds.max - bounds.min).length();
    let mut out: Vec<DVec2> = Vec::with_capacity(polygon.len());
    for p in polygon {
        if out.last().map_or(true, |q| q.distance(p) > tolerance) {
            out.push(p);
        }
    }
    while out.len() > 1 && out[0].distance(out[out.len() - 1]) <= tolerance {
        out.pop();
    }
    if out.len() < 3 {
        out.clear();
    }
    out
}

/// Signed area of a polygon (positive when counter-clockwise).
pub fn polygon_area(polygon: &[DVec2]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| polygon[i].perp_dot(polygon[(i + 1) % n]))
        .sum::<f64>()
        * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delaunay::triangulate;

    #[test]
    fn square_sites_split_the_box_into_quarters() {
        let sites = [
            DVec2::new(1.0, 1.0),
            DVec2::new(3.0, 1.0),
            DVec2::new(3.0, 3.0),
            DVec2::new(1.0, 3.0),
        ];
        let t = triangulate(&sites).expect("finite");
        let bounds = Rect::new(DVec2::ZERO, DVec2::splat(4.0)).expect("valid");
        let d = voronoi(&t, bounds);
        for cell in &d.cells {
            assert!((polygon_area(&cell.polygon) - 4.0).abs() < 1e-9, "{cell:?}");
            assert!(!cell.bounded);
        }
    }

    #[test]
    fn collinear_sites_give_strips() {
        let sites = [
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(1.0, 0.0),
        ];
        let t = triangulate(&sites).expect("finite");
        let bounds = Rect::new(DVec2::new(-1.0, -1.0), DVec2::new(3.0, 1.0)).expect("valid");
        let d = voronoi(&t, bounds);
        let areas: Vec<f64> = d.cells.iter().map(|c| polygon_area(&c.polygon)).collect();
        assert_eq!(areas.len(), 3);
        for (area, expected) in areas.iter().zip([3.0, 3.0, 2.0]) {
            assert!((area - expected).abs() < 1e-12, "{areas:?}");
        }
    }

    #[test]
    fn bad_rectangle_is_rejected() {
        assert!(Rect::new(DVec2::ONE, DVec2::ZERO).is_err());
        assert!(Rect::new(DVec2::ZERO, DVec2::new(f64::NAN, 1.0)).is_err());
    }
}
