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
        let nodes = op.coords.len();
        let sample_count = op.samples.len();
        let gather_nodes =
            |what: &str, src: &[f64]| scratch.collect(nodes, node_items(&moves, src), what);
        let coords = scratch.collect(nodes, node_items(&moves, op.coords), "walk-coords")?;
        let index_of = scratch.collect(
            nodes,
            moves.iter().flat_map(|m| {
                op.index_of[m.node_from..m.node_from + m.nodes]
                    .iter()
                    .map(move |&s| {
                        if s == NONE {
                            NONE
                        } else {
                            (s as usize - m.sample_from + m.sample_to) as u32
                        }
                    })
            }),
            "walk-sample-index",
        )?;
        let samples = scratch.collect(
            sample_count,
            moves.iter().flat_map(|m| {
                op.samples[m.sample_from..m.sample_from + m.samples]
                    .iter()
                    .map(move |s| ScreenSample {
                        node: (s.node as usize - m.node_from + m.node_to) as u32,
                        ..*s
                    })
            }),
            "walk-samples",
        )?;
        let rings = scratch.collect(sample_count, sample_items(&moves, op.rings), "walk-rings")?;
        let chi = scratch.collect(sample_count, sample_items(&moves, chi), "walk-values")?;
        Ok(RowMajorLevel {
            b: gather_nodes("walk-rhs", b)?,
            x: gather_nodes("walk-coefficients", x)?,
            moves,
            blocks,
            coords,
            index_of,
            samples,
            rings,
            chi,
        })
    }
}

/// The items of `src` of every move's nodes, in walk order.
fn node_items<'s, T: Copy>(moves: &'s [Move], src: &'s [T]) -> impl Iterator<Item = T> + 's {
    moves
        .iter()
        .flat_map(move |m| src[m.node_from..m.node_from + m.nodes].iter().copied())
}

/// The items of `src` of every move's samples, in walk order.
fn sample_items<'s, T: Copy>(moves: &'s [Move], src: &'s [T]) -> impl Iterator<Item = T> + 's {
    moves.iter().flat_map(move |m| {
        src[m.sample_from..m.sample_from + m.samples]
            .iter()
            .copied()
    })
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
