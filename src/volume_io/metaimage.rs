//! MetaImage volumes (ITK/VTK): a text header of `Key = Value` lines (`.mhd`) naming a data
//! file, or followed by the data itself (`.mha`, `ElementDataFile = LOCAL`).
//!
//! Honoured keys: `NDims` (2 or 3), `DimSize`, `ElementType`, `ElementSpacing` (else
//! `ElementSize`), `Offset`/`Origin`/`Position`, `TransformMatrix`/`Rotation`/`Orientation`
//! (consecutive triples are the directions of the index axes, as ITK reads them),
//! `ElementByteOrderMSB`/`BinaryDataByteOrderMSB`, `CompressedData` (zlib), `HeaderSize`
//! (`-1`: the data is at the end of the file), `ElementNumberOfChannels` (must be 1) and
//! `ElementDataFile` (last key). Lists of slice files are not supported.
//!
//! # References
//! - MetaIO documentation, Kitware (<https://itk.org/Wiki/ITK/MetaIO/Documentation>).

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat3, DVec3};

use super::nifti::from_linear;
use super::{decode_samples, inflate_zlib, read_file, sample_bytes, sample_count, HeaderLines};
use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::grid::Volume;

/// Reads a MetaImage volume (`.mhd` with its data file, or `.mha`).
///
/// # Errors
/// `Error::Io` for the header or data file; `Error::Syntax` for a header line that is not
/// `Key = Value` or a value that does not parse (with its line); `Error::Format` for missing
/// keys, bad dimensions or truncated data; `Error::Unsupported` for element types, channel
/// counts or file lists this reader does not handle.
pub fn read_metaimage(path: &Path) -> Result<Volume> {
    let bytes = read_file(path)?;
    let header = parse_header(path, &bytes)?;
    let dims = header.dims(path)?;
    let ty = header.element_type(path)?;
    let count = sample_count(path, dims)?;
    let data = header.data_bytes(path, &bytes, sample_bytes(path, count, ty)?)?;
    let big_endian = header.flag(path, &["ElementByteOrderMSB", "BinaryDataByteOrderMSB"])?;
    let values = decode_samples(&data.0, &data.1, ty, big_endian, count)?;
    let geometry = header.geometry(path)?;
    Volume::new(dims, values, geometry).map_err(|e| Error::format(path, e.to_string()))
}

struct MetaHeader {
    /// Lower-cased key to (value, 1-based line).
    fields: HashMap<String, (String, u64)>,
    /// Byte offset just after the `ElementDataFile` line.
    end: usize,
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<MetaHeader> {
    let mut fields = HashMap::new();
    let mut lines = HeaderLines::new(bytes);
    while let Some(line) = lines.next_line(path)? {
        let line = line.trim();
        let line_no = lines.line_no();
        if line.is_empty() {
            continue;
        }
        let (key, value) = line.split_once('=').ok_or_else(|| {
            Error::syntax(
                path,
                line_no,
                format!("expected `Key = Value`, got {line:?}"),
            )
        })?;
        let key = key.trim().to_ascii_lowercase();
        let done = key == "elementdatafile";
        fields.insert(key, (value.trim().to_string(), line_no));
        if done {
            return Ok(MetaHeader {
                fields,
                end: lines.offset(),
            });
        }
    }
    Err(Error::format(path, "header has no ElementDataFile line"))
}

impl MetaHeader {
    fn get(&self, keys: &[&str]) -> Option<&(String, u64)> {
        keys.iter()
            .find_map(|k| self.fields.get(&k.to_ascii_lowercase()))
    }

    fn numbers(&self, path: &Path, keys: &[&str]) -> Result<Option<Vec<f64>>> {
        let Some((value, line)) = self.get(keys) else {
            return Ok(None);
        };
        value
            .split_whitespace()
            .map(|w| {
                w.parse::<f64>().map_err(|_| {
                    Error::syntax(path, *line, format!("{}: {w:?} is not a number", keys[0]))
                })
            })
            .collect::<Result<Vec<f64>>>()
            .map(Some)
    }

    fn flag(&self, path: &Path, keys: &[&str]) -> Result<bool> {
        match self.get(keys) {
            None => Ok(false),
            Some((v, line)) => match v.to_ascii_lowercase().as_str() {
                "true" | "1" => Ok(true),
                "false" | "0" => Ok(false),
                _ => Err(Error::syntax(
                    path,
                    *line,
                    format!("{}: expected True or False, got {v:?}", keys[0]),
                )),
            },
        }
    }

    fn rank(&self, path: &Path) -> Result<usize> {
        let n = self
            .numbers(path, &["NDims"])?
            .ok_or_else(|| Error::format(path, "missing NDims"))?;
        match n.as_slice() {
            [d] if *d == 2.0 || *d == 3.0 => Ok(*d as usize),
            _ => Err(Error::unsupported(
                path,
                format!("NDims = {n:?} (only 2 or 3)"),
            )),
        }
    }

    /// A per-axis triple (missing axes get `fill`), from the first key present.
    fn triple(&self, path: &Path, keys: &[&str], fill: f64) -> Result<Option<DVec3>> {
        let rank = self.rank(path)?;
        let Some(v) = self.numbers(path, keys)? else {
            return Ok(None);
        };
        if v.len() < rank {
            let line = self.get(keys).map_or(0, |(_, l)| *l);
            return Err(Error::syntax(
                path,
                line,
                format!("{} needs {rank} numbers", keys[0]),
            ));
        }
        let mut t = [fill; 3];
        t[..rank].copy_from_slice(&v[..rank]);
        Ok(Some(DVec3::from_array(t)))
    }

    fn dims(&self, path: &Path) -> Result<[usize; 3]> {
        let d = self
            .triple(path, &["DimSize"], 1.0)?
            .ok_or_else(|| Error::format(path, "missing DimSize"))?;
        let ok = |x: f64| x >= 1.0 && x.fract() == 0.0 && x < 1e9;
        if !(ok(d.x) && ok(d.y) && ok(d.z)) {
            return Err(Error::format(path, format!("bad DimSize {d}")));
        }
        Ok([d.x as usize, d.y as usize, d.z as usize])
    }

    fn element_type(&self, path: &Path) -> Result<ScalarType> {
        if let Some(c) = self.numbers(path, &["ElementNumberOfChannels"])? {
            if c != [1.0] {
                return Err(Error::unsupported(path, "only single-channel images"));
            }
        }
        let (name, line) = self
            .get(&["ElementType"])
            .ok_or_else(|| Error::format(path, "missing ElementType"))?;
        Ok(match name.as_str() {
            "MET_CHAR" => ScalarType::I8,
            "MET_UCHAR" => ScalarType::U8,
            "MET_SHORT" => ScalarType::I16,
            "MET_USHORT" => ScalarType::U16,
            "MET_INT" | "MET_LONG" => ScalarType::I32,
            "MET_UINT" | "MET_ULONG" => ScalarType::U32,
            "MET_FLOAT" => ScalarType::F32,
            "MET_DOUBLE" => ScalarType::F64,
            _ => {
                return Err(Error::unsupported(
                    path,
                    format!("line {line}: element type {name:?}"),
                ))
            }
        })
    }

    fn geometry(&self, path: &Path) -> Result<crate::grid::VoxelGeometry> {
        let spacing = match self.triple(path, &["ElementSpacing"], 1.0)? {
            Some(s) => s,
            None => self
                .triple(path, &["ElementSize"], 1.0)?
                .unwrap_or(DVec3::ONE),
        };
        let origin = self
            .triple(path, &["Offset", "Origin", "Position"], 0.0)?
            .unwrap_or(DVec3::ZERO);
        let rank = self.rank(path)?;
        let axes = match self.numbers(path, &["TransformMatrix", "Rotation", "Orientation"])? {
            None => DMat3::IDENTITY,
            Some(m) if m.len() == rank * rank => {
                let mut cols = [DVec3::X, DVec3::Y, DVec3::Z];
                for (axis, col) in cols.iter_mut().enumerate().take(rank) {
                    let mut c = [0.0; 3];
                    c[..rank].copy_from_slice(&m[axis * rank..(axis + 1) * rank]);
                    *col = DVec3::from_array(c);
                }
                DMat3::from_cols(cols[0], cols[1], cols[2])
            }
            Some(m) => {
                return Err(Error::format(
                    path,
                    format!(
                        "TransformMatrix has {} numbers, expected {}",
                        m.len(),
                        rank * rank
                    ),
                ))
            }
        };
        from_linear(path, axes * DMat3::from_diagonal(spacing.abs()), origin)
    }

    /// The (possibly decompressed) voxel bytes and the path they came from.
    fn data_bytes(
        &self,
        path: &Path,
        header_file: &[u8],
        expected: usize,
    ) -> Result<(std::path::PathBuf, Vec<u8>)> {
        let (name, _) = self
            .get(&["ElementDataFile"])
            .ok_or_else(|| Error::format(path, "missing ElementDataFile"))?;
        let (source, file) = if name.eq_ignore_ascii_case("LOCAL") {
            (path.to_path_buf(), header_file[self.end..].to_vec())
        } else if name.contains(' ') || name.eq_ignore_ascii_case("LIST") || name.contains('%') {
            return Err(Error::unsupported(path, format!("data file list {name:?}")));
        } else {
            let data_path = path.parent().unwrap_or(Path::new(".")).join(name);
            let bytes = read_file(&data_path)?;
            (data_path, bytes)
        };
        let compressed = self.flag(path, &["CompressedData"])?;
        let skip = self
            .numbers(path, &["HeaderSize"])?
            .and_then(|v| v.first().copied());
        let body = match skip {
            Some(s) if s < 0.0 && !compressed => {
                let len = file.len();
                file[len.saturating_sub(expected)..].to_vec()
            }
            Some(s) if s > 0.0 => file.get(s as usize..).unwrap_or(&[]).to_vec(),
            _ => file,
        };
        let body = if compressed {
            inflate_zlib(&source, &body, expected)?
        } else {
            body
        };
        Ok((source, body))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_data_with_transform_and_offset() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("v.mha");
        let mut bytes = b"ObjectType = Image\nNDims = 3\nDimSize = 2 2 2\n\
            TransformMatrix = 0 1 0 -1 0 0 0 0 1\nOffset = 10 20 30\n\
            ElementSpacing = 2 3 4\nElementType = MET_SHORT\nElementByteOrderMSB = True\n\
            ElementDataFile = LOCAL\n"
            .to_vec();
        for v in 0i16..8 {
            bytes.extend_from_slice(&(v - 3).to_be_bytes());
        }
        std::fs::write(&path, bytes).expect("write");
        let v = read_metaimage(&path).expect("valid file");
        assert_eq!(v.values(), &[-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0]);
        // Index axis x runs along world +y (2 mm), y along world -x (3 mm).
        let p = v.geometry.to_world(DVec3::new(1.0, 1.0, 1.0));
        assert!((p - DVec3::new(7.0, 22.0, 34.0)).length() < 1e-12, "{p}");
    }

    #[test]
    fn bad_lines_name_their_line() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("v.mhd");
        std::fs::write(&path, "NDims = 3\nDimSize 2 2 2\nElementDataFile = x.raw\n")
            .expect("write");
        let error = read_metaimage(&path).expect_err("bad line");
        assert!(matches!(error, Error::Syntax { line: 2, .. }), "{error}");
    }
}
