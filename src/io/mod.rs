//! Streaming point and mesh I/O: the `PointSource`, `MeshSource` and `MeshSink` traits, format
//! detection by extension, and the readers and writers of every supported format.
//!
//! No reader loads a whole file: sources hand out bounded chunks, sinks accept chunks and
//! write (or spool) them as they come. Outputs are written to a temporary file beside the
//! target and renamed into place only when complete (`atomic::AtomicFile`).
//!
//! This module owns file formats. It knows nothing of octrees, solvers or meshing.

pub(crate) mod atomic;
pub mod las;
pub(crate) mod lzf;
pub mod obj;
pub mod off;
pub mod pcd;
pub mod ply;
pub mod xyz;

pub use atomic::{resolve_link, stop_writing, AtomicFile};
pub use las::{LasReader, LasWriter};
pub use obj::{ObjReader, ObjWriter};
pub use off::{OffReader, OffWriter};
pub use pcd::{PcdEncoding, PcdReader, PcdWriter};
pub use ply::{PlyReader, PlyWriter};
pub use xyz::{XyzReader, XyzWriter};

use std::path::Path;

use serde::Serialize;

use crate::core::{Aabb, FaceList, PointChunk, PointSchema, PolyMesh};
use crate::error::{Error, Result};

/// Number of points a reader hands out per chunk unless asked otherwise.
pub const DEFAULT_CHUNK: usize = 1 << 16;

/// A stream of points read in chunks.
///
/// # Errors
/// `read_chunk` fails when the file's body is malformed or truncated; the error names the
/// file and the element (and line, for text formats) where it went wrong.
pub trait PointSource: Send {
    /// What each point carries.
    fn schema(&self) -> &PointSchema;

    /// Total number of points, when the header says so.
    fn point_count(&self) -> Option<u64>;

    /// Clears `chunk` and fills it with up to `max` points. Returns how many; 0 at the end.
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize>;

    /// Moves past the next `count` points without handing them out; returns how many it
    /// moved past (fewer only at the end). Reads and drops them, unless the format can seek
    /// past them (a binary PLY body of fixed-size vertices).
    ///
    /// # Errors
    /// As [`PointSource::read_chunk`].
    fn skip_points(&mut self, count: u64) -> Result<u64> {
        skip_by_reading(self, count)
    }

    /// What the file's header says: format, encoding, elements and their properties.
    fn info(&self) -> SourceInfo;
}

/// [`PointSource::skip_points`] by reading the points and dropping them.
///
/// # Errors
/// As [`PointSource::read_chunk`].
pub fn skip_by_reading<S: PointSource + ?Sized>(source: &mut S, count: u64) -> Result<u64> {
    let mut chunk = PointChunk::default();
    let mut left = count;
    while left > 0 {
        let got = source.read_chunk(&mut chunk, left.min(1 << 14) as usize)?;
        if got == 0 {
            break;
        }
        left -= got as u64;
    }
    Ok(count - left)
}

/// A mesh read in chunks: all vertices first (through `PointSource::read_chunk`), then faces.
pub trait MeshSource: PointSource {
    /// Total number of faces, when the header says so.
    fn face_count(&self) -> Option<u64>;

    /// Clears `faces` and fills it with up to `max` faces. Call after the vertices are read
    /// to the end. Returns how many; 0 at the end.
    fn read_faces(&mut self, faces: &mut FaceList, max: usize) -> Result<usize>;
}

/// Accepts vertices and faces in chunks, in any interleaving, and writes a mesh (or a point
/// cloud when no face is written). Face indices refer to vertices in the order written.
///
/// Nothing appears at the target path until `finish` succeeds.
pub trait MeshSink {
    /// Appends vertices; the chunk must match the schema the sink was created with.
    fn write_vertices(&mut self, vertices: &PointChunk) -> Result<()>;

    /// Appends faces.
    fn write_faces(&mut self, faces: &FaceList) -> Result<()>;

    /// Completes the file and renames it into place.
    fn finish(self: Box<Self>) -> Result<()>;
}

/// Options for writers.
#[derive(Clone, Debug, Default)]
pub struct WriteOptions {
    /// Write a text encoding where the format has both (PLY, PCD).
    pub ascii: bool,
}

/// A header-level description of a file, for `octosurf info`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SourceInfo {
    /// Format name, e.g. "PLY".
    pub format: String,
    /// Encoding, e.g. "binary_little_endian", "ascii", "binary_compressed".
    pub encoding: String,
    /// Elements as the file declares them.
    pub elements: Vec<ElementInfo>,
    /// Free-form header lines worth showing (comments, obj_info, version).
    pub comments: Vec<String>,
}

/// One element (vertex, face, ...) of a file.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ElementInfo {
    /// The element's name (`vertex`, `face`).
    pub name: String,
    /// How many the file declares.
    pub count: u64,
    /// Properties as "type name" or "list count_type item_type name".
    pub properties: Vec<String>,
}

/// The file formats octosurf reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// Object File Format.
    Off,
    /// Wavefront OBJ.
    Obj,
    /// Whitespace-separated text, one point per line.
    Xyz,
    /// Point Cloud Library's PCD (ASCII, binary, binary compressed).
    Pcd,
    /// ASPRS LAS.
    Las,
    /// LAS compressed by LASzip.
    Laz,
}

impl Format {
    /// The format named by `path`'s extension (case-insensitive).
    ///
    /// # Errors
    /// `Error::Unsupported` for an unknown or missing extension.
    pub fn from_path(path: &Path) -> Result<Format> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        Ok(match ext.as_str() {
            "ply" => Format::Ply,
            "off" => Format::Off,
            "obj" => Format::Obj,
            "xyz" | "xyzn" | "pts" | "txt" => Format::Xyz,
            "pcd" => Format::Pcd,
            "las" => Format::Las,
            "laz" => Format::Laz,
            _ => {
                return Err(Error::unsupported(
                    path,
                    format!(
                    "unknown extension {ext:?}; expected one of .ply .off .obj .xyz .pcd .las .laz"
                ),
                ))
            }
        })
    }

    /// True for formats that can hold faces.
    pub fn has_faces(self) -> bool {
        matches!(self, Format::Ply | Format::Off | Format::Obj)
    }
}

/// Fails unless `path` is a file that exists, so that a missing file is reported as missing
/// (not as an unknown extension) and a folder as a folder.
fn check_readable(path: &Path) -> Result<()> {
    let metadata = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if metadata.is_dir() {
        return Err(Error::format(path, "is a folder, not a point or mesh file"));
    }
    Ok(())
}

/// Opens any supported file as a stream of points (a mesh's vertices, for mesh formats).
///
/// # Errors
/// I/O errors, an unknown extension, or a malformed header.
pub fn open_points(path: &Path) -> Result<Box<dyn PointSource>> {
    check_readable(path)?;
    let source: Box<dyn PointSource> = match Format::from_path(path)? {
        Format::Ply => Box::new(ply::PlyReader::open(path)?),
        Format::Off => Box::new(off::OffReader::open(path)?),
        Format::Obj => Box::new(obj::ObjReader::open(path)?),
        Format::Xyz => Box::new(xyz::XyzReader::open(path)?),
        Format::Pcd => Box::new(pcd::PcdReader::open(path)?),
        Format::Las | Format::Laz => Box::new(las::LasReader::open(path)?),
    };
    Ok(source)
}

/// Opens any supported file as a mesh; point formats give a mesh without faces.
///
/// # Errors
/// As `open_points`.
pub fn open_mesh(path: &Path) -> Result<Box<dyn MeshSource>> {
    check_readable(path)?;
    let source: Box<dyn MeshSource> = match Format::from_path(path)? {
        Format::Ply => Box::new(ply::PlyReader::open(path)?),
        Format::Off => Box::new(off::OffReader::open(path)?),
        Format::Obj => Box::new(obj::ObjReader::open(path)?),
        Format::Xyz => Box::new(NoFaces(xyz::XyzReader::open(path)?)),
        Format::Pcd => Box::new(NoFaces(pcd::PcdReader::open(path)?)),
        Format::Las | Format::Laz => Box::new(NoFaces(las::LasReader::open(path)?)),
    };
    Ok(source)
}

/// Creates a writer for `path`, by extension, for vertices of the given schema.
///
/// # Errors
/// An unknown extension, or an I/O error creating the
/// temporary file.
pub fn create_sink(
    path: &Path,
    schema: &PointSchema,
    options: &WriteOptions,
) -> Result<Box<dyn MeshSink>> {
    let sink: Box<dyn MeshSink> = match Format::from_path(path)? {
        Format::Ply => Box::new(ply::PlyWriter::create(path, schema, options)?),
        Format::Off => Box::new(off::OffWriter::create(path, schema, options)?),
        Format::Obj => Box::new(obj::ObjWriter::create(path, schema, options)?),
        Format::Xyz => Box::new(xyz::XyzWriter::create(path, schema, options)?),
        Format::Pcd => Box::new(pcd::PcdWriter::create(path, schema, options)?),
        Format::Las | Format::Laz => Box::new(las::LasWriter::create(path, schema, options)?),
    };
    Ok(sink)
}

/// Copies a whole source into a sink, chunk by chunk: vertices, then faces. Returns the
/// numbers of vertices and faces copied.
///
/// # Errors
/// Any error of the source or the sink; the sink's target is then left untouched.
pub fn copy_stream(source: &mut dyn MeshSource, mut sink: Box<dyn MeshSink>) -> Result<(u64, u64)> {
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut vertices = 0u64;
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        vertices += chunk.len() as u64;
        sink.write_vertices(&chunk)?;
    }
    let mut faces = FaceList::new();
    let mut face_total = 0u64;
    while source.read_faces(&mut faces, DEFAULT_CHUNK)? > 0 {
        face_total += faces.len() as u64;
        sink.write_faces(&faces)?;
    }
    sink.finish()?;
    Ok((vertices, face_total))
}

/// Reads a whole mesh (or cloud) into memory. For files known to be small.
///
/// # Errors
/// As `open_mesh` and the source's reads.
pub fn read_mesh(path: &Path) -> Result<PolyMesh> {
    let mut source = open_mesh(path)?;
    let schema = source.schema().clone();
    let mut vertices = PointChunk::for_schema(&schema);
    let mut chunk = PointChunk::for_schema(&schema);
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        vertices.extend_from(&chunk);
    }
    let mut faces = FaceList::new();
    let mut batch = FaceList::new();
    while source.read_faces(&mut batch, DEFAULT_CHUNK)? > 0 {
        faces.extend_from(&batch, 0);
    }
    Ok(PolyMesh {
        vertices,
        schema,
        faces,
    })
}

/// Writes a mesh held in memory to `path`, by extension.
///
/// # Errors
/// As `create_sink` and the sink's writes.
pub fn write_mesh(path: &Path, mesh: &PolyMesh, options: &WriteOptions) -> Result<()> {
    let mut sink = create_sink(path, &mesh.schema, options)?;
    sink.write_vertices(&mesh.vertices)?;
    sink.write_faces(&mesh.faces)?;
    sink.finish()
}

/// Streams the positions of any file once and returns their bounding box and count.
///
/// # Errors
/// As `open_points` and the source's reads.
pub fn scan_bounds(source: &mut dyn PointSource) -> Result<(Aabb, u64)> {
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut bounds = Aabb::EMPTY;
    let mut count = 0u64;
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        count += chunk.len() as u64;
        for &p in &chunk.positions {
            bounds.include(p);
        }
    }
    Ok((bounds, count))
}

/// Adapts a point-only source into a `MeshSource` with no faces.
pub struct NoFaces<S>(pub S);

impl<S: PointSource> PointSource for NoFaces<S> {
    fn schema(&self) -> &PointSchema {
        self.0.schema()
    }
    fn point_count(&self) -> Option<u64> {
        self.0.point_count()
    }
    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        self.0.read_chunk(chunk, max)
    }
    fn info(&self) -> SourceInfo {
        self.0.info()
    }
}

impl<S: PointSource> MeshSource for NoFaces<S> {
    fn face_count(&self) -> Option<u64> {
        Some(0)
    }
    fn read_faces(&mut self, faces: &mut FaceList, _max: usize) -> Result<usize> {
        faces.clear();
        Ok(0)
    }
}
