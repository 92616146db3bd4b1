//! Normals of a point file, written to a point file: what `octosurf normals` does, as one
//! library call. A cloud whose estimate fits the memory budget is estimated in memory (with
//! its per-point sensor positions, and its own directions when they are kept); a larger one
//! out of core, chunk by chunk (`chunked`). Either way the output holds the input's points
//! with a finite position, its colours and other properties, float normals and a float
//! `confidence` last (`chunked::output_schema`), written under a temporary name and renamed
//! when complete. Range scans registered by a `.conf` file go the same way
//! ([`estimate_scans_file`]).

use std::path::{Path, PathBuf};

use glam::DVec3;

use super::chunked::{self, ChunkStats, ChunkedParams};
use super::estimate::NormalParams;
use super::orient::{sensor_columns, Orientation};
use super::scans::{self, ScanSet};
use crate::core::PointChunk;
use crate::error::{Error, Result};
use crate::io::{self, WriteOptions, DEFAULT_CHUNK};

/// How [`estimate_file`] estimates and writes.
#[derive(Clone, Debug)]
pub struct FileOptions {
    /// The plane fits.
    pub normals: NormalParams,
    /// How the normals are oriented.
    pub orientation: Orientation,
    /// Keep the input's normal directions and decide only their signs (the input must have
    /// normals); the confidence is still the plane fit's.
    pub keep_directions: bool,
    /// Memory budget in bytes: a cloud whose estimate needs more goes out of core.
    pub memory: u64,
    /// Where the out-of-core estimate's temporary chunk folder goes (default: the system's
    /// temporary folder).
    pub workdir: Option<PathBuf>,
    /// The output's encoding.
    pub write: WriteOptions,
}

/// What [`estimate_file`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FileReport {
    /// The cloud was estimated in memory.
    InMemory {
        /// Points written.
        points: u64,
        /// Points left out for a NaN or infinite coordinate.
        dropped: u64,
    },
    /// The cloud was estimated out of core, chunk by chunk.
    Chunked(ChunkStats),
}

/// Estimates and orients the normals of the cloud `input` and writes it with them to
/// `output` (format by extension), in memory or out of core as `options.memory` allows.
///
/// # Errors
/// An unreadable input, `Error::Format` when directions are to be kept and the input has no
/// normals, the estimators' errors (see `NormalParams::validate`, `estimate_chunked`), and
/// the writer's.
pub fn estimate_file(input: &Path, output: &Path, options: &FileOptions) -> Result<FileReport> {
    options.normals.validate()?;
    let _bounded = crate::resident::bounded(options.memory);
    let source = io::open_points(input)?;
    if options.keep_directions && !source.schema().has_normals() {
        return Err(Error::format(input, "has no normals to reorient"));
    }
    let fits = source.point_count().is_some_and(|n| {
        n.saturating_mul(chunked::bytes_per_point(&options.normals)) <= options.memory
    });
    if fits {
        return in_memory(source, input, output, options);
    }
    drop(source);
    let params = ChunkedParams {
        normals: options.normals,
        orientation: options.orientation.clone(),
        memory: options.memory,
        workdir: options.workdir.clone(),
        keep_directions: options.keep_directions,
    };
    let inputs = [input.to_path_buf()];
    let stats = chunked::estimate_to_file(&inputs, &params, output, &options.write)?;
    Ok(FileReport::Chunked(stats))
}

/// Estimates the normals of every scan of `set` (each facing its sensor) and writes the
/// scans in the world frame to `output` (`scans::scan_schema`); returns the points written.
///
/// # Errors
/// As `scans::estimate_scans`, and the writer's.
pub fn estimate_scans_file(
    set: &ScanSet,
    output: &Path,
    params: &NormalParams,
    write: &WriteOptions,
) -> Result<u64> {
    params.validate()?;
    let sink = io::create_sink(output, &scans::scan_schema(), write)?;
    scans::estimate_scans(set, params, sink)
}

/// The in-memory estimate of the whole cloud of `source`.
fn in_memory(
    mut source: Box<dyn io::PointSource>,
    input: &Path,
    output: &Path,
    options: &FileOptions,
) -> Result<FileReport> {
    let schema = source.schema().clone();
    let mut cloud = PointChunk::for_schema(&schema);
    let mut chunk = PointChunk::for_schema(&schema);
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        cloud.extend_from(&chunk);
    }
    let dropped = drop_non_finite(&mut cloud);
    let sensors = sensor_column(&schema, &cloud);
    let hints = super::PointHints {
        directions: options.keep_directions.then_some(cloud.normals.as_slice()),
        sensors: sensors.as_deref(),
    };
    let estimate = super::estimate_oriented_with(
        &cloud.positions,
        hints,
        &options.normals,
        &options.orientation,
    )
    .map_err(|e| match e {
        Error::InvalidArgument(why) => Error::format(input, why),
        other => other,
    })?;
    if let Some(i) = schema
        .extras
        .iter()
        .position(|(name, _)| name == "confidence")
    {
        cloud.extras.remove(i);
    }
    cloud.normals = estimate.normals;
    cloud.extras.push(estimate.confidence);
    let mut sink = io::create_sink(output, &chunked::output_schema(&schema), &options.write)?;
    sink.write_vertices(&cloud)?;
    sink.finish()?;
    Ok(FileReport::InMemory {
        points: cloud.len() as u64,
        dropped,
    })
}

/// The per-point sensor positions of `cloud`, when its schema has them.
fn sensor_column(schema: &crate::core::PointSchema, cloud: &PointChunk) -> Option<Vec<DVec3>> {
    let [x, y, z] = sensor_columns(schema.extras.iter().map(|(n, _)| n.as_str()))?;
    let (xs, ys, zs) = (&cloud.extras[x], &cloud.extras[y], &cloud.extras[z]);
    Some(
        xs.iter()
            .zip(ys)
            .zip(zs)
            .map(|((x, y), z)| DVec3::new(*x, *y, *z))
            .collect(),
    )
}

/// Removes the points with a non-finite coordinate from every column; returns how many.
fn drop_non_finite(cloud: &mut PointChunk) -> u64 {
    let keep: Vec<bool> = cloud.positions.iter().map(|p| p.is_finite()).collect();
    let dropped = keep.iter().filter(|k| !**k).count();
    if dropped > 0 {
        fn retain<T: Copy>(column: &mut Vec<T>, keep: &[bool]) {
            if column.len() == keep.len() {
                let mut flags = keep.iter();
                column.retain(|_| *flags.next().unwrap_or(&false));
            }
        }
        retain(&mut cloud.positions, &keep);
        retain(&mut cloud.normals, &keep);
        retain(&mut cloud.colors, &keep);
        for column in &mut cloud.extras {
            retain(column, &keep);
        }
    }
    dropped as u64
}
