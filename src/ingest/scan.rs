//! Pass 1: one unit per input, counting points, dropped points (NaN/Inf positions, zero or
//! non-finite normals, zero weights), checking every valid point's weight (a negative, NaN
//! or too large one is an error naming the file and the point), noting whether some kept
//! weight differs from 1, and the bounding box of the kept ones; from all inputs' boxes, the
//! frame mapping the cloud into the unit cube with PoissonRecon's 1.1 margin.

use glam::DVec3;
use rayon::prelude::*;

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::ingest::weights::column_of;
use crate::ingest::{Context, READ_CHUNK};
use crate::io::PointSource;
use crate::job::manifest::InputScan;
use crate::octree::record::{check_weight, is_valid_point, Frame};

/// Fewest points per task of a chunk's scan.
const SCAN_PIECE: usize = 4096;

/// The cube is the bounding box's largest edge times this, centred on the box.
pub const SCALE_MARGIN: f64 = 1.1;

/// Scans every input not scanned yet, one unit each.
pub(crate) fn run(ctx: &mut Context<'_>) -> Result<()> {
    for index in 0..ctx.inputs.len() {
        if ctx.manifest.ingest.scans[index].is_some() {
            continue;
        }
        let mut source = ctx.inputs.open(index)?;
        let bar = crate::progress::bar(source.point_count().unwrap_or(0), "scan");
        let column = ctx.weight_columns[index];
        let name = ctx.inputs.name(index);
        let scan = scan_weighted_source(source.as_mut(), column, &name, &|n| bar.inc(n))?;
        bar.finish_and_clear();
        ctx.manifest.ingest.scans[index] = Some(scan);
        ctx.unit_done()?;
    }
    Ok(())
}

/// Counts and bounds of one source (named `name` in errors) whose points are weighed by the
/// extra column `weights` (`None`: all weigh 1).
///
/// # Errors
/// Whatever reading the source fails with; `Error::Element` naming `name` and the point for
/// a weight `check_weight` refuses.
pub fn scan_weighted_source(
    source: &mut dyn PointSource,
    weights: Option<usize>,
    name: &str,
    progress: &dyn Fn(u64),
) -> Result<InputScan> {
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut scan = InputScan {
        points: 0,
        bad_positions: 0,
        bad_normals: 0,
        zero_weights: 0,
        weighted: false,
        bounds: Aabb::EMPTY,
    };
    while source.read_chunk(&mut chunk, READ_CHUNK)? > 0 {
        let first = scan.points;
        scan.points += chunk.len() as u64;
        let column = column_of(&chunk, weights, name)?;
        // The chunk is scanned in fixed pieces on all threads and the pieces combined in
        // order, so the result (down to the sign of a zero bound) is the same whatever the
        // thread count.
        let pieces: Vec<std::result::Result<Piece, (u64, String)>> = chunk
            .positions
            .par_chunks(SCAN_PIECE)
            .zip(chunk.normals.par_chunks(SCAN_PIECE))
            .enumerate()
            .map(|(k, (positions, normals))| {
                let start = k * SCAN_PIECE;
                let mut piece = Piece::default();
                for (i, (&p, &n)) in positions.iter().zip(normals).enumerate() {
                    if !p.is_finite() {
                        piece.bad_positions += 1;
                        continue;
                    } else if !is_valid_point(p, n) {
                        piece.bad_normals += 1;
                        continue;
                    }
                    if let Some(w) = column.map(|c| c[start + i]) {
                        match check_weight(w) {
                            Err(reason) => return Err(((start + i) as u64, reason)),
                            Ok(false) => {
                                piece.zero_weights += 1;
                                continue;
                            }
                            Ok(true) => piece.weighted |= w != 1.0,
                        }
                    }
                    piece.bounds.include(p);
                }
                Ok(piece)
            })
            .collect();
        for piece in pieces {
            let piece = piece.map_err(|(i, reason)| {
                Error::element(
                    name,
                    "vertex",
                    first + i,
                    format!("{reason}; weights must be finite and ≥ 0"),
                )
            })?;
            scan.bad_positions += piece.bad_positions;
            scan.bad_normals += piece.bad_normals;
            scan.zero_weights += piece.zero_weights;
            scan.weighted |= piece.weighted;
            scan.bounds.union(&piece.bounds);
        }
        progress(chunk.len() as u64);
    }
    Ok(scan)
}

/// What one piece of a chunk holds.
struct Piece {
    bad_positions: u64,
    bad_normals: u64,
    zero_weights: u64,
    weighted: bool,
    bounds: Aabb,
}

impl Default for Piece {
    fn default() -> Self {
        Piece {
            bad_positions: 0,
            bad_normals: 0,
            zero_weights: 0,
            weighted: false,
            bounds: Aabb::EMPTY,
        }
    }
}

/// The frame of scanned inputs: a cube of edge `1.1 ×` the largest box edge (1 for a
/// degenerate box), centred on the union of the boxes.
pub fn frame_of(scans: &[InputScan]) -> Frame {
    let mut bounds = Aabb::EMPTY;
    for s in scans {
        bounds.union(&s.bounds);
    }
    if bounds.is_empty() {
        return Frame::identity();
    }
    let edge = bounds.size().max_element();
    let scale = if edge > 0.0 { edge * SCALE_MARGIN } else { 1.0 };
    let origin = bounds.center() - DVec3::splat(scale / 2.0);
    Frame {
        origin: origin.to_array(),
        scale,
        input_bounds: bounds,
    }
}

/// Refuses a source without normals.
///
/// # Errors
/// `Error::NoNormals` naming the input.
pub fn require_normals(source: &dyn PointSource, name: &str) -> Result<()> {
    if source.schema().has_normals() {
        Ok(())
    } else {
        Err(Error::NoNormals { path: name.into() })
    }
}
