//! The streaming PLY reader: `PlyReader` hands out the `vertex` element in chunks
//! (`PointSource`) and the faces of the `face` (or `tristrips`) element in chunks
//! (`MeshSource`), reading any encoding and skipping every other element cheaply.
//!
//! How the vertex schema comes from the header, and the decoding plans, are in `plan.rs`.
//!
//! Elements may come in any order. The reader remembers where each element it has passed
//! starts and where each stream stopped, and seeks: when the face element precedes the vertex
//! element, `read_chunk` skips the faces once and `read_faces` seeks back to them. Nothing is
//! buffered beyond one read buffer and one chunk.
//!
//! Binary elements whose properties are all scalars are skipped by seeking and the vertex
//! element is decoded column by column straight from the read buffer with decoders chosen
//! once per file (`decode.rs`); ASCII bodies are read line by line, one element per line (a
//! missing trailing list counts as empty and values after the last property are ignored, as
//! some exporters write them).
//!
//! When the face streams end, the reader skips whatever elements follow, so a file truncated
//! in a trailing element it does not use is still reported.
//!
//! This file does not parse the header (`header.rs`), build decoding plans (`plan.rs`) or
//! write files (`writer.rs`).

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::decode;
use super::header::{parse_header, Encoding, Header, PropertyKind};
use super::plan::{
    face_sources, fixed_plan, read_fixed_records, reset_chunk, vertex_schema, FaceSource,
    FixedError, FixedPlan, Slot, VertexRecord,
};
use super::stream::{ByteStream, DEFAULT_BUFFER};
use crate::core::{FaceList, PointChunk, PointSchema, ScalarType};
use crate::error::{Error, Result};
use crate::io::{ElementInfo, MeshSource, PointSource, SourceInfo};

/// A PLY file opened for streaming. See the module documentation for the mapping from
/// properties to the point schema.
pub struct PlyReader {
    path: PathBuf,
    header: Header,
    schema: PointSchema,
    stream: ByteStream,
    /// Where the stream is: element (in file order; `elements.len()` past the last), instance.
    at_element: usize,
    at_index: u64,
    /// ASCII lines consumed so far (header included), for error messages.
    line: u64,
    /// Where each element starts, once known.
    starts: Vec<Option<Mark>>,
    vertices: Option<VertexPlan>,
    vertex_progress: Progress,
    face_sources: Vec<FaceSource>,
    /// Which face source is being read, and how far.
    face_source: usize,
    face_progress: Progress,
    /// Triangles decoded from a strip but not yet handed out.
    pending: Vec<[u32; 3]>,
    pending_next: usize,
    scratch_line: Vec<u8>,
    scratch_values: Vec<f64>,
    scratch_face: Vec<u32>,
    /// Property kinds per element, for walking binary records without borrowing the header.
    kinds: Vec<Vec<PropertyKind>>,
    body_checked: bool,
    failed: bool,
}

/// A place in the file: byte offset and ASCII lines consumed before it.
#[derive(Clone, Copy, Debug)]
struct Mark {
    offset: u64,
    line: u64,
}

/// How far one stream (vertices, or one face source) has read.
#[derive(Clone, Copy, Debug, Default)]
struct Progress {
    done: u64,
    resume: Option<Mark>,
}

struct VertexPlan {
    element: usize,
    count: u64,
    /// One slot per property of the element.
    slots: Vec<Slot>,
    /// Present for binary elements whose properties are all scalars.
    fixed: Option<FixedPlan>,
}

impl PlyReader {
    /// Opens `path` and parses its header; the body is read only on demand.
    ///
    /// # Errors
    /// `Error::Io` when the file cannot be opened or read; `Error::Syntax` (with the line) for
    /// a malformed header; `Error::Format` when the vertex element lacks `x`, `y` or `z`, or
    /// the face element has no integer `vertex_indices` / `vertex_index` list.
    pub fn open(path: &Path) -> Result<PlyReader> {
        PlyReader::open_with_buffer(path, DEFAULT_BUFFER)
    }

    /// As `open`, with a read buffer of `buffer` bytes (tests use tiny buffers to exercise
    /// refills).
    ///
    /// # Errors
    /// As `open`.
    pub fn open_with_buffer(path: &Path, buffer: usize) -> Result<PlyReader> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let header = parse_header(&mut BufReader::with_capacity(1 << 16, file), path)?;
        let binary = header.encoding != Encoding::Ascii;
        let big_endian = header.encoding == Encoding::BinaryBigEndian;
        let (schema, vertices) = match header.element("vertex") {
            Some((index, element)) => {
                let (schema, slots) = vertex_schema(element, path)?;
                let fixed = if binary {
                    fixed_plan(element, &slots, big_endian)
                } else {
                    None
                };
                let plan = VertexPlan {
                    element: index,
                    count: element.count,
                    slots,
                    fixed,
                };
                (schema, Some(plan))
            }
            None => (PointSchema::default(), None),
        };
        let face_sources = face_sources(&header, path)?;
        let stream = ByteStream::open(path, header.body_offset, buffer)?;
        let mut starts = vec![None; header.elements.len()];
        if let Some(first) = starts.first_mut() {
            *first = Some(Mark {
                offset: header.body_offset,
                line: header.header_lines,
            });
        }
        let kinds = header
            .elements
            .iter()
            .map(|e| e.properties.iter().map(|p| p.kind).collect())
            .collect();
        Ok(PlyReader {
            path: path.to_path_buf(),
            line: header.header_lines,
            header,
            schema,
            stream,
            at_element: 0,
            at_index: 0,
            starts,
            vertices,
            vertex_progress: Progress::default(),
            face_sources,
            face_source: 0,
            face_progress: Progress::default(),
            pending: Vec::new(),
            pending_next: 0,
            scratch_line: Vec::new(),
            scratch_values: Vec::new(),
            scratch_face: Vec::new(),
            kinds,
            body_checked: false,
            failed: false,
        })
    }

    /// The parsed header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    fn vertex_count(&self) -> u64 {
        self.vertices.as_ref().map_or(0, |v| v.count)
    }

    fn is_ascii(&self) -> bool {
        self.header.encoding == Encoding::Ascii
    }

    fn big_endian(&self) -> bool {
        self.header.encoding == Encoding::BinaryBigEndian
    }

    /// Runs `read`, and refuses further reads once one has failed (the position is unknown).
    fn guarded<T>(&mut self, read: impl FnOnce(&mut Self) -> Result<T>) -> Result<T> {
        if self.failed {
            return Err(Error::format(
                &self.path,
                "reading stopped at an earlier error",
            ));
        }
        let result = read(self);
        self.failed = result.is_err();
        result
    }

    // ----- positioning -----

    /// Moves the stream to where a stream with `progress` in `element` stopped.
    fn position_at(&mut self, element: usize, progress: Progress) -> Result<()> {
        if self.at_element == element && self.at_index == progress.done {
            return Ok(());
        }
        match progress.resume {
            Some(mark) if progress.done > 0 => {
                self.seek(mark)?;
                self.at_element = element;
                self.at_index = progress.done;
                Ok(())
            }
            _ => self.goto_element_start(element),
        }
    }

    fn seek(&mut self, mark: Mark) -> Result<()> {
        self.stream.seek_to(mark.offset)?;
        self.line = mark.line;
        Ok(())
    }

    fn mark(&self) -> Mark {
        Mark {
            offset: self.stream.position(),
            line: self.line,
        }
    }

    fn goto_element_start(&mut self, element: usize) -> Result<()> {
        if let Some(mark) = self.starts.get(element).copied().flatten() {
            self.seek(mark)?;
            self.at_element = element;
            self.at_index = 0;
            return Ok(());
        }
        while self.at_element < element {
            self.skip_rest_of_element()?;
        }
        Ok(())
    }

    /// Skips from the current instance to the end of the current element.
    fn skip_rest_of_element(&mut self) -> Result<()> {
        let Some(element) = self.header.elements.get(self.at_element) else {
            return Ok(());
        };
        let remaining = element.count - self.at_index;
        if self.is_ascii() {
            if !element.properties.is_empty() {
                for _ in 0..remaining {
                    let index = self.at_index;
                    self.next_body_line(self.at_element, index)?;
                    self.at_index += 1;
                }
            }
        } else if let Some(size) = element.fixed_size() {
            let bytes = remaining.checked_mul(size as u64).ok_or_else(|| {
                Error::element(
                    &self.path,
                    &element.name,
                    self.at_index,
                    "element too large to skip",
                )
            })?;
            let skipped = self.stream.skip(bytes)?;
            if skipped < bytes {
                let index = self.at_index + skipped / size.max(1) as u64;
                return Err(self.truncated(self.at_element, index));
            }
        } else {
            for _ in 0..remaining {
                self.skip_binary_instance(self.at_element, self.at_index)?;
                self.at_index += 1;
            }
        }
        self.at_element += 1;
        self.at_index = 0;
        let mark = self.mark();
        if let Some(start) = self.starts.get_mut(self.at_element) {
            *start = Some(mark);
        }
        Ok(())
    }

    // ----- low-level body access -----

    fn element_name(&self, element: usize) -> &str {
        self.header
            .elements
            .get(element)
            .map_or("element", |e| e.name.as_str())
    }

    fn truncated(&self, element: usize, index: u64) -> Error {
        let (name, count) = self
            .header
            .elements
            .get(element)
            .map_or(("element", 0), |e| (e.name.as_str(), e.count));
        Error::element(
            &self.path,
            name,
            index,
            format!(
                "file ends inside {name} {index} of {count} (at byte {})",
                self.stream.position()
            ),
        )
    }

    /// The next non-blank ASCII line of instance `index` of `element`, in `scratch_line`.
    fn next_body_line(&mut self, element: usize, index: u64) -> Result<()> {
        loop {
            if !self.stream.read_line(&mut self.scratch_line)? {
                return Err(self.truncated(element, index));
            }
            self.line += 1;
            if !self.scratch_line.iter().all(u8::is_ascii_whitespace) {
                return Ok(());
            }
        }
    }

    /// Reads `n` bytes of instance `index` of `element`; returns them as a slice.
    fn take_bytes(&mut self, n: usize, element: usize, index: u64) -> Result<&[u8]> {
        if !self.stream.ensure(n)? {
            return Err(self.truncated(element, index));
        }
        let bytes = &self.stream.available()[..n];
        Ok(bytes)
    }

    /// Reads a binary list count of type `ty`.
    fn read_count(&mut self, ty: ScalarType, element: usize, index: u64) -> Result<u64> {
        let big = self.big_endian();
        let value = decode::read_scalar(ty, big, self.take_bytes(ty.size(), element, index)?);
        self.stream.consume(ty.size());
        if value < 0.0 {
            return Err(Error::element(
                &self.path,
                self.element_name(element),
                index,
                format!("negative list count {value}"),
            ));
        }
        Ok(value as u64)
    }

    fn skip_bytes(&mut self, n: u64, element: usize, index: u64) -> Result<()> {
        if self.stream.skip(n)? < n {
            return Err(self.truncated(element, index));
        }
        Ok(())
    }

    fn skip_binary_instance(&mut self, element: usize, index: u64) -> Result<()> {
        for p in 0..self.kinds[element].len() {
            match self.kinds[element][p] {
                PropertyKind::Scalar(t) => self.skip_bytes(t.size() as u64, element, index)?,
                PropertyKind::List { count, item } => {
                    let n = self.read_count(count, element, index)?;
                    let bytes = n.saturating_mul(item.size() as u64);
                    self.skip_bytes(bytes, element, index)?;
                }
            }
        }
        Ok(())
    }

    // ----- vertices -----

    fn read_vertices(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        reset_chunk(chunk, &self.schema);
        let Some(plan) = &self.vertices else {
            return Ok(0);
        };
        let (element, count) = (plan.element, plan.count);
        let want = (count - self.vertex_progress.done).min(max as u64) as usize;
        if want == 0 {
            return Ok(0);
        }
        self.position_at(element, self.vertex_progress)?;
        let start = self.vertex_progress.done;
        let plan = self.vertices.as_ref().expect("checked above");
        match &plan.fixed {
            Some(fixed) => {
                read_fixed_records(fixed, &mut self.stream, chunk, want).map_err(
                    |done| match done {
                        FixedError::Io(e) => e,
                        FixedError::Truncated(done) => self.truncated(element, start + done),
                    },
                )?;
            }
            None => {
                let slots = plan.slots.clone();
                for i in 0..want as u64 {
                    if self.is_ascii() {
                        self.read_ascii_vertex(&slots, start + i, chunk)?;
                    } else {
                        self.read_binary_vertex(&slots, start + i, chunk)?;
                    }
                }
            }
        }
        self.vertex_progress.done += want as u64;
        self.vertex_progress.resume = Some(self.mark());
        self.at_element = element;
        self.at_index = self.vertex_progress.done;
        Ok(want)
    }

    /// Moves past up to `count` binary vertices of `size` bytes each by seeking; returns how
    /// many (fewer only at the end of the element).
    fn seek_past_vertices(&mut self, count: u64, size: u64) -> Result<u64> {
        let Some(plan) = &self.vertices else {
            return Ok(0);
        };
        let element = plan.element;
        let skip = count.min(plan.count - self.vertex_progress.done);
        if skip == 0 {
            return Ok(0);
        }
        self.position_at(element, self.vertex_progress)?;
        let bytes = skip.saturating_mul(size);
        let skipped = self.stream.skip(bytes)?;
        if skipped < bytes {
            let index = self.vertex_progress.done + skipped / size.max(1);
            return Err(self.truncated(element, index));
        }
        self.vertex_progress.done += skip;
        self.vertex_progress.resume = Some(self.mark());
        self.at_element = element;
        self.at_index = self.vertex_progress.done;
        Ok(skip)
    }

    fn read_ascii_vertex(
        &mut self,
        slots: &[Slot],
        index: u64,
        chunk: &mut PointChunk,
    ) -> Result<()> {
        let element = self.vertices.as_ref().map_or(0, |v| v.element);
        self.next_body_line(element, index)?;
        let mut record = VertexRecord::new(self.schema.extras.len());
        let properties = &self.header.elements[element].properties;
        let path = &self.path;
        let line = self.line;
        let syntax =
            |message: String| Error::syntax(path, line, format!("vertex {index}: {message}"));
        let text = std::str::from_utf8(&self.scratch_line)
            .map_err(|_| syntax("not text in an ascii body".into()))?;
        let mut tokens = text.split_ascii_whitespace();
        for (property, &slot) in properties.iter().zip(slots) {
            match property.kind {
                PropertyKind::Scalar(ty) => {
                    let token = tokens.next().ok_or_else(|| {
                        syntax(format!(
                            "line ends before property {:?}; expected {} values",
                            property.name,
                            properties.len()
                        ))
                    })?;
                    let value = decode::parse_token(token, ty)
                        .map_err(|m| syntax(format!("property {:?}: {m}", property.name)))?;
                    record.set(slot, value, ty);
                }
                PropertyKind::List { count, .. } => {
                    // A missing trailing list reads as empty (some exporters omit it).
                    let Some(token) = tokens.next() else { continue };
                    let n = decode::parse_token(token, count)
                        .and_then(list_count)
                        .map_err(|m| syntax(format!("list {:?} count: {m}", property.name)))?;
                    for _ in 0..n {
                        tokens.next().ok_or_else(|| {
                            syntax(format!("list {:?} has fewer than {n} items", property.name))
                        })?;
                    }
                }
            }
        }
        if let Some(extra) = tokens.next() {
            return Err(syntax(extra_values(extra, properties.len())));
        }
        record.push_to(chunk, &self.schema);
        Ok(())
    }

    fn read_binary_vertex(
        &mut self,
        slots: &[Slot],
        index: u64,
        chunk: &mut PointChunk,
    ) -> Result<()> {
        let element = self.vertices.as_ref().map_or(0, |v| v.element);
        let big = self.big_endian();
        let mut record = VertexRecord::new(self.schema.extras.len());
        for (p, &slot) in slots.iter().enumerate() {
            match self.kinds[element][p] {
                PropertyKind::Scalar(ty) => {
                    let value =
                        decode::read_scalar(ty, big, self.take_bytes(ty.size(), element, index)?);
                    self.stream.consume(ty.size());
                    record.set(slot, value, ty);
                }
                PropertyKind::List { count, item } => {
                    let n = self.read_count(count, element, index)?;
                    let bytes = n.saturating_mul(item.size() as u64);
                    self.skip_bytes(bytes, element, index)?;
                }
            }
        }
        record.push_to(chunk, &self.schema);
        Ok(())
    }

    // ----- faces -----

    fn read_face_chunk(&mut self, faces: &mut FaceList, max: usize) -> Result<usize> {
        faces.clear();
        while faces.len() < max {
            if self.pending_next < self.pending.len() {
                let take = (self.pending.len() - self.pending_next).min(max - faces.len());
                for t in &self.pending[self.pending_next..self.pending_next + take] {
                    faces.push(t);
                }
                self.pending_next += take;
                continue;
            }
            let Some(source) = self.face_sources.get(self.face_source) else {
                self.check_body_complete()?;
                break;
            };
            let (element, count, list, strips) =
                (source.element, source.count, source.list, source.strips);
            if self.face_progress.done >= count {
                self.face_source += 1;
                self.face_progress = Progress::default();
                continue;
            }
            self.position_at(element, self.face_progress)?;
            while faces.len() < max && self.face_progress.done < count {
                let index = self.face_progress.done;
                self.read_face_indices(element, list, index)?;
                self.face_progress.done += 1;
                if strips {
                    self.strip_to_pending(element, index)?;
                    break;
                }
                self.push_checked_face(faces, element, index)?;
            }
            self.face_progress.resume = Some(self.mark());
            self.at_element = element;
            self.at_index = self.face_progress.done;
        }
        Ok(faces.len())
    }

    /// Once, at the end of the faces: walks to the end of the last element, so that a body
    /// truncated in an element nobody reads is still an error.
    fn check_body_complete(&mut self) -> Result<()> {
        if !self.body_checked {
            let end = self.header.elements.len();
            if self.at_element < end {
                self.goto_element_start(end)?;
            }
            self.body_checked = true;
        }
        Ok(())
    }

    /// Reads instance `index` of a face element, leaving the index list in `scratch_values`.
    fn read_face_indices(&mut self, element: usize, list: usize, index: u64) -> Result<()> {
        self.scratch_values.clear();
        if self.is_ascii() {
            self.read_ascii_face(element, list, index)
        } else {
            self.read_binary_face(element, list, index)
        }
    }

    fn read_ascii_face(&mut self, element: usize, list: usize, index: u64) -> Result<()> {
        self.next_body_line(element, index)?;
        let properties = &self.header.elements[element].properties;
        let name = &self.header.elements[element].name;
        let path = &self.path;
        let line = self.line;
        let syntax =
            |message: String| Error::syntax(path, line, format!("{name} {index}: {message}"));
        let text = std::str::from_utf8(&self.scratch_line)
            .map_err(|_| syntax("not text in an ascii body".into()))?;
        let mut tokens = text.split_ascii_whitespace();
        for (p, property) in properties.iter().enumerate() {
            match property.kind {
                PropertyKind::Scalar(ty) => {
                    let token = tokens.next().ok_or_else(|| {
                        syntax(format!("line ends before property {:?}", property.name))
                    })?;
                    decode::parse_token(token, ty)
                        .map_err(|m| syntax(format!("property {:?}: {m}", property.name)))?;
                }
                PropertyKind::List { count, item } => {
                    let token = tokens.next().ok_or_else(|| {
                        syntax(format!("line ends before list {:?}", property.name))
                    })?;
                    let n = decode::parse_token(token, count)
                        .and_then(list_count)
                        .map_err(|m| syntax(format!("list {:?} count: {m}", property.name)))?;
                    for _ in 0..n {
                        let token = tokens.next().ok_or_else(|| {
                            syntax(format!("list {:?} has fewer than {n} items", property.name))
                        })?;
                        if p == list {
                            let v = decode::parse_token(token, item)
                                .map_err(|m| syntax(format!("list {:?}: {m}", property.name)))?;
                            self.scratch_values.push(v);
                        }
                    }
                }
            }
        }
        if let Some(extra) = tokens.next() {
            return Err(syntax(extra_values(extra, properties.len())));
        }
        Ok(())
    }

    fn read_binary_face(&mut self, element: usize, list: usize, index: u64) -> Result<()> {
        let big = self.big_endian();
        for p in 0..self.kinds[element].len() {
            match self.kinds[element][p] {
                PropertyKind::Scalar(t) => self.skip_bytes(t.size() as u64, element, index)?,
                PropertyKind::List { count, item } => {
                    let n = self.read_count(count, element, index)?;
                    let bytes = n.saturating_mul(item.size() as u64);
                    if p != list {
                        self.skip_bytes(bytes, element, index)?;
                        continue;
                    }
                    let size = usize::try_from(bytes).unwrap_or(usize::MAX);
                    if !self.stream.ensure(size)? {
                        return Err(self.truncated(element, index));
                    }
                    let decoder = decode::column_decoder(item, big);
                    decoder(
                        &self.stream.available()[..size],
                        item.size(),
                        0,
                        &mut self.scratch_values,
                    );
                    self.stream.consume(size);
                }
            }
        }
        Ok(())
    }

    /// Converts one index value, checking it names a vertex.
    fn vertex_index(&self, value: f64, element: usize, index: u64) -> Result<u32> {
        let count = self.vertex_count();
        if value >= 0.0 && value < count as f64 && value <= u32::MAX as f64 {
            Ok(value as u32)
        } else {
            Err(Error::element(
                &self.path,
                self.element_name(element),
                index,
                format!("vertex index {value} out of range (the file has {count} vertices)"),
            ))
        }
    }

    fn push_checked_face(
        &mut self,
        faces: &mut FaceList,
        element: usize,
        index: u64,
    ) -> Result<()> {
        if self.scratch_values.len() < 3 {
            let message = format!(
                "{} corners; a face needs at least 3",
                self.scratch_values.len()
            );
            let name = self.element_name(element);
            return Err(if self.is_ascii() {
                Error::syntax(&self.path, self.line, format!("{name} {index}: {message}"))
            } else {
                Error::element(&self.path, name, index, message)
            });
        }
        let mut face = std::mem::take(&mut self.scratch_face);
        face.clear();
        for &v in &self.scratch_values {
            face.push(self.vertex_index(v, element, index)?);
        }
        faces.push(&face);
        self.scratch_face = face;
        Ok(())
    }

    /// Turns the strip in `scratch_values` into triangles in `pending`: `-1` restarts the
    /// strip, every other triangle is flipped to keep one orientation, and degenerate
    /// triangles (the strip's swaps) are dropped.
    fn strip_to_pending(&mut self, element: usize, index: u64) -> Result<()> {
        self.pending.clear();
        self.pending_next = 0;
        let mut run: Vec<u32> = Vec::new();
        let values = std::mem::take(&mut self.scratch_values);
        for &v in values.iter().chain(std::iter::once(&-1.0)) {
            if v == -1.0 {
                for (k, w) in run.windows(3).enumerate() {
                    let t = if k % 2 == 0 {
                        [w[0], w[1], w[2]]
                    } else {
                        [w[1], w[0], w[2]]
                    };
                    if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                        self.pending.push(t);
                    }
                }
                run.clear();
            } else {
                run.push(self.vertex_index(v, element, index)?);
            }
        }
        self.scratch_values = values;
        Ok(())
    }
}

/// A list count as a number of items: a whole number, not negative.
fn list_count(value: f64) -> std::result::Result<u64, String> {
    if value >= 0.0 && value.fract() == 0.0 {
        Ok(value as u64)
    } else {
        Err(format!("{value} is not a number of items"))
    }
}

/// The message for a body line with more values than its element's properties.
fn extra_values(first_extra: &str, properties: usize) -> String {
    format!(
        "extra value {:?} after the last of the {properties} properties the header declares",
        decode::shorten(first_extra)
    )
}

impl PointSource for PlyReader {
    fn schema(&self) -> &PointSchema {
        &self.schema
    }

    fn point_count(&self) -> Option<u64> {
        Some(self.vertex_count())
    }

    fn read_chunk(&mut self, chunk: &mut PointChunk, max: usize) -> Result<usize> {
        self.guarded(|r| r.read_vertices(chunk, max))
    }

    fn skip_points(&mut self, count: u64) -> Result<u64> {
        let fixed = self.vertices.as_ref().and_then(|plan| {
            plan.fixed.as_ref()?;
            self.header.elements[plan.element].fixed_size()
        });
        match fixed {
            Some(size) => self.guarded(|r| r.seek_past_vertices(count, size as u64)),
            None => crate::io::skip_by_reading(self, count),
        }
    }

    fn info(&self) -> SourceInfo {
        SourceInfo {
            format: "PLY".to_string(),
            encoding: self.header.encoding.name().to_string(),
            elements: self
                .header
                .elements
                .iter()
                .map(|e| ElementInfo {
                    name: e.name.clone(),
                    count: e.count,
                    properties: e.properties.iter().map(|p| p.declaration()).collect(),
                })
                .collect(),
            comments: self.header.comments.clone(),
        }
    }
}

impl MeshSource for PlyReader {
    fn face_count(&self) -> Option<u64> {
        if self.face_sources.iter().any(|s| s.strips) {
            None
        } else {
            Some(self.face_sources.iter().map(|s| s.count).sum())
        }
    }

    fn read_faces(&mut self, faces: &mut FaceList, max: usize) -> Result<usize> {
        self.guarded(|r| r.read_face_chunk(faces, max))
    }
}
