//! Morton (Z-order) keys for octree nodes: the integer cell coordinates `(x, y, z)` of a node at
//! depth `d` (each in `0..2^d`), bits interleaved with x in the lowest position.
//!
//! A key only means something together with its depth: the root is `NodeKey(0)` at depth 0,
//! its children are `0..8` at depth 1, and the ancestor of a depth-`D` key at depth `d` is
//! `key >> 3·(D − d)`. Sorting keys of one depth sorts nodes in Z-order, which makes every
//! subtree a contiguous run: the property the whole on-disk store is built on.

use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

/// The deepest level a key can address: 21 bits per axis fill 63 bits.
pub const MAX_DEPTH: u8 = 21;

/// A Morton key of a node at some depth (the depth is kept alongside, not inside).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Hash,
    Pod,
    Zeroable,
    Serialize,
    Deserialize,
)]
#[repr(transparent)]
pub struct NodeKey(pub u64);

impl NodeKey {
    /// The key of cell `(x, y, z)`; each coordinate must be below `2^21`.
    pub fn from_coords(x: u32, y: u32, z: u32) -> NodeKey {
        NodeKey(spread(x) | (spread(y) << 1) | (spread(z) << 2))
    }

    /// The cell coordinates `(x, y, z)` of this key.
    pub fn coords(self) -> [u32; 3] {
        [compact(self.0), compact(self.0 >> 1), compact(self.0 >> 2)]
    }

    /// The parent's key (one level up).
    pub fn parent(self) -> NodeKey {
        NodeKey(self.0 >> 3)
    }

    /// The ancestor `levels` levels up.
    pub fn ancestor(self, levels: u8) -> NodeKey {
        NodeKey(self.0 >> (3 * u32::from(levels)))
    }

    /// Child `octant` (0..8, bit 0 = +x, bit 1 = +y, bit 2 = +z).
    pub fn child(self, octant: u8) -> NodeKey {
        debug_assert!(octant < 8);
        NodeKey((self.0 << 3) | u64::from(octant))
    }

    /// Which child of its parent this node is (0..8).
    pub fn octant(self) -> u8 {
        (self.0 & 7) as u8
    }

    /// The neighbour at offset `(dx, dy, dz)` at the same `depth`, or `None` when it falls
    /// outside the root cube.
    pub fn offset(self, depth: u8, dx: i32, dy: i32, dz: i32) -> Option<NodeKey> {
        let size = 1i64 << depth;
        let [x, y, z] = self.coords();
        let moved = [
            i64::from(x) + i64::from(dx),
            i64::from(y) + i64::from(dy),
            i64::from(z) + i64::from(dz),
        ];
        if moved.iter().any(|&c| c < 0 || c >= size) {
            return None;
        }
        Some(NodeKey::from_coords(
            moved[0] as u32,
            moved[1] as u32,
            moved[2] as u32,
        ))
    }

    /// The key at `depth` of the cell holding point `p` of the unit cube (coordinates are
    /// clamped into `[0, 1)`).
    pub fn of_point(p: [f64; 3], depth: u8) -> NodeKey {
        let size = (1u64 << depth) as f64;
        // `floor` then clamp into `[0, size − 1]`, without `floor` (a libm call on the
        // baseline x86-64 target, 40% of ingest's keying): on `[0, size − 1)` truncation is
        // the floor, and below 0 or NaN both give 0, at or above `size − 1` both `size − 1`.
        let cell = |c: f64| -> u32 {
            let scaled = c * size;
            if scaled >= size - 1.0 {
                (size - 1.0) as u32
            } else if scaled >= 0.0 {
                scaled as u32
            } else {
                0
            }
        };
        NodeKey::from_coords(cell(p[0]), cell(p[1]), cell(p[2]))
    }
}

/// Spreads the low 21 bits of `v` so that bit i moves to bit 3i.
fn spread(v: u32) -> u64 {
    let mut x = u64::from(v) & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Inverse of `spread`: gathers bits 0, 3, 6, ... into the low 21 bits.
fn compact(v: u64) -> u32 {
    let mut x = v & 0x1249_2492_4924_9249;
    x = (x | (x >> 2)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x >> 4)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x >> 8)) & 0x001f_0000_ff00_00ff;
    x = (x | (x >> 16)) & 0x001f_0000_0000_ffff;
    x = (x | (x >> 32)) & 0x1f_ffff;
    x as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive(x: u32, y: u32, z: u32) -> u64 {
        let mut key = 0u64;
        for bit in 0..21 {
            key |= u64::from((x >> bit) & 1) << (3 * bit);
            key |= u64::from((y >> bit) & 1) << (3 * bit + 1);
            key |= u64::from((z >> bit) & 1) << (3 * bit + 2);
        }
        key
    }

    proptest! {
        #[test]
        fn keys_interleave_bits_and_invert(x in 0u32..1 << 21, y in 0u32..1 << 21, z in 0u32..1 << 21) {
            let key = NodeKey::from_coords(x, y, z);
            prop_assert_eq!(key.0, naive(x, y, z));
            prop_assert_eq!(key.coords(), [x, y, z]);
        }

        /// The cell of a point is the clamped floor of its scaled coordinates, for any
        /// `f64` (negative, past 1, NaN, infinite).
        #[test]
        fn points_map_to_the_clamped_floor(
            c in prop_oneof![-0.5f64..1.5, any::<f64>()],
            depth in 0u8..=21,
        ) {
            let size = (1u64 << depth) as f64;
            let want = (c * size).floor().clamp(0.0, size - 1.0) as u32;
            prop_assert_eq!(NodeKey::of_point([c, 0.0, 0.0], depth).coords()[0], want);
        }

        #[test]
        fn parent_halves_coordinates(x in 0u32..1 << 21, y in 0u32..1 << 21, z in 0u32..1 << 21) {
            let key = NodeKey::from_coords(x, y, z);
            prop_assert_eq!(key.parent().coords(), [x / 2, y / 2, z / 2]);
            prop_assert_eq!(key.parent().child(key.octant()), key);
        }
    }

    #[test]
    fn offsets_stay_inside_the_root_cube() {
        let corner = NodeKey::from_coords(0, 0, 3);
        assert_eq!(corner.offset(2, -1, 0, 0), None);
        assert_eq!(corner.offset(2, 0, 0, 1), None);
        assert_eq!(
            corner.offset(2, 1, 2, -3),
            Some(NodeKey::from_coords(1, 2, 0))
        );
    }

    #[test]
    fn points_map_to_their_cells() {
        assert_eq!(NodeKey::of_point([0.0, 0.0, 0.0], 3).coords(), [0, 0, 0]);
        assert_eq!(NodeKey::of_point([0.99, 0.5, 0.126], 3).coords(), [7, 4, 1]);
        assert_eq!(NodeKey::of_point([1.0, -0.1, 0.5], 3).coords(), [7, 0, 4]);
    }
}
