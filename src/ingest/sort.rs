//! In-memory sorting for the ingest passes: a stable least-significant-digit radix sort on
//! integer keys, so runs sort in linear time and ties keep their order. The digit width is
//! chosen per call (at most 12 bits, as few passes as that allows: 24-bit depth-8 keys take
//! two passes of 12 bits, 30-bit depth-10 keys three of 10), and passes over digits that all
//! items share are skipped.
//!
//! Each pass runs on all rayon threads: the items are cut into one piece per thread, each
//! piece counts its digits, the offsets are laid out digit by digit and piece by piece, and
//! every piece scatters its items into its own disjoint slots. The result is the one stable
//! order, whatever the thread count.
//!
//! `bucket_sort_by_key` goes through memory once instead of once per digit: a stable scatter
//! on the top `BUCKET_BITS` bits of the keys, then every bucket, small enough to stay in
//! cache, sorted on its remaining bits on one thread (`sort_buckets`, buckets in parallel).
//! The spill sorts with it; `spill`'s mapped path scatters into the buckets itself.
//!
//! It sorts slices it is given; choosing run sizes is the caller's business.

use rayon::prelude::*;

/// Widest digit, in bits.
const MAX_DIGIT_BITS: u32 = 12;
/// Below this many items a pass runs on one thread.
const PARALLEL_MIN: usize = 1 << 16;

/// The digit width for keys of `bits` bits: as few passes as `MAX_DIGIT_BITS` allows, the
/// bits spread evenly over them.
fn digit_bits(bits: u32) -> u32 {
    let passes = bits.div_ceil(MAX_DIGIT_BITS).max(1);
    bits.div_ceil(passes).max(1)
}

/// A raw pointer to the scratch buffer that the pieces of one pass write through.
#[derive(Clone, Copy)]
pub(crate) struct ScatterTarget<T>(pub(crate) *mut T);

impl<T> ScatterTarget<T> {
    /// Writes `item` into slot `slot`.
    ///
    /// # Safety
    /// `slot` lies inside the buffer, and no other thread writes or reads it meanwhile.
    pub(crate) unsafe fn write(self, slot: usize, item: T) {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(slot).write(item) }
    }
}
// SAFETY: the pointer is only used inside one pass, where every piece writes a disjoint set
// of slots (see `scatter`), and the buffer outlives the pass.
unsafe impl<T: Send> Send for ScatterTarget<T> {}
// SAFETY: as above; no two threads ever touch the same slot.
unsafe impl<T: Send> Sync for ScatterTarget<T> {}

/// Sorts `items` by `key`, stably, looking only at the low `bits` bits of the keys.
/// `scratch` is reused between calls to avoid reallocating.
pub fn radix_sort_by_key<T: Copy + Send + Sync>(
    items: &mut Vec<T>,
    scratch: &mut Vec<T>,
    bits: u32,
    key: impl Fn(&T) -> u64 + Sync,
) {
    let n = items.len();
    if n < 2 {
        return;
    }
    scratch.clear();
    scratch.resize(n, items[0]);
    let digit = digit_bits(bits);
    let radix = 1usize << digit;
    let mask = radix as u64 - 1;
    let pieces = if n < PARALLEL_MIN {
        1
    } else {
        rayon::current_num_threads().max(1)
    };
    let piece_len = n.div_ceil(pieces);
    let mut shift = 0;
    while shift < bits {
        let digit_of = |item: &T| ((key(item) >> shift) & mask) as usize;
        let counts: Vec<Vec<usize>> = items
            .par_chunks(piece_len)
            .map(|piece| {
                let mut c = vec![0usize; radix];
                for item in piece {
                    c[digit_of(item)] += 1;
                }
                c
            })
            .collect();
        let all_one_digit = (0..radix).any(|d| counts.iter().map(|c| c[d]).sum::<usize>() == n);
        if !all_one_digit {
            let offsets = piece_offsets(&counts, radix);
            scatter(items, scratch, piece_len, offsets, &digit_of);
            std::mem::swap(items, scratch);
        }
        shift += digit;
    }
}

/// Where each piece's items of each digit start: digit by digit, piece by piece.
fn piece_offsets(counts: &[Vec<usize>], radix: usize) -> Vec<Vec<usize>> {
    let mut offsets = vec![vec![0usize; radix]; counts.len()];
    let mut total = 0;
    for d in 0..radix {
        for (piece, c) in counts.iter().enumerate() {
            offsets[piece][d] = total;
            total += c[d];
        }
    }
    offsets
}

/// Moves every item of `items` to its slot in `scratch`, each piece from its own offsets.
fn scatter<T: Copy + Send + Sync>(
    items: &[T],
    scratch: &mut [T],
    piece_len: usize,
    offsets: Vec<Vec<usize>>,
    digit_of: &(impl Fn(&T) -> usize + Sync),
) {
    assert_eq!(items.len(), scratch.len(), "scratch is sized to the items");
    let target = ScatterTarget(scratch.as_mut_ptr());
    items
        .par_chunks(piece_len)
        .zip(offsets)
        .for_each(|(piece, mut next)| {
            for item in piece {
                let slot = &mut next[digit_of(item)];
                // SAFETY: the offsets partition `0..items.len()` (their counts add up to the
                // items, laid out without overlap by `piece_offsets`), so each slot is written
                // by exactly one piece, once, and lies inside `scratch`, which is borrowed
                // mutably for the whole pass.
                unsafe { target.write(*slot, *item) };
                *slot += 1;
            }
        });
}

/// Key bits the first pass of `bucket_sort_by_key` buckets on (the top ones): 4096 buckets,
/// whose write streams stay in the L2 cache while one pass scatters into them.
pub const BUCKET_BITS: u32 = 12;
/// Fewest items for which `bucket_sort_by_key` buckets first (fewer are sorted directly).
const BUCKET_MIN: usize = 1 << 15;

/// How `bucket_sort_by_key` splits keys of `bits` bits: the number of top bits bucketed on,
/// and the shift that brings them down (the low bits sorted within each bucket).
pub fn bucket_split(bits: u32) -> (u32, u32) {
    let top = bits.min(BUCKET_BITS);
    (top, bits - top)
}

/// Where each piece's items of each bucket start: bucket by bucket, piece by piece (so a
/// stable scatter keeps the pieces' order inside each bucket); and where each bucket starts
/// (one more entry: the total).
pub fn bucket_offsets(counts: &[Vec<usize>], buckets: usize) -> (Vec<Vec<usize>>, Vec<usize>) {
    let mut offsets = vec![vec![0usize; buckets]; counts.len()];
    let mut starts = Vec::with_capacity(buckets + 1);
    let mut total = 0;
    for b in 0..buckets {
        starts.push(total);
        for (piece, c) in counts.iter().enumerate() {
            offsets[piece][b] = total;
            total += c[b];
        }
    }
    starts.push(total);
    (offsets, starts)
}

/// Sorts `items` by `key` like `radix_sort_by_key`, stably on the low `bits` bits, with one
/// pass through memory instead of one per digit: a parallel stable scatter into scratch by
/// the top `BUCKET_BITS` bits, then every bucket (small enough to stay in cache) sorted on
/// its remaining bits by `sort_buckets`. The result is the one stable order.
/// `scratch` is reused between calls.
pub fn bucket_sort_by_key<T: Copy + Send + Sync>(
    items: &mut Vec<T>,
    scratch: &mut Vec<T>,
    bits: u32,
    key: impl Fn(&T) -> u64 + Sync,
) {
    let n = items.len();
    let (top, shift) = bucket_split(bits);
    if n < BUCKET_MIN || shift == 0 {
        return radix_sort_by_key(items, scratch, bits, key);
    }
    scratch.clear();
    scratch.resize(n, items[0]);
    let buckets = 1usize << top;
    let mask = buckets as u64 - 1;
    let bucket_of = |item: &T| ((key(item) >> shift) & mask) as usize;
    let piece_len = n.div_ceil(rayon::current_num_threads().max(1));
    let counts: Vec<Vec<usize>> = items
        .par_chunks(piece_len)
        .map(|piece| {
            let mut c = vec![0usize; buckets];
            for item in piece {
                c[bucket_of(item)] += 1;
            }
            c
        })
        .collect();
    let (offsets, starts) = bucket_offsets(&counts, buckets);
    scatter(items, scratch, piece_len, offsets, &bucket_of);
    std::mem::swap(items, scratch);
    sort_buckets(items, &starts, shift, &key);
}

/// Sorts each bucket `items[starts[b]..starts[b + 1]]` stably on the low `bits` bits of its
/// keys, buckets in parallel, each on one thread with a scratch buffer of its own (reused
/// from bucket to bucket). Each bucket's order is the one stable order, whatever the thread.
pub fn sort_buckets<T: Copy + Send + Sync>(
    items: &mut [T],
    starts: &[usize],
    bits: u32,
    key: &(impl Fn(&T) -> u64 + Sync),
) {
    let mut slices = Vec::with_capacity(starts.len().saturating_sub(1));
    let mut rest = items;
    for w in starts.windows(2) {
        let (bucket, tail) = std::mem::take(&mut rest).split_at_mut(w[1] - w[0]);
        if bucket.len() > 1 {
            slices.push(bucket);
        }
        rest = tail;
    }
    slices
        .into_par_iter()
        .with_min_len(8)
        .for_each_init(Vec::new, |scratch, bucket| {
            lsd_sort(bucket, scratch, bits, key);
        });
}

/// A one-thread stable LSD radix sort of `items` on the low `bits` bits of `key`, digits as
/// `radix_sort_by_key` chooses them, skipping digits every item shares.
fn lsd_sort<T: Copy>(items: &mut [T], scratch: &mut Vec<T>, bits: u32, key: &impl Fn(&T) -> u64) {
    let n = items.len();
    if n < 2 {
        return;
    }
    if n <= 32 {
        // Insertion sort: stable, and cheaper than counting for a handful of items.
        let low = if bits >= 64 {
            u64::MAX
        } else {
            (1u64 << bits) - 1
        };
        for i in 1..n {
            let item = items[i];
            let k = key(&item) & low;
            let mut j = i;
            while j > 0 && key(&items[j - 1]) & low > k {
                items[j] = items[j - 1];
                j -= 1;
            }
            items[j] = item;
        }
        return;
    }
    scratch.clear();
    scratch.resize(n, items[0]);
    let digit = digit_bits(bits);
    let radix = 1usize << digit;
    let mask = radix as u64 - 1;
    let mut counts = vec![0usize; radix];
    let mut in_scratch = false;
    let mut shift = 0;
    while shift < bits {
        let (from, to): (&mut [T], &mut [T]) = if in_scratch {
            (&mut scratch[..], &mut *items)
        } else {
            (&mut *items, &mut scratch[..])
        };
        counts.iter_mut().for_each(|c| *c = 0);
        for item in from.iter() {
            counts[((key(item) >> shift) & mask) as usize] += 1;
        }
        if !counts.contains(&n) {
            let mut total = 0;
            for c in counts.iter_mut() {
                let here = *c;
                *c = total;
                total += here;
            }
            for item in from.iter() {
                let slot = &mut counts[((key(item) >> shift) & mask) as usize];
                to[*slot] = *item;
                *slot += 1;
            }
            in_scratch = !in_scratch;
        }
        shift += digit;
    }
    if in_scratch {
        items.copy_from_slice(scratch);
    }
}

/// Sorts and deduplicates `keys` (using `scratch`), looking at the low `bits` bits.
pub fn sort_unique(keys: &mut Vec<u64>, scratch: &mut Vec<u64>, bits: u32) {
    radix_sort_by_key(keys, scratch, bits, |&k| k);
    keys.dedup();
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn radix_sort_is_a_stable_sort(mut items in proptest::collection::vec((0u64..1 << 20, 0u32..1000), 0..500)) {
            let mut expected = items.clone();
            expected.sort_by_key(|p| p.0);
            radix_sort_by_key(&mut items, &mut Vec::new(), 20, |p| p.0);
            prop_assert_eq!(items, expected);
        }
    }

    #[test]
    fn a_parallel_sort_of_many_items_equals_the_standard_stable_sort() {
        let mut items: Vec<(u64, u32)> = (0..200_000u32)
            .map(|i| ((u64::from(i).wrapping_mul(0x9e37_79b9) >> 7) & 0xff_ffff, i))
            .collect();
        let mut expected = items.clone();
        expected.sort_by_key(|p| p.0);
        radix_sort_by_key(&mut items, &mut Vec::new(), 24, |p| p.0);
        assert_eq!(items, expected);
    }

    #[test]
    fn the_bucket_sort_equals_the_standard_stable_sort_for_every_key_width() {
        for bits in [13u32, 24, 30, 48] {
            let mask = (1u64 << bits) - 1;
            let mut items: Vec<(u64, u32)> = (0..100_000u32)
                .map(|i| {
                    let spread = u64::from(i).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11;
                    // A third of the keys crowd into one top bucket, some repeat exactly.
                    let key = match i % 3 {
                        0 => spread & (mask >> 12),
                        1 => (spread >> 5) & 0xff,
                        _ => spread,
                    };
                    (key & mask, i)
                })
                .collect();
            let mut expected = items.clone();
            expected.sort_by_key(|p| p.0);
            let mut scratch = Vec::new();
            bucket_sort_by_key(&mut items, &mut scratch, bits, |p| p.0);
            assert_eq!(items, expected, "{bits} bits");
        }
    }

    #[test]
    fn digits_are_at_most_twelve_bits_in_as_few_passes_as_possible() {
        assert_eq!(digit_bits(24), 12);
        assert_eq!(digit_bits(30), 10);
        assert_eq!(digit_bits(48), 12);
        assert_eq!(digit_bits(3), 3);
        assert_eq!(digit_bits(0), 1);
    }

    #[test]
    fn sort_unique_removes_duplicates() {
        let mut keys = vec![5, 3, 5, 1 << 40, 0, 3];
        sort_unique(&mut keys, &mut Vec::new(), 48);
        assert_eq!(keys, vec![0, 3, 5, 1 << 40]);
    }
}
