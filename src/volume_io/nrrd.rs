//! NRRD volumes: the `NRRD000x` magic, `field: value` lines up to a blank line, then the
//! data (`.nrrd`), or a header naming a `data file` (`.nhdr`).
//!
//! Honoured fields: `type`, `dimension` (3), `sizes`, `encoding` (`raw`, `gzip`, `ascii`),
//! `endian`, `space directions` (one vector per axis; spacing and orientation together),
//! else `spacings`, `space origin`, `data file`, `line skip` and `byte skip` (`-1`: the data
//! is at the end of a raw file). `key:=value` pairs and comments are skipped. `bzip2` data
//! and file lists are not supported.
//!
//! # References
//! - Teem: nrrd, "Definition of NRRD File Format" (<https://teem.sourceforge.net/nrrd/format.html>).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::nifti::from_linear;
use super::{decode_samples, gunzip, read_file, sample_bytes, sample_count, HeaderLines};
use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::grid::{Volume, VoxelGeometry};

/// Reads an NRRD volume (`.nrrd` with attached data, or `.nhdr` with a data file).
///
/// # Errors
/// `Error::Io` for the header or data file; `Error::Syntax` for a line or value that does
/// not parse (with its line); `Error::Format` for missing fields, a dimension other than 3
/// or truncated data; `Error::Unsupported` for other encodings, types or file lists.
pub fn read_nrrd(path: &Path) -> Result<Volume> {
    let bytes = read_file(path)?;
    let header = parse_header(path, &bytes)?;
    let dims = header.sizes(path)?;
    let ty = header.scalar_type(path)?;
    let count = sample_count(path, dims)?;
    let (source, body) = header.body(path, &bytes, sample_bytes(path, count, ty)?)?;
    let values = match header.encoding(path)? {
        Encoding::Ascii => parse_ascii(&source, &body, count)?,
        Encoding::Raw | Encoding::Gzip => {
            decode_samples(&source, &body, ty, header.big_endian(path)?, count)?
        }
    };
    let geometry = header.geometry(path)?;
    Volume::new(dims, values, geometry).map_err(|e| Error::format(path, e.to_string()))
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    Raw,
    Gzip,
    Ascii,
}

struct NrrdHeader {
    fields: HashMap<String, (String, u64)>,
    /// Byte offset of the attached data (after the blank line).
    end: usize,
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<NrrdHeader> {
    if !bytes.starts_with(b"NRRD000") {
        return Err(Error::format(path, "missing NRRD000x magic"));
    }
    let mut fields = HashMap::new();
    let mut lines = HeaderLines::new(bytes);
    while let Some(line) = lines.next_line(path)? {
        let line_no = lines.line_no();
        if line_no == 1 || line.starts_with('#') {
            continue;
        }
        if line.is_empty() {
            break;
        }
        if line.contains(":=") {
            continue;
        }
        let (key, value) = line.split_once(": ").ok_or_else(|| {
            Error::syntax(
                path,
                line_no,
                format!("expected `field: value`, got {line:?}"),
            )
        })?;
        fields.insert(
            key.trim().to_ascii_lowercase(),
            (value.trim().to_string(), line_no),
        );
    }
    Ok(NrrdHeader {
        fields,
        end: lines.offset(),
    })
}

/// Parses `(x,y,z)`, or `None` for `none`.
fn parse_vector(path: &Path, line: u64, text: &str) -> Result<Option<DVec3>> {
    if text == "none" {
        return Ok(None);
    }
    let inner = text
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| Error::syntax(path, line, format!("expected (x,y,z), got {text:?}")))?;
    let v: Vec<f64> = inner
        .split(',')
        .map(|w| w.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| Error::syntax(path, line, format!("bad vector {text:?}")))?;
    match v.as_slice() {
        [x, y, z] => Ok(Some(DVec3::new(*x, *y, *z))),
        _ => Err(Error::syntax(
            path,
            line,
            format!("vector {text:?} needs 3 components"),
        )),
    }
}

fn parse_ascii(path: &Path, body: &[u8], count: usize) -> Result<Vec<f32>> {
    let text = String::from_utf8_lossy(body);
    let values: Vec<f32> = text
        .split_whitespace()
        .take(count)
        .enumerate()
        .map(|(i, w)| {
            w.parse::<f32>().map_err(|_| {
                Error::element(path, "sample", i as u64, format!("{w:?} is not a number"))
            })
        })
        .collect::<Result<_>>()?;
    if values.len() < count {
        return Err(Error::format(
            path,
            format!("ascii data has {} samples, expected {count}", values.len()),
        ));
    }
    Ok(values)
}

impl NrrdHeader {
    fn get(&self, keys: &[&str]) -> Option<&(String, u64)> {
        keys.iter().find_map(|k| self.fields.get(*k))
    }

    fn required(&self, path: &Path, key: &str) -> Result<&(String, u64)> {
        self.get(&[key])
            .ok_or_else(|| Error::format(path, format!("missing `{key}` field")))
    }

    fn sizes(&self, path: &Path) -> Result<[usize; 3]> {
        let (dimension, line) = self.required(path, "dimension")?;
        if dimension != "3" {
            return Err(Error::unsupported(
                path,
                format!("line {line}: dimension {dimension} (only 3-D volumes)"),
            ));
        }
        let (sizes, line) = self.required(path, "sizes")?;
        let v: Vec<usize> = sizes
            .split_whitespace()
            .map(|w| w.parse::<usize>().ok().filter(|&n| n > 0))
            .collect::<Option<_>>()
            .ok_or_else(|| Error::syntax(path, *line, format!("bad sizes {sizes:?}")))?;
        <[usize; 3]>::try_from(v).map_err(|_| Error::syntax(path, *line, "sizes needs 3 numbers"))
    }

    fn scalar_type(&self, path: &Path) -> Result<ScalarType> {
        let (name, line) = self.required(path, "type")?;
        Ok(match name.as_str() {
            "signed char" | "int8" | "int8_t" => ScalarType::I8,
            "uchar" | "unsigned char" | "uint8" | "uint8_t" => ScalarType::U8,
            "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
                ScalarType::I16
            }
            "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
                ScalarType::U16
            }
            "int" | "signed int" | "int32" | "int32_t" => ScalarType::I32,
            "uint" | "unsigned int" | "uint32" | "uint32_t" => ScalarType::U32,
            "float" => ScalarType::F32,
            "double" => ScalarType::F64,
            _ => {
                return Err(Error::unsupported(
                    path,
                    format!("line {line}: type {name:?}"),
                ))
            }
        })
    }

    fn encoding(&self, path: &Path) -> Result<Encoding> {
        let (name, line) = self.required(path, "encoding")?;
        Ok(match name.as_str() {
            "raw" => Encoding::Raw,
            "gzip" | "gz" => Encoding::Gzip,
            "ascii" | "text" | "txt" => Encoding::Ascii,
            _ => {
                return Err(Error::unsupported(
                    path,
                    format!("line {line}: encoding {name:?}"),
                ))
            }
        })
    }

    fn big_endian(&self, path: &Path) -> Result<bool> {
        match self.get(&["endian"]) {
            None => Ok(false),
            Some((e, _)) if e == "little" => Ok(false),
            Some((e, _)) if e == "big" => Ok(true),
            Some((e, line)) => Err(Error::syntax(path, *line, format!("endian {e:?}"))),
        }
    }

    fn skip(&self, path: &Path, key: &str) -> Result<i64> {
        match self.get(&[key]) {
            None => Ok(0),
            Some((v, line)) => v
                .parse::<i64>()
                .map_err(|_| Error::syntax(path, *line, format!("{key}: {v:?} is not an integer"))),
        }
    }

    /// The decoded-encoding bytes of the body and the file they came from.
    fn body(&self, path: &Path, header_file: &[u8], expected: usize) -> Result<(PathBuf, Vec<u8>)> {
        let (source, mut file) = match self.get(&["data file", "datafile"]) {
            None => (path.to_path_buf(), header_file[self.end..].to_vec()),
            Some((name, line)) => {
                if name.starts_with("LIST") || name.contains(' ') || name.contains('%') {
                    return Err(Error::unsupported(
                        path,
                        format!("line {line}: data file list"),
                    ));
                }
                let p = path.parent().unwrap_or(Path::new(".")).join(name);
                let bytes = read_file(&p)?;
                (p, bytes)
            }
        };
        for _ in 0..self.skip(path, "line skip")?.max(0) {
            let next = file
                .iter()
                .position(|&b| b == b'\n')
                .map_or(file.len(), |p| p + 1);
            file.drain(..next);
        }
        let encoding = self.encoding(path)?;
        let byte_skip = self.skip(path, "byte skip")?;
        if encoding == Encoding::Gzip {
            let skip = usize::try_from(byte_skip).unwrap_or(0);
            file = gunzip(&source, &file, skip.saturating_add(expected))?;
        }
        if byte_skip < 0 {
            if encoding != Encoding::Raw {
                return Err(Error::format(path, "byte skip -1 needs raw encoding"));
            }
            let len = file.len();
            file.drain(..len.saturating_sub(expected));
        } else {
            let n = (byte_skip as usize).min(file.len());
            file.drain(..n);
        }
        Ok((source, file))
    }

    fn geometry(&self, path: &Path) -> Result<VoxelGeometry> {
        let origin = match self.get(&["space origin"]) {
            Some((v, line)) => parse_vector(path, *line, v)?.unwrap_or(DVec3::ZERO),
            None => DVec3::ZERO,
        };
        if let Some((text, line)) = self.get(&["space directions"]) {
            let parts: Vec<&str> = text.split_whitespace().collect();
            let vectors = parts
                .iter()
                .map(|p| parse_vector(path, *line, p))
                .collect::<Result<Vec<_>>>()?;
            let cols: Vec<DVec3> = vectors.into_iter().flatten().collect();
            let cols = <[DVec3; 3]>::try_from(cols).map_err(|_| {
                Error::syntax(path, *line, "space directions needs 3 spatial vectors")
            })?;
            return from_linear(path, DMat3::from_cols(cols[0], cols[1], cols[2]), origin);
        }
        let spacing = match self.get(&["spacings"]) {
            None => DVec3::ONE,
            Some((v, line)) => {
                let s: Vec<f64> = v
                    .split_whitespace()
                    .map(|w| {
                        w.parse::<f64>()
                            .ok()
                            .filter(|x| x.is_finite())
                            .unwrap_or(1.0)
                    })
                    .collect();
                match s.as_slice() {
                    [x, y, z] => DVec3::new(*x, *y, *z),
                    _ => return Err(Error::syntax(path, *line, "spacings needs 3 numbers")),
                }
            }
        };
        from_linear(path, DMat3::from_diagonal(spacing.abs()), origin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn gzip_data_with_space_directions() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("v.nrrd");
        let mut bytes = b"NRRD0004\n# a comment\ntype: float\ndimension: 3\nsizes: 2 1 3\n\
            space: left-posterior-superior\nspace directions: (0,0,2) (1,0,0) (0,-1.5,0)\n\
            space origin: (1,2,3)\nencoding: gzip\nendian: little\nexample:=value\n\n"
            .to_vec();
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        for v in [0.5f32, 1.0, 2.0, 4.0, 8.0, 16.0] {
            gz.write_all(&v.to_le_bytes()).expect("write");
        }
        bytes.extend(gz.finish().expect("gzip"));
        std::fs::write(&path, bytes).expect("write");
        let v = read_nrrd(&path).expect("valid file");
        assert_eq!(v.dims(), [2, 1, 3]);
        assert_eq!(v.get(1, 0, 2), Some(16.0));
        let p = v.geometry.to_world(DVec3::new(1.0, 0.0, 2.0));
        assert_eq!(p, DVec3::new(1.0, -1.0, 5.0));
    }

    #[test]
    fn ascii_detached_data() {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::write(dir.path().join("v.txt"), "1 2 3\n4 5 6 7 8\n").expect("write");
        let path = dir.path().join("v.nhdr");
        std::fs::write(
            &path,
            "NRRD0004\ntype: short\ndimension: 3\nsizes: 2 2 2\nspacings: 0.5 0.5 2\n\
             encoding: ascii\ndata file: v.txt\n",
        )
        .expect("write");
        let v = read_nrrd(&path).expect("valid file");
        assert_eq!(v.values(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!(v.geometry.spacing, DVec3::new(0.5, 0.5, 2.0));
    }
}
