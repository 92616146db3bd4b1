//! The leaves of the adaptive octree as the later stages name them: a node (present in the
//! store, or the virtual missing child of a partly refined node) by depth and key, and the
//! store node a leaf's points are evaluated through.
//!
//! Plain values shared by the field interface (`crate::field`), the solver that answers it and
//! the extractor that asks it (`crate::dmc::dual_grid` finds the leaves); no store access.

use glam::DVec3;

use crate::octree::key::NodeKey;

/// A leaf of the octree: a node (present or virtual) identified by its depth and key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Leaf {
    /// Depth of the node (0 = root).
    pub depth: u8,
    /// Morton key of the node at `depth`.
    pub key: NodeKey,
}

impl Leaf {
    /// The leaf's centre in unit-cube coordinates.
    pub fn centre(self) -> DVec3 {
        let [x, y, z] = self.key.coords();
        let size = 0.5f64.powi(i32::from(self.depth));
        DVec3::new(
            (f64::from(x) + 0.5) * size,
            (f64::from(y) + 0.5) * size,
            (f64::from(z) + 0.5) * size,
        )
    }

    /// Edge length in cells of depth `finest`.
    pub fn span(self, finest: u8) -> u32 {
        1 << (finest - self.depth)
    }

    /// The minimal corner on the lattice of depth `finest`.
    pub fn min_corner(self, finest: u8) -> [u32; 3] {
        self.key.coords().map(|c| c << (finest - self.depth))
    }
}

/// The store node a leaf's points are evaluated through: the leaf itself when it is a node of
/// the store, else (a virtual leaf) its parent.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LeafNode {
    /// Depth of the node.
    pub depth: u8,
    /// Its index in the store's level array.
    pub index: u32,
}
