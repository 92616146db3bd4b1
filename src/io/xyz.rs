//! XYZ text point clouds (`x y z [nx ny nz]` per line), and the line-oriented text helpers
//! that the OFF, OBJ and PCD readers share (numbered lines with `#` comments stripped, number
//! parsing with errors naming the line, shortest round-trip float printing).
//!
//! The reader streams line by line. Columns may be separated by whitespace or commas; the
//! first data line decides whether the file has normals (3 or 6 columns) and every later line
//! must have the same count. Positions and normals are `f64` (schema type `F64`). The writer
//! prints each value in the shortest form that parses back to the same `f64`, so a write/read
//! round trip is exact. XYZ holds no faces, colours or extras: a sink drops them.
//!
//! This module does not know about meshes beyond ignoring faces.

use std::fmt::Display;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::core::{FaceList, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::atomic::AtomicFile;
use crate::io::{ElementInfo, MeshSink, PointSource, SourceInfo, WriteOptions};

/// Input buffer size for text readers.
pub(crate) const READ_BUFFER: usize = 1 << 16;

/// A text file read line by line, counting lines from 1.
pub(crate) struct TextLines<R> {
    reader: R,
    path: PathBuf,
    number: u64,
    buffer: Vec<u8>,
}

/// One line of a text file: its text (comment stripped, trimmed), number and file.
pub(crate) struct Line<'a> {
    pub text: &'a str,
    pub number: u64,
    pub path: &'a Path,
}

impl TextLines<BufReader<File>> {
    /// Opens `path` for line-by-line reading.
    pub(crate) fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        Ok(TextLines::new(
            BufReader::with_capacity(READ_BUFFER, file),
            path,
        ))
    }
}

impl<R: BufRead> TextLines<R> {
    /// Reads lines of `reader`, naming `path` in errors.
    pub(crate) fn new(reader: R, path: &Path) -> Self {
        TextLines {
            reader,
            path: path.to_path_buf(),
            number: 0,
            buffer: Vec::new(),
        }
    }

    /// The file being read.
    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// A syntax error at the line after the last one read (e.g. an unexpected end of file).
    pub(crate) fn error_after(&self, message: impl Into<String>) -> Error {
        Error::syntax(&self.path, self.number + 1, message)
    }

    /// The reader, positioned just after the last line returned.
    pub(crate) fn into_inner(self) -> R {
        self.reader
    }

    /// Reads the next line into the buffer and checks it is UTF-8; false at the end.
    fn advance(&mut self) -> Result<bool> {
        self.buffer.clear();
        let n = self
            .reader
            .read_until(b'\n', &mut self.buffer)
            .map_err(|e| Error::io(&self.path, e))?;
        if n == 0 {
            return Ok(false);
        }
        self.number += 1;
        if std::str::from_utf8(&self.buffer).is_err() {
            return Err(Error::syntax(
                &self.path,
                self.number,
                "line is not valid UTF-8 text",
            ));
        }
        Ok(true)
    }

    /// The text of the line last read by `advance`.
    fn current(&self) -> &str {
        std::str::from_utf8(&self.buffer).expect("advance checked the line is UTF-8")
    }

    /// The line last read, as a `Line` holding `text`'s byte range `range`.
    fn line_at(&self, range: std::ops::Range<usize>) -> Line<'_> {
        Line {
            text: &self.current()[range],
            number: self.number,
            path: &self.path,
        }
    }

    /// The next line that holds data: a `#` and what follows it are removed, surrounding
    /// whitespace trimmed, and blank lines skipped. `None` at the end of the file.
    pub(crate) fn next_data(&mut self) -> Result<Option<Line<'_>>> {
        loop {
            if !self.advance()? {
                return Ok(None);
            }
            let range = data_range(self.current());
            if !range.is_empty() {
                return Ok(Some(self.line_at(range)));
            }
        }
    }
}

/// The byte range of `text` that holds data: before any `#`, without surrounding whitespace.
fn data_range(text: &str) -> std::ops::Range<usize> {
    let data = strip_comment(text);
    let start = data.len() - data.trim_start().len();
    let end = data.trim_end().len();
    if end <= start {
        0..0
    } else {
        start..end
    }
}

/// `text` up to (not including) the first `#`.
pub(crate) fn strip_comment(text: &str) -> &str {
    match text.find('#') {
        Some(i) => &text[..i],
        None => text,
    }
}

impl Line<'_> {
    /// A syntax error at this line.
    pub(crate) fn error(&self, message: impl Into<String>) -> Error {
        Error::syntax(self.path, self.number, message)
    }

    /// Parses `token` as a number (decimal, exponent, `nan`, `inf`), naming `what` on failure.
    /// `what` is formatted only on failure (pass `format_args!` for context).
    pub(crate) fn parse_f64(&self, token: &str, what: impl Display) -> Result<f64> {
        token.parse::<f64>().map_err(|_| {
            self.error(format!(
                "bad number {token:?} for {what}; expected a decimal number"
            ))
        })
    }

    /// Parses `token` as a non-negative integer, naming `what` on failure.
    pub(crate) fn parse_u64(&self, token: &str, what: impl Display) -> Result<u64> {
        token.parse::<u64>().map_err(|_| {
            self.error(format!(
                "bad value {token:?} for {what}; expected a non-negative integer"
            ))
        })
    }

    /// Parses the first three of `tokens` (which has at least three) as a vector.
    pub(crate) fn parse_vec3(&self, tokens: &[&str], what: impl Display + Copy) -> Result<DVec3> {
        Ok(DVec3::new(
            self.parse_f64(tokens[0], what)?,
            self.parse_f64(tokens[1], what)?,
            self.parse_f64(tokens[2], what)?,
        ))
    }
}

/// Appends `value` in the shortest decimal form that parses back to the same `f64`.
pub(crate) fn push_f64(out: &mut String, value: f64) {
    use std::fmt::Write as _;
    // `{:?}` prints the shortest round-trip representation (with an exponent when useful).
    let _ = write!(out, "{value:?}");
}

/// Appends `values` separated by single spaces, each preceded by a space.
pub(crate) fn push_vec3(out: &mut String, v: DVec3) {
    for value in v.to_array() {
        out.push(' ');
        push_f64(out, value);
    }
}

/// As [`push_vec3`], each value written as `ty` stores it: an `f32` schema's values in the
/// shortest text that reads back as the same `f32`.
pub(crate) fn push_vec3_as(out: &mut String, ty: ScalarType, v: DVec3) {
    if ty != ScalarType::F32 {
        return push_vec3(out, v);
    }
    use std::fmt::Write as _;
    for value in v.to_array() {
        let _ = write!(out, " {:?}", value as f32);
    }
}

/// Checks that `chunk` has the optional columns `schema` promises.
pub(crate) fn check_chunk(path: &Path, schema: &PointSchema, chunk: &PointChunk) -> Result<()> {
    let n = chunk.len();
    let normals_ok = !schema.has_normals() || chunk.normals.len() == n;
    let colors_ok = !schema.has_colors || chunk.colors.len() == n;
    let extras_ok = chunk.extras.len() >= schema.extras.len()
        && chunk.extras[..schema.extras.len()]
            .iter()
            .all(|c| c.len() == n);
    if normals_ok && colors_ok && extras_ok {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!(
            "{}: vertex chunk does not match the writer's schema (normals {}, colours {}, extras {})",
            path.display(),
            chunk.normals.len(),
            chunk.colors.len(),
            chunk.extras.len()
        )))
    }
}

/// An XYZ file read line by line.
pub struct XyzReader {
    lines: TextLines<BufReader<File>>,
    schema: PointSchema,
    columns: usize,
    /// The first data line, parsed at `open` to decide the columns, not yet handed out.
    pending: Option<(DVec3, DVec3)>,
}

impl XyzReader {
    /// Opens `path` and reads its first data line to decide whether it has normals.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be read; `Error::Syntax` when the first data line does
    /// not have 3 or 6 numbers.
    pub fn open(path: &Path) -> Result<Self> {
        let mut lines = TextLines::open(path)?;
        let (columns, pending) = match lines.next_data()? {
            None => (3, None),
            Some(line) => {
                let tokens = xyz_tokens(line.text);
                if tokens.len() != 3 && tokens.len() != 6 {
                    return Err(line.error(format!(
                        "expected 3 columns (x y z) or 6 (x y z nx ny nz), found {}",
                        tokens.len()
                    )));
                }
                let point = parse_xyz_line(&line, &tokens, tokens.len())?;
                (tokens.len(), Some(point))
            }
        };
        let schema = PointSchema {
            position_type: ScalarType::F64,
            normal_type: (columns == 6).then_some(ScalarType::F64),
            ..PointSchema::default()
        };
        Ok(XyzReader {
            lines,
            schema,
            columns,
            pending,
        })
    }
}

/// The columns of an XYZ line: separated by whitespace and/or commas.
fn xyz_tokens(text: &str) -> Vec<&str> {
    text.split(|c: char| c == ',' || c.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
        .collect()
}

/// Parses one XYZ line with the expected number of columns.
fn parse_xyz_line(line: &Line<'_>, tokens: &[&str], columns: usize) -> Result<(DVec3, DVec3)> {
    if tokens.len() != columns {
        return Err(line.error(format!(
            "expected {columns} columns like the first data line, found {}",
            tokens.len()
        )));
    }
    let position = line.parse_vec3(&tokens[..3], "a position")?;
    let normal = if columns == 6 {
        line.parse_vec3(&tokens[3..6], "a normal")?
    } else {
        DVec3::ZERO
    };
    Ok((position, normal))
}

impl PointSource for XyzReader {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        None
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        chunk.clear();
        let normals = self.columns == 6;
        let push = |chunk: &mut PointChunk, (p, n): (DVec3, DVec3)| {
            chunk.positions.push(p);
            if normals {
                chunk.normals.push(n);
            }
        };
        if max > 0 {
            if let Some(point) = self.pending.take() {
                push(chunk, point);
            }
        }
        while chunk.len() < max {
            let Some(line) = self.lines.next_data()? else {
                break;
            };
            let tokens = xyz_tokens(line.text);
            let point = parse_xyz_line(&line, &tokens, self.columns)?;
            push(chunk, point);
        }
        Ok(chunk.len())
    }

    fn info(&self) -> SourceInfo {
        let mut properties = vec!["double x".into(), "double y".into(), "double z".into()];
        if self.columns == 6 {
            properties.extend(["double nx".into(), "double ny".into(), "double nz".into()]);
        }
        SourceInfo {
            format: "XYZ".into(),
            encoding: "ascii".into(),
            elements: vec![ElementInfo {
                name: "vertex".into(),
                count: 0,
                properties,
            }],
            comments: vec!["point count is known only after reading".into()],
        }
    }
}

/// Writes an XYZ file: one `x y z [nx ny nz]` line per point. Faces, colours and extras are
/// dropped (XYZ cannot hold them).
pub struct XyzWriter {
    file: AtomicFile,
    schema: PointSchema,
    line: String,
}

impl XyzWriter {
    /// Starts writing `path`; normals are written when `schema` has them.
    ///
    /// # Errors
    /// `Error::Io` when the temporary file cannot be created.
    pub fn create(path: &Path, schema: &PointSchema, _options: &WriteOptions) -> Result<Self> {
        Ok(XyzWriter {
            file: AtomicFile::create(path)?,
            schema: schema.clone(),
            line: String::new(),
        })
    }
}

impl MeshSink for XyzWriter {
    fn write_vertices(&mut self, vertices: &PointChunk) -> Result<()> {
        check_chunk(self.file.target(), &self.schema, vertices)?;
        let normals = self.schema.has_normals();
        let temp = self.file.temp_path().to_path_buf();
        for (i, &p) in vertices.positions.iter().enumerate() {
            self.line.clear();
            push_vec3(&mut self.line, p);
            if normals {
                push_vec3(&mut self.line, vertices.normals[i]);
            }
            self.line.push('\n');
            // Skip the leading space that `push_vec3` puts before the first value.
            self.file
                .writer()
                .write_all(&self.line.as_bytes()[1..])
                .map_err(|e| Error::io(&temp, e))?;
        }
        Ok(())
    }

    fn write_faces(&mut self, _faces: &FaceList) -> Result<()> {
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<()> {
        self.file.commit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines_of(text: &str) -> TextLines<&[u8]> {
        TextLines::new(text.as_bytes(), Path::new("test.txt"))
    }

    #[test]
    fn data_lines_skip_comments_and_blanks_and_keep_numbers() {
        let mut lines = lines_of("# head\n\n  1 2 3 # tail\r\n\t\n4 5 6");
        let first = lines.next_data().expect("read").expect("a line");
        assert_eq!((first.text, first.number), ("1 2 3", 3));
        let second = lines.next_data().expect("read").expect("a line");
        assert_eq!((second.text, second.number), ("4 5 6", 5));
        assert!(lines.next_data().expect("read").is_none());
    }

    #[test]
    fn shortest_floats_parse_back_exactly() {
        for v in [0.1, -0.0, 1e300, 5e-324, 123456.789, f64::MAX, 1.0 / 3.0] {
            let mut s = String::new();
            push_f64(&mut s, v);
            assert_eq!(
                s.parse::<f64>().expect("parses").to_bits(),
                v.to_bits(),
                "{s}"
            );
        }
    }

    #[test]
    fn columns_split_on_commas_and_spaces() {
        assert_eq!(xyz_tokens("1, 2,3\t4 ,5 6"), ["1", "2", "3", "4", "5", "6"]);
    }
}
