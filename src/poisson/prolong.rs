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
//! This module owns the prolongation; it does not know the system or which levels are near.

use crate::poisson::bspline::{Basis1d, Boundary, Degree};
use crate::poisson::scratch::MappedVec;
use crate::poisson::tree::Hierarchy;

/// Deepest depth of a [`DenseCoarse`] grid (`128³` coefficients, 16 MiB).
pub(crate) const MAX_DENSE_DEPTH: u8 = 7;

/// `Σ_{c ≤ depth} χ_c` as coefficients of every cell of `depth`.
#[derive(Clone, Debug)]
pub(crate) struct DenseCoarse {
    depth: u8,
    side: i64,
    values: Vec<f64>,
}

impl DenseCoarse {
    /// The levels `0..=depth` of `solution` summed into a grid at `depth`, or `None` when
    /// the basis is not nested (degree 1, free boundary) or `depth` is past
    /// [`MAX_DENSE_DEPTH`].
    pub(crate) fn new(
        tree: &Hierarchy,
        basis: &Basis1d,
        solution: &[MappedVec<f64>],
        depth: u8,
    ) -> Option<DenseCoarse> {
        let sign = match (basis.degree, basis.boundary) {
            (Degree::Quadratic, Boundary::Neumann) => 1.0,
            (Degree::Quadratic, Boundary::Dirichlet) => -1.0,
            _ => return None,
        };
        if depth > MAX_DENSE_DEPTH || usize::from(depth) >= solution.len() {
            return None;
        }
        let mut grid = DenseCoarse {
            depth: 0,
            side: 1,
            values: vec![0.0],
        };
        for d in 0..=depth {
            if d > 0 {
                grid = grid.refined(sign);
            }
            let coords = &tree.level(d).coords;
            for (c, &x) in coords.iter().zip(solution[usize::from(d)].iter()) {
                let at = grid.index(c.map(i64::from));
                grid.values[at] += x;
            }
        }
        Some(grid)
    }

    /// Depth of the grid.
    pub(crate) fn depth(&self) -> u8 {
        self.depth
    }

    /// The coefficient of cell `c` of the grid's depth (0 outside the cube).
    #[inline]
    pub(crate) fn get(&self, c: [i64; 3]) -> f64 {
        if c.iter().all(|&v| (0..self.side).contains(&v)) {
            self.values[self.index(c)]
        } else {
            0.0
        }
    }

    fn index(&self, c: [i64; 3]) -> usize {
        (c[0] + self.side * (c[1] + self.side * c[2])) as usize
    }

    /// The same function one depth finer (`sign`: the boundary's mirror sign), one axis at
    /// a time: fine `2i` takes `¾` of coarse `i` and `¼` of `i − 1`, fine `2i + 1` `¾` of `i`
    /// and `¼` of `i + 1`, a coarse neighbour past a face being the mirror of `i` itself.
    fn refined(&self, sign: f64) -> DenseCoarse {
        let n = self.side as usize;
        let mut dims = [n, n, n];
        let mut values = self.values.clone();
        for axis in 0..3 {
            let mut out_dims = dims;
            out_dims[axis] *= 2;
            let mut out = Vec::with_capacity(out_dims.iter().product());
            let at = |c: [usize; 3]| values[c[0] + dims[0] * (c[1] + dims[1] * c[2])];
            for z in 0..out_dims[2] {
                for y in 0..out_dims[1] {
                    for x in 0..out_dims[0] {
                        let mut c = [x, y, z];
                        let fine = c[axis];
                        let i = fine / 2;
                        c[axis] = i;
                        let own = at(c);
                        let neighbour = if fine % 2 == 0 {
                            (i > 0).then(|| i - 1)
                        } else {
                            (i + 1 < dims[axis]).then_some(i + 1)
                        };
                        let other = match neighbour {
                            Some(j) => {
                                c[axis] = j;
                                at(c)
                            }
                            None => sign * own,
                        };
                        out.push(0.75 * own + 0.25 * other);
                    }
                }
            }
            values = out;
            dims = out_dims;
        }
        DenseCoarse {
            depth: self.depth + 1,
            side: self.side * 2,
            values,
        }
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
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut random = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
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
