//! One-dimensional B-splines of degree 1 and 2 centred on octree cells, their boundary
//! variants, and exact integrals of products of two of them (or of their derivatives) at any
//! two levels.
//!
//! The basis function of cell `i` at depth `d` (width `w = 2^-d`) is `β((x/w) − i − ½)`, where
//! `β` is the centred cardinal B-spline of the degree (support radius 1 for degree 1, 3/2 for
//! degree 2). A function whose support crosses the domain edge `0` or `1` adds its mirror
//! image there: `+` for Neumann (zero normal derivative), `−` for Dirichlet (zero value),
//! nothing for free boundaries. These spaces are nested across depths (Neumann, Dirichlet),
//! which is what the cascadic solver relies on.
//!
//! Integrals `∫₀¹ φ⁽ᵃ⁾_{c,i} φ⁽ᵇ⁾_{f,j}` are exact: the product is a piecewise polynomial of
//! degree ≤ 4 whose pieces are the finer level's half cells, integrated by 3-point
//! Gauss–Legendre on each piece. Pairs away from the boundary depend only on the depth
//! difference and the offset `j − 2^(f−c)·i`, and come from precomputed tables; pairs touching
//! the boundary are integrated directly. This module knows nothing about octrees or samples.
//!
//! # References
//! - M. Kazhdan, M. Bolitho, H. Hoppe, "Poisson Surface Reconstruction", SGP 2006 (B-spline
//!   finite elements over an octree).
//! - M. Kazhdan, H. Hoppe, "Screened Poisson Surface Reconstruction", ACM TOG 2013 (degree-2
//!   elements, boundary conditions by reflection).

use serde::{Deserialize, Serialize};

/// Degree of the B-spline elements.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Degree {
    /// Piecewise-linear hats over two cells (8 functions meet at a point).
    Linear,
    /// Piecewise-quadratic splines over three cells (27 functions meet at a point).
    Quadratic,
}

impl Degree {
    /// The polynomial degree (1 or 2).
    pub fn order(self) -> u8 {
        match self {
            Degree::Linear => 1,
            Degree::Quadratic => 2,
        }
    }

    /// Half the support width, in cells.
    pub fn radius(self) -> f64 {
        match self {
            Degree::Linear => 1.0,
            Degree::Quadratic => 1.5,
        }
    }

    /// Two cells whose index difference (per axis) is a multiple of this never overlap, so it
    /// is the period of the Gauss–Seidel colouring.
    pub fn colour_period(self) -> u32 {
        match self {
            Degree::Linear => 2,
            Degree::Quadratic => 3,
        }
    }
}

/// How basis functions behave at the faces of the unit cube.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Boundary {
    /// Zero normal derivative (even reflection).
    Neumann,
    /// Zero value (odd reflection).
    Dirichlet,
    /// No condition: functions are cut off at the faces.
    Free,
}

impl Boundary {
    fn mirror_sign(self) -> f64 {
        match self {
            Boundary::Neumann => 1.0,
            Boundary::Dirichlet => -1.0,
            Boundary::Free => 0.0,
        }
    }
}

/// The centred cardinal B-spline `β(t)` and its derivative.
pub fn cardinal(degree: Degree, t: f64) -> (f64, f64) {
    let a = t.abs();
    let sign = if t < 0.0 { -1.0 } else { 1.0 };
    match degree {
        Degree::Linear => {
            if a < 1.0 {
                (1.0 - a, -sign)
            } else {
                (0.0, 0.0)
            }
        }
        Degree::Quadratic => {
            if a < 0.5 {
                (0.75 - t * t, -2.0 * t)
            } else if a < 1.5 {
                let u = 1.5 - a;
                (0.5 * u * u, -sign * u)
            } else {
                (0.0, 0.0)
            }
        }
    }
}

/// The 1-D basis functions of one degree and boundary kind at every depth.
#[derive(Clone, Debug)]
pub struct Basis1d {
    /// The B-splines' degree.
    pub degree: Degree,
    /// The boundary condition at the unit cube's faces.
    pub boundary: Boundary,
}

impl Basis1d {
    /// True when the support of function `i` at `depth` crosses a face of the unit interval.
    pub fn touches_boundary(&self, depth: u8, i: i64) -> bool {
        let n = (1u64 << depth) as f64;
        let centre = i as f64 + 0.5;
        let r = self.degree.radius();
        centre - r < 0.0 || centre + r > n
    }

    /// Value and derivative of function `i` at `depth` at `x` (in the unit interval).
    pub fn eval(&self, depth: u8, i: i64, x: f64) -> (f64, f64) {
        let n = (1u64 << depth) as f64;
        let shift = i as f64 + 0.5;
        let (v, dv) = cardinal(self.degree, n * x - shift);
        let mut value = v;
        let mut slope = dv * n;
        let s = self.boundary.mirror_sign();
        if s != 0.0 && self.touches_boundary(depth, i) {
            let (v0, d0) = cardinal(self.degree, -n * x - shift);
            let (v1, d1) = cardinal(self.degree, n * (2.0 - x) - shift);
            value += s * (v0 + v1);
            slope -= s * n * (d0 + d1);
        }
        (value, slope)
    }
}

/// Gauss–Legendre nodes and weights on [0, 1] (3 points: exact for degree ≤ 5).
const GAUSS: [(f64, f64); 3] = [
    (0.112_701_665_379_258_3, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.887_298_334_620_741_7, 5.0 / 18.0),
];

/// Deepest level difference whose interior integrals are tabulated (deeper pairs, rare, are
/// integrated directly).
const MAX_TABLE_SPAN: u8 = 12;

/// Exact integrals of products of two 1-D basis functions (or derivatives) at any two depths.
#[derive(Clone, Debug)]
pub struct IntegralTables {
    basis: Basis1d,
    /// `spans[k]`: for depth difference `k`, the offsets `lo..` and for each offset the four
    /// unit integrals indexed by `2·(coarse derivative) + (fine derivative)`.
    spans: Vec<SpanTable>,
}

#[derive(Clone, Debug)]
struct SpanTable {
    lo: i64,
    values: Vec<[f64; 4]>,
}

impl IntegralTables {
    /// Tables for level differences up to `max_depth` (the tree's finest depth).
    pub fn new(basis: Basis1d, max_depth: u8) -> IntegralTables {
        let spans = (0..=max_depth.min(MAX_TABLE_SPAN))
            .map(|k| SpanTable::build(basis.degree, k))
            .collect();
        IntegralTables { basis, spans }
    }

    /// The basis these tables integrate.
    pub fn basis(&self) -> &Basis1d {
        &self.basis
    }

    /// `∫₀¹ φ⁽ᵃ⁾_{da,ia}(x) φ⁽ᵇ⁾_{db,ib}(x) dx`, with `a`, `b` the derivative orders (0 or 1).
    pub fn integral(&self, da: u8, ia: i64, a: u8, db: u8, ib: i64, b: u8) -> f64 {
        if da > db || (da == db && (ia, a) > (ib, b)) {
            return self.integral(db, ib, b, da, ia, a);
        }
        let k = db - da;
        if self.spans.get(usize::from(k)).is_none() {
            return self.direct(da, ia, a, db, ib, b);
        }
        let coarse_edge = self.basis.touches_boundary(da, ia);
        let fine_edge = self.basis.touches_boundary(db, ib);
        let table = |i: i64, j: i64| self.interior(da, k, j - (i << k), a, b).unwrap_or(0.0);
        match (coarse_edge, fine_edge) {
            (false, false) => table(ia, ib),
            // One function crosses a face, the other lies inside [0, 1]: the crossing one is a
            // plain B-spline plus its mirror images (indices −1−i and 2n−1−i), each a table
            // entry, and cutting the integral at the faces changes nothing.
            (true, false) => {
                let s = self.basis.boundary.mirror_sign();
                let n = 1i64 << da;
                let mut total = table(ia, ib);
                if s != 0.0 {
                    total += s * (table(-1 - ia, ib) + table(2 * n - 1 - ia, ib));
                }
                total
            }
            (false, true) => {
                let s = self.basis.boundary.mirror_sign();
                let n = 1i64 << db;
                let mut total = table(ia, ib);
                if s != 0.0 {
                    total += s * (table(ia, -1 - ib) + table(ia, 2 * n - 1 - ib));
                }
                total
            }
            (true, true) => self.direct(da, ia, a, db, ib, b),
        }
    }

    /// The integral between the interior coarse function `i` at depth `coarse` and the
    /// interior fine function `2^k·i + offset` at depth `coarse + k`, from the tables (`None`
    /// past the tabulated spans).
    pub fn interior(&self, coarse: u8, k: u8, offset: i64, a: u8, b: u8) -> Option<f64> {
        let table = self.spans.get(usize::from(k))?;
        let unit = table.get(offset, a, b);
        let wc = (-f64::from(coarse)).exp2();
        let scale_a = if a == 1 { 1.0 / wc } else { 1.0 };
        let scale_b = if b == 1 {
            (f64::from(k)).exp2() / wc
        } else {
            1.0
        };
        Some(wc * scale_a * scale_b * unit)
    }

    /// Integrates directly by Gauss–Legendre over the finer function's half cells.
    fn direct(&self, da: u8, ia: i64, a: u8, db: u8, ib: i64, b: u8) -> f64 {
        let r = self.basis.degree.radius();
        let wf = (-f64::from(db)).exp2();
        let lo = ((ib as f64 + 0.5 - r) * wf).max(0.0);
        let hi = ((ib as f64 + 0.5 + r) * wf).min(1.0);
        let step = wf * 0.5;
        let mut total = 0.0;
        let mut x0 = lo;
        while x0 < hi - 1e-15 {
            let x1 = (x0 + step).min(hi);
            let h = x1 - x0;
            for (t, w) in GAUSS {
                let x = x0 + t * h;
                let fa = pick(self.basis.eval(da, ia, x), a);
                let fb = pick(self.basis.eval(db, ib, x), b);
                total += w * h * fa * fb;
            }
            x0 = x1;
        }
        total
    }
}

fn pick((value, slope): (f64, f64), derivative: u8) -> f64 {
    if derivative == 0 {
        value
    } else {
        slope
    }
}

impl SpanTable {
    /// Unit integrals `∫ β⁽ᵃ⁾(u − ½) β⁽ᵇ⁾(2^k u − o − ½) du` over the real line.
    fn build(degree: Degree, k: u8) -> SpanTable {
        let s = 1i64 << k;
        let lo = -s - 2;
        let hi = 2 * s + 2;
        let r = degree.radius();
        let fine = (-f64::from(k)).exp2();
        let values = (lo..=hi)
            .map(|o| {
                let mut out = [0.0; 4];
                let start = (o as f64 + 0.5 - r) * fine;
                let pieces = (4.0 * r) as usize;
                let h = fine * 0.5;
                for piece in 0..pieces {
                    let u0 = start + piece as f64 * h;
                    for (t, w) in GAUSS {
                        let u = u0 + t * h;
                        let (cv, cd) = cardinal(degree, u - 0.5);
                        let (fv, fd) = cardinal(degree, (u / fine) - o as f64 - 0.5);
                        out[0] += w * h * cv * fv;
                        out[1] += w * h * cv * fd;
                        out[2] += w * h * cd * fv;
                        out[3] += w * h * cd * fd;
                    }
                }
                out
            })
            .collect();
        SpanTable { lo, values }
    }

    fn get(&self, offset: i64, a: u8, b: u8) -> f64 {
        let slot = offset - self.lo;
        if slot < 0 {
            return 0.0;
        }
        self.values
            .get(slot as usize)
            .map(|v| v[usize::from(2 * a + b)])
            .unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tables(degree: Degree, boundary: Boundary) -> IntegralTables {
        IntegralTables::new(Basis1d { degree, boundary }, 6)
    }

    /// Brute-force midpoint integration as an independent check.
    fn brute(t: &IntegralTables, da: u8, ia: i64, a: u8, db: u8, ib: i64, b: u8) -> f64 {
        let n = 200_000;
        let h = 1.0 / n as f64;
        (0..n)
            .map(|s| {
                let x = (s as f64 + 0.5) * h;
                pick(t.basis.eval(da, ia, x), a) * pick(t.basis.eval(db, ib, x), b) * h
            })
            .sum()
    }

    #[test]
    fn quadratic_cardinal_is_a_partition_of_unity_with_known_values() {
        for &t in &[-0.4, -0.1, 0.0, 0.3, 0.49] {
            let sum: f64 = (-2..=2)
                .map(|k| cardinal(Degree::Quadratic, t + k as f64).0)
                .sum();
            assert!((sum - 1.0).abs() < 1e-14);
        }
        assert_eq!(cardinal(Degree::Quadratic, 0.0).0, 0.75);
        assert_eq!(cardinal(Degree::Quadratic, 0.5).0, 0.5);
        assert_eq!(cardinal(Degree::Linear, 0.25).0, 0.75);
    }

    #[test]
    fn same_level_quadratic_mass_and_stiffness_match_closed_forms() {
        // ∫β₂² = 11/20, ∫β₂(t)β₂(t−1) = 13/60, ∫β₂(t)β₂(t−2) = 1/120 (cell width 1).
        let t = tables(Degree::Quadratic, Boundary::Neumann);
        let w = 1.0 / 16.0;
        assert!((t.integral(4, 5, 0, 4, 5, 0) / w - 11.0 / 20.0).abs() < 1e-12);
        assert!((t.integral(4, 5, 0, 4, 6, 0) / w - 13.0 / 60.0).abs() < 1e-12);
        assert!((t.integral(4, 5, 0, 4, 7, 0) / w - 1.0 / 120.0).abs() < 1e-12);
        assert_eq!(t.integral(4, 5, 0, 4, 8, 0), 0.0);
        // ∫β₂'² = 1, neighbours −1/3 and −1/6 (they sum to zero with the centre).
        assert!((t.integral(4, 5, 1, 4, 5, 1) * w - 1.0).abs() < 1e-12);
        assert!((t.integral(4, 5, 1, 4, 6, 1) * w + 1.0 / 3.0).abs() < 1e-12);
        assert!((t.integral(4, 5, 1, 4, 7, 1) * w + 1.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn tables_agree_with_brute_force_across_levels_and_boundaries() {
        for degree in [Degree::Linear, Degree::Quadratic] {
            for boundary in [Boundary::Neumann, Boundary::Dirichlet, Boundary::Free] {
                let t = tables(degree, boundary);
                for &(da, ia, db, ib) in &[
                    (2u8, 1i64, 4u8, 6i64),
                    (2, 0, 4, 1),
                    (3, 7, 5, 30),
                    (1, 0, 1, 1),
                    (0, 0, 3, 2),
                    (3, 4, 3, 5),
                ] {
                    for a in 0..2 {
                        for b in 0..2 {
                            let exact = t.integral(da, ia, a, db, ib, b);
                            let check = brute(&t, da, ia, a, db, ib, b);
                            let swapped = t.integral(db, ib, b, da, ia, a);
                            assert!(
                                (exact - check).abs() < 1e-6,
                                "{degree:?} {boundary:?} ({da},{ia},{a}) ({db},{ib},{b}): {exact} vs {check}"
                            );
                            assert_eq!(exact, swapped);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn neumann_root_function_is_constant_and_dirichlet_vanishes_at_faces() {
        let neumann = Basis1d {
            degree: Degree::Quadratic,
            boundary: Boundary::Neumann,
        };
        for &x in &[0.0, 0.2, 0.7, 1.0] {
            let (v, d) = neumann.eval(0, 0, x);
            assert!((v - 1.0).abs() < 1e-14 && d.abs() < 1e-14);
        }
        let dirichlet = Basis1d {
            degree: Degree::Quadratic,
            boundary: Boundary::Dirichlet,
        };
        assert!(dirichlet.eval(3, 0, 0.0).0.abs() < 1e-14);
        assert!(dirichlet.eval(3, 7, 1.0).0.abs() < 1e-14);
        let (_, slope) = neumann.eval(3, 0, 0.0);
        assert!(slope.abs() < 1e-12);
    }
}
