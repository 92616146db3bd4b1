//! The level solvers of the cascadic multigrid over stored rows: conjugate gradients to a
//! tight tolerance on the coarse levels, and the residual norms the report needs.
//!
//! The fine levels are relaxed matrix-free (`relax`); the row-based block Gauss–Seidel
//! here is kept for tests, as the oracle the matrix-free sweeps are checked against. It walks
//! a level in blocks: the nodes under one ancestor 3 levels up (8×8×8 cells), a contiguous
//! run of the Z-ordered node array, in 8 colours by the parity of that ancestor's cell; two
//! blocks of one colour are a whole block apart, farther than any row reaches (2 cells), so
//! the blocks of a colour are relaxed in parallel and the result is that of the sequential
//! sweep in (colour, block, node) order, whatever the thread count.
//! Dot products are summed in fixed-size chunks in a fixed order for the same reason.
//!
//! # References
//! - F. A. Bornemann, P. Deuflhard, "The cascadic multigrid method for elliptic problems",
//!   Numer. Math. 1996.
//! - Kazhdan, Hoppe 2013, §5 (cascadic solve, conjugate gradients at the coarse levels).

#[cfg(test)]
use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::poisson::system::Rows;

/// Chunk length for deterministic parallel sums.
const SUM_CHUNK: usize = 8192;

/// `Σ aᵢbᵢ`, summed per fixed chunk then in order.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let partial: Vec<f64> = a
        .par_chunks(SUM_CHUNK)
        .zip(b.par_chunks(SUM_CHUNK))
        .map(|(x, y)| x.iter().zip(y).map(|(u, v)| u * v).sum())
        .collect();
    partial.iter().sum()
}

/// `‖b − A x‖₂`.
pub(crate) fn residual_norm(rows: &Rows, x: &[f64], b: &[f64]) -> f64 {
    let r: Vec<f64> = (0..rows.len())
        .into_par_iter()
        .map(|i| b[i] - rows.row_dot(i, x))
        .collect();
    dot(&r, &r).sqrt()
}

/// Conjugate gradients from `x` until `‖r‖ ≤ tolerance·‖b‖` or `max_iters`; returns the
/// iterations run. Stops early on a direction of zero curvature (a consistent singular
/// system, such as the Neumann constant without screening).
pub(crate) fn conjugate_gradients(
    rows: &Rows,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iters: u32,
) -> u32 {
    let n = rows.len();
    let mut ax = vec![0.0; n];
    rows.apply(x, &mut ax);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(bi, ai)| bi - ai).collect();
    let mut p = r.clone();
    let mut ap = vec![0.0; n];
    let target = tolerance * dot(b, b).sqrt();
    let mut rr = dot(&r, &r);
    let mut iters = 0;
    while iters < max_iters && rr.sqrt() > target {
        rows.apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if pap <= 0.0 || !pap.is_finite() {
            break;
        }
        let step = rr / pap;
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(xi, pi)| *xi += step * pi);
        r.par_iter_mut()
            .zip(&ap)
            .for_each(|(ri, api)| *ri -= step * api);
        let rr_next = dot(&r, &r);
        let beta = rr_next / rr;
        p.par_iter_mut()
            .zip(&r)
            .for_each(|(pi, ri)| *pi = ri + beta * *pi);
        rr = rr_next;
        iters += 1;
    }
    iters
}

#[cfg(test)]
/// Level of a block below its nodes' level: blocks are the subtrees of the ancestors
/// `BLOCK_SPAN` levels up, `2^BLOCK_SPAN` cells on a side.
const BLOCK_SPAN: u8 = 4;

#[cfg(test)]
/// The Gauss–Seidel walk of one level: blocks of nodes (each a contiguous range of the
/// level's Z-ordered nodes, all under one ancestor cell) in 8 colours by the parity of that
/// cell's coordinates. Blocks of one colour are at least a block side apart, more than the
/// rows couple, so they are relaxed in parallel; inside a block nodes are relaxed in order.
pub(crate) struct Blocks {
    colours: Vec<Vec<(usize, usize)>>,
}

#[cfg(test)]
impl Blocks {
    /// The blocks of a level with cell coordinates `coords` (sorted in Z-order) at `depth`,
    /// checked against `rows`: if some row couples two blocks of one colour (it cannot for
    /// the B-spline systems, whose rows reach 2 cells), the whole level is one block.
    pub(crate) fn new(coords: &[[u32; 3]], depth: u8, rows: &Rows) -> Blocks {
        let span = BLOCK_SPAN.min(depth.saturating_sub(1));
        let block_of = |c: &[u32; 3]| c.map(|v| v >> span);
        let colour_of = |b: [u32; 3]| ((b[0] & 1) | (b[1] & 1) << 1 | (b[2] & 1) << 2) as usize;
        let mut colours = vec![Vec::new(); 8];
        let mut block_id = vec![0u32; coords.len()];
        let mut first = 0;
        let mut id = 0u32;
        while first < coords.len() {
            let b = block_of(&coords[first]);
            let mut end = first + 1;
            while end < coords.len() && block_of(&coords[end]) == b {
                end += 1;
            }
            block_id[first..end].fill(id);
            colours[colour_of(b)].push((first, end));
            id += 1;
            first = end;
        }
        let colour_of_node = |i: usize| colour_of(block_of(&coords[i]));
        let conflict = (0..rows.len()).into_par_iter().any(|i| {
            rows.columns(i).iter().any(|&j| {
                let j = j as usize;
                block_id[j] != block_id[i] && colour_of_node(j) == colour_of_node(i)
            })
        });
        if conflict {
            colours = vec![vec![(0, coords.len())]];
        }
        Blocks { colours }
    }
}

#[cfg(test)]
/// `sweeps` block Gauss–Seidel sweeps on `A x = b` (see [`Blocks`]); the result does not
/// depend on the thread count.
pub(crate) fn gauss_seidel(rows: &Rows, b: &[f64], x: &mut [f64], blocks: &Blocks, sweeps: u32) {
    let shared: Vec<AtomicU64> = x.iter().map(|v| AtomicU64::new(v.to_bits())).collect();
    let read = |j: usize| f64::from_bits(shared[j].load(Ordering::Relaxed));
    for _ in 0..sweeps {
        for colour in &blocks.colours {
            colour.par_iter().for_each(|&(first, end)| {
                for i in first..end {
                    let d = rows.diag[i];
                    if d != 0.0 {
                        let off = rows.off_diagonal_dot_with(i, read);
                        shared[i].store(((b[i] - off) / d).to_bits(), Ordering::Relaxed);
                    }
                }
            });
        }
    }
    for (xi, si) in x.iter_mut().zip(&shared) {
        *xi = f64::from_bits(si.load(Ordering::Relaxed));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poisson::system::Precision;

    /// The 1-D Laplacian with a unit shift, `tridiag(−1, 3, −1)`, as rows.
    fn shifted_laplacian(n: usize) -> Rows {
        let mut rows =
            Rows::with_capacity(n, 3 * n, None, 0, Precision::Double).expect("anonymous map");
        for i in 0..n {
            for j in i.saturating_sub(1)..(i + 2).min(n) {
                rows.push_entry(j as u32, if i == j { 3.0 } else { -1.0 });
            }
            rows.end_row(3.0);
        }
        rows
    }

    #[test]
    fn conjugate_gradients_and_gauss_seidel_solve_a_small_system() {
        let rows = shifted_laplacian(50);
        let b: Vec<f64> = (0..50).map(|i| (i as f64 * 0.3).sin()).collect();
        let mut x = vec![0.0; 50];
        conjugate_gradients(&rows, &b, &mut x, 1e-13, 500);
        assert!(residual_norm(&rows, &x, &b) < 1e-11);
        let coords: Vec<[u32; 3]> = (0..50).map(|i| [i as u32, 0, 0]).collect();
        let blocks = Blocks::new(&coords, 6, &rows);
        assert_eq!(blocks.colours.iter().filter(|c| !c.is_empty()).count(), 2);
        let mut y = vec![0.0; 50];
        gauss_seidel(&rows, &b, &mut y, &blocks, 60);
        let diff: f64 = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(diff < 1e-9, "Gauss–Seidel differs from CG by {diff}");
    }
}
