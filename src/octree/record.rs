//! The stored form of a point and the rules every store builder shares: how an input point
//! becomes a [`PointRecord`] (rounding, clamping, its key), what a point weighs, how a node
//! sums its points and children, where a point-less node points, the frame that maps the unit
//! cube back to the input, and the header a store of given counts gets.
//!
//! Both the reference builder (`build`) and the streaming writer (`writer`, used by
//! `crate::ingest`) import these from here, so that they agree byte for byte and neither
//! imports the other. It holds no files and no algorithm beyond one record.

use bytemuck::{Pod, Zeroable};
use glam::DVec3;

use crate::core::Aabb;
use crate::error::{Error, Result};
use crate::octree::key::{NodeKey, MAX_DEPTH};
use crate::octree::store::{NodeRecord, StoreHeader, STORE_MAGIC, STORE_VERSION};

/// The deepest store `write_store` and the ingest build. Node keys hold 3 bits per depth in
/// a `u64` (`key::MAX_DEPTH`, 21), but the ingest closure packs a parent's key with its
/// 8-bit child mask in one `u64` item (`ingest::closure`), which leaves room for the
/// parents of depth 18, so the finest depth is 19; depths 20 and 21 would need 128-bit
/// items (twice the closure's memory). Positions are `f32` in the unit cube: at depth 19 a
/// finest cell is still 32 of their steps wide.
pub const MAX_BUILD_DEPTH: u8 = 19;

/// How unit-cube coordinates map back to the input: what a store header records besides
/// the counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Input coordinates of the unit cube's origin.
    pub origin: [f64; 3],
    /// Edge length of the unit cube in input units.
    pub scale: f64,
    /// Bounding box of the (valid) input points, in input coordinates.
    pub input_bounds: Aabb,
}

impl Frame {
    /// The identity frame (the unit cube is the input space), with empty bounds.
    pub fn identity() -> Frame {
        Frame {
            origin: [0.0; 3],
            scale: 1.0,
            input_bounds: Aabb::EMPTY,
        }
    }

    /// Maps an input point into the unit cube (as `StoreHeader::to_unit`).
    pub fn to_unit(&self, input: DVec3) -> DVec3 {
        (input - DVec3::from(self.origin)) / self.scale
    }
}

/// One point as the builders carry it between passes: its depth-`D` key and the columns'
/// values. 40 bytes, `Pod`, so runs of them are written and read as raw bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct PointRecord {
    /// Depth-`D` Morton key of `position`.
    pub key: u64,
    /// Unit-cube position as stored.
    pub position: [f32; 3],
    /// Normal as stored: unit, or `n̂ · w` for a point of weight `w` in a weighted store.
    pub normal: [f32; 3],
    /// Index of the input file.
    pub source: u16,
    /// RGB colour (`NO_COLOR` for a point whose input has none).
    pub color: [u8; 3],
    /// Always zero (keeps the record `Pod` without implicit padding).
    pub pad: [u8; 3],
}

/// The colour stored for a point whose input has no colours, in a store where some input
/// has them: a neutral mid grey.
pub const NO_COLOR: [u8; 3] = [128, 128, 128];

/// The largest `f32` below 1: stored coordinates are clamped to `[0, ONE_BELOW]`.
const ONE_BELOW: f32 = 1.0 - f32::EPSILON / 2.0;

impl PointRecord {
    /// The stored form of a unit-cube point: position rounded to `f32` and clamped into
    /// `[0, 1)`, normal normalised in `f64` then rounded, key computed from the stored
    /// (rounded) position so that every stored point lies in the cell its key names.
    ///
    /// The caller guarantees a finite position and a finite, non-zero normal.
    pub fn new(unit: DVec3, normal: DVec3, source: u16, depth: u8) -> PointRecord {
        PointRecord::weighted(unit, normal, 1.0, source, depth)
    }

    /// [`PointRecord::new`] for a point of weight `weight`: the normal is normalised in
    /// `f64`, multiplied by `weight`, then rounded (weight 1 gives `new`'s bytes).
    ///
    /// The caller guarantees in addition a weight accepted by [`check_weight`].
    pub fn weighted(
        unit: DVec3,
        normal: DVec3,
        weight: f64,
        source: u16,
        depth: u8,
    ) -> PointRecord {
        let position = [
            (unit.x as f32).clamp(0.0, ONE_BELOW),
            (unit.y as f32).clamp(0.0, ONE_BELOW),
            (unit.z as f32).clamp(0.0, ONE_BELOW),
        ];
        let n = normal / normal.length() * weight;
        let key = NodeKey::of_point(
            [
                f64::from(position[0]),
                f64::from(position[1]),
                f64::from(position[2]),
            ],
            depth,
        );
        PointRecord {
            key: key.0,
            position,
            normal: [n.x as f32, n.y as f32, n.z as f32],
            source,
            color: NO_COLOR,
            pad: [0; 3],
        }
    }

    /// The same record with colour `rgb`.
    pub fn with_color(self, rgb: [u8; 3]) -> PointRecord {
        PointRecord { color: rgb, ..self }
    }
}

/// True when a point can be stored: finite position, finite normal of non-zero length.
pub fn is_valid_point(position: DVec3, normal: DVec3) -> bool {
    position.is_finite() && normal.is_finite() && normal.length_squared() > 0.0
}

/// Weights below this count as zero: such points are dropped (a weighted normal that short
/// would lose its direction, or vanish, when rounded to `f32`).
pub const MIN_WEIGHT: f64 = 1e-12;
/// Weights above this are refused (their weighted normals would overflow `f32`).
pub const MAX_WEIGHT: f64 = 1e30;

/// What a point's weight means for the store: `Ok(true)` to keep it, `Ok(false)` to drop it
/// as weightless (0 ≤ `weight` < [`MIN_WEIGHT`]), `Err` with the reason for a weight no
/// input may carry (negative, NaN, infinite or above [`MAX_WEIGHT`]).
///
/// # Errors
/// The reason, in words, for the caller to put in an error naming the file and element.
pub fn check_weight(weight: f64) -> std::result::Result<bool, String> {
    if weight.is_nan() || weight < 0.0 {
        return Err(format!("weight {weight} is not a number ≥ 0"));
    }
    if weight > MAX_WEIGHT {
        return Err(format!("weight {weight} is larger than {MAX_WEIGHT:e}"));
    }
    Ok(weight >= MIN_WEIGHT)
}

/// The weight of a stored point: 1 in an unweighted store, else the `f64` length of its
/// stored normal. Both builders and the validator sum exactly this into `weight_sum`.
pub fn point_weight(r: &PointRecord, weighted: bool) -> f64 {
    if weighted {
        let [x, y, z] = r.normal.map(f64::from);
        (x * x + y * y + z * z).sqrt()
    } else {
        1.0
    }
}

/// Refuses depths the builders do not support.
///
/// # Errors
/// `Error::InvalidArgument` for a depth above [`MAX_BUILD_DEPTH`].
pub fn check_depth(depth: u8) -> Result<()> {
    if depth > MAX_BUILD_DEPTH || depth > MAX_DEPTH {
        return Err(Error::InvalidArgument(format!(
            "depth {depth} is deeper than the supported maximum {MAX_BUILD_DEPTH}"
        )));
    }
    Ok(())
}

/// Adds one point to a node's count and sums (its weight as [`point_weight`] says).
pub fn add_point(node: &mut NodeRecord, r: &PointRecord, weighted: bool) {
    node.point_count += 1;
    for a in 0..3 {
        node.normal_sum[a] += f64::from(r.normal[a]);
        node.position_sum[a] += f64::from(r.position[a]);
    }
    node.weight_sum += point_weight(r, weighted);
}

/// Adds a child's count and sums to its parent.
pub fn add_child(parent: &mut NodeRecord, child: &NodeRecord) {
    parent.point_count += child.point_count;
    for a in 0..3 {
        parent.normal_sum[a] += child.normal_sum[a];
        parent.position_sum[a] += child.position_sum[a];
    }
    parent.weight_sum += child.weight_sum;
}

/// A node holding no point, placed at `point_start`.
pub fn empty_node(key: NodeKey, point_start: u64) -> NodeRecord {
    NodeRecord {
        key,
        point_start,
        ..NodeRecord::default()
    }
}

/// The header a store of these counts and this frame gets (`weighted`: its normals carry
/// the points' weights).
pub fn header_for(
    depth: u8,
    point_count: u64,
    level_counts: Vec<u64>,
    occupied_counts: Vec<u64>,
    frame: &Frame,
    weighted: bool,
) -> StoreHeader {
    StoreHeader {
        magic: STORE_MAGIC,
        version: STORE_VERSION,
        depth,
        point_count,
        level_counts,
        occupied_counts,
        origin: frame.origin,
        scale: frame.scale,
        input_bounds: frame.input_bounds,
        weighted_normals: weighted,
    }
}
