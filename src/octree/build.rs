//! The reference store builder and the store validator: `write_store` turns points held in
//! memory into a complete `JOB/octree/` folder in the simplest way that can be checked by eye,
//! and `validate` checks every invariant `store.rs` promises on any opened store.
//!
//! The streaming ingest (`crate::ingest`) must write byte-identical files to `write_store` on
//! the same points; that equality is the ingest's main correctness oracle. This module also
//! owns the few rules both builders share so that the bytes can agree: how a point becomes a
//! stored record (`PointRecord::new`), in which order sums are formed (a level-`D` node sums
//! its points in sorted order, a coarser node sums its children in key order) and where a
//! point-less node's `point_start` points (the first point whose key at that depth is
//! greater, i.e. where its points would be), and what a point weighs (`point_weight`: 1 in
//! an unweighted store, the length of its stored normal in a weighted one).
//!
//! It does not stream, bound memory, or know the job directory: that is `crate::ingest`.

use std::collections::BTreeSet;
use std::path::Path;

use glam::DVec3;

use crate::error::{Error, Result};
use crate::octree::key::NodeKey;
use crate::octree::store::{closure_radius, NodeRecord, OctreeStore, STORE_MAGIC, STORE_VERSION};
use crate::octree::writer::StoreWriter;

// The record rules live in `record` (below both builders); they are re-exported here, where
// callers have always found them.
pub use crate::octree::record::{
    add_child, add_point, check_depth, check_weight, empty_node, header_for, is_valid_point,
    point_weight, Frame, PointRecord, MAX_BUILD_DEPTH, MAX_WEIGHT, MIN_WEIGHT, NO_COLOR,
};

/// Builds the store of `points` (unit-cube positions, normals, input index) at `depth` in
/// memory and writes it into `dir` (created if missing), header last.
///
/// # Errors
/// `Error::InvalidArgument` for a depth above [`MAX_BUILD_DEPTH`] or an invalid point (see
/// [`is_valid_point`]); `Error::Io` when a file cannot be written.
pub fn write_store(
    dir: &Path,
    points: &[(DVec3, DVec3, u16)],
    depth: u8,
    frame: &Frame,
) -> Result<()> {
    write_store_with_colors(dir, points, None, depth, frame)
}

/// [`write_store`] with a colour per point (same order as `points`), stored in the
/// optional `points.rgb` column; `None` writes no colour column.
///
/// # Errors
/// As [`write_store`], and `Error::InvalidArgument` when `colors` does not have one entry
/// per point.
pub fn write_store_with_colors(
    dir: &Path,
    points: &[(DVec3, DVec3, u16)],
    colors: Option<&[[u8; 3]]>,
    depth: u8,
    frame: &Frame,
) -> Result<()> {
    write_store_with(dir, points, colors, None, depth, frame)
}

/// [`write_store_with_colors`] with a weight per point as well: `Some` makes a weighted
/// store (normals `n̂ · w`, see `store.rs`) even when every weight is 1; `None` an
/// unweighted one. The weights must be what ingest keeps: [`check_weight`] says keep.
///
/// # Errors
/// As [`write_store_with_colors`], and `Error::InvalidArgument` when `weights` does not
/// have one entry per point or holds a weight `check_weight` does not keep.
pub fn write_store_with(
    dir: &Path,
    points: &[(DVec3, DVec3, u16)],
    colors: Option<&[[u8; 3]]>,
    weights: Option<&[f64]>,
    depth: u8,
    frame: &Frame,
) -> Result<()> {
    check_depth(depth)?;
    if let Some(c) = colors.filter(|c| c.len() != points.len()) {
        return Err(Error::InvalidArgument(format!(
            "{} colours for {} points",
            c.len(),
            points.len()
        )));
    }
    if let Some(w) = weights.filter(|w| w.len() != points.len()) {
        return Err(Error::InvalidArgument(format!(
            "{} weights for {} points",
            w.len(),
            points.len()
        )));
    }
    let mut records = Vec::with_capacity(points.len());
    for (index, &(position, normal, source)) in points.iter().enumerate() {
        if !is_valid_point(position, normal) {
            return Err(Error::InvalidArgument(format!(
                "point {index}: position {position} or normal {normal} is not finite or the normal is zero"
            )));
        }
        let weight = weights.map_or(1.0, |w| w[index]);
        if check_weight(weight) != Ok(true) {
            return Err(Error::InvalidArgument(format!(
                "point {index}: weight {weight} is not one a store keeps"
            )));
        }
        let record = PointRecord::weighted(position, normal, weight, source, depth);
        records.push(match colors {
            Some(c) => record.with_color(c[index]),
            None => record,
        });
    }
    // Stable: ties keep input order.
    records.sort_by_key(|r| r.key);
    let weighted = weights.is_some();
    let levels = reference_levels(&records, depth, weighted);
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut writer = StoreWriter::create_with_colors(dir, depth, colors.is_some())?;
    writer.set_weighted_normals(weighted);
    writer.push_points(&records)?;
    for (d, level) in levels.iter().enumerate() {
        writer.push_nodes(d as u8, level)?;
    }
    writer.finish(frame)?;
    Ok(())
}

/// All levels of sorted `records`, the plain way: group, sum, close over neighbours with a set.
fn reference_levels(records: &[PointRecord], depth: u8, weighted: bool) -> Vec<Vec<NodeRecord>> {
    let mut samples: Vec<Vec<NodeRecord>> = vec![Vec::new(); usize::from(depth) + 1];
    samples[usize::from(depth)] = finest_samples(records, weighted);
    for d in (0..depth).rev() {
        samples[usize::from(d)] = parent_samples(&samples[usize::from(d) + 1]);
    }
    samples
        .iter()
        .enumerate()
        .map(|(d, s)| close_level(s, d as u8, depth, records.len() as u64))
        .collect()
}

/// Level-`D` nodes holding points: one per distinct key, sums in point order.
fn finest_samples(records: &[PointRecord], weighted: bool) -> Vec<NodeRecord> {
    let mut nodes: Vec<NodeRecord> = Vec::new();
    for (i, r) in records.iter().enumerate() {
        if nodes.last().map(|n| n.key.0) != Some(r.key) {
            nodes.push(NodeRecord {
                key: NodeKey(r.key),
                point_start: i as u64,
                ..NodeRecord::default()
            });
        }
        let node = nodes.last_mut().expect("a node was just pushed");
        add_point(node, r, weighted);
    }
    nodes
}

/// The nodes one level up from `children` (sorted, all holding points).
fn parent_samples(children: &[NodeRecord]) -> Vec<NodeRecord> {
    let mut nodes: Vec<NodeRecord> = Vec::new();
    for c in children {
        let key = c.key.parent();
        if nodes.last().map(|n| n.key) != Some(key) {
            nodes.push(NodeRecord {
                key,
                point_start: c.point_start,
                ..NodeRecord::default()
            });
        }
        add_child(nodes.last_mut().expect("a node was just pushed"), c);
    }
    nodes
}

/// The level made of `samples`, their neighbourhoods (`store::closure_radius` below
/// `finest`) and the siblings of all of these (level 0: always the root).
fn close_level(
    samples: &[NodeRecord],
    depth: u8,
    finest: u8,
    total_points: u64,
) -> Vec<NodeRecord> {
    let radius = closure_radius(depth, finest);
    let mut keys: BTreeSet<NodeKey> = BTreeSet::new();
    if depth == 0 {
        keys.insert(NodeKey(0));
    }
    for s in samples {
        for k in neighbours(s.key, depth, radius) {
            keys.extend(siblings(k, depth));
        }
    }
    let mut out = Vec::with_capacity(keys.len());
    let mut next = 0;
    for key in keys {
        while next < samples.len() && samples[next].key < key {
            next += 1;
        }
        match samples.get(next) {
            Some(s) if s.key == key => out.push(*s),
            Some(s) => out.push(empty_node(key, s.point_start)),
            None => out.push(empty_node(key, total_points)),
        }
    }
    out
}

/// Checks every invariant of the store layout (see `store.rs`): header, sorted columns,
/// keys matching positions, unit normals, level 0 the root alone, sorted levels whose point
/// ranges partition the points, counts and sums adding up, parents and siblings present, the
/// neighbourhood (`store::closure_radius`) of every node with points present, and no node
/// that is neither such a neighbour nor a sibling of one.
///
/// # Errors
/// `Error::Format` naming the store folder and the first broken invariant.
pub fn validate(store: &OctreeStore) -> Result<()> {
    let fail = |message: String| Err(Error::format(store.dir(), message));
    let header = store.header();
    if header.magic != STORE_MAGIC || header.version != STORE_VERSION {
        return fail("bad magic or version".into());
    }
    let depth = store.depth();
    if usize::from(depth) + 1 != header.level_counts.len() {
        return fail(format!(
            "{} level counts for depth {depth}",
            header.level_counts.len()
        ));
    }
    validate_points(store).or_else(fail)?;
    for d in 0..=depth {
        validate_level(store, d).or_else(fail)?;
    }
    Ok(())
}

fn validate_points(store: &OctreeStore) -> std::result::Result<(), String> {
    let depth = store.depth();
    let keys = store.keys();
    let n = store.point_count() as usize;
    if keys.len() != n
        || store.positions().len() != n
        || store.normals().len() != n
        || store.sources().len() != n
        || store.colors().is_some_and(|c| c.len() != n)
    {
        return Err("column lengths differ from the point count".into());
    }
    for (i, (&key, (p, nrm))) in keys
        .iter()
        .zip(store.positions().iter().zip(store.normals()))
        .enumerate()
    {
        if i > 0 && keys[i - 1] > key {
            return Err(format!("point {i}: keys not ascending"));
        }
        if p.iter().any(|&c| !(0.0..1.0).contains(&c)) {
            return Err(format!("point {i}: position {p:?} outside the unit cube"));
        }
        let expected = NodeKey::of_point(p.map(f64::from), depth);
        if expected != key {
            return Err(format!(
                "point {i}: key {} but its position is in cell {}",
                key.0, expected.0
            ));
        }
        let len = nrm
            .iter()
            .map(|&c| f64::from(c).powi(2))
            .sum::<f64>()
            .sqrt();
        if store.weighted_normals() {
            if !len.is_finite() || len <= 0.0 {
                return Err(format!(
                    "point {i}: weighted normal {nrm:?} is zero or not finite"
                ));
            }
        } else if (len - 1.0).abs() > 1e-4 {
            return Err(format!("point {i}: normal {nrm:?} is not unit length"));
        }
    }
    Ok(())
}

fn validate_level(store: &OctreeStore, d: u8) -> std::result::Result<(), String> {
    let level = store.level(d);
    let radius = closure_radius(d, store.depth());
    let keys = store.keys();
    let n = store.point_count();
    let cells = 1u128 << (3 * u32::from(d));
    if d == 0 && (level.len() != 1 || level.keys().at(0) != NodeKey(0)) {
        return Err("level 0 is not the root alone".into());
    }
    if let Some(i) = level.occupied().iter().position(|r| r.point_count == 0) {
        return Err(format!("level {d} record {i}: a record without points"));
    }
    let mut covered = 0u64;
    for (i, node) in level.iter().enumerate() {
        let node = &node;
        let here = format!("level {d} node {i} (key {})", node.key.0);
        if node.key != level.keys().at(i) {
            return Err(format!("{here}: its record holds key {}", node.key.0));
        }
        if i > 0 && level.keys().at(i - 1) >= node.key {
            return Err(format!("{here}: keys not strictly ascending"));
        }
        if u128::from(node.key.0) >= cells {
            return Err(format!("{here}: key outside the cube"));
        }
        if node.point_count > 0 {
            if node.point_start != covered {
                return Err(format!(
                    "{here}: points start at {} but the previous nodes end at {covered}",
                    node.point_start
                ));
            }
            let end = node.point_start + node.point_count;
            if end > n {
                return Err(format!("{here}: point range past the end"));
            }
            let up = depth_gap(store.depth(), d);
            let inside = keys[node.point_start as usize..end as usize]
                .iter()
                .all(|k| k.ancestor(up) == node.key);
            if !inside {
                return Err(format!("{here}: a point in its range lies outside it"));
            }
            covered = end;
            check_sums(store, d, node).map_err(|m| format!("{here}: {m}"))?;
            for k in neighbours(node.key, d, radius) {
                if store.find(d, k).is_none() {
                    return Err(format!("{here}: neighbour {} missing", k.0));
                }
            }
        } else {
            if node.point_start != covered {
                return Err(format!(
                    "{here}: empty node placed at {} instead of {covered}",
                    node.point_start
                ));
            }
            if node.normal_sum != [0.0; 3]
                || node.position_sum != [0.0; 3]
                || node.weight_sum != 0.0
            {
                return Err(format!("{here}: empty node with non-zero sums"));
            }
            let holds_points =
                |k: NodeKey| store.find(d, k).is_some_and(|j| level.slot(j).is_some());
            let needed =
                d == 0 || siblings(node.key, d).any(|s| neighbours(s, d, radius).any(holds_points));
            if !needed {
                return Err(format!(
                    "{here}: neither holds points nor is a sibling of a node neighbouring one that does"
                ));
            }
        }
        if d > 0 && store.find(d - 1, node.key.parent()).is_none() {
            return Err(format!("{here}: parent missing"));
        }
        if let Some(s) = siblings(node.key, d).find(|&s| store.find(d, s).is_none()) {
            return Err(format!("{here}: sibling {} missing", s.0));
        }
    }
    if covered != n {
        return Err(format!("level {d}: nodes hold {covered} of {n} points"));
    }
    Ok(())
}

fn depth_gap(finest: u8, d: u8) -> u8 {
    finest - d
}

/// Checks a node's count and sums against its points (finest level) or children (others).
fn check_sums(store: &OctreeStore, d: u8, node: &NodeRecord) -> std::result::Result<(), String> {
    let mut expected = empty_node(node.key, node.point_start);
    if d == store.depth() {
        let range = node.point_start as usize..(node.point_start + node.point_count) as usize;
        for (p, nrm) in store.positions()[range.clone()]
            .iter()
            .zip(&store.normals()[range])
        {
            let r = PointRecord {
                position: *p,
                normal: *nrm,
                ..PointRecord::default()
            };
            add_point(&mut expected, &r, store.weighted_normals());
        }
    } else {
        for octant in 0..8 {
            if let Some(j) = store.find(d + 1, node.key.child(octant)) {
                add_child(&mut expected, &store.record(d + 1, j));
            }
        }
    }
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()));
    let sums_agree = (0..3).all(|a| {
        close(expected.normal_sum[a], node.normal_sum[a])
            && close(expected.position_sum[a], node.position_sum[a])
    }) && close(expected.weight_sum, node.weight_sum);
    if expected.point_count != node.point_count {
        return Err(format!(
            "holds {} points, its children or points say {}",
            node.point_count, expected.point_count
        ));
    }
    if !sums_agree {
        return Err("sums differ from its children's or points'".into());
    }
    Ok(())
}

/// The children of `key`'s parent at depth `d` (itself included; the root alone at 0).
fn siblings(key: NodeKey, d: u8) -> impl Iterator<Item = NodeKey> {
    let (first, count) = if d == 0 { (0, 1) } else { (key.0 & !7, 8) };
    (first..first + count).map(NodeKey)
}

/// The in-cube neighbourhood of `radius` (3×3×3 for 1) of `key` at depth `d` (itself
/// included).
fn neighbours(key: NodeKey, d: u8, radius: u8) -> impl Iterator<Item = NodeKey> {
    let r = i32::from(radius);
    let side = 2 * r + 1;
    (0..side * side * side).filter_map(move |i| {
        key.offset(
            d,
            i % side - r,
            (i / side) % side - r,
            i / (side * side) - r,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::Aabb;

    fn cloud(n: usize) -> Vec<(DVec3, DVec3, u16)> {
        // A deterministic spiral on a sphere, plus duplicates to exercise ties.
        let mut pts: Vec<(DVec3, DVec3, u16)> = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let z = 2.0 * t - 1.0;
                let r = (1.0 - z * z).sqrt();
                let a = i as f64 * 2.399_963;
                let nrm = DVec3::new(r * a.cos(), r * a.sin(), z);
                (DVec3::splat(0.5) + nrm * 0.4, nrm, (i % 3) as u16)
            })
            .collect();
        pts.push((pts[0].0, -pts[0].1, 7));
        pts
    }

    #[test]
    fn colours_follow_their_points_into_key_order_and_leave_other_files_unchanged() {
        let pts = cloud(1500);
        // A colour that names its point: the input index in two bytes.
        let colors: Vec<[u8; 3]> = (0..pts.len())
            .map(|i| [(i >> 8) as u8, i as u8, 7])
            .collect();
        let plain = tempfile::tempdir().expect("tempdir");
        let colored = tempfile::tempdir().expect("tempdir");
        write_store(plain.path(), &pts, 5, &Frame::identity()).expect("write");
        write_store_with_colors(colored.path(), &pts, Some(&colors), 5, &Frame::identity())
            .expect("write");
        assert!(!plain
            .path()
            .join(crate::octree::store::files::COLORS)
            .exists());
        let store = OctreeStore::open(colored.path()).expect("open");
        validate(&store).expect("valid");
        let stored = store.colors().expect("a colour column");
        assert_eq!(stored.len(), pts.len());
        assert!(OctreeStore::open(plain.path())
            .expect("open")
            .colors()
            .is_none());
        // Each stored point carries the colour of the input point it came from.
        for (i, c) in stored.iter().enumerate() {
            let from = (usize::from(c[0]) << 8) | usize::from(c[1]);
            let (p, _, source) = pts[from];
            assert_eq!(store.sources()[i], source);
            let key = NodeKey::of_point(
                [
                    f64::from(p.x as f32),
                    f64::from(p.y as f32),
                    f64::from(p.z as f32),
                ],
                5,
            );
            assert_eq!(
                store.keys()[i],
                key,
                "point {i} came from input point {from}"
            );
        }
        // Every other file is the same bytes as without colours.
        for entry in std::fs::read_dir(plain.path()).expect("list") {
            let name = entry.expect("entry").file_name();
            let a = std::fs::read(plain.path().join(&name)).expect("read");
            let b = std::fs::read(colored.path().join(&name)).expect("read");
            assert!(a == b, "{name:?} differs");
        }
        assert!(write_store_with_colors(
            colored.path(),
            &pts,
            Some(&colors[1..]),
            5,
            &Frame::identity()
        )
        .is_err());
    }

    #[test]
    fn reference_store_round_trips_and_validates() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pts = cloud(2000);
        let frame = Frame {
            origin: [1.0, 2.0, 3.0],
            scale: 2.5,
            input_bounds: Aabb::from_points(&[DVec3::ONE, DVec3::splat(3.0)]),
        };
        write_store(dir.path(), &pts, 6, &frame).expect("write");
        let store = OctreeStore::open(dir.path()).expect("open");
        validate(&store).expect("valid");
        assert_eq!(store.point_count(), pts.len() as u64);
        assert_eq!(store.header().origin, frame.origin);
        assert_eq!(store.level(0).len(), 1);
        assert_eq!(store.record(0, 0).point_count, pts.len() as u64);
        // Ties keep input order: the duplicate of point 0 (source 7) follows it.
        let first = store
            .keys()
            .iter()
            .position(|&k| k == NodeKey::of_point(store.positions()[0].map(f64::from), 6));
        assert_eq!(first, Some(0));
        let sources = store.sources();
        let i0 = (0..sources.len())
            .find(|&i| sources[i] == 7)
            .expect("duplicate stored");
        assert_eq!(store.positions()[i0 - 1], store.positions()[i0]);
        // Every level's node count is at least its number of occupied cells.
        for d in 0..=6u8 {
            let mut cells: Vec<u64> = store.keys().iter().map(|k| k.ancestor(6 - d).0).collect();
            cells.dedup();
            let held = store.level(d).iter().filter(|n| n.point_count > 0).count();
            assert_eq!(held, cells.len(), "level {d}");
        }
    }

    /// The slim levels read back as the full records the reference builds (neighbour-only
    /// nodes as zero records placed where their points would be), by every accessor.
    #[test]
    fn slim_levels_read_back_as_the_full_records() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pts = cloud(3000);
        write_store(dir.path(), &pts, 6, &Frame::identity()).expect("write");
        let store = OctreeStore::open(dir.path()).expect("open");
        let mut records: Vec<PointRecord> = pts
            .iter()
            .map(|&(p, n, s)| PointRecord::new(p, n, s, 6))
            .collect();
        records.sort_by_key(|r| r.key);
        let full = reference_levels(&records, 6, false);
        let mut empty = 0;
        for (d, expected) in full.iter().enumerate() {
            let level = store.level(d as u8);
            assert_eq!(level.len(), expected.len(), "level {d}");
            assert_eq!(level.iter().collect::<Vec<_>>(), *expected, "level {d}");
            for (i, want) in expected.iter().enumerate() {
                assert_eq!(level.record(i), *want, "level {d} node {i}");
                assert_eq!(store.find(d as u8, want.key), Some(i));
                assert_eq!(level.slot(i).is_some(), want.point_count > 0);
                empty += usize::from(want.point_count == 0);
            }
            let occupied: Vec<(usize, NodeRecord)> =
                level.occupied_nodes().map(|(i, r)| (i, *r)).collect();
            let want: Vec<(usize, NodeRecord)> = expected
                .iter()
                .enumerate()
                .filter(|(_, r)| r.point_count > 0)
                .map(|(i, r)| (i, *r))
                .collect();
            assert_eq!(occupied, want, "level {d}");
            for (slot, &(i, _)) in want.iter().enumerate() {
                assert_eq!(level.node_of_slot(slot), i, "level {d} slot {slot}");
            }
        }
        assert!(empty > 1000, "the cloud has neighbour-only nodes ({empty})");
    }

    /// A store of format 2 (full 80-byte records for every node) is refused with the
    /// message that says what to do.
    #[test]
    fn a_format_two_store_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        write_store(dir.path(), &cloud(100), 3, &Frame::identity()).expect("write");
        let path = dir.path().join(crate::octree::store::files::HEADER);
        let mut bytes = std::fs::read(&path).expect("read");
        // The magic's 8 bytes, then the version as a one-byte varint.
        assert_eq!(bytes[8], STORE_VERSION as u8);
        bytes[8] = 2;
        std::fs::write(&path, &bytes).expect("write");
        let err = OctreeStore::open(dir.path()).err().expect("refused");
        let text = err.to_string();
        assert!(text.contains("format version 2"), "{text}");
        assert!(text.contains("run ingest (or reconstruct) again"), "{text}");
    }

    #[test]
    fn empty_store_has_the_root_only() {
        let dir = tempfile::tempdir().expect("tempdir");
        write_store(dir.path(), &[], 4, &Frame::identity()).expect("write");
        let store = OctreeStore::open(dir.path()).expect("open");
        validate(&store).expect("valid");
        assert_eq!(store.header().level_counts, vec![1, 0, 0, 0, 0]);
    }

    #[test]
    fn a_corner_point_gets_its_clipped_neighbourhood() {
        let dir = tempfile::tempdir().expect("tempdir");
        let pts = [(DVec3::ZERO, DVec3::Z, 0u16)];
        write_store(dir.path(), &pts, 3, &Frame::identity()).expect("write");
        let store = OctreeStore::open(dir.path()).expect("open");
        validate(&store).expect("valid");
        // Depth 0: root; depth >= 1: the 2×2×2 corner block.
        assert_eq!(store.header().level_counts, vec![1, 8, 8, 8]);
    }

    #[test]
    fn validator_rejects_a_broken_store() {
        use crate::octree::store::{files, RankBlock};
        let dir = tempfile::tempdir().expect("tempdir");
        write_store(dir.path(), &cloud(300), 4, &Frame::identity()).expect("write");
        // Drop the last sibling group of level 4: a neighbour or a node with points goes
        // missing.
        let (groups, records, occupancy) = {
            let store = OctreeStore::open(dir.path()).expect("open");
            let level = store.level(4);
            let occupancy: Vec<bool> = (0..level.len()).map(|i| level.slot(i).is_some()).collect();
            let groups = level.keys().groups().expect("grouped keys").to_vec();
            (groups, level.occupied().to_vec(), occupancy)
        };
        let path = dir.path().join(files::level_groups(4));
        std::fs::write(&path, bytemuck::cast_slice(&groups[..groups.len() - 1])).expect("write");
        assert!(
            OctreeStore::open(dir.path()).is_err(),
            "size mismatch is caught at open"
        );
        // Rewrite the rank, records and header to match, so the validator has to find it.
        let kept = &occupancy[..occupancy.len() - 8];
        let mut ranks = crate::octree::writer::RankBuilder::default();
        kept.iter().for_each(|&o| ranks.push(o));
        let blocks: Vec<RankBlock> = ranks.finish();
        let occupied = kept.iter().filter(|&&o| o).count();
        std::fs::write(
            dir.path().join(files::level_rank(4)),
            bytemuck::cast_slice(&blocks),
        )
        .expect("write");
        std::fs::write(
            dir.path().join(files::level(4)),
            bytemuck::cast_slice(&records[..occupied]),
        )
        .expect("write");
        let old = OctreeStore::open_header(dir.path()).expect("header");
        let mut levels = old.level_counts.clone();
        let mut occupied_counts = old.occupied_counts.clone();
        levels[4] -= 8;
        occupied_counts[4] = occupied as u64;
        let header = header_for(4, 301, levels, occupied_counts, &Frame::identity(), false);
        crate::octree::writer::write_header(dir.path(), &header).expect("header");
        let store = OctreeStore::open(dir.path()).expect("open");
        assert!(validate(&store).is_err());
    }

    #[test]
    fn too_deep_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        assert!(write_store(dir.path(), &[], MAX_BUILD_DEPTH + 1, &Frame::identity()).is_err());
        let bad = [(DVec3::new(f64::NAN, 0.0, 0.0), DVec3::Z, 0u16)];
        assert!(write_store(dir.path(), &bad, 3, &Frame::identity()).is_err());
    }
}
