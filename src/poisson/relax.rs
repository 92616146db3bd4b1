//! Matrix-free block Gauss–Seidel for the fine levels: the rows of `L + α S` are never
//! stored. Each sweep walks the level's Z-order blocks (the unit of `multigrid::Blocks`, 8
//! colours, blocks of one colour relaxed in parallel), row by row along z in a wavefront
//! that gives the colour-by-colour result bit for bit while keeping only a few rows of the
//! level's arrays in use (see `wavefront`; out of core this matters). For each block it
//! builds a small dense grid of the node indices in the block and a halo of 2 cells (from the
//! Z-order ranges of the 27 surrounding blocks), so a node's 5×5×5 neighbours are array
//! lookups.
//!
//! Stiffness: interior nodes (at least 3 cells from the faces of the cube, where the 1-D
//! integrals do not depend on the position) share one stencil per level; other nodes get
//! their own window of exact integrals. Screening: the term `α Σₛ wₛ Bₙ(s) χ_d(s)` is kept
//! matrix-free by holding `χ_d(s) = Σ_q B_q(s) x_q` at every screening sample of the level and
//! updating it whenever a node near the sample changes, so a node's update reads 27 samples
//! instead of 27×27 products. Samples reach two cells (node ↔ sample ↔ node), inside the
//! block colouring's separation, so the result is that of the sequential sweep in (colour,
//! block, node) order, whatever the thread count.
//!
//! Memory: the level's vectors (`x`, `b`, per-sample values) plus a 20³ grid per thread;
//! nothing grows with the number of couplings. Out of core, a level whose arrays exceed the
//! walk window is relaxed over copies in walk order (`row_major`), read front to back.
//!
//! The same blocks also serve the constraints (`subtract_near_couplings`, with
//! `AncestorField` and its `Pairing`s, after the operator): a level's couplings to the
//! splatted field, or to the coarser coefficients, at its own depth and the few above it,
//! summed over dense grids of each block's cells and their ancestors.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use crate::error::Result;
use crate::octree::NodeKey;
use crate::poisson::density::ScreenSample;
use crate::poisson::elements::{Elements, Pairing, RingFactors};
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::tree::{offset125, Hierarchy, NONE};

mod row_major;
use row_major::RowMajorLevel;

/// Radius of the same-level couplings, in cells (degree 2; degree 1 uses part of it).
const REACH: i64 = 2;

/// Level of a block below its nodes' level (as `multigrid::BLOCK_SPAN`).
const BLOCK_SPAN: u8 = 4;

/// One level's operator `L + α S`, applied without stored rows.
pub(crate) struct LevelOperator<'a> {
    tree: &'a Hierarchy,
    elements: &'a Elements,
    depth: u8,
    alpha: f64,
    /// The level's node cells (the tree's, or their copy in walk order).
    coords: &'a [[u32; 3]],
    samples: &'a [ScreenSample],
    index_of: &'a [u32],
    rings: &'a [RingFactors],
    /// The interior stencil's off-diagonal entries as rows along x: each row's step in a
    /// block's grid (to offset −2 in x) and its five values (the centre's is zero).
    stencil: Vec<(isize, [f64; 5])>,
    /// Steps in a block's grid to the 27 cells around a node (x fastest).
    near: [isize; 27],
    /// The interior stencil's diagonal.
    stencil_diag: f64,
    blocks: LevelBlocks,
    /// The z-cells `lo..hi` whose nodes are relaxed (every node without it); the others keep
    /// their values (a slab task's region, `poisson::slab`).
    z_cells: Option<(i64, i64)>,
    /// The z-cells whose nodes the residual sums (every relaxed node without it).
    measured: Option<(i64, i64)>,
}

/// A block: its Z-order node range and the cell range it covers (`origin`, `side` cells a
/// side, halo excluded).
#[derive(Clone, Copy, Debug)]
struct Block {
    first: usize,
    end: usize,
    origin: [i64; 3],
    side: i64,
    /// Where the block's nodes start in the level's key order (`first`, unless the level's
    /// arrays were copied in walk order, `RowMajorLevel`): residual sums run in this order.
    rank: usize,
}

/// The level's blocks, in the order a sweep relaxes them.
struct LevelBlocks {
    /// A sweep's steps along z, each a few phases in order; the blocks of one phase (one
    /// colour, one row of blocks along z) are relaxed in parallel. See `wavefront`.
    steps: Vec<Vec<Vec<Block>>>,
    /// Every block's ancestor key with its node range, in key order: the halo lookups search
    /// this (one entry per block) instead of the level's keys.
    ranges: Vec<(u64, u32, u32)>,
    /// Depth of the blocks' ancestor cells (`depth − span`).
    span: u8,
    single: bool,
}

impl LevelBlocks {
    fn new(keys: &[NodeKey], coords: &[[u32; 3]], depth: u8) -> LevelBlocks {
        let span = BLOCK_SPAN.min(depth.saturating_sub(1));
        let side = 1i64 << span;
        if side <= REACH || coords.is_empty() {
            // Same-colour blocks would couple: relax the level as one block, in order.
            let size = 1i64 << depth;
            return LevelBlocks {
                steps: vec![vec![vec![Block {
                    first: 0,
                    end: coords.len(),
                    origin: [0; 3],
                    side: size,
                    rank: 0,
                }]]],
                ranges: Vec::new(),
                span,
                single: true,
            };
        }
        let mut colours = vec![Vec::new(); 8];
        let ranges = prefix_ranges(keys, 3 * u32::from(span));
        for &(_, first, end) in &ranges {
            let (first, end) = (first as usize, end as usize);
            let b = coords[first].map(|v| i64::from(v >> span));
            let colour = ((b[0] & 1) | (b[1] & 1) << 1 | (b[2] & 1) << 2) as usize;
            colours[colour].push(Block {
                first,
                end,
                origin: b.map(|v| v * side),
                side,
                rank: first,
            });
        }
        let rows = (1usize << depth) >> span;
        LevelBlocks {
            steps: wavefront_steps(&colours, rows),
            ranges,
            span,
            single: false,
        }
    }

    /// The node range of the block with ancestor key `key` (empty when there is none).
    fn range_of(&self, key: u64) -> std::ops::Range<usize> {
        match self.ranges.binary_search_by_key(&key, |r| r.0) {
            Ok(i) => self.ranges[i].1 as usize..self.ranges[i].2 as usize,
            Err(_) => 0..0,
        }
    }

    /// Calls `f` with the node ranges of `block` and of the (up to 26) blocks around it at
    /// `depth` (the whole level, of `len` nodes, when the level is one block).
    fn for_halo_ranges(
        &self,
        depth: u8,
        block: &Block,
        len: usize,
        mut f: impl FnMut(std::ops::Range<usize>),
    ) {
        if self.single {
            f(0..len);
            return;
        }
        let blocks_per_side = 1i64 << (depth - self.span);
        let b = block.origin.map(|v| v / block.side);
        for oz in -1..=1 {
            for oy in -1..=1 {
                for ox in -1..=1 {
                    let nb = [b[0] + ox, b[1] + oy, b[2] + oz];
                    if nb.iter().any(|&v| !(0..blocks_per_side).contains(&v)) {
                        continue;
                    }
                    if [ox, oy, oz] == [0, 0, 0] {
                        f(block.first..block.end);
                    } else {
                        let key = NodeKey::from_coords(nb[0] as u32, nb[1] as u32, nb[2] as u32).0;
                        f(self.range_of(key));
                    }
                }
            }
        }
    }

    /// A sweep's phases, in order.
    fn phases(&self) -> impl Iterator<Item = &Vec<Block>> {
        self.steps.iter().flatten()
    }

    /// `passes` passes over the level (sweeps, then perhaps a pass that only reads) fused
    /// into one walk along z: pass `p`'s step `k` comes at global step `k + p`, after the
    /// steps of the passes before it. Each pass alone is a sweep's order, and pass `p + 1`
    /// reaches a row only after pass `p` has finished it and both rows around it (a step
    /// finishes an even row and the odd row below it, and neighbours are at most one row
    /// apart), while pass `p` never comes back to a row pass `p + 1` has reached; so every
    /// block sees its neighbours exactly as in `passes` sweeps one after the other, and the
    /// values are the same bit for bit. Out of core, the passes' rows are about `2 passes +
    /// 3` rows of the level in flight, instead of the whole level read once per pass.
    fn fused(&self, passes: usize) -> Vec<(usize, &[Block])> {
        fused_order(&self.steps, passes)
    }

    /// Every block in key order (for passes without colours).
    fn in_key_order(&self) -> Vec<Block> {
        let mut all: Vec<Block> = self.phases().flatten().copied().collect();
        all.sort_unstable_by_key(|b| b.first);
        all
    }
}

/// The phases of a sweep over blocks in 8 colours (`colours[c]`, in key order; `rows` rows
/// of blocks along z): the result, bit for bit, of relaxing colour 0 everywhere, then colour
/// 1, and so on, in an order that walks the level along z once instead of once per colour.
///
/// Only neighbouring blocks interact (the couplings and the screening samples reach two
/// cells, less than a block), and same-coloured blocks are never neighbours, so any order in
/// which each block comes after its lower-coloured neighbours and before its higher-coloured
/// ones gives the same values and the same order of additions into every shared sample.
/// Colours 0–3 lie on even rows, 4–7 on odd rows, and neighbours are at most one row apart:
/// even row 0 (colours 0, 1, 2, 3 in turn), even row 2, odd row 1 (colours 4–7), even row 4,
/// odd row 3, ... is such an order. An out-of-core sweep then keeps about three rows of the
/// level's arrays in memory instead of re-reading the whole level for each colour.
#[cfg(test)]
fn wavefront(colours: &[Vec<Block>], rows: usize) -> Vec<Vec<Block>> {
    wavefront_steps(colours, rows)
        .into_iter()
        .flatten()
        .collect()
}

/// `wavefront`'s phases grouped in steps: step `k` is even row `2k` (colours 0–3) and then
/// odd row `2k − 1` (colours 4–7); steps without blocks are kept (empty), so that step
/// indices are row indices for `LevelBlocks::fused`.
fn wavefront_steps(colours: &[Vec<Block>], rows: usize) -> Vec<Vec<Vec<Block>>> {
    let row_of = |b: &Block| (b.origin[2] / b.side) as usize;
    // by_row[r][c]: the blocks of colour c on row r, in key order.
    let mut by_row = vec![vec![Vec::new(); 8]; rows];
    for (c, blocks) in colours.iter().enumerate() {
        for b in blocks {
            by_row[row_of(b)][c].push(*b);
        }
    }
    let mut steps = Vec::new();
    for k in 0..=rows / 2 {
        let mut step = Vec::new();
        let mut emit = |row: usize, colours: std::ops::Range<usize>| {
            for c in colours {
                let phase = std::mem::take(&mut by_row[row][c]);
                if !phase.is_empty() {
                    step.push(phase);
                }
            }
        };
        if 2 * k < rows {
            emit(2 * k, 0..4);
        }
        if k >= 1 && 2 * k - 1 < rows {
            emit(2 * k - 1, 4..8);
        }
        steps.push(step);
    }
    steps
}

/// `LevelBlocks::fused` over the steps of `wavefront_steps`.
fn fused_order(steps: &[Vec<Vec<Block>>], passes: usize) -> Vec<(usize, &[Block])> {
    let mut order = Vec::new();
    for t in 0..(steps.len() + passes).saturating_sub(1) {
        for pass in 0..passes {
            let Some(k) = t.checked_sub(pass).filter(|&k| k < steps.len()) else {
                continue;
            };
            order.extend(steps[k].iter().map(|phase| (pass, phase.as_slice())));
        }
    }
    order
}

/// The screening samples in the 27 cells around one node, each with the node's basis
/// function at it, in the order `for_samples_near` gives them.
struct NearSamples {
    items: [(u32, f64); 27],
    len: usize,
}

impl NearSamples {
    fn new() -> NearSamples {
        NearSamples {
            items: [(0, 0.0); 27],
            len: 0,
        }
    }
}

/// A thread's dense grid of node indices around one block.
struct LocalGrid {
    /// The current coefficient of each cell's node (zero where there is none).
    x: Vec<f64>,
    /// The screening sample of each cell's node (`NONE` where there is none).
    sample: Vec<u32>,
    /// Cell of grid entry 0.
    origin: [i64; 3],
    side: i64,
}

impl LocalGrid {
    fn new() -> LocalGrid {
        LocalGrid {
            x: Vec::new(),
            sample: Vec::new(),
            origin: [0; 3],
            side: 0,
        }
    }

    /// Index in `cells` of cell `c` (inside the grid).
    #[inline]
    fn index(&self, c: [i64; 3]) -> usize {
        let l = [
            c[0] - self.origin[0],
            c[1] - self.origin[1],
            c[2] - self.origin[2],
        ];
        (l[0] + self.side * (l[1] + self.side * l[2])) as usize
    }

    /// Linear step of offset `o` in `cells`.
    #[inline]
    fn step(&self, o: [i64; 3]) -> isize {
        (o[0] + self.side * (o[1] + self.side * o[2])) as isize
    }
}

impl<'a> LevelOperator<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        tree: &'a Hierarchy,
        elements: &'a Elements,
        depth: u8,
        alpha: f64,
        samples: &'a [ScreenSample],
        index_of: &'a [u32],
        rings: &'a [RingFactors],
    ) -> LevelOperator<'a> {
        let size = 1u32 << depth;
        // Any interior cell gives the interior stencil (the integrals are translation
        // invariant there); for tiny levels no node is interior and it is unused.
        let centre = [size / 2; 3];
        let window = elements.window(depth, centre, depth, centre);
        let mut rows = [[0.0; 5]; 25];
        let mut stencil_diag = 0.0;
        for slot in 0..125 {
            let o = offset125(slot);
            let inside = (0..3).all(|a| window.lo[a] <= o[a] && o[a] <= window.hi[a]);
            if !inside {
                continue;
            }
            let v = window.stiffness(o);
            if o == [0, 0, 0] {
                stencil_diag = v;
            } else {
                rows[(o[1] + 2 + 5 * (o[2] + 2)) as usize][(o[0] + 2) as usize] = v;
            }
        }
        let level = tree.level(depth);
        let blocks = LevelBlocks::new(&level.keys, &level.coords, depth);
        let side = blocks.phases().flatten().next().map_or(1, |b| b.side) + 2 * REACH;
        let step = |o: [i64; 3]| (o[0] + side * (o[1] + side * o[2])) as isize;
        let stencil = rows
            .iter()
            .enumerate()
            .filter(|(_, row)| row.iter().any(|&v| v != 0.0))
            .map(|(r, row)| (step([-2, r as i64 % 5 - 2, r as i64 / 5 - 2]), *row))
            .collect();
        let near = std::array::from_fn(|slot| {
            let s = slot as i64;
            step([s % 3 - 1, (s / 3) % 3 - 1, s / 9 - 1])
        });
        LevelOperator {
            tree,
            elements,
            depth,
            alpha,
            coords: &level.coords,
            samples,
            index_of,
            rings,
            stencil,
            near,
            stencil_diag,
            blocks,
            z_cells: None,
            measured: None,
        }
    }

    /// The same operator relaxing only the nodes whose z-cell is in `lo..hi` (a slab and
    /// its halo); the others keep the values they have, fixed boundary values of the region.
    /// Blocks are visited in the same order, so over the whole level it is the plain relax.
    pub(crate) fn within_z(mut self, lo: u32, hi: u32) -> LevelOperator<'a> {
        self.z_cells = Some((i64::from(lo), i64::from(hi)));
        self
    }

    /// The same operator summing the residual over the relaxed nodes whose z-cell is in
    /// `lo..hi` only (a slab task's own nodes).
    pub(crate) fn measuring_z(mut self, lo: u32, hi: u32) -> LevelOperator<'a> {
        self.measured = Some((i64::from(lo), i64::from(hi)));
        self
    }

    /// True when node `n`'s residual is summed.
    #[inline]
    fn node_measured(&self, n: usize) -> bool {
        self.node_active(n)
            && match self.measured {
                Some((lo, hi)) => {
                    let z = i64::from(self.coords[n][2]);
                    lo <= z && z < hi
                }
                None => true,
            }
    }

    /// True when `block` holds nodes of the relaxed region.
    fn block_active(&self, block: &Block) -> bool {
        match self.z_cells {
            Some((lo, hi)) => block.origin[2] < hi && block.origin[2] + block.side > lo,
            None => true,
        }
    }

    /// True when node `n` is relaxed.
    #[inline]
    fn node_active(&self, n: usize) -> bool {
        match self.z_cells {
            Some((lo, hi)) => {
                let z = i64::from(self.coords[n][2]);
                lo <= z && z < hi
            }
            None => true,
        }
    }

    /// True when cell `c` is far enough from the faces for the interior stencil (the same
    /// test `Elements::window` uses for its cache).
    fn interior(&self, c: [u32; 3]) -> bool {
        let size = 1u64 << self.depth;
        c.iter().all(|&v| v >= 3 && u64::from(v) + 4 <= size)
    }

    /// Fills `grid` with the node indices of `block` and its halo, their coefficients (from
    /// `read_x`) and their samples.
    fn fill_grid(&self, block: &Block, grid: &mut LocalGrid, read_x: &impl Fn(usize) -> f64) {
        grid.side = block.side + 2 * REACH;
        grid.origin = block.origin.map(|v| v - REACH);
        let n = (grid.side * grid.side * grid.side) as usize;
        grid.x.clear();
        grid.x.resize(n, 0.0);
        grid.sample.clear();
        grid.sample.resize(n, NONE);
        let lo = grid.origin;
        let hi = grid.origin.map(|v| v + grid.side);
        let place = |range: std::ops::Range<usize>| {
            for i in range {
                let c = self.coords[i].map(i64::from);
                if (0..3).all(|a| lo[a] <= c[a] && c[a] < hi[a]) {
                    let at = grid.index(c);
                    grid.x[at] = read_x(i);
                    grid.sample[at] = self.index_of[i];
                }
            }
        };
        self.blocks
            .for_halo_ranges(self.depth, block, self.coords.len(), place);
    }

    /// Row `n` of the operator split as (off-diagonal part times `x`, diagonal), with the
    /// screening read from the per-sample values `chi` (which include node `n`'s own
    /// contribution, removed here). The screening samples near `n`, with `B_n` at each, are
    /// left in `near` for the update that follows, which needs the same list.
    #[inline]
    fn row_parts(
        &self,
        n: usize,
        grid: &LocalGrid,
        read_chi: &impl Fn(usize) -> f64,
        near: &mut NearSamples,
    ) -> (f64, f64) {
        let c = self.coords[n];
        let base = grid.index(c.map(i64::from)) as isize;
        let mut off = 0.0;
        let mut diag;
        if self.interior(c) {
            diag = self.stencil_diag;
            // Cells without a node hold zero.
            for &(step, row) in &self.stencil {
                let at = (base + step) as usize;
                let x = &grid.x[at..at + 5];
                off +=
                    row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3] + row[4] * x[4];
            }
        } else {
            let window = self.elements.window(self.depth, c, self.depth, c);
            diag = 0.0;
            for oz in window.lo[2]..=window.hi[2] {
                for oy in window.lo[1]..=window.hi[1] {
                    for ox in window.lo[0]..=window.hi[0] {
                        let o = [ox, oy, oz];
                        if o == [0, 0, 0] {
                            diag = window.stiffness(o);
                            continue;
                        }
                        off += window.stiffness(o) * grid.x[(base + grid.step(o)) as usize];
                    }
                }
            }
        }
        near.len = 0;
        if self.alpha > 0.0 {
            let xn = grid.x[base as usize];
            let (mut s_off, mut s_diag) = (0.0, 0.0);
            for_samples_near(self, grid, base, |s, bn| {
                let w = self.samples[s].weight * bn;
                s_diag += w * bn;
                s_off += w * (read_chi(s) - bn * xn);
                near.items[near.len] = (s as u32, bn);
                near.len += 1;
            });
            off += self.alpha * s_off;
            diag += self.alpha * s_diag;
        }
        (off, diag)
    }

    /// `sweeps` Gauss–Seidel sweeps on `A x = b`, from `x`; returns the final `χ_d` at the
    /// samples (for the residual), in an array placed by `scratch`.
    ///
    /// # Errors
    /// `Error::Io` from the scratch file.
    pub(crate) fn gauss_seidel(
        &self,
        b: &[f64],
        x: &mut [f64],
        sweeps: u32,
        scratch: &Scratch,
    ) -> Result<MappedVec<f64>> {
        Ok(self.relax(b, x, sweeps, false, scratch)?.0)
    }

    /// `sweeps` Gauss–Seidel sweeps on `A x = b`, from `x`, and then, with `residual`, the
    /// residual norm `‖b − A x‖₂` (what [`LevelOperator::residual_norm`] gives, bit for bit).
    /// The sweeps and the residual's pass are fused into walks along z (`LevelBlocks::fused`)
    /// of as many passes as `scratch`'s window allows, so out of core the level's arrays are
    /// read about once per walk instead of once per sweep. A level whose arrays do not fit
    /// in the window is first copied in walk order (`RowMajorLevel`), so that each walk
    /// reads them front to back instead of a block here and there; the values do not depend
    /// on either.
    ///
    /// # Errors
    /// `Error::Io` from the scratch file.
    pub(crate) fn relax(
        &self,
        b: &[f64],
        x: &mut [f64],
        sweeps: u32,
        residual: bool,
        scratch: &Scratch,
    ) -> Result<(MappedVec<f64>, Option<f64>)> {
        let window = scratch.window_bytes();
        let group = self.passes_per_walk(window);
        if !self.blocks.single && self.walk_bytes() > window {
            return self.relax_row_major(b, x, sweeps, residual, group, scratch);
        }
        self.relax_in_walks(b, x, sweeps, residual, group, scratch)
    }

    /// [`LevelOperator::relax`] with walks of at most `group` sweeps, over the arrays in
    /// key order.
    pub(crate) fn relax_in_walks(
        &self,
        b: &[f64],
        x: &mut [f64],
        sweeps: u32,
        residual: bool,
        group: u32,
        scratch: &Scratch,
    ) -> Result<(MappedVec<f64>, Option<f64>)> {
        let mut chi_values = self.initial_values(x, scratch)?;
        let residual = self.walks(b, x, &mut chi_values, sweeps, residual, group);
        Ok((chi_values, residual))
    }

    /// [`LevelOperator::relax_in_walks`] over a copy of the level's arrays in walk order:
    /// the same values, bit for bit, and the same residual.
    pub(crate) fn relax_row_major(
        &self,
        b: &[f64],
        x: &mut [f64],
        sweeps: u32,
        residual: bool,
        group: u32,
        scratch: &Scratch,
    ) -> Result<(MappedVec<f64>, Option<f64>)> {
        let mut chi_values = self.initial_values(x, scratch)?;
        let RowMajorLevel {
            moves,
            blocks,
            coords,
            index_of,
            samples,
            rings,
            b: walk_b,
            x: mut walk_x,
            chi: mut walk_chi,
        } = RowMajorLevel::new(self, b, x, &chi_values, scratch)?;
        let operator = LevelOperator {
            tree: self.tree,
            elements: self.elements,
            depth: self.depth,
            alpha: self.alpha,
            coords: &coords,
            samples: &samples,
            index_of: &index_of,
            rings: &rings,
            stencil: self.stencil.clone(),
            near: self.near,
            stencil_diag: self.stencil_diag,
            blocks,
            z_cells: self.z_cells,
            measured: self.measured,
        };
        let residual = operator.walks(&walk_b, &mut walk_x, &mut walk_chi, sweeps, residual, group);
        row_major::copy_back(&moves, &walk_x, &walk_chi, x, &mut chi_values);
        Ok((chi_values, residual))
    }

    /// The samples' values `χ_d(s)` for `x`, in an array placed by `scratch`.
    fn initial_values(&self, x: &[f64], scratch: &Scratch) -> Result<MappedVec<f64>> {
        let mut chi_values: MappedVec<f64> = scratch.zeroed(self.samples.len(), "sample-values")?;
        self.initial_chi(x, &mut chi_values);
        Ok(chi_values)
    }

    /// `sweeps` sweeps from `x` with `chi` the samples' values for it, in walks of at most
    /// `group` passes, and the residual's pass after the last sweep when `residual`.
    fn walks(
        &self,
        b: &[f64],
        x: &mut [f64],
        chi_values: &mut [f64],
        sweeps: u32,
        residual: bool,
        group: u32,
    ) -> Option<f64> {
        let group = group.max(1);
        let shared = as_atomic(bytemuck::cast_slice_mut(x));
        let chi = as_atomic(bytemuck::cast_slice_mut(chi_values));
        let read_x = |j: usize| f64::from_bits(shared[j].load(Ordering::Relaxed));
        let read_chi = |s: usize| f64::from_bits(chi[s].load(Ordering::Relaxed));
        let squares = std::sync::Mutex::new(Vec::new());
        let mut done = 0;
        loop {
            let fused = (sweeps - done).min(group);
            let last = done + fused == sweeps;
            let passes = fused as usize + usize::from(last && residual);
            for (pass, phase) in self.blocks.fused(passes) {
                let phase: Vec<&Block> = phase.iter().filter(|b| self.block_active(b)).collect();
                if pass < fused as usize {
                    phase
                        .par_iter()
                        .for_each_init(LocalGrid::new, |grid, block| {
                            self.relax_block(block, grid, b, shared, chi);
                        });
                } else {
                    let sums: Vec<(usize, f64)> = phase
                        .par_iter()
                        .map_init(LocalGrid::new, |grid, block| {
                            (
                                block.rank,
                                self.block_squares(block, grid, b, &read_x, &read_chi),
                            )
                        })
                        .collect();
                    squares
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .extend(sums);
                }
            }
            done += fused;
            if last {
                break;
            }
        }
        residual.then(|| {
            let mut sums = squares.into_inner().unwrap_or_else(|e| e.into_inner());
            sums.sort_unstable_by_key(|&(rank, _)| rank);
            sums.iter().map(|&(_, squares)| squares).sum::<f64>().sqrt()
        })
    }

    /// Bytes of the level's arrays one walk reads: `x`, `b`, coordinates, keys and the sample
    /// index per node; the sample, its ring factors and χ per sample.
    fn walk_bytes(&self) -> u64 {
        self.coords.len() as u64 * 40 + self.samples.len() as u64 * 120
    }

    /// How many passes one walk along z may fuse so that the rows in flight (about twice
    /// the passes plus four of the level's rows of blocks, with their samples) fit in
    /// `window` bytes; at least one.
    fn passes_per_walk(&self, window: u64) -> u32 {
        let rows = self.blocks.steps.len().max(1) as u64 * 2;
        let per_row = (self.walk_bytes() / rows).max(1);
        let rows_fitting = window / per_row;
        u32::try_from(rows_fitting.saturating_sub(4) / 2)
            .unwrap_or(u32::MAX)
            .max(1)
    }

    /// One Gauss–Seidel update of every node of `block`, in order, writing `x` and the
    /// samples' `χ` values as it goes.
    fn relax_block(
        &self,
        block: &Block,
        grid: &mut LocalGrid,
        b: &[f64],
        shared: &[AtomicU64],
        chi: &[AtomicU64],
    ) {
        let read_x = |j: usize| f64::from_bits(shared[j].load(Ordering::Relaxed));
        let read_chi = |s: usize| f64::from_bits(chi[s].load(Ordering::Relaxed));
        self.fill_grid(block, grid, &read_x);
        let coords = self.coords;
        let mut near = NearSamples::new();
        for n in block.first..block.end {
            if !self.node_active(n) {
                continue;
            }
            let (off, diag) = self.row_parts(n, grid, &read_chi, &mut near);
            if diag == 0.0 {
                continue;
            }
            let new = (b[n] - off) / diag;
            let base = grid.index(coords[n].map(i64::from));
            let delta = new - grid.x[base];
            grid.x[base] = new;
            shared[n].store(new.to_bits(), Ordering::Relaxed);
            if delta != 0.0 {
                for &(s, bn) in &near.items[..near.len] {
                    let s = s as usize;
                    let v = read_chi(s) + delta * bn;
                    chi[s].store(v.to_bits(), Ordering::Relaxed);
                }
            }
        }
    }

    /// `Σ (b − A x)²` over the nodes of `block`, in order.
    fn block_squares(
        &self,
        block: &Block,
        grid: &mut LocalGrid,
        b: &[f64],
        read_x: &impl Fn(usize) -> f64,
        read_chi: &impl Fn(usize) -> f64,
    ) -> f64 {
        self.fill_grid(block, grid, read_x);
        let mut near = NearSamples::new();
        (block.first..block.end)
            .filter(|&n| self.node_measured(n))
            .map(|n| {
                let (off, diag) = self.row_parts(n, grid, read_chi, &mut near);
                let r = b[n] - off - diag * read_x(n);
                r * r
            })
            .sum::<f64>()
    }

    /// Sets `chi` to `χ_d(s) = Σ_q B_q(s) x_q` at every sample of the level.
    fn initial_chi(&self, x: &[f64], chi: &mut [f64]) {
        if x.par_iter().all(|&xi| xi == 0.0) {
            chi.par_iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        chi.par_iter_mut()
            .zip(self.samples.par_iter().zip(self.rings.par_iter()))
            .for_each(|(v, (s, values))| {
                *v = 0.0;
                for (slot, &q) in self.tree.ring(self.depth, s.node).iter().enumerate() {
                    if q != NONE {
                        *v += values.value(slot) * x[q as usize];
                    }
                }
            });
    }

    /// `‖b − A x‖₂`, with `chi` the values at the samples for this `x`: each block's sum of
    /// squares, summed in key order (no per-node array: at the finest levels it would be
    /// the largest allocation of the solve).
    #[cfg(test)]
    pub(crate) fn residual_norm(&self, b: &[f64], x: &[f64], chi: &[f64]) -> f64 {
        let read_x = |j: usize| x[j];
        let read_chi = |s: usize| chi[s];
        let mut sums: Vec<(usize, f64)> = self
            .blocks
            .phases()
            .flatten()
            .collect::<Vec<_>>()
            .par_iter()
            .map_init(LocalGrid::new, |grid, block| {
                let squares = self.block_squares(block, grid, b, &read_x, &read_chi);
                (block.rank, squares)
            })
            .collect();
        sums.sort_unstable_by_key(|&(rank, _)| rank);
        sums.iter().map(|&(_, squares)| squares).sum::<f64>().sqrt()
    }
}

/// Each block (in key order, covering the level) with its own contiguous range of `b`.
fn block_pieces<'b>(all: &[Block], b: &'b mut [f64]) -> Vec<(Block, &'b mut [f64])> {
    let mut pieces = Vec::with_capacity(all.len());
    let mut rest = b;
    let mut at = 0;
    for block in all {
        let (_, tail) = rest.split_at_mut(block.first - at);
        let (mine, tail) = tail.split_at_mut(block.end - block.first);
        pieces.push((*block, mine));
        rest = tail;
        at = block.end;
    }
    pieces
}

/// Subtracts from `out` (a value per node of `depth`: its constraints) the couplings to the
/// values of the depths `k` levels above (`fields`, `(k, values)` with `k` in
/// `0..=dense_ancestor_depths(depth)`, 0 being `depth` itself; others are ignored):
/// `out_n −= Σ_q value_q · pairing(n, q)`, the field with `∫ B_q ∇B_n` (divergence) or the
/// coefficients with `∫ ∇B_n·∇B_q` (correction for coarser levels). Walked block by block
/// through dense grids of the values at the block's cells (and their ancestors') and a halo
/// of 2, with precomputed stencils for interior nodes; blocks are independent, so they run
/// in parallel and the sums do not depend on the thread count. With `z_cells` (`lo..hi`, a
/// slab task's region) only the blocks holding nodes of those z-cells are done.
pub(crate) fn subtract_near_couplings<V: Pairing>(
    tree: &Hierarchy,
    elements: &Elements,
    depth: u8,
    fields: &[(u8, &[V])],
    out: &mut [f64],
    z_cells: Option<(u32, u32)>,
) {
    let level = tree.level(depth);
    let near: Vec<AncestorField<'_, V>> = fields
        .iter()
        .filter(|(k, _)| *k <= dense_ancestor_depths(depth))
        .map(|&(k, values)| AncestorField::new(tree, elements, depth, k, values))
        .collect();
    if near.is_empty() {
        return;
    }
    let blocks = LevelBlocks::new(&level.keys, &level.coords, depth);
    let all = blocks.in_key_order();
    let wanted = |block: &Block| {
        z_cells.map_or(true, |(lo, hi)| {
            block.origin[2] < i64::from(hi) && block.origin[2] + block.side > i64::from(lo)
        })
    };
    let mut pieces = block_pieces(&all, out);
    pieces.retain(|(block, _)| wanted(block));
    // Row by row along z: a block reads the blocks beside it, which in key order are far
    // apart (the rows above and below), so out of core a walk in key order would need the
    // whole level resident; row by row it needs about three rows (each block's values are
    // its own sums, so the order changes no bit).
    pieces.sort_by_key(|(block, _)| (block.origin[2], block.first));
    for row in pieces.chunk_by_mut(|a, b| a.0.origin[2] == b.0.origin[2]) {
        row.par_iter_mut()
            .for_each_init(Vec::new, |grid, (block, out)| {
                for field in &near {
                    field.add(tree, elements, block, grid, out);
                }
            });
    }
}

/// Per run of `keys` sharing `key >> shift`: that prefix and the run's range, in key order.
fn prefix_ranges(keys: &[NodeKey], shift: u32) -> Vec<(u64, u32, u32)> {
    let mut ranges = Vec::new();
    let mut first = 0;
    while first < keys.len() {
        let key = keys[first].0 >> shift;
        let end = first + keys[first..].partition_point(|k| k.0 >> shift == key);
        ranges.push((key, first as u32, end as u32));
        first = end;
    }
    ranges
}

/// Deepest level difference whose values [`subtract_near_couplings`] reads through dense
/// grids.
pub(crate) const DENSE_ANCESTORS: u8 = 3;

/// How many depths above `depth` (1 ..= this) [`subtract_near_couplings`] reads from: the
/// ancestors' cells under a block must be whole cells of the blocks' ancestor depth.
pub(crate) fn dense_ancestor_depths(depth: u8) -> u8 {
    let span = BLOCK_SPAN.min(depth.saturating_sub(1));
    let single = (1i64 << span) <= REACH;
    if single {
        depth.min(DENSE_ANCESTORS)
    } else {
        span.min(DENSE_ANCESTORS).min(depth)
    }
}

/// The values of the depth `k` levels above the blocks' (0: the blocks' own) for
/// [`subtract_near_couplings`]: their nodes' key ranges per cell of the blocks' ancestor
/// depth, and the interior stencils per position of a node inside its ancestor.
struct AncestorField<'a, V: Pairing> {
    field: &'a [V],
    depth: u8,
    k: u8,
    single: bool,
    /// (cell key, first, end) of the ancestor level's nodes under each cell of the blocks'
    /// ancestor depth, in key order.
    ranges: Vec<(u64, u32, u32)>,
    /// Per position of a node in its ancestor (x + 2^k·y + 4^k·z of `c mod 2^k`), the steps
    /// in a block's grid to the ancestor-depth offsets −2..=2 and the integrals, for an
    /// ancestor cell at least 3 cells from the faces.
    stencils: Vec<Vec<(isize, V::Coefficient)>>,
}

impl<'a, V: Pairing> AncestorField<'a, V> {
    fn new(
        tree: &Hierarchy,
        elements: &Elements,
        depth: u8,
        k: u8,
        field: &'a [V],
    ) -> AncestorField<'a, V> {
        let up = tree.level(depth - k);
        let span = BLOCK_SPAN.min(depth.saturating_sub(1));
        let single = (1i64 << span) <= REACH;
        let ranges = if single {
            Vec::new()
        } else {
            prefix_ranges(&up.keys, 3 * u32::from(span - k))
        };
        // The grid of a block: its ancestors' cells and the halo.
        let block_side = 1i64 << if single { depth } else { span };
        let side = (block_side >> k) + 2 * REACH;
        let up_size = 1u32 << (depth - k);
        let pc = [up_size / 2; 3];
        let per_axis = 1u32 << k;
        let stencils = (0..per_axis * per_axis * per_axis)
            .map(|p| {
                let r = [
                    p % per_axis,
                    (p / per_axis) % per_axis,
                    p / (per_axis * per_axis),
                ];
                let c = [0, 1, 2].map(|a| pc[a] * per_axis + r[a]);
                let window = elements.window(depth, c, depth - k, pc);
                let mut list = Vec::new();
                for slot in 0..125 {
                    let o = offset125(slot);
                    if (0..3).all(|a| window.lo[a] <= o[a] && o[a] <= window.hi[a]) {
                        let g = V::coefficient(&window, o);
                        if !V::is_zero(&g) {
                            list.push(((o[0] + side * (o[1] + side * o[2])) as isize, g));
                        }
                    }
                }
                list
            })
            .collect();
        AncestorField {
            field,
            depth,
            k,
            single,
            ranges,
            stencils,
        }
    }

    /// Subtracts this field's part from `out`, the constraints of `block`'s nodes.
    fn add(
        &self,
        tree: &Hierarchy,
        elements: &Elements,
        block: &Block,
        grid: &mut Vec<V>,
        out: &mut [f64],
    ) {
        let k = self.k;
        let up_depth = self.depth - k;
        let level = tree.level(self.depth);
        let up = tree.level(up_depth);
        // The ancestors' cells under the block, and a halo of 2 (the stencils' grid).
        let cell_side = block.side >> k;
        let origin = block.origin.map(|v| (v >> k) - REACH);
        let side = cell_side + 2 * REACH;
        grid.clear();
        grid.resize((side * side * side) as usize, V::default());
        let index = |c: [i64; 3]| {
            (c[0] - origin[0] + side * ((c[1] - origin[1]) + side * (c[2] - origin[2]))) as usize
        };
        let mut place = |range: std::ops::Range<usize>| {
            for i in range {
                let c = up.coords[i].map(i64::from);
                if (0..3).all(|a| origin[a] <= c[a] && c[a] < origin[a] + side) {
                    grid[index(c)] = self.field[i];
                }
            }
        };
        if self.single {
            place(0..up.keys.len());
        } else {
            let cells_per_side = (1i64 << up_depth) / cell_side;
            let b = block.origin.map(|v| v / block.side);
            for oz in -1..=1 {
                for oy in -1..=1 {
                    for ox in -1..=1 {
                        let nb = [b[0] + ox, b[1] + oy, b[2] + oz];
                        if nb.iter().any(|&v| !(0..cells_per_side).contains(&v)) {
                            continue;
                        }
                        let key = NodeKey::from_coords(nb[0] as u32, nb[1] as u32, nb[2] as u32).0;
                        if let Ok(i) = self.ranges.binary_search_by_key(&key, |r| r.0) {
                            place(self.ranges[i].1 as usize..self.ranges[i].2 as usize);
                        }
                    }
                }
            }
        }
        let up_size = 1u64 << up_depth;
        let per_axis = 1u32 << k;
        let mask = per_axis - 1;
        for (n, b) in (block.first..block.end).zip(out.iter_mut()) {
            let c = level.coords[n];
            let pc = c.map(|v| v >> k);
            let base = pc.map(i64::from);
            let mut total = 0.0;
            if pc.iter().all(|&v| v >= 3 && u64::from(v) + 4 <= up_size) {
                let r = c.map(|v| v & mask);
                let p = (r[0] + per_axis * (r[1] + per_axis * r[2])) as usize;
                let at = index(base) as isize;
                for &(step, g) in &self.stencils[p] {
                    total += grid[(at + step) as usize].dot(g);
                }
            } else {
                let window = elements.window(self.depth, c, up_depth, pc);
                for oz in window.lo[2]..=window.hi[2] {
                    for oy in window.lo[1]..=window.hi[1] {
                        for ox in window.lo[0]..=window.hi[0] {
                            let g = V::coefficient(&window, [ox, oy, oz]);
                            total += grid[index([base[0] + ox, base[1] + oy, base[2] + oz])].dot(g);
                        }
                    }
                }
            }
            *b -= total;
        }
    }
}

/// Calls `f(sample, B_n(sample))` for every screening sample in the 27 cells around node
/// `n` (whose grid index is `base`).
#[inline]
fn for_samples_near(
    op: &LevelOperator<'_>,
    grid: &LocalGrid,
    base: isize,
    mut f: impl FnMut(usize, f64),
) {
    for (slot, step) in op.near.iter().enumerate() {
        let s = grid.sample[(base + step) as usize];
        if s == NONE {
            continue;
        }
        // n sits at the opposite offset from the sample's node k.
        let bn = op.rings[s as usize].value(26 - slot);
        if bn != 0.0 {
            f(s as usize, bn);
        }
    }
}

/// The words of `v` as atomics, for the parallel sweeps (each written by one block, read by
/// others only across colours).
fn as_atomic(v: &mut [u64]) -> &[AtomicU64] {
    const { assert!(std::mem::align_of::<AtomicU64>() == std::mem::align_of::<u64>()) };
    // SAFETY: `AtomicU64` has the size and bit validity of `u64` (std docs) and, as asserted
    // above, its alignment here; the exclusive borrow of `v` is held for the lifetime of the
    // result, so every access to the words goes through the atomics.
    unsafe { &*(v as *mut [u64] as *const [AtomicU64]) }
}

#[cfg(test)]
mod tests;
