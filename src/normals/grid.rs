//! Exact k-nearest neighbours on a uniform grid of cubic cells, the fast path of normal
//! estimation.
//!
//! The cell side is chosen from the cloud itself: the mean number of points per occupied cell
//! is counted at every level of a Morton hierarchy over the bounding cube (one pass over the
//! sorted Morton codes), and the side is interpolated between the two levels around a target
//! occupancy of about `k / 2`, using the local dimension (curve, surface or volume) that the
//! two levels show. On a surface this makes the k-th neighbour usually lie within one cell.
//!
//! Points are sorted by a row-major cell key with one cell of padding on every side, so the
//! three cells `x - 1 ..= x + 1` of a row are contiguous, in the key order and in the sorted
//! points alike: the 3 × 3 × 3 block around a cell is nine contiguous runs of points. Cells are
//! processed in key order, and for each of the nine row offsets the key of the wanted row only
//! grows, so nine cursors that only move forward find every run without any search.
//!
//! For each point of a cell, the k smallest candidates of the block under the canonical order
//! (squared distance, then coordinates: see `kdtree.rs`) are kept. The answer is exact when
//! the distance that decides it (the k-th distance, or the radius when fewer points lie within
//! it) is smaller than the distance from the point to the block's outer faces (faces on the
//! border of the grid do not count: no point lies beyond them). Points for which it is not
//! (isolated points, sparse regions) are retried on larger blocks of cells (up to 9 × 9 × 9,
//! rows found by binary search), and the rest by the kd-tree of `kdtree.rs`, built only
//! when some point needs it, with the same canonical order, so the result is the same set either
//! way and does not depend on the cell side, the chunking or the thread count.
//!
//! The selection is cheap because only candidates that can matter are compared: the squared
//! distances to the block's candidates (kept in structure-of-arrays form per cell) are computed
//! in one pass, and only those below a threshold are kept, first a guess (1.6 times the
//! previous point's squared k-th distance), then, if fewer than k are below it, the squared
//! margin: when the answer is exact, every neighbour is below it. The kept ones are compared as
//! integer keys (distance bits, then slot), which is the canonical order except between equal
//! distances; those ties are detected and ordered canonically. The plane fit of each point is
//! done as soon as its neighbours are known, from their positions (`Want::fits`), so that
//! orientations without a neighbour graph never build one.
//!
//! This module owns the grid and its queries. It returns neighbour rows and fits in its
//! processing order; `estimate.rs` turns them into `Neighbourhoods` and `Estimate`s.

use std::sync::OnceLock;

use glam::DVec3;
use rayon::prelude::*;

use super::fit;
use super::kdtree::{self, squared_distance, PointTree};

/// Target mean number of points per occupied cell, as a fraction of k.
const OCCUPANCY_PER_K: f64 = 0.5;

/// At most this many cells per axis (keys stay far below 2^64 with padding).
const MAX_CELLS: f64 = (1u64 << 20) as f64;

/// Cells handed to one parallel task (each task starts its cursors with a search).
const CELLS_PER_TASK: usize = 256;

/// The neighbour rows of every point, in processing order.
pub(crate) struct Rows {
    /// Input index of each point, in processing order.
    pub order: Vec<u32>,
    /// Number of neighbours of each point (processing order).
    pub counts: Vec<u32>,
    /// All neighbour lists back to back (input indices, canonical order).
    pub flat: Vec<u32>,
    /// Reach of each search (processing order), as `Neighbourhoods::reach`.
    pub reach: Vec<f64>,
    /// How many points the kd-tree had to answer (the grid's blocks of up to 9 × 9 × 9 cells
    /// did not settle them).
    pub fallbacks: usize,
    /// Plane fit (normal, confidence) of each point (processing order), when asked.
    pub fits: Vec<(DVec3, f64)>,
}

/// What `neighbour_rows` computes besides the order and reach of every point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Want {
    /// The neighbour lists (`Rows::counts`, `Rows::flat`).
    pub lists: bool,
    /// The plane fits (`Rows::fits`), from the neighbours' positions as they are found.
    pub fits: bool,
}

/// The grid: occupied cells in key order and the points sorted by cell.
struct CellGrid {
    min: DVec3,
    side: f64,
    /// Cells per axis, without padding.
    dims: [u64; 3],
    /// Keys of occupied cells, increasing.
    keys: Vec<u64>,
    /// Points of cell `c` are `sorted[starts[c]..starts[c + 1]]`.
    starts: Vec<usize>,
    /// Input index of each sorted point.
    order: Vec<u32>,
    /// Positions in sorted order.
    sorted: Vec<DVec3>,
}

impl CellGrid {
    fn build(positions: &[DVec3], k: usize) -> CellGrid {
        let (min, max) = bounds(positions);
        let extent = (max - min).max_element();
        let side = cell_side(positions, min, extent, k).max(extent / MAX_CELLS);
        let side = if side > 0.0 && side.is_finite() {
            side
        } else {
            1.0
        };
        let size = max - min;
        let axis = |e: f64| ((e / side).floor() as u64 + 1).min(MAX_CELLS as u64);
        let dims = [axis(size.x), axis(size.y), axis(size.z)];
        let mut grid = CellGrid {
            min,
            side,
            dims,
            keys: Vec::new(),
            starts: Vec::new(),
            order: Vec::new(),
            sorted: Vec::new(),
        };
        let mut keyed: Vec<(u64, u32)> = positions
            .par_iter()
            .enumerate()
            .map(|(i, p)| (grid.key(grid.coords(*p)), i as u32))
            .collect();
        keyed.par_sort_unstable();
        grid.order = keyed.iter().map(|&(_, i)| i).collect();
        grid.sorted = grid.order.iter().map(|&i| positions[i as usize]).collect();
        for (s, &(key, _)) in keyed.iter().enumerate() {
            if grid.keys.last() != Some(&key) {
                grid.keys.push(key);
                grid.starts.push(s);
            }
        }
        grid.starts.push(keyed.len());
        grid
    }

    /// Unpadded cell coordinates of `p`.
    fn coords(&self, p: DVec3) -> [u64; 3] {
        let t = (p - self.min) / self.side;
        let axis = |v: f64, d: u64| (v.max(0.0) as u64).min(d - 1);
        [
            axis(t.x, self.dims[0]),
            axis(t.y, self.dims[1]),
            axis(t.z, self.dims[2]),
        ]
    }

    fn row_len(&self) -> u64 {
        self.dims[0] + 2
    }

    fn slab_len(&self) -> u64 {
        (self.dims[0] + 2) * (self.dims[1] + 2)
    }

    /// Row-major key of padded coordinates (each unpadded coordinate plus one).
    fn key(&self, c: [u64; 3]) -> u64 {
        (c[2] + 1) * self.slab_len() + (c[1] + 1) * self.row_len() + c[0] + 1
    }

    fn unkey(&self, key: u64) -> [u64; 3] {
        let (row, slab) = (self.row_len(), self.slab_len());
        [key % row - 1, (key % slab) / row - 1, key / slab - 1]
    }

    /// Key offsets of the first cell (`x - 1`) of the nine rows around a cell: the cell's own
    /// row first, then the four rows beside it, then the diagonal ones, so that near points
    /// fill the k best early and most far ones are turned away by one comparison.
    fn row_offsets(&self) -> [i64; 9] {
        let (row, slab) = (self.row_len() as i64, self.slab_len() as i64);
        const ROWS: [(i64, i64); 9] = [
            (0, 0),
            (0, -1),
            (0, 1),
            (-1, 0),
            (1, 0),
            (-1, -1),
            (-1, 1),
            (1, -1),
            (1, 1),
        ];
        ROWS.map(|(dz, dy)| dz * slab + dy * row - 1)
    }

    /// Distance from `p` (in the cell `c`) to the faces of the block of cells within `b` of
    /// `c` (3 × 3 × 3 for `b = 1`) beyond which the grid holds cells, less a tiny slack for
    /// points that rounding put in the cell next to a face they lie on.
    fn margin(&self, p: DVec3, c: [u64; 3], b: u64) -> f64 {
        let mut d = f64::INFINITY;
        for a in 0..3 {
            let lo = self.min[a] + (c[a] as f64 - b as f64) * self.side;
            if c[a] > b {
                d = d.min(p[a] - lo);
            }
            if c[a] + b + 1 < self.dims[a] {
                d = d.min(lo + (2 * b + 1) as f64 * self.side - p[a]);
            }
        }
        d - 1e-9 * self.side
    }

    /// The k best candidates for `q` (in cell `c`) among the cells within `b` of `c`, each
    /// row found by binary search (for the few points the 3 × 3 × 3 block does not settle).
    fn block(&self, q: DVec3, c: [u64; 3], b: u64, select: &Select, best: &mut Vec<Candidate>) {
        best.clear();
        let range = |a: usize| c[a].saturating_sub(b)..=(c[a] + b).min(self.dims[a] - 1);
        let (x0, x1) = (c[0].saturating_sub(b), (c[0] + b).min(self.dims[0] - 1));
        for z in range(2) {
            for y in range(1) {
                let (lo, hi) = (self.key([x0, y, z]), self.key([x1, y, z]));
                let first = self.keys.partition_point(|&key| key < lo);
                let end = self.keys.partition_point(|&key| key <= hi);
                for s in self.starts[first]..self.starts[end] {
                    select.consider(q, self.sorted[s], self.order[s], best);
                }
            }
        }
    }
}

/// The box of `positions` (finite, checked by the caller).
fn bounds(positions: &[DVec3]) -> (DVec3, DVec3) {
    positions.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// The cell side whose mean occupancy is about `OCCUPANCY_PER_K · k`, from the occupancy of
/// every level of the Morton hierarchy over the cube of side `extent` at `min`.
fn cell_side(positions: &[DVec3], min: DVec3, extent: f64, k: usize) -> f64 {
    if positions.len() < 2 || extent <= 0.0 {
        return extent.max(1.0);
    }
    let scale = ((1u64 << 21) - 1) as f64 / extent;
    let mut codes: Vec<u64> = positions
        .par_iter()
        .map(|p| {
            let q = ((*p - min) * scale).max(DVec3::ZERO);
            kdtree::morton3(q.x as u64, q.y as u64, q.z as u64)
        })
        .collect();
    codes.par_sort_unstable();
    // first_level[l]: adjacent pairs of codes first told apart at level l (cells of side
    // extent / 2^l); the occupied cells at level L are 1 + the pairs told apart at l <= L.
    let mut first_level = [0u64; 22];
    for pair in codes.windows(2) {
        let diff = pair[0] ^ pair[1];
        if diff != 0 {
            let bit = 63 - u64::from(diff.leading_zeros());
            first_level[(21 - bit / 3) as usize] += 1;
        }
    }
    let n = positions.len() as f64;
    let target = OCCUPANCY_PER_K * k as f64;
    let mut occupied = 1u64;
    let mut previous = n; // mean occupancy at level 0 (one cell)
    for (level, &split) in first_level.iter().enumerate().skip(1) {
        occupied += split;
        let mean = n / occupied as f64;
        if mean < target {
            // Between level - 1 (mean `previous` >= target) and level (mean < target).
            let coarse = extent / (1u64 << (level - 1)) as f64;
            let dimension = (previous / mean).log2().clamp(1.0, 3.0);
            return coarse * (target / previous).powf(1.0 / dimension);
        }
        previous = mean;
    }
    extent / (1u64 << 21) as f64
}

/// The neighbour rows of every point of `positions` (all finite, fewer than 2^32), k nearest
/// and within `radius` when given; the neighbour lists and the plane fits as `want` says.
pub(crate) fn neighbour_rows(
    positions: &[DVec3],
    k: usize,
    radius: Option<f64>,
    want: Want,
) -> Rows {
    let grid = CellGrid::build(positions, k);
    let tree: OnceLock<PointTree> = OnceLock::new();
    let fallback = |q: DVec3| {
        let tree =
            tree.get_or_init(|| kdtree::build_tree(positions).expect("positions were checked"));
        kdtree::tree_neighbours(tree, positions, q, k, radius)
    };
    let cells = grid.keys.len();
    let tasks: Vec<Rows> = (0..cells.div_ceil(CELLS_PER_TASK))
        .into_par_iter()
        .map(|t| {
            let range = t * CELLS_PER_TASK..((t + 1) * CELLS_PER_TASK).min(cells);
            let query = Query {
                grid: &grid,
                positions,
                select: Select {
                    k,
                    radius,
                    r2: radius.map(|r| r * r),
                },
                want,
                fallback: &fallback,
            };
            query.cells(range)
        })
        .collect();
    let n = positions.len();
    let mut rows = Rows {
        order: grid.order,
        counts: Vec::with_capacity(if want.lists { n } else { 0 }),
        flat: Vec::with_capacity(if want.lists { n * k } else { 0 }),
        reach: Vec::with_capacity(n),
        fallbacks: 0,
        fits: Vec::with_capacity(if want.fits { n } else { 0 }),
    };
    for task in tasks {
        rows.counts.extend(task.counts);
        rows.flat.extend(task.flat);
        rows.reach.extend(task.reach);
        rows.fits.extend(task.fits);
        rows.fallbacks += task.fallbacks;
    }
    rows
}

/// A candidate neighbour: squared distance, position, input index.
#[derive(Clone, Copy)]
struct Candidate {
    d2: f64,
    p: DVec3,
    index: u32,
}

/// Which candidates are kept: the `k` first in canonical order within the radius.
struct Select {
    k: usize,
    radius: Option<f64>,
    r2: Option<f64>,
}

impl Select {
    /// Offers the point `p` (input index `index`) as a neighbour of `q`.
    #[inline]
    fn consider(&self, q: DVec3, p: DVec3, index: u32, best: &mut Vec<Candidate>) {
        let d2 = squared_distance(q, p);
        if self.r2.is_some_and(|r2| d2 > r2) {
            return;
        }
        let full = best.len() == self.k;
        if full {
            let worst = &best[self.k - 1];
            // Most candidates end here, on one comparison.
            if d2 > worst.d2 {
                return;
            }
        }
        let candidate = Candidate { d2, p, index };
        if full {
            if !before(&candidate, &best[self.k - 1]) {
                return;
            }
            best.pop();
        }
        // Insertion by moving larger entries up one by one (k is small).
        best.push(candidate);
        let mut at = best.len() - 1;
        while at > 0 && before(&candidate, &best[at - 1]) {
            best[at] = best[at - 1];
            at -= 1;
        }
        best[at] = candidate;
    }

    /// The distance that decides the answer: the k-th distance, or the radius when fewer
    /// points lie within it (infinite without a radius: all points are needed).
    fn decisive(&self, best: &[Candidate]) -> f64 {
        match (self.radius, best.len() == self.k) {
            (_, true) => best[self.k - 1].d2.sqrt(),
            (Some(r), false) => r,
            (None, false) => f64::INFINITY,
        }
    }

    /// The reach of the answer `best` (see `Neighbourhoods::reach`).
    fn reach(&self, best: &[Candidate]) -> f64 {
        let farthest = best.last().map_or(0.0, |b| b.d2.sqrt());
        match self.radius {
            Some(r) if best.len() < self.k => r,
            _ => farthest,
        }
    }
}

/// Blocks tried by binary search after the 3 × 3 × 3 one, before the kd-tree.
const MAX_BLOCK: u64 = 4;

/// True when `a` comes before `b` in the canonical order.
#[inline]
fn before(a: &Candidate, b: &Candidate) -> bool {
    kdtree::canonical_key_less((a.d2, a.p, a.index), (b.d2, b.p, b.index))
}

/// Relative slack on the squared margin below which candidates are kept for selection: any
/// neighbour that passes the exactness test (distance below the margin, after rounding) has
/// a squared distance well below `margin² · (1 + MARGIN_SLACK)`.
const MARGIN_SLACK: f64 = 1e-9;

/// The candidates of one 3 × 3 × 3 block of cells, structure of arrays (input index, and
/// coordinates as they are, so distances are the same bits as `squared_distance`).
#[derive(Default)]
struct Candidates {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    index: Vec<u32>,
}

impl Candidates {
    fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.index.clear();
    }

    fn push(&mut self, p: DVec3, index: u32) {
        self.x.push(p.x);
        self.y.push(p.y);
        self.z.push(p.z);
        self.index.push(index);
    }

    fn position(&self, j: usize) -> DVec3 {
        DVec3::new(self.x[j], self.y[j], self.z[j])
    }
}

/// How much farther than the last point's k-th neighbour (squared) the first selection looks.
const GUESS_FACTOR: f64 = 1.6;

/// Packs the candidates with squared distance at most `threshold` (with their slots) to the
/// front of `buffer` (as long as `d2s`), without a branch; returns how many.
#[inline]
fn compact(d2s: &[f64], threshold: f64, buffer: &mut [u128]) -> usize {
    let buffer = &mut buffer[..d2s.len()];
    let mut count = 0;
    for (j, &d2) in d2s.iter().enumerate() {
        buffer[count] = pack(d2, j);
        count += usize::from(d2 <= threshold);
    }
    count
}

/// A kept candidate: the bits of its squared distance (non-negative, so they order as the
/// distances do) above its slot among the block's candidates.
#[inline]
fn pack(d2: f64, slot: usize) -> u128 {
    (u128::from(d2.to_bits()) << 32) | slot as u128
}

#[inline]
fn distance2(kept: u128) -> f64 {
    f64::from_bits((kept >> 32) as u64)
}

#[inline]
fn slot(kept: u128) -> usize {
    (kept & 0xffff_ffff) as usize
}

/// Writes to `top` the `k` first of `kept` under the canonical order, in that order (all of
/// them when there are fewer). Keys are compared as integers (distance, then slot): the first
/// `k` are sorted, and each later one that beats the current k-th is inserted by moving larger
/// ones up (candidates come nearest rows first, so most are turned away by one comparison).
/// Only when two candidates at the k-th distance or two chosen ones are at the same distance,
/// where the slot is not the canonical tie-break, is the canonical order (coordinates, then
/// input index) used instead.
fn choose(kept: &[u128], k: usize, candidates: &Candidates, top: &mut Vec<u128>) {
    let bits = |v: u128| (v >> 32) as u64;
    let canonical = |a: &u128, b: &u128| {
        let (ja, jb) = (slot(*a), slot(*b));
        kdtree::canonical_cmp(
            (distance2(*a), candidates.position(ja), candidates.index[ja]),
            (distance2(*b), candidates.position(jb), candidates.index[jb]),
        )
    };
    top.clear();
    let first = kept.len().min(k);
    top.extend_from_slice(&kept[..first]);
    top.sort_unstable();
    if kept.len() > k {
        for &v in &kept[k..] {
            if v < top[k - 1] {
                let mut at = k - 1;
                while at > 0 && top[at - 1] > v {
                    top[at] = top[at - 1];
                    at -= 1;
                }
                top[at] = v;
            }
        }
        let boundary = bits(top[k - 1]);
        let at_boundary = |values: &[u128]| values.iter().filter(|&&v| bits(v) == boundary).count();
        if at_boundary(kept) != at_boundary(top) {
            // A tie across the k-th place: which of them are in depends on the coordinates.
            top.clear();
            top.extend_from_slice(kept);
            top.sort_unstable_by(canonical);
            top.truncate(k);
            return;
        }
    }
    if top.windows(2).any(|w| bits(w[0]) == bits(w[1])) {
        top.sort_unstable_by(canonical);
    }
}

/// One parallel task's view: the grid, what to select and compute, and the kd-tree fallback.
struct Query<'a> {
    grid: &'a CellGrid,
    positions: &'a [DVec3],
    select: Select,
    want: Want,
    fallback: &'a (dyn Fn(DVec3) -> (Vec<u32>, f64) + Sync),
}

impl Query<'_> {
    /// Answers the points of the cells `range` (indices into `grid.keys`).
    ///
    /// For each point, the squared distances to the block's candidates are computed in one
    /// pass, and only candidates closer than the block's margin are kept: when the answer is
    /// exact, every neighbour is among them, and anything farther is never needed. The k
    /// first of those under the canonical order are chosen by a partial selection and a small
    /// sort, without per-point allocation. Points whose answer is not exact from the block go
    /// to the larger blocks and the kd-tree as before, from scratch.
    fn cells(&self, range: std::ops::Range<usize>) -> Rows {
        let grid = self.grid;
        let k = self.select.k;
        let offsets = grid.row_offsets();
        let first_key = grid.keys[range.start];
        let mut cursors = offsets.map(|o| {
            let lo = first_key.saturating_add_signed(o);
            grid.keys.partition_point(|&key| key < lo)
        });
        let points = grid.starts[range.end] - grid.starts[range.start];
        let mut out = Rows {
            order: Vec::new(),
            counts: Vec::with_capacity(if self.want.lists { points } else { 0 }),
            flat: Vec::with_capacity(if self.want.lists { points * k } else { 0 }),
            reach: Vec::with_capacity(points),
            fallbacks: 0,
            fits: Vec::with_capacity(if self.want.fits { points } else { 0 }),
        };
        let mut candidates = Candidates::default();
        let mut d2s: Vec<f64> = Vec::new();
        let mut buffer: Vec<u128> = Vec::new();
        let mut kept: Vec<u128> = Vec::with_capacity(k);
        // A guess of the squared k-th distance, from the last point answered in the block: the
        // neighbours of a point are usually about as far as those of the point before.
        let mut guess = f64::INFINITY;
        let mut chosen: Vec<DVec3> = Vec::with_capacity(k);
        let mut best: Vec<Candidate> = Vec::with_capacity(k + 1);
        let r2 = self.select.r2.unwrap_or(f64::INFINITY);
        for cell in range {
            let key = grid.keys[cell];
            candidates.clear();
            for (cursor, &offset) in cursors.iter_mut().zip(&offsets) {
                let lo = key.saturating_add_signed(offset);
                while *cursor < grid.keys.len() && grid.keys[*cursor] < lo {
                    *cursor += 1;
                }
                let mut end = *cursor;
                while end < grid.keys.len() && grid.keys[end] <= lo + 2 {
                    end += 1;
                }
                for s in grid.starts[*cursor]..grid.starts[end] {
                    candidates.push(grid.sorted[s], grid.order[s]);
                }
            }
            let c = grid.unkey(key);
            for s in grid.starts[cell]..grid.starts[cell + 1] {
                let q = grid.sorted[s];
                let margin = grid.margin(q, c, 1);
                let threshold = if margin > 0.0 {
                    (margin * margin * (1.0 + MARGIN_SLACK)).min(r2)
                } else {
                    -1.0
                };
                // Distances in one pass over the arrays (the same sum as `squared_distance`).
                let n = candidates.index.len();
                let (xs, ys, zs) = (&candidates.x[..n], &candidates.y[..n], &candidates.z[..n]);
                d2s.clear();
                d2s.extend((0..n).map(|j| {
                    let (dx, dy, dz) = (q.x - xs[j], q.y - ys[j], q.z - zs[j]);
                    dx * dx + dy * dy + dz * dz
                }));
                if buffer.len() < n {
                    buffer.resize(n, 0);
                }
                // First with the guess (fewer to choose from); again with the full threshold
                // when fewer than k are within the guess.
                let first = threshold.min(guess);
                let mut count = compact(&d2s, first, &mut buffer);
                if count < k && first < threshold {
                    count = compact(&d2s, threshold, &mut buffer);
                }
                choose(&buffer[..count], k, &candidates, &mut kept);
                let decisive = match (self.select.radius, kept.len() == k) {
                    (_, true) => distance2(kept[k - 1]).sqrt(),
                    (Some(r), false) => r,
                    (None, false) => f64::INFINITY,
                };
                if decisive < margin {
                    if kept.len() == k {
                        guess = distance2(kept[k - 1]) * GUESS_FACTOR;
                    }
                    self.emit_kept(&kept, &candidates, &mut chosen, &mut out);
                } else {
                    self.retry(q, c, &mut best, &mut chosen, &mut out);
                }
            }
        }
        out
    }

    /// Writes an answer found in the 3 × 3 × 3 block (`kept`: squared distance and candidate).
    fn emit_kept(
        &self,
        kept: &[u128],
        candidates: &Candidates,
        chosen: &mut Vec<DVec3>,
        out: &mut Rows,
    ) {
        if self.want.lists {
            out.counts.push(kept.len() as u32);
            out.flat
                .extend(kept.iter().map(|&v| candidates.index[slot(v)]));
        }
        let farthest = kept.last().map_or(0.0, |&v| distance2(v).sqrt());
        out.reach.push(match self.select.radius {
            Some(r) if kept.len() < self.select.k => r,
            _ => farthest,
        });
        if self.want.fits {
            chosen.clear();
            chosen.extend(kept.iter().map(|&v| candidates.position(slot(v))));
            out.fits.push(fit::fit_points(chosen));
        }
    }

    /// Answers `q` (in cell `c`) from larger blocks of cells, else from the kd-tree.
    fn retry(
        &self,
        q: DVec3,
        c: [u64; 3],
        best: &mut Vec<Candidate>,
        chosen: &mut Vec<DVec3>,
        out: &mut Rows,
    ) {
        let (grid, select) = (self.grid, &self.select);
        let mut b = 1;
        let mut settled = false;
        while b < MAX_BLOCK {
            b += 1;
            grid.block(q, c, b, select, best);
            if select.decisive(best) < grid.margin(q, c, b) {
                settled = true;
                break;
            }
        }
        if settled {
            if self.want.lists {
                out.counts.push(best.len() as u32);
                out.flat.extend(best.iter().map(|b| b.index));
            }
            out.reach.push(select.reach(best));
            if self.want.fits {
                chosen.clear();
                chosen.extend(best.iter().map(|b| b.p));
                out.fits.push(fit::fit_points(chosen));
            }
            return;
        }
        let (row, reach) = (self.fallback)(q);
        if self.want.fits {
            out.fits.push(fit::plane_fit(self.positions, &row));
        }
        if self.want.lists {
            out.counts.push(row.len() as u32);
            out.flat.extend(row);
        }
        out.reach.push(reach);
        out.fallbacks += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::normals::estimate;

    #[test]
    fn keys_round_trip_and_rows_of_three_cells_are_contiguous() {
        let positions: Vec<DVec3> = (0..1000)
            .map(|i| DVec3::new((i % 10) as f64, ((i / 10) % 10) as f64, (i / 100) as f64))
            .collect();
        let grid = CellGrid::build(&positions, 16);
        for &key in &grid.keys {
            assert_eq!(grid.key(grid.unkey(key)), key);
        }
        let c = [3, 4, 5];
        let left = grid.key([2, 4, 5]);
        assert_eq!(grid.key(c) - 1, left);
        assert_eq!(grid.key(c) + 1, grid.key([4, 4, 5]));
        assert_eq!(
            (grid.key(c) as i64 + grid.row_offsets()[5]) as u64,
            grid.key([2, 3, 4])
        );
    }

    #[test]
    fn the_cell_side_follows_the_density_of_a_plane() {
        let mut rng = crate::sample::Rng::new(5);
        let positions: Vec<DVec3> = (0..40_000)
            .map(|_| DVec3::new(rng.range(0.0, 1.0), rng.range(0.0, 1.0), 0.0))
            .collect();
        let side = cell_side(&positions, DVec3::ZERO, 1.0, 16);
        // 8 points per cell of a unit square holding 40 000: side about sqrt(8 / 40 000).
        let expected = (8.0f64 / 40_000.0).sqrt();
        assert!(
            side > 0.7 * expected && side < 1.4 * expected,
            "side {side} vs {expected}"
        );
    }

    /// The k smallest of all points under the canonical order, by brute force.
    fn brute_force(positions: &[DVec3], q: DVec3, k: usize, radius: Option<f64>) -> Vec<u32> {
        let mut all: Vec<(f64, DVec3, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| (squared_distance(q, *p), *p, i as u32))
            .filter(|(d2, _, _)| !matches!(radius, Some(r) if *d2 > r * r))
            .collect();
        all.sort_by(|a, b| kdtree::canonical_cmp(*a, *b));
        all.truncate(k);
        all.iter().map(|a| a.2).collect()
    }

    /// Clouds that stress the grid: a surface, a dense cluster beside sparse outliers, a
    /// lattice full of exact distance ties, duplicates.
    fn awkward_clouds() -> Vec<Vec<DVec3>> {
        let mut rng = crate::sample::Rng::new(9);
        let sphere = crate::sample::Shape::standard("sphere", 1.0)
            .expect("sphere")
            .sample(3000, &mut crate::sample::Rng::new(2))
            .positions;
        let mut clustered: Vec<DVec3> = (0..2000)
            .map(|_| {
                DVec3::new(
                    rng.range(0.0, 0.01),
                    rng.range(0.0, 0.01),
                    rng.range(0.0, 0.01),
                )
            })
            .collect();
        clustered.extend(
            (0..30).map(|_| DVec3::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0), 0.0)),
        );
        let lattice: Vec<DVec3> = (0..1500)
            .map(|i| DVec3::new((i % 15) as f64, ((i / 15) % 10) as f64, (i / 150) as f64))
            .collect();
        let mut duplicates = vec![DVec3::new(1.0, 2.0, 3.0); 40];
        duplicates.extend((0..200).map(|i| DVec3::new(i as f64 * 0.1, 0.0, 0.0)));
        vec![sphere, clustered, lattice, duplicates]
    }

    #[test]
    fn grid_neighbours_equal_brute_force_and_the_kd_tree() {
        for positions in awkward_clouds() {
            for (k, radius) in [(16, None), (5, None), (8, Some(1.5)), (30, Some(0.05))] {
                let params = estimate::NormalParams { k, radius };
                let grid = estimate::neighbourhoods(&positions, &params).expect("valid");
                let tree = kdtree::build_tree(&positions).expect("tree");
                let reference = estimate::neighbourhoods_in(&tree, &positions, &params);
                for (i, q) in positions.iter().enumerate().step_by(7) {
                    let expected = brute_force(&positions, *q, k, radius);
                    assert_eq!(grid.of(i), expected.as_slice(), "grid, point {i}, k {k}");
                    assert_eq!(reference.of(i), expected.as_slice(), "tree, point {i}");
                    assert_eq!(grid.reach(i), reference.reach(i));
                }
            }
        }
    }

    #[test]
    fn fits_found_with_the_neighbours_equal_fits_of_the_reference_lists_bitwise() {
        let mut clouds = awkward_clouds();
        // A denser surface, so that the guessed threshold is used and sometimes too small.
        clouds.push(
            crate::sample::Shape::standard("torus", 1.0)
                .expect("torus")
                .sample(20_000, &mut crate::sample::Rng::new(4))
                .positions,
        );
        for positions in clouds {
            for (k, radius) in [(16, None), (5, None), (8, Some(1.5)), (30, Some(0.05))] {
                let params = estimate::NormalParams { k, radius };
                let tree = kdtree::build_tree(&positions).expect("tree");
                let reference = estimate::neighbourhoods_in(&tree, &positions, &params);
                let expected = estimate::estimate_from(&positions, &reference);
                let (fits, reach) = estimate::fits_and_reach(&positions, &params).expect("fits");
                let (graph, both) =
                    estimate::neighbourhoods_and_fits(&positions, &params).expect("both");
                for (i, &r) in reach.iter().enumerate() {
                    let bits = |n: DVec3| n.to_array().map(f64::to_bits);
                    assert_eq!(
                        bits(fits.normals[i]),
                        bits(expected.normals[i]),
                        "point {i}"
                    );
                    assert_eq!(
                        fits.confidence[i].to_bits(),
                        expected.confidence[i].to_bits()
                    );
                    assert_eq!(bits(both.normals[i]), bits(expected.normals[i]));
                    assert_eq!(r, reference.reach(i), "reach of point {i}, k {k}");
                    assert_eq!(graph.of(i), reference.of(i), "point {i}, k {k}");
                }
            }
        }
    }
}
