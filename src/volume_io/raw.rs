//! Headerless raw volumes: the caller gives the dimensions, the sample type, the byte order
//! and the geometry; the file holds the samples, x fastest, after an optional header.
//!
//! This module owns only the raw layout; typed formats with headers are beside it.

use std::path::Path;

use super::{decode_samples, read_file, sample_bytes, sample_count};
use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::grid::{Volume, VoxelGeometry};

/// How a raw file is laid out.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSpec {
    /// Samples along x, y and z.
    pub dims: [usize; 3],
    /// The stored sample type.
    pub scalar: ScalarType,
    /// Most significant byte first.
    pub big_endian: bool,
    /// Bytes to skip before the samples.
    pub header_bytes: usize,
    /// Where the voxels are.
    pub geometry: VoxelGeometry,
}

impl RawSpec {
    /// Little-endian samples of `scalar`, no header, unit spacing at the origin.
    pub fn new(dims: [usize; 3], scalar: ScalarType) -> Self {
        RawSpec {
            dims,
            scalar,
            big_endian: false,
            header_bytes: 0,
            geometry: VoxelGeometry::default(),
        }
    }
}

/// Reads a raw volume laid out as `spec` says.
///
/// # Errors
/// `Error::Io` when the file cannot be read; `Error::Format` when its size does not match
/// the dimensions and type (too short, or longer with no header declared).
pub fn read_raw(path: &Path, spec: &RawSpec) -> Result<Volume> {
    let bytes = read_file(path)?;
    let count = sample_count(path, spec.dims)?;
    let body = bytes.get(spec.header_bytes..).unwrap_or(&[]);
    let expected = sample_bytes(path, count, spec.scalar)?;
    if spec.header_bytes == 0 && body.len() > expected {
        return Err(Error::format(
            path,
            format!(
                "file has {} bytes but {:?} {} samples are {expected}: check the dimensions and the sample type",
                body.len(),
                spec.dims,
                spec.scalar.ply_name()
            ),
        ));
    }
    let values = decode_samples(path, body, spec.scalar, spec.big_endian, count)?;
    Volume::new(spec.dims, values, spec.geometry).map_err(|e| Error::format(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_size_must_match() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("v.raw");
        let samples: Vec<u8> = [-1i16, 2, -3, 4]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&path, &samples).expect("write");
        let v = read_raw(&path, &RawSpec::new([2, 2, 1], ScalarType::I16)).expect("valid");
        assert_eq!(v.values(), &[-1.0, 2.0, -3.0, 4.0]);
        assert!(read_raw(&path, &RawSpec::new([2, 1, 1], ScalarType::I16)).is_err());
        assert!(read_raw(&path, &RawSpec::new([3, 2, 1], ScalarType::I16)).is_err());
    }
}
