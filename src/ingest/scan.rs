//! Pass 1: one unit per input, counting points, dropped points (NaN/Inf positions, zero or
//! non-finite normals) and the bounding box of the kept ones; from all inputs' boxes, the
//! frame mapping the cloud into the unit cube with PoissonRecon's 1.1 margin.

use glam::DVec3;
use rayon::prelude::*;

use crate::core::{Aabb, PointChunk};
use crate::error::{Error, Result};
use crate::ingest::{Context, READ_CHUNK};
use crate::io::PointSource;
use crate::job::manifest::InputScan;
use crate::octree::build::{is_valid_point, Frame};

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
        let scan = scan_source(source.as_mut(), &|n| bar.inc(n))?;
        bar.finish_and_clear();
        ctx.manifest.ingest.scans[index] = Some(scan);
        ctx.unit_done()?;
    }
    Ok(())
}

/// Counts and bounds of one source.
///
/// # Errors
/// Whatever reading the source fails with.
pub fn scan_source(source: &mut dyn PointSource, progress: &dyn Fn(u64)) -> Result<InputScan> {
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut scan = InputScan {
        points: 0,
        bad_positions: 0,
        bad_normals: 0,
        bounds: Aabb::EMPTY,
    };
    while source.read_chunk(&mut chunk, READ_CHUNK)? > 0 {
        scan.points += chunk.len() as u64;
        // The chunk is scanned in fixed pieces on all threads and the pieces combined in
        // order, so the result (down to the sign of a zero bound) is the same whatever the
        // thread count.
        let pieces: Vec<(u64, u64, Aabb)> = chunk
            .positions
            .par_chunks(SCAN_PIECE)
            .zip(chunk.normals.par_chunks(SCAN_PIECE))
            .map(|(positions, normals)| {
                let (mut bad_positions, mut bad_normals, mut bounds) = (0, 0, Aabb::EMPTY);
                for (&p, &n) in positions.iter().zip(normals) {
                    if !p.is_finite() {
                        bad_positions += 1;
                    } else if !is_valid_point(p, n) {
                        bad_normals += 1;
                    } else {
                        bounds.include(p);
                    }
                }
                (bad_positions, bad_normals, bounds)
            })
            .collect();
        for (bad_positions, bad_normals, bounds) in pieces {
            scan.bad_positions += bad_positions;
            scan.bad_normals += bad_normals;
            scan.bounds.union(&bounds);
        }
        progress(chunk.len() as u64);
    }
    Ok(scan)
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
/// `Error::Unsupported` naming the input.
pub fn require_normals(source: &dyn PointSource, name: &str) -> Result<()> {
    if source.schema().has_normals() {
        Ok(())
    } else {
        Err(Error::unsupported(
            name,
            "has no normals (nx, ny, nz); ingest needs oriented normals (use --normals auto or estimate to estimate them)",
        ))
    }
}
