//! Writing a store folder: the point columns (with the optional colour column) and level
//! files through `AtomicFile`s, then `header.bin` last, so a folder with a header is always
//! complete.
//!
//! It writes what it is given, in the order given; it does not sort or check (the builders
//! produce sorted records, `build::validate` checks them).

use std::path::{Path, PathBuf};

use crate::error::Result;
use crate::io::atomic::AtomicFile;
use crate::octree::record::{header_for, Frame, PointRecord};
use crate::octree::store::{files, NodeRecord, RankBlock, StoreHeader, RANK_BLOCK_NODES};

/// A store being written into a folder.
pub struct StoreWriter {
    dir: PathBuf,
    depth: u8,
    points: u64,
    keys: AtomicFile,
    positions: AtomicFile,
    normals: AtomicFile,
    sources: AtomicFile,
    colors: Option<AtomicFile>,
    levels: Vec<LevelWriter>,
    weighted: bool,
}

/// The three files of one level being written (see `store.rs`; no group file at level 0).
struct LevelWriter {
    groups: Option<AtomicFile>,
    /// The parent key of the sibling group being pushed.
    group: u64,
    records: AtomicFile,
    rank: AtomicFile,
    ranks: RankBuilder,
}

/// Builds a level's rank blocks from its nodes' occupancy, in node order.
#[derive(Debug, Default)]
pub struct RankBuilder {
    nodes: u64,
    occupied: u64,
    bits: u64,
    full: Vec<RankBlock>,
}

impl RankBuilder {
    /// Appends one node, with a record (`true`) or without.
    pub fn push(&mut self, occupied: bool) {
        let i = (self.nodes % RANK_BLOCK_NODES as u64) as u32;
        if occupied {
            self.bits |= 1 << i;
        }
        self.nodes += 1;
        if i as usize == RANK_BLOCK_NODES - 1 {
            self.close_block();
        }
    }

    /// Appends 64 nodes at once (bit `i` of `bits` for node `i`); the nodes pushed so far
    /// must be a multiple of 64.
    pub fn push_block(&mut self, bits: u64) {
        debug_assert_eq!(self.nodes % RANK_BLOCK_NODES as u64, 0);
        self.bits = bits;
        self.nodes += RANK_BLOCK_NODES as u64;
        self.close_block();
    }

    fn close_block(&mut self) {
        let before = self.occupied;
        self.occupied += u64::from(self.bits.count_ones());
        self.full.push(RankBlock {
            bits: self.bits,
            before,
        });
        self.bits = 0;
    }

    /// Nodes pushed.
    pub fn nodes(&self) -> u64 {
        self.nodes
    }

    /// Nodes with a record pushed (in closed blocks only until `finish`).
    pub fn occupied(&self) -> u64 {
        self.occupied
    }

    /// Takes the blocks closed so far (to write them out).
    pub fn take_blocks(&mut self) -> Vec<RankBlock> {
        std::mem::take(&mut self.full)
    }

    /// Closes the last, partial block; returns the remaining blocks.
    pub fn finish(&mut self) -> Vec<RankBlock> {
        if self.nodes % RANK_BLOCK_NODES as u64 != 0 {
            self.close_block();
        }
        self.take_blocks()
    }
}

impl StoreWriter {
    /// Starts a store of finest depth `depth` without colours (the tests' writer).
    #[cfg(test)]
    pub fn create(dir: &Path, depth: u8) -> Result<StoreWriter> {
        Self::create_with_colors(dir, depth, false)
    }

    /// Starts a store of finest depth `depth` in the existing folder `dir`, with the
    /// `points.rgb` column when `colors` is true.
    ///
    /// # Errors
    /// `Error::Io` when a file cannot be created.
    pub fn create_with_colors(dir: &Path, depth: u8, colors: bool) -> Result<StoreWriter> {
        let file = |name: &str| AtomicFile::create(&dir.join(name));
        let levels = (0..=depth)
            .map(|d| {
                Ok(LevelWriter {
                    groups: if d == 0 {
                        None
                    } else {
                        Some(file(&files::level_groups(d))?)
                    },
                    group: 0,
                    records: file(&files::level(d))?,
                    rank: file(&files::level_rank(d))?,
                    ranks: RankBuilder::default(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(StoreWriter {
            dir: dir.to_path_buf(),
            depth,
            points: 0,
            keys: file(files::KEYS)?,
            positions: file(files::POSITIONS)?,
            normals: file(files::NORMALS)?,
            sources: file(files::SOURCES)?,
            colors: if colors {
                Some(file(files::COLORS)?)
            } else {
                None
            },
            levels,
            weighted: false,
        })
    }

    /// Marks the store's normals as carrying the points' weights (`store.rs`); the records
    /// pushed must have been made so (`PointRecord::weighted`, sums by `add_point`).
    pub fn set_weighted_normals(&mut self, weighted: bool) {
        self.weighted = weighted;
    }

    /// Appends points (already in key order) to the four columns, and their colours to the
    /// colour column if the store has one.
    ///
    /// # Errors
    /// `Error::Io` on a failed write.
    pub fn push_points(&mut self, records: &[PointRecord]) -> Result<()> {
        let mut keys = Vec::with_capacity(records.len() * 8);
        let mut positions = Vec::with_capacity(records.len() * 12);
        let mut normals = Vec::with_capacity(records.len() * 12);
        let mut sources = Vec::with_capacity(records.len() * 2);
        append_columns(
            records,
            &mut keys,
            &mut positions,
            &mut normals,
            &mut sources,
        );
        self.keys.write_all(&keys)?;
        self.positions.write_all(&positions)?;
        self.normals.write_all(&normals)?;
        self.sources.write_all(&sources)?;
        if let Some(colors) = &mut self.colors {
            let mut bytes = Vec::with_capacity(records.len() * 3);
            append_colors(records, &mut bytes);
            colors.write_all(&bytes)?;
        }
        self.points += records.len() as u64;
        Ok(())
    }

    /// Appends nodes (already in key order) to level `depth`: the parent of each sibling
    /// group to the group file, the records of nodes holding points to the record file, and
    /// their rank.
    ///
    /// # Errors
    /// `Error::Io` on a failed write; `Error::InvalidArgument` when the nodes are not whole
    /// sibling groups in octant order (or, at level 0, the root alone).
    pub fn push_nodes(&mut self, depth: u8, nodes: &[NodeRecord]) -> Result<()> {
        let level = &mut self.levels[usize::from(depth)];
        let mut parents: Vec<u64> = Vec::with_capacity(nodes.len() / 8 + 1);
        for (i, n) in nodes.iter().enumerate() {
            let index = level.ranks.nodes() + i as u64;
            let in_group = match level.groups {
                None => index == 0 && n.key.0 == 0,
                Some(_) if u64::from(n.key.octant()) != index % 8 => false,
                Some(_) if n.key.octant() == 0 => {
                    level.group = n.key.parent().0;
                    parents.push(level.group);
                    true
                }
                Some(_) => n.key.parent().0 == level.group,
            };
            if !in_group {
                return Err(crate::error::Error::InvalidArgument(format!(
                    "level {depth} node {index} (key {}) breaks the sibling groups",
                    n.key.0
                )));
            }
        }
        if let Some(groups) = &mut level.groups {
            groups.write_all(bytemuck::cast_slice(&parents))?;
        }
        let occupied: Vec<NodeRecord> = nodes
            .iter()
            .filter(|n| n.point_count > 0)
            .copied()
            .collect();
        level.records.write_all(bytemuck::cast_slice(&occupied))?;
        for n in nodes {
            level.ranks.push(n.point_count > 0);
        }
        let blocks = level.ranks.take_blocks();
        level.rank.write_all(bytemuck::cast_slice(&blocks))
    }

    /// Commits every file, then writes the header; returns it.
    ///
    /// # Errors
    /// `Error::Io` when a file cannot be synced or renamed.
    pub fn finish(self, frame: &Frame) -> Result<StoreHeader> {
        let mut level_counts = Vec::with_capacity(self.levels.len());
        let mut occupied_counts = Vec::with_capacity(self.levels.len());
        for file in [self.keys, self.positions, self.normals, self.sources] {
            file.commit()?;
        }
        if let Some(file) = self.colors {
            file.commit()?;
        }
        for mut level in self.levels {
            let blocks = level.ranks.finish();
            level.rank.write_all(bytemuck::cast_slice(&blocks))?;
            level_counts.push(level.ranks.nodes());
            occupied_counts.push(level.ranks.occupied());
            if level.ranks.nodes() % 8 != 0 && level.groups.is_some() {
                return Err(crate::error::Error::InvalidArgument(format!(
                    "level {} ends inside a sibling group",
                    level_counts.len()
                )));
            }
            for file in level.groups.into_iter().chain([level.records, level.rank]) {
                file.commit()?;
            }
        }
        let header = header_for(
            self.depth,
            self.points,
            level_counts,
            occupied_counts,
            frame,
            self.weighted,
        );
        write_header(&self.dir, &header)?;
        Ok(header)
    }
}

/// Splits records into the little-endian bytes of the four point columns.
pub fn append_columns(
    records: &[PointRecord],
    keys: &mut Vec<u8>,
    positions: &mut Vec<u8>,
    normals: &mut Vec<u8>,
    sources: &mut Vec<u8>,
) {
    for r in records {
        keys.extend_from_slice(&r.key.to_le_bytes());
        for c in r.position {
            positions.extend_from_slice(&c.to_le_bytes());
        }
        for c in r.normal {
            normals.extend_from_slice(&c.to_le_bytes());
        }
        sources.extend_from_slice(&r.source.to_le_bytes());
    }
}

/// Appends the records' colours, three bytes each, to the colour column's bytes.
pub fn append_colors(records: &[PointRecord], colors: &mut Vec<u8>) {
    for r in records {
        colors.extend_from_slice(&r.color);
    }
}

/// Writes `header.bin` (bincode, standard config) atomically into `dir`.
///
/// # Errors
/// `Error::Io` when it cannot be written; `Error::Format` if encoding fails.
pub fn write_header(dir: &Path, header: &StoreHeader) -> Result<()> {
    let path = dir.join(files::HEADER);
    let mut file = AtomicFile::create(&path)?;
    file.write_all(&header_bytes(header, &path)?)?;
    file.commit()
}

/// The bytes of `header.bin` for `header` (`path` names it in errors).
///
/// # Errors
/// `Error::Format` if encoding fails.
pub fn header_bytes(header: &StoreHeader, path: &Path) -> Result<Vec<u8>> {
    bincode::serde::encode_to_vec(header, bincode::config::standard())
        .map_err(|e| crate::error::Error::format(path, format!("cannot encode header: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::octree::record::empty_node;
    use crate::octree::NodeKey;

    fn nodes(keys: &[u64]) -> Vec<NodeRecord> {
        keys.iter().map(|&k| empty_node(NodeKey(k), 0)).collect()
    }

    /// The group file holds a level as whole sibling groups; a level that is not is refused
    /// rather than written wrong.
    #[test]
    fn levels_that_are_not_whole_sibling_groups_are_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut writer = StoreWriter::create(dir.path(), 2).expect("create");
        assert!(
            writer.push_nodes(0, &nodes(&[1])).is_err(),
            "level 0 is the root"
        );
        writer.push_nodes(0, &nodes(&[0])).expect("the root");
        // Octants out of order, and a group whose children have two parents.
        assert!(writer.push_nodes(1, &nodes(&[1, 0])).is_err());
        let mut writer = StoreWriter::create(dir.path(), 2).expect("create");
        let mixed: Vec<u64> = (0..4).chain(12..16).collect();
        assert!(writer.push_nodes(2, &nodes(&mixed)).is_err());
        // A whole group in two calls is fine; stopping inside one is not.
        let mut writer = StoreWriter::create(dir.path(), 2).expect("create");
        writer.push_nodes(0, &nodes(&[0])).expect("root");
        writer
            .push_nodes(1, &nodes(&[0, 1, 2, 3]))
            .expect("first half");
        writer
            .push_nodes(1, &nodes(&[4, 5, 6, 7]))
            .expect("second half");
        writer.push_nodes(2, &nodes(&[8, 9, 10])).expect("a part");
        assert!(
            writer.finish(&Frame::identity()).is_err(),
            "level 2 ends inside a group"
        );
    }
}
