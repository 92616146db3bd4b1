//! NIfTI-1 single-file volumes (`.nii`, and `.nii.gz` compressed with gzip), either byte
//! order: the 348-byte header, the voxel data at `vox_offset`, scaled by `scl_slope` and
//! `scl_inter`.
//!
//! Orientation follows the standard's three methods: the `sform` affine when `sform_code > 0`,
//! else the `qform` quaternion, offsets and `qfac` when `qform_code > 0`, else plain
//! `pixdim` scaling. Spatial units in metres or micrometres are converted to millimetres.
//! Only the first 3-D volume of a 4-D file is read; the two-file (`.hdr`/`.img`) variant and
//! complex or RGB voxels are not supported.
//!
//! # References
//! - NIfTI-1 Data Format, `nifti1.h` (Cox et al., NIfTI DFWG, 2004).

use std::path::Path;

use glam::{DMat3, DQuat, DVec3};

use super::{decode_samples, gunzip, read_file, sample_bytes, sample_count};
use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::grid::{Volume, VoxelGeometry};

const HEADER_SIZE: usize = 348;

/// Reads a NIfTI-1 volume; `.gz` files are decompressed first.
///
/// # Errors
/// `Error::Io` when the file cannot be read; `Error::Format` for a bad gzip stream, a header
/// that is not NIfTI-1, bad dimensions or truncated voxel data; `Error::Unsupported` for the
/// two-file variant or a datatype other than 8/16/32-bit integers and 32/64-bit floats.
pub fn read_nifti(path: &Path) -> Result<Volume> {
    let mut bytes = read_file(path)?;
    let gzipped = bytes.starts_with(&[0x1f, 0x8b]);
    if gzipped {
        // The header first, then only the bytes it says the volume takes.
        let header = gunzip(path, &bytes, HEADER_SIZE)?;
        let end = layout(path, &header)?.end;
        bytes = gunzip(path, &bytes, end)?;
    }
    parse_nifti(path, &bytes)
}

/// Where a NIfTI-1 file's voxels are and what they are, from its header.
struct Layout {
    dims: [usize; 3],
    ty: ScalarType,
    big_endian: bool,
    /// The offset of the first voxel and of the byte after the last.
    start: usize,
    end: usize,
}

/// Little readers over the header in its byte order.
struct Header<'a> {
    bytes: &'a [u8],
    big_endian: bool,
}

impl Header<'_> {
    fn raw<const N: usize>(&self, at: usize) -> [u8; N] {
        self.bytes[at..at + N]
            .try_into()
            .expect("header field lies inside the 348 checked bytes")
    }
    fn i16(&self, at: usize) -> i16 {
        let raw = self.raw::<2>(at);
        if self.big_endian {
            i16::from_be_bytes(raw)
        } else {
            i16::from_le_bytes(raw)
        }
    }
    fn f32(&self, at: usize) -> f64 {
        let raw = self.raw::<4>(at);
        f64::from(if self.big_endian {
            f32::from_be_bytes(raw)
        } else {
            f32::from_le_bytes(raw)
        })
    }
}

fn layout(path: &Path, bytes: &[u8]) -> Result<Layout> {
    if bytes.len() < HEADER_SIZE {
        return Err(Error::format(
            path,
            format!("{} bytes is too short for a NIfTI-1 header", bytes.len()),
        ));
    }
    let size_le = i32::from_le_bytes(bytes[0..4].try_into().expect("4 bytes"));
    let big_endian = match size_le {
        348 => false,
        _ if size_le.swap_bytes() == 348 => true,
        _ => {
            return Err(Error::format(
                path,
                format!("sizeof_hdr is {size_le}, not 348: not a NIfTI-1 file"),
            ))
        }
    };
    let h = Header { bytes, big_endian };
    match &bytes[344..348] {
        b"n+1\0" => {}
        b"ni1\0" => {
            return Err(Error::unsupported(
                path,
                "two-file NIfTI (.hdr/.img) is not supported; convert it to .nii",
            ))
        }
        other => {
            return Err(Error::format(
                path,
                format!("bad NIfTI magic {other:?} (expected \"n+1\")"),
            ))
        }
    }
    let dims = read_dims(path, &h)?;
    let ty = datatype(path, h.i16(70))?;
    let offset = h.f32(108);
    if offset.is_nan() || offset < HEADER_SIZE as f64 || offset.fract() != 0.0 {
        return Err(Error::format(path, format!("bad vox_offset {offset}")));
    }
    let start = offset as usize;
    let count = sample_count(path, dims)?;
    let end = start
        .checked_add(sample_bytes(path, count, ty)?)
        .ok_or_else(|| Error::format(path, "the voxels do not fit in memory"))?;
    Ok(Layout {
        dims,
        ty,
        big_endian,
        start,
        end,
    })
}

fn parse_nifti(path: &Path, bytes: &[u8]) -> Result<Volume> {
    let Layout {
        dims,
        ty,
        big_endian,
        start,
        ..
    } = layout(path, bytes)?;
    let h = Header { bytes, big_endian };
    let count = sample_count(path, dims)?;
    let data = bytes.get(start..).unwrap_or(&[]);
    let mut values = decode_samples(path, data, ty, big_endian, count)?;
    let (slope, inter) = (h.f32(112), h.f32(116));
    if slope != 0.0 && slope.is_finite() && inter.is_finite() && (slope, inter) != (1.0, 0.0) {
        for v in &mut values {
            *v = (f64::from(*v) * slope + inter) as f32;
        }
    }
    let geometry = geometry(path, &h)?;
    Volume::new(dims, values, geometry).map_err(|e| Error::format(path, e.to_string()))
}

fn read_dims(path: &Path, h: &Header<'_>) -> Result<[usize; 3]> {
    let rank = h.i16(40);
    if !(1..=7).contains(&rank) {
        return Err(Error::format(
            path,
            format!("dim[0] = {rank} is not in 1..=7"),
        ));
    }
    let mut dims = [1usize; 3];
    for (axis, d) in dims.iter_mut().enumerate().take(rank.min(3) as usize) {
        let n = h.i16(42 + 2 * axis);
        *d = usize::try_from(n).ok().filter(|&n| n > 0).ok_or_else(|| {
            Error::format(path, format!("dim[{}] = {n} is not positive", axis + 1))
        })?;
    }
    Ok(dims)
}

fn datatype(path: &Path, code: i16) -> Result<ScalarType> {
    Ok(match code {
        2 => ScalarType::U8,
        4 => ScalarType::I16,
        8 => ScalarType::I32,
        16 => ScalarType::F32,
        64 => ScalarType::F64,
        256 => ScalarType::I8,
        512 => ScalarType::U16,
        768 => ScalarType::U32,
        _ => {
            return Err(Error::unsupported(
                path,
                format!("NIfTI datatype {code} (only 8/16/32-bit integers and 32/64-bit floats)"),
            ))
        }
    })
}

/// Millimetres per unit of the header's `xyzt_units` (unknown units are taken as mm).
fn millimetres_per_unit(code: u8) -> f64 {
    match code & 7 {
        1 => 1000.0,
        3 => 0.001,
        _ => 1.0,
    }
}

fn geometry(path: &Path, h: &Header<'_>) -> Result<VoxelGeometry> {
    let unit = millimetres_per_unit(h.bytes[123]);
    let pixdim = |k: usize| h.f32(76 + 4 * k);
    let (linear, origin) = if h.i16(254) > 0 {
        let row = |at: usize| [h.f32(at), h.f32(at + 4), h.f32(at + 8), h.f32(at + 12)];
        let (x, y, z) = (row(280), row(296), row(312));
        let linear = DMat3::from_cols(
            DVec3::new(x[0], y[0], z[0]),
            DVec3::new(x[1], y[1], z[1]),
            DVec3::new(x[2], y[2], z[2]),
        );
        (linear, DVec3::new(x[3], y[3], z[3]))
    } else if h.i16(252) > 0 {
        let (b, c, d) = (h.f32(256), h.f32(260), h.f32(264));
        let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
        let rotation = DMat3::from_quat(DQuat::from_xyzw(b, c, d, a));
        let qfac = if pixdim(0) < 0.0 { -1.0 } else { 1.0 };
        let scale = DVec3::new(pixdim(1), pixdim(2), qfac * pixdim(3));
        let origin = DVec3::new(h.f32(268), h.f32(272), h.f32(276));
        (rotation * DMat3::from_diagonal(scale), origin)
    } else {
        let scale = DVec3::new(pixdim(1), pixdim(2), pixdim(3)).abs();
        (DMat3::from_diagonal(scale), DVec3::ZERO)
    };
    from_linear(path, linear * unit, origin * unit)
}

/// Splits an index-to-world linear map into unit axes and spacings.
pub(super) fn from_linear(path: &Path, linear: DMat3, origin: DVec3) -> Result<VoxelGeometry> {
    let cols = [linear.x_axis, linear.y_axis, linear.z_axis];
    let spacing = DVec3::from_array(cols.map(DVec3::length));
    if !spacing.is_finite() || spacing.min_element() <= 0.0 || !origin.is_finite() {
        return Err(Error::format(
            path,
            format!("degenerate voxel geometry: axes {cols:?}, origin {origin}"),
        ));
    }
    let axes = DMat3::from_cols(
        cols[0] / spacing.x,
        cols[1] / spacing.y,
        cols[2] / spacing.z,
    );
    Ok(VoxelGeometry {
        origin,
        spacing,
        axes,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A little-endian NIfTI-1 file of `u8` voxels with the given `sform` rows (or none).
    pub(crate) fn nifti_bytes(
        dims: [i16; 3],
        values: &[u8],
        sform: Option<[[f32; 4]; 3]>,
    ) -> Vec<u8> {
        let mut h = vec![0u8; 352];
        h[0..4].copy_from_slice(&348i32.to_le_bytes());
        for (k, d) in [3, dims[0], dims[1], dims[2], 1, 1, 1, 1]
            .iter()
            .enumerate()
        {
            h[40 + 2 * k..42 + 2 * k].copy_from_slice(&d.to_le_bytes());
        }
        h[70..72].copy_from_slice(&2i16.to_le_bytes());
        h[72..74].copy_from_slice(&8i16.to_le_bytes());
        for (k, p) in [1.0f32, 2.0, 2.0, 2.0].iter().enumerate() {
            h[76 + 4 * k..80 + 4 * k].copy_from_slice(&p.to_le_bytes());
        }
        h[108..112].copy_from_slice(&352f32.to_le_bytes());
        h[123] = 2;
        if let Some(rows) = sform {
            h[254..256].copy_from_slice(&1i16.to_le_bytes());
            for (r, row) in rows.iter().enumerate() {
                for (k, v) in row.iter().enumerate() {
                    let at = 280 + 16 * r + 4 * k;
                    h[at..at + 4].copy_from_slice(&v.to_le_bytes());
                }
            }
        }
        h[344..348].copy_from_slice(b"n+1\0");
        h.extend_from_slice(values);
        h
    }

    #[test]
    fn sform_places_voxels_and_pixdim_is_the_fallback() {
        let values: Vec<u8> = (0..24).collect();
        let plain = parse_nifti(Path::new("a.nii"), &nifti_bytes([2, 3, 4], &values, None))
            .expect("valid file");
        assert_eq!(plain.dims(), [2, 3, 4]);
        assert_eq!(plain.get(1, 2, 3), Some(23.0));
        assert_eq!(plain.geometry.spacing, DVec3::splat(2.0));
        let rows = [
            [-1.5, 0.0, 0.0, 90.0],
            [0.0, 2.0, 0.0, -126.0],
            [0.0, 0.0, 3.0, -72.0],
        ];
        let oriented = parse_nifti(
            Path::new("a.nii"),
            &nifti_bytes([2, 3, 4], &values, Some(rows)),
        )
        .expect("valid file");
        let g = oriented.geometry;
        assert_eq!(
            g.to_world(DVec3::new(1.0, 1.0, 1.0)),
            DVec3::new(88.5, -124.0, -69.0)
        );
        assert!(g.is_mirrored());
    }

    #[test]
    fn gzipped_file_reads_like_the_plain_one() {
        use std::io::Write;
        let values: Vec<u8> = (0..8).map(|v| v * 30).collect();
        let bytes = nifti_bytes([2, 2, 2], &values, None);
        let dir = tempfile::tempdir().expect("temp dir");
        let (plain, packed) = (dir.path().join("v.nii"), dir.path().join("v.nii.gz"));
        std::fs::write(&plain, &bytes).expect("write");
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
        gz.write_all(&bytes).expect("compress");
        std::fs::write(&packed, gz.finish().expect("gzip")).expect("write");
        let a = read_nifti(&plain).expect("plain file");
        assert_eq!(a, read_nifti(&packed).expect("gzipped file"));
        assert_eq!(a.get(1, 1, 1), Some(210.0));
    }

    #[test]
    fn truncated_data_and_bad_magic_are_errors() {
        let mut bytes = nifti_bytes([2, 2, 2], &[0; 7], None);
        let error = parse_nifti(Path::new("t.nii"), &bytes).expect_err("truncated");
        assert!(error.to_string().contains("truncated"), "{error}");
        bytes[344] = b'x';
        assert!(parse_nifti(Path::new("t.nii"), &bytes).is_err());
        assert!(parse_nifti(Path::new("t.nii"), &bytes[..100]).is_err());
    }
}
