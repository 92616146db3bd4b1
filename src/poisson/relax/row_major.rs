//! A fine level's relaxation arrays copied in the order the sweeps walk them.
//!
//! The level's arrays are in key (Morton) order, but a sweep walks the level along z, a row
//! of blocks at a time (`wavefront_steps`): in key order one row's blocks are spread over
//! the whole of every array, so out of core a walk reads each page of the arrays many
//! times, a block here and a block there, as the kernel evicts what the rows before it
//! read. `RowMajorLevel` copies what the sweeps read (cells, right-hand side, coefficients,
//! sample indices, samples, their ring factors and values) block by block in walk order,
//! once, so that every walk then reads the copies front to back, with the rows in flight
//! next to each other, and copies the coefficients and sample values back at the end.
//! Each block keeps its nodes and samples in their order, and the halo lookups go by block
//! key, so the sweeps compute the same values bit for bit.

use crate::error::Result;
use crate::poisson::density::ScreenSample;
use crate::poisson::elements::RingFactors;
use crate::poisson::scratch::{MappedVec, Scratch};
use crate::poisson::tree::NONE;

use super::{Block, LevelBlocks, LevelOperator};

/// Where one block's nodes and samples go in the copies.
#[derive(Clone, Copy, Debug)]
pub(super) struct Move {
    pub node_from: usize,
    pub node_to: usize,
    pub nodes: usize,
    pub sample_from: usize,
    pub sample_to: usize,
    pub samples: usize,
}

/// The copies, their blocks, and where each block came from.
pub(super) struct RowMajorLevel {
    pub moves: Vec<Move>,
    pub blocks: LevelBlocks,
    pub coords: MappedVec<[u32; 3]>,
    pub index_of: MappedVec<u32>,
    pub samples: MappedVec<ScreenSample>,
    pub rings: MappedVec<RingFactors>,
    pub b: MappedVec<f64>,
    pub x: MappedVec<f64>,
    pub chi: MappedVec<f64>,
}

impl RowMajorLevel {
    /// Copies `op`'s level (with right-hand side `b`, coefficients `x` and sample values
    /// `chi`) in walk order.
    ///
    /// # Errors
    /// `Error::Io` from the scratch files.
    pub fn new(
        op: &LevelOperator<'_>,
        b: &[f64],
        x: &[f64],
        chi: &[f64],
        scratch: &Scratch,
    ) -> Result<RowMajorLevel> {
        let (moves, blocks) = walk_order(&op.blocks, op.samples);
        // The copies are written block by block in key order, so that the level's arrays are
        // read front to back (a block at a time in walk order would read a block from every
        // part of them, each read dragging in its neighbourhood); the copies are new files,
        // and writing them anywhere reads nothing.
        let in_key_order = key_order(&moves);
        let (nodes, sample_count) = (op.coords.len(), op.samples.len());
        let node_copy = |what: &str, src: &[f64]| -> Result<MappedVec<f64>> {
            let mut dst = scratch.zeroed(nodes, what)?;
            for m in &in_key_order {
                dst[m.node_to..m.node_to + m.nodes]
                    .copy_from_slice(&src[m.node_from..m.node_from + m.nodes]);
            }
            Ok(dst)
        };
        let mut coords: MappedVec<[u32; 3]> = scratch.zeroed(nodes, "walk-coords")?;
        let mut index_of: MappedVec<u32> = scratch.zeroed(nodes, "walk-sample-index")?;
        let mut samples: MappedVec<ScreenSample> = scratch.zeroed(sample_count, "walk-samples")?;
        let mut rings: MappedVec<RingFactors> = scratch.zeroed(sample_count, "walk-rings")?;
        let mut values: MappedVec<f64> = scratch.zeroed(sample_count, "walk-values")?;
        for m in &in_key_order {
            let (from, to) = (
                m.node_from..m.node_from + m.nodes,
                m.node_to..m.node_to + m.nodes,
            );
            coords[to.clone()].copy_from_slice(&op.coords[from.clone()]);
            for (dst, &s) in index_of[to].iter_mut().zip(&op.index_of[from]) {
                *dst = if s == NONE {
                    NONE
                } else {
                    (s as usize - m.sample_from + m.sample_to) as u32
                };
            }
            let (from, to) = (
                m.sample_from..m.sample_from + m.samples,
                m.sample_to..m.sample_to + m.samples,
            );
            for (dst, s) in samples[to.clone()]
                .iter_mut()
                .zip(&op.samples[from.clone()])
            {
                *dst = ScreenSample {
                    node: (s.node as usize - m.node_from + m.node_to) as u32,
                    ..*s
                };
            }
            rings[to.clone()].copy_from_slice(&op.rings[from.clone()]);
            values[to].copy_from_slice(&chi[from]);
        }
        Ok(RowMajorLevel {
            b: node_copy("walk-rhs", b)?,
            x: node_copy("walk-coefficients", x)?,
            moves,
            blocks,
            coords,
            index_of,
            samples,
            rings,
            chi: values,
        })
    }
}

/// Copies the walked coefficients `walk_x` and sample values `walk_chi` back into the
/// level's `x` and `chi`, in key order as the copies were made (reading the copies here and
/// there, and writing the level's arrays front to back).
pub(super) fn copy_back(
    moves: &[Move],
    walk_x: &[f64],
    walk_chi: &[f64],
    x: &mut [f64],
    chi: &mut [f64],
) {
    for m in &key_order(moves) {
        x[m.node_from..m.node_from + m.nodes]
            .copy_from_slice(&walk_x[m.node_to..m.node_to + m.nodes]);
        chi[m.sample_from..m.sample_from + m.samples]
            .copy_from_slice(&walk_chi[m.sample_to..m.sample_to + m.samples]);
    }
}

/// `moves` sorted by where their blocks are in the level's key order.
fn key_order(moves: &[Move]) -> Vec<Move> {
    let mut sorted = moves.to_vec();
    sorted.sort_unstable_by_key(|m| m.node_from);
    sorted
}

/// The blocks of `blocks` placed one after another in the order a sweep visits them, with
/// their samples (`samples` sorted by node), and the same blocks renumbered for the copies.
fn walk_order(blocks: &LevelBlocks, samples: &[ScreenSample]) -> (Vec<Move>, LevelBlocks) {
    let mut moves = Vec::new();
    let (mut node_to, mut sample_to) = (0, 0);
    let steps = blocks
        .steps
        .iter()
        .map(|step| {
            step.iter()
                .map(|phase| {
                    phase
                        .iter()
                        .map(|block| {
                            let from = samples.partition_point(|s| (s.node as usize) < block.first);
                            let end = samples.partition_point(|s| (s.node as usize) < block.end);
                            let m = Move {
                                node_from: block.first,
                                node_to,
                                nodes: block.end - block.first,
                                sample_from: from,
                                sample_to,
                                samples: end - from,
                            };
                            moves.push(m);
                            node_to += m.nodes;
                            sample_to += m.samples;
                            Block {
                                first: m.node_to,
                                end: m.node_to + m.nodes,
                                ..*block
                            }
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let mut to_of: Vec<(usize, usize)> = moves.iter().map(|m| (m.node_from, m.node_to)).collect();
    to_of.sort_unstable();
    let ranges = blocks
        .ranges
        .iter()
        .map(|&(key, first, end)| {
            let at = to_of.partition_point(|&(from, _)| from < first as usize);
            match to_of.get(at) {
                Some(&(from, to)) if from == first as usize => {
                    (key, to as u32, (to + (end - first) as usize) as u32)
                }
                // Every block of the ranges is in the steps; an empty range stays empty.
                _ => (key, 0, 0),
            }
        })
        .collect();
    (
        moves,
        LevelBlocks {
            steps,
            ranges,
            span: blocks.span,
            single: blocks.single,
        },
    )
}
