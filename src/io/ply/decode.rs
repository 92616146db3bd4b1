//! Scalar decoding and encoding for PLY bodies: binary values of every type and byte order,
//! ASCII tokens, and the monomorphised column decoders the fast binary path uses.
//!
//! The fast path decodes one column (a property, or a packed x y z triple) of many fixed-size
//! records per call through a function pointer picked once per element, so the inner loops
//! have no per-value dispatch. This file knows nothing about which property means what.

use glam::DVec3;

use crate::core::ScalarType;

/// A scalar type in one byte order, decoded to `f64`.
pub trait Wire {
    /// Bytes per value.
    const SIZE: usize;
    /// Decodes the value at the start of `bytes` (which holds at least `SIZE` bytes).
    fn get(bytes: &[u8]) -> f64;
}

macro_rules! wire {
    ($name:ident, $t:ty, $from:ident) => {
        pub struct $name;
        impl Wire for $name {
            const SIZE: usize = std::mem::size_of::<$t>();
            #[inline(always)]
            fn get(bytes: &[u8]) -> f64 {
                let mut raw = [0u8; std::mem::size_of::<$t>()];
                raw.copy_from_slice(&bytes[..Self::SIZE]);
                <$t>::$from(raw) as f64
            }
        }
    };
}

wire!(I8Le, i8, from_le_bytes);
wire!(U8Le, u8, from_le_bytes);
wire!(I16Le, i16, from_le_bytes);
wire!(U16Le, u16, from_le_bytes);
wire!(I32Le, i32, from_le_bytes);
wire!(U32Le, u32, from_le_bytes);
wire!(F32Le, f32, from_le_bytes);
wire!(F64Le, f64, from_le_bytes);
wire!(I16Be, i16, from_be_bytes);
wire!(U16Be, u16, from_be_bytes);
wire!(I32Be, i32, from_be_bytes);
wire!(U32Be, u32, from_be_bytes);
wire!(F32Be, f32, from_be_bytes);
wire!(F64Be, f64, from_be_bytes);

/// Decodes one binary value of type `ty` from the start of `bytes` (at least `ty.size()`
/// bytes). The slow path: one dispatch per value.
pub fn read_scalar(ty: ScalarType, big_endian: bool, bytes: &[u8]) -> f64 {
    match (ty, big_endian) {
        (ScalarType::I8, _) => I8Le::get(bytes),
        (ScalarType::U8, _) => U8Le::get(bytes),
        (ScalarType::I16, false) => I16Le::get(bytes),
        (ScalarType::U16, false) => U16Le::get(bytes),
        (ScalarType::I32, false) => I32Le::get(bytes),
        (ScalarType::U32, false) => U32Le::get(bytes),
        (ScalarType::F32, false) => F32Le::get(bytes),
        (ScalarType::F64, false) => F64Le::get(bytes),
        (ScalarType::I16, true) => I16Be::get(bytes),
        (ScalarType::U16, true) => U16Be::get(bytes),
        (ScalarType::I32, true) => I32Be::get(bytes),
        (ScalarType::U32, true) => U32Be::get(bytes),
        (ScalarType::F32, true) => F32Be::get(bytes),
        (ScalarType::F64, true) => F64Be::get(bytes),
    }
}

/// Appends one `DVec3` per `stride`-byte record of `data`, reading x, y, z at the offsets.
pub type Vec3Decoder = fn(data: &[u8], stride: usize, offsets: [usize; 3], out: &mut Vec<DVec3>);

/// Appends one value per `stride`-byte record of `data`, read at `offset`.
pub type ColumnDecoder = fn(data: &[u8], stride: usize, offset: usize, out: &mut Vec<f64>);

fn decode_vec3<W: Wire>(data: &[u8], stride: usize, offsets: [usize; 3], out: &mut Vec<DVec3>) {
    let [ox, oy, oz] = offsets;
    out.extend(data.chunks_exact(stride).map(|record| {
        DVec3::new(
            W::get(&record[ox..]),
            W::get(&record[oy..]),
            W::get(&record[oz..]),
        )
    }));
}

/// x y z stored back to back as `f32`: one slice check per record.
fn decode_packed_f32<const BIG: bool>(
    data: &[u8],
    stride: usize,
    offsets: [usize; 3],
    out: &mut Vec<DVec3>,
) {
    let o = offsets[0];
    out.extend(data.chunks_exact(stride).map(|record| {
        let v: &[u8; 12] = record[o..o + 12]
            .try_into()
            .expect("a 12-byte slice converts to [u8; 12]");
        let f = |i: usize| {
            let raw = [v[i], v[i + 1], v[i + 2], v[i + 3]];
            if BIG {
                f32::from_be_bytes(raw) as f64
            } else {
                f32::from_le_bytes(raw) as f64
            }
        };
        DVec3::new(f(0), f(4), f(8))
    }));
}

fn decode_column<W: Wire>(data: &[u8], stride: usize, offset: usize, out: &mut Vec<f64>) {
    out.extend(
        data.chunks_exact(stride)
            .map(|record| W::get(&record[offset..])),
    );
}

/// The `Vec3Decoder` for three values of one type `ty`; `packed` when the three are stored
/// back to back (offsets `o, o + size, o + 2 size`).
pub fn vec3_decoder(ty: ScalarType, big_endian: bool, packed: bool) -> Vec3Decoder {
    match (ty, big_endian) {
        (ScalarType::F32, false) if packed => decode_packed_f32::<false>,
        (ScalarType::F32, true) if packed => decode_packed_f32::<true>,
        (ScalarType::I8, _) => decode_vec3::<I8Le>,
        (ScalarType::U8, _) => decode_vec3::<U8Le>,
        (ScalarType::I16, false) => decode_vec3::<I16Le>,
        (ScalarType::U16, false) => decode_vec3::<U16Le>,
        (ScalarType::I32, false) => decode_vec3::<I32Le>,
        (ScalarType::U32, false) => decode_vec3::<U32Le>,
        (ScalarType::F32, false) => decode_vec3::<F32Le>,
        (ScalarType::F64, false) => decode_vec3::<F64Le>,
        (ScalarType::I16, true) => decode_vec3::<I16Be>,
        (ScalarType::U16, true) => decode_vec3::<U16Be>,
        (ScalarType::I32, true) => decode_vec3::<I32Be>,
        (ScalarType::U32, true) => decode_vec3::<U32Be>,
        (ScalarType::F32, true) => decode_vec3::<F32Be>,
        (ScalarType::F64, true) => decode_vec3::<F64Be>,
    }
}

/// The `ColumnDecoder` for values of type `ty`.
pub fn column_decoder(ty: ScalarType, big_endian: bool) -> ColumnDecoder {
    match (ty, big_endian) {
        (ScalarType::I8, _) => decode_column::<I8Le>,
        (ScalarType::U8, _) => decode_column::<U8Le>,
        (ScalarType::I16, false) => decode_column::<I16Le>,
        (ScalarType::U16, false) => decode_column::<U16Le>,
        (ScalarType::I32, false) => decode_column::<I32Le>,
        (ScalarType::U32, false) => decode_column::<U32Le>,
        (ScalarType::F32, false) => decode_column::<F32Le>,
        (ScalarType::F64, false) => decode_column::<F64Le>,
        (ScalarType::I16, true) => decode_column::<I16Be>,
        (ScalarType::U16, true) => decode_column::<U16Be>,
        (ScalarType::I32, true) => decode_column::<I32Be>,
        (ScalarType::U32, true) => decode_column::<U32Be>,
        (ScalarType::F32, true) => decode_column::<F32Be>,
        (ScalarType::F64, true) => decode_column::<F64Be>,
    }
}

/// Parses an ASCII token as a value of type `ty`. Integer types accept an integral decimal
/// written with a fraction or exponent (`255.0`) too; floats of type `F32` are rounded to
/// `f32` directly from the decimal, so an ASCII file gives the same values as its binary twin.
///
/// # Errors
/// A message saying what the token should have been.
pub fn parse_token(token: &str, ty: ScalarType) -> Result<f64, String> {
    let value = match ty {
        ScalarType::F32 => token.parse::<f32>().map(f64::from).ok(),
        ScalarType::F64 => token.parse::<f64>().ok(),
        _ => parse_integer(token),
    };
    let value = value.ok_or_else(|| {
        format!(
            "expected a {} value, found {:?}",
            ty.ply_name(),
            shorten(token)
        )
    })?;
    if !ty.is_float() && !fits(value, ty) {
        return Err(format!("value {token} does not fit in {}", ty.ply_name()));
    }
    Ok(value)
}

fn parse_integer(token: &str) -> Option<f64> {
    if let Ok(v) = token.parse::<i64>() {
        return Some(v as f64);
    }
    let v = token.parse::<f64>().ok()?;
    (v.is_finite() && v.fract() == 0.0).then_some(v)
}

/// True when `value` is an integer in the range of integer type `ty`.
pub fn fits(value: f64, ty: ScalarType) -> bool {
    let (lo, hi) = match ty {
        ScalarType::I8 => (i8::MIN as f64, i8::MAX as f64),
        ScalarType::U8 => (0.0, u8::MAX as f64),
        ScalarType::I16 => (i16::MIN as f64, i16::MAX as f64),
        ScalarType::U16 => (0.0, u16::MAX as f64),
        ScalarType::I32 => (i32::MIN as f64, i32::MAX as f64),
        ScalarType::U32 => (0.0, u32::MAX as f64),
        ScalarType::F32 | ScalarType::F64 => return true,
    };
    value >= lo && value <= hi
}

pub(super) fn shorten(token: &str) -> String {
    token.chars().take(40).collect()
}

/// Appends `value` as ASCII text of type `ty`: floats in the shortest form that parses back
/// to the same value (as `f32` for `F32`), integers rounded and saturated.
pub fn put_ascii(out: &mut Vec<u8>, ty: ScalarType, value: f64) {
    use std::io::Write;
    let written = match ty {
        ScalarType::F32 => write!(out, "{:?}", value as f32),
        ScalarType::F64 => write!(out, "{value:?}"),
        ScalarType::I8 => write!(out, "{}", value.round() as i8),
        ScalarType::U8 => write!(out, "{}", value.round() as u8),
        ScalarType::I16 => write!(out, "{}", value.round() as i16),
        ScalarType::U16 => write!(out, "{}", value.round() as u16),
        ScalarType::I32 => write!(out, "{}", value.round() as i32),
        ScalarType::U32 => write!(out, "{}", value.round() as u32),
    };
    written.expect("writing to a Vec cannot fail");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_values_decode_in_both_byte_orders() {
        assert_eq!(read_scalar(ScalarType::I16, false, &[0xfe, 0xff]), -2.0);
        assert_eq!(read_scalar(ScalarType::I16, true, &[0xff, 0xfe]), -2.0);
        assert_eq!(
            read_scalar(ScalarType::F32, true, &1.5f32.to_be_bytes()),
            1.5
        );
        assert_eq!(
            read_scalar(ScalarType::U32, false, &u32::MAX.to_le_bytes()),
            u32::MAX as f64
        );
    }

    #[test]
    fn columns_decode_strided_records() {
        let mut data = Vec::new();
        for i in 0..4 {
            data.push(9u8);
            for axis in 0..3 {
                data.extend_from_slice(&((i * 3 + axis) as f32).to_le_bytes());
            }
        }
        let mut packed = Vec::new();
        vec3_decoder(ScalarType::F32, false, true)(&data, 13, [1, 5, 9], &mut packed);
        let mut loose = Vec::new();
        vec3_decoder(ScalarType::F32, false, false)(&data, 13, [1, 5, 9], &mut loose);
        assert_eq!(packed, loose);
        assert_eq!(packed[3], DVec3::new(9.0, 10.0, 11.0));
        let mut flags = Vec::new();
        column_decoder(ScalarType::U8, false)(&data, 13, 0, &mut flags);
        assert_eq!(flags, [9.0; 4]);
    }

    #[test]
    fn tokens_parse_with_range_checks() {
        assert_eq!(parse_token("255", ScalarType::U8), Ok(255.0));
        assert_eq!(parse_token("255.0", ScalarType::U8), Ok(255.0));
        assert!(parse_token("256", ScalarType::U8).is_err());
        assert!(parse_token("-1", ScalarType::U32).is_err());
        assert!(parse_token("1.5", ScalarType::I32).is_err());
        assert_eq!(parse_token("0.1", ScalarType::F32), Ok(0.1f32 as f64));
        assert_eq!(parse_token("-7e-5", ScalarType::F64), Ok(-7e-5));
        assert!(parse_token("x", ScalarType::F64).is_err());
    }

    #[test]
    fn ascii_output_parses_back_exactly() {
        for v in [0.1, -1e-300, 1e300, 123456.789, f64::MIN_POSITIVE] {
            let mut out = Vec::new();
            put_ascii(&mut out, ScalarType::F64, v);
            let text = String::from_utf8(out).expect("utf8");
            assert_eq!(parse_token(&text, ScalarType::F64), Ok(v));
            let mut out = Vec::new();
            put_ascii(&mut out, ScalarType::F32, v);
            let text = String::from_utf8(out).expect("utf8");
            assert_eq!(parse_token(&text, ScalarType::F32), Ok(v as f32 as f64));
        }
    }
}
