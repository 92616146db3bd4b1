//! The final assembly as tasks: assembly task `K` of `N` assembles a contiguous range of the
//! occupied chunks (`ExtractDir::assembly_range`) into its own piece file, and the finish
//! streams the pieces, in task order, into the mesh output: the same calls to the output's
//! writer as one process's assembly, so the same bytes in every format.
//!
//! ```text
//! DIR/extract/pieces/piece-K-of-N.bin   task K's faces, vertices, pinch copies, damaged faces
//! ```
//!
//! A piece holds what the assembly hands its output ([`AssemblyOut`]): its chunks' faces by
//! output vertex index (into the whole mesh, known to every task from the chunk files' vertex
//! counts or the join of the components), their vertices with positions not yet rounded, the
//! pinch copies of a trimmed mesh, and the faces floats damage (`dmc::precision`). The float
//! guard decides from the whole mesh before a face is written, so the tasks cannot round:
//! the finish makes the guard's passes over the pieces (every piece's damaged faces; when
//! there are any, the faces around their corners from the pieces' faces, with their corners'
//! positions from the pieces' vertices), resolves it once, then streams the faces (renumbered
//! past the collapses), the vertices and the copies rounded. The finish does no lookup, join
//! or decoding of chunk parts; it reads the pieces front to back and hands the blocks on.
//!
//! # Layout
//! Blocks, each a body length and a checksum (`u64` LE each) then the body (fixed
//! little-endian columns, `job::columns`): a faces block per chunk (`[u32; 3]` triangles), a
//! vertices block per chunk (positions and normals `[f64; 3]`, colours `[u8; 3]`, the extra
//! columns `f64`), a copies block per chunk with pinch copies, one block of damaged faces
//! (corners `[u32; 3]`, positions `[f64; 9]`); then the trailer: its words (below), their
//! count, their checksum and the magic. Written under a temporary name and renamed; not
//! synced (every block is checked on reading, and a damaged piece is refused, naming the
//! task that makes it again).
//!
//! A piece belongs to the chunk (and component) files it was made from and the options of
//! the output's columns: the `fingerprint` in its trailer; the finish uses only pieces of the
//! current one.
//!
//! This module owns these files. It does not assemble chunks (`stream`, `components`) and
//! does not know output formats (the finish writes to any `stream::MeshOut`).

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use glam::DVec3;

use super::components::CleanReport;
use super::job::fingerprint;
use super::precision::{Pick, Precision};
use super::stream::{guard_positions, AssemblyOut, AssemblyReport, MeshOut, NearFace, Streamed};
use crate::core::{FaceList, PointChunk, PointSchema};
use crate::error::{Error, ExtractError, Result};
use crate::io::atomic::AtomicFile;
use crate::job::columns::{ColumnReader, ColumnWriter};
use crate::job::{task_files, JobDir};

/// Last bytes of a piece file.
const MAGIC: [u8; 8] = *b"OSASMPC1";

/// Version of the piece files, part of every piece's fingerprint (2: the damaged faces, not
/// only the near ones).
const VERSION: u64 = 2;

/// Words of a trailer (see [`Trailer::words`]).
const TRAILER_WORDS: usize = 14 + CLEAN_WORDS;

/// Words of a [`CleanReport`].
const CLEAN_WORDS: usize = 9;

/// A piece's fingerprint: of the files and options `parts` name (the extraction's state
/// file, the component tasks' state file, the output's options, as bytes).
pub(crate) fn pieces_fingerprint(parts: &[&[u8]]) -> u64 {
    let mut bytes = VERSION.to_le_bytes().to_vec();
    for part in parts {
        bytes.extend_from_slice(&(part.len() as u64).to_le_bytes());
        bytes.extend_from_slice(part);
    }
    fingerprint(&bytes)
}

/// What a piece's trailer says.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub(crate) struct Trailer {
    pub fingerprint: u64,
    pub task: u64,
    pub tasks: u64,
    pub face_blocks: u64,
    pub vertex_blocks: u64,
    pub copy_blocks: u64,
    /// Triangles in the piece.
    pub triangles: u64,
    /// Vertices and pinch copies in the piece.
    pub vertices: u64,
    /// Byte offsets of the vertex, copy and near sections.
    pub vertex_offset: u64,
    pub copy_offset: u64,
    pub near_offset: u64,
    /// Vertices of the whole mesh.
    pub mesh_vertices: u64,
    /// Vertices split at pinches in the piece's chunks (untrimmed assembly).
    pub split_vertices: u64,
    /// The trimming's report (the same in every piece), when the mesh is trimmed.
    pub clean: Option<CleanReport>,
}

impl Trailer {
    fn words(&self) -> Vec<u64> {
        let clean = self.clean.unwrap_or_default();
        vec![
            self.fingerprint,
            self.task,
            self.tasks,
            self.face_blocks,
            self.vertex_blocks,
            self.copy_blocks,
            self.triangles,
            self.vertices,
            self.vertex_offset,
            self.copy_offset,
            self.near_offset,
            self.mesh_vertices,
            self.split_vertices,
            u64::from(self.clean.is_some()),
            clean.low_density_faces,
            clean.islands,
            clean.island_faces,
            clean.small_components,
            clean.small_component_faces,
            clean.kept_components,
            clean.split_vertices,
            clean.graph_nodes,
            clean.graph_links,
        ]
    }

    fn from_words(w: &[u64]) -> Option<Trailer> {
        if w.len() != TRAILER_WORDS || w[13] > 1 {
            return None;
        }
        let clean = (w[13] == 1).then(|| CleanReport {
            low_density_faces: w[14],
            islands: w[15],
            island_faces: w[16],
            small_components: w[17],
            small_component_faces: w[18],
            kept_components: w[19],
            split_vertices: w[20],
            graph_nodes: w[21],
            graph_links: w[22],
        });
        Some(Trailer {
            fingerprint: w[0],
            task: w[1],
            tasks: w[2],
            face_blocks: w[3],
            vertex_blocks: w[4],
            copy_blocks: w[5],
            triangles: w[6],
            vertices: w[7],
            vertex_offset: w[8],
            copy_offset: w[9],
            near_offset: w[10],
            mesh_vertices: w[11],
            split_vertices: w[12],
            clean,
        })
    }
}

/// Which section a writer is in (they come in this order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Section {
    Faces,
    Vertices,
    Copies,
}

/// An assembly task's output: its piece file being written (see the module docs), renamed
/// into place by [`PieceWriter::finish`].
pub(crate) struct PieceWriter {
    file: AtomicFile,
    offset: u64,
    section: Section,
    near: Vec<NearFace>,
    trailer: Trailer,
}

impl PieceWriter {
    /// Starts piece `task` of `tasks` at `path` for output `fingerprint`.
    ///
    /// # Errors
    /// `Error::Io` when its folder cannot be made or the file created.
    pub(crate) fn create(path: &Path, fingerprint: u64, task: u64, tasks: u64) -> Result<Self> {
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
        }
        Ok(PieceWriter {
            file: AtomicFile::create(path)?,
            offset: 0,
            section: Section::Faces,
            near: Vec::new(),
            trailer: Trailer {
                fingerprint,
                task,
                tasks,
                ..Trailer::default()
            },
        })
    }

    fn block(&mut self, body: &[u8]) -> Result<()> {
        self.file.write_all(&(body.len() as u64).to_le_bytes())?;
        self.file.write_all(&fingerprint(body).to_le_bytes())?;
        self.file.write_all(body)?;
        self.offset += 16 + body.len() as u64;
        Ok(())
    }

    /// Moves on to `section`, noting where it starts.
    fn enter(&mut self, section: Section) -> Result<()> {
        if section < self.section {
            return Err(Error::InvalidArgument(format!(
                "{}: an assembly handed {section:?} after {:?}",
                self.file.target().display(),
                self.section
            )));
        }
        if self.section < Section::Vertices && section >= Section::Vertices {
            self.trailer.vertex_offset = self.offset;
        }
        if self.section < Section::Copies && section >= Section::Copies {
            self.trailer.copy_offset = self.offset;
        }
        self.section = section;
        Ok(())
    }

    fn points(&mut self, section: Section, chunk: &PointChunk) -> Result<()> {
        self.enter(section)?;
        let mut w = ColumnWriter::new();
        w.column(&vectors(&chunk.positions))
            .column(&vectors(&chunk.normals))
            .column(&chunk.colors)
            .word(chunk.extras.len() as u64);
        for column in &chunk.extras {
            w.column(column);
        }
        self.block(&w.finish())?;
        self.trailer.vertices += chunk.len() as u64;
        match section {
            Section::Copies => self.trailer.copy_blocks += 1,
            _ => self.trailer.vertex_blocks += 1,
        }
        Ok(())
    }

    /// Writes the near faces and the trailer and renames the piece into place: the whole
    /// mesh has `mesh_vertices` vertices; `split_vertices` were split in the piece's chunks
    /// (untrimmed), `clean` is the trimming's report.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be written.
    pub(crate) fn finish(
        mut self,
        mesh_vertices: u64,
        split_vertices: u64,
        clean: Option<CleanReport>,
    ) -> Result<Trailer> {
        self.enter(Section::Copies)?;
        self.trailer.near_offset = self.offset;
        let corners: Vec<[u32; 3]> = self.near.iter().map(|n| n.0).collect();
        let positions: Vec<[f64; 9]> = self
            .near
            .iter()
            .map(|n| {
                let [a, b, c] = n.1.map(|p| p.to_array());
                [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]]
            })
            .collect();
        let mut w = ColumnWriter::new();
        w.column(&corners).column(&positions);
        self.block(&w.finish())?;
        self.trailer.mesh_vertices = mesh_vertices;
        self.trailer.split_vertices = split_vertices;
        self.trailer.clean = clean;
        let words = self.trailer.words();
        let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
        self.file.write_all(&bytes)?;
        self.file.write_all(&(words.len() as u64).to_le_bytes())?;
        self.file.write_all(&fingerprint(&bytes).to_le_bytes())?;
        self.file.write_all(&MAGIC)?;
        let trailer = self.trailer.clone();
        self.file.commit_unsynced()?;
        Ok(trailer)
    }
}

impl AssemblyOut for PieceWriter {
    fn faces(&mut self, faces: &FaceList, near: &[NearFace]) -> Result<()> {
        self.enter(Section::Faces)?;
        let mut triangles = Vec::with_capacity(faces.len());
        for face in faces.iter() {
            let Ok(triangle) = <[u32; 3]>::try_from(face) else {
                return Err(Error::InvalidArgument(format!(
                    "{}: an assembly piece holds triangles, not a face of {} corners",
                    self.file.target().display(),
                    face.len()
                )));
            };
            triangles.push(triangle);
        }
        let mut w = ColumnWriter::new();
        w.column(&triangles);
        self.block(&w.finish())?;
        self.trailer.face_blocks += 1;
        self.trailer.triangles += triangles.len() as u64;
        self.near.extend_from_slice(near);
        Ok(())
    }

    fn vertices(&mut self, vertices: PointChunk) -> Result<()> {
        self.points(Section::Vertices, &vertices)
    }

    fn copies(&mut self, copies: PointChunk) -> Result<()> {
        self.points(Section::Copies, &copies)
    }
}

fn vectors(column: &[DVec3]) -> Vec<[f64; 3]> {
    column.iter().map(|v| v.to_array()).collect()
}

fn from_vectors(column: Vec<[f64; 3]>) -> Vec<DVec3> {
    column.into_iter().map(DVec3::from_array).collect()
}

/// A piece file opened for the finish: its trailer read and checked.
pub(crate) struct Piece {
    path: PathBuf,
    reader: BufReader<File>,
    len: u64,
    pub trailer: Trailer,
}

impl Piece {
    /// Opens the piece at `path` and reads its trailer.
    ///
    /// # Errors
    /// `Error::Io` when it cannot be read, `Error::Format` naming it when its trailer is
    /// damaged.
    pub(crate) fn open(path: &Path) -> Result<Piece> {
        let damaged = |what: &str| Error::format(path, format!("a damaged assembly piece: {what}"));
        let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let tail = (TRAILER_WORDS as u64 + 3) * 8;
        if len < tail {
            return Err(damaged("shorter than its trailer"));
        }
        let mut bytes = vec![0u8; tail as usize];
        file.seek(SeekFrom::Start(len - tail))
            .and_then(|_| file.read_exact(&mut bytes))
            .map_err(|e| Error::io(path, e))?;
        let (words, end) = bytes.split_at(TRAILER_WORDS * 8);
        let word = |at: usize| u64::from_le_bytes(end[at..at + 8].try_into().unwrap_or([0; 8]));
        if end[16..] != MAGIC || word(0) != TRAILER_WORDS as u64 {
            return Err(damaged("no trailer of this version at its end"));
        }
        if word(8) != fingerprint(words) {
            return Err(damaged("its trailer's checksum does not match"));
        }
        let words: Vec<u64> = words
            .chunks_exact(8)
            .map(|w| u64::from_le_bytes(w.try_into().unwrap_or([0; 8])))
            .collect();
        let trailer =
            Trailer::from_words(&words).ok_or_else(|| damaged("an unreadable trailer"))?;
        let sections = trailer.vertex_offset <= trailer.copy_offset
            && trailer.copy_offset <= trailer.near_offset
            && trailer.near_offset <= len - tail;
        if !sections {
            return Err(damaged("its sections do not fit in it"));
        }
        Ok(Piece {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(1 << 20, file),
            len,
            trailer,
        })
    }

    /// The piece's path.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    fn seek(&mut self, offset: u64) -> Result<()> {
        self.reader
            .seek(SeekFrom::Start(offset))
            .map(|_| ())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// The next block's checked body.
    fn block(&mut self) -> Result<Vec<u8>> {
        let mut head = [0u8; 16];
        self.reader
            .read_exact(&mut head)
            .map_err(|e| Error::io(&self.path, e))?;
        let len = u64::from_le_bytes(head[..8].try_into().unwrap_or([0; 8]));
        let sum = u64::from_le_bytes(head[8..].try_into().unwrap_or([0; 8]));
        if len > self.len {
            return Err(Error::format(&self.path, "a block longer than the piece"));
        }
        let mut body = vec![0u8; len as usize];
        self.reader
            .read_exact(&mut body)
            .map_err(|e| Error::io(&self.path, e))?;
        if fingerprint(&body) != sum {
            return Err(Error::format(
                &self.path,
                "checksum mismatch in a block: the piece is damaged",
            ));
        }
        Ok(body)
    }

    fn undecodable(&self, what: &str) -> Error {
        Error::format(&self.path, format!("undecodable {what} block"))
    }

    /// The damaged faces (the near section).
    fn near(&mut self) -> Result<Vec<NearFace>> {
        self.seek(self.trailer.near_offset)?;
        let body = self.block()?;
        let mut r = ColumnReader::new(&body);
        let decoded = (|| {
            let corners: Vec<[u32; 3]> = r.column()?;
            let positions: Vec<[f64; 9]> = r.column_of(corners.len())?;
            r.is_done().then_some(
                corners
                    .into_iter()
                    .zip(positions)
                    .map(|(c, p)| {
                        let at = |i: usize| DVec3::new(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
                        (c, [at(0), at(1), at(2)])
                    })
                    .collect(),
            )
        })();
        decoded.ok_or_else(|| self.undecodable("near faces"))
    }

    /// Hands every faces block to `each`.
    fn faces(&mut self, mut each: impl FnMut(&FaceList) -> Result<()>) -> Result<()> {
        self.seek(0)?;
        for _ in 0..self.trailer.face_blocks {
            let body = self.block()?;
            let mut r = ColumnReader::new(&body);
            let triangles: Vec<[u32; 3]> = r
                .column()
                .filter(|_| r.is_done())
                .ok_or_else(|| self.undecodable("faces"))?;
            if triangles
                .iter()
                .flatten()
                .any(|&i| u64::from(i) >= self.trailer.mesh_vertices)
            {
                return Err(Error::format(
                    &self.path,
                    "a face uses a vertex beyond the mesh's",
                ));
            }
            each(&FaceList::from_triangles(&triangles))?;
        }
        Ok(())
    }

    /// Hands every block of the vertex (`copies`: copy) section to `each`, as chunks of
    /// `schema`.
    fn points(
        &mut self,
        copies: bool,
        schema: &PointSchema,
        mut each: impl FnMut(PointChunk) -> Result<()>,
    ) -> Result<()> {
        let (offset, blocks) = match copies {
            false => (self.trailer.vertex_offset, self.trailer.vertex_blocks),
            true => (self.trailer.copy_offset, self.trailer.copy_blocks),
        };
        self.seek(offset)?;
        for _ in 0..blocks {
            let body = self.block()?;
            let chunk = decode_points(&body, schema).ok_or_else(|| self.undecodable("vertex"))?;
            each(chunk)?;
        }
        Ok(())
    }
}

/// A vertex block's chunk, when it decodes to the end and fits `schema`.
fn decode_points(body: &[u8], schema: &PointSchema) -> Option<PointChunk> {
    let mut r = ColumnReader::new(body);
    let positions = from_vectors(r.column()?);
    let n = positions.len();
    let normals = from_vectors(r.column()?);
    let colors: Vec<[u8; 3]> = r.column()?;
    let extras = usize::try_from(r.word()?).ok()?;
    if extras != schema.extras.len() {
        return None;
    }
    let extras = (0..extras)
        .map(|_| r.column_of::<f64>(n))
        .collect::<Option<Vec<_>>>()?;
    let fits = r.is_done()
        && normals.len() == if schema.has_normals() { n } else { 0 }
        && colors.len() == if schema.has_colors { n } else { 0 };
    fits.then_some(PointChunk {
        positions,
        normals,
        colors,
        extras,
    })
}

/// How many assembly pieces of how many tasks job `job` holds (the largest `N` when pieces
/// of several are there, by their names); `None` without any.
pub(crate) fn pieces_saved(job: &JobDir) -> Option<(usize, u64)> {
    let files = task_files(&job.assembly_pieces_dir(), "piece");
    let tasks = files.last()?.1;
    Some((files.iter().filter(|f| f.1 == tasks).count(), tasks))
}

/// The finish's pieces: those of output `fingerprint` in job `job`, opened in task order,
/// when the pieces of every task of some `N` are there (the largest such `N`); `None` when
/// there is none of this output (one process assembles). Pieces of other options are left
/// alone (a finished assembly removes the folder).
///
/// # Errors
/// The stage error (`ExtractError`) naming the missing pieces when some of this output's are
/// there but not all of any `N`, and a piece that cannot be read, with the task that makes it
/// again.
pub(crate) fn find_pieces(job: &JobDir, fingerprint: u64) -> Result<Option<Vec<Piece>>> {
    let dir = job.assembly_pieces_dir();
    let mut ours: Vec<Piece> = Vec::new();
    let files = task_files(&dir, "piece");
    let found = files.len();
    for (task, tasks, path) in files {
        let piece = Piece::open(&path).map_err(|e| {
            Error::stage(
                job.root(),
                ExtractError::PieceUnreadable {
                    reason: e.to_string(),
                    task,
                    tasks,
                    folder: dir.clone(),
                },
            )
        })?;
        let t = &piece.trailer;
        if t.fingerprint == fingerprint && (t.task, t.tasks) == (task, tasks) && task < tasks {
            ours.push(piece);
        }
    }
    let complete = |n: u64| ours.iter().filter(|p| p.trailer.tasks == n).count() as u64 == n;
    let Some(largest) = ours.iter().map(|p| p.trailer.tasks).max() else {
        if found > 0 {
            log::warn!(
                "the {found} assembly pieces in {} were made from other chunk files or with \
                 other output options (precision, density, trimming): assembling in one process",
                dir.display()
            );
        }
        return Ok(None);
    };
    if let Some(n) = ours
        .iter()
        .map(|p| p.trailer.tasks)
        .filter(|&n| complete(n))
        .max()
    {
        ours.retain(|p| p.trailer.tasks == n);
        return Ok(Some(ours));
    }
    let missing: Vec<String> = (0..largest)
        .filter(|&k| {
            !ours
                .iter()
                .any(|p| p.trailer.tasks == largest && p.trailer.task == k)
        })
        .map(|k| job.assembly_piece(k, largest).display().to_string())
        .collect();
    Err(Error::stage(
        job.root(),
        ExtractError::PiecesMissing {
            tasks: largest,
            missing,
            folder: dir,
        },
    ))
}

/// What the finish made of the pieces.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct PiecesReport {
    pub assembly: AssemblyReport,
    pub clean: Option<CleanReport>,
}

/// The finish: streams `pieces` (every task's, in task order, all of one fingerprint) into
/// `out` as one process's assembly would, the vertices as chunks of `schema` in `precision`.
///
/// # Errors
/// `Error::Format` naming a damaged piece or pieces that do not make one mesh; the stage
/// error `ExtractError::FloatsCollide` of `job`; the errors of `out`.
pub(crate) fn assemble_pieces(
    pieces: &mut [Piece],
    schema: &PointSchema,
    precision: Precision,
    job: &Path,
    out: &mut dyn MeshOut,
) -> Result<PiecesReport> {
    let Some(first) = pieces.first() else {
        return Err(Error::InvalidArgument("no assembly pieces".into()));
    };
    let (mesh_vertices, clean) = (first.trailer.mesh_vertices, first.trailer.clean);
    let written: u64 = pieces.iter().map(|p| p.trailer.vertices).sum();
    for piece in pieces.iter() {
        if piece.trailer.mesh_vertices != mesh_vertices || piece.trailer.clean != clean {
            return Err(Error::format(
                piece.path(),
                "this piece is of another mesh than the first piece",
            ));
        }
    }
    if written != mesh_vertices {
        return Err(Error::format(
            first.path(),
            format!("the pieces hold {written} vertices of a mesh of {mesh_vertices}"),
        ));
    }
    let positions = guard_positions(precision, job, &mut |pick, out| match pick {
        Pick::Nothing => Ok(()),
        Pick::Damaged => {
            for piece in pieces.iter_mut() {
                out.faces(&FaceList::new(), &piece.near()?)?;
            }
            Ok(())
        }
        Pick::Touching(wanted, _) => {
            let stars = faces_touching(pieces, schema, |c| wanted.touches(c))?;
            out.faces(&FaceList::new(), &stars)
        }
    })?;
    let mut streamed = Streamed::new(positions, out);
    for piece in pieces.iter_mut() {
        piece.faces(|faces| streamed.faces(faces, &[]))?;
    }
    for copies in [false, true] {
        for piece in pieces.iter_mut() {
            piece.points(copies, schema, |chunk| match copies {
                false => streamed.vertices(chunk),
                true => streamed.copies(chunk),
            })?;
        }
    }
    let written = streamed.finish();
    let split_vertices = match clean {
        Some(c) => c.split_vertices,
        None => pieces.iter().map(|p| p.trailer.split_vertices).sum(),
    };
    Ok(PiecesReport {
        assembly: AssemblyReport {
            vertices: mesh_vertices - written.float_merged,
            triangles: written.triangles,
            split_vertices,
            float_moved: written.float_moved,
            float_merged: written.float_merged,
        },
        clean,
    })
}

/// The faces of `pieces` (in output order) whose corners `touches`, with their corners'
/// positions read from the pieces' vertices and copies (in output order too, as chunks of
/// `schema`): what one process's pass of `Pick::Touching` hands the guard.
///
/// # Errors
/// As [`assemble_pieces`], for reading the pieces.
fn faces_touching(
    pieces: &mut [Piece],
    schema: &PointSchema,
    touches: impl Fn(&[u32; 3]) -> bool,
) -> Result<Vec<NearFace>> {
    let mut corners: Vec<[u32; 3]> = Vec::new();
    for piece in pieces.iter_mut() {
        piece.faces(|faces| {
            for face in faces.iter() {
                let c = [face[0], face[1], face[2]];
                if touches(&c) {
                    corners.push(c);
                }
            }
            Ok(())
        })?;
    }
    let mut needed: Vec<u32> = corners.iter().flatten().copied().collect();
    needed.sort_unstable();
    needed.dedup();
    let mut at = vec![DVec3::ZERO; needed.len()];
    let mut first = 0u64;
    for copies in [false, true] {
        for piece in pieces.iter_mut() {
            piece.points(copies, schema, |chunk| {
                let end = first + chunk.len() as u64;
                let from = needed.partition_point(|&v| u64::from(v) < first);
                let to = needed.partition_point(|&v| u64::from(v) < end);
                for (slot, &v) in at[from..to].iter_mut().zip(&needed[from..to]) {
                    *slot = chunk.positions[(u64::from(v) - first) as usize];
                }
                first = end;
                Ok(())
            })?;
        }
    }
    let position = |v: u32| at[needed.binary_search(&v).unwrap_or(0)];
    Ok(corners.into_iter().map(|c| (c, c.map(position))).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trailers_round_trip_and_a_flipped_byte_is_refused() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let path = dir.path().join("pieces/piece-1-of-3.bin");
        let mut w = PieceWriter::create(&path, 77, 1, 3).expect("create");
        let near = ([0, 1, 2], [DVec3::X, DVec3::X, DVec3::Y]);
        w.faces(&FaceList::from_triangles(&[[0, 1, 2], [2, 1, 3]]), &[near])
            .expect("faces");
        let schema = PointSchema::positions(crate::core::ScalarType::F32);
        let mut chunk = PointChunk::for_schema(&schema);
        chunk.positions = vec![DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        w.vertices(chunk.clone()).expect("vertices");
        let clean = CleanReport {
            kept_components: 2,
            graph_links: 9,
            ..CleanReport::default()
        };
        let written = w.finish(4, 0, Some(clean)).expect("finish");
        let mut piece = Piece::open(&path).expect("open");
        assert_eq!(piece.trailer, written);
        assert_eq!(piece.near().expect("near"), vec![near]);
        let mut faces = Vec::new();
        piece
            .faces(|f| {
                faces.extend(f.iter().map(<[u32]>::to_vec));
                Ok(())
            })
            .expect("faces");
        assert_eq!(faces, vec![vec![0, 1, 2], vec![2, 1, 3]]);
        let mut points = Vec::new();
        piece
            .points(false, &schema, |c| {
                points.push(c);
                Ok(())
            })
            .expect("points");
        assert_eq!(points, vec![chunk]);
        let bytes = std::fs::read(&path).expect("read");
        for at in [3, bytes.len() - 30] {
            let mut damaged = bytes.clone();
            damaged[at] ^= 4;
            std::fs::write(&path, &damaged).expect("write");
            let outcome = Piece::open(&path).and_then(|mut p| p.faces(|_| Ok(())));
            assert!(outcome.is_err(), "a flip at byte {at} went unseen");
        }
    }

    /// The finish names the missing pieces, and an unreadable one with its task, in the
    /// library's words (no command-line flags: `cli/words.rs` adds the command).
    #[test]
    fn missing_and_damaged_pieces_are_typed_reasons_without_flags() {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let job = JobDir::new(dir.path());
        let mut w = PieceWriter::create(&job.assembly_piece(1, 3), 77, 1, 3).expect("create");
        w.faces(&FaceList::from_triangles(&[[0, 1, 2]]), &[])
            .expect("faces");
        let schema = PointSchema::positions(crate::core::ScalarType::F32);
        let mut chunk = PointChunk::for_schema(&schema);
        chunk.positions = vec![DVec3::ZERO, DVec3::X, DVec3::Y];
        w.vertices(chunk).expect("vertices");
        w.finish(3, 0, None).expect("finish");
        let Err(missing) = find_pieces(&job, 77) else {
            panic!("two pieces are missing, the finish went on");
        };
        assert!(!missing.to_string().contains("--"), "{missing}");
        let Some(ExtractError::PiecesMissing { tasks, missing, .. }) = missing.extract_error()
        else {
            panic!("not the missing pieces: {missing}");
        };
        let named = |k| job.assembly_piece(k, 3).display().to_string();
        assert_eq!((*tasks, missing.clone()), (3, vec![named(0), named(2)]));
        let path = job.assembly_piece(1, 3);
        let mut bytes = std::fs::read(&path).expect("read");
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&path, bytes).expect("write");
        let Err(damaged) = find_pieces(&job, 77) else {
            panic!("a damaged piece went unseen");
        };
        assert!(!damaged.to_string().contains("--"), "{damaged}");
        assert!(
            matches!(
                damaged.extract_error(),
                Some(ExtractError::PieceUnreadable {
                    task: 1,
                    tasks: 3,
                    ..
                })
            ),
            "{damaged}"
        );
    }
}
