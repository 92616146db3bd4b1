//! The interface between a solver and the extractor: a scalar field over the unit cube
//! ([`ImplicitField`]) and the per-thread evaluator extraction asks at a chunk's leaves
//! ([`FieldEvaluator`]).
//!
//! It sits below both stages: `crate::poisson` implements it for its `Solution`, analytic
//! test fields implement it too, and `crate::dmc` contours any implementation, so neither
//! stage imports the other. It evaluates nothing itself.

use glam::DVec3;

use crate::octree::leaf::{Leaf, LeafNode};

/// A scalar field over the unit cube, evaluated from many threads.
pub trait ImplicitField: Sync {
    /// The value at `p` (unit-cube coordinates).
    fn value(&self, p: DVec3) -> f64;
    /// The gradient at `p` (unit-cube coordinates).
    fn gradient(&self, p: DVec3) -> DVec3;
    /// The value at `p`, known to lie inside node `node` (store index) of level `depth`; a
    /// field over the same octree may use that to go faster, and must return exactly
    /// `value(p)`.
    fn value_in_node(&self, depth: u8, node: u32, p: DVec3) -> f64 {
        let _ = (depth, node);
        self.value(p)
    }
    /// The value at `centre`, the centre of the cell `coords` of depth `cell_depth`, which
    /// lies inside node `node` of level `depth ≤ cell_depth`: what extraction asks at every
    /// leaf. Must return exactly `value(centre)`.
    fn value_at_cell_centre(
        &self,
        cell_depth: u8,
        coords: [u32; 3],
        depth: u8,
        node: u32,
        centre: DVec3,
    ) -> f64 {
        let _ = (cell_depth, coords);
        self.value_in_node(depth, node, centre)
    }
    /// An evaluator of the field for one thread (see [`FieldEvaluator`]); by default the
    /// methods above, one value at a time.
    fn evaluator(&self) -> Box<dyn FieldEvaluator + '_> {
        Box::new(PlainEvaluator(self))
    }
}

/// What extraction asks a field, through an object one thread owns, so that a field may
/// keep state between questions (caches of its coarse levels). Every answer must depend on
/// the question alone (not on earlier questions), so every chunk sees the same value for a
/// shared leaf or edge; it may differ from `ImplicitField::value` by rounding.
pub trait FieldEvaluator {
    /// The values at the centres of `leaves`, each inside its node in `nodes` (the same
    /// length), appended to `out`: a chunk's leaves at once.
    fn values_at_leaf_centres(&mut self, leaves: &[Leaf], nodes: &[LeafNode], out: &mut Vec<f64>);
    /// The value at `p`, inside node `node` (store index) of level `depth`.
    fn value_in_node(&mut self, depth: u8, node: u32, p: DVec3) -> f64;
    /// The value at `p`.
    fn value(&mut self, p: DVec3) -> f64;
}

/// The default evaluator: `ImplicitField`'s own methods.
struct PlainEvaluator<'f, F: ImplicitField + ?Sized>(&'f F);

impl<F: ImplicitField + ?Sized> FieldEvaluator for PlainEvaluator<'_, F> {
    fn values_at_leaf_centres(&mut self, leaves: &[Leaf], nodes: &[LeafNode], out: &mut Vec<f64>) {
        out.extend(leaves.iter().zip(nodes).map(|(leaf, node)| {
            self.0.value_at_cell_centre(
                leaf.depth,
                leaf.key.coords(),
                node.depth,
                node.index,
                leaf.centre(),
            )
        }));
    }
    fn value_in_node(&mut self, depth: u8, node: u32, p: DVec3) -> f64 {
        self.0.value_in_node(depth, node, p)
    }
    fn value(&mut self, p: DVec3) -> f64 {
        self.0.value(p)
    }
}
