//! The solved indicator function: χ and ∇χ at any point of the unit cube (the sum of every
//! level's B-splines), and the iso-value that separates inside from outside.
//!
//! Convention: χ is larger inside the surface (its gradient points against the samples'
//! normals); the surface is `χ = iso_value()`. Evaluation walks the levels from the root,
//! carrying the 3×3×3 ring of nodes around the point's cell (derived from the parent's ring,
//! so cells absent from the tree are fine) and stops once a ring is empty. This module does
//! not solve anything; `multigrid` and `mod.rs` produce the coefficients.

use serde::{Deserialize, Serialize};

use crate::poisson::elements::Elements;
use crate::poisson::scratch::MappedVec;
use crate::poisson::tree::{ring_slot, Hierarchy, Ring27, NONE};

/// Per-level outcome of the solve.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LevelReport {
    /// Depth of the level.
    pub depth: u8,
    /// Nodes (unknowns) at this level.
    pub nodes: u64,
    /// Stored matrix entries of this level.
    pub nonzeros: u64,
    /// True when the rows lived in a memory-mapped scratch file.
    pub rows_on_disk: bool,
    /// `"cg"` or `"gauss-seidel"`.
    pub method: String,
    /// CG iterations or Gauss–Seidel sweeps.
    pub iterations: u32,
    /// `‖b − A x‖` of this level's corrected system before and after relaxation.
    pub residual_before: f64,
    /// `‖b − A x‖` after relaxation.
    pub residual_after: f64,
    /// Wall time for the level (constraint correction, assembly, relaxation), seconds.
    pub seconds: f64,
    /// Of which: correcting the constraints for the coarser levels, assembling the rows
    /// (zero when the level is relaxed matrix-free), relaxing, seconds.
    #[serde(default)]
    pub seconds_correct: f64,
    #[serde(default)]
    /// Seconds assembling the rows.
    pub seconds_assemble: f64,
    #[serde(default)]
    /// Seconds relaxing.
    pub seconds_relax: f64,
    /// Bytes the level's work read from and wrote to storage (`memory::IoCounters`: memory
    /// map faults included).
    #[serde(default)]
    pub bytes_read: u64,
    /// See `bytes_read`.
    #[serde(default)]
    pub bytes_written: u64,
    /// The level's phases (sample rings, correction, assembly or operator, relaxation,
    /// residual) with their time and I/O.
    #[serde(default)]
    pub phases: Vec<PhaseReport>,
}

/// A phase of a solve outside its levels (hierarchy, splatting, constraints, iso-value...):
/// its wall time and the bytes it read from and wrote to storage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseReport {
    /// The phase.
    pub name: String,
    /// Wall seconds.
    pub seconds: f64,
    /// Bytes read from storage (`memory::IoCounters`).
    pub bytes_read: u64,
    /// Bytes written to storage.
    pub bytes_written: u64,
}

/// χ over the octree: coefficients of every level and the iso-value.
#[derive(Debug)]
pub struct Solution {
    pub(crate) tree: Hierarchy,
    pub(crate) elements: Elements,
    pub(crate) coefficients: Vec<MappedVec<f64>>,
    pub(crate) iso: f64,
    pub(crate) reports: Vec<LevelReport>,
    /// The solve's set-up phases and the iso-value (empty when loaded).
    pub(crate) phases: Vec<PhaseReport>,
}

impl Solution {
    /// Prepares the solution's file-backed arrays for evaluation at points in no particular
    /// order, as an extraction does (`MADV_RANDOM`): under a budget that keeps only part of
    /// them in memory, a lookup then reads its page instead of a readahead window around it
    /// (the 1M torus at depth 10 under a 325 MiB cap: 69 GB read back without, 3 GB with).
    /// The solve itself sweeps its arrays in order and keeps the default.
    pub fn advise_random_access(&self) {
        self.tree.advise_random();
        for c in &self.coefficients {
            c.advise_random();
        }
    }

    /// χ at `p` (unit-cube coordinates); the same walk as [`Solution::value_gradient`]
    /// without the gradients.
    pub fn value(&self, p: [f64; 3]) -> f64 {
        // Every point is inside the root.
        self.value_in_node(0, 0, p)
    }

    /// χ at a point `p` inside node `node` of level `depth` (its index in the store's
    /// level array): the same sum as [`Solution::value_gradient`]'s value, bit for bit, with
    /// the neighbour rings of the node and its ancestors read from the hierarchy instead of
    /// rebuilt.
    /// Extraction evaluates every leaf centre this way.
    ///
    /// # Panics
    /// When `depth` is deeper than the tree or `node` is not a node of it.
    pub fn value_in_node(&self, depth: u8, node: u32, p: [f64; 3]) -> f64 {
        let chain = self.tree.ancestor_chain(depth, node);
        let mut value = 0.0;
        let mut ring: Ring27 = [NONE; 27];
        for d in 0..=self.tree.depth() {
            let size = (1u64 << d) as f64;
            let cell = p.map(|c| (c * size).floor().clamp(0.0, size - 1.0) as i64);
            if d <= depth {
                ring = self.tree.ring(d, chain[usize::from(d)]);
            } else {
                let parent_ring = ring;
                self.tree
                    .ring_from_parent(d, cell, &parent_ring, 1, &mut ring);
                if ring.iter().all(|&q| q == NONE) {
                    break;
                }
            }
            self.add_level_values(d, cell, &ring, p, &mut value);
        }
        value
    }

    /// Adds level `d`'s contribution at `p` (in cell `cell`, neighbours `ring`) to `value`,
    /// term by term in ring order (so every caller sums in the same order, to the same bits).
    fn add_level_values(&self, d: u8, cell: [i64; 3], ring: &Ring27, p: [f64; 3], value: &mut f64) {
        let x = &self.coefficients[usize::from(d)];
        let values = self.elements.ring_values_only(d, cell.map(|c| c as u32), p);
        for (&q, b) in ring.iter().zip(values) {
            if q != NONE {
                *value += x[q as usize] * b;
            }
        }
    }

    /// ∇χ at `p`.
    pub fn gradient(&self, p: [f64; 3]) -> [f64; 3] {
        self.value_gradient(p).1
    }

    /// χ and ∇χ at `p`.
    pub fn value_gradient(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        let mut value = 0.0;
        let mut gradient = [0.0; 3];
        let mut ring: Ring27 = [NONE; 27];
        ring[ring_slot([0, 0, 0], 1)] = 0;
        for d in 0..=self.tree.depth() {
            if d > 0 {
                let size = (1u64 << d) as f64;
                let cell = p.map(|c| (c * size).floor().clamp(0.0, size - 1.0) as i64);
                let parent_ring = ring;
                self.tree
                    .ring_from_parent(d, cell, &parent_ring, 1, &mut ring);
                if ring.iter().all(|&q| q == NONE) {
                    break;
                }
            }
            self.accumulate(d, &ring, p, &mut value, &mut gradient);
        }
        (value, gradient)
    }

    fn accumulate(
        &self,
        depth: u8,
        ring: &Ring27,
        p: [f64; 3],
        value: &mut f64,
        gradient: &mut [f64; 3],
    ) {
        let x = &self.coefficients[usize::from(depth)];
        let size = (1u64 << depth) as f64;
        let cell = p.map(|c| (c * size).floor().clamp(0.0, size - 1.0) as u32);
        let (values, gradients) = self.elements.ring_values(depth, cell, p);
        for (slot, &q) in ring.iter().enumerate() {
            if q != NONE {
                let xq = x[q as usize];
                *value += xq * values[slot];
                for a in 0..3 {
                    gradient[a] += xq * gradients[slot][a];
                }
            }
        }
    }

    /// χ at a point `p` known to lie in finest node `leaf` (faster: uses the stored rings).
    pub(crate) fn value_in_leaf(&self, leaf: u32, p: [f64; 3]) -> f64 {
        let depth = self.tree.depth();
        // Ancestors first, so the levels are summed coarse to fine as in `value_gradient`.
        let mut path = [0u32; crate::octree::MAX_DEPTH as usize + 1];
        let mut node = leaf;
        for d in (0..=depth).rev() {
            path[usize::from(d)] = node;
            node = self.tree.level(d).parent[node as usize];
        }
        let mut value = 0.0;
        for d in 0..=depth {
            let node = path[usize::from(d)];
            let level = self.tree.level(d);
            let x = &self.coefficients[usize::from(d)];
            let values = self
                .elements
                .ring_values_only(d, level.coords[node as usize], p);
            for (&q, b) in self.tree.ring(d, node).iter().zip(values) {
                if q != NONE {
                    value += x[q as usize] * b;
                }
            }
        }
        value
    }

    /// The iso-value: the weighted average of χ at the samples.
    pub fn iso_value(&self) -> f64 {
        self.iso
    }

    /// Finest depth.
    pub fn depth(&self) -> u8 {
        self.tree.depth()
    }

    /// The coefficients of level `depth` (one per node, in the store's order).
    pub fn coefficients(&self, depth: u8) -> &[f64] {
        self.coefficients
            .get(usize::from(depth))
            .map_or(&[], |c| &c[..])
    }

    /// The solve's phases outside the levels (hierarchy, splatting, constraints, iso-value),
    /// in order, with their wall time and I/O; empty for a solution loaded from a job.
    pub fn phases(&self) -> &[PhaseReport] {
        &self.phases
    }

    /// Per-level reports, coarse to fine.
    pub fn reports(&self) -> &[LevelReport] {
        &self.reports
    }
}
