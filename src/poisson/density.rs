//! From samples to the solver's inputs: each sample's splatting depth (from the local sample
//! weight and `--samples-per-node`), its share of the surface area (the density weight), the
//! splatted normal field `V` as per-node coefficients, and per level the screening samples
//! (one weighted centroid per occupied node, as the store aggregates them).
//!
//! `V = Σ_q v_q B_q`, with `v_q = Σ_s (a_s / w³) B_q(s) n_s` over the samples `s` splatted at
//! depth `e` (cell width `w`): each sample carries its normal times its area `a_s`, spread with
//! the B-spline weights (a partition of unity), so `V` approximates the indicator gradient
//! `n δ_surface` and χ jumps by about one across the surface. A sample's area is the inverse
//! of the local sampling density, estimated with a kernel: every sample adds its B-spline
//! weights into counts `m_q` two levels above its splatting depth (`k`, cell width `w_k`),
//! and `a_s = κ w_k² / Σ_q m_q B_q(s)`, where `κ` is the kernel's integral across a plane
//! (about `1/√π` cells for degree 2). Per-node counts would make `a_s` jump by the random
//! fluctuations of the sampling from node to node, which the field turns into bumps of the
//! surface; the kernel estimate cut the mean error by 15–19% on a clean sphere (depth 7) and
//! torus (depth 9). Sparse regions give each sample more weight and a coarser depth, dense
//! regions less weight and the finest depth.
//!
//! The splatting depth is fractional and comes from the same smooth estimate
//! ([`fractional_depth`]): PoissonRecon's, the depth at which each node-face area (`w²`) of
//! surface holds `--samples-per-node` of weight; a sample splats at the two depths around
//! it, in shares, and no finer than the depth whose cell width is the samples' scatter off
//! the surface (`noise::capped_splat_depth`).
//! The kernel level `k` is two above the *count* depth, the deepest ancestor whose own
//! `weight_sum` reaches `--samples-per-node`. Taking the depth from the node counts instead,
//! as before 2026-12-24, let neighbouring samples splat one or two levels apart by the luck of
//! the sampling; the smooth depth cut the mean error of the 1M torus at depth 10 by a quarter
//! and of the bunny scan by 1–2% (`benches/results/2026-12-24-fractional-splat-depth.md`).
//! Each sample splats from a position shifted (along its normal's axes) so that the field's
//! profile across the surface has its median on the sample (`median.rs`).
//!
//! Sample weights (the store's weighted normals, PoissonRecon's `--confidence`): a stored
//! normal is `w_s n̂_s` and a node's `weight_sum` is `Σ w_s`, so weights stand in for counts
//! everywhere. A sample's area share is `w_s` times the area per unit weight, `κ w_k² / Σ_q m_q
//! B_q(s)` with `m_q` summing weights (the splat uses the stored normal, which carries `w_s`;
//! the counts use each finest node's mean weight); the splatting depth compares the
//! expected weight of a node with `--samples-per-node`, so a lone low-weight outlier (large
//! area per unit weight) splats coarse, where better samples outweigh it; screening samples weigh their
//! node's `weight_sum` (times the factor of `noise.rs`, below 1 where noise makes the node's
//! centroid a poor constraint at its level). In the splat and the screening, weights matter relative to their
//! neighbours' (a region where all samples weigh `c` splats the same field as with weight
//! 1); only the splatting depth compares absolute weight sums with `--samples-per-node`,
//! as PoissonRecon's density estimate does. In an unweighted store
//! `weight_sum` is the count and every normal unit, so these are the unweighted formulas,
//! bit for bit.
//!
//! # References
//! - Kazhdan, Bolitho, Hoppe 2006, §4.3 (non-uniform samples, adaptive splatting depth).
//! - Kazhdan, Hoppe 2013, §4 (screening samples, weight normalisation).

use crate::error::{Error, Result};
use crate::octree::store::LevelView;
use crate::octree::NodeRecord;
use crate::poisson::elements::Elements;
use crate::poisson::median;
use crate::poisson::noise;
use crate::poisson::prolong;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::tree::{offset27, Hierarchy, NONE};
use crate::poisson::TreeInput;
use rayon::prelude::*;

/// The splatted field and what the screening term needs.
#[derive(Debug)]
pub(crate) struct Splat {
    /// Per level, per node: the coefficient of `V` (zero where nothing was splatted).
    pub field: Vec<MappedVec<[f64; 3]>>,
    /// Per level: true when some node of the level has a nonzero coefficient.
    pub level_used: Vec<bool>,
    /// Estimated surface area (sum of all samples' areas).
    pub area: f64,
    /// Number of samples splatted at each depth.
    pub depth_histogram: Vec<u64>,
}

/// One screening sample: a node's centroid and the weight of the samples inside.
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub(crate) struct ScreenSample {
    pub position: [f64; 3],
    pub weight: f64,
    pub node: u32,
    /// Keeps the record free of implicit padding (always zero).
    pub pad: u32,
}

/// Per level the screening samples (sorted by node), and per node its sample's index.
#[derive(Debug)]
pub(crate) struct ScreenSamples {
    pub samples: Vec<MappedVec<ScreenSample>>,
    pub index_of: Vec<MappedVec<u32>>,
    pub total_weight: f64,
}

fn level_records<'a>(input: &TreeInput<'a>, depth: u8) -> LevelView<'a> {
    input.levels[usize::from(depth)]
}

/// Sample range of a node, checked against the point columns.
fn point_range(input: &TreeInput<'_>, depth: u8, index: usize) -> Result<std::ops::Range<usize>> {
    let r = level_records(input, depth).record(index);
    let start = usize::try_from(r.point_start).unwrap_or(usize::MAX);
    let count = usize::try_from(r.point_count).unwrap_or(usize::MAX);
    let end = start.saturating_add(count);
    if end > input.positions.len() || end > input.normals.len() {
        return Err(Error::InvalidArgument(format!(
            "octree level {depth} node {index}: points {start}..{end} past the {} stored points",
            input.positions.len().min(input.normals.len())
        )));
    }
    Ok(start..end)
}

/// Splats every sample's normal at its depth. The samples' weights are computed on all
/// threads, a batch of whole nodes at a time, and added into the field in sample order, so
/// every sum runs in the same order whatever the thread count.
#[cfg(test)]
pub(crate) fn splat_normals(
    tree: &Hierarchy,
    elements: &Elements,
    input: &TreeInput<'_>,
    samples_per_node: f64,
    scatter: &[f64],
    scratch: &Scratch,
) -> Result<Splat> {
    splat_normals_within(
        tree,
        elements,
        input,
        samples_per_node,
        scatter,
        scratch,
        None,
    )
}

/// A slab task's part of the splat (`poisson::slab`): the samples of the finest nodes whose
/// z-cell is in `leaves` (`lo..hi`), splatted only at the depths from `from_depth` on, their
/// densities read from the whole cloud's kernel `counts` ([`smoothed_counts`]).
pub(crate) struct SplatCut<'a> {
    pub leaves: (u32, u32),
    pub from_depth: u8,
    pub counts: &'a [MappedVec<f64>],
}

/// [`splat_normals`], or with `cut` a slab task's part of it (its `area`, histogram and
/// used levels are then the part's). `scatter` is `noise::leaf_scatter`'s, of every occupied
/// finest node (a slab task's too: it bounds the depths of its samples as the whole set-up's).
pub(crate) fn splat_normals_within(
    tree: &Hierarchy,
    elements: &Elements,
    input: &TreeInput<'_>,
    samples_per_node: f64,
    scatter: &[f64],
    scratch: &Scratch,
    cut: Option<&SplatCut<'_>>,
) -> Result<Splat> {
    let depth = tree.depth();
    let mut field = (0..=depth)
        .map(|d| scratch.zeroed(tree.len(d), "field"))
        .collect::<Result<Vec<MappedVec<[f64; 3]>>>>()?;
    let mut histogram = vec![0u64; usize::from(depth) + 1];
    let mut area = 0.0;
    let own_counts;
    let counts = match cut {
        Some(cut) => cut.counts,
        None => {
            own_counts = smoothed_counts(tree, elements, input, samples_per_node, scratch)?;
            &own_counts[..]
        }
    };
    let splatter = Splatter {
        scatter,
        tree,
        elements,
        input,
        samples_per_node,
        counts,
        kappa: plane_kernel_integral(elements),
        from_depth: cut.map_or(0, |c| c.from_depth),
    };
    in_batches(
        (tree, input),
        cut.map(|c| c.leaves),
        scratch,
        1,
        |leaf, record| splatter.node(leaf, record),
        |sample: &SampleSplat| {
            for part in sample.parts.iter().flatten() {
                let field = &mut field[usize::from(part.depth)];
                let ring = &tree.ring(part.depth, part.node);
                for (&q, &b) in ring.iter().zip(&part.weights) {
                    if q != NONE && b != 0.0 {
                        for (v, n) in field[q as usize].iter_mut().zip(sample.normal) {
                            *v += b * n;
                        }
                    }
                }
                histogram[usize::from(part.depth)] += 1;
            }
            area += sample.area;
        },
    )?;
    let level_used = histogram.iter().map(|&h| h > 0).collect();
    Ok(Splat {
        field,
        level_used,
        area,
        depth_histogram: histogram,
    })
}

/// Most samples whose weights are computed together before they are added up (fewer when
/// their weights would take more than the scratch's batch bytes).
const SPLAT_BATCH: usize = 1 << 15;

/// Runs `compute` on every occupied finest node (whose z-cell is in `leaves` when given), on
/// all threads a batch of whole nodes at a time, and hands its items to `add` in node order:
/// sums over samples run in the same order whatever the thread count.
fn in_batches<T: Send>(
    (tree, input): (&Hierarchy, &TreeInput<'_>),
    leaves: Option<(u32, u32)>,
    scratch: &Scratch,
    items_per_sample: usize,
    compute: impl Fn(usize, &NodeRecord) -> Result<Vec<T>> + Sync,
    mut add: impl FnMut(&T),
) -> Result<()> {
    let item_bytes = (std::mem::size_of::<T>() * items_per_sample.max(1)) as u64;
    let batch_samples = (scratch.batch_bytes() / item_bytes).clamp(256, SPLAT_BATCH as u64);
    let batch_samples = batch_samples as usize;
    let mut batch: Vec<(usize, &NodeRecord)> = Vec::new();
    let depth = tree.depth();
    let coords = &tree.level(depth).coords;
    let mut leaves = level_records(input, depth)
        .occupied_nodes()
        .filter(|&(leaf, _)| leaves.map_or(true, |(lo, hi)| (lo..hi).contains(&coords[leaf][2])))
        .peekable();
    while leaves.peek().is_some() {
        batch.clear();
        let mut samples = 0;
        while samples < batch_samples {
            let Some((leaf, record)) = leaves.next() else {
                break;
            };
            samples += point_range(input, depth, leaf)?.len();
            batch.push((leaf, record));
        }
        let items = batch
            .par_iter()
            .map(|&(leaf, record)| compute(leaf, record))
            .collect::<Result<Vec<_>>>()?;
        items.iter().flatten().for_each(&mut add);
    }
    Ok(())
}

/// What one sample adds into the field: at up to two depths, its ring's weights (B-spline
/// value times share times area over the cell volume), times its normal.
struct SampleSplat {
    parts: [Option<SplatPart>; 2],
    normal: [f64; 3],
    /// The sample's area share times its weight (summed into the surface area).
    area: f64,
}

struct SplatPart {
    depth: u8,
    node: u32,
    weights: [f64; 27],
}

/// The read-only inputs of the splat.
struct Splatter<'a> {
    /// Per occupied finest node, its samples' scatter σ² (`noise::leaf_scatter`).
    scatter: &'a [f64],
    tree: &'a Hierarchy,
    elements: &'a Elements,
    input: &'a TreeInput<'a>,
    samples_per_node: f64,
    counts: &'a [MappedVec<f64>],
    kappa: f64,
    /// Depths below this are not splatted (a slab task's cut).
    from_depth: u8,
}

impl Splatter<'_> {
    /// The splats of the samples of finest node `leaf`, in order.
    fn node(&self, leaf: usize, record: &NodeRecord) -> Result<Vec<SampleSplat>> {
        let (tree, input) = (self.tree, self.input);
        let depth = tree.depth();
        let range = point_range(input, depth, leaf)?;
        let (e, node) = splat_depth(tree, input, depth, leaf as u32, self.samples_per_node);
        let k = kernel_depth(e);
        let wk = (-f64::from(k)).exp2();
        let k_node = tree.ancestor(e, node, k);
        let k_ring = &tree.ring(k, k_node);
        let k_centre = tree.level(k).coords[k_node as usize];
        let count = &self.counts[usize::from(k)];
        let weight = mean_weight(record);
        let sigma2 = level_records(input, depth)
            .slot(leaf)
            .and_then(|slot| self.scatter.get(slot))
            .copied()
            .unwrap_or(0.0);
        let degree = self.elements.basis().degree;
        let mut out = Vec::with_capacity(range.len());
        for s in range {
            let p = input.positions[s].map(f64::from);
            let n = input.normals[s].map(f64::from);
            if !p.iter().chain(&n).all(|c| c.is_finite()) {
                return Err(Error::InvalidArgument(format!(
                    "sample {s} has a non-finite position or normal"
                )));
            }
            let k_values = self.elements.ring_values_only(k, k_centre, p);
            let local: f64 = k_ring
                .iter()
                .zip(k_values)
                .filter(|(&q, _)| q != NONE)
                .map(|(&q, b)| count[q as usize] * b)
                .sum();
            // Area per unit of weight: the stored normal carries the sample's weight.
            let per_sample = wk * wk * self.kappa / local.max(f64::MIN_POSITIVE);
            let (lower, upper_share) = fractional_depth(depth, per_sample, self.samples_per_node);
            let (lower, upper_share) = noise::capped_splat_depth(lower, upper_share, sigma2);
            let part = |d: u8, share: f64| {
                if share <= 0.0 || d > depth || d < self.from_depth {
                    return None;
                }
                let node = tree.ancestor(depth, leaf as u32, d);
                let from = median::splat_position(degree, d, p, n);
                let centre = tree.level(d).coords[node as usize];
                let w = (-f64::from(d)).exp2();
                let scale = share * per_sample / (w * w * w);
                let weights = self
                    .elements
                    .ring_values_only(d, centre, from)
                    .map(|b| b * scale);
                Some(SplatPart {
                    depth: d,
                    node,
                    weights,
                })
            };
            out.push(SampleSplat {
                parts: [part(lower, 1.0 - upper_share), part(lower + 1, upper_share)],
                normal: n,
                area: per_sample * weight,
            });
        }
        Ok(out)
    }
}

/// Per kernel level (see `kernel_depth`) of some sample, every node's B-spline-weighted
/// sample weight `m_q = Σ_s w_s B_q(s)` (all samples, not only those splatted below it; `w_s`
/// the mean weight of the sample's finest node, 1 in an unweighted store); other levels
/// empty. A
/// sample's smoothed count `Σ_q m_q B_q(s)` is the number of samples near it, weighted by a
/// kernel about two cells wide, so it varies smoothly where a per-node count jumps.
pub(crate) fn smoothed_counts(
    tree: &Hierarchy,
    elements: &Elements,
    input: &TreeInput<'_>,
    samples_per_node: f64,
    scratch: &Scratch,
) -> Result<Vec<MappedVec<f64>>> {
    counts_with(tree, elements, input, samples_per_node, scratch, true)
}

/// [`smoothed_counts`], through the dense grid where the elements allow it and `use_grid`.
fn counts_with(
    tree: &Hierarchy,
    elements: &Elements,
    input: &TreeInput<'_>,
    samples_per_node: f64,
    scratch: &Scratch,
    use_grid: bool,
) -> Result<Vec<MappedVec<f64>>> {
    let depth = tree.depth();
    let finest = level_records(input, depth);
    let mut used = vec![false; usize::from(depth) + 1];
    for (leaf, _) in finest.occupied_nodes() {
        let (e, _) = splat_depth(tree, input, depth, leaf as u32, samples_per_node);
        used[usize::from(kernel_depth(e))] = true;
    }
    let mut counts = (0..=depth)
        .map(|d| {
            scratch.zeroed::<f64>(if used[usize::from(d)] { tree.len(d) } else { 0 }, "counts")
        })
        .collect::<Result<Vec<_>>>()?;
    // With nested elements the used levels at or above depth `grid_depth` are not counted
    // one by one: every sample is counted once on the full grid of that depth, which is then
    // restricted to each of them (exact: coarse B-splines are sums of fine ones).
    let deepest = used.iter().rposition(|&u| u).unwrap_or(0) as u8;
    let grid_depth = prolong::mirror_sign(elements.basis())
        .filter(|_| use_grid)
        .map(|sign| (deepest.min(prolong::MAX_DENSE_DEPTH), sign))
        .filter(|&(g, _)| used[..usize::from(g)].iter().any(|&u| u));
    let mut grid = grid_depth.map(|(g, _)| prolong::DenseCoarse::zeros(g));
    let counted: Vec<u8> = (0..=depth)
        .filter(|&e| match grid_depth {
            Some((g, _)) => e == g || (e > g && used[usize::from(e)]),
            None => used[usize::from(e)],
        })
        .collect();
    // Per node, per counted level, per sample: (level, ring owner, B-spline weights × weight).
    let weights = |leaf: usize, record: &NodeRecord| -> Result<Vec<(u8, u32, [f64; 27])>> {
        let range = point_range(input, depth, leaf)?;
        let chain = tree.ancestor_chain(depth, leaf as u32);
        let weight = mean_weight(record);
        let mut out = Vec::with_capacity(counted.len() * range.len());
        for &e in &counted {
            let node = chain[usize::from(e)];
            let centre = tree.level(e).coords[node as usize];
            for s in range.clone() {
                let p = input.positions[s].map(f64::from);
                let values = elements.ring_values_only(e, centre, p).map(|b| b * weight);
                out.push((e, node, values));
            }
        }
        Ok(out)
    };
    in_batches(
        (tree, input),
        None,
        scratch,
        counted.len(),
        weights,
        |&(e, node, ref values)| {
            if let (Some(grid), Some((g, _))) = (grid.as_mut(), grid_depth) {
                if e == g {
                    let centre = tree.level(e).coords[node as usize].map(i64::from);
                    for (slot, &b) in values.iter().enumerate() {
                        let o = offset27(slot);
                        grid.add([centre[0] + o[0], centre[1] + o[1], centre[2] + o[2]], b);
                    }
                    return;
                }
            }
            let ring = &tree.ring(e, node);
            let count = &mut counts[usize::from(e)];
            for (&q, b) in ring.iter().zip(values) {
                if q != NONE {
                    count[q as usize] += b;
                }
            }
        },
    )?;
    if let (Some(mut grid), Some((g, sign))) = (grid, grid_depth) {
        for d in (0..=g).rev() {
            if used[usize::from(d)] {
                let level = tree.level(d);
                for (q, c) in counts[usize::from(d)].iter_mut().zip(level.coords.iter()) {
                    *q = grid.get(c.map(i64::from));
                }
            }
            if d > 0 && used[..usize::from(d)].iter().any(|&u| u) {
                grid = grid.restricted(sign);
            }
        }
    }
    Ok(counts)
}

/// The depth whose kernel estimates the density of samples splatted at depth `e`.
/// Two levels coarser than the splat, as PoissonRecon's default kernel depth: the estimate is
/// smooth over about eight cells of depth `e` (one or two levels made no measurable
/// difference to the error on the sphere and torus, and the coarser counts are 16× smaller).
fn kernel_depth(e: u8) -> u8 {
    e.saturating_sub(KERNEL_DEPTH_OFFSET)
}

/// Levels between a sample's splatting depth and its density kernel's.
const KERNEL_DEPTH_OFFSET: u8 = 2;

/// `∫ K dA / w²` over a plane through the kernel's centre, for the smoothing kernel
/// `K(s, x) = Σ_q B_q(s) B_q(x)` of cell width `w`: the tensor-product B-spline of degree
/// `k` has variance `(k + 1)/12` cells² per axis, `K` about twice that and nearly
/// isotropic, so the integral is that of a unit Gaussian across a plane, `1/√(2πσ²)`. The
/// smoothed count of a sample on a surface of density ρ is then about `ρ w² κ`.
fn plane_kernel_integral(elements: &Elements) -> f64 {
    let k = f64::from(elements.basis().degree.order());
    let sigma2 = 2.0 * (k + 1.0) / 12.0;
    1.0 / (2.0 * std::f64::consts::PI * sigma2).sqrt()
}

/// The mean weight of a finest node's samples (exactly 1 in an unweighted store).
fn mean_weight(record: &NodeRecord) -> f64 {
    if record.point_count == 0 {
        0.0
    } else {
        record.weight_sum / record.point_count as f64
    }
}

/// A sample's splatting depth, fractional, as `(lower, upper_share)`: the sample splats
/// `1 − upper_share` of itself at depth `lower` and the rest one level finer (Kazhdan,
/// Bolitho & Hoppe 2006, §4.3). It is PoissonRecon's depth: the one at which the sampling
/// puts `samples_per_node` of sample weight on each `w × w` of surface (`w` that depth's
/// cell width), the surface's samples per node-face area; at the finest depth `D` that
/// weight is `w_D² / a`, `a` the sample's area per unit weight (from the kernel density
/// estimate), and each level up holds four times as much. Unlike a node's own count, which
/// jumps by the random fluctuations of the sampling from node to node, this estimate is
/// smooth, so neighbouring samples splat alike.
///
/// Until 2026-12-24 the weight a node holds was taken as `w² / (2 |n̂|₁ a)` (a calibrated
/// factor 2 and the mean area of a plane of normal `n̂` inside a cell it crosses), which
/// splats 0.5–0.9 levels coarser than PoissonRecon at the same `--samples-per-node`: fine
/// on the smooth torus it was tuned on, but it blurred detail and cost 23% of mean error on
/// a uniformly sampled bunny and 3× on an unevenly sampled one
/// (`benches/results/2026-12-24-incomplete-noisy.md`).
pub(crate) fn fractional_depth(
    finest: u8,
    area_per_weight: f64,
    samples_per_node: f64,
) -> (u8, f64) {
    let w = (-f64::from(finest)).exp2();
    let at_finest = w * w / area_per_weight;
    if at_finest.is_nan() || at_finest >= samples_per_node {
        return (finest, 0.0);
    }
    let depth = (f64::from(finest) - (samples_per_node / at_finest).log2() / 2.0).max(0.0);
    let lower = (depth.floor() as u8).min(finest);
    (lower, (depth - f64::from(lower)).clamp(0.0, 1.0))
}

/// The count depth: the deepest ancestor (depth, index) of finest node `leaf` holding at least
/// `samples_per_node` of sample weight (in an unweighted store: samples; the root when none
/// does).
fn splat_depth(
    tree: &Hierarchy,
    input: &TreeInput<'_>,
    depth: u8,
    leaf: u32,
    samples_per_node: f64,
) -> (u8, u32) {
    let mut d = depth;
    let mut node = leaf;
    while d > 0 && level_records(input, d).record(node as usize).weight_sum < samples_per_node {
        node = tree.level(d).parent[node as usize];
        d -= 1;
    }
    (d, node)
}

/// The screening samples of every level: occupied nodes' centroids and weights.
pub(crate) fn screen_samples(
    tree: &Hierarchy,
    input: &TreeInput<'_>,
    scatter: &[f64],
    scratch: &Scratch,
) -> Result<ScreenSamples> {
    let confidence = noise::screening_confidence(tree, input, scatter, scratch)?;
    let mut samples = Vec::new();
    let mut index_of = Vec::new();
    for d in 0..=tree.depth() {
        let records = level_records(input, d);
        let occupied = records.occupied().len();
        let mut level: MappedVec<ScreenSample> =
            scratch.collect(occupied, std::iter::empty(), "samples")?;
        let mut index = scratch.filled(records.len(), NONE, "sample-index")?;
        let factors = &confidence[usize::from(d)];
        for (slot, (i, r)) in records.occupied_nodes().enumerate() {
            if r.point_count == 0 || r.weight_sum.is_nan() || r.weight_sum <= 0.0 {
                continue;
            }
            let inv = 1.0 / r.point_count as f64;
            let position = r.position_sum.map(|c| c * inv);
            if !position.iter().all(|c| c.is_finite()) {
                continue;
            }
            index[i] = level.len() as u32;
            level.push(ScreenSample {
                position,
                weight: r.weight_sum * factors[slot],
                node: i as u32,
                pad: 0,
            });
        }
        samples.push(level);
        index_of.push(index);
    }
    // The normalisation is the samples' own weight, not the weight left after the noise
    // factors: noisy screening samples weigh less, they do not make the others weigh more.
    let total_weight = level_records(input, tree.depth())
        .occupied()
        .iter()
        .filter(|r| r.point_count > 0 && r.weight_sum.is_finite() && r.weight_sum > 0.0)
        .filter(|r| r.position_sum.iter().all(|c| c.is_finite()))
        .map(|r| r.weight_sum)
        .sum();
    Ok(ScreenSamples {
        samples,
        index_of,
        total_weight,
    })
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use crate::octree::build::{write_store, Frame};
    use crate::octree::OctreeStore;
    use crate::poisson::bspline::{Basis1d, Boundary, Degree};
    use crate::poisson::elements::Elements;
    use crate::poisson::scratch::Scratch;
    use crate::poisson::tree::Hierarchy;
    use crate::poisson::TreeInput;

    /// `n` points on a sphere of radius `r` around the cube's centre, outward normals, their
    /// density along z warped by `warp` (1: uniform; 3: the upper pole three times denser).
    fn sphere(n: usize, r: f64, warp: f64) -> Vec<(DVec3, DVec3, u16)> {
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let u = (i as f64 + 0.5) / n as f64;
                // Density ∝ 1 + 2a(1 + z) over z (area is uniform in z): invert its
                // cumulative a·y² + y (y = 1 + z) at u times the total.
                let a = (warp - 1.0) / 4.0;
                let target = u * (2.0 + 4.0 * a);
                let y = if a == 0.0 {
                    target
                } else {
                    (-1.0 + (1.0 + 4.0 * a * target).sqrt()) / (2.0 * a)
                };
                let z = y - 1.0;
                let z = z.clamp(-1.0, 1.0);
                let s = (1.0 - z * z).sqrt();
                let phi = golden * i as f64;
                let d = DVec3::new(s * phi.cos(), s * phi.sin(), z);
                (DVec3::splat(0.5) + r * d, d, 0)
            })
            .collect()
    }

    /// Dense samples splat at the finest depth; below the threshold (`--samples-per-node` of
    /// weight per finest node-face area) the depth falls smoothly, one level per fourfold
    /// sparser sampling, whatever the surface's orientation (PoissonRecon's depth).
    #[test]
    fn the_splatting_depth_falls_smoothly_one_level_per_fourfold_sparser_sampling() {
        use super::fractional_depth;
        let (finest, spn) = (8u8, 1.5);
        let w2 = (-2.0 * f64::from(finest)).exp2();
        let threshold = w2 / spn;
        assert_eq!(
            fractional_depth(finest, 0.5 * threshold, spn),
            (finest, 0.0)
        );
        assert_eq!(fractional_depth(finest, threshold, spn), (finest, 0.0));
        let mut last: Option<f64> = None;
        for k in 1..40 {
            let area = threshold * 4f64.powf(f64::from(k) / 8.0);
            let (lower, share) = fractional_depth(finest, area, spn);
            assert!((0.0..1.0).contains(&share), "share {share}");
            let depth = f64::from(lower) + share;
            let expected = f64::from(finest) - f64::from(k) / 8.0;
            assert!(
                (depth - expected).abs() < 1e-9,
                "k {k}: {depth} vs {expected}"
            );
            if let Some(previous) = last {
                assert!(
                    (previous - depth - 0.125).abs() < 1e-9,
                    "{previous} -> {depth}"
                );
            }
            last = Some(depth);
        }
        // Four times the area per sample: one level coarser, exactly.
        assert_eq!(
            fractional_depth(finest, 4.0 * threshold, spn),
            (finest - 1, 0.0)
        );
        // Nothing splats above the root, however sparse.
        assert_eq!(fractional_depth(finest, 1e30, spn), (0, 0.0));
    }

    /// The counts of the levels at and above the dense grid's depth, restricted from the grid,
    /// are the ones counted level by level, to rounding; the test's cloud makes samples use
    /// kernel levels below the grid's depth.
    #[test]
    fn counts_restricted_from_the_grid_are_the_counts_of_every_level() {
        let dir = tempfile::tempdir().expect("temp dir");
        write_store(dir.path(), &sphere(20_000, 0.3, 6.0), 8, &Frame::identity()).expect("store");
        let store = OctreeStore::open(dir.path()).expect("opens");
        let input = TreeInput::from_store(&store);
        let tree = Hierarchy::build_in(&input.level_keys(), &crate::poisson::Scratch::in_memory())
            .expect("tree");
        for boundary in [Boundary::Neumann, Boundary::Dirichlet] {
            let basis = Basis1d {
                degree: Degree::Quadratic,
                boundary,
            };
            let elements = Elements::new(basis, 8);
            let scratch = Scratch::in_memory();
            let grid =
                super::counts_with(&tree, &elements, &input, 1.5, &scratch, true).expect("counts");
            let direct =
                super::counts_with(&tree, &elements, &input, 1.5, &scratch, false).expect("counts");
            let used: Vec<usize> = (0..grid.len()).filter(|&d| !direct[d].is_empty()).collect();
            assert!(used.len() >= 3, "levels counted: {used:?}");
            for d in used {
                let scale = direct[d].iter().fold(0.0f64, |m, &v| m.max(v.abs()));
                assert!(scale > 0.0);
                for (q, (&a, &b)) in grid[d].iter().zip(direct[d].iter()).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-12 * scale,
                        "level {d} node {q}: {a} vs {b}"
                    );
                }
            }
        }
    }

    /// The samples' areas add up to the sphere's area, for uniform and for warped sampling:
    /// the kernel density estimate and its plane integral κ are calibrated, and a denser
    /// region gives each of its samples less area.
    #[test]
    fn sample_areas_add_up_to_the_surface_area() {
        let r = 0.3;
        let truth = 4.0 * std::f64::consts::PI * r * r;
        for (warp, n) in [(1.0, 30_000), (3.0, 30_000)] {
            let dir = tempfile::tempdir().expect("temp dir");
            write_store(dir.path(), &sphere(n, r, warp), 7, &Frame::identity()).expect("store");
            let store = OctreeStore::open(dir.path()).expect("opens");
            let input = TreeInput::from_store(&store);
            let tree =
                Hierarchy::build_in(&input.level_keys(), &crate::poisson::Scratch::in_memory())
                    .expect("tree");
            let basis = Basis1d {
                degree: Degree::Quadratic,
                boundary: Boundary::Neumann,
            };
            let elements = Elements::new(basis, 7);
            let scratch = Scratch::in_memory();
            let scatter =
                crate::poisson::noise::leaf_scatter(&tree, &input, &scratch).expect("scatter");
            let splat = super::splat_normals(&tree, &elements, &input, 1.5, &scatter, &scratch)
                .expect("splat");
            let ratio = splat.area / truth;
            assert!(
                (0.93..1.07).contains(&ratio),
                "warp {warp}: estimated area {:.4} vs {truth:.4} (ratio {ratio:.3})",
                splat.area
            );
        }
    }
}
