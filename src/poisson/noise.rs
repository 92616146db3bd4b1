//! How far the samples scatter off the surface they sample, and how much each level's
//! screening samples can be trusted for it.
//!
//! The screening term asks χ to take its iso-value at every occupied node's centroid, through
//! B-splines of that node's width `w`: a constraint on where the surface is, at that level's
//! resolution. With noisy samples (positions scattered by σ along the normal) the centroid of
//! a node holding `n` samples is off the surface by about `σ / √n`; at the fine levels, where
//! a node holds one or two samples and σ spans several cells, the constraint is the noise's
//! shape, not the surface's: screened at full weight it pins χ to the iso-value all through
//! the noisy shell and opens handles (the 0.5%-noise torus at depth 9: genus 6 with the
//! screening, genus 1 and 2.5× less error without it,
//! `benches/results/2026-12-24-noise-aware-screening.md`). So each screening sample's weight
//! is multiplied by
//!
//! `c = 1 / (1 + r²)`, `r = σ² / (2 n w²)`:
//!
//! half weight where the centroid's scatter `σ/√n` is `√2 w`, full weight (within 1%) below
//! `0.45 w`, nearly none above `4 w`. The squared ratio keeps the factor flat near 1, where
//! the estimate of σ on clean clouds is mostly the shape's own (creases of a faceted mesh);
//! `1/(1 + σ²/(n w²))` cost 3.6% of the clean bunny's mean error at depth 9, this 1.1%.
//!
//! σ² is the scatter of the samples of the node's deepest ancestor (or the node itself)
//! holding at least [`NOISE_SAMPLES`] samples, enough for a variance; a finest node's one or
//! two samples say nothing of it. It is the variance of each sample's height
//! `½ (p − c)·(n̄ + n_p)` (`c` the centroid, `n̄` the mean normal, `n_p` the sample's
//! normal), which on a smooth surface is constant to second order: curvature does not pass
//! for noise (the plain variance along `n̄` did, and cost 0.6% on the clean torus; this
//! height changes it by 0.005%). A node whose normals disagree (two sides of a thin part)
//! gives no estimate (0). A coarser node's σ² is the mean of its samples'.
//!
//! Cost: one pass over the point columns (samples of nested noise nodes are read again),
//! and per level one `f64` per occupied node.

use crate::error::Result;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::tree::Hierarchy;
use crate::poisson::TreeInput;

/// Samples a node must hold for its samples' scatter to stand for the noise of the nodes
/// below it.
pub(crate) const NOISE_SAMPLES: u64 = 32;

/// `(σ/√n)² / w²` at which a screening sample keeps half its weight.
const HALF_WEIGHT_SCATTER: f64 = 2.0;

/// The length of a node's mean normal, as a share of its samples' weight, below which its
/// normals are taken to disagree (two sides of a thin part, a sharp crease): its samples do not
/// sample one sheet, so their scatter off the mean plane is no noise estimate (0 is used).
const MIN_NORMAL_AGREEMENT: f64 = 0.5;

/// Per level, per occupied node (in the order of the level's records): the factor by which
/// its screening sample's weight is multiplied, in (0, 1].
pub(crate) fn screening_confidence(
    tree: &Hierarchy,
    input: &TreeInput<'_>,
    scratch: &Scratch,
) -> Result<Vec<MappedVec<f64>>> {
    let depth = tree.depth();
    let finest = input.levels[usize::from(depth)];
    // Per finest node: its samples' scatter σ² (its noise node's) times their number.
    let mut sums = scratch.zeroed::<f64>(finest.occupied().len(), "scatter")?;
    let mut cache: Vec<Option<(u32, f64)>> = vec![None; usize::from(depth) + 1];
    for (sum, (leaf, r)) in sums.iter_mut().zip(finest.occupied_nodes()) {
        let (d, node) = noise_node(tree, input, leaf as u32, NOISE_SAMPLES);
        let sigma2 = match cache[usize::from(d)] {
            Some((cached, v)) if cached == node => v,
            _ => {
                let v = scatter(input, d, node as usize);
                cache[usize::from(d)] = Some((node, v));
                v
            }
        };
        *sum = sigma2 * r.point_count as f64;
    }
    let mut factors: Vec<MappedVec<f64>> = Vec::with_capacity(usize::from(depth) + 1);
    for d in (0..=depth).rev() {
        let records = input.levels[usize::from(d)];
        let width = (-f64::from(d)).exp2();
        factors.push(scratch.collect(
            records.occupied().len(),
            records.occupied().iter().zip(sums.iter()).map(|(r, &sum)| {
                let n = r.point_count;
                confidence(if n > 0 { sum / n as f64 } else { 0.0 }, n, width)
            }),
            "noise",
        )?);
        if d > 0 {
            let above = input.levels[usize::from(d) - 1];
            let mut parents = scratch.zeroed::<f64>(above.occupied().len(), "scatter")?;
            for ((node, _), &sum) in records.occupied_nodes().zip(sums.iter()) {
                let parent = tree.level(d).parent[node] as usize;
                if let Some(s) = above.slot(parent) {
                    parents[s] += sum;
                }
            }
            sums = parents;
        }
    }
    factors.reverse();
    Ok(factors)
}

/// `1 / (1 + r²)`, `r = σ² / (2 n w²)`: the weight of a centroid of `n` samples scattered by
/// `σ²` as a constraint at resolution `w` (1 without scatter or samples).
pub(crate) fn confidence(sigma2: f64, samples: u64, width: f64) -> f64 {
    if samples == 0 || !sigma2.is_finite() || sigma2 <= 0.0 {
        return 1.0;
    }
    let r = sigma2 / (samples as f64 * HALF_WEIGHT_SCATTER * width * width);
    1.0 / (1.0 + r * r)
}

/// The deepest ancestor (or the node itself) of finest node `leaf` holding at least
/// `samples` samples (the root when none does), as (depth, index).
fn noise_node(tree: &Hierarchy, input: &TreeInput<'_>, leaf: u32, samples: u64) -> (u8, u32) {
    let mut d = tree.depth();
    let mut node = leaf;
    while d > 0
        && input.levels[usize::from(d)]
            .record(node as usize)
            .point_count
            < samples
    {
        node = tree.level(d).parent[node as usize];
        d -= 1;
    }
    (d, node)
}

/// The variance over a node's samples of their height `½ (p − c)·(n̄ + n_p)` (`c` the
/// centroid, `n̄` the mean normal, `n_p` the sample's unit normal). On a smooth surface
/// without noise that height is constant to second order (the sample's own tangent plane and
/// the mean one bow apart as the surface does), so curvature does not pass for noise; position
/// noise along the normal adds its variance. 0 for fewer than two samples or no mean normal.
fn scatter(input: &TreeInput<'_>, depth: u8, node: usize) -> f64 {
    let r = input.levels[usize::from(depth)].record(node);
    let norm = r.normal_sum.iter().map(|c| c * c).sum::<f64>().sqrt();
    // False for NaN too.
    let normals_agree = norm > MIN_NORMAL_AGREEMENT * r.weight_sum;
    if r.point_count < 2 || !normals_agree {
        return 0.0;
    }
    let mean_normal = r.normal_sum.map(|c| c / norm);
    let centroid = r.position_sum.map(|v| v / r.point_count as f64);
    let start = usize::try_from(r.point_start).unwrap_or(usize::MAX);
    let count = usize::try_from(r.point_count).unwrap_or(0);
    let end = start
        .saturating_add(count)
        .min(input.positions.len())
        .min(input.normals.len());
    let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0usize);
    for s in start.min(end)..end {
        let p = input.positions[s].map(f64::from);
        let normal = input.normals[s].map(f64::from);
        let length = normal.iter().map(|c| c * c).sum::<f64>().sqrt();
        let has_normal = length > 0.0;
        if !has_normal || !p.iter().chain(&normal).all(|c| c.is_finite()) {
            continue;
        }
        let h: f64 = (0..3)
            .map(|i| 0.5 * (p[i] - centroid[i]) * (mean_normal[i] + normal[i] / length))
            .sum();
        sum += h;
        sum2 += h * h;
        n += 1;
    }
    if n < 2 {
        return 0.0;
    }
    let mean = sum / n as f64;
    (sum2 / n as f64 - mean * mean).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::confidence;

    #[test]
    fn a_centroid_keeps_its_weight_while_its_scatter_is_small_against_the_width() {
        let w = 0.01;
        assert_eq!(confidence(0.0, 1, w), 1.0);
        assert_eq!(confidence(1e-4, 0, w), 1.0);
        // Scatter √2 w of one sample, or 2√2 w over four: half.
        assert!((confidence(2.0 * w * w, 1, w) - 0.5).abs() < 1e-12);
        assert!((confidence(8.0 * w * w, 4, w) - 0.5).abs() < 1e-12);
        // Well below the width: within 1%; well above: almost nothing.
        assert!(confidence(0.2 * w * w, 1, w) > 0.99);
        assert!(confidence(16.0 * w * w, 1, w) < 0.02);
        // More samples, better known: a larger factor.
        assert!(confidence(4.0 * w * w, 8, w) > confidence(4.0 * w * w, 2, w));
    }
}
