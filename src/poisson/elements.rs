//! Tensor-product B-spline elements in 3-D: a node's function at a point (value, gradient),
//! and the exact integrals the system needs between two nodes at any two depths (stiffness
//! `∫∇Bᵢ·∇Bⱼ`, mass `∫BᵢBⱼ`, and the pairing `∫Bq ∂ₐBₙ` that turns a splatted vector field
//! into divergence constraints), each a product of three 1-D integrals from `bspline`.
//!
//! A node is named by its depth and integer cell coordinates; this module does not know
//! which nodes exist.

use crate::poisson::bspline::{Basis1d, IntegralTables};

/// The values at one point of the 27 functions of a depth around the point's cell (offsets
/// −1..=1, x fastest), kept as their three per-axis factors: a third of the bytes of the 27
/// products, which [`RingFactors::value`] forms in the order `Elements::ring_values` does,
/// so the bits are the same.
#[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct RingFactors {
    axis: [[f64; 3]; 3],
}

/// Per slot of a 27-ring, its offset index (0..3) along each axis.
const SLOT_AXES: [[usize; 3]; 27] = {
    let mut t = [[0; 3]; 27];
    let mut slot = 0;
    while slot < 27 {
        t[slot] = [slot % 3, (slot / 3) % 3, slot / 9];
        slot += 1;
    }
    t
};

impl RingFactors {
    /// The value of the function at ring slot `slot`.
    #[inline]
    pub(crate) fn value(&self, slot: usize) -> f64 {
        let [x, y, z] = SLOT_AXES[slot];
        self.axis[0][x] * self.axis[1][y] * self.axis[2][z]
    }
}

/// The 3-D elements of one degree and boundary.
#[derive(Clone, Debug)]
pub struct Elements {
    tables: IntegralTables,
    /// `axis_cache[d][k][r]`: the 1-D window between an interior node at depth `d` whose
    /// coordinate is `2^k·c + r` and the interior nodes `c − 2 ..= c + 2` at depth `d − k`.
    axis_cache: Vec<Vec<Vec<AxisWindow>>>,
    /// `coarse_cache[d][c][i·2^(d−c) + r]`: the 1-D window between the node at depth `d`
    /// with coordinate `i·2^(d−c) + r` and nodes `i − 2 ..= i + 2` at a coarse depth
    /// `c ≤ COARSE_CACHED_DEPTH`, where every node touches the boundary (exact, mirrors
    /// included). Built for `d ≤ COARSE_CACHE_MAX_DEPTH`.
    coarse_cache: Vec<Vec<Vec<AxisWindow>>>,
}

/// Coarse depths whose windows are all cached.
const COARSE_CACHED_DEPTH: u8 = 5;
/// Finest depth for which coarse windows are cached.
const COARSE_CACHE_MAX_DEPTH: u8 = 13;

/// One axis of a [`Window`]: the four integrals per offset and the overlapping range.
type AxisWindow = ([[f64; 4]; 5], i64, i64);

/// Deepest level difference kept in the window cache.
const MAX_CACHED_SPAN: u8 = 12;

fn i64s(c: [u32; 3]) -> [i64; 3] {
    [i64::from(c[0]), i64::from(c[1]), i64::from(c[2])]
}

/// The 1-D integrals between one node `a` and the 5×5×5 window of nodes `b` at offsets
/// `−2..=2` (per axis) from a centre cell, with the per-axis range of offsets that overlap.
/// Kinds: 0 `∫ab`, 1 `∫a'b'`, 2 `∫ab'`, 3 `∫a'b`.
#[derive(Clone, Copy, Debug)]
pub struct Window {
    /// Per axis, per offset (`−2..=2`), the four integrals by kind.
    pub values: [[[f64; 4]; 5]; 3],
    /// The lowest offset per axis whose node overlaps `a`.
    pub lo: [i64; 3],
    /// The highest such offset per axis.
    pub hi: [i64; 3],
}

impl Window {
    fn set_axis(&mut self, axis: usize, (values, lo, hi): AxisWindow) {
        self.values[axis] = values;
        self.lo[axis] = lo;
        self.hi[axis] = hi;
    }

    /// True when no node of the window overlaps `a`.
    pub fn is_empty(&self) -> bool {
        (0..3).any(|axis| self.lo[axis] > self.hi[axis])
    }

    /// `∫∇a·∇b` for the node at `offset` (each in −2..=2).
    pub fn stiffness(&self, offset: [i64; 3]) -> f64 {
        let [x, y, z] = self.entries(offset);
        x[1] * y[0] * z[0] + x[0] * y[1] * z[0] + x[0] * y[0] * z[1]
    }

    /// `(∫ a ∂ₓb, ∫ a ∂ᵧb, ∫ a ∂_z b)` for the node at `offset`.
    pub fn value_derivative(&self, offset: [i64; 3]) -> [f64; 3] {
        let [x, y, z] = self.entries(offset);
        [x[2] * y[0] * z[0], x[0] * y[2] * z[0], x[0] * y[0] * z[2]]
    }

    /// `(∫ ∂ₓa b, ∫ ∂ᵧa b, ∫ ∂_z a b)` for the node at `offset`.
    pub fn derivative_value(&self, offset: [i64; 3]) -> [f64; 3] {
        let [x, y, z] = self.entries(offset);
        [x[3] * y[0] * z[0], x[0] * y[3] * z[0], x[0] * y[0] * z[3]]
    }

    fn entries(&self, offset: [i64; 3]) -> [[f64; 4]; 3] {
        std::array::from_fn(|axis| self.values[axis][(offset[axis] + 2) as usize])
    }
}

impl Elements {
    /// The integrals between node `a` (depth `da`, cell `ca`) and the window of nodes at depth
    /// `db` around cell `centre`.
    pub fn window(&self, da: u8, ca: [u32; 3], db: u8, centre: [u32; 3]) -> Window {
        let t = &self.tables;
        let mut w = Window {
            values: [[[0.0; 4]; 5]; 3],
            lo: [3; 3],
            hi: [-3; 3],
        };
        let size = 1i64 << db;
        for axis in 0..3 {
            let a = i64::from(ca[axis]);
            let c = i64::from(centre[axis]);
            let k = da.saturating_sub(db);
            if da >= db && c >= 3 && c + 4 <= size {
                let r = a - (c << k);
                let cached = self
                    .axis_cache
                    .get(usize::from(da))
                    .and_then(|l| l.get(usize::from(k)))
                    .and_then(|l| usize::try_from(r).ok().and_then(|r| l.get(r)));
                if let Some(&entry) = cached {
                    w.set_axis(axis, entry);
                    continue;
                }
            }
            if da >= db && db <= COARSE_CACHED_DEPTH && (a >> k) == c {
                let cached = self
                    .coarse_cache
                    .get(usize::from(da))
                    .and_then(|l| l.get(usize::from(db)))
                    .and_then(|l| usize::try_from(a).ok().and_then(|a| l.get(a)));
                if let Some(&entry) = cached {
                    w.set_axis(axis, entry);
                    continue;
                }
            }
            w.set_axis(axis, axis_window_direct(t, da, a, db, c));
        }
        w
    }

    /// The 1-D integrals between `a` and `b`, `[∫ab, ∫a'b', ∫ab', ∫a'b]`.
    pub fn axis_integrals_1d(&self, da: u8, a: i64, db: u8, b: i64) -> [f64; 4] {
        let t = &self.tables;
        [
            t.integral(da, a, 0, db, b, 0),
            t.integral(da, a, 1, db, b, 1),
            t.integral(da, a, 0, db, b, 1),
            t.integral(da, a, 1, db, b, 0),
        ]
    }

    /// Values at `p` of the 27 nodes at `depth` around cell `centre` (offsets −1..=1, x
    /// fastest), and their gradients.
    pub fn ring_values(
        &self,
        depth: u8,
        centre: [u32; 3],
        p: [f64; 3],
    ) -> ([f64; 27], [[f64; 3]; 27]) {
        let b = self.basis();
        let size = 1i64 << depth;
        let mut axis_vals = [[(0.0, 0.0); 3]; 3];
        for axis in 0..3 {
            for o in -1..=1i64 {
                let i = i64::from(centre[axis]) + o;
                if (0..size).contains(&i) {
                    axis_vals[axis][(o + 1) as usize] = b.eval(depth, i, p[axis]);
                }
            }
        }
        let mut values = [0.0; 27];
        let mut gradients = [[0.0; 3]; 27];
        let mut slot = 0;
        for z in &axis_vals[2] {
            for y in &axis_vals[1] {
                for x in &axis_vals[0] {
                    values[slot] = x.0 * y.0 * z.0;
                    gradients[slot] = [x.1 * y.0 * z.0, x.0 * y.1 * z.0, x.0 * y.0 * z.1];
                    slot += 1;
                }
            }
        }
        (values, gradients)
    }

    /// Values at `p` of the 27 nodes at `depth` around cell `centre` (as
    /// [`Elements::ring_values`], without the gradients).
    pub fn ring_values_only(&self, depth: u8, centre: [u32; 3], p: [f64; 3]) -> [f64; 27] {
        let factors = self.ring_factors(depth, centre, p);
        std::array::from_fn(|slot| factors.value(slot))
    }

    /// The per-axis factors of [`Elements::ring_values_only`]: the values at `p` of the
    /// three functions per axis around cell `centre` at `depth`.
    pub(crate) fn ring_factors(&self, depth: u8, centre: [u32; 3], p: [f64; 3]) -> RingFactors {
        let b = self.basis();
        let size = 1i64 << depth;
        let mut axis = [[0.0; 3]; 3];
        for (a, values) in axis.iter_mut().enumerate() {
            for o in -1..=1i64 {
                let i = i64::from(centre[a]) + o;
                if (0..size).contains(&i) {
                    values[(o + 1) as usize] = b.eval(depth, i, p[a]).0;
                }
            }
        }
        RingFactors { axis }
    }

    /// Elements for trees up to `max_depth`.
    pub fn new(basis: Basis1d, max_depth: u8) -> Elements {
        let tables = IntegralTables::new(basis, max_depth);
        let axis_cache = (0..=max_depth)
            .map(|d| {
                (0..=d.min(MAX_CACHED_SPAN))
                    .map(|k| {
                        (0..1i64 << k)
                            .map(|r| interior_axis_window(&tables, d - k, k, r))
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let coarse_cache = (0..=max_depth.min(COARSE_CACHE_MAX_DEPTH))
            .map(|d| {
                (0..=d.min(COARSE_CACHED_DEPTH))
                    .map(|c| {
                        let k = d - c;
                        (0..1i64 << d)
                            .map(|a| axis_window_direct(&tables, d, a, c, a >> k))
                            .collect()
                    })
                    .collect()
            })
            .collect();
        Elements {
            tables,
            axis_cache,
            coarse_cache,
        }
    }

    /// The 1-D basis.
    pub fn basis(&self) -> &Basis1d {
        self.tables.basis()
    }

    /// `B(p)` for the node at `depth` with cell `cell`.
    pub fn value(&self, depth: u8, cell: [u32; 3], p: [f64; 3]) -> f64 {
        let c = i64s(cell);
        let b = self.basis();
        let mut v = 1.0;
        for axis in 0..3 {
            v *= b.eval(depth, c[axis], p[axis]).0;
            if v == 0.0 {
                return 0.0;
            }
        }
        v
    }

    /// `B(p)` and `∇B(p)`.
    pub fn value_gradient(&self, depth: u8, cell: [u32; 3], p: [f64; 3]) -> (f64, [f64; 3]) {
        let c = i64s(cell);
        let b = self.basis();
        let e: [(f64, f64); 3] = std::array::from_fn(|a| b.eval(depth, c[a], p[a]));
        let value = e[0].0 * e[1].0 * e[2].0;
        let gradient = [
            e[0].1 * e[1].0 * e[2].0,
            e[0].0 * e[1].1 * e[2].0,
            e[0].0 * e[1].0 * e[2].1,
        ];
        (value, gradient)
    }

    /// Per axis the 1-D mass and stiffness integrals between two nodes; `None` when the
    /// supports do not overlap.
    fn axis_integrals(&self, da: u8, ca: [u32; 3], db: u8, cb: [u32; 3]) -> Option<[[f64; 4]; 3]> {
        let (a, b) = (i64s(ca), i64s(cb));
        let mut out = [[0.0; 4]; 3];
        for axis in 0..3 {
            let t = &self.tables;
            let m = t.integral(da, a[axis], 0, db, b[axis], 0);
            let k = t.integral(da, a[axis], 1, db, b[axis], 1);
            if m == 0.0 && k == 0.0 {
                return None;
            }
            // [mass, stiffness, value(a)·derivative(b), derivative(a)·value(b)]
            out[axis] = [
                m,
                k,
                t.integral(da, a[axis], 0, db, b[axis], 1),
                t.integral(da, a[axis], 1, db, b[axis], 0),
            ];
        }
        Some(out)
    }

    /// `∫∇Ba·∇Bb` over the unit cube.
    pub fn stiffness(&self, da: u8, ca: [u32; 3], db: u8, cb: [u32; 3]) -> f64 {
        let (a, b) = (i64s(ca), i64s(cb));
        let t = &self.tables;
        let mut mass = [0.0; 3];
        let mut stiff = [0.0; 3];
        for axis in 0..3 {
            mass[axis] = t.integral(da, a[axis], 0, db, b[axis], 0);
            stiff[axis] = t.integral(da, a[axis], 1, db, b[axis], 1);
            if mass[axis] == 0.0 && stiff[axis] == 0.0 {
                return 0.0;
            }
        }
        stiff[0] * mass[1] * mass[2] + mass[0] * stiff[1] * mass[2] + mass[0] * mass[1] * stiff[2]
    }

    /// `∫BaBb` over the unit cube.
    pub fn mass(&self, da: u8, ca: [u32; 3], db: u8, cb: [u32; 3]) -> f64 {
        self.axis_integrals(da, ca, db, cb)
            .map_or(0.0, |i| i[0][0] * i[1][0] * i[2][0])
    }

    /// The vector `(∫ Bq ∂x Bn, ∫ Bq ∂y Bn, ∫ Bq ∂z Bn)`.
    pub fn value_gradient_pairing(&self, dq: u8, cq: [u32; 3], dn: u8, cn: [u32; 3]) -> [f64; 3] {
        match self.axis_integrals(dq, cq, dn, cn) {
            None => [0.0; 3],
            Some(i) => [
                i[0][2] * i[1][0] * i[2][0],
                i[0][0] * i[1][2] * i[2][0],
                i[0][0] * i[1][0] * i[2][2],
            ],
        }
    }
}

/// The axis window of node `a` at depth `da` against nodes `c − 2 ..= c + 2` at depth `db`,
/// each integral from `IntegralTables::integral` (boundaries included).
fn axis_window_direct(t: &IntegralTables, da: u8, a: i64, db: u8, c: i64) -> AxisWindow {
    let mut values = [[0.0; 4]; 5];
    let (mut lo, mut hi) = (3, -3);
    let size = 1i64 << db;
    for o in -2..=2i64 {
        let b = c + o;
        if !(0..size).contains(&b) {
            continue;
        }
        let m = t.integral(da, a, 0, db, b, 0);
        let k = t.integral(da, a, 1, db, b, 1);
        if m == 0.0 && k == 0.0 {
            continue;
        }
        values[(o + 2) as usize] = [
            m,
            k,
            t.integral(da, a, 0, db, b, 1),
            t.integral(da, a, 1, db, b, 0),
        ];
        lo = lo.min(o);
        hi = hi.max(o);
    }
    (values, lo, hi)
}

/// The axis window of an interior fine node `2^k·c + r` (depth `coarse + k`) against interior
/// coarse nodes `c − 2 ..= c + 2` (depth `coarse`).
fn interior_axis_window(tables: &IntegralTables, coarse: u8, k: u8, r: i64) -> AxisWindow {
    let mut values = [[0.0; 4]; 5];
    let (mut lo, mut hi) = (3, -3);
    let s = 1i64 << k;
    for o in -2..=2i64 {
        // Fine index minus 2^k times the coarse index.
        let offset = r - s * o;
        // Kinds relative to (a = fine, b = coarse): table arguments are (coarse, fine).
        let get = |cd: u8, fd: u8| tables.interior(coarse, k, offset, cd, fd).unwrap_or(0.0);
        let entry = [get(0, 0), get(1, 1), get(1, 0), get(0, 1)];
        if entry[0] != 0.0 || entry[1] != 0.0 {
            values[(o + 2) as usize] = entry;
            lo = lo.min(o);
            hi = hi.max(o);
        }
    }
    (values, lo, hi)
}

/// What an ancestor grid (`relax::AncestorField`) or a `prolong::DenseCoarse` grid holds and
/// how a node's row pairs with it: the splatted field with `∫ B_q ∇B_n` (divergence), or
/// coefficients with `∫ ∇B_n·∇B_q` (coarser-level correction).
pub(crate) trait Pairing: bytemuck::Pod + Default + PartialEq + Send + Sync {
    type Coefficient: Copy + Send + Sync;
    fn coefficient(window: &Window, offset: [i64; 3]) -> Self::Coefficient;
    fn is_zero(c: &Self::Coefficient) -> bool;
    fn dot(self, c: Self::Coefficient) -> f64;
    /// `a·x + b·y` (the prolongation's weights).
    fn combine(a: f64, x: Self, b: f64, y: Self) -> Self;
}

impl Pairing for [f64; 3] {
    type Coefficient = [f64; 3];
    #[inline]
    fn combine(a: f64, x: [f64; 3], b: f64, y: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| a * x[i] + b * y[i])
    }
    fn coefficient(window: &Window, offset: [i64; 3]) -> [f64; 3] {
        window.derivative_value(offset)
    }
    fn is_zero(c: &[f64; 3]) -> bool {
        *c == [0.0; 3]
    }
    #[inline]
    fn dot(self, g: [f64; 3]) -> f64 {
        self[0] * g[0] + self[1] * g[1] + self[2] * g[2]
    }
}

impl Pairing for f64 {
    type Coefficient = f64;
    #[inline]
    fn combine(a: f64, x: f64, b: f64, y: f64) -> f64 {
        a * x + b * y
    }
    fn coefficient(window: &Window, offset: [i64; 3]) -> f64 {
        window.stiffness(offset)
    }
    fn is_zero(c: &f64) -> bool {
        *c == 0.0
    }
    #[inline]
    fn dot(self, g: f64) -> f64 {
        self * g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poisson::bspline::{Boundary, Degree};

    #[test]
    fn cached_windows_match_direct_integrals() {
        for (degree, boundary) in [
            (Degree::Linear, Boundary::Neumann),
            (Degree::Quadratic, Boundary::Neumann),
            (Degree::Quadratic, Boundary::Dirichlet),
            (Degree::Linear, Boundary::Free),
        ] {
            let basis = Basis1d { degree, boundary };
            let el = Elements::new(basis, 6);
            for &(da, ca, db, cb) in &[
                (6u8, [20u32, 33, 41], 4u8, [5u32, 8, 10]),
                (5, [12, 13, 14], 5, [12, 13, 14]),
                (6, [1, 62, 30], 3, [0, 7, 3]),
                (4, [7, 8, 9], 1, [1, 1, 1]),
                (5, [0, 31, 17], 2, [0, 3, 2]),
                (2, [3, 0, 1], 0, [0, 0, 0]),
            ] {
                let w = el.window(da, ca, db, cb);
                for axis in 0..3 {
                    for o in -2..=2i64 {
                        let b = i64::from(cb[axis]) + o;
                        let expect = if (0..1i64 << db).contains(&b) {
                            el.axis_integrals_1d(da, i64::from(ca[axis]), db, b)
                        } else {
                            [0.0; 4]
                        };
                        let got = w.values[axis][(o + 2) as usize];
                        let in_range = o >= w.lo[axis] && o <= w.hi[axis];
                        if in_range {
                            for kind in 0..4 {
                                let scale = expect[1].abs().max(1.0);
                                assert!(
                                    (got[kind] - expect[kind]).abs() < 1e-12 * scale,
                                    "{degree:?} axis {axis} offset {o}: {got:?} vs {expect:?}"
                                );
                            }
                        } else {
                            assert!(expect[0] == 0.0 && expect[1] == 0.0);
                        }
                    }
                }
            }
        }
    }

    /// The screening samples keep per-axis factors; the values they give must be the bits
    /// of the 27 products `ring_values` forms (with its gradients), near faces too.
    #[test]
    fn ring_factors_give_the_bits_of_ring_values() {
        for boundary in [Boundary::Neumann, Boundary::Dirichlet] {
            let basis = Basis1d {
                degree: Degree::Quadratic,
                boundary,
            };
            let el = Elements::new(basis, 5);
            for (depth, centre, p) in [
                (5u8, [12u32, 13, 14], [0.39, 0.42, 0.46]),
                (5, [0, 31, 17], [0.01, 0.99, 0.55]),
                (3, [7, 0, 4], [0.93, 0.07, 0.51]),
            ] {
                let (values, _) = el.ring_values(depth, centre, p);
                let factors = el.ring_factors(depth, centre, p);
                for (slot, v) in values.iter().enumerate() {
                    assert_eq!(factors.value(slot).to_bits(), v.to_bits(), "slot {slot}");
                }
                assert!(values.iter().any(|&v| v != 0.0));
            }
        }
    }
}
