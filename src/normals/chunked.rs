//! The out-of-core normal estimator: spatial chunks with a halo, within a memory budget.
//!
//! Passes over the inputs: (1) bounds and count; (2) counts on a fine 64³ grid, from which the
//! coarsest grid of cubic chunks whose fullest chunk fits the budget is chosen; (3) points are
//! spilled into one file per chunk. Each chunk is then loaded with a halo of points from its 26
//! neighbours within a distance h of its box; neighbours, plane fits and (for MST orientation)
//! Hoppe's propagation run on chunk plus halo. A core point's neighbourhood is *exact* (the same
//! as in memory) when its search reach is shorter than its distance to the halo's outer box;
//! h starts at an eighth of the chunk side and doubles, up to the side, until every core point
//! is exact (points still inexact are counted in `ChunkStats::inexact`). Exact neighbourhoods
//! give bitwise the same normals as `estimate_oriented`, because plane fits only see the
//! canonically ordered neighbour positions.
//!
//! Orientation across chunks: each connected component of each chunk's MST is a node of a
//! graph of chunks; halo points, which are also the core points of a neighbouring chunk, vote
//! on the relative sign of the two nodes they belong to (the sum of n_here · n_there). A maximum
//! spanning forest of |vote| decides each node's flip, rooted at the node holding the highest
//! point of its component (whose normal points up, +z), as within a chunk.
//!
//! Every point carries its input's other properties through the chunk files (colours and
//! extra scalar properties, written back to the output; the input's normals when their
//! directions are kept, `keep_directions`; per-point sensor positions for
//! `Orientation::Sensors`), when all inputs share one schema; inputs with different schemas
//! keep positions only. An input property named `confidence` is replaced by ours.
//!
//! This module owns the chunk files in a private temporary folder and the chunk graph. The
//! plane fits are `fit.rs`'s, the propagation `orient.rs`'s.
//!
//! # References
//! Hugues Hoppe et al., "Surface reconstruction from unorganized points", SIGGRAPH 1992.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::estimate::NormalParams;
use super::orient::{sensor_columns, Orientation};
use super::{fit_and_orient, PointHints};
use crate::core::{Aabb, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::{self, MeshSink, DEFAULT_CHUNK};

/// Cells per axis of the counting grid; chunks are blocks of 2^L of them per axis.
const FINE: usize = 64;

/// Options of the out-of-core estimator.
#[derive(Clone, Debug, PartialEq)]
pub struct ChunkedParams {
    /// The plane fits.
    pub normals: NormalParams,
    /// How the normals are oriented.
    pub orientation: Orientation,
    /// Memory budget in bytes for one chunk with its halo (and for spill buffers).
    pub memory: u64,
    /// Where the temporary chunk folder goes (default: the system's temporary folder).
    pub workdir: Option<PathBuf>,
    /// Keep the inputs' normal directions and decide only their signs (`--normals
    /// reorient`); the inputs must have normals.
    pub keep_directions: bool,
}

/// What the estimator did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ChunkStats {
    /// Points estimated.
    pub points: u64,
    /// Chunks that hold points.
    pub chunks: usize,
    /// Most points in one chunk plus its halo.
    pub max_region: usize,
    /// Core points whose neighbourhood may differ from the in-memory one (halo too thin).
    pub inexact: u64,
    /// Nodes of the chunk graph (MST components of the chunks).
    pub nodes: usize,
    /// True when even the finest chunks exceed the budget.
    pub over_budget: bool,
    /// Points left out for a NaN or infinite coordinate.
    pub dropped: u64,
}

/// Approximate bytes per point of a chunk while it is processed (positions, grid, neighbour
/// lists, adjacency, normals, heap), without carried properties (8 bytes each, twice).
pub fn bytes_per_point(params: &NormalParams) -> u64 {
    128 + 16 * params.k as u64
}

/// The schema the estimator writes for inputs of schema `input`: positions as the input
/// stored them, float normals, the input's colours and extra properties (but an input
/// `confidence`), and a float `confidence` last.
pub fn output_schema(input: &PointSchema) -> PointSchema {
    let mut extras: Vec<(String, ScalarType)> = input
        .extras
        .iter()
        .filter(|(name, _)| name != "confidence")
        .cloned()
        .collect();
    extras.push(("confidence".into(), ScalarType::F32));
    PointSchema {
        position_type: input.position_type,
        normal_type: Some(ScalarType::F32),
        has_colors: input.has_colors,
        extras,
    }
}

/// The schema every input shares, or positions only (of the first input's type) when they
/// differ.
///
/// # Errors
/// Unreadable inputs.
pub fn common_schema(inputs: &[PathBuf]) -> Result<PointSchema> {
    let mut common: Option<PointSchema> = None;
    for path in inputs {
        let schema = io::open_points(path)?.schema().clone();
        match &common {
            None => common = Some(schema),
            Some(c) if *c == schema => {}
            Some(c) => return Ok(PointSchema::positions(c.position_type)),
        }
    }
    Ok(common.unwrap_or_default())
}

/// What each spilled point carries after its position: the input's normals (when their
/// directions are kept), colours, extras, in that order.
#[derive(Clone, Debug, PartialEq)]
struct Layout {
    normals: bool,
    colors: bool,
    extras: usize,
    /// Offsets (in the carried values) of the sensor position.
    sensors: Option<[usize; 3]>,
    /// Extra columns written to the output (all but an input `confidence`).
    kept_extras: Vec<usize>,
}

impl Layout {
    fn new(schema: &PointSchema, params: &ChunkedParams) -> Result<Layout> {
        let normals = params.keep_directions;
        if normals && !schema.has_normals() {
            return Err(Error::InvalidArgument(
                "normals to reorient, but the inputs have none (or not all the same properties)"
                    .into(),
            ));
        }
        let base = 3 * usize::from(normals) + 3 * usize::from(schema.has_colors);
        let sensors = sensor_columns(schema.extras.iter().map(|(name, _)| name.as_str()))
            .map(|c| c.map(|e| base + e));
        if params.orientation == Orientation::Sensors && sensors.is_none() {
            return Err(Error::InvalidArgument(
                "orientation toward per-point sensors, but the inputs have no sensor positions \
                 (properties sensor_x/y/z, vp_x/y/z or viewpoint_x/y/z, the same in every input)"
                    .into(),
            ));
        }
        Ok(Layout {
            normals,
            colors: schema.has_colors,
            extras: schema.extras.len(),
            sensors,
            kept_extras: (0..schema.extras.len())
                .filter(|&e| schema.extras[e].0 != "confidence")
                .collect(),
        })
    }

    /// Values carried per point.
    fn width(&self) -> usize {
        3 * usize::from(self.normals) + 3 * usize::from(self.colors) + self.extras
    }

    /// Appends point `i` of `chunk` (position, then carried values) to `row`.
    fn push(&self, chunk: &PointChunk, i: usize, row: &mut Vec<f64>) {
        row.extend_from_slice(&chunk.positions[i].to_array());
        if self.normals {
            let n = chunk.normals.get(i).copied().unwrap_or(DVec3::ZERO);
            row.extend_from_slice(&n.to_array());
        }
        if self.colors {
            let c = chunk.colors.get(i).copied().unwrap_or([0; 3]);
            row.extend(c.map(f64::from));
        }
        for column in chunk.extras.iter().take(self.extras) {
            row.push(column.get(i).copied().unwrap_or(0.0));
        }
    }

    /// Writes the carried values `values` of one point to the output `chunk`.
    fn write_back(&self, values: &[f64], chunk: &mut PointChunk) {
        let mut at = 3 * usize::from(self.normals);
        if self.colors {
            let c = |v: f64| v.clamp(0.0, 255.0) as u8;
            chunk
                .colors
                .push([c(values[at]), c(values[at + 1]), c(values[at + 2])]);
            at += 3;
        }
        for (column, &e) in chunk.extras.iter_mut().zip(&self.kept_extras) {
            column.push(values[at + e]);
        }
    }
}

/// The chunk grid: cubic cells of `side` from `min`.
#[derive(Clone, Copy, Debug)]
struct Grid {
    min: DVec3,
    bounds: Aabb,
    side: f64,
    dims: [usize; 3],
}

impl Grid {
    fn over(bounds: Aabb, cells: usize) -> Grid {
        let extent = bounds.size().max_element();
        let side = if extent > 0.0 {
            extent / cells as f64
        } else {
            1.0
        };
        let per_axis = |e: f64| ((e / side).ceil() as usize).clamp(1, cells);
        let size = bounds.size();
        Grid {
            min: bounds.min,
            bounds,
            side,
            dims: [per_axis(size.x), per_axis(size.y), per_axis(size.z)],
        }
    }

    fn coarsen(&self, level: u32) -> Grid {
        let f = 1usize << level;
        Grid {
            side: self.side * f as f64,
            dims: self.dims.map(|d| d.div_ceil(f)),
            ..*self
        }
    }

    fn coords(&self, p: DVec3) -> [usize; 3] {
        let t = (p - self.min) / self.side;
        let axis = |v: f64, d: usize| (v.max(0.0) as usize).min(d - 1);
        [
            axis(t.x, self.dims[0]),
            axis(t.y, self.dims[1]),
            axis(t.z, self.dims[2]),
        ]
    }

    fn id(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    fn cell_of(&self, p: DVec3) -> usize {
        self.id(self.coords(p))
    }

    fn unpack(&self, id: usize) -> [usize; 3] {
        [
            id % self.dims[0],
            (id / self.dims[0]) % self.dims[1],
            id / (self.dims[0] * self.dims[1]),
        ]
    }

    fn cell_box(&self, id: usize) -> Aabb {
        let c = self.unpack(id);
        let lo = self.min + DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) * self.side;
        Aabb {
            min: lo,
            max: lo + DVec3::splat(self.side),
        }
    }

    fn neighbours(&self, id: usize) -> Vec<usize> {
        let c = self.unpack(id);
        let mut out = Vec::with_capacity(26);
        for dz in -1i64..=1 {
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    if (dx, dy, dz) == (0, 0, 0) {
                        continue;
                    }
                    let n = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                    if (0..3).all(|a| n[a] >= 0 && (n[a] as usize) < self.dims[a]) {
                        out.push(self.id(n.map(|v| v as usize)));
                    }
                }
            }
        }
        out
    }
}

/// Estimates and orients normals of all points of `inputs` chunk by chunk, and writes them to
/// `sink` (created with `output_schema`), which is then finished. Output order is by chunk.
///
/// # Errors
/// Unreadable inputs, an unusable parameter, I/O errors in the temporary folder, and the
/// sink's errors. Points with a NaN or infinite coordinate are left out (and counted).
pub fn estimate_chunked(
    inputs: &[PathBuf],
    params: &ChunkedParams,
    mut sink: Box<dyn MeshSink>,
) -> Result<ChunkStats> {
    params.normals.validate()?;
    let base = params.workdir.clone().unwrap_or_else(std::env::temp_dir);
    let work = tempfile::Builder::new()
        .prefix("octosurf-normals-")
        .tempdir_in(&base)
        .map_err(|e| Error::io(&base, e))?;
    let dir = work.path();
    let layout = Layout::new(&common_schema(inputs)?, params)?;
    let (bounds, points, dropped) = input_bounds(inputs)?;
    let mut stats = ChunkStats {
        points,
        dropped,
        ..ChunkStats::default()
    };
    if points == 0 {
        sink.finish()?;
        return Ok(stats);
    }
    let fine = Grid::over(bounds, FINE);
    let counts = fine_counts(inputs, &fine)?;
    let per_point = bytes_per_point(&params.normals) + 16 * layout.width() as u64;
    let cap = (params.memory / (2 * per_point)).max(1);
    let (grid, over) = choose_grid(&fine, &counts, cap);
    stats.over_budget = over;
    let cells = spill(inputs, &grid, &layout, params.memory, dir)?;
    stats.chunks = cells.len();
    let mut nodes = NodeTable::default();
    for &cell in &cells {
        process_cell(&grid, &layout, cell, params, dir, &mut nodes, &mut stats)?;
    }
    stats.nodes = nodes.top.len();
    let flips = if params.orientation == Orientation::Mst {
        decide_flips(&cells, dir, &nodes, CORE + layout.width())?
    } else {
        vec![1.0; nodes.top.len()]
    };
    let core_width = CORE + layout.width();
    for &cell in &cells {
        let records = read_rows(&core_path(dir, cell), core_width)?;
        let mut chunk = PointChunk {
            extras: vec![Vec::new(); layout.kept_extras.len() + 1],
            ..PointChunk::default()
        };
        for r in records.chunks_exact(core_width) {
            let node = nodes.index(cell, r[7] as u32);
            chunk.positions.push(DVec3::new(r[0], r[1], r[2]));
            chunk
                .normals
                .push(DVec3::new(r[3], r[4], r[5]) * flips[node]);
            layout.write_back(&r[CORE..], &mut chunk);
            if let Some(confidence) = chunk.extras.last_mut() {
                confidence.push(r[6]);
            }
        }
        sink.write_vertices(&chunk)?;
    }
    sink.finish()?;
    Ok(stats)
}

/// Estimates normals of `inputs` out of core and writes the cloud with normals and
/// `confidence` to `output` (format by extension, written to a temporary name and renamed
/// when complete), with the inputs' other properties when they share a schema
/// (`common_schema`, `output_schema`). This is the entry point
/// for stages that need a cloud with normals: they estimate into a file in their work folder
/// and stream it back with `io::open_points`.
///
/// # Errors
/// As `estimate_chunked`, plus an unknown output extension.
pub fn estimate_to_file(
    inputs: &[PathBuf],
    params: &ChunkedParams,
    output: &Path,
    options: &io::WriteOptions,
) -> Result<ChunkStats> {
    let input_schema = common_schema(inputs)?;
    let sink = io::create_sink(output, &output_schema(&input_schema), options)?;
    estimate_chunked(inputs, params, sink)
}

/// Streams every input once: the box of all finite positions, their number and the number
/// of points with a non-finite coordinate (which every later pass skips).
fn input_bounds(inputs: &[PathBuf]) -> Result<(Aabb, u64, u64)> {
    let mut bounds = Aabb::EMPTY;
    let (mut count, mut dropped) = (0u64, 0u64);
    for_each_chunk(inputs, |_, chunk| {
        for p in &chunk.positions {
            if p.is_finite() {
                bounds.include(*p);
                count += 1;
            } else {
                dropped += 1;
            }
        }
        Ok(())
    })?;
    Ok((bounds, count, dropped))
}

fn for_each_chunk(
    inputs: &[PathBuf],
    mut f: impl FnMut(&Path, &PointChunk) -> Result<()>,
) -> Result<()> {
    for path in inputs {
        let mut source = io::open_points(path)?;
        let mut chunk = PointChunk::for_schema(source.schema());
        while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
            f(path, &chunk)?;
        }
    }
    Ok(())
}

fn fine_counts(inputs: &[PathBuf], fine: &Grid) -> Result<Vec<u64>> {
    let mut counts = vec![0u64; fine.dims.iter().product()];
    for_each_chunk(inputs, |_, chunk| {
        for p in chunk.positions.iter().filter(|p| p.is_finite()) {
            counts[fine.cell_of(*p)] += 1;
        }
        Ok(())
    })?;
    Ok(counts)
}

/// The coarsest chunk grid whose fullest chunk holds at most `cap` points; the finest grid
/// (and `true`) when none does.
fn choose_grid(fine: &Grid, counts: &[u64], cap: u64) -> (Grid, bool) {
    for level in (0..=FINE.trailing_zeros()).rev() {
        let coarse = fine.coarsen(level);
        let mut per_cell: HashMap<usize, u64> = HashMap::new();
        for (id, &n) in counts.iter().enumerate() {
            if n > 0 {
                let c = fine.unpack(id).map(|v| v >> level);
                *per_cell.entry(coarse.id(c)).or_default() += n;
            }
        }
        if per_cell.values().all(|&n| n <= cap) {
            return (coarse, false);
        }
    }
    (*fine, true)
}

fn cell_path(dir: &Path, cell: usize) -> PathBuf {
    dir.join(format!("points-{cell}.bin"))
}

fn core_path(dir: &Path, cell: usize) -> PathBuf {
    dir.join(format!("core-{cell}.bin"))
}

fn votes_path(dir: &Path, cell: usize) -> PathBuf {
    dir.join(format!("votes-{cell}.bin"))
}

/// Values in front of the carried ones in a core record: position, normal, confidence,
/// component.
const CORE: usize = 8;

/// Values of a vote record: core index there, chunk and component here, normal here.
const VOTE: usize = 6;

/// Appends values (records back to back) to `path`.
fn append_rows(path: &Path, values: &[f64]) -> Result<()> {
    let mut file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let mut bytes = Vec::with_capacity(values.len() * 8);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    file.write_all(&bytes).map_err(|e| Error::io(path, e))
}

/// Reads all values of `path` (whole records of `width` values); a missing file has none.
fn read_rows(path: &Path, width: usize) -> Result<Vec<f64>> {
    let mut bytes = Vec::new();
    match fs::File::open(path) {
        Ok(mut file) => {
            file.read_to_end(&mut bytes)
                .map_err(|e| Error::io(path, e))?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(path, e)),
    }
    let whole = bytes.len() / (8 * width.max(1)) * 8 * width.max(1);
    Ok(bytes[..whole]
        .chunks_exact(8)
        .map(|b| {
            let mut word = [0u8; 8];
            word.copy_from_slice(b);
            f64::from_le_bytes(word)
        })
        .collect())
}

/// Spills every point (position and carried values) into its chunk's file, buffering up to
/// half the budget. Returns the occupied chunks in increasing order.
fn spill(
    inputs: &[PathBuf],
    grid: &Grid,
    layout: &Layout,
    memory: u64,
    dir: &Path,
) -> Result<Vec<usize>> {
    let width = 3 + layout.width();
    let limit = (memory / 2 / (8 * width as u64)).max(1024) as usize;
    let mut buffers: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    let mut buffered = 0usize;
    let mut occupied = std::collections::BTreeSet::new();
    let flush = |buffers: &mut BTreeMap<usize, Vec<f64>>| -> Result<()> {
        for (cell, points) in buffers.iter_mut() {
            append_rows(&cell_path(dir, *cell), points)?;
            points.clear();
        }
        buffers.clear();
        Ok(())
    };
    for_each_chunk(inputs, |_, chunk| {
        for (i, p) in chunk.positions.iter().enumerate() {
            if !p.is_finite() {
                continue;
            }
            let cell = grid.cell_of(*p);
            occupied.insert(cell);
            layout.push(chunk, i, buffers.entry(cell).or_default());
            buffered += 1;
        }
        if buffered >= limit {
            flush(&mut buffers)?;
            buffered = 0;
        }
        Ok(())
    })?;
    flush(&mut buffers)?;
    Ok(occupied.into_iter().collect())
}

/// Graph nodes: one per (chunk, MST component), numbered in processing order, with the
/// height of the highest core point of each.
#[derive(Default)]
struct NodeTable {
    first: HashMap<usize, usize>,
    top: Vec<f64>,
}

impl NodeTable {
    fn index(&self, cell: usize, component: u32) -> usize {
        self.first.get(&cell).copied().unwrap_or(0) + component as usize
    }
}

/// A chunk with its halo: positions (core first), their carried values (`Layout::width` per
/// point) and, for halo points, where they are core.
struct Region {
    positions: Vec<DVec3>,
    carried: Vec<f64>,
    core: usize,
    owners: Vec<(usize, usize)>,
    outer: Aabb,
}

impl Region {
    /// Three carried values starting at `offset` of every point, as vectors.
    fn column(&self, layout: &Layout, offset: usize) -> Vec<DVec3> {
        let width = layout.width();
        (0..self.positions.len())
            .map(|i| {
                let v = &self.carried[i * width + offset..i * width + offset + 3];
                DVec3::new(v[0], v[1], v[2])
            })
            .collect()
    }
}

fn load_region(grid: &Grid, layout: &Layout, cell: usize, halo: f64, dir: &Path) -> Result<Region> {
    let width = 3 + layout.width();
    let mut region = Region {
        positions: Vec::new(),
        carried: Vec::new(),
        core: 0,
        owners: Vec::new(),
        outer: Aabb::EMPTY,
    };
    for row in read_rows(&cell_path(dir, cell), width)?.chunks_exact(width) {
        region.positions.push(DVec3::new(row[0], row[1], row[2]));
        region.carried.extend_from_slice(&row[3..]);
    }
    region.core = region.positions.len();
    let cell_box = grid.cell_box(cell);
    region.outer = Aabb {
        min: cell_box.min - DVec3::splat(halo),
        max: cell_box.max + DVec3::splat(halo),
    };
    for other in grid.neighbours(cell) {
        let rows = read_rows(&cell_path(dir, other), width)?;
        for (index, row) in rows.chunks_exact(width).enumerate() {
            let p = DVec3::new(row[0], row[1], row[2]);
            if p.cmpge(region.outer.min).all() && p.cmple(region.outer.max).all() {
                region.positions.push(p);
                region.carried.extend_from_slice(&row[3..]);
                region.owners.push((other, index));
            }
        }
    }
    Ok(region)
}

/// Distance from `p` to the faces of `outer` beyond which the cloud may hold points.
fn room(p: DVec3, outer: &Aabb, data: &Aabb) -> f64 {
    let mut d = f64::INFINITY;
    for a in 0..3 {
        if outer.min[a] > data.min[a] {
            d = d.min(p[a] - outer.min[a]);
        }
        if outer.max[a] < data.max[a] {
            d = d.min(outer.max[a] - p[a]);
        }
    }
    d
}

fn process_cell(
    grid: &Grid,
    layout: &Layout,
    cell: usize,
    params: &ChunkedParams,
    dir: &Path,
    nodes: &mut NodeTable,
    stats: &mut ChunkStats,
) -> Result<()> {
    let mut halo = grid.side / 8.0;
    let (region, fitted) = loop {
        let region = load_region(grid, layout, cell, halo, dir)?;
        let directions = layout.normals.then(|| region.column(layout, 0));
        let sensors = layout.sensors.map(|[x, _, _]| region.column(layout, x));
        let hints = PointHints {
            directions: directions.as_deref(),
            sensors: sensors.as_deref(),
        };
        let fitted = fit_and_orient(
            &region.positions,
            hints,
            &params.normals,
            &params.orientation,
        )?;
        let inexact = (0..region.core)
            .filter(|&i| fitted.reach[i] >= room(region.positions[i], &region.outer, &grid.bounds))
            .count() as u64;
        if inexact == 0 || halo >= grid.side {
            stats.inexact += inexact;
            break (region, fitted);
        }
        halo = (2.0 * halo).min(grid.side);
    };
    stats.max_region = stats.max_region.max(region.positions.len());
    let (estimate, components) = (fitted.estimate, fitted.components);
    let count = components.iter().max().map_or(1, |m| *m as usize + 1);
    nodes.first.insert(cell, nodes.top.len());
    let mut top = vec![f64::NEG_INFINITY; count];
    let width = layout.width();
    let mut core = Vec::with_capacity(region.core * (CORE + width));
    let core_points = region.positions[..region.core]
        .iter()
        .zip(&estimate.normals)
        .zip(&estimate.confidence)
        .zip(&components)
        .zip(
            region
                .carried
                .chunks_exact(width.max(1))
                .chain(std::iter::repeat(&[][..])),
        );
    for ((((p, n), confidence), &c), carried) in core_points {
        top[c as usize] = top[c as usize].max(p.z);
        core.extend_from_slice(&[p.x, p.y, p.z, n.x, n.y, n.z, *confidence, f64::from(c)]);
        core.extend_from_slice(&carried[..width.min(carried.len())]);
    }
    nodes.top.extend(top);
    append_rows(&core_path(dir, cell), &core)?;
    if params.orientation == Orientation::Mst {
        let mut votes: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
        for (h, &(owner, index)) in region.owners.iter().enumerate() {
            let i = region.core + h;
            let n = estimate.normals[i];
            votes.entry(owner).or_default().extend_from_slice(&[
                index as f64,
                cell as f64,
                f64::from(components[i]),
                n.x,
                n.y,
                n.z,
            ]);
        }
        for (owner, records) in votes {
            append_rows(&votes_path(dir, owner), &records)?;
        }
    }
    Ok(())
}

/// Sums the halo votes into signed edge weights between nodes, takes a maximum spanning forest
/// of |weight| and propagates flips from each tree's highest node.
fn decide_flips(
    cells: &[usize],
    dir: &Path,
    nodes: &NodeTable,
    core_width: usize,
) -> Result<Vec<f64>> {
    let mut weights: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    for &cell in cells {
        let core = read_rows(&core_path(dir, cell), core_width)?;
        for vote in read_rows(&votes_path(dir, cell), VOTE)?.chunks_exact(VOTE) {
            let at = vote[0] as usize * core_width;
            let Some(mine) = core.get(at..at + CORE) else {
                continue;
            };
            let here = nodes.index(cell, mine[7] as u32);
            let there = nodes.index(vote[1] as usize, vote[2] as u32);
            let agreement =
                DVec3::new(mine[3], mine[4], mine[5]).dot(DVec3::new(vote[3], vote[4], vote[5]));
            let key = (here.min(there), here.max(there));
            *weights.entry(key).or_default() += agreement;
        }
    }
    let mut edges: Vec<((usize, usize), f64)> =
        weights.into_iter().filter(|(_, w)| *w != 0.0).collect();
    edges.sort_by(|a, b| b.1.abs().total_cmp(&a.1.abs()).then(a.0.cmp(&b.0)));
    let n = nodes.top.len();
    let mut parent: Vec<usize> = (0..n).collect();
    let mut tree: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for ((a, b), w) in edges {
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        if ra != rb {
            parent[ra] = rb;
            let sign = if w > 0.0 { 1.0 } else { -1.0 };
            tree[a].push((b, sign));
            tree[b].push((a, sign));
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| nodes.top[b].total_cmp(&nodes.top[a]).then(a.cmp(&b)));
    let mut flips = vec![0.0f64; n];
    for root in order {
        if flips[root] != 0.0 {
            continue;
        }
        flips[root] = 1.0;
        let mut stack = vec![root];
        while let Some(a) = stack.pop() {
            for &(b, sign) in &tree[a] {
                if flips[b] == 0.0 {
                    flips[b] = flips[a] * sign;
                    stack.push(b);
                }
            }
        }
    }
    Ok(flips)
}

fn find(parent: &mut [usize], mut a: usize) -> usize {
    while parent[a] != a {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    a
}
