//! The coarse levels' solution as one dense grid of coefficients at a single depth, for the
//! far couplings of the cascade: the correction of a level's constraints for the levels well
//! above it and the coarser χ at its screening samples. One 27-node window at the grid's
//! depth replaces one window per coarse level.
//!
//! Degree-2 B-splines are refinable: a function of depth `d` is `¼, ¾, ¾, ¼` times the four
//! functions of depth `d + 1` under it (per axis). With Neumann or Dirichlet boundaries the
//! mirrored functions are refinable too (the mirror of the fine function outside a face is the
//! first one inside, with the mirror sign), so the sum of every level down to the grid's depth
//! *is* a function of that depth, exactly, and this module computes its coefficients on the
//! full grid. Degree-1 elements (centred on cells, so not nested) and free boundaries have no
//! such grid; the callers then sum level by level.
//!
//! The divergence's pull from the field splatted at the far coarse depths goes through the
//! same kind of grid, of vectors. Its push from the fine fields to the coarse levels goes the
//! other way, through the transpose: pairings with every function of one depth, restricted
//! to the coarser depths ([`DenseCoarse::restricted`]). This module owns the prolongation
//! and the restriction; it does not know the system or which levels are near.

use crate::poisson::bspline::{Basis1d, Boundary, Degree};
use crate::poisson::elements::{Pairing, Window};
use crate::poisson::scratch::MappedVec;
use crate::poisson::tree::Hierarchy;

/// Deepest depth of a [`DenseCoarse`] grid of scalars (`128³` coefficients, 16 MiB).
pub(crate) const MAX_DENSE_DEPTH: u8 = 7;
/// Deepest depth of a [`DenseCoarse`] grid of vectors (`64³` of them, 6 MiB).
pub(crate) const MAX_DENSE_VECTOR_DEPTH: u8 = 6;

/// `Σ_{c ≤ depth} f_c` (coefficients or field of every level) as values of every cell of
/// `depth`.
#[derive(Clone, Debug)]
pub(crate) struct DenseCoarse<V = f64> {
    depth: u8,
    side: i64,
    values: Vec<V>,
}

impl<V: Pairing> DenseCoarse<V> {
    /// The levels `0..=depth` of `levels` (per node of the tree, in its order; a missing or
    /// empty level adds nothing) summed into a grid at `depth`, or `None` when the basis is
    /// not nested (degree 1, free boundary).
    pub(crate) fn new(
        tree: &Hierarchy,
        basis: &Basis1d,
        levels: &[MappedVec<V>],
        depth: u8,
    ) -> Option<DenseCoarse<V>> {
        let sign = mirror_sign(basis)?;
        if depth > tree.depth() {
            return None;
        }
        let mut grid = DenseCoarse {
            depth: 0,
            side: 1,
            values: vec![V::default()],
        };
        for d in 0..=depth {
            if d > 0 {
                grid = grid.refined(sign);
            }
            let Some(x) = levels.get(usize::from(d)) else {
                continue;
            };
            for (c, &v) in tree.level(d).coords.iter().zip(x.iter()) {
                let at = grid.index(c.map(i64::from));
                grid.values[at] = V::combine(1.0, grid.values[at], 1.0, v);
            }
        }
        Some(grid)
    }

    /// Whether `basis` is nested, so that [`DenseCoarse::new`] makes grids.
    pub(crate) fn nested(basis: &Basis1d) -> bool {
        mirror_sign(basis).is_some()
    }

    /// Depth of the grid.
    pub(crate) fn depth(&self) -> u8 {
        self.depth
    }

    /// The value of cell `c` of the grid's depth (zero outside the cube).
    #[inline]
    pub(crate) fn get(&self, c: [i64; 3]) -> V {
        if c.iter().all(|&v| (0..self.side).contains(&v)) {
            self.values[self.index(c)]
        } else {
            V::default()
        }
    }

    /// `Σ_o f(centre + o) · pairing(o)` over the offsets of `window` (a window around cell
    /// `centre` of the grid's depth): how much of a node's row the grid accounts for.
    #[inline]
    pub(crate) fn pair(&self, window: &Window, centre: [i64; 3]) -> f64 {
        let mut total = 0.0;
        for oz in window.lo[2]..=window.hi[2] {
            for oy in window.lo[1]..=window.hi[1] {
                for ox in window.lo[0]..=window.hi[0] {
                    let o = [ox, oy, oz];
                    let v = self.get([centre[0] + ox, centre[1] + oy, centre[2] + oz]);
                    if v != V::default() {
                        total += v.dot(V::coefficient(window, o));
                    }
                }
            }
        }
        total
    }

    /// Per cell, whether a cell at offsets `−2..=2` (per axis) holds a nonzero value: the
    /// cells whose 5×5×5 windows add nothing are the others.
    pub(crate) fn nonzero_near(&self) -> Vec<bool> {
        let n = self.side;
        let mut near = vec![false; self.values.len()];
        for (i, v) in self.values.iter().enumerate() {
            if *v == V::default() {
                continue;
            }
            let i = i as i64;
            let c = [i % n, (i / n) % n, i / (n * n)];
            for z in (c[2] - 2).max(0)..=(c[2] + 2).min(n - 1) {
                for y in (c[1] - 2).max(0)..=(c[1] + 2).min(n - 1) {
                    for x in (c[0] - 2).max(0)..=(c[0] + 2).min(n - 1) {
                        near[self.index([x, y, z])] = true;
                    }
                }
            }
        }
        near
    }

    /// Index of cell `c` (inside the cube) in the grid's arrays.
    pub(crate) fn index(&self, c: [i64; 3]) -> usize {
        (c[0] + self.side * (c[1] + self.side * c[2])) as usize
    }

    /// The same function one depth finer (`sign`: the boundary's mirror sign), one axis at
    /// a time: fine `2i` takes `¾` of coarse `i` and `¼` of `i − 1`, fine `2i + 1` `¾` of `i`
    /// and `¼` of `i + 1`, a coarse neighbour past a face being the mirror of `i` itself.
    fn refined(&self, sign: f64) -> DenseCoarse<V> {
        let values = axis_passes(
            &self.values,
            self.side as usize,
            |n| 2 * n,
            |input, axis, c, n| {
                let fine = c[axis];
                let i = fine / 2;
                let own = input.at(axis, c, i);
                let neighbour = if fine % 2 == 0 {
                    i.checked_sub(1)
                } else {
                    (i + 1 < n).then_some(i + 1)
                };
                let (weight, other) = match neighbour {
                    Some(j) => (0.25, input.at(axis, c, j)),
                    None => (0.25 * sign, own),
                };
                V::combine(0.75, own, weight, other)
            },
        );
        DenseCoarse {
            depth: self.depth + 1,
            side: self.side * 2,
            values,
        }
    }
}

impl DenseCoarse<f64> {
    /// Zeros on every cell of `depth` (at most [`MAX_DENSE_DEPTH`]).
    pub(crate) fn zeros(depth: u8) -> DenseCoarse<f64> {
        debug_assert!(depth <= MAX_DENSE_DEPTH);
        let side = 1i64 << depth;
        DenseCoarse {
            depth,
            side,
            values: vec![0.0; (side * side * side) as usize],
        }
    }

    /// Adds `v` to cell `c` (ignored outside the cube).
    #[inline]
    pub(crate) fn add(&mut self, c: [i64; 3], v: f64) {
        if c.iter().all(|&x| (0..self.side).contains(&x)) {
            let at = self.index(c);
            self.values[at] += v;
        }
    }

    /// The transpose of [`DenseCoarse::refined`], one depth coarser: given a linear
    /// functional's values on every function of this depth, its values on every function of
    /// the coarser depth (each coarse function is `¼, ¾, ¾, ¼` of the fine ones under and
    /// beside it, per axis). Per axis, coarse `i` takes `¾` of fine `2i` and `2i + 1` and `¼`
    /// of fine `2i − 1` and `2i + 2`, a fine function past a face being the mirror (`sign`)
    /// of the first one inside.
    pub(crate) fn restricted(&self, sign: f64) -> DenseCoarse<f64> {
        debug_assert!(self.depth > 0);
        let values = axis_passes(
            &self.values,
            self.side as usize,
            |n| n / 2,
            |input, axis, c, n| {
                let i = c[axis];
                let fine = |j: usize| input.at(axis, c, j);
                let mut total = 0.75 * (fine(2 * i) + fine(2 * i + 1));
                total += if i > 0 {
                    0.25 * fine(2 * i - 1)
                } else {
                    0.25 * sign * fine(0)
                };
                total += if i + 1 < n / 2 {
                    0.25 * fine(2 * i + 2)
                } else {
                    0.25 * sign * fine(2 * i + 1)
                };
                total
            },
        );
        DenseCoarse {
            depth: self.depth - 1,
            side: self.side / 2,
            values,
        }
    }
}

/// One pass's input in [`axis_passes`]: a grid of `dims` cells, x fastest.
struct PassInput<'a, T> {
    values: &'a [T],
    dims: [usize; 3],
}

impl<T: Copy> PassInput<'_, T> {
    /// The value at `c` with its `axis` coordinate replaced by `j`.
    #[inline]
    fn at(&self, axis: usize, mut c: [usize; 3], j: usize) -> T {
        c[axis] = j;
        self.values[c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])]
    }
}

/// Three separable passes over a cubic grid of side `side` (x fastest), one per axis: the
/// output of each pass has `resize(n)` cells along that axis (`n` its input length), cell
/// `c` made by `cell(input, axis, c, n)`.
fn axis_passes<T: Copy>(
    values: &[T],
    side: usize,
    resize: impl Fn(usize) -> usize,
    cell: impl Fn(&PassInput<'_, T>, usize, [usize; 3], usize) -> T,
) -> Vec<T> {
    let mut dims = [side; 3];
    let mut values = values.to_vec();
    for axis in 0..3 {
        let mut out_dims = dims;
        out_dims[axis] = resize(dims[axis]);
        let mut out = Vec::with_capacity(out_dims.iter().product());
        let input = PassInput {
            values: &values,
            dims,
        };
        for z in 0..out_dims[2] {
            for y in 0..out_dims[1] {
                for x in 0..out_dims[0] {
                    out.push(cell(&input, axis, [x, y, z], dims[axis]));
                }
            }
        }
        values = out;
        dims = out_dims;
    }
    values
}

/// The mirror sign of a nested basis (degree 2 with Neumann or Dirichlet faces).
pub(crate) fn mirror_sign(basis: &Basis1d) -> Option<f64> {
    match (basis.degree, basis.boundary) {
        (Degree::Quadratic, Boundary::Neumann) => Some(1.0),
        (Degree::Quadratic, Boundary::Dirichlet) => Some(-1.0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::NodeKey;
    use crate::poisson::scratch::Scratch;

    /// χ at `p` from per-level coefficients of a full tree, function by function.
    fn direct(basis: &Basis1d, levels: &[Vec<f64>], p: [f64; 3]) -> f64 {
        let mut total = 0.0;
        for (d, x) in levels.iter().enumerate() {
            for (i, &xi) in x.iter().enumerate() {
                let c = NodeKey(i as u64).coords().map(i64::from);
                let value: f64 = (0..3).map(|a| basis.eval(d as u8, c[a], p[a]).0).product();
                total += xi * value;
            }
        }
        total
    }

    /// Fixed pseudo-random numbers in `[−½, ½)` from `seed` (xorshift).
    fn uniform(mut state: u64) -> impl FnMut() -> f64 {
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        }
    }

    fn full_tree(depth: u8) -> Hierarchy {
        let keys: Vec<Vec<NodeKey>> = (0..=depth)
            .map(|d| (0..1u64 << (3 * u32::from(d))).map(NodeKey).collect())
            .collect();
        let slices: Vec<&[NodeKey]> = keys.iter().map(|k| &k[..]).collect();
        Hierarchy::build(&slices).expect("a full tree is valid")
    }

    #[test]
    fn the_grid_is_the_sum_of_the_levels_for_nested_bases() {
        let depth = 3;
        let tree = full_tree(depth);
        let mut random = uniform(0x9e37_79b9_7f4a_7c15u64);
        let levels: Vec<Vec<f64>> = (0..=depth)
            .map(|d| (0..tree.len(d)).map(|_| random()).collect())
            .collect();
        let scratch = Scratch::in_memory();
        // Coefficients in the tree's node order (the level's keys are in key order).
        let solution: Vec<MappedVec<f64>> = levels
            .iter()
            .map(|l| {
                scratch
                    .collect(l.len(), l.iter().copied(), "x")
                    .expect("in memory")
            })
            .collect();
        for boundary in [Boundary::Neumann, Boundary::Dirichlet] {
            let basis = Basis1d {
                degree: Degree::Quadratic,
                boundary,
            };
            let grid = DenseCoarse::new(&tree, &basis, &solution, depth).expect("nested");
            assert_eq!(grid.depth(), depth);
            let side = 1i64 << depth;
            for _ in 0..200 {
                let p = [random() + 0.5, random() + 0.5, random() + 0.5];
                let mut prolonged = 0.0;
                for i in 0..side * side * side {
                    let c = [i % side, (i / side) % side, i / (side * side)];
                    let value: f64 = (0..3).map(|a| basis.eval(depth, c[a], p[a]).0).product();
                    prolonged += grid.get(c) * value;
                }
                let exact = direct(&basis, &levels, p);
                assert!(
                    (prolonged - exact).abs() <= 1e-12 * (1.0 + exact.abs()),
                    "{boundary:?} at {p:?}: {prolonged} vs {exact}"
                );
            }
        }
    }

    /// `restricted` is the transpose of `refined`: `⟨R c, f⟩ = ⟨c, Rᵀ f⟩` for random coarse
    /// coefficients `c` and fine values `f`, with both mirror signs.
    #[test]
    fn restriction_is_the_transpose_of_refinement() {
        let mut random = uniform(0x2545_f491_4f6c_dd1du64);
        for sign in [1.0, -1.0] {
            for depth in 1..=3u8 {
                let mut coarse = DenseCoarse::zeros(depth - 1);
                coarse.values.iter_mut().for_each(|v| *v = random());
                let mut fine = DenseCoarse::zeros(depth);
                fine.values.iter_mut().for_each(|v| *v = random());
                let refined = coarse.refined(sign);
                let restricted = fine.restricted(sign);
                assert_eq!(restricted.depth(), depth - 1);
                let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
                let left = dot(&refined.values, &fine.values);
                let right = dot(&coarse.values, &restricted.values);
                assert!(
                    (left - right).abs() <= 1e-12 * (1.0 + left.abs()),
                    "sign {sign}, depth {depth}: {left} vs {right}"
                );
            }
        }
    }

    #[test]
    fn degree_one_and_free_boundaries_have_no_grid() {
        let tree = full_tree(2);
        let scratch = Scratch::in_memory();
        let solution: Vec<MappedVec<f64>> = (0..=2)
            .map(|d| scratch.zeroed(tree.len(d), "x").expect("in memory"))
            .collect();
        for (degree, boundary) in [
            (Degree::Linear, Boundary::Neumann),
            (Degree::Quadratic, Boundary::Free),
        ] {
            let basis = Basis1d { degree, boundary };
            assert!(DenseCoarse::new(&tree, &basis, &solution, 2).is_none());
        }
    }
}
