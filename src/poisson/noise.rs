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
//! height changes it by 0.005%). Only the samples whose normal is within about 26° of the
//! node's mean normal count, with their own centroid and mean normal: across a crease, or a
//! bend sharper than the node, the others would pass for noise (on the noise-free 6-view
//! bunny scan the factor cost 3.4% of the error with every sample counted, 1.2% so). A node
//! whose normals disagree (two sides of a thin part) gives no estimate (0). A coarser node's
//! σ² is the mean of its samples'.
//!
//! The same σ² bounds the splatting depth ([`capped_splat_depth`]): a sample splats no finer
//! than the depth whose cell width is σ. Finer, the field `V` carries the noise's shape at
//! scales the surface does not have; at that bound the 0.5%-noise torus and bunny at depth 9
//! lose 11–12% of their error, and a clean cloud (σ² about 0) splats as before
//! (`benches/results/2026-12-24-accuracy-night.md`).
//!
//! Cost: two passes over the noise nodes' point columns (samples of nested noise nodes are
//! read again), one `f64` per occupied finest node for σ², and per level one `f64` per
//! occupied node.

use crate::error::Result;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::tree::Hierarchy;
use crate::poisson::TreeInput;

/// Samples a node must hold for its samples' scatter to stand for the noise of the nodes
/// below it.
pub(crate) const NOISE_SAMPLES: u64 = 32;

/// `(σ/√n)² / w²` at which a screening sample keeps half its weight.
const HALF_WEIGHT_SCATTER: f64 = 2.0;

/// The cell width, in units of the scatter σ, of the finest depth a sample is splatted at.
const SPLAT_WIDTH_PER_SCATTER: f64 = 1.0;

/// The cosine within which a sample's normal must be of its noise node's mean normal for
/// its height to count in the scatter (about 26°): samples across a crease, or around a
/// bend sharper than the node, are left out instead of being taken for noise.
const AGREEING_NORMAL_COS: f64 = 0.9;

/// Samples agreeing with their node's mean normal needed for a scatter estimate.
const AGREEING_SAMPLES: usize = 8;

/// The length of a node's mean normal, as a share of its samples' weight, below which its
/// normals are taken to disagree (two sides of a thin part, a sharp crease): its samples do not
/// sample one sheet, so their scatter off the mean plane is no noise estimate (0 is used).
const MIN_NORMAL_AGREEMENT: f64 = 0.5;

/// Per occupied finest node (in the order of the level's records): the scatter σ² of its
/// noise node's samples, 0 where it is unknown. Computed once, for the screening factors
/// and the splatting depth.
pub(crate) fn leaf_scatter(
    tree: &Hierarchy,
    input: &TreeInput<'_>,
    scratch: &Scratch,
) -> Result<MappedVec<f64>> {
    let depth = tree.depth();
    let finest = input.levels[usize::from(depth)];
    let mut cache: Vec<Option<(u32, f64)>> = vec![None; usize::from(depth) + 1];
    let values = finest.occupied_nodes().map(|(leaf, _)| {
        let (d, node) = noise_node(tree, input, leaf as u32, NOISE_SAMPLES);
        match cache[usize::from(d)] {
            Some((cached, v)) if cached == node => v,
            _ => {
                let v = scatter(input, d, node as usize);
                cache[usize::from(d)] = Some((node, v));
                v
            }
        }
    });
    scratch.collect(finest.occupied().len(), values, "scatter")
}

/// Per level, per occupied node (in the order of the level's records): the factor by which
/// its screening sample's weight is multiplied, in (0, 1]. `scatter` is [`leaf_scatter`]'s.
pub(crate) fn screening_confidence(
    tree: &Hierarchy,
    input: &TreeInput<'_>,
    scatter: &[f64],
    scratch: &Scratch,
) -> Result<Vec<MappedVec<f64>>> {
    let depth = tree.depth();
    let finest = input.levels[usize::from(depth)];
    // Per finest node: its samples' scatter σ² (its noise node's) times their number.
    let mut sums = scratch.collect(
        finest.occupied().len(),
        finest
            .occupied()
            .iter()
            .zip(scatter)
            .map(|(r, &sigma2)| sigma2 * r.point_count as f64),
        "scatter",
    )?;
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

/// A sample's fractional splatting depth (`lower` plus `upper_share`, see
/// `density::fractional_depth`), no finer than the depth whose cell width is its scatter
/// `σ` (`sigma2` = σ², in unit-cube lengths): noise below `σ` is no detail of the surface, and
/// splatted finer it puts the noise's shape into the field.
pub(crate) fn capped_splat_depth(lower: u8, upper_share: f64, sigma2: f64) -> (u8, f64) {
    if !sigma2.is_finite() || sigma2 <= 0.0 {
        return (lower, upper_share);
    }
    let cap = -(SPLAT_WIDTH_PER_SCATTER * sigma2.sqrt()).log2();
    let depth = f64::from(lower) + upper_share;
    if cap >= depth {
        return (lower, upper_share);
    }
    let capped = cap.max(0.0);
    let floor = (capped.floor() as u8).min(lower);
    (floor, (capped - f64::from(floor)).clamp(0.0, 1.0))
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

/// The variance of the height `½ (p − c)·(n̄ + n_p)` (`c` the centroid, `n̄` the mean normal,
/// `n_p` the sample's unit normal) over those of a node's samples whose normal is within
/// [`AGREEING_NORMAL_COS`] of the node's mean normal, `c` and `n̄` being theirs. On a smooth
/// surface without noise that height is constant to second order (the sample's own tangent
/// plane and the mean one bow apart as the surface does), so curvature does not pass for
/// noise; position noise along the normal adds its variance. On a crease the samples of each
/// face disagree with the mean normal between them, so a node across an edge keeps one
/// face's samples, which lie in a plane, or none. 0 for fewer than [`AGREEING_SAMPLES`]
/// such samples or no mean normal.
fn scatter(input: &TreeInput<'_>, depth: u8, node: usize) -> f64 {
    let r = input.levels[usize::from(depth)].record(node);
    let norm = r.normal_sum.iter().map(|c| c * c).sum::<f64>().sqrt();
    // False for NaN too.
    let normals_agree = norm > MIN_NORMAL_AGREEMENT * r.weight_sum;
    if r.point_count < 2 || !normals_agree {
        return 0.0;
    }
    let node_normal = r.normal_sum.map(|c| c / norm);
    let start = usize::try_from(r.point_start).unwrap_or(usize::MAX);
    let count = usize::try_from(r.point_count).unwrap_or(0);
    let end = start
        .saturating_add(count)
        .min(input.positions.len())
        .min(input.normals.len());
    let agreeing = || {
        (start.min(end)..end).filter_map(|s| {
            let (p, n) = unit_sample(input, s)?;
            (dot(n, node_normal) > AGREEING_NORMAL_COS).then_some((p, n))
        })
    };
    let (mut n, mut position_sum, mut normal_sum) = (0usize, [0.0; 3], [0.0; 3]);
    for (p, normal) in agreeing() {
        n += 1;
        for i in 0..3 {
            position_sum[i] += p[i];
            normal_sum[i] += normal[i];
        }
    }
    let length = dot(normal_sum, normal_sum).sqrt();
    if n < AGREEING_SAMPLES || length <= 0.0 {
        return 0.0;
    }
    let mean_normal = normal_sum.map(|c| c / length);
    let centroid = position_sum.map(|v| v / n as f64);
    let (mut sum, mut sum2) = (0.0, 0.0);
    for (p, normal) in agreeing() {
        let h: f64 = (0..3)
            .map(|i| 0.5 * (p[i] - centroid[i]) * (mean_normal[i] + normal[i]))
            .sum();
        sum += h;
        sum2 += h * h;
    }
    let mean = sum / n as f64;
    (sum2 / n as f64 - mean * mean).max(0.0)
}

/// Sample `s`'s position and unit normal, when both are finite and the normal is not zero.
fn unit_sample(input: &TreeInput<'_>, s: usize) -> Option<([f64; 3], [f64; 3])> {
    let p = input.positions[s].map(f64::from);
    let normal = input.normals[s].map(f64::from);
    let length = dot(normal, normal).sqrt();
    let usable = length > 0.0 && p.iter().chain(&normal).all(|c| c.is_finite());
    usable.then(|| (p, normal.map(|c| c / length)))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::{capped_splat_depth, confidence, leaf_scatter};
    use crate::octree::build::{write_store, Frame};
    use crate::octree::OctreeStore;
    use crate::poisson::scratch::Scratch;
    use crate::poisson::tree::Hierarchy;
    use crate::poisson::TreeInput;

    /// Every occupied finest node's scatter σ² of a cloud written as a depth-7 store.
    fn scatter_of(points: &[(DVec3, DVec3, u16)]) -> Vec<f64> {
        let dir = tempfile::tempdir().expect("temp dir");
        write_store(dir.path(), points, 7, &Frame::identity()).expect("store");
        let store = OctreeStore::open(dir.path()).expect("opens");
        let input = TreeInput::from_store(&store);
        let scratch = Scratch::in_memory();
        let tree = Hierarchy::build_in(&input.level_keys(), &scratch).expect("tree");
        let scatter = leaf_scatter(&tree, &input, &scratch).expect("scatter");
        scatter.iter().copied().collect()
    }

    /// The `i`-th element of the van der Corput sequence in `base` (Halton coordinates), in
    /// (0, 1).
    fn halton(i: usize, base: usize) -> f64 {
        let (mut f, mut r, mut i) = (1.0, 0.0, i + 1);
        while i > 0 {
            f /= base as f64;
            r += f * (i % base) as f64;
            i /= base;
        }
        r
    }

    #[test]
    fn a_clean_crease_shows_no_scatter_and_a_noisy_plane_shows_its_own() {
        const X0: f64 = 0.486375;
        // The noisy plane's height: the middle of a depth-5 node, whose 78 or so samples make
        // the noise nodes.
        const Z0: f64 = 0.515625;
        let n = 20_000;
        let uv = |i: usize| (0.25 + 0.5 * halton(i, 2), 0.25 + 0.5 * halton(i, 3));
        // A roof: two clean faces meeting at a right angle along x = X0, inside the nodes
        // that hold 32 samples (not on a node boundary), so some of them straddle it.
        let roof: Vec<_> = (0..n)
            .map(|i| {
                let (x, y) = uv(i);
                let side = if x < X0 { -1.0 } else { 1.0 };
                let z = 0.6 - (x - X0).abs();
                let normal = DVec3::new(side, 0.0, 1.0).normalize();
                (DVec3::new(x, y, z), normal, 0)
            })
            .collect();
        let cell = 1.0 / 128.0;
        let worst = scatter_of(&roof).into_iter().fold(0.0f64, f64::max);
        assert!(worst < 1e-6 * cell * cell, "clean crease: σ² {worst:e}");
        // A plane with Gaussian noise σ = half a depth-7 cell along its normal.
        let sigma = 0.5 * cell;
        let noisy: Vec<_> = (0..n)
            .map(|i| {
                let (x, y) = uv(i);
                let (a, b) = (halton(i, 5).max(1e-12), halton(i, 7));
                let g = (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos();
                (DVec3::new(x, y, Z0 + sigma * g), DVec3::Z, 0)
            })
            .collect();
        let mut found = scatter_of(&noisy);
        found.sort_by(f64::total_cmp);
        let median = found[found.len() / 2];
        assert!(
            (median / (sigma * sigma) - 1.0).abs() < 0.15,
            "noisy plane: median σ² {median:e}, true {:e}",
            sigma * sigma
        );
    }

    #[test]
    fn a_noisy_sample_splats_no_finer_than_its_scatter() {
        // No scatter, or a scatter finer than the depth: unchanged.
        assert_eq!(capped_splat_depth(9, 0.25, 0.0), (9, 0.25));
        let w10 = (-10f64).exp2();
        assert_eq!(capped_splat_depth(9, 0.25, (w10 * w10) / 4.0), (9, 0.25));
        // A scatter of one depth-7 cell: depth 7 exactly.
        let w7 = (-7f64).exp2();
        let (lower, share) = capped_splat_depth(9, 0.25, w7 * w7);
        assert_eq!(lower, 7);
        assert!(share.abs() < 1e-9, "{share}");
        // Between levels: the fractional depth of the width, not a rounded one.
        let (lower, share) = capped_splat_depth(9, 0.5, (1.5 * w7) * (1.5 * w7));
        assert_eq!(lower, 6);
        assert!((share - (1.0 - 1.5f64.log2())).abs() < 1e-9, "{share}");
    }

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
