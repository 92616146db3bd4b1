//! Bulk arrays in a job's files as fixed little-endian layouts: a body is a sequence of
//! 64-bit words and columns, each column its record count (`u64` LE) followed by the records'
//! bytes, plain old data (`bytemuck::Pod`: integers, floats and arrays of them, no padding)
//! laid out as in memory on a little-endian machine.
//!
//! The stage that owns a file says which words and columns it holds, in which order, and
//! versions that layout (its file's magic); nothing here depends on a serializer. Small
//! metadata records go through `crate::job::state` instead.
//!
//! This module writes and reads; it checks lengths, not meanings.

use bytemuck::Pod;

// The records are written as they are in memory: that is little-endian only here.
#[cfg(target_endian = "big")]
compile_error!("octosurf's job files are little-endian; big-endian machines are not supported");

/// Builds a body of words and columns.
#[derive(Debug, Default)]
pub struct ColumnWriter {
    bytes: Vec<u8>,
}

impl ColumnWriter {
    /// An empty body.
    pub fn new() -> ColumnWriter {
        ColumnWriter::default()
    }

    /// Appends one `u64`.
    pub fn word(&mut self, value: u64) -> &mut Self {
        self.bytes.extend_from_slice(&value.to_le_bytes());
        self
    }

    /// Appends a column: its length, then its records.
    pub fn column<T: Pod>(&mut self, records: &[T]) -> &mut Self {
        self.word(records.len() as u64);
        self.bytes.extend_from_slice(bytemuck::cast_slice(records));
        self
    }

    /// The body.
    pub fn finish(self) -> Vec<u8> {
        self.bytes
    }
}

/// Reads a body written by [`ColumnWriter`], in the same order; `None` from any read means
/// the body is too short or its lengths do not fit (a damaged or foreign file).
#[derive(Debug)]
pub struct ColumnReader<'a> {
    rest: &'a [u8],
}

impl<'a> ColumnReader<'a> {
    /// A reader at the start of `body`.
    pub fn new(body: &'a [u8]) -> ColumnReader<'a> {
        ColumnReader { rest: body }
    }

    /// The next `u64`.
    pub fn word(&mut self) -> Option<u64> {
        let (head, rest) = self.rest.split_first_chunk::<8>()?;
        self.rest = rest;
        Some(u64::from_le_bytes(*head))
    }

    /// The next column.
    pub fn column<T: Pod>(&mut self) -> Option<Vec<T>> {
        let count = usize::try_from(self.word()?).ok()?;
        let bytes = count.checked_mul(std::mem::size_of::<T>())?;
        if bytes > self.rest.len() {
            return None;
        }
        let (head, rest) = self.rest.split_at(bytes);
        self.rest = rest;
        // A copy: the body's bytes need not be aligned for `T`.
        let mut records = vec![T::zeroed(); count];
        bytemuck::cast_slice_mut::<T, u8>(&mut records).copy_from_slice(head);
        Some(records)
    }

    /// The next column, which must have `count` records.
    pub fn column_of<T: Pod>(&mut self, count: usize) -> Option<Vec<T>> {
        self.column().filter(|c: &Vec<T>| c.len() == count)
    }

    /// True when every byte was read.
    pub fn is_done(&self) -> bool {
        self.rest.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_and_columns_round_trip_and_short_bodies_are_refused() {
        let mut writer = ColumnWriter::new();
        writer
            .word(7)
            .column(&[1u128, u128::MAX])
            .column(&[[1.5f64, -2.0, 3.25]])
            .column::<[u8; 3]>(&[])
            .column(&[9u8, 8, 7]);
        let body = writer.finish();
        // Fixed layout: 8 + (8 + 32) + (8 + 24) + 8 + (8 + 3) bytes, little-endian.
        assert_eq!(body.len(), 99);
        assert_eq!(body[..8], 7u64.to_le_bytes());
        let mut reader = ColumnReader::new(&body);
        assert_eq!(reader.word(), Some(7));
        assert_eq!(reader.column::<u128>(), Some(vec![1, u128::MAX]));
        assert_eq!(
            reader.column_of::<[f64; 3]>(1),
            Some(vec![[1.5, -2.0, 3.25]])
        );
        assert_eq!(reader.column::<[u8; 3]>(), Some(vec![]));
        assert!(!reader.is_done());
        assert_eq!(reader.column::<u8>(), Some(vec![9, 8, 7]));
        assert!(reader.is_done());
        for cut in [0, 5, 20, 98] {
            let mut reader = ColumnReader::new(&body[..cut]);
            let complete = reader.word().is_some()
                && reader.column::<u128>().is_some()
                && reader.column::<[f64; 3]>().is_some()
                && reader.column::<[u8; 3]>().is_some()
                && reader.column::<u8>().is_some();
            assert!(!complete, "a body cut at {cut} bytes read as complete");
        }
        // A length word far beyond the body is refused, not allocated.
        let mut huge = ColumnWriter::new();
        huge.word(u64::MAX);
        assert_eq!(ColumnReader::new(&huge.finish()).column::<u64>(), None);
        assert_eq!(ColumnReader::new(&body[8..]).column_of::<u128>(3), None);
    }
}
