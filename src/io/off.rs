//! OFF meshes (Geomview's Object File Format): the `OFF`, `COFF`, `NOFF` and `CNOFF` variants
//! (plus `ST` texture coordinates, which are skipped), read line by line and written with
//! shortest round-trip floats.
//!
//! Reading: `#` comments may appear anywhere and blank lines are skipped; the counts
//! (`vertices faces [edges]`) may follow the keyword on its own line or sit on the next data
//! line. Each vertex line is `x y z [nx ny nz] [r g b [a]] [s t]`; a colour whose three values
//! are all integers is read as 0–255, otherwise as 0–1 floats (scaled and rounded). Each face
//! line is `n i1 … in` with `n >= 3`; anything after the indices (per-face colours) is ignored.
//! Because faces follow the vertices, `read_faces` continues the same pass over the file.
//! Positions and normals are `f64` in memory and in the schema (`F64`, text).
//!
//! Writing: the header needs both counts, so vertex and face lines are spooled beside the
//! target and assembled under the header at `finish`. Colours are written as `r g b 255`
//! integers; extras are dropped (OFF cannot hold them).
//!
//! This module owns the OFF syntax only; the text helpers live in `io::xyz`.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Seek, Write};
use std::path::Path;

use crate::core::{FaceList, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::atomic::{spool_beside, AtomicFile};
use crate::io::xyz::{check_chunk, push_vec3, push_vec3_as, Line, TextLines};
use crate::io::{ElementInfo, MeshSink, MeshSource, PointSource, SourceInfo, WriteOptions};

/// Which optional columns an OFF file's vertices have, from its keyword.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct OffLayout {
    texcoords: bool,
    colors: bool,
    normals: bool,
}

impl OffLayout {
    /// Parses a keyword such as `OFF`, `COFF`, `NOFF`, `CNOFF` or `STCNOFF`.
    fn parse(keyword: &str) -> std::result::Result<OffLayout, String> {
        let Some(prefix) = keyword.strip_suffix("OFF") else {
            return Err(format!(
                "expected the OFF keyword (OFF, COFF, NOFF, CNOFF), found {keyword:?}"
            ));
        };
        let mut layout = OffLayout::default();
        let mut rest = prefix;
        if let Some(r) = rest.strip_prefix("ST") {
            layout.texcoords = true;
            rest = r;
        }
        if let Some(r) = rest.strip_prefix('C') {
            layout.colors = true;
            rest = r;
        }
        if let Some(r) = rest.strip_prefix('N') {
            layout.normals = true;
            rest = r;
        }
        match rest {
            "" => Ok(layout),
            "4" | "n" | "4n" => Err(format!(
                "{keyword}: 4-D and n-D OFF files are not supported; expected 3-D vertices"
            )),
            _ => Err(format!(
                "unknown OFF keyword {keyword:?}; expected [ST][C][N]OFF"
            )),
        }
    }

    /// The keyword for this layout.
    fn keyword(self) -> String {
        let mut k = String::new();
        if self.texcoords {
            k.push_str("ST");
        }
        if self.colors {
            k.push('C');
        }
        if self.normals {
            k.push('N');
        }
        k.push_str("OFF");
        k
    }

    /// Number of values a vertex line must have before the colour.
    fn base_columns(self) -> usize {
        if self.normals {
            6
        } else {
            3
        }
    }
}

/// The counts line of an OFF header.
struct Counts {
    vertices: u64,
    faces: u64,
    edges: u64,
}

/// Splits the header line into the keyword and whatever follows it on the same line
/// (`OFF8 6 12` has the counts glued to the keyword).
fn split_keyword(text: &str) -> (&str, &str) {
    let text = text.trim_start_matches(|c: char| c.is_ascii_whitespace());
    let first = text.split_ascii_whitespace().next().unwrap_or_default();
    // `first` is a prefix of `text`, so these offsets are on character boundaries.
    let end = first.find("OFF").map_or(first.len(), |i| i + 3);
    (&text[..end], &text[end..])
}

/// Parses `vertices faces [edges]`.
fn parse_counts(line: &Line<'_>, text: &str) -> Result<Counts> {
    let tokens: Vec<&str> = text.split_ascii_whitespace().collect();
    if tokens.len() < 2 || tokens.len() > 3 {
        return Err(line.error(format!(
            "expected the counts `vertices faces [edges]`, found {:?}",
            text.trim()
        )));
    }
    Ok(Counts {
        vertices: line.parse_u64(tokens[0], "the vertex count")?,
        faces: line.parse_u64(tokens[1], "the face count")?,
        edges: match tokens.get(2) {
            Some(t) => line.parse_u64(t, "the edge count")?,
            None => 0,
        },
    })
}

/// Parses an OFF colour: three integers are 0–255, otherwise 0–1 floats.
fn parse_color(line: &Line<'_>, tokens: &[&str]) -> Result<[u8; 3]> {
    let integers = tokens.iter().all(|t| t.bytes().all(|b| b.is_ascii_digit()));
    let mut rgb = [0u8; 3];
    for (out, token) in rgb.iter_mut().zip(tokens) {
        *out = if integers {
            let v = line.parse_u64(token, "a colour")?;
            u8::try_from(v)
                .map_err(|_| line.error(format!("colour value {v} is out of range 0..=255")))?
        } else {
            let v = line.parse_f64(token, "a colour")?;
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        };
    }
    Ok(rgb)
}

/// An OFF file being read: vertices, then faces, in one pass.
pub struct OffReader {
    lines: TextLines<BufReader<File>>,
    schema: PointSchema,
    layout: OffLayout,
    keyword: String,
    counts: Counts,
    vertices_read: u64,
    faces_read: u64,
}

impl OffReader {
    /// Opens `path` and reads its header (keyword and counts).
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read; `Error::Syntax` naming the line when the
    /// keyword or the counts are missing or malformed.
    pub fn open(path: &Path) -> Result<Self> {
        let mut lines = TextLines::open(path)?;
        let (keyword, layout, same_line_counts) = {
            let line = lines
                .next_data()?
                .ok_or_else(|| Error::format(path, "empty file; expected the OFF keyword"))?;
            let (keyword, rest) = split_keyword(line.text);
            let layout = OffLayout::parse(keyword).map_err(|m| line.error(m))?;
            let counts = if rest.trim().is_empty() {
                None
            } else {
                Some(parse_counts(&line, rest)?)
            };
            (keyword.to_string(), layout, counts)
        };
        let counts = match same_line_counts {
            Some(c) => c,
            None => {
                let missing = lines.error_after("unexpected end of file; expected the counts");
                let line = lines.next_data()?.ok_or(missing)?;
                parse_counts(&line, line.text)?
            }
        };
        let schema = PointSchema {
            position_type: ScalarType::F64,
            normal_type: layout.normals.then_some(ScalarType::F64),
            has_colors: layout.colors,
            extras: Vec::new(),
        };
        Ok(OffReader {
            lines,
            schema,
            layout,
            keyword,
            counts,
            vertices_read: 0,
            faces_read: 0,
        })
    }

    /// The file being read.
    fn path(&self) -> &Path {
        self.lines.path()
    }

    /// Reads the next vertex line into `chunk`.
    fn read_vertex(&mut self, chunk: &mut PointChunk) -> Result<()> {
        let index = self.vertices_read;
        let total = self.counts.vertices;
        let layout = self.layout;
        let Some(line) = self.lines.next_data()? else {
            return Err(self.lines.error_after(format!(
                "unexpected end of file; expected vertex {index} of {total}"
            )));
        };
        let tokens: Vec<&str> = line.text.split_ascii_whitespace().collect();
        let base = layout.base_columns();
        let color_columns = if layout.colors { 3 } else { 0 };
        let needed = base + color_columns + if layout.texcoords { 2 } else { 0 };
        if tokens.len() < needed {
            return Err(line.error(format!(
                "vertex {index}: expected at least {needed} values, found {}",
                tokens.len()
            )));
        }
        chunk
            .positions
            .push(line.parse_vec3(&tokens[..3], format_args!("vertex {index}"))?);
        if layout.normals {
            chunk
                .normals
                .push(line.parse_vec3(&tokens[3..6], format_args!("vertex {index}'s normal"))?);
        }
        if layout.colors {
            chunk
                .colors
                .push(parse_color(&line, &tokens[base..base + 3])?);
        }
        self.vertices_read += 1;
        Ok(())
    }

    /// Reads the next face line into `faces`, checking its indices.
    fn read_face(&mut self, faces: &mut FaceList, corners: &mut Vec<u32>) -> Result<()> {
        let index = self.faces_read;
        let total = self.counts.faces;
        let vertex_count = self.counts.vertices;
        let Some(line) = self.lines.next_data()? else {
            return Err(self.lines.error_after(format!(
                "unexpected end of file; expected face {index} of {total}"
            )));
        };
        let mut tokens = line.text.split_ascii_whitespace();
        let n = line.parse_u64(
            tokens.next().unwrap_or_default(),
            format_args!("face {index}'s corner count"),
        )?;
        if n < 3 {
            return Err(line.error(format!("face {index} has {n} corners; expected at least 3")));
        }
        corners.clear();
        for k in 0..n {
            let token = tokens.next().ok_or_else(|| {
                line.error(format!(
                    "face {index}: expected {n} vertex indices, found {k}"
                ))
            })?;
            let i = line.parse_u64(token, format_args!("face {index}'s vertex index"))?;
            if i >= vertex_count {
                return Err(line.error(format!(
                    "face {index}: vertex index {i} is out of range; the file has {vertex_count} vertices"
                )));
            }
            // vertex_count fits u32 when it was accepted at the first vertex read.
            corners.push(u32::try_from(i).map_err(|_| line.error("vertex index exceeds u32"))?);
        }
        faces.push(corners);
        self.faces_read += 1;
        Ok(())
    }
}

impl PointSource for OffReader {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        Some(self.counts.vertices)
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        chunk.clear();
        if self.counts.vertices > u64::from(u32::MAX) {
            return Err(Error::unsupported(
                self.path(),
                format!(
                    "{} vertices exceed the 2^32 that face indices can address",
                    self.counts.vertices
                ),
            ));
        }
        while chunk.len() < max && self.vertices_read < self.counts.vertices {
            self.read_vertex(chunk)?;
        }
        Ok(chunk.len())
    }

    fn info(&self) -> SourceInfo {
        let mut properties: Vec<String> = ["x", "y", "z"].map(|a| format!("double {a}")).into();
        if self.layout.normals {
            properties.extend(["nx", "ny", "nz"].map(|a| format!("double {a}")));
        }
        if self.layout.colors {
            properties.extend(["red", "green", "blue"].map(|a| format!("uchar {a}")));
        }
        SourceInfo {
            format: "OFF".into(),
            encoding: "ascii".into(),
            elements: vec![
                ElementInfo {
                    name: "vertex".into(),
                    count: self.counts.vertices,
                    properties,
                },
                ElementInfo {
                    name: "face".into(),
                    count: self.counts.faces,
                    properties: vec!["list int vertex_indices".into()],
                },
            ],
            comments: vec![format!(
                "keyword {}, edge count {}",
                self.keyword, self.counts.edges
            )],
        }
    }
}

impl MeshSource for OffReader {
    fn face_count(&self) -> Option<u64> {
        Some(self.counts.faces)
    }

    fn read_faces(&mut self, faces: &mut FaceList, max: usize) -> Result<usize> {
        faces.clear();
        if self.vertices_read < self.counts.vertices {
            // Skip the vertices nobody asked for; they precede the faces.
            let mut scratch = PointChunk::default();
            while self.read_chunk(&mut scratch, crate::io::DEFAULT_CHUNK)? > 0 {}
        }
        let mut corners = Vec::new();
        while faces.len() < max && self.faces_read < self.counts.faces {
            self.read_face(faces, &mut corners)?;
        }
        Ok(faces.len())
    }
}

/// Writes an OFF file; vertex and face lines are spooled and put under the header at
/// `finish`.
pub struct OffWriter {
    file: AtomicFile,
    schema: PointSchema,
    vertices: BufWriter<File>,
    faces: BufWriter<File>,
    vertex_count: u64,
    face_count: u64,
    line: String,
}

impl OffWriter {
    /// Starts writing `path`: `NOFF` when `schema` has normals, `COFF` with colours, `CNOFF`
    /// with both.
    ///
    /// # Errors
    /// `Error::Io` when the temporary or spool files cannot be created.
    pub fn create(path: &Path, schema: &PointSchema, _options: &WriteOptions) -> Result<Self> {
        Ok(OffWriter {
            file: AtomicFile::create(path)?,
            schema: schema.clone(),
            vertices: spool_beside(path)?,
            faces: spool_beside(path)?,
            vertex_count: 0,
            face_count: 0,
            line: String::new(),
        })
    }

    fn spool_error(&self, e: io::Error) -> Error {
        Error::io(self.file.temp_path(), e)
    }
}

impl MeshSink for OffWriter {
    fn write_vertices(&mut self, vertices: &PointChunk) -> Result<()> {
        check_chunk(self.file.target(), &self.schema, vertices)?;
        for i in 0..vertices.len() {
            self.line.clear();
            push_vec3_as(
                &mut self.line,
                self.schema.position_type,
                vertices.positions[i],
            );
            if self.schema.has_normals() {
                push_vec3(&mut self.line, vertices.normals[i]);
            }
            if self.schema.has_colors {
                let [r, g, b] = vertices.colors[i];
                let _ = write!(self.line, " {r} {g} {b} 255");
            }
            self.line.push('\n');
            let bytes = &self.line.as_bytes()[1..];
            if let Err(e) = self.vertices.write_all(bytes) {
                return Err(self.spool_error(e));
            }
        }
        self.vertex_count += vertices.len() as u64;
        Ok(())
    }

    fn write_faces(&mut self, faces: &FaceList) -> Result<()> {
        for face in faces.iter() {
            self.line.clear();
            let _ = write!(self.line, "{}", face.len());
            for i in face {
                let _ = write!(self.line, " {i}");
            }
            self.line.push('\n');
            if let Err(e) = self.faces.write_all(self.line.as_bytes()) {
                return Err(self.spool_error(e));
            }
        }
        self.face_count += faces.len() as u64;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<()> {
        let OffWriter {
            mut file,
            schema,
            vertices,
            faces,
            vertex_count,
            face_count,
            ..
        } = *self;
        let layout = OffLayout {
            texcoords: false,
            colors: schema.has_colors,
            normals: schema.has_normals(),
        };
        let header = format!("{}\n{vertex_count} {face_count} 0\n", layout.keyword());
        file.write_all(header.as_bytes())?;
        let temp = file.temp_path().to_path_buf();
        for spool in [vertices, faces] {
            append_spool(spool, file.writer()).map_err(|e| Error::io(&temp, e))?;
        }
        file.commit()
    }
}

/// Copies a spool file's whole content to `out`.
pub(crate) fn append_spool(spool: BufWriter<File>, out: &mut impl Write) -> io::Result<()> {
    let mut spool = spool.into_inner().map_err(|e| e.into_error())?;
    spool.rewind()?;
    io::copy(&mut spool, out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_parse_to_layouts() {
        let l = OffLayout::parse("CNOFF").expect("valid");
        assert!(l.colors && l.normals && !l.texcoords);
        assert_eq!(l.keyword(), "CNOFF");
        assert!(OffLayout::parse("NOFF").expect("valid").normals);
        assert!(OffLayout::parse("STOFF").expect("valid").texcoords);
        assert!(OffLayout::parse("4OFF").is_err());
        assert!(OffLayout::parse("PLY").is_err());
    }

    #[test]
    fn counts_glued_to_the_keyword_split_off() {
        assert_eq!(split_keyword("\t  OFF8 6 12"), ("OFF", "8 6 12"));
        assert_eq!(split_keyword("COFF"), ("COFF", ""));
        assert_eq!(split_keyword("OFF 3 1 0"), ("OFF", " 3 1 0"));
        let (keyword, _) = split_keyword("\u{a0}OFF 3 1");
        assert!(OffLayout::parse(keyword).is_err());
    }
}
