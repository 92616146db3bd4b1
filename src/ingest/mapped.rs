//! The spill's fast path for binary little-endian PLY inputs: points decoded straight from
//! the memory-mapped file, keyed, and scattered into key buckets in two passes over the
//! mapped bytes, without a `PointSource`, decoded `f64` chunks or a second copy of the
//! records.
//!
//! Pass one counts, per piece of the inputs, the valid points of each bucket (the top
//! `sort::BUCKET_BITS` bits of their keys); pass two decodes again and writes every record
//! straight into its slot (buckets in key order, pieces in input order inside each bucket);
//! then each bucket is sorted in cache (`sort::sort_buckets`). The result is the records of
//! `spill::sort_in_memory`'s reader path, in the same stable (key, input order) order: the
//! values are decoded exactly as the PLY reader decodes them (`f32` or `f64`, widened to
//! `f64`), and the records made by the same `PointRecord::new`.
//!
//! Only inputs whose vertex element is all scalars, with `x y z` and `nx ny nz` each of one
//! floating-point type, take this path; the caller also keeps inputs with colours or
//! weights on the reader path. This file does not parse headers (`io::ply::header`).

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use glam::DVec3;
use memmap2::{Mmap, MmapOptions};
use rayon::prelude::*;

use crate::core::ScalarType;
use crate::error::{Error, Result};
use crate::ingest::sort::{bucket_offsets, bucket_split, sort_buckets, ScatterTarget};
use crate::io::ply::header::{parse_header, Encoding, PropertyKind};
use crate::octree::record::{is_valid_point, Frame, PointRecord};

/// Points per piece of the two passes (the unit of parallel work and of progress).
const PIECE: usize = 1 << 17;

/// Three coordinates of one floating-point type at fixed offsets in a vertex record.
#[derive(Clone, Copy, Debug)]
struct Triple {
    offsets: [usize; 3],
    double: bool,
}

impl Triple {
    #[inline(always)]
    fn read(&self, record: &[u8]) -> DVec3 {
        let value = |o: usize| -> f64 {
            if self.double {
                let mut raw = [0u8; 8];
                raw.copy_from_slice(&record[o..o + 8]);
                f64::from_le_bytes(raw)
            } else {
                let mut raw = [0u8; 4];
                raw.copy_from_slice(&record[o..o + 4]);
                f64::from(f32::from_le_bytes(raw))
            }
        };
        DVec3::new(
            value(self.offsets[0]),
            value(self.offsets[1]),
            value(self.offsets[2]),
        )
    }
}

/// A binary little-endian PLY file's vertex records, memory-mapped.
pub(crate) struct MappedPly {
    /// The map's entry in the resident-set bound (a read-only shared map); declared first,
    /// so it is dropped before the map is unmapped.
    _registration: Option<crate::resident::Registration>,
    map: Mmap,
    /// Byte offset of the first vertex record.
    start: usize,
    count: usize,
    stride: usize,
    position: Triple,
    normal: Triple,
}

impl MappedPly {
    /// Maps `path` when its vertex records can be decoded here (see the module docs);
    /// `Ok(None)` when they cannot, or the file is shorter than its header says (the reader
    /// path then reports what is wrong).
    ///
    /// # Errors
    /// `Error::Io` naming the file when it cannot be opened or mapped.
    pub(crate) fn open(path: &Path) -> Result<Option<MappedPly>> {
        if !matches!(
            crate::io::Format::from_path(path),
            Ok(crate::io::Format::Ply)
        ) {
            return Ok(None);
        }
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let Ok(header) = parse_header(&mut BufReader::with_capacity(1 << 16, &file), path) else {
            return Ok(None);
        };
        if header.encoding != Encoding::BinaryLittleEndian {
            return Ok(None);
        }
        let Some((index, element)) = header.element("vertex") else {
            return Ok(None);
        };
        let mut start = header.body_offset;
        for before in header.elements[..index].iter().filter(|e| e.count > 0) {
            let Some(size) = before.fixed_size() else {
                return Ok(None);
            };
            start += size as u64 * before.count;
        }
        let Some(stride) = element.fixed_size() else {
            return Ok(None);
        };
        let mut offsets = Vec::with_capacity(element.properties.len());
        let mut offset = 0;
        for property in &element.properties {
            offsets.push(offset);
            if let PropertyKind::Scalar(t) = property.kind {
                offset += t.size();
            }
        }
        let triple = |names: [&str; 3]| -> Option<Triple> {
            let mut found = [(0usize, ScalarType::F32); 3];
            for (slot, name) in found.iter_mut().zip(names) {
                let i = element.property_index(name)?;
                let PropertyKind::Scalar(t) = element.properties[i].kind else {
                    return None;
                };
                *slot = (offsets[i], t);
            }
            let t = found[0].1;
            (found.iter().all(|(_, u)| *u == t) && t.is_float()).then(|| Triple {
                offsets: found.map(|(o, _)| o),
                double: t == ScalarType::F64,
            })
        };
        let (Some(position), Some(normal)) = (triple(["x", "y", "z"]), triple(["nx", "ny", "nz"]))
        else {
            return Ok(None);
        };
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let body = (stride as u64).checked_mul(element.count);
        let (Some(body), Ok(count)) = (body, usize::try_from(element.count)) else {
            return Ok(None);
        };
        if !start.checked_add(body).is_some_and(|end| end <= len) || count == 0 {
            return Ok(None);
        }
        // SAFETY: inputs are only read; the job refuses to continue when an input's size,
        // modification time or sampled bytes changed, and a file changed while it is mapped
        // can at worst give other point values, which `sort_mapped` checks against the scan.
        // Populated when it is small against the resident-set bound: the page tables are
        // filled in one call (the file is normally in the page cache) rather than by a fault
        // per few pages as the two passes read it. A large input is faulted in as it is read
        // and its pages released by the bound behind the passes.
        let small = crate::resident::current_bound().map_or(true, |b| len < b / 4);
        let mut options = MmapOptions::new();
        if small {
            options.populate();
        }
        let map = unsafe { options.map(&file) }.map_err(|e| Error::io(path, e))?;
        Ok(Some(MappedPly {
            _registration: crate::resident::register(&map),
            map,
            start: start as usize,
            count,
            stride,
            position,
            normal,
        }))
    }

    /// The bytes of vertex records `from..to`.
    fn records(&self, from: usize, to: usize) -> &[u8] {
        &self.map[self.start + from * self.stride..self.start + to * self.stride]
    }
}

/// A stretch of one input's points: the unit of both passes.
struct Piece {
    input: usize,
    from: usize,
    to: usize,
}

/// The records of every valid point of `inputs` (input `i` being source `i`), sorted by key
/// and then input order; `kept` is how many the scan counted, `name(i)` input `i`'s name.
///
/// # Errors
/// `Error::Job` naming `job` when the inputs now hold another number of valid points than
/// their scan counted (they changed during the ingest).
pub(crate) fn sort_mapped(
    inputs: &[MappedPly],
    frame: &Frame,
    depth: u8,
    kept: usize,
    job: &Path,
    progress: &(impl Fn(u64) + Sync),
) -> Result<Vec<PointRecord>> {
    let bits = 3 * u32::from(depth);
    let (top, shift) = bucket_split(bits);
    let buckets = 1usize << top;
    let mask = buckets as u64 - 1;
    let pieces: Vec<Piece> = inputs
        .iter()
        .enumerate()
        .flat_map(|(input, m)| {
            (0..m.count.div_ceil(PIECE)).map(move |p| Piece {
                input,
                from: p * PIECE,
                to: ((p + 1) * PIECE).min(m.count),
            })
        })
        .collect();
    let counts: Vec<Vec<usize>> = pieces
        .par_iter()
        .map(|piece| {
            let mut c = vec![0usize; buckets];
            for_each_key(&inputs[piece.input], piece, frame, depth, |key| {
                c[((key >> shift) & mask) as usize] += 1
            });
            c
        })
        .collect();
    let (offsets, starts) = bucket_offsets(&counts, buckets);
    let changed = |now: usize| {
        Error::Job {
        path: job.to_path_buf(),
        message: format!(
            "the inputs now hold {now} valid points, not the {kept} their scan counted; were they changed during the ingest?"
        ),
    }
    };
    let total = starts[buckets];
    if total != kept {
        return Err(changed(total));
    }
    let mut records: Vec<PointRecord> = Vec::with_capacity(total);
    let target = ScatterTarget(records.as_mut_ptr());
    let consistent = pieces
        .par_iter()
        .zip(offsets)
        .zip(&counts)
        .map(|((piece, mut next), counts)| {
            let ends: Vec<usize> = next.iter().zip(counts).map(|(o, c)| o + c).collect();
            let mut fits = true;
            for_each_record(&inputs[piece.input], piece, frame, depth, |r| {
                let b = ((r.key >> shift) & mask) as usize;
                let slot = &mut next[b];
                if *slot < ends[b] {
                    // SAFETY: the slots `offsets[piece][b] .. ends[b]` of all pieces and
                    // buckets partition `0..total` (`bucket_offsets`), `records` has room
                    // for `total` and outlives this pass, and the check above keeps each
                    // piece inside its own slots (were the file to change between the
                    // passes), so no slot is written twice or out of bounds.
                    unsafe { target.write(*slot, r) };
                    *slot += 1;
                } else {
                    fits = false;
                }
            });
            progress((piece.to - piece.from) as u64);
            fits && next == ends
        })
        .reduce(|| true, |a, b| a && b);
    if !consistent {
        return Err(changed(total));
    }
    // SAFETY: every piece wrote exactly its slots (each ended at its `ends`, after writing
    // only below them), and those slots partition `0..total`: all `total` records are
    // initialised, inside the capacity reserved above.
    unsafe { records.set_len(total) };
    sort_buckets(&mut records, &starts, shift, &|r: &PointRecord| r.key);
    Ok(records)
}

/// Calls `f` with the key of every valid point of `piece`, in order: `for_each_record`'s
/// keys, without the work on the normals that the key does not depend on.
#[inline(always)]
fn for_each_key(m: &MappedPly, piece: &Piece, frame: &Frame, depth: u8, mut f: impl FnMut(u64)) {
    for record in m.records(piece.from, piece.to).chunks_exact(m.stride) {
        let p = m.position.read(record);
        let n = m.normal.read(record);
        if is_valid_point(p, n) {
            // The key depends on the position alone (`PointRecord::new`).
            f(PointRecord::new(frame.to_unit(p), DVec3::X, 0, depth).key);
        }
    }
}

/// Calls `f` with the record of every valid point of `piece`, in order.
#[inline(always)]
fn for_each_record(
    m: &MappedPly,
    piece: &Piece,
    frame: &Frame,
    depth: u8,
    mut f: impl FnMut(PointRecord),
) {
    let source = piece.input as u16;
    for record in m.records(piece.from, piece.to).chunks_exact(m.stride) {
        let p = m.position.read(record);
        let n = m.normal.read(record);
        if is_valid_point(p, n) {
            f(PointRecord::new(frame.to_unit(p), n, source, depth));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ply(path: &Path, format: &str, vertex: &str, body: &[u8]) {
        let mut bytes = format!(
            "ply\nformat {format} 1.0\nelement face 0\nproperty list uchar int vertex_indices\nelement vertex 2\n{vertex}end_header\n"
        )
        .into_bytes();
        bytes.extend_from_slice(body);
        std::fs::write(path, bytes).expect("write");
    }

    #[test]
    fn binary_little_endian_float_vertices_are_mapped_and_decoded_at_their_offsets() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.ply");
        let props = "property uchar tag\nproperty float x\nproperty float y\nproperty float z\nproperty double nx\nproperty double ny\nproperty double nz\n";
        let mut body = Vec::new();
        for i in 0..2u8 {
            body.push(7);
            for c in [1.5f32, -2.0, 0.25].map(|c| c * f32::from(i + 1)) {
                body.extend_from_slice(&c.to_le_bytes());
            }
            for c in [0.0f64, 0.6, -0.8] {
                body.extend_from_slice(&c.to_le_bytes());
            }
        }
        ply(&path, "binary_little_endian", props, &body);
        let m = MappedPly::open(&path).expect("open").expect("mapped");
        assert_eq!((m.count, m.stride), (2, 37));
        let second = m.records(1, 2);
        assert_eq!(m.position.read(second), DVec3::new(3.0, -4.0, 0.5));
        assert_eq!(m.normal.read(second), DVec3::new(0.0, 0.6, -0.8));
        // Other encodings, integer coordinates and short files take the reader path.
        ply(&path, "binary_big_endian", props, &body);
        assert!(MappedPly::open(&path).expect("open").is_none());
        ply(&path, "binary_little_endian", props, &body[..60]);
        assert!(MappedPly::open(&path).expect("open").is_none());
        let ints = props.replace("float", "int");
        ply(&path, "binary_little_endian", &ints, &body);
        assert!(MappedPly::open(&path).expect("open").is_none());
        let xyz = dir.path().join("a.xyz");
        std::fs::write(&xyz, "0 0 0 0 0 1\n").expect("write");
        assert!(MappedPly::open(&xyz).expect("open").is_none());
    }
}
