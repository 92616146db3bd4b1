//! The LZF codec (Marc Lehmann's liblzf byte format) that PCD's `binary_compressed` encoding
//! uses: a small decompressor that checks every reference against its input and output, and
//! a greedy hash-table compressor whose output any LZF decoder reads.
//!
//! The stream is a sequence of runs, each starting with a control byte `c`:
//! - `c < 32`: `c + 1` literal bytes follow;
//! - otherwise a back reference: length `c >> 5` (7 means "7 plus the next byte"), plus 2;
//!   offset `((c & 31) << 8) + next byte + 1` bytes back from the end of the output.
//!
//! This module knows nothing of PCD; it compresses and decompresses byte slices.
//!
//! # References
//! Lehmann, M. *LibLZF* (lzf_c.c, lzf_d.c), the reference description of the format.

/// Longest literal run one control byte can announce.
const MAX_LITERAL: usize = 32;
/// Farthest back a reference can reach.
const MAX_OFFSET: usize = 1 << 13;
/// Longest match one reference can copy (7 + 255 + 2).
const MAX_MATCH: usize = 264;
/// Shortest match worth a reference.
const MIN_MATCH: usize = 3;
/// log2 of the compressor's hash table size.
const HASH_LOG: u32 = 14;

/// A malformed LZF stream: what went wrong and where.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("malformed LZF stream: {0}")]
pub struct LzfError(String);

/// Decompresses `input`, which must expand to exactly `expected_len` bytes.
///
/// # Errors
/// `LzfError` when a run reads past the end of the input, a reference reaches before the
/// start of the output, or the output is longer or shorter than `expected_len`.
pub fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    let mut out = Vec::with_capacity(expected_len);
    let mut i = 0;
    let byte_at = |i: usize| {
        input
            .get(i)
            .copied()
            .ok_or_else(|| LzfError(format!("input ends inside the run starting near byte {i}")))
    };
    while i < input.len() {
        let control = usize::from(input[i]);
        let run_start = i;
        i += 1;
        if control < MAX_LITERAL {
            let len = control + 1;
            let literal = input.get(i..i + len).ok_or_else(|| {
                LzfError(format!(
                    "literal run of {len} bytes at byte {run_start} runs past the end of the input"
                ))
            })?;
            check_room(out.len(), len, expected_len, run_start)?;
            out.extend_from_slice(literal);
            i += len;
        } else {
            let mut len = control >> 5;
            if len == 7 {
                len += usize::from(byte_at(i)?);
                i += 1;
            }
            len += 2;
            let offset = ((control & 0x1f) << 8) + usize::from(byte_at(i)?) + 1;
            i += 1;
            if offset > out.len() {
                return Err(LzfError(format!(
                    "back reference at byte {run_start} reaches {offset} bytes back, before the start of the output ({} bytes)",
                    out.len()
                )));
            }
            check_room(out.len(), len, expected_len, run_start)?;
            let start = out.len() - offset;
            // Byte by byte: a reference may overlap the bytes it produces.
            for k in start..start + len {
                out.push(out[k]);
            }
        }
    }
    if out.len() != expected_len {
        return Err(LzfError(format!(
            "stream expands to {} bytes; expected {expected_len}",
            out.len()
        )));
    }
    Ok(out)
}

fn check_room(have: usize, adding: usize, expected: usize, at: usize) -> Result<(), LzfError> {
    if have + adding > expected {
        Err(LzfError(format!(
            "run at byte {at} expands past the expected {expected} bytes"
        )))
    } else {
        Ok(())
    }
}

/// Compresses `input` into an LZF stream.
pub fn compress(input: &[u8]) -> Vec<u8> {
    let n = input.len();
    let mut out = Vec::with_capacity(n + n / MAX_LITERAL + 1);
    let mut table = vec![usize::MAX; 1 << HASH_LOG];
    let mut literal_start = 0;
    let mut i = 0;
    while i + MIN_MATCH <= n {
        let h = hash(&input[i..i + MIN_MATCH]);
        let candidate = table[h];
        table[h] = i;
        let reachable = candidate != usize::MAX && i - candidate <= MAX_OFFSET;
        if reachable && input[candidate..candidate + MIN_MATCH] == input[i..i + MIN_MATCH] {
            let limit = MAX_MATCH.min(n - i);
            let mut len = MIN_MATCH;
            while len < limit && input[candidate + len] == input[i + len] {
                len += 1;
            }
            push_literals(&mut out, &input[literal_start..i]);
            push_reference(&mut out, i - candidate - 1, len);
            for k in i + 1..(i + len).min(n.saturating_sub(MIN_MATCH - 1)) {
                table[hash(&input[k..k + MIN_MATCH])] = k;
            }
            i += len;
            literal_start = i;
        } else {
            i += 1;
        }
    }
    push_literals(&mut out, &input[literal_start..]);
    out
}

fn hash(bytes: &[u8]) -> usize {
    let v = u32::from(bytes[0]) << 16 | u32::from(bytes[1]) << 8 | u32::from(bytes[2]);
    (v.wrapping_mul(2_654_435_761) >> (32 - HASH_LOG)) as usize
}

fn push_literals(out: &mut Vec<u8>, literals: &[u8]) {
    for run in literals.chunks(MAX_LITERAL) {
        out.push((run.len() - 1) as u8);
        out.extend_from_slice(run);
    }
}

/// Appends a reference copying `len` bytes from `offset + 1` bytes back.
fn push_reference(out: &mut Vec<u8>, offset: usize, len: usize) {
    debug_assert!(offset < MAX_OFFSET && (MIN_MATCH..=MAX_MATCH).contains(&len));
    let high = (offset >> 8) as u8;
    let low = (offset & 0xff) as u8;
    let code = len - 2;
    if code < 7 {
        out.push(((code as u8) << 5) | high);
    } else {
        out.push((7 << 5) | high);
        out.push((code - 7) as u8);
    }
    out.push(low);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn repetitive_data_shrinks_and_comes_back() {
        let data: Vec<u8> = (0..10_000u32).map(|i| (i % 7) as u8).collect();
        let packed = compress(&data);
        assert!(packed.len() < data.len() / 10, "{} bytes", packed.len());
        assert_eq!(decompress(&packed, data.len()), Ok(data));
    }

    #[test]
    fn hand_made_stream_decodes() {
        // "abc" as literals, then a reference of length 6 at offset 3: "abcabcabc".
        let stream = [2, b'a', b'b', b'c', (4 << 5), 2];
        assert_eq!(decompress(&stream, 9).expect("valid"), b"abcabcabc");
    }

    #[test]
    fn empty_input_round_trips() {
        assert!(compress(&[]).is_empty());
        assert_eq!(decompress(&[], 0), Ok(Vec::new()));
    }

    #[test]
    fn lzf_malformed_streams_give_errors() {
        // A reference before any output.
        assert!(decompress(&[0x20, 0x00], 3).is_err());
        // A literal run longer than the input.
        assert!(decompress(&[5, b'a'], 6).is_err());
        // A reference cut off before its offset byte.
        assert!(decompress(&[0, b'a', 0x20], 4).is_err());
        // The right bytes but the wrong expected size.
        let packed = compress(b"hello hello hello");
        assert!(decompress(&packed, 16).is_err());
        assert!(decompress(&packed, 18).is_err());
    }

    proptest! {
        #[test]
        fn lzf_round_trips_any_bytes(data in proptest::collection::vec(
            prop_oneof![any::<u8>(), 0u8..3], 0..5000)
        ) {
            let packed = compress(&data);
            prop_assert_eq!(decompress(&packed, data.len()), Ok(data));
        }

        #[test]
        fn lzf_rejects_garbage_without_panicking(
            data in proptest::collection::vec(any::<u8>(), 0..200),
            expected in 0usize..2000,
        ) {
            if let Ok(out) = decompress(&data, expected) {
                prop_assert_eq!(out.len(), expected);
            }
        }
    }
}
