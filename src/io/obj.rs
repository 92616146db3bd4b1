//! Wavefront OBJ meshes: `v x y z [w]` (or `v x y z r g b` with vertex colours), `vn`, and `f`
//! with `v`, `v/vt`, `v//vn` and `v/vt/vn` corners and negative (relative) indices. Other
//! statements (`vt`, `g`, `o`, `s`, `usemtl`, `mtllib`, `l`, `p`, ...) and comments are
//! ignored.
//!
//! OBJ has no header and interleaves `v`, `vn` and `f` lines, so the reader streams the file
//! more than once instead of buffering it: `open` scans it once for the counts and to decide
//! the vertex normals, `read_chunk` streams the `v` lines, and `read_faces` streams the `f`
//! lines in a pass of its own (counting `v` lines as it goes, for relative indices).
//!
//! Normals in OBJ belong to face corners. The reader exposes vertex normals only when they
//! are unambiguous: either there are as many `vn` as `v` lines and no corner pairs vertex `i`
//! with a normal other than `i` (then `vn` lines are streamed alongside the `v` lines, no
//! memory held), or every vertex is referenced by corners that all name the same normal (then
//! a vertex-to-normal table and the normals are held: 4 bytes per vertex plus 24 per normal).
//! Otherwise the mesh has no normals. While checking, the first pass keeps the normal index
//! of each vertex named by a corner (4 bytes per vertex) when the file has `vn` lines. Colours are read as 0–1 floats (a line with a value
//! above 1 is taken as 0–255). Positions and normals are `f64` (schema `F64`).
//!
//! The writer emits `v` (with `r g b` as 0–1 floats when the schema has colours), `vn` with
//! the same index as its `v` when the schema has normals, and faces as `f a//a b//b c//c` or
//! `f a b c`; faces are spooled and written after all vertices at `finish`. Extras are
//! dropped.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::core::{FaceList, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::atomic::{spool_beside, AtomicFile};
use crate::io::off::append_spool;
use crate::io::xyz::{check_chunk, push_f64, push_vec3, push_vec3_as, Line, TextLines};
use crate::io::{ElementInfo, MeshSink, MeshSource, PointSource, SourceInfo, WriteOptions};

/// Marks a vertex without a normal in the scan's table.
const NO_NORMAL: u32 = u32::MAX;

/// What the first pass over an OBJ file found.
#[derive(Debug, Default)]
struct Scan {
    vertices: u64,
    normals: u64,
    faces: u64,
    colors: bool,
    /// No corner pairs vertex `i` with a normal other than `i`.
    identity: bool,
    /// Some vertex is paired with two different normals.
    conflict: bool,
    /// Normal index per vertex (`NO_NORMAL` when none), while there is no conflict.
    map: Vec<u32>,
    /// The largest positive vertex and normal index referenced, with their lines, for
    /// forward references checked at the end.
    max_vertex_ref: Option<(u64, u64)>,
    max_normal_ref: Option<(u64, u64)>,
    /// The most vertices the file could hold (a `v` line takes at least two bytes): a
    /// corner naming a vertex beyond it is out of range, and the table is never grown for it.
    most_vertices: u64,
}

/// Where vertex normals come from while streaming vertices.
enum Normals {
    None,
    /// The `vn` lines pair with the `v` lines in order; a second cursor reads them.
    Streamed(Box<TextLines<BufReader<File>>>),
    /// A vertex-to-normal table and the normals.
    Table {
        map: Vec<u32>,
        normals: Vec<DVec3>,
    },
}

/// One face corner: its 0-based vertex and optional normal index.
struct Corner {
    vertex: u64,
    normal: Option<u64>,
}

/// Resolves a 1-based or negative (relative) OBJ index against the `seen` elements so far.
/// `limit` bounds positive indices when the total is known.
fn resolve_index(
    line: &Line<'_>,
    token: &str,
    what: &str,
    seen: u64,
    limit: Option<u64>,
) -> Result<u64> {
    let value: i64 = token.parse().map_err(|_| {
        line.error(format!(
            "bad {what} index {token:?}; expected a non-zero integer"
        ))
    })?;
    let index = match value {
        0 => return Err(line.error(format!("{what} index 0; OBJ indices start at 1"))),
        v if v > 0 => v.unsigned_abs() - 1,
        v => seen.checked_sub(v.unsigned_abs()).ok_or_else(|| {
            line.error(format!(
                "relative {what} index {v} reaches before the first {what} ({seen} so far)"
            ))
        })?,
    };
    if let Some(limit) = limit {
        if index >= limit {
            return Err(line.error(format!(
                "{what} index {value} is out of range; the file has {limit} {what}s"
            )));
        }
    }
    Ok(index)
}

/// Parses one face corner `v`, `v/vt`, `v//vn` or `v/vt/vn`.
fn parse_corner(
    line: &Line<'_>,
    token: &str,
    seen: (u64, u64),
    limits: (Option<u64>, Option<u64>),
) -> Result<Corner> {
    let mut parts = token.split('/');
    let vertex = resolve_index(
        line,
        parts.next().unwrap_or_default(),
        "vertex",
        seen.0,
        limits.0,
    )?;
    let _texcoord = parts.next();
    let normal = match parts.next() {
        Some(t) if !t.is_empty() => Some(resolve_index(line, t, "normal", seen.1, limits.1)?),
        _ => None,
    };
    if parts.next().is_some() {
        return Err(line.error(format!(
            "bad face corner {token:?}; expected v, v/vt, v//vn or v/vt/vn"
        )));
    }
    Ok(Corner { vertex, normal })
}

/// The corners of an `f` line (after the keyword); at least three.
fn face_tokens<'a>(line: &Line<'a>) -> Result<Vec<&'a str>> {
    let tokens: Vec<&str> = line.text.split_ascii_whitespace().skip(1).collect();
    if tokens.len() < 3 {
        return Err(line.error(format!(
            "face has {} corners; expected at least 3",
            tokens.len()
        )));
    }
    Ok(tokens)
}

impl Scan {
    /// Streams the whole file once.
    fn run(path: &Path) -> Result<Scan> {
        let size = std::fs::metadata(path)
            .map_err(|e| Error::io(path, e))?
            .len();
        let mut scan = Scan {
            identity: true,
            most_vertices: size / 2,
            ..Scan::default()
        };
        let mut lines = TextLines::open(path)?;
        while let Some(line) = lines.next_data()? {
            match line.text.split_ascii_whitespace().next() {
                Some("v") => {
                    let values = line.text.split_ascii_whitespace().count() - 1;
                    if scan.vertices == 0 {
                        scan.colors = values >= 6;
                    }
                    scan.vertices += 1;
                }
                Some("vn") => scan.normals += 1,
                Some("f") => {
                    scan.add_face(&line)?;
                    scan.faces += 1;
                }
                _ => {}
            }
        }
        scan.check_forward_references(path)?;
        Ok(scan)
    }

    fn add_face(&mut self, line: &Line<'_>) -> Result<()> {
        for token in face_tokens(line)? {
            let corner = parse_corner(line, token, (self.vertices, self.normals), (None, None))?;
            note_max(&mut self.max_vertex_ref, corner.vertex, line.number);
            if let Some(n) = corner.normal {
                note_max(&mut self.max_normal_ref, n, line.number);
                self.pair(corner.vertex, n);
            }
        }
        Ok(())
    }

    /// Records that a corner pairs `vertex` with `normal`.
    fn pair(&mut self, vertex: u64, normal: u64) {
        if vertex != normal {
            self.identity = false;
        }
        if self.conflict {
            return;
        }
        let (Ok(v), Ok(n)) = (usize::try_from(vertex), u32::try_from(normal)) else {
            self.conflict = true;
            return;
        };
        if n == NO_NORMAL || vertex >= self.most_vertices {
            self.conflict = true;
            return;
        }
        if self.map.len() <= v {
            self.map.resize(v + 1, NO_NORMAL);
        }
        match self.map[v] {
            NO_NORMAL => self.map[v] = n,
            m if m == n => {}
            _ => {
                self.conflict = true;
                self.map = Vec::new();
            }
        }
    }

    fn check_forward_references(&self, path: &Path) -> Result<()> {
        if let Some((index, line)) = self.max_vertex_ref {
            if index >= self.vertices {
                return Err(Error::syntax(
                    path,
                    line,
                    format!(
                        "vertex index {} is out of range; the file has {} vertices",
                        index + 1,
                        self.vertices
                    ),
                ));
            }
        }
        if let Some((index, line)) = self.max_normal_ref {
            if index >= self.normals {
                return Err(Error::syntax(
                    path,
                    line,
                    format!(
                        "normal index {} is out of range; the file has {} normals",
                        index + 1,
                        self.normals
                    ),
                ));
            }
        }
        Ok(())
    }

    /// True when every vertex is paired with exactly one normal by the corners.
    fn table_covers_all(&self) -> bool {
        !self.conflict
            && self.vertices > 0
            && self.map.len() as u64 == self.vertices
            && self.map.iter().all(|&n| n != NO_NORMAL)
    }
}

fn note_max(slot: &mut Option<(u64, u64)>, index: u64, line: u64) {
    if slot.map_or(true, |(max, _)| index > max) {
        *slot = Some((index, line));
    }
}

/// Reads every `vn` line of `path` into memory.
fn load_normals(path: &Path) -> Result<Vec<DVec3>> {
    let mut lines = TextLines::open(path)?;
    let mut normals = Vec::new();
    while let Some(line) = lines.next_data()? {
        if is_statement(&line, "vn") {
            normals.push(parse_normal(&line)?);
        }
    }
    Ok(normals)
}

/// Parses a `vn nx ny nz` line.
fn parse_normal(line: &Line<'_>) -> Result<DVec3> {
    let tokens: Vec<&str> = line.text.split_ascii_whitespace().skip(1).collect();
    if tokens.len() < 3 {
        return Err(line.error(format!(
            "normal: expected 3 values (vn nx ny nz), found {}",
            tokens.len()
        )));
    }
    line.parse_vec3(&tokens[..3], "a normal")
}

/// Parses a `v` line into `chunk`.
fn push_vertex(line: &Line<'_>, index: u64, colors: bool, chunk: &mut PointChunk) -> Result<()> {
    let tokens: Vec<&str> = line.text.split_ascii_whitespace().skip(1).collect();
    if tokens.len() < 3 {
        return Err(line.error(format!(
            "vertex {index}: expected 3 coordinates (v x y z), found {}",
            tokens.len()
        )));
    }
    chunk
        .positions
        .push(line.parse_vec3(&tokens[..3], format_args!("vertex {index}"))?);
    if colors {
        if tokens.len() < 6 {
            return Err(line.error(format!(
                "vertex {index}: expected a colour (v x y z r g b) like the first vertex, found {} values",
                tokens.len()
            )));
        }
        let rgb = line.parse_vec3(&tokens[3..6], format_args!("vertex {index}'s colour"))?;
        let scale = if rgb.max_element() > 1.0 { 1.0 } else { 255.0 };
        let c = (rgb * scale)
            .clamp(DVec3::ZERO, DVec3::splat(255.0))
            .round();
        chunk.colors.push([c.x as u8, c.y as u8, c.z as u8]);
    }
    Ok(())
}

/// True when `line` is a statement with keyword `keyword`.
fn is_statement(line: &Line<'_>, keyword: &str) -> bool {
    line.text.split_ascii_whitespace().next() == Some(keyword)
}

/// An OBJ file being streamed: vertices in one pass, faces in another.
pub struct ObjReader {
    path: PathBuf,
    schema: PointSchema,
    scan: Scan,
    vertex_lines: TextLines<BufReader<File>>,
    normals: Normals,
    vertices_read: u64,
    face_lines: Option<FacePass>,
}

/// The state of the face pass: its cursor and how many `v`/`vn` lines it has passed.
struct FacePass {
    lines: TextLines<BufReader<File>>,
    vertices_seen: u64,
    normals_seen: u64,
    faces_read: u64,
}

impl ObjReader {
    /// Opens `path` and scans it once for counts, colours and vertex normals.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read; `Error::Syntax` naming the line for a
    /// malformed face or an index out of range.
    pub fn open(path: &Path) -> Result<Self> {
        let mut scan = Scan::run(path)?;
        let normals = if scan.normals == 0 {
            Normals::None
        } else if scan.identity && scan.normals == scan.vertices {
            Normals::Streamed(Box::new(TextLines::open(path)?))
        } else if scan.table_covers_all() {
            let map = std::mem::take(&mut scan.map);
            Normals::Table {
                map,
                normals: load_normals(path)?,
            }
        } else {
            Normals::None
        };
        scan.map = Vec::new();
        let schema = PointSchema {
            position_type: ScalarType::F64,
            normal_type: (!matches!(normals, Normals::None)).then_some(ScalarType::F64),
            has_colors: scan.colors,
            extras: Vec::new(),
        };
        Ok(ObjReader {
            path: path.to_path_buf(),
            schema,
            scan,
            vertex_lines: TextLines::open(path)?,
            normals,
            vertices_read: 0,
            face_lines: None,
        })
    }

    /// The normal of the vertex just read (index `vertex`).
    fn next_normal(&mut self, vertex: u64) -> Result<Option<DVec3>> {
        match &mut self.normals {
            Normals::None => Ok(None),
            Normals::Streamed(lines) => loop {
                let Some(line) = lines.next_data()? else {
                    return Err(lines.error_after(format!(
                        "unexpected end of file; expected the normal of vertex {vertex}"
                    )));
                };
                if is_statement(&line, "vn") {
                    return parse_normal(&line).map(Some);
                }
            },
            Normals::Table { map, normals } => {
                let n = usize::try_from(vertex)
                    .ok()
                    .and_then(|v| map.get(v))
                    .and_then(|&n| normals.get(n as usize))
                    .ok_or_else(|| {
                        Error::format(&self.path, format!("vertex {vertex} has no normal"))
                    })?;
                Ok(Some(*n))
            }
        }
    }
}

impl PointSource for ObjReader {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        Some(self.scan.vertices)
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        chunk.clear();
        let colors = self.schema.has_colors;
        while chunk.len() < max {
            let index = self.vertices_read;
            let found = loop {
                match self.vertex_lines.next_data()? {
                    None => break false,
                    Some(line) if is_statement(&line, "v") => {
                        push_vertex(&line, index, colors, chunk)?;
                        break true;
                    }
                    Some(_) => {}
                }
            };
            if !found {
                break;
            }
            if let Some(n) = self.next_normal(index)? {
                chunk.normals.push(n);
            }
            self.vertices_read += 1;
        }
        Ok(chunk.len())
    }

    fn info(&self) -> SourceInfo {
        let mut properties: Vec<String> = ["x", "y", "z"].map(|a| format!("double {a}")).into();
        if self.schema.has_normals() {
            properties.extend(["nx", "ny", "nz"].map(|a| format!("double {a}")));
        }
        if self.schema.has_colors {
            properties.extend(["red", "green", "blue"].map(|a| format!("uchar {a}")));
        }
        SourceInfo {
            format: "OBJ".into(),
            encoding: "ascii".into(),
            elements: vec![
                ElementInfo {
                    name: "vertex".into(),
                    count: self.scan.vertices,
                    properties,
                },
                ElementInfo {
                    name: "face".into(),
                    count: self.scan.faces,
                    properties: vec!["list int vertex_indices".into()],
                },
            ],
            comments: vec![format!("{} vn lines", self.scan.normals)],
        }
    }
}

impl MeshSource for ObjReader {
    fn face_count(&self) -> Option<u64> {
        Some(self.scan.faces)
    }

    fn read_faces(&mut self, faces: &mut FaceList, max: usize) -> Result<usize> {
        faces.clear();
        if self.face_lines.is_none() {
            self.face_lines = Some(FacePass {
                lines: TextLines::open(&self.path)?,
                vertices_seen: 0,
                normals_seen: 0,
                faces_read: 0,
            });
        }
        let limits = (Some(self.scan.vertices), Some(self.scan.normals));
        let pass = self
            .face_lines
            .as_mut()
            .expect("the face pass was opened above");
        let mut corners = Vec::new();
        while faces.len() < max {
            let Some(line) = pass.lines.next_data()? else {
                break;
            };
            match line.text.split_ascii_whitespace().next() {
                Some("v") => pass.vertices_seen += 1,
                Some("vn") => pass.normals_seen += 1,
                Some("f") => {
                    corners.clear();
                    for token in face_tokens(&line)? {
                        let seen = (pass.vertices_seen, pass.normals_seen);
                        let corner = parse_corner(&line, token, seen, limits)?;
                        // The limit is the vertex count, which read_chunk keeps below 2^32.
                        corners.push(u32::try_from(corner.vertex).map_err(|_| {
                            line.error("vertex index exceeds the 2^32 a face can address")
                        })?);
                    }
                    faces.push(&corners);
                    pass.faces_read += 1;
                }
                _ => {}
            }
        }
        Ok(faces.len())
    }
}

/// Writes an OBJ file: vertices as they come, faces spooled and appended at `finish`.
pub struct ObjWriter {
    file: AtomicFile,
    schema: PointSchema,
    faces: BufWriter<File>,
    line: String,
}

impl ObjWriter {
    /// Starts writing `path`; normals and colours are written when `schema` has them.
    ///
    /// # Errors
    /// `Error::Io` when the temporary or spool file cannot be created.
    pub fn create(path: &Path, schema: &PointSchema, _options: &WriteOptions) -> Result<Self> {
        let mut file = AtomicFile::create(path)?;
        file.write_all(b"# written by octosurf\n")?;
        Ok(ObjWriter {
            file,
            schema: schema.clone(),
            faces: spool_beside(path)?,
            line: String::new(),
        })
    }
}

impl MeshSink for ObjWriter {
    fn write_vertices(&mut self, vertices: &PointChunk) -> Result<()> {
        check_chunk(self.file.target(), &self.schema, vertices)?;
        for i in 0..vertices.len() {
            self.line.clear();
            self.line.push('v');
            push_vec3_as(
                &mut self.line,
                self.schema.position_type,
                vertices.positions[i],
            );
            if self.schema.has_colors {
                for c in vertices.colors[i] {
                    self.line.push(' ');
                    push_f64(&mut self.line, f64::from(c) / 255.0);
                }
            }
            if self.schema.has_normals() {
                self.line.push_str("\nvn");
                push_vec3(&mut self.line, vertices.normals[i]);
            }
            self.line.push('\n');
            let line = std::mem::take(&mut self.line);
            let written = self.file.write_all(line.as_bytes());
            self.line = line;
            written?;
        }
        Ok(())
    }

    fn write_faces(&mut self, faces: &FaceList) -> Result<()> {
        let normals = self.schema.has_normals();
        for face in faces.iter() {
            self.line.clear();
            self.line.push('f');
            for &i in face {
                let one_based = u64::from(i) + 1;
                if normals {
                    let _ = write!(self.line, " {one_based}//{one_based}");
                } else {
                    let _ = write!(self.line, " {one_based}");
                }
            }
            self.line.push('\n');
            self.faces
                .write_all(self.line.as_bytes())
                .map_err(|e| Error::io(self.file.temp_path(), e))?;
        }
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<()> {
        let ObjWriter {
            mut file, faces, ..
        } = *self;
        let temp = file.temp_path().to_path_buf();
        append_spool(faces, file.writer()).map_err(|e| Error::io(&temp, e))?;
        file.commit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(text: &str) -> Line<'_> {
        Line {
            text,
            number: 7,
            path: Path::new("t.obj"),
        }
    }

    #[test]
    fn corners_resolve_all_forms_and_relative_indices() {
        let l = line("f");
        let c = parse_corner(&l, "3//2", (5, 5), (None, None)).expect("valid");
        assert_eq!((c.vertex, c.normal), (2, Some(1)));
        let c = parse_corner(&l, "-1/4/-2", (5, 3), (None, None)).expect("valid");
        assert_eq!((c.vertex, c.normal), (4, Some(1)));
        let c = parse_corner(&l, "2/9", (5, 0), (None, None)).expect("valid");
        assert_eq!((c.vertex, c.normal), (1, None));
        assert!(parse_corner(&l, "0", (5, 0), (None, None)).is_err());
        assert!(parse_corner(&l, "-6", (5, 0), (None, None)).is_err());
        assert!(parse_corner(&l, "6", (5, 0), (Some(5), None)).is_err());
        assert!(parse_corner(&l, "1/2/3/4", (5, 5), (None, None)).is_err());
    }
}
