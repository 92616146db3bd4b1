//! What a job's points span, looked at before a fresh solve: points that all lie within a
//! finest cell of one position, or of one line, span no surface, and points within a finest
//! cell of one plane (any three points, a flat patch) enclose no volume; the closed mesh the
//! solver then gives is its extrapolation (a blob or a sheet), not a surface of the input. The
//! solve still runs; [`Job::solve`](super::Job::solve) warns, naming what is degenerate.
//!
//! The measure is the spread (standard deviation) of the store's unit-cube positions along
//! their principal axes, against the finest cell's size.

use crate::normals::fit::symmetric_eigen3;
use crate::octree::store::OctreeStore;

/// How many dimensions a cloud spans at its store's finest resolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spread {
    /// No point.
    Empty,
    /// Every point within about a finest cell of one position.
    Point,
    /// Every point within about a finest cell of one line.
    Line,
    /// Every point within about a finest cell of one plane (three points always are).
    Plane,
    /// More than a plane: a closed surface can be found.
    Surface,
}

/// The spread of `positions` (unit cube) at cells of side `cell`.
pub fn spread_of(positions: &[[f32; 3]], cell: f64) -> Spread {
    let Some(first) = positions.first() else {
        return Spread::Empty;
    };
    // Moments about the first point, which keeps the sums small for a tight cloud.
    let origin = first.map(f64::from);
    let mut sum = [0.0f64; 3];
    let mut products = [[0.0f64; 3]; 3];
    for p in positions {
        let d = [
            f64::from(p[0]) - origin[0],
            f64::from(p[1]) - origin[1],
            f64::from(p[2]) - origin[2],
        ];
        for i in 0..3 {
            sum[i] += d[i];
            for j in 0..3 {
                products[i][j] += d[i] * d[j];
            }
        }
    }
    let n = positions.len() as f64;
    let mut covariance = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            covariance[i][j] = products[i][j] / n - sum[i] / n * (sum[j] / n);
        }
    }
    let (values, _) = symmetric_eigen3(covariance);
    let deviation = |v: f64| v.max(0.0).sqrt();
    let within = cell / 2.0;
    if deviation(values[2]) < within {
        Spread::Point
    } else if deviation(values[1]) < within {
        Spread::Line
    } else if deviation(values[0]) < within {
        Spread::Plane
    } else {
        Spread::Surface
    }
}

/// The spread of a store's points at its finest depth.
pub fn spread(store: &OctreeStore) -> Spread {
    let cell = 1.0 / f64::from(1u32 << store.depth());
    spread_of(store.positions(), cell)
}

/// What to warn about a cloud of `count` points of spread `spread`, if anything.
pub fn degenerate_warning(spread: Spread, count: u64, depth: u8) -> Option<String> {
    let (what, span) = match spread {
        Spread::Surface | Spread::Empty => return None,
        Spread::Point => (
            "lie within a finest cell of one position",
            "span no surface",
        ),
        Spread::Line => ("lie within a finest cell of one line", "span no surface"),
        Spread::Plane => ("lie within a finest cell of one plane", "enclose no volume"),
    };
    let (points, they) = match count {
        1 => ("usable point".to_string(), "it"),
        _ => (format!("{count} usable points"), "they"),
    };
    let span = if count == 1 {
        span.replacen("span", "spans", 1)
    } else {
        span.to_string()
    };
    let what = if count == 1 {
        what.replacen("lie", "lies", 1)
    } else {
        what.to_string()
    };
    Some(format!(
        "the {points} {what} at depth {depth}: {they} {span}, and the mesh will be the \
         solver's extrapolation (a blob or a sheet), not a surface of the input"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_lines_and_planes_are_told_apart_at_the_cell_size() {
        let cell = 1.0 / 32.0;
        let at = |p: [f64; 3]| p.map(|c| c as f32);
        let one = vec![at([0.5, 0.5, 0.5]); 1000];
        assert_eq!(spread_of(&one, cell), Spread::Point);
        let line: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                at([
                    0.1 + 0.8 * f64::from(i) / 500.0,
                    0.2 + 0.6 * f64::from(i) / 500.0,
                    0.3,
                ])
            })
            .collect();
        assert_eq!(spread_of(&line, cell), Spread::Line);
        let plane: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                at([
                    0.2 + 0.03 * f64::from(i % 20),
                    0.2 + 0.03 * f64::from(i / 20),
                    0.5,
                ])
            })
            .collect();
        assert_eq!(spread_of(&plane, cell), Spread::Plane);
        let three = [
            at([0.1, 0.2, 0.3]),
            at([0.5, 0.5, 0.5]),
            at([0.9, 0.1, 0.4]),
        ];
        assert_eq!(spread_of(&three, cell), Spread::Plane);
        let mut slab = plane.clone();
        slab.extend(plane.iter().map(|p| [p[0], p[1], p[2] + 0.2]));
        assert_eq!(spread_of(&slab, cell), Spread::Surface);
        assert_eq!(spread_of(&[], cell), Spread::Empty);
        assert!(degenerate_warning(Spread::Line, 500, 5).is_some_and(|w| w.contains("one line")));
        assert!(degenerate_warning(Spread::Surface, 500, 5).is_none());
        assert!(
            degenerate_warning(Spread::Plane, 3, 5).is_some_and(|w| w.starts_with(
                "the 3 usable points lie within a finest cell of one plane at depth 5: \
                          they enclose no volume"
            ))
        );
        assert!(degenerate_warning(Spread::Point, 1, 5)
            .is_some_and(|w| w.starts_with("the usable point lies within a finest cell")));
    }
}
