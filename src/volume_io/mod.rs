//! Reading scalar volumes: NIfTI-1 (`.nii`, `.nii.gz`), MetaImage (`.mhd` + data file, or
//! `.mha`), NRRD (`.nrrd`, `.nhdr` + data file) and headerless raw files described by the
//! caller. Each reader honours the voxel spacing and the header's orientation, so the
//! volume's geometry maps voxel indices to the header's world frame in millimetres.
//!
//! This module owns file formats for volumes only; the volume type is `grid::Volume`, and
//! mesh and point formats live in `io`. Readers hold the whole volume in memory (as `f32`).

mod metaimage;
mod nifti;
mod nrrd;
mod raw;

use std::io::Read;
use std::path::Path;

use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::grid::Volume;

pub use metaimage::read_metaimage;
pub use nifti::read_nifti;
pub use nrrd::read_nrrd;
pub use raw::{read_raw, RawSpec};

/// The volume formats recognised by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VolumeFormat {
    /// NIfTI-1 single file, optionally gzip-compressed.
    Nifti,
    /// MetaImage header (`.mhd`) or header with inline data (`.mha`).
    MetaImage,
    /// NRRD with attached (`.nrrd`) or detached (`.nhdr`) data.
    Nrrd,
}

impl VolumeFormat {
    /// The format of `path` by extension (`.nii`, `.nii.gz`, `.mhd`, `.mha`, `.nrrd`, `.nhdr`),
    /// or `None` (raw data needs a `RawSpec`).
    pub fn from_path(path: &Path) -> Option<VolumeFormat> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".nii") || name.ends_with(".nii.gz") {
            Some(VolumeFormat::Nifti)
        } else if name.ends_with(".mhd") || name.ends_with(".mha") {
            Some(VolumeFormat::MetaImage)
        } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
            Some(VolumeFormat::Nrrd)
        } else {
            None
        }
    }
}

/// Reads a volume, choosing the reader by extension.
///
/// # Errors
/// `Error::Unsupported` for an extension that is no volume format (raw files need
/// [`read_raw`]), and every error of the chosen reader.
pub fn read_volume(path: &Path) -> Result<Volume> {
    match VolumeFormat::from_path(path) {
        Some(VolumeFormat::Nifti) => read_nifti(path),
        Some(VolumeFormat::MetaImage) => read_metaimage(path),
        Some(VolumeFormat::Nrrd) => read_nrrd(path),
        None => Err(Error::unsupported(
            path,
            "not a volume extension (.nii, .nii.gz, .mhd, .mha, .nrrd, .nhdr); \
             for raw data give its dimensions and type",
        )),
    }
}

/// Reads a whole file, which must be a regular file (a header naming `/dev/zero` as its
/// data file must not read forever).
fn read_file(path: &Path) -> Result<Vec<u8>> {
    let metadata = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !metadata.is_file() {
        return Err(Error::format(path, "not a regular file"));
    }
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Decompresses gzip (or concatenated gzip members) data that came from `path`, at most
/// `limit` bytes of it: the bytes the header says it needs, so that a small stream cannot
/// make the reader hold more than the volume.
fn gunzip(path: &Path, bytes: &[u8], limit: usize) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    flate2::read::MultiGzDecoder::new(bytes)
        .take(limit as u64)
        .read_to_end(&mut out)
        .map_err(|e| Error::format(path, format!("bad gzip data: {e}")))?;
    Ok(out)
}

/// Decompresses zlib data that came from `path`, at most `limit` bytes (as `gunzip`).
fn inflate_zlib(path: &Path, bytes: &[u8], limit: usize) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    flate2::read::ZlibDecoder::new(bytes)
        .take(limit as u64)
        .read_to_end(&mut out)
        .map_err(|e| Error::format(path, format!("bad zlib data: {e}")))?;
    Ok(out)
}

/// The bytes of `count` samples of type `ty`, checked for overflow.
fn sample_bytes(path: &Path, count: usize, ty: ScalarType) -> Result<usize> {
    count.checked_mul(ty.size()).ok_or_else(|| {
        Error::format(
            path,
            format!("{count} {} samples do not fit in memory", ty.ply_name()),
        )
    })
}

/// Decodes `count` samples of type `ty` from the start of `bytes` into `f32`.
///
/// # Errors
/// `Error::Format` naming `path` when `bytes` holds fewer than `count` samples.
fn decode_samples(
    path: &Path,
    bytes: &[u8],
    ty: ScalarType,
    big_endian: bool,
    count: usize,
) -> Result<Vec<f32>> {
    let size = ty.size();
    let needed = count
        .checked_mul(size)
        .ok_or_else(|| Error::format(path, "volume too large"))?;
    if bytes.len() < needed {
        return Err(Error::format(
            path,
            format!(
                "voxel data is truncated: {count} {} samples need {needed} bytes, found {}",
                ty.ply_name(),
                bytes.len()
            ),
        ));
    }
    let data = &bytes[..needed];
    macro_rules! convert {
        ($t:ty) => {
            data.chunks_exact(size)
                .map(|c| {
                    let raw: [u8; std::mem::size_of::<$t>()] =
                        c.try_into().expect("chunk has the sample size");
                    let v = if big_endian {
                        <$t>::from_be_bytes(raw)
                    } else {
                        <$t>::from_le_bytes(raw)
                    };
                    v as f32
                })
                .collect()
        };
    }
    Ok(match ty {
        ScalarType::I8 => convert!(i8),
        ScalarType::U8 => convert!(u8),
        ScalarType::I16 => convert!(i16),
        ScalarType::U16 => convert!(u16),
        ScalarType::I32 => convert!(i32),
        ScalarType::U32 => convert!(u32),
        ScalarType::F32 => convert!(f32),
        ScalarType::F64 => convert!(f64),
    })
}

/// The number of samples of a 3-D grid, checked for overflow.
fn sample_count(path: &Path, dims: [usize; 3]) -> Result<usize> {
    dims.iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .filter(|&n| n > 0)
        .ok_or_else(|| Error::format(path, format!("bad dimensions {dims:?}")))
}

/// Text lines at the start of a header that is followed by binary data: each line without its
/// `\r\n`, with its 1-based number, and the byte offset just past it.
pub(crate) struct HeaderLines<'a> {
    bytes: &'a [u8],
    at: usize,
    line_no: u64,
}

impl<'a> HeaderLines<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        HeaderLines {
            bytes,
            at: 0,
            line_no: 0,
        }
    }

    /// The next line, or `None` at the end of the bytes.
    ///
    /// # Errors
    /// `Error::Syntax` for a line that is not UTF-8 text.
    pub(crate) fn next_line(&mut self, path: &Path) -> Result<Option<&'a str>> {
        if self.at >= self.bytes.len() {
            return Ok(None);
        }
        let start = self.at;
        let end = self.bytes[start..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(self.bytes.len(), |p| start + p + 1);
        self.line_no += 1;
        self.at = end;
        let line = std::str::from_utf8(&self.bytes[start..end])
            .map_err(|_| Error::syntax(path, self.line_no, "header line is not text"))?;
        Ok(Some(line.trim_end_matches(['\r', '\n'])))
    }

    /// Number of the line last returned.
    pub(crate) fn line_no(&self) -> u64 {
        self.line_no
    }

    /// Byte offset just past the line last returned.
    pub(crate) fn offset(&self) -> usize {
        self.at
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_decode_in_both_byte_orders() {
        let path = Path::new("test.raw");
        let le = decode_samples(path, &[1, 0, 0, 1], ScalarType::U16, false, 2).expect("ok");
        assert_eq!(le, vec![1.0, 256.0]);
        let be = decode_samples(path, &[1, 0, 0, 1], ScalarType::U16, true, 2).expect("ok");
        assert_eq!(be, vec![256.0, 1.0]);
        let f = decode_samples(path, &1.5f32.to_le_bytes(), ScalarType::F32, false, 1);
        assert_eq!(f.expect("ok"), vec![1.5]);
        let short = decode_samples(path, &[0; 3], ScalarType::I16, false, 2);
        assert!(matches!(short, Err(Error::Format { .. })));
    }

    #[test]
    fn formats_are_recognised_by_extension() {
        assert_eq!(
            VolumeFormat::from_path(Path::new("a/b.NII.gz")),
            Some(VolumeFormat::Nifti)
        );
        assert_eq!(
            VolumeFormat::from_path(Path::new("b.mha")),
            Some(VolumeFormat::MetaImage)
        );
        assert_eq!(
            VolumeFormat::from_path(Path::new("b.nhdr")),
            Some(VolumeFormat::Nrrd)
        );
        assert_eq!(VolumeFormat::from_path(Path::new("b.raw")), None);
    }
}
