//! The linear system of one level: rows of `L + α_d S` between the level's nodes (stiffness
//! from the exact tables, screening from the level's samples), the divergence constraints
//! `bₙ = −∫V·∇Bₙ` gathered from the normal field at every depth, and the correction of a
//! level's constraints for the solution already found at all coarser levels (exact: every
//! coarser node whose support meets the node's, with the cross-level stencil).
//!
//! χ is taken larger inside (its gradient points against the normals), so the constraints
//! carry a minus sign. Work over nodes is split with rayon, but every sum runs in a fixed
//! order, so the results do not depend on the thread count. This module does not iterate.
//!
//! # References
//! - Kazhdan, Hoppe 2013, §4 (the screened system, `α·2^d` scaling of the screening term).
//! - Kazhdan, Bolitho, Hoppe 2006, §4 (divergence constraints from the splatted field).

use rayon::prelude::*;

use crate::error::Result;
use crate::poisson::scratch::{MappedVec, Scratch};

use crate::poisson::density::{ScreenSamples, Splat};
use crate::poisson::elements::{Elements, RingFactors, Window};
use crate::poisson::prolong::{DenseCoarse, MAX_DENSE_DEPTH, MAX_DENSE_VECTOR_DEPTH};
use crate::poisson::relax;
use crate::poisson::slab::SetupWindow;
use crate::poisson::tree::{offset125, offset27, ring_slot, Hierarchy, NONE};

/// Rows of nodes processed per parallel batch (bounds the temporary ring storage).
const BATCH: usize = 4096;

/// Precision of the stored off-diagonal values of a level's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Precision {
    /// f64: levels solved by conjugate gradients to a tight tolerance.
    Double,
    /// f32 (sums still in f64): Gauss–Seidel levels, whose few sweeps leave an algebraic
    /// error far above f32 rounding; halves the bytes read per sweep.
    Single,
}

impl Precision {
    /// Bytes of one stored entry (column index and value).
    pub fn entry_bytes(self) -> u64 {
        match self {
            Precision::Double => 12,
            Precision::Single => 8,
        }
    }
}

/// The off-diagonal values of [`Rows`], in the level's precision.
enum RowValues {
    Double(MappedVec<f64>),
    Single(MappedVec<f32>),
}

/// A sparse symmetric matrix in compressed rows: the off-diagonal entries (column and value
/// arrays are memory maps, anonymous or scratch files when a level is large) and each row's
/// diagonal in f64.
pub(crate) struct Rows {
    pub start: Vec<usize>,
    pub cols: MappedVec<u32>,
    vals: RowValues,
    pub diag: Vec<f64>,
}

impl Rows {
    /// Empty rows with room for `nonzeros` off-diagonal entries, in
    /// `scratch/rows-DD.{cols,vals}` when `scratch` is given.
    pub fn with_capacity(
        rows: usize,
        nonzeros: usize,
        scratch: Option<&std::path::Path>,
        depth: u8,
        precision: Precision,
    ) -> Result<Rows> {
        let file = |ext: &str| scratch.map(|d| d.join(format!("rows-{depth:02}.{ext}")));
        let mut start = Vec::with_capacity(rows + 1);
        start.push(0);
        let vals = match precision {
            Precision::Double => RowValues::Double(MappedVec::new(nonzeros, file("vals"))?),
            Precision::Single => RowValues::Single(MappedVec::new(nonzeros, file("vals"))?),
        };
        Ok(Rows {
            start,
            cols: MappedVec::new(nonzeros, file("cols"))?,
            vals,
            diag: Vec::with_capacity(rows),
        })
    }

    /// Appends entry `(col, value)` to the current row; the diagonal entry is not stored here
    /// (it is given to [`Rows::end_row`]).
    pub fn push_entry(&mut self, col: u32, value: f64) {
        if col as usize == self.diag.len() {
            return;
        }
        self.cols.push(col);
        match &mut self.vals {
            RowValues::Double(v) => v.push(value),
            // Rounding to f32 is the point of this precision.
            RowValues::Single(v) => v.push(value as f32),
        }
    }

    /// Closes the current row with its diagonal value.
    pub fn end_row(&mut self, diag: f64) {
        self.diag.push(diag);
        self.start.push(self.cols.len());
    }

    /// Number of stored entries, the diagonal included.
    pub fn nonzeros(&self) -> usize {
        self.cols.len() + self.diag.iter().filter(|d| **d != 0.0).count()
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.diag.len()
    }

    /// The off-diagonal part of row `i` times `x`.
    pub fn off_diagonal_dot(&self, i: usize, x: &[f64]) -> f64 {
        let (s, e) = (self.start[i], self.start[i + 1]);
        let cols = &self.cols.as_slice()[s..e];
        match &self.vals {
            RowValues::Double(v) => sparse_dot(cols, &v.as_slice()[s..e], x),
            RowValues::Single(v) => sparse_dot(cols, &v.as_slice()[s..e], x),
        }
    }

    #[cfg(test)]
    /// The off-diagonal part of row `i` times the vector whose entry `j` is `x(j)`.
    pub fn off_diagonal_dot_with(&self, i: usize, x: impl Fn(usize) -> f64) -> f64 {
        let (s, e) = (self.start[i], self.start[i + 1]);
        let cols = &self.cols.as_slice()[s..e];
        match &self.vals {
            RowValues::Double(v) => sparse_dot_with(cols, &v.as_slice()[s..e], x),
            RowValues::Single(v) => sparse_dot_with(cols, &v.as_slice()[s..e], x),
        }
    }

    #[cfg(test)]
    /// The columns of the off-diagonal entries of row `i`.
    pub fn columns(&self, i: usize) -> &[u32] {
        &self.cols.as_slice()[self.start[i]..self.start[i + 1]]
    }

    /// Row `i` times `x`.
    pub fn row_dot(&self, i: usize, x: &[f64]) -> f64 {
        self.diag[i] * x[i] + self.off_diagonal_dot(i, x)
    }

    /// `y = A x`.
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        y.par_iter_mut()
            .enumerate()
            .for_each(|(i, yi)| *yi = self.row_dot(i, x));
    }
}

#[cfg(test)]
/// `Σ vals[k]·x(cols[k])` in f64.
#[inline]
fn sparse_dot_with<V: Copy + Into<f64>>(cols: &[u32], vals: &[V], x: impl Fn(usize) -> f64) -> f64 {
    cols.iter()
        .zip(vals)
        .map(|(&j, &a)| a.into() * x(j as usize))
        .sum()
}

/// `Σ vals[k]·x[cols[k]]` in f64.
#[inline]
fn sparse_dot<V: Copy + Into<f64>>(cols: &[u32], vals: &[V], x: &[f64]) -> f64 {
    cols.iter()
        .zip(vals)
        .map(|(&j, &a)| a.into() * x[j as usize])
        .sum()
}

/// The screening weight of level `depth`: `α · 2^d · area / Σw`.
pub(crate) fn screening_weight(point_weight: f64, depth: u8, area: f64, total_weight: f64) -> f64 {
    if point_weight == 0.0 || total_weight <= 0.0 {
        return 0.0;
    }
    point_weight * f64::from(depth).exp2() * area / total_weight
}

/// The full 5×5×5 ring of the last node asked for at each level: nodes visited in Z-order
/// share their coarse ancestors, so most lookups hit. A miss copies the ring out of the
/// children grid of the node's parent, which the node's siblings share (one fill per parent
/// instead of 125 child lookups per node).
struct RingCache {
    entries: Vec<(u32, [u32; 125])>,
    siblings: Vec<(u32, [u32; 216])>,
}

impl RingCache {
    fn new(tree: &Hierarchy) -> RingCache {
        let levels = usize::from(tree.depth()) + 1;
        RingCache {
            entries: vec![(NONE, [NONE; 125]); levels],
            siblings: vec![(NONE, [NONE; 216]); levels],
        }
    }

    fn ring(&mut self, tree: &Hierarchy, depth: u8, node: u32) -> &[u32; 125] {
        let d = usize::from(depth);
        if self.entries[d].0 != node {
            if depth == 0 {
                tree.ring125_window(depth, node, [-2; 3], [2; 3], &mut self.entries[d].1);
            } else {
                let level = tree.level(depth);
                let parent = level.parent[node as usize];
                let grid = &mut self.siblings[d];
                if grid.0 != parent {
                    tree.children_grid(depth, parent, &mut grid.1);
                    grid.0 = parent;
                }
                // The node's cell is 2·parent + (0|1) per axis, the grid starts at 2·parent − 2.
                let c = level.coords[node as usize];
                let local = c.map(|v| (v & 1) as usize);
                let ring = &mut self.entries[d].1;
                for oz in 0..5 {
                    for oy in 0..5 {
                        let from = local[0] + 6 * (local[1] + oy) + 36 * (local[2] + oz);
                        let to = 5 * oy + 25 * oz;
                        ring[to..to + 5].copy_from_slice(&grid.1[from..from + 5]);
                    }
                }
            }
            self.entries[d].0 = node;
        }
        &self.entries[d].1
    }
}

/// Calls `f(offset, node)` for every node of the window of `depth`'s ring around `centre`
/// (a node at `depth`) that overlaps the window's `a` node.
fn for_window(
    tree: &Hierarchy,
    cache: &mut RingCache,
    depth: u8,
    centre: u32,
    window: &Window,
    mut f: impl FnMut([i64; 3], u32),
) {
    if window.is_empty() {
        return;
    }
    let ring = cache.ring(tree, depth, centre);
    for oz in window.lo[2]..=window.hi[2] {
        for oy in window.lo[1]..=window.hi[1] {
            for ox in window.lo[0]..=window.hi[0] {
                let q = ring[ring_slot([ox, oy, oz], 2)];
                if q != NONE {
                    f([ox, oy, oz], q);
                }
            }
        }
    }
}

/// True when z-cell `z` is in `z_cells` (`lo..hi`, a slab task's region) widened by `by`
/// cells; always without a region.
pub(crate) fn in_z(z_cells: Option<(u32, u32)>, by: u32, z: u32) -> bool {
    z_cells.map_or(true, |(lo, hi)| {
        lo.saturating_sub(by) <= z && z < hi.saturating_add(by)
    })
}

/// Field nodes read per step of [`push_to_coarser`]'s stream over a level.
const PUSH_CHUNK: usize = 1 << 16;

/// `rhs[d] −= ⟨∇·V_e, B_d⟩` for every field level `e` and constraint level `d < e` (to `g`
/// for `d ≤ g` when the far grid of depth `g` takes the rest). Each field level is read once,
/// as a stream of chunks in node order, every target level taking each chunk in parallel:
/// a target's entries are summed in (e, field node) order, as a sequential push would, and
/// the finest level's field, cells and parents are read once instead of once per target.
fn push_to_coarser(
    tree: &Hierarchy,
    elements: &Elements,
    splat: &Splat,
    far_depth: Option<u8>,
    (used, wanted): (&(impl Fn(u8) -> bool + Sync), &(impl Fn(u8) -> bool + Sync)),
    rhs: &mut [MappedVec<f64>],
) {
    let depth = tree.depth();
    let last = |d: u8| match far_depth {
        Some(g) if d <= g => g,
        _ => depth,
    };
    let mut caches: Vec<RingCache> = rhs.iter().map(|_| RingCache::new(tree)).collect();
    for e in 1..=depth {
        if !used(e) {
            continue;
        }
        let level = tree.level(e);
        let field = &splat.field[usize::from(e)];
        for start in (0..field.len()).step_by(PUSH_CHUNK) {
            let end = (start + PUSH_CHUNK).min(field.len());
            rhs.par_iter_mut()
                .zip(caches.par_iter_mut())
                .enumerate()
                .filter(|(d, _)| (*d as u8) < e && e <= last(*d as u8) && wanted(*d as u8))
                .for_each(|(d, (target, cache))| {
                    let d = d as u8;
                    // Siblings (stored together) share their ancestors.
                    let (mut last_parent, mut a) = (NONE, NONE);
                    for q in start..end {
                        let v = field[q];
                        if v == [0.0; 3] {
                            continue;
                        }
                        let cq = level.coords[q];
                        let parent = level.parent[q];
                        if parent != last_parent {
                            a = tree.ancestor(e - 1, parent, d);
                            last_parent = parent;
                        }
                        let window = elements.window(e, cq, d, tree.level(d).coords[a as usize]);
                        for_window(tree, cache, d, a, &window, |offset, n| {
                            let g = window.value_derivative(offset);
                            target[n as usize] -= v[0] * g[0] + v[1] * g[1] + v[2] * g[2];
                        });
                    }
                });
        }
    }
}

/// The divergence constraints of every level from the field splatted at every depth, in
/// arrays placed by `scratch`; with a slab task's `window`, only those of the nodes in its
/// z-cells of each level (the others are left unfinished, the levels it has none of zero).
pub(crate) fn divergence(
    tree: &Hierarchy,
    elements: &Elements,
    splat: &Splat,
    scratch: &Scratch,
    window: Option<&SetupWindow>,
) -> Result<Vec<MappedVec<f64>>> {
    let depth = tree.depth();
    let wanted = |d: u8| window.map_or(true, |w| w.wants_level(d));
    let z_cells = |d: u8| window.map(|w| w.level(d));
    let mut rhs = (0..=depth)
        .map(|d| scratch.zeroed::<f64>(tree.len(d), "constraints"))
        .collect::<Result<Vec<_>>>()?;
    let used = |e: u8| {
        splat
            .level_used
            .get(usize::from(e))
            .copied()
            .unwrap_or(true)
    };
    // Field nodes at depth e, constraint nodes at coarser depths d < e. With a nested basis,
    // the fields finer than the far grid's depth `g` are pushed once into the full grid of
    // depth g and restricted from it to each coarser target (`far_pushed`); the other pairs
    // push from each field node into the ring around its ancestor at d (few nodes overlap).
    // Each target level is its own task, its entries summed in (e, field node) order, as a
    // sequential push would, and the far grid's part is added last.
    let far_grid =
        far_push_grid(elements.basis(), depth, &used).filter(|&(g, _)| (0..=g).any(wanted));
    let far_depth = far_grid.map(|(g, _)| g);
    let (far, ()) = rayon::join(
        || far_grid.map(|(g, sign)| far_pushed(tree, elements, splat, g, sign, &used)),
        || push_to_coarser(tree, elements, splat, far_depth, (&used, &wanted), &mut rhs),
    );
    for (grid, target) in far.iter().flatten().zip(rhs.iter_mut()) {
        let d = grid.depth();
        for (b, c) in target.iter_mut().zip(tree.level(d).coords.iter()) {
            *b -= grid.get(c.map(i64::from));
        }
    }
    // Field nodes at depth e ≤ d: pull into each constraint node (in parallel over the
    // constraint nodes). The near depths are added by blocks below; the far ones down to the
    // grid's depth through one dense grid, the rest from the ring around the node's ancestor
    // at e, only where that ring has field (`near_field`, made for those depths alone).
    let nested = DenseCoarse::<[f64; 3]>::nested(elements.basis());
    let first_looped = if nested {
        MAX_DENSE_VECTOR_DEPTH + 1
    } else {
        0
    };
    let near_field: Vec<Vec<bool>> = (0..depth)
        .map(|e| {
            if used(e) && e >= first_looped && e < depth - relax::dense_ancestor_depths(depth) {
                field_near(tree, e, &splat.field[usize::from(e)])
            } else {
                Vec::new()
            }
        })
        .collect();
    let mut grid: Option<(DenseCoarse<[f64; 3]>, Vec<bool>)> = None;
    for (d, target) in rhs.iter_mut().enumerate() {
        let d = d as u8;
        if !wanted(d) {
            continue;
        }
        let coords = &tree.level(d).coords;
        let in_window = |z: u32| in_z(z_cells(d), 0, z);
        let far_end = d - relax::dense_ancestor_depths(d);
        let top = far_end
            .checked_sub(1)
            .filter(|_| nested && (0..far_end).any(used))
            .map(|top| top.min(MAX_DENSE_VECTOR_DEPTH));
        // Finer levels with the same top (past the cap) share the grid.
        if grid.as_ref().map(|(g, _)| g.depth()) != top {
            grid = top
                .and_then(|top| DenseCoarse::new(tree, elements.basis(), &splat.field, top))
                .map(|g| {
                    let near = g.nonzero_near();
                    (g, near)
                });
        }
        let loop_start = grid.as_ref().map_or(0, |(g, _)| g.depth() + 1);
        let far: Vec<u8> = (loop_start..far_end).filter(|&e| used(e)).collect();
        let pulled: &mut [f64] = if far.is_empty() && grid.is_none() {
            &mut []
        } else {
            &mut target[..]
        };
        pulled.par_iter_mut().enumerate().for_each_init(
            || RingCache::new(tree),
            |cache, (n, b)| {
                let cn = coords[n];
                if !in_window(cn[2]) {
                    return;
                }
                let mut total = 0.0;
                if let Some((g, near)) = &grid {
                    let gd = g.depth();
                    let ca = cn.map(|v| v >> (d - gd));
                    let centre = ca.map(i64::from);
                    if near[g.index(centre)] {
                        total -= g.pair(&elements.window(d, cn, gd, ca), centre);
                    }
                }
                if !far.is_empty() {
                    let chain = tree.ancestor_chain(d, n as u32);
                    for &e in &far {
                        let field = &splat.field[usize::from(e)];
                        let a = chain[usize::from(e)];
                        if !near_field[usize::from(e)][a as usize] {
                            continue;
                        }
                        let window = elements.window(d, cn, e, tree.level(e).coords[a as usize]);
                        for_window(tree, cache, e, a, &window, |offset, q| {
                            let v = field[q as usize];
                            if v != [0.0; 3] {
                                let g = window.derivative_value(offset);
                                total -= v[0] * g[0] + v[1] * g[1] + v[2] * g[2];
                            }
                        });
                    }
                }
                *b += total;
            },
        );
        let near: Vec<(u8, &[[f64; 3]])> = (0..=relax::dense_ancestor_depths(d))
            .filter(|&k| used(d - k))
            .map(|k| (k, &splat.field[usize::from(d - k)][..]))
            .collect();
        relax::subtract_near_couplings(tree, elements, d, &near, target, z_cells(d));
    }
    Ok(rhs)
}

/// Depth of the far grid of [`divergence`]'s push, and the basis's mirror sign: the
/// deepest depth, at most `MAX_DENSE_DEPTH` and two above the finest, below which some
/// level has field; `None` when the basis is not nested (its functions are not sums of
/// finer ones).
fn far_push_grid(
    basis: &crate::poisson::bspline::Basis1d,
    depth: u8,
    used: &impl Fn(u8) -> bool,
) -> Option<(u8, f64)> {
    let sign = crate::poisson::prolong::mirror_sign(basis)?;
    let g = MAX_DENSE_DEPTH.min(depth.checked_sub(2)?);
    (g >= 1 && ((g + 1)..=depth).any(used)).then_some((g, sign))
}

/// The pairings `Σ_q v_q · ∫ B_q ∇B_m` of the field of every depth finer than `g` with
/// every function `m` of every depth `0..=g`, index `d` holding depth `d`: pushed once into
/// the full grid of depth `g`, then restricted level by level (each coarse function is a
/// sum of finer ones, so the pairings restrict exactly). Functions outside the tree get
/// values too; the restriction needs them. `sign` is the basis's mirror sign.
fn far_pushed(
    tree: &Hierarchy,
    elements: &Elements,
    splat: &Splat,
    g: u8,
    sign: f64,
    used: &impl Fn(u8) -> bool,
) -> Vec<DenseCoarse<f64>> {
    let mut grid = DenseCoarse::zeros(g);
    for e in (g + 1)..=tree.depth() {
        if !used(e) {
            continue;
        }
        let level = tree.level(e);
        for (q, v) in splat.field[usize::from(e)].iter().enumerate() {
            if *v == [0.0; 3] {
                continue;
            }
            let cq = level.coords[q];
            let ca = cq.map(|x| x >> (e - g));
            let window = elements.window(e, cq, g, ca);
            let base = ca.map(i64::from);
            for oz in window.lo[2]..=window.hi[2] {
                for oy in window.lo[1]..=window.hi[1] {
                    for ox in window.lo[0]..=window.hi[0] {
                        let d = window.value_derivative([ox, oy, oz]);
                        let at = [base[0] + ox, base[1] + oy, base[2] + oz];
                        grid.add(at, v[0] * d[0] + v[1] * d[1] + v[2] * d[2]);
                    }
                }
            }
        }
    }
    let mut grids = vec![grid];
    while let Some(finer) = grids.last().filter(|grid| grid.depth() > 0) {
        let coarser = finer.restricted(sign);
        grids.push(coarser);
    }
    grids.reverse();
    grids
}

/// Per node of `depth`, whether a node of its 5×5×5 ring has a nonzero splatted field (the
/// pull in [`divergence`] skips the others: their windows add nothing).
fn field_near(tree: &Hierarchy, depth: u8, field: &[[f64; 3]]) -> Vec<bool> {
    let mut near = vec![false; tree.len(depth)];
    let mut cache = RingCache::new(tree);
    for (q, v) in field.iter().enumerate() {
        if *v != [0.0; 3] {
            for &n in cache.ring(tree, depth, q as u32) {
                if n != NONE {
                    near[n as usize] = true;
                }
            }
        }
    }
    near
}

/// Values at each screening sample of `depth` of the 27 nodes around its node, as per-axis
/// factors ([`RingFactors`]).
#[cfg(test)]
pub(crate) fn sample_rings(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    depth: u8,
    scratch: &Scratch,
) -> Result<MappedVec<RingFactors>> {
    sample_rings_within(tree, elements, screen, depth, scratch, None)
}

/// [`sample_rings`] of the samples whose node's z-cell is in `z_cells` (`lo..hi`; `None`:
/// all); the others' stay zero.
pub(crate) fn sample_rings_within(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    depth: u8,
    scratch: &Scratch,
    z_cells: Option<(u32, u32)>,
) -> Result<MappedVec<RingFactors>> {
    let coords = &tree.level(depth).coords;
    let samples = &screen.samples[usize::from(depth)];
    let mut rings = scratch.zeroed(samples.len(), "sample-rings")?;
    rings
        .par_iter_mut()
        .zip(samples.par_iter())
        .for_each(|(r, s)| {
            let c = coords[s.node as usize];
            if in_z(z_cells, 0, c[2]) {
                *r = elements.ring_factors(depth, c, s.position);
            }
        });
    Ok(rings)
}

/// Where and how a level's rows are stored.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RowLayout<'a> {
    /// Folder for scratch files (`None`: anonymous memory).
    pub scratch: Option<&'a std::path::Path>,
    pub precision: Precision,
}

/// The rows of `L + α S` at `depth`.
pub(crate) fn assemble(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    rings: &[RingFactors],
    alpha: f64,
    depth: u8,
    layout: RowLayout<'_>,
) -> Result<Rows> {
    let n_nodes = tree.len(depth);
    let side = 2 * elements.basis().degree.order() as usize + 1;
    let capacity = n_nodes * (side * side * side - 1);
    let mut rows = Rows::with_capacity(n_nodes, capacity, layout.scratch, depth, layout.precision)?;
    let mut batch_start = 0;
    while batch_start < n_nodes {
        let batch_end = (batch_start + BATCH).min(n_nodes);
        let dense: Vec<([u32; 125], [f64; 125])> = (batch_start..batch_end)
            .into_par_iter()
            .map(|n| dense_row(tree, elements, screen, rings, alpha, depth, n as u32))
            .collect();
        for (ring, vals) in dense {
            for (&q, &a) in ring.iter().zip(vals.iter()) {
                if q != NONE && a != 0.0 {
                    rows.push_entry(q, a);
                }
            }
            rows.end_row(vals[ring_slot([0, 0, 0], 2)]);
        }
        batch_start = batch_end;
    }
    Ok(rows)
}

/// One node's row as a 5×5×5 ring of neighbours and values.
fn dense_row(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    rings: &[RingFactors],
    alpha: f64,
    depth: u8,
    n: u32,
) -> ([u32; 125], [f64; 125]) {
    let level = tree.level(depth);
    let cn = level.coords[n as usize];
    let window = elements.window(depth, cn, depth, cn);
    let mut ring = [NONE; 125];
    tree.ring125_window(depth, n, window.lo, window.hi, &mut ring);
    let mut vals = [0.0; 125];
    for (slot, &q) in ring.iter().enumerate() {
        if q != NONE {
            vals[slot] = window.stiffness(offset125(slot));
        }
    }
    if alpha > 0.0 {
        let samples = &screen.samples[usize::from(depth)];
        let index = &screen.index_of[usize::from(depth)];
        for (slot_k, &k) in tree.ring(depth, n).iter().enumerate() {
            if k == NONE || index[k as usize] == NONE {
                continue;
            }
            let s = index[k as usize] as usize;
            let ok = offset27(slot_k);
            let values = &rings[s];
            let bn = values.value(ring_slot([-ok[0], -ok[1], -ok[2]], 1));
            if bn == 0.0 {
                continue;
            }
            let scale = alpha * samples[s].weight * bn;
            for (slot_q, &q) in tree.ring(depth, k).iter().enumerate() {
                if q == NONE || values.value(slot_q) == 0.0 {
                    continue;
                }
                let oq = offset27(slot_q);
                let offset = [ok[0] + oq[0], ok[1] + oq[1], ok[2] + oq[2]];
                vals[ring_slot(offset, 2)] += scale * values.value(slot_q);
            }
        }
    }
    (ring, vals)
}

/// χ of the levels coarser than `depth` at `p`, a point inside node `node` of `depth`; the
/// levels down to `grid`'s depth (when there is one) read from `grid`.
pub(crate) fn coarser_value(
    tree: &Hierarchy,
    elements: &Elements,
    solution: &[MappedVec<f64>],
    grid: Option<&DenseCoarse>,
    depth: u8,
    node: u32,
    p: [f64; 3],
) -> f64 {
    let mut total = 0.0;
    let chain = tree.ancestor_chain(depth, node);
    let mut first = 0;
    if let Some(g) = grid {
        let gd = g.depth();
        let level = tree.level(gd);
        let ca = level.coords[chain[usize::from(gd)] as usize];
        let (values, _) = elements.ring_values(gd, ca, p);
        let centre = ca.map(i64::from);
        for (slot, b) in values.iter().enumerate() {
            if *b != 0.0 {
                let o = offset27(slot);
                total += g.get([centre[0] + o[0], centre[1] + o[1], centre[2] + o[2]]) * b;
            }
        }
        first = gd + 1;
    }
    for c in first..depth {
        let a = chain[usize::from(c)];
        let level = tree.level(c);
        let x = &solution[usize::from(c)];
        let (values, _) = elements.ring_values(c, level.coords[a as usize], p);
        for (&q, b) in tree.ring(c, a).iter().zip(values) {
            if q != NONE && b != 0.0 {
                total += x[q as usize] * b;
            }
        }
    }
    total
}

/// Subtracts from `rhs` (the constraints of `depth`) what the coarser levels' solution
/// already accounts for: `Σ_{c<d} (L + α S)_{d,c} x_c`.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn correct_for_coarser(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    rings: &[RingFactors],
    alpha: f64,
    depth: u8,
    solution: &[MappedVec<f64>],
    rhs: &mut [f64],
) {
    correct_for_coarser_within(
        tree, elements, screen, rings, alpha, depth, solution, rhs, None,
    );
}

/// [`correct_for_coarser`] of the nodes whose z-cell is in `z_cells` (`lo..hi`, a slab task's
/// region; `None`: all); the others' constraints are left unfinished.
#[allow(clippy::too_many_arguments)]
pub(crate) fn correct_for_coarser_within(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    rings: &[RingFactors],
    alpha: f64,
    depth: u8,
    solution: &[MappedVec<f64>],
    rhs: &mut [f64],
    z_cells: Option<(u32, u32)>,
) {
    if depth == 0 {
        return;
    }
    let level = tree.level(depth);
    let samples = &screen.samples[usize::from(depth)];
    // The far levels `0..far_end` (the near ones are subtracted by blocks below); those down
    // to the grid's depth in one window of the dense grid, the rest level by level.
    let far_end = depth - relax::dense_ancestor_depths(depth);
    let grid = far_end.checked_sub(1).and_then(|top| {
        DenseCoarse::new(tree, elements.basis(), solution, top.min(MAX_DENSE_DEPTH))
    });
    let loop_start = grid.as_ref().map_or(0, |g| g.depth() + 1);
    let coarse_at_samples: Vec<f64> = if alpha > 0.0 {
        samples
            .par_iter()
            .map(|s| {
                // Only the samples of the region's nodes' rings are read.
                if !in_z(z_cells, 1, level.coords[s.node as usize][2]) {
                    return 0.0;
                }
                coarser_value(
                    tree,
                    elements,
                    solution,
                    grid.as_ref(),
                    depth,
                    s.node,
                    s.position,
                )
            })
            .collect()
    } else {
        Vec::new()
    };
    let index = &screen.index_of[usize::from(depth)];
    rhs.par_iter_mut().enumerate().for_each_init(
        || RingCache::new(tree),
        |cache, (n, b)| {
            let cn = level.coords[n];
            if !in_z(z_cells, 0, cn[2]) {
                return;
            }
            let mut stiff = 0.0;
            if let Some(g) = &grid {
                let gd = g.depth();
                let ca = cn.map(|v| v >> (depth - gd));
                stiff += g.pair(&elements.window(depth, cn, gd, ca), ca.map(i64::from));
            }
            if loop_start < far_end {
                let chain = tree.ancestor_chain(depth, n as u32);
                for c in loop_start..far_end {
                    let a = chain[usize::from(c)];
                    let x = &solution[usize::from(c)];
                    let window = elements.window(depth, cn, c, tree.level(c).coords[a as usize]);
                    for_window(tree, cache, c, a, &window, |offset, q| {
                        let xq = x[q as usize];
                        if xq != 0.0 {
                            stiff += xq * window.stiffness(offset);
                        }
                    });
                }
            }
            let mut screening = 0.0;
            if alpha > 0.0 {
                for (slot_k, &k) in tree.ring(depth, n as u32).iter().enumerate() {
                    if k == NONE || index[k as usize] == NONE {
                        continue;
                    }
                    let s = index[k as usize] as usize;
                    let ok = offset27(slot_k);
                    let bn = rings[s].value(ring_slot([-ok[0], -ok[1], -ok[2]], 1));
                    screening += samples[s].weight * bn * coarse_at_samples[s];
                }
            }
            *b -= stiff + alpha * screening;
        },
    );
    let near: Vec<(u8, &[f64])> = (1..=relax::dense_ancestor_depths(depth))
        .map(|k| (k, &solution[usize::from(depth - k)][..]))
        .collect();
    relax::subtract_near_couplings(tree, elements, depth, &near, rhs, z_cells);
}

/// χ of the levels finer than `depth` at `p`, a point inside node `node` of `depth`.
pub(crate) fn finer_value(
    tree: &Hierarchy,
    elements: &Elements,
    solution: &[MappedVec<f64>],
    depth: u8,
    node: u32,
    p: [f64; 3],
) -> f64 {
    let mut total = 0.0;
    let mut ring: crate::poisson::tree::Ring27 = tree.ring(depth, node);
    for f in (depth + 1)..=tree.depth() {
        let size = (1u64 << f) as f64;
        let cell = p.map(|c| (c * size).floor().clamp(0.0, size - 1.0) as i64);
        let parent_ring = ring;
        tree.ring_from_parent(f, cell, &parent_ring, 1, &mut ring);
        if ring.iter().all(|&q| q == NONE) {
            break;
        }
        let x = &solution[usize::from(f)];
        let values = elements.ring_values_only(f, cell.map(|c| c as u32), p);
        for (&q, b) in ring.iter().zip(values) {
            if q != NONE && b != 0.0 {
                total += x[q as usize] * b;
            }
        }
    }
    total
}

/// Subtracts from `rhs` (the constraints of `depth`) what the finer levels' solution
/// accounts for: `Σ_{f>d} (L + α_d S_d)_{d,f} x_f` (the screening with level `depth`'s own
/// samples and weight). With `z_cells` (`lo..hi`, a slab task's region) the screening part
/// is done for the nodes of those z-cells only.
#[allow(clippy::too_many_arguments)]
pub(crate) fn correct_for_finer(
    tree: &Hierarchy,
    elements: &Elements,
    screen: &ScreenSamples,
    rings: &[RingFactors],
    alpha: f64,
    depth: u8,
    solution: &[MappedVec<f64>],
    rhs: &mut [f64],
    z_cells: Option<(u32, u32)>,
) {
    let d = depth;
    let coords = &tree.level(d).coords;
    let mut cache = RingCache::new(tree);
    for f in (d + 1)..=tree.depth() {
        let level = tree.level(f);
        for (q, &xq) in solution[usize::from(f)].iter().enumerate() {
            if xq == 0.0 {
                continue;
            }
            let a = tree.ancestor(f, q as u32, d);
            let window = elements.window(f, level.coords[q], d, tree.level(d).coords[a as usize]);
            for_window(tree, &mut cache, d, a, &window, |offset, n| {
                rhs[n as usize] -= xq * window.stiffness(offset);
            });
        }
    }
    if alpha > 0.0 {
        let samples = &screen.samples[usize::from(d)];
        let fine: Vec<f64> = samples
            .par_iter()
            .map(|s| {
                if !in_z(z_cells, 1, coords[s.node as usize][2]) {
                    return 0.0;
                }
                finer_value(tree, elements, solution, d, s.node, s.position)
            })
            .collect();
        let index = &screen.index_of[usize::from(d)];
        rhs.par_iter_mut().enumerate().for_each(|(n, b)| {
            if !in_z(z_cells, 0, coords[n][2]) {
                return;
            }
            let mut screening = 0.0;
            for (slot_k, &k) in tree.ring(d, n as u32).iter().enumerate() {
                if k == NONE || index[k as usize] == NONE {
                    continue;
                }
                let s = index[k as usize] as usize;
                let ok = offset27(slot_k);
                let bn = rings[s].value(ring_slot([-ok[0], -ok[1], -ok[2]], 1));
                screening += samples[s].weight * bn * fine[s];
            }
            *b -= alpha * screening;
        });
    }
}
