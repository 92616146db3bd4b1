//! χ at the centres of octree cells, fast: what extraction asks for at every leaf.
//!
//! The centre of a cell of depth `d` sits, inside the cell of any coarser level `l`, at one of
//! `2^(d−l)` dyadic offsets per axis, so the 1-D B-spline values of level `l` at it come from a
//! small table indexed by `(d − l, offset)` instead of being evaluated. The table entries are
//! the cardinal B-spline at the very same (exactly representable) arguments
//! `Basis1d::eval` forms, so the sum is [`Solution::value_in_node`]'s, bit for bit; functions
//! touching the unit cube's faces (mirror terms) and levels finer than the node are
//! evaluated as `value_in_node` does. This file only reads the solution (`Solution`,
//! `Hierarchy`); it does not change how χ is stored or solved.

use std::sync::OnceLock;

use glam::DVec3;

use crate::field::{FieldEvaluator, ImplicitField};
use crate::octree::leaf::{Leaf, LeafNode};
use crate::poisson::bspline::{cardinal, Basis1d, Boundary, Degree};
use crate::poisson::evaluate::Solution;
use crate::poisson::tree::{Ring27, NONE};

/// Deepest level difference tabulated (deeper ones, rare, are evaluated directly).
const MAX_TABLE_SPAN: u8 = 12;

/// `values[start[k] + r]`: the cardinal B-spline at the offsets `−1, 0, +1` from the cell of
/// level `l` holding the centre of its descendant at depth `l + k` with offset `r` (`0..2^k`)
/// along the axis.
struct CentreTable {
    start: Vec<usize>,
    values: Vec<[f64; 3]>,
}

impl CentreTable {
    fn new(degree: Degree) -> CentreTable {
        let mut start = Vec::new();
        let mut values = Vec::new();
        for k in 0..=MAX_TABLE_SPAN {
            start.push(values.len());
            let scale = 0.5f64.powi(i32::from(k));
            for r in 0..1u32 << k {
                // `n·x − shift` of `Basis1d::eval`, exactly: every term is a short dyadic.
                let t = (f64::from(r) + 0.5) * scale - 0.5;
                values.push([-1.0, 0.0, 1.0].map(|o: f64| cardinal(degree, t - o).0));
            }
        }
        CentreTable { start, values }
    }

    fn get(&self, k: u8, r: u32) -> &[f64; 3] {
        &self.values[self.start[usize::from(k)] + r as usize]
    }

    fn of(degree: Degree) -> &'static CentreTable {
        static LINEAR: OnceLock<CentreTable> = OnceLock::new();
        static QUADRATIC: OnceLock<CentreTable> = OnceLock::new();
        match degree {
            Degree::Linear => LINEAR.get_or_init(|| CentreTable::new(Degree::Linear)),
            Degree::Quadratic => QUADRATIC.get_or_init(|| CentreTable::new(Degree::Quadratic)),
        }
    }
}

/// Coarse levels (`≤ COARSE_LEVELS`) touch the faces nearly everywhere, so their 1-D values
/// at every cell centre of depth `≤ MAX_COARSE_CELL_DEPTH` are tabulated with
/// `Basis1d::eval` itself (mirror terms included).
const COARSE_LEVELS: u8 = 3;
const MAX_COARSE_CELL_DEPTH: u8 = 12;

/// `values[level][cell_depth][coordinate]`: the 1-D values of the level's functions
/// `cell − 1 ..= cell + 1` (zero outside the level) at the centre of that cell.
struct CoarseTable {
    values: Vec<Vec<Vec<[f64; 3]>>>,
}

impl CoarseTable {
    fn new(basis: &Basis1d) -> CoarseTable {
        let values = (0..=COARSE_LEVELS)
            .map(|l| {
                (0..=MAX_COARSE_CELL_DEPTH)
                    .map(|cd| {
                        if cd < l {
                            return Vec::new();
                        }
                        let scale = 0.5f64.powi(i32::from(cd));
                        (0..1u32 << cd)
                            .map(|c| {
                                let x = (f64::from(c) + 0.5) * scale;
                                evaluated_axis(basis, l, i64::from(c >> (cd - l)), x)
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        CoarseTable { values }
    }

    fn get(&self, level: u8, cell_depth: u8, coordinate: u32) -> Option<&[f64; 3]> {
        self.values
            .get(usize::from(level))?
            .get(usize::from(cell_depth))?
            .get(coordinate as usize)
    }

    /// The table of `basis` (built once per degree and boundary; `None` for none other).
    fn of(basis: &Basis1d) -> Option<&'static CoarseTable> {
        static TABLES: [OnceLock<CoarseTable>; 6] = [const { OnceLock::new() }; 6];
        let degree = match basis.degree {
            Degree::Linear => 0,
            Degree::Quadratic => 1,
        };
        let boundary = match basis.boundary {
            Boundary::Neumann => 0,
            Boundary::Dirichlet => 1,
            Boundary::Free => 2,
        };
        let slot = TABLES.get(3 * degree + boundary)?;
        Some(slot.get_or_init(|| CoarseTable::new(basis)))
    }
}

impl Solution {
    /// χ at the centre of the cell `coords` of depth `cell_depth`, a point inside node `node`
    /// of level `depth ≤ cell_depth` (its store index): exactly
    /// `value_in_node(depth, node, centre)`, faster.
    ///
    /// # Panics
    /// When `depth` is deeper than `cell_depth` or the tree, or `node` is not a node of it.
    pub fn value_at_cell_centre(
        &self,
        cell_depth: u8,
        coords: [u32; 3],
        depth: u8,
        node: u32,
    ) -> f64 {
        assert!(
            depth <= cell_depth,
            "node depth {depth} below the cell's {cell_depth}"
        );
        let p = cell_centre(cell_depth, coords);
        let chain = self.tree.ancestor_chain(depth, node);
        let mut value = 0.0;
        for d in 0..=depth {
            self.add_level_at_centre(d, chain[usize::from(d)], cell_depth, coords, &mut value);
        }
        self.add_finer_levels(depth, node, p, &mut value);
        value
    }

    /// Adds level `d`'s functions around node `node` of that level at the centre of the cell
    /// `coords` of depth `cell_depth ≥ d`, which the node holds (`value_at_cell_centre`'s
    /// terms for that level, in its order).
    fn add_level_at_centre(
        &self,
        d: u8,
        node: u32,
        cell_depth: u8,
        coords: [u32; 3],
        value: &mut f64,
    ) {
        let ring = self.tree.ring(d, node);
        self.add_ring_at_centre(d, &ring, cell_depth, coords, value);
    }

    /// [`Solution::add_level_at_centre`] with the node's ring given.
    fn add_ring_at_centre(
        &self,
        d: u8,
        ring: &Ring27,
        cell_depth: u8,
        coords: [u32; 3],
        value: &mut f64,
    ) {
        let basis = self.elements.basis();
        let table = CentreTable::of(basis.degree);
        let coarse = CoarseTable::of(basis);
        let k = cell_depth - d;
        let size = 1i64 << d;
        let axis: [[f64; 3]; 3] = std::array::from_fn(|a| {
            let cell = i64::from(coords[a] >> k);
            // Functions `cell − 1 ..= cell + 1` all away from the faces: with supports of
            // radius ≤ 3/2 cells only a level's first and last functions touch one.
            let interior = k <= MAX_TABLE_SPAN && cell >= 2 && cell + 3 <= size;
            debug_assert!(
                !interior
                    || !(basis.touches_boundary(d, cell - 1)
                        || basis.touches_boundary(d, cell + 1))
            );
            if interior {
                *table.get(k, coords[a] & ((1u32 << k) - 1))
            } else if let Some(values) = coarse.and_then(|t| t.get(d, cell_depth, coords[a])) {
                *values
            } else {
                let scale = 0.5f64.powi(i32::from(cell_depth));
                evaluated_axis(basis, d, cell, (f64::from(coords[a]) + 0.5) * scale)
            }
        });
        add_ring(&self.coefficients[usize::from(d)], ring, &axis, value);
    }

    /// χ at any point `p` inside node `node` of level `depth`: exactly
    /// [`Solution::value_in_node`], with the interior B-splines evaluated inline.
    ///
    /// # Panics
    /// When `depth` is deeper than the tree or `node` is not a node of it.
    pub fn value_in_node_fast(&self, depth: u8, node: u32, p: [f64; 3]) -> f64 {
        let chain = self.tree.ancestor_chain(depth, node);
        let mut value = 0.0;
        for d in 0..=depth {
            let ring = &self.tree.ring(d, chain[usize::from(d)]);
            let axis = self.axis_values(d, p);
            add_ring(&self.coefficients[usize::from(d)], ring, &axis, &mut value);
        }
        self.add_finer_levels(depth, node, p, &mut value);
        value
    }

    /// The 1-D values at `p` of level `d`'s functions `cell − 1 ..= cell + 1` per axis
    /// (`cell` the level's cell holding `p`, as `value_in_node` finds it), with
    /// `Basis1d::eval`'s arithmetic: the same bits.
    fn axis_values(&self, d: u8, p: [f64; 3]) -> [[f64; 3]; 3] {
        let basis = self.elements.basis();
        let size = (1u64 << d) as f64;
        let n = 1i64 << d;
        std::array::from_fn(|a| {
            let cell = (p[a] * size).floor().clamp(0.0, size - 1.0) as i64;
            if cell >= 2 && cell + 3 <= n {
                // Interior functions: `eval` is the cardinal B-spline at `n·x − (i + ½)`.
                let nx = size * p[a];
                std::array::from_fn(|o| {
                    let i = cell + o as i64 - 1;
                    cardinal(basis.degree, nx - (i as f64 + 0.5)).0
                })
            } else {
                evaluated_axis(basis, d, cell, p[a])
            }
        })
    }

    /// Adds the levels finer than `depth` whose functions reach `p` (neighbours' children),
    /// as `value_in_node` walks them: rings derived from the parent's, stopping at the first
    /// empty one.
    fn add_finer_levels(&self, depth: u8, node: u32, p: [f64; 3], value: &mut f64) {
        self.add_finer_levels_from(depth, self.tree.ring(depth, node), p, value);
    }

    /// [`Solution::add_finer_levels`] from the node's ring.
    fn add_finer_levels_from(&self, depth: u8, mut ring: Ring27, p: [f64; 3], value: &mut f64) {
        for d in depth + 1..=self.tree.depth() {
            // No node of the ring has a child: the next ring is empty (the common case, a
            // leaf among leaves), known without deriving it.
            let above = self.tree.level(d - 1);
            if ring
                .iter()
                .all(|&q| q == NONE || above.child_mask[q as usize] == 0)
            {
                break;
            }
            let size = (1u64 << d) as f64;
            let cell = p.map(|c| (c * size).floor().clamp(0.0, size - 1.0) as i64);
            ring = self.finer_ring(d, cell, &ring);
            if ring.iter().all(|&q| q == NONE) {
                break;
            }
            let axis = self.axis_values(d, p);
            add_ring(&self.coefficients[usize::from(d)], &ring, &axis, value);
        }
    }
}

/// The centre of the cell `coords` of depth `cell_depth` (exact: short dyadics).
fn cell_centre(cell_depth: u8, coords: [u32; 3]) -> [f64; 3] {
    let scale = 0.5f64.powi(i32::from(cell_depth));
    coords.map(|c| (f64::from(c) + 0.5) * scale)
}

impl Solution {
    /// The 3×3×3 ring at level `d ≥ 1` around `cell` (which need not be a node) from the
    /// ring around its parent cell (`Hierarchy::ring_below`).
    fn finer_ring(&self, d: u8, cell: [i64; 3], parent_ring: &Ring27) -> Ring27 {
        self.tree.ring_below(d, cell, parent_ring)
    }
}

/// Adds `Σ x[q]·(bx·by·bz)` over the ring, term by term in ring order (x fastest) and with
/// the products formed as `Elements::ring_values_only` forms them, so the bits are the same.
fn add_ring(x: &[f64], ring: &Ring27, axis: &[[f64; 3]; 3], value: &mut f64) {
    let mut slot = 0;
    for &bz in &axis[2] {
        for &by in &axis[1] {
            for &bx in &axis[0] {
                let q = ring[slot];
                if q != NONE {
                    *value += x[q as usize] * (bx * by * bz);
                }
                slot += 1;
            }
        }
    }
}

/// The 1-D values at `x` of level `d`'s functions `cell − 1 ..= cell + 1` by
/// `Basis1d::eval` (boundary and mirror terms included; zero outside the level).
fn evaluated_axis(basis: &Basis1d, d: u8, cell: i64, x: f64) -> [f64; 3] {
    let n = 1i64 << d;
    std::array::from_fn(|o| {
        let i = cell + o as i64 - 1;
        if (0..n).contains(&i) {
            basis.eval(d, i, x).0
        } else {
            0.0
        }
    })
}

/// A triquadratic in a cell's local coordinates `(u, v, w) ∈ [0, 1]³`: entry
/// `kx + 3·ky + 9·kz` is the coefficient of `u^kx · v^ky · w^kz`.
type Triquadratic = [f64; 27];

/// Slots per level of [`CentreEvaluator`]'s cache (direct-mapped by node index).
const POLY_CACHE_SLOTS: usize = 256;

/// Slots per level of [`CentreEvaluator`]'s cache of derived rings (direct-mapped by node
/// index): the eight children of a node, and the leaves of a chunk, share their parents'.
const RING_CACHE_SLOTS: usize = 512;

/// χ at many cell centres, with the coarse levels summed once per node as a polynomial.
///
/// With quadratic B-splines every function is one quadratic per axis inside each cell of
/// its level (the knots are the cell faces, the mirror terms reflect faces onto faces), so
/// the sum of the levels `0..=l` inside a node of level `l` is one triquadratic. It is built
/// from the parent's (restricted to the child's octant) plus the node's own level, and
/// cached per node; a cell's centre then costs one Horner evaluation of its node's
/// parent's polynomial, the node's own level term by term and the finer levels as
/// [`Solution::value_at_cell_centre`] adds them. A node's polynomial depends on the node
/// alone (always built the same way from the root down), never on the cache's state, so
/// a cell's value is the same whoever asks and in whatever order. It is not
/// `value_in_node`'s sum bit for bit (the order of the terms differs), but equal to it within
/// a few ulps of the terms' magnitudes (tested). Linear B-splines (knots at cell centres)
/// are evaluated by `value_at_cell_centre`.
pub struct CentreEvaluator<'s> {
    solution: &'s Solution,
    /// `cache[level][node % POLY_CACHE_SLOTS]`: a node and its polynomial (`NONE`: empty).
    cache: Vec<Vec<(u32, Triquadratic)>>,
    /// `rings[level][node % RING_CACHE_SLOTS]`: a node and its ring, for the levels whose
    /// rings are derived on demand (`Hierarchy::ring` derives a node's from its parent's,
    /// and that one from its parent's, up to a level that stores them: at depth 12 under the
    /// default budget that chain was derived twice per leaf and was a fifth of the
    /// extraction's time). The same rings as `Hierarchy::ring`'s, whatever the cache holds.
    rings: Vec<Vec<(u32, Ring27)>>,
}

impl Solution {
    /// An evaluator of χ at cell centres, one per thread: each node's coarse levels as one
    /// cached polynomial (see this module's docs), the sum `value_in_node` gives bit for bit.
    pub fn centre_evaluator(&self) -> CentreEvaluator<'_> {
        CentreEvaluator {
            solution: self,
            cache: Vec::new(),
            rings: Vec::new(),
        }
    }
}

impl CentreEvaluator<'_> {
    /// χ at the centre of the cell `coords` of depth `cell_depth`, a point inside node
    /// `node` of level `depth ≤ cell_depth` (see the type's docs for the bits).
    ///
    /// # Panics
    /// When `depth` is deeper than `cell_depth` or the tree, or `node` is not a node of it.
    pub fn value(&mut self, cell_depth: u8, coords: [u32; 3], depth: u8, node: u32) -> f64 {
        let solution = self.solution;
        if depth == 0 || solution.elements.basis().degree != Degree::Quadratic {
            return solution.value_at_cell_centre(cell_depth, coords, depth, node);
        }
        assert!(
            depth <= cell_depth,
            "node depth {depth} below the cell's {cell_depth}"
        );
        let parent = solution.tree.level(depth).parent[node as usize];
        let poly = self.polynomial(depth - 1, parent);
        // Local coordinates of the centre in the parent's cell: short dyadics, exact.
        let k = cell_depth - (depth - 1);
        let scale = 0.5f64.powi(i32::from(k));
        let uvw = coords.map(|c| (f64::from(c & ((1u32 << k) - 1)) + 0.5) * scale);
        let mut value = horner(&poly, uvw);
        let ring = self.ring(depth, node);
        solution.add_ring_at_centre(depth, &ring, cell_depth, coords, &mut value);
        solution.add_finer_levels_from(depth, ring, cell_centre(cell_depth, coords), &mut value);
        value
    }

    /// The 3×3×3 ring of node `node` of level `depth`: `Hierarchy::ring`'s, with derived
    /// rings (and their parents') cached.
    fn ring(&mut self, depth: u8, node: u32) -> Ring27 {
        let tree = &self.solution.tree;
        if depth == 0 || tree.stores_rings(depth) {
            return tree.ring(depth, node);
        }
        if self.rings.len() <= usize::from(depth) {
            self.rings.resize(
                usize::from(depth) + 1,
                vec![(NONE, [NONE; 27]); RING_CACHE_SLOTS],
            );
        }
        let slot = node as usize % RING_CACHE_SLOTS;
        let cached = &self.rings[usize::from(depth)][slot];
        if cached.0 == node {
            return cached.1;
        }
        let level = tree.level(depth);
        let parent_ring = self.ring(depth - 1, level.parent[node as usize]);
        let cell = level.coords[node as usize].map(i64::from);
        let ring = tree.ring_below(depth, cell, &parent_ring);
        self.rings[usize::from(depth)][slot] = (node, ring);
        ring
    }

    /// χ at any point `p` inside node `node` of level `depth`, as [`CentreEvaluator::value`]
    /// sums it (the parent's polynomial, the node's level, the finer levels): within
    /// rounding of [`Solution::value_in_node`].
    ///
    /// # Panics
    /// When `depth` is deeper than the tree or `node` is not a node of it.
    pub fn value_at(&mut self, depth: u8, node: u32, p: [f64; 3]) -> f64 {
        let solution = self.solution;
        if depth == 0 || solution.elements.basis().degree != Degree::Quadratic {
            return solution.value_in_node_fast(depth, node, p);
        }
        let parent = solution.tree.level(depth).parent[node as usize];
        let poly = self.polynomial(depth - 1, parent);
        let size = (1u64 << (depth - 1)) as f64;
        let cell = solution.tree.level(depth - 1).coords[parent as usize];
        let uvw: [f64; 3] = std::array::from_fn(|a| p[a] * size - f64::from(cell[a]));
        let mut value = horner(&poly, uvw);
        let ring = self.ring(depth, node);
        let axis = solution.axis_values(depth, p);
        add_ring(
            &solution.coefficients[usize::from(depth)],
            &ring,
            &axis,
            &mut value,
        );
        solution.add_finer_levels_from(depth, ring, p, &mut value);
        value
    }

    /// The sum of levels `0..=level` inside node `node` of `level` (see the type's docs).
    fn polynomial(&mut self, level: u8, node: u32) -> Triquadratic {
        let solution = self.solution;
        if self.cache.len() <= usize::from(level) {
            self.cache.resize(
                usize::from(level) + 1,
                vec![(NONE, [0.0; 27]); POLY_CACHE_SLOTS],
            );
        }
        let slot = node as usize % POLY_CACHE_SLOTS;
        let cached = &self.cache[usize::from(level)][slot];
        if cached.0 == node {
            return cached.1;
        }
        let ring = self.ring(level, node);
        let own = solution.level_polynomial(level, node, &ring);
        let poly = if level == 0 {
            own
        } else {
            let parent = solution.tree.level(level).parent[node as usize];
            let octant = solution.tree.level(level).coords[node as usize].map(|c| c & 1);
            let mut poly = restrict(self.polynomial(level - 1, parent), octant);
            for (p, o) in poly.iter_mut().zip(own) {
                *p += o;
            }
            poly
        };
        self.cache[usize::from(level)][slot] = (node, poly);
        poly
    }
}

impl Solution {
    /// Level `d`'s functions around node `node` of that level, as a triquadratic in the
    /// node's cell (quadratic B-splines only).
    fn level_polynomial(&self, d: u8, node: u32, ring: &Ring27) -> Triquadratic {
        let level = self.tree.level(d);
        let x = &self.coefficients[usize::from(d)];
        let cell = level.coords[node as usize];
        let basis = self.elements.basis();
        // Per axis, the quadratic of function `cell − 1 + o` in the cell.
        let rows: [[[f64; 3]; 3]; 3] = std::array::from_fn(|a| axis_quadratics(basis, d, cell[a]));
        let coefficient = |slot: usize| {
            let q = ring[slot];
            if q == NONE {
                0.0
            } else {
                x[q as usize]
            }
        };
        // Contract the 3×3×3 coefficients with the rows, axis by axis.
        let mut t1 = [0.0; 27];
        for oz in 0..3 {
            for oy in 0..3 {
                for (ox, row) in rows[0].iter().enumerate() {
                    let c = coefficient(ox + 3 * oy + 9 * oz);
                    if c == 0.0 {
                        continue;
                    }
                    for (kx, r) in row.iter().enumerate() {
                        t1[kx + 3 * oy + 9 * oz] += c * r;
                    }
                }
            }
        }
        let mut t2 = [0.0; 27];
        for oz in 0..3 {
            for oy in 0..3 {
                for ky in 0..3 {
                    let r = rows[1][oy][ky];
                    for kx in 0..3 {
                        t2[kx + 3 * ky + 9 * oz] += t1[kx + 3 * oy + 9 * oz] * r;
                    }
                }
            }
        }
        let mut poly = [0.0; 27];
        for oz in 0..3 {
            for kz in 0..3 {
                let r = rows[2][oz][kz];
                for j in 0..9 {
                    poly[j + 9 * kz] += t2[j + 9 * oz] * r;
                }
            }
        }
        poly
    }
}

/// The quadratics `[a0, a1, a2]` (`a0 + a1·u + a2·u²`, `u` local in the cell) of level `d`'s
/// functions `cell − 1 ..= cell + 1` inside the cell `cell` (zero outside the level).
fn axis_quadratics(basis: &Basis1d, d: u8, cell: u32) -> [[f64; 3]; 3] {
    let n = 1i64 << d;
    let cell = i64::from(cell);
    std::array::from_fn(|o| {
        let i = cell + o as i64 - 1;
        if !(0..n).contains(&i) {
            return [0.0; 3];
        }
        if !basis.touches_boundary(d, i) {
            // The cardinal quadratic B-spline's three pieces.
            return [[0.5, -1.0, 0.5], [0.5, 1.0, -1.0], [0.0, 0.0, 0.5]][o];
        }
        // A boundary function (mirror terms): its quadratic through three samples.
        let scale = 0.5f64.powi(i32::from(d));
        let at = |t: f64| basis.eval(d, i, (cell as f64 + t) * scale).0;
        let (f0, fh, f1) = (at(0.0), at(0.5), at(1.0));
        [f0, 4.0 * fh - 3.0 * f0 - f1, 2.0 * (f0 + f1) - 4.0 * fh]
    })
}

/// `poly` (in a parent cell) in the local coordinates of its child of octant `octant` (per
/// axis 0 or 1): `u_parent = (octant + u) / 2`.
fn restrict(mut poly: Triquadratic, octant: [u32; 3]) -> Triquadratic {
    for (a, &bit) in octant.iter().enumerate() {
        let stride = [1, 3, 9][a];
        for base in 0..27 {
            if (base / stride) % 3 != 0 {
                continue;
            }
            let (c0, c1, c2) = (poly[base], poly[base + stride], poly[base + 2 * stride]);
            if bit == 0 {
                poly[base + stride] = 0.5 * c1;
                poly[base + 2 * stride] = 0.25 * c2;
            } else {
                poly[base] = c0 + 0.5 * c1 + 0.25 * c2;
                poly[base + stride] = 0.5 * c1 + 0.5 * c2;
                poly[base + 2 * stride] = 0.25 * c2;
            }
        }
    }
    poly
}

/// The triquadratic at `(u, v, w)`.
fn horner(poly: &Triquadratic, [u, v, w]: [f64; 3]) -> f64 {
    let along_x = |j: usize| poly[j] + u * (poly[j + 1] + u * poly[j + 2]);
    let along_y = |kz: usize| {
        let q = |ky: usize| along_x(3 * ky + 9 * kz);
        q(0) + v * (q(1) + v * q(2))
    };
    along_y(0) + w * (along_y(1) + w * along_y(2))
}

/// What extraction asks (`dmc::ImplicitField::evaluator` of a `Solution`).
impl FieldEvaluator for CentreEvaluator<'_> {
    fn values_at_leaf_centres(&mut self, leaves: &[Leaf], nodes: &[LeafNode], out: &mut Vec<f64>) {
        out.extend(
            leaves.iter().zip(nodes).map(|(leaf, node)| {
                self.value(leaf.depth, leaf.key.coords(), node.depth, node.index)
            }),
        );
    }
    fn value_in_node(&mut self, depth: u8, node: u32, p: DVec3) -> f64 {
        self.value_at(depth, node, p.to_array())
    }
    fn value(&mut self, p: DVec3) -> f64 {
        self.solution.value(p.to_array())
    }
}

/// The screened Poisson solution as a field: χ is larger inside, so extract it with
/// `inside_below: false` at `Solution::iso_value()`.
impl ImplicitField for Solution {
    fn value(&self, p: DVec3) -> f64 {
        Solution::value(self, p.to_array())
    }
    fn gradient(&self, p: DVec3) -> DVec3 {
        DVec3::from_array(Solution::gradient(self, p.to_array()))
    }
    fn value_in_node(&self, depth: u8, node: u32, p: DVec3) -> f64 {
        Solution::value_in_node_fast(self, depth, node, p.to_array())
    }
    fn value_at_cell_centre(
        &self,
        cell_depth: u8,
        coords: [u32; 3],
        depth: u8,
        node: u32,
        _centre: DVec3,
    ) -> f64 {
        Solution::value_at_cell_centre(self, cell_depth, coords, depth, node)
    }
    /// [`Solution::centre_evaluator`] (the coarse levels as one polynomial per node).
    fn evaluator(&self) -> Box<dyn FieldEvaluator + '_> {
        Box::new(self.centre_evaluator())
    }
}
