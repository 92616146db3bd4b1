//! LAS and LAZ airborne-LiDAR point clouds, through the `las` crate (with `laz` for the
//! compressed variant).
//!
//! Reading streams points in chunks with the crate's `fill_points`. The crate's reader is not
//! `Send`, so it lives on a worker thread of its own that the `LasReader` asks for one chunk at
//! a time (this also overlaps decompression with the caller's work). Positions are `f64` with
//! the file's scale and offset applied. Colours (16-bit in LAS) become 8-bit by keeping the
//! high byte, when the point format has them. Extras: `intensity` (`U16`), `classification`
//! (`U8`), `return_number` (`U8`) and, when the format has it, `gps_time` (`F64`).
//!
//! Writing spools the points beside the target, then writes the file at `finish` when the
//! extent is known: LAS 1.2, point format 0 (1 with `gps_time`, 2 with colours, 3 with both),
//! LAZ-compressed when the target ends in `.laz`. Coordinates are stored as 32-bit integers:
//! the offset is the centre of the extent rounded to whole units and the scale is 0.001
//! (millimetres for metric data), multiplied by 10 until the extent fits in 32 bits. A round
//! trip is therefore exact only to half the scale. Colours are widened as `c × 257`; extras
//! other than the four above, and normals, are dropped; `return_number` is clamped to 0..=5
//! (LAS 1.2 counts points by return for returns 1 to 5) and `classification` to 0..=31 (the
//! legacy formats' 5 bits), with 12 written as the overlap flag. Faces are dropped.
//!
//! Known limit of the `laz` crate: in builds with overflow checks (debug), compressing GPS
//! times whose bit patterns differ by more than `i64` can hold (times of mixed sign) panics
//! inside the crate, which relies on wrapping arithmetic; release builds are unaffected.
//!
//! This module adapts the crate to octosurf's traits; it does not parse LAS bytes itself.

use std::fs::{File, OpenOptions};
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;

use glam::DVec3;

use crate::core::{Aabb, FaceList, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::atomic::{spool_beside, AtomicFile};
use crate::io::xyz::check_chunk;
use crate::io::{ElementInfo, MeshSink, PointSource, SourceInfo, WriteOptions};

/// What the worker reports once the header is read.
struct Opened {
    schema: PointSchema,
    total: u64,
    info: SourceInfo,
}

/// A request to the worker: fill this chunk with up to this many points.
type Request = (PointChunk, usize);

/// A LAS or LAZ file being streamed.
pub struct LasReader {
    schema: PointSchema,
    total: u64,
    read: u64,
    info: SourceInfo,
    path: PathBuf,
    requests: Option<SyncSender<Request>>,
    replies: Receiver<Result<PointChunk>>,
    worker: Option<JoinHandle<()>>,
}

fn las_error(path: &Path, e: las::Error) -> Error {
    Error::format(path, e.to_string())
}

/// The most bytes of point records read at once.
const FILL_BYTES: u64 = 4 << 20;

/// The smallest LAS header (versions 1.0 to 1.2).
const SMALLEST_HEADER: u64 = 227;

/// What is wrong with a file whose LAS header does not read: too short to be LAS (an empty
/// file says so rather than "failed to fill whole buffer"), or the crate's reason.
fn header_error(path: &Path, size: u64, e: las::Error) -> Error {
    let what = if path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("laz"))
    {
        "LAZ"
    } else {
        "LAS"
    };
    if size < SMALLEST_HEADER {
        let found = if size == 0 {
            "the file is empty".to_string()
        } else {
            format!("the file has {size} bytes")
        };
        return Error::format(
            path,
            format!(
                "not a {what} file: {found}, and a {what} header takes at least {SMALLEST_HEADER} bytes"
            ),
        );
    }
    Error::format(path, format!("not a valid {what} file: {e}"))
}

impl LasReader {
    /// Opens `path` (LAS or LAZ) and reads its header.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be opened; `Error::Format` with the crate's message
    /// when the header is not valid LAS.
    pub fn open(path: &Path) -> Result<Self> {
        let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
        check_laz_structure(path, &mut file)?;
        let (opened_tx, opened_rx) = mpsc::sync_channel::<Result<Opened>>(1);
        let (request_tx, request_rx) = mpsc::sync_channel::<Request>(1);
        let (reply_tx, reply_rx) = mpsc::sync_channel::<Result<PointChunk>>(1);
        let worker_path = path.to_path_buf();
        let worker = std::thread::Builder::new()
            .name("las-reader".into())
            .spawn(move || serve(worker_path, file, opened_tx, request_rx, reply_tx))
            .map_err(|e| Error::io(path, e))?;
        let opened = opened_rx
            .recv()
            .map_err(|_| Error::format(path, "the LAS reader thread stopped"))??;
        Ok(LasReader {
            schema: opened.schema,
            total: opened.total,
            read: 0,
            info: opened.info,
            path: path.to_path_buf(),
            requests: Some(request_tx),
            replies: reply_rx,
            worker: Some(worker),
        })
    }
}

/// Refuses the LAZ files the `laz` crate would panic or run away on, before it sees them:
/// a `laszip encoded` record that lists no items (the crate expects at least one), and a
/// chunk table that claims more chunks than the file has bytes (the crate reserves 16
/// bytes a chunk, 64 GiB for a corrupt count, and decodes them one by one). The table is
/// found as the crate finds it: the 8 bytes at the start of the point data give its
/// offset, or, when they do not point past themselves, the file's last 8 bytes do; it
/// starts with a version and a count (u32 each). Files without compressed points, and
/// structures that cannot be found, are left to the crate. Leaves the file at its start.
fn check_laz_structure(path: &Path, file: &mut File) -> Result<()> {
    use std::io::{Seek, SeekFrom};
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut bytes = LazBytes { file, size };
    let outcome = bytes.check(path);
    bytes
        .file
        .seek(SeekFrom::Start(0))
        .map_err(|e| Error::io(path, e))?;
    outcome
}

/// Little-endian reads at offsets of a file of `size` bytes; `None` past its end.
struct LazBytes<'a> {
    file: &'a mut File,
    size: u64,
}

impl LazBytes<'_> {
    fn read<const N: usize>(&mut self, at: u64) -> Option<[u8; N]> {
        use std::io::{Read, Seek, SeekFrom};
        if at.checked_add(N as u64)? > self.size {
            return None;
        }
        let mut word = [0u8; N];
        self.file.seek(SeekFrom::Start(at)).ok()?;
        self.file.read_exact(&mut word).ok()?;
        Some(word)
    }
    fn u16(&mut self, at: u64) -> Option<u64> {
        self.read::<2>(at).map(|b| u64::from(u16::from_le_bytes(b)))
    }
    fn u32(&mut self, at: u64) -> Option<u64> {
        self.read::<4>(at).map(|b| u64::from(u32::from_le_bytes(b)))
    }
    fn u64(&mut self, at: u64) -> Option<u64> {
        self.read::<8>(at).map(u64::from_le_bytes)
    }

    fn check(&mut self, path: &Path) -> Result<()> {
        let corrupt = |message: String| Err(Error::format(path, format!("corrupt LAZ: {message}")));
        let (Some(header_size), Some(data_start), Some(vlrs), Some(format)) = (
            self.u16(94),
            self.u32(96),
            self.u32(100),
            self.read::<1>(104),
        ) else {
            return Ok(());
        };
        if format[0] & 0xc0 == 0 {
            return Ok(());
        }
        let record_length = self.u16(105).unwrap_or(0);
        match self.laszip_items(header_size, vlrs) {
            Some((0, _)) => return corrupt("its laszip record lists no compressed items".into()),
            Some((_, sizes)) if sizes != record_length => {
                return corrupt(format!(
                    "its laszip record's items take {sizes} bytes a point, its header's points \
                     {record_length}"
                ))
            }
            _ => {}
        }
        let past_start = |t: u64| t > data_start && i64::try_from(t).is_ok();
        let size = self.size;
        let table = self
            .u64(data_start)
            .filter(|&t| past_start(t))
            .or_else(|| self.u64(size.saturating_sub(8)).filter(|&t| past_start(t)));
        match table.and_then(|t| self.u32(t.saturating_add(4))) {
            Some(chunks) if chunks > size => corrupt(format!(
                "its chunk table claims {chunks} chunks, more than the file's {size} bytes can hold"
            )),
            _ => Ok(()),
        }
    }

    /// The item count of the `laszip encoded` record (id 22204) among the `vlrs` records
    /// after the header and the bytes a point its items take, if there is such a record.
    /// The record holds 32 bytes of settings, the count (u16) and per item its type, size
    /// and version (u16 each).
    fn laszip_items(&mut self, header_size: u64, vlrs: u64) -> Option<(u64, u64)> {
        let mut at = header_size;
        for _ in 0..vlrs.min(self.size / 54) {
            let user = self.read::<16>(at + 2)?;
            let record = self.u16(at + 18)?;
            let length = self.u16(at + 20)?;
            if user.starts_with(b"laszip encoded") && record == 22204 {
                let items = self.u16(at + 54 + 32)?;
                let mut sizes = 0;
                for item in 0..items {
                    sizes += self.u16(at + 54 + 34 + 6 * item + 2)?;
                }
                return Some((items, sizes));
            }
            at += 54 + length;
        }
        None
    }
}

/// The worker: opens the crate's reader, reports the header, then answers chunk requests
/// until the `LasReader` is dropped.
fn serve(
    path: PathBuf,
    file: File,
    opened: SyncSender<Result<Opened>>,
    requests: Receiver<Request>,
    replies: SyncSender<Result<PointChunk>>,
) {
    let size = file.metadata().map_or(0, |m| m.len());
    let mut reader = match las::Reader::new(BufReader::with_capacity(1 << 16, file)) {
        Ok(r) => r,
        Err(e) => {
            let _ = opened.send(Err(header_error(&path, size, e)));
            return;
        }
    };
    let header = reader.header();
    let format = *header.point_format();
    let schema = PointSchema {
        position_type: ScalarType::F64,
        normal_type: None,
        has_colors: format.has_color,
        extras: extras_for(format.has_gps_time),
    };
    let info = header_info(header, &schema, &path);
    let total = header.number_of_points();
    if opened
        .send(Ok(Opened {
            schema: schema.clone(),
            total,
            info,
        }))
        .is_err()
    {
        return;
    }
    // The crate sizes its buffer as points × record length (up to 65535 bytes a record):
    // fill at most FILL_BYTES of records at a time, whatever the header claims.
    let record = u64::from(format.len()).max(1);
    let per_fill = (FILL_BYTES / record).max(1);
    let mut data = las::PointDataBuilder::new().for_header(header).build();
    while let Ok((mut chunk, max)) = requests.recv() {
        let result = reader
            .fill_points((max as u64).min(per_fill), &mut data)
            .map_err(|e| las_error(&path, e))
            .map(|_| {
                fill_chunk(&data, &schema, &mut chunk);
                chunk
            });
        if replies.send(result).is_err() {
            return;
        }
    }
}

fn extras_for(gps_time: bool) -> Vec<(String, ScalarType)> {
    let mut extras = vec![
        ("intensity".to_string(), ScalarType::U16),
        ("classification".to_string(), ScalarType::U8),
        ("return_number".to_string(), ScalarType::U8),
    ];
    if gps_time {
        extras.push(("gps_time".to_string(), ScalarType::F64));
    }
    extras
}

fn header_info(header: &las::Header, schema: &PointSchema, path: &Path) -> SourceInfo {
    let format = header.point_format();
    let mut properties: Vec<String> = ["x", "y", "z"].map(|a| format!("double {a}")).into();
    if schema.has_colors {
        properties.extend(["red", "green", "blue"].map(|a| format!("uchar {a}")));
    }
    properties.extend(
        schema
            .extras
            .iter()
            .map(|(n, t)| format!("{} {n}", t.ply_name())),
    );
    let t = header.transforms();
    let laz = format.is_compressed
        || path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
    SourceInfo {
        format: if laz { "LAZ" } else { "LAS" }.into(),
        encoding: if format.is_compressed {
            "laszip"
        } else {
            "binary_little_endian"
        }
        .into(),
        elements: vec![ElementInfo {
            name: "point".into(),
            count: header.number_of_points(),
            properties,
        }],
        comments: vec![
            format!("LAS {}, {}", header.version(), format),
            format!(
                "scale {} {} {}, offset {} {} {}",
                t.x.scale, t.y.scale, t.z.scale, t.x.offset, t.y.offset, t.z.offset
            ),
            format!("software {:?}", header.generating_software()),
        ],
    }
}

/// Converts the crate's point data into a chunk of `schema`.
fn fill_chunk(data: &las::PointData, schema: &PointSchema, chunk: &mut PointChunk) {
    chunk.clear();
    if chunk.extras.len() != schema.extras.len() {
        *chunk = PointChunk::for_schema(schema);
    }
    chunk.positions.extend(
        data.x()
            .zip(data.y())
            .zip(data.z())
            .map(|((x, y), z)| DVec3::new(x, y, z)),
    );
    if let Some(rgb) = data.rgb() {
        chunk
            .colors
            .extend(rgb.map(|(r, g, b)| [(r >> 8) as u8, (g >> 8) as u8, (b >> 8) as u8]));
    }
    chunk.extras[0].extend(data.intensity().map(f64::from));
    chunk.extras[1].extend(data.classification().map(f64::from));
    chunk.extras[2].extend(data.return_number().map(f64::from));
    if let (Some(gps), Some(column)) = (data.gps_time(), chunk.extras.get_mut(3)) {
        column.extend(gps);
    }
}

impl PointSource for LasReader {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        Some(self.total)
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        chunk.clear();
        // Bounded, so that a header's claimed count never sizes a buffer on its own.
        let n = (self.total - self.read).min(max.min(1 << 20) as u64) as usize;
        if n == 0 {
            return Ok(0);
        }
        let stopped = || Error::format(&self.path, "the LAS reader thread stopped");
        let requests = self.requests.as_ref().ok_or_else(stopped)?;
        requests
            .send((std::mem::take(chunk), n))
            .map_err(|_| stopped())?;
        *chunk = self.replies.recv().map_err(|_| stopped())??;
        if chunk.is_empty() {
            return Err(Error::element(
                &self.path,
                "point",
                self.read,
                format!(
                    "the file ends before the {} points its header declares",
                    self.total
                ),
            ));
        }
        self.read += chunk.len() as u64;
        Ok(chunk.len())
    }

    fn info(&self) -> SourceInfo {
        self.info.clone()
    }
}

impl Drop for LasReader {
    fn drop(&mut self) {
        // Closing the request channel ends the worker's loop.
        self.requests = None;
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// Bytes per spooled point: position (3 × f64), colour (3 × u8), intensity (u16),
/// classification (u8), return number (u8), GPS time (f64).
const SPOOL_RECORD: usize = 24 + 3 + 2 + 1 + 1 + 8;

/// Which schema extras the writer keeps.
#[derive(Clone, Copy, Debug, Default)]
struct ExtraColumns {
    intensity: Option<usize>,
    classification: Option<usize>,
    return_number: Option<usize>,
    gps_time: Option<usize>,
}

impl ExtraColumns {
    fn new(schema: &PointSchema) -> Self {
        let find = |name: &str| schema.extras.iter().position(|(n, _)| n == name);
        ExtraColumns {
            intensity: find("intensity"),
            classification: find("classification"),
            return_number: find("return_number"),
            gps_time: find("gps_time"),
        }
    }
}

/// Writes a LAS (or, for `.laz`, LAZ) file; points are spooled and written at `finish`.
pub struct LasWriter {
    file: AtomicFile,
    schema: PointSchema,
    extras: ExtraColumns,
    compressed: bool,
    spool: BufWriter<File>,
    bounds: Aabb,
    count: u64,
    record: Vec<u8>,
}

impl LasWriter {
    /// Starts writing `path`; LAZ-compressed when its extension is `.laz`.
    ///
    /// # Errors
    /// `Error::Io` when the temporary or spool file cannot be created.
    pub fn create(path: &Path, schema: &PointSchema, _options: &WriteOptions) -> Result<Self> {
        let compressed = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
        Ok(LasWriter {
            file: AtomicFile::create(path)?,
            schema: schema.clone(),
            extras: ExtraColumns::new(schema),
            compressed,
            spool: spool_beside(path)?,
            bounds: Aabb::EMPTY,
            count: 0,
            record: Vec::with_capacity(SPOOL_RECORD),
        })
    }

    fn point_format(&self) -> Result<las::point::Format> {
        let number = match (self.schema.has_colors, self.extras.gps_time.is_some()) {
            (false, false) => 0,
            (false, true) => 1,
            (true, false) => 2,
            (true, true) => 3,
        };
        let mut format =
            las::point::Format::new(number).map_err(|e| las_error(self.file.target(), e))?;
        format.is_compressed = self.compressed;
        Ok(format)
    }
}

/// The scale and offset for one axis spanning `min..=max` (see the module docs).
pub fn axis_transform(min: f64, max: f64) -> (f64, f64) {
    if !(min.is_finite() && max.is_finite()) || min > max {
        return (0.001, 0.0);
    }
    let offset = ((min + max) / 2.0).round();
    let reach = (max - offset).max(offset - min);
    let mut scale = 0.001;
    while reach / scale >= f64::from(i32::MAX) - 1.0 {
        scale *= 10.0;
    }
    (scale, offset)
}

impl MeshSink for LasWriter {
    fn write_vertices(&mut self, vertices: &PointChunk) -> Result<()> {
        check_chunk(self.file.target(), &self.schema, vertices)?;
        let extra = |column: Option<usize>, i: usize| column.map_or(0.0, |c| vertices.extras[c][i]);
        for (i, &p) in vertices.positions.iter().enumerate() {
            if !p.is_finite() {
                return Err(Error::element(
                    self.file.target(),
                    "point",
                    self.count + i as u64,
                    format!("position {p} is not finite; LAS cannot store it"),
                ));
            }
            self.bounds.include(p);
            self.record.clear();
            for v in p.to_array() {
                self.record.extend_from_slice(&v.to_le_bytes());
            }
            let color = vertices.colors.get(i).copied().unwrap_or_default();
            self.record.extend_from_slice(&color);
            let intensity = extra(self.extras.intensity, i).clamp(0.0, 65535.0) as u16;
            self.record.extend_from_slice(&intensity.to_le_bytes());
            self.record
                .push(extra(self.extras.classification, i).clamp(0.0, 31.0) as u8);
            self.record
                .push(extra(self.extras.return_number, i).clamp(0.0, 5.0) as u8);
            self.record
                .extend_from_slice(&extra(self.extras.gps_time, i).to_le_bytes());
            self.spool
                .write_all(&self.record)
                .map_err(|e| Error::io(self.file.temp_path(), e))?;
        }
        self.count += vertices.len() as u64;
        Ok(())
    }

    fn write_faces(&mut self, _faces: &FaceList) -> Result<()> {
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<()> {
        let format = self.point_format()?;
        let LasWriter {
            file,
            spool,
            bounds,
            count,
            ..
        } = *self;
        let target = file.target().to_path_buf();
        let temp = file.temp_path().to_path_buf();
        let axis = |a: usize| {
            let (scale, offset) = axis_transform(bounds.min[a], bounds.max[a]);
            las::Transform { scale, offset }
        };
        let mut builder = las::Builder::from((1, 2));
        builder.point_format = format;
        builder.transforms = las::Vector {
            x: axis(0),
            y: axis(1),
            z: axis(2),
        };
        builder.generating_software = "octosurf".into();
        let header = builder.into_header().map_err(|e| las_error(&target, e))?;

        // The crate needs an owned, seekable writer: a second handle on the temporary file.
        let handle = OpenOptions::new()
            .write(true)
            .open(&temp)
            .map_err(|e| Error::io(&temp, e))?;
        let mut writer = las::Writer::new(BufWriter::with_capacity(1 << 20, handle), header)
            .map_err(|e| las_error(&target, e))?;
        let mut spool = spool
            .into_inner()
            .map_err(|e| Error::io(&temp, e.into_error()))?;
        std::io::Seek::rewind(&mut spool).map_err(|e| Error::io(&temp, e))?;
        let mut spool = BufReader::with_capacity(1 << 20, spool);
        if let Err(e) = copy_spooled(&mut spool, &mut writer, &format, count, &temp, &target) {
            // The crate's writer panics when dropped unclosed after a failure: leak it instead
            // (the error path only; the temporary file is removed with `file`).
            std::mem::forget(writer);
            return Err(e);
        }
        let inner = writer.into_inner().map_err(|e| las_error(&target, e))?;
        let handle = inner
            .into_inner()
            .map_err(|e| Error::io(&temp, e.into_error()))?;
        handle.sync_all().map_err(|e| Error::io(&temp, e))?;
        drop(handle);
        file.commit()
    }
}

/// Streams `count` spooled records into the crate's writer and closes it.
fn copy_spooled(
    spool: &mut impl Read,
    writer: &mut las::Writer<BufWriter<File>>,
    format: &las::point::Format,
    count: u64,
    temp: &Path,
    target: &Path,
) -> Result<()> {
    let mut record = [0u8; SPOOL_RECORD];
    for _ in 0..count {
        spool
            .read_exact(&mut record)
            .map_err(|e| Error::io(temp, e))?;
        writer
            .write_point(spooled_point(&record, format))
            .map_err(|e| las_error(target, e))?;
    }
    writer.close().map_err(|e| las_error(target, e))
}

/// Rebuilds a crate point from a spooled record.
fn spooled_point(record: &[u8; SPOOL_RECORD], format: &las::point::Format) -> las::Point {
    let f64_at = |at: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&record[at..at + 8]);
        f64::from_le_bytes(b)
    };
    let widen = |c: u8| u16::from(c) * 257;
    let class = record[29];
    let return_number = record[30];
    las::Point {
        x: f64_at(0),
        y: f64_at(8),
        z: f64_at(16),
        color: format.has_color.then(|| las::Color {
            red: widen(record[24]),
            green: widen(record[25]),
            blue: widen(record[26]),
        }),
        intensity: u16::from_le_bytes([record[27], record[28]]),
        classification: las::point::Classification::new(class)
            .unwrap_or(las::point::Classification::Unclassified),
        is_overlap: class == 12,
        return_number,
        number_of_returns: return_number,
        gps_time: format.has_gps_time.then(|| f64_at(31)),
        ..las::Point::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transform_fits_the_extent_in_32_bits() {
        assert_eq!(axis_transform(0.2, 10.7), (0.001, 5.0));
        let (scale, offset) = axis_transform(-1e8, 1e8);
        assert_eq!(offset, 0.0);
        assert!(1e8 / scale < f64::from(i32::MAX));
        assert!(scale <= 0.1 + 1e-12, "{scale}");
    }
}
