//! The sampling depth at a point: PoissonRecon's `--density` value, which its SurfaceTrimmer
//! trims by. It is the (fractional) octree depth at which the samples near the point would
//! put `SAMPLES_PER_NODE` of weight on each `w × w` of surface (`w` that depth's cell width):
//! high where the sampling is dense, falling by one per fourfold sparser sampling, and low
//! over the caps a Poisson surface closes holes with. The same `--trim` value therefore keeps
//! the same part of a surface as SurfaceTrimmer's.
//!
//! This module owns the estimate; it reads the store's per-node sample weights and nothing
//! else (not the solver's splat).
//!
//! # Estimate
//! At the kernel depth `k = D − 2` (PoissonRecon's default `--kernelDepth`), the samples'
//! weight near `p` is `E_k = Σ_q m_q B_q(p)` over the 27 nodes `q` around `p`, with `B_q` the
//! node's quadratic B-spline and `m_q = Σ_s w_s B_q(s)` the samples splatted into it (each
//! depth-`k` node's samples lumped at their centroid, which the store keeps). A plane sampled
//! at `ρ` per unit area gives `E_k = ρ w_k² Σ_j B(t − j)²` through a point at offset `t` in
//! its cell, `∫ B² = 11/20` on average (`PLANE_KERNEL`), so `s_k = E_k / PLANE_KERNEL` is the
//! weight per `w_k²` of surface.
//! When `s_k ≥ SAMPLES_PER_NODE` the depth is `k + log₄(s_k / SAMPLES_PER_NODE)`; otherwise
//! the walk goes up the levels until `s` reaches it and interpolates between the two last
//! levels in `log s`, as PoissonRecon does.
//!
//! # References
//! - Kazhdan, Bolitho, Hoppe 2006, §4.3 (the sampling-density estimate and depth).
//! - Kazhdan, Hoppe 2013 (the trimming tool that ships with PoissonRecon).

use std::collections::HashMap;

use glam::DVec3;

use crate::octree::key::NodeKey;
use crate::octree::store::OctreeStore;

/// The samples per node the depth is measured against: PoissonRecon's default
/// `--samplesPerNode`, which its `--density` values (and so its trim values) refer to.
pub const SAMPLES_PER_NODE: f64 = 1.5;

/// Levels between the finest depth and the kernel depth (PoissonRecon's `--kernelDepth`
/// default, `depth − 2`).
const KERNEL_LEVELS_UP: u8 = 2;

/// `∫ B(t)² dt = 11/20` for the quadratic B-spline: what a plane of unit sample weight per
/// node-face area gives `E` through the point, on average over where it crosses its cells
/// (module docs).
const PLANE_KERNEL: f64 = 11.0 / 20.0;

/// The quadratic B-spline centred at 0 (support `[−3/2, 3/2]`).
fn quadratic_bspline(t: f64) -> f64 {
    let a = t.abs();
    if a <= 0.5 {
        0.75 - a * a
    } else if a < 1.5 {
        let b = 1.5 - a;
        0.5 * b * b
    } else {
        0.0
    }
}

/// A node's sample weight and the centroid of its samples (unit cube).
#[derive(Clone, Copy)]
struct Lump {
    weight: f64,
    centroid: DVec3,
}

/// Sampling depths at points of one store, with the node lumps and splatted weights it has
/// computed kept.
pub struct SamplingDepth<'s> {
    store: &'s OctreeStore,
    finest: u8,
    lumps: HashMap<(u8, NodeKey), Option<Lump>>,
    splatted: HashMap<(u8, NodeKey), f64>,
}

/// The `(key, coords)` of cell `coords` at `depth`, `None` outside the unit cube.
fn cell_key(depth: u8, coords: [i64; 3]) -> Option<NodeKey> {
    let side = 1i64 << depth;
    if coords.iter().any(|&c| c < 0 || c >= side) {
        return None;
    }
    Some(NodeKey::from_coords(
        coords[0] as u32,
        coords[1] as u32,
        coords[2] as u32,
    ))
}

/// `B_c(p)`: the B-spline of cell `c` at depth scale `scale` (cells per unit), at `p`.
fn cell_bspline(scale: f64, c: [i64; 3], p: DVec3) -> f64 {
    let q = [p.x * scale, p.y * scale, p.z * scale];
    (0..3)
        .map(|a| quadratic_bspline(q[a] - (c[a] as f64 + 0.5)))
        .product()
}

/// The 27 cells around cell `c` (offsets −1..=1).
fn ring(c: [i64; 3]) -> impl Iterator<Item = [i64; 3]> {
    (0..27).map(move |i| [c[0] + i % 3 - 1, c[1] + (i / 3) % 3 - 1, c[2] + i / 9 - 1])
}

impl<'s> SamplingDepth<'s> {
    /// An estimator over `store`'s samples.
    pub fn new(store: &'s OctreeStore) -> Self {
        SamplingDepth {
            store,
            finest: store.depth(),
            lumps: HashMap::new(),
            splatted: HashMap::new(),
        }
    }

    /// The samples of node `(depth, coords)` lumped at their centroid (`None`: none there).
    fn lump(&mut self, depth: u8, coords: [i64; 3]) -> Option<Lump> {
        let key = cell_key(depth, coords)?;
        let store = self.store;
        *self.lumps.entry((depth, key)).or_insert_with(|| {
            let record = store.record(depth, store.find(depth, key)?);
            if record.point_count == 0 || record.weight_sum.is_nan() || record.weight_sum <= 0.0 {
                return None;
            }
            let inv = 1.0 / record.point_count as f64;
            let centroid = DVec3::from(record.position_sum.map(|c| c * inv));
            centroid.is_finite().then_some(Lump {
                weight: record.weight_sum,
                centroid,
            })
        })
    }

    /// `m_q = Σ_s w_s B_q(s)` of cell `q` at `depth`, each node's samples lumped at their
    /// centroid.
    fn splatted_weight(&mut self, depth: u8, q: [i64; 3]) -> f64 {
        let Some(key) = cell_key(depth, q) else {
            return 0.0;
        };
        if let Some(&m) = self.splatted.get(&(depth, key)) {
            return m;
        }
        let scale = f64::from(1u32 << depth);
        let mut m = 0.0;
        for c in ring(q) {
            if let Some(lump) = self.lump(depth, c) {
                m += lump.weight * cell_bspline(scale, q, lump.centroid);
            }
        }
        self.splatted.insert((depth, key), m);
        m
    }

    /// `s_d`: the sample weight per `w_d²` of surface near `p` (unit-cube coordinates).
    fn per_face_area(&mut self, depth: u8, p: DVec3) -> f64 {
        let scale = f64::from(1u32 << depth);
        let cell = [p.x, p.y, p.z].map(|c| (c * scale).floor() as i64);
        let mut sum = 0.0;
        for q in ring(cell) {
            let b = cell_bspline(scale, q, p);
            if b > 0.0 {
                sum += b * self.splatted_weight(depth, q);
            }
        }
        sum / PLANE_KERNEL
    }

    /// The sampling depth at `p` (module docs); 0 where no level has samples near `p`.
    pub fn at(&mut self, p: DVec3) -> f64 {
        let mut depth = self.finest.saturating_sub(KERNEL_LEVELS_UP);
        let mut fine = self.per_face_area(depth, p);
        if fine >= SAMPLES_PER_NODE {
            return f64::from(depth) + (fine / SAMPLES_PER_NODE).log2() / 2.0;
        }
        let mut coarse = fine;
        while coarse < SAMPLES_PER_NODE && depth > 0 {
            depth -= 1;
            fine = coarse;
            coarse = self.per_face_area(depth, p);
        }
        if coarse <= 0.0 {
            return 0.0;
        }
        if fine <= 0.0 {
            return f64::from(depth);
        }
        if coarse <= fine {
            return f64::from(depth) + (coarse / SAMPLES_PER_NODE).log2() / 2.0;
        }
        f64::from(depth) + (coarse / SAMPLES_PER_NODE).ln() / (coarse / fine).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::quadratic_bspline;

    /// The B-spline is a partition of unity, and `Σ_j B(t − j)²` averaged over a cell is
    /// `PLANE_KERNEL`.
    #[test]
    fn the_bspline_sums_to_one_and_its_squares_average_to_the_plane_kernel() {
        for i in 0..=20 {
            let t = -0.5 + f64::from(i) / 20.0;
            let sum: f64 = (-2..=2).map(|k| quadratic_bspline(t - f64::from(k))).sum();
            assert!((sum - 1.0).abs() < 1e-12, "t {t}: {sum}");
        }
        let n = 100_000;
        let mean: f64 = (0..n)
            .map(|i| {
                let t = -0.5 + (f64::from(i) + 0.5) / f64::from(n);
                (-2..=2)
                    .map(|k| quadratic_bspline(t - f64::from(k)).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / f64::from(n);
        assert!((mean - super::PLANE_KERNEL).abs() < 1e-9, "{mean}");
    }
}
