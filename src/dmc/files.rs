//! The bodies of the extraction's chunk files (`chunk-K.part`) and component files
//! (`components-K.bin`) as fixed little-endian columns (`crate::job::columns`), so that no
//! job on disk depends on a serializer's layout. `crate::dmc::job` frames them (magic,
//! count, length, checksum) and decides what a file that does not decode means.
//!
//! A part: the chunk index, then the columns `ids` (u128), `first`, `copies` (u32),
//! `positions`, `normals` ([f64; 3]), `densities` (f64), `colors` ([u8; 3]), `faces`
//! ([u128; 3]), the face keys as three columns (`owner`, `cell`: u64; `rank`: u8), the moved
//! corners as five (`owner`, `cell`, `rank`, `vertex`: u128, `copy`: u32) and `reach` (u64).
//!
//! Components: the chunk index, then `face_node` and `vertex_node` (u32, `u32::MAX` for
//! none), the nodes as `area` (34 u64 words each), `faces`, `vertices` (u64), the links as
//! `node` (u32), `chunk` (u64), `slot` (u32), and the splits as `slot`, `fans`, `moved` count
//! (u32) followed by the moved faces of all splits in order (`owner`, `cell`, `rank`, `fan`).

use glam::DVec3;

use crate::dmc::components::{ChunkComponents, ChunkNode, ExactSum, TrimSplit};
use crate::dmc::contour::FaceKey;
use crate::dmc::stream::{ChunkPart, SuspectSummary};
use crate::job::columns::{ColumnReader, ColumnWriter};

/// What `u32` node columns hold for "no node".
const NO_NODE: u32 = u32::MAX;

fn vectors(column: &[DVec3]) -> Vec<[f64; 3]> {
    column.iter().map(|v| v.to_array()).collect()
}

fn from_vectors(column: Vec<[f64; 3]>) -> Vec<DVec3> {
    column.into_iter().map(DVec3::from_array).collect()
}

/// Writes face keys as their three columns.
fn write_keys<'k>(out: &mut ColumnWriter, keys: impl Iterator<Item = &'k FaceKey> + Clone) {
    out.column(&keys.clone().map(|k| k.owner).collect::<Vec<_>>());
    out.column(&keys.clone().map(|k| k.cell).collect::<Vec<_>>());
    out.column(&keys.map(|k| k.rank).collect::<Vec<_>>());
}

/// Reads `count` face keys written by [`write_keys`].
fn read_keys(input: &mut ColumnReader<'_>, count: usize) -> Option<Vec<FaceKey>> {
    let owner: Vec<u64> = input.column_of(count)?;
    let cell: Vec<u64> = input.column_of(count)?;
    let rank: Vec<u8> = input.column_of(count)?;
    Some(
        owner
            .into_iter()
            .zip(cell)
            .zip(rank)
            .map(|((owner, cell), rank)| FaceKey { owner, cell, rank })
            .collect(),
    )
}

/// Bytes of a chunk file's body that hold the chunk and its [`SuspectSummary`].
pub(crate) const SUMMARY_BYTES: usize = 8 * 8;

/// The chunk and the suspect summary at the start of a chunk file's body.
pub(crate) fn read_summary(input: &mut ColumnReader<'_>) -> Option<(u64, SuspectSummary)> {
    let chunk = input.word()?;
    let suspects = input.word()?;
    let mut corners = [0.0f64; 6];
    for c in &mut corners {
        *c = f64::from_bits(input.word()?);
    }
    let map = [
        DVec3::new(corners[0], corners[1], corners[2]),
        DVec3::new(corners[3], corners[4], corners[5]),
    ];
    Some((chunk, SuspectSummary { suspects, map }))
}

/// The body of a chunk file.
pub(crate) fn encode_part(part: &ChunkPart) -> Vec<u8> {
    let mut out = ColumnWriter::new();
    out.word(part.chunk).word(part.suspects.len() as u64);
    for v in part.suspect_map {
        for c in v.to_array() {
            out.word(c.to_bits());
        }
    }
    out.column(&part.ids)
        .column(&part.first)
        .column(&part.copies)
        .column(&vectors(&part.positions))
        .column(&vectors(&part.normals))
        .column(&part.densities)
        .column(&part.colors)
        .column(&part.faces);
    write_keys(&mut out, part.face_keys.iter());
    write_keys(&mut out, part.moved.iter().map(|m| &m.0));
    out.column(&part.moved.iter().map(|m| m.1).collect::<Vec<_>>())
        .column(&part.moved.iter().map(|m| m.2).collect::<Vec<_>>())
        .column(&part.reach)
        .column(&part.suspects);
    out.finish()
}

/// The part in a chunk file's body, or `None` when it does not decode to the end.
pub(crate) fn decode_part(body: &[u8]) -> Option<ChunkPart> {
    let mut input = ColumnReader::new(body);
    let (chunk, summary) = read_summary(&mut input)?;
    let ids = input.column()?;
    let first = input.column()?;
    let copies = input.column()?;
    let positions = from_vectors(input.column()?);
    let normals = from_vectors(input.column()?);
    let densities = input.column()?;
    let colors = input.column()?;
    let faces: Vec<_> = input.column()?;
    let face_keys = read_keys(&mut input, faces.len())?;
    let moved_owner: Vec<u64> = input.column()?;
    let moved_keys = {
        let count = moved_owner.len();
        let cell: Vec<u64> = input.column_of(count)?;
        let rank: Vec<u8> = input.column_of(count)?;
        moved_owner
            .into_iter()
            .zip(cell)
            .zip(rank)
            .map(|((owner, cell), rank)| FaceKey { owner, cell, rank })
            .collect::<Vec<_>>()
    };
    let vertices: Vec<u128> = input.column_of(moved_keys.len())?;
    let copy: Vec<u32> = input.column_of(moved_keys.len())?;
    let moved = moved_keys
        .into_iter()
        .zip(vertices)
        .zip(copy)
        .map(|((key, vertex), copy)| (key, vertex, copy))
        .collect();
    let reach = input.column()?;
    let suspects = input.column_of(summary.suspects as usize)?;
    let suspect_map = summary.map;
    input.is_done().then_some(ChunkPart {
        chunk,
        ids,
        first,
        copies,
        positions,
        normals,
        densities,
        colors,
        faces,
        face_keys,
        moved,
        reach,
        suspects,
        suspect_map,
    })
}

fn node_column(nodes: &[Option<u32>]) -> Vec<u32> {
    nodes.iter().map(|n| n.unwrap_or(NO_NODE)).collect()
}

fn from_node_column(column: Vec<u32>) -> Vec<Option<u32>> {
    column
        .into_iter()
        .map(|n| (n != NO_NODE).then_some(n))
        .collect()
}

/// The body of a component file.
pub(crate) fn encode_components(c: &ChunkComponents) -> Vec<u8> {
    let mut out = ColumnWriter::new();
    let areas: Vec<u64> = c
        .nodes
        .iter()
        .flat_map(|n| n.area.words().iter().copied())
        .collect();
    out.word(c.chunk)
        .column(&node_column(&c.face_node))
        .column(&node_column(&c.vertex_node))
        .column(&areas)
        .column(&c.nodes.iter().map(|n| n.faces).collect::<Vec<_>>())
        .column(&c.nodes.iter().map(|n| n.vertices).collect::<Vec<_>>())
        .column(&c.links.iter().map(|l| l.0).collect::<Vec<_>>())
        .column(&c.links.iter().map(|l| l.1 .0).collect::<Vec<_>>())
        .column(&c.links.iter().map(|l| l.1 .1).collect::<Vec<_>>())
        .column(&c.splits.iter().map(|s| s.slot).collect::<Vec<_>>())
        .column(&c.splits.iter().map(|s| s.fans).collect::<Vec<_>>())
        .column(
            &c.splits
                .iter()
                .map(|s| s.moved.len() as u32)
                .collect::<Vec<_>>(),
        );
    let moved = || c.splits.iter().flat_map(|s| s.moved.iter());
    write_keys(&mut out, moved().map(|m| &m.0));
    out.column(&moved().map(|m| m.1).collect::<Vec<_>>());
    out.finish()
}

/// The components in a component file's body, or `None` when it does not decode to the end.
pub(crate) fn decode_components(body: &[u8]) -> Option<ChunkComponents> {
    let mut input = ColumnReader::new(body);
    let chunk = input.word()?;
    let face_node = from_node_column(input.column()?);
    let vertex_node = from_node_column(input.column()?);
    let areas: Vec<u64> = input.column()?;
    let faces: Vec<u64> = input.column()?;
    let vertices: Vec<u64> = input.column_of(faces.len())?;
    if areas.len() != faces.len() * ExactSum::WORDS {
        return None;
    }
    let nodes = areas
        .chunks_exact(ExactSum::WORDS)
        .zip(faces)
        .zip(vertices)
        .map(|((words, faces), vertices)| {
            Some(ChunkNode {
                area: ExactSum::from_words(words.to_vec())?,
                faces,
                vertices,
            })
        })
        .collect::<Option<Vec<_>>>()?;
    let link_node: Vec<u32> = input.column()?;
    let link_chunk: Vec<u64> = input.column_of(link_node.len())?;
    let link_slot: Vec<u32> = input.column_of(link_node.len())?;
    let links = link_node
        .into_iter()
        .zip(link_chunk.into_iter().zip(link_slot))
        .collect();
    let slot: Vec<u32> = input.column()?;
    let fans: Vec<u32> = input.column_of(slot.len())?;
    let counts: Vec<u32> = input.column_of(slot.len())?;
    let total = counts
        .iter()
        .try_fold(0usize, |t, &n| t.checked_add(n as usize))?;
    let keys = read_keys(&mut input, total)?;
    let fan: Vec<u32> = input.column_of(total)?;
    let mut moved = keys.into_iter().zip(fan);
    let splits = slot
        .into_iter()
        .zip(fans)
        .zip(counts)
        .map(|((slot, fans), count)| TrimSplit {
            slot,
            fans,
            moved: moved.by_ref().take(count as usize).collect(),
        })
        .collect();
    input.is_done().then_some(ChunkComponents {
        chunk,
        face_node,
        vertex_node,
        nodes,
        links,
        splits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(i: u64) -> FaceKey {
        FaceKey {
            owner: i * 11,
            cell: i * 13 + 1,
            rank: (i % 7) as u8,
        }
    }

    fn part() -> ChunkPart {
        ChunkPart {
            chunk: 42,
            ids: vec![3, u128::MAX - 1],
            first: vec![0, 1],
            copies: vec![1, 2],
            positions: vec![DVec3::new(0.25, 0.5, 0.75), DVec3::new(-1.0, 2.0, 1e-300)],
            normals: vec![DVec3::X, DVec3::NEG_Z],
            densities: vec![0.5, 7.0],
            colors: vec![[1, 2, 3], [250, 251, 252]],
            faces: vec![[3, u128::MAX - 1, 9], [9, 3, 5]],
            face_keys: vec![key(1), key(2)],
            moved: vec![(key(2), u128::MAX - 1, 1), (key(5), 3, 4), (key(6), 9, 2)],
            reach: vec![41, 43],
            suspects: vec![1],
            suspect_map: [
                DVec3::new(-3.5, 0.0, 1e9),
                DVec3::new(2.0, 4.0, f64::MIN_POSITIVE),
            ],
        }
    }

    fn components() -> ChunkComponents {
        let mut area = ExactSum::default();
        area.add(0.125);
        area.add(3.0e10);
        ChunkComponents {
            chunk: 7,
            face_node: vec![Some(0), None, Some(1)],
            vertex_node: vec![None, Some(1)],
            nodes: vec![
                ChunkNode {
                    area,
                    faces: 2,
                    vertices: 5,
                },
                ChunkNode::default(),
            ],
            links: vec![(0, (6, 3)), (1, (8, u32::MAX - 2))],
            splits: vec![
                TrimSplit {
                    slot: 4,
                    fans: 2,
                    moved: vec![(key(3), 1)],
                },
                TrimSplit {
                    slot: 9,
                    fans: 3,
                    moved: vec![(key(4), 1), (key(8), 2)],
                },
            ],
        }
    }

    #[test]
    fn parts_and_components_round_trip_and_any_cut_is_refused() {
        let part = part();
        let body = encode_part(&part);
        assert_eq!(decode_part(&body), Some(part));
        let c = components();
        let comp_body = encode_components(&c);
        assert_eq!(decode_components(&comp_body), Some(c));
        for cut in 0..body.len() {
            assert_eq!(decode_part(&body[..cut]), None, "a part cut at {cut}");
        }
        for cut in 0..comp_body.len() {
            assert_eq!(
                decode_components(&comp_body[..cut]),
                None,
                "components cut at {cut}"
            );
        }
        // Trailing bytes are refused too, and empty columns round trip.
        let mut longer = body.clone();
        longer.push(0);
        assert_eq!(decode_part(&longer), None);
        let empty = ChunkPart {
            chunk: 1,
            ..ChunkPart::default()
        };
        assert_eq!(decode_part(&encode_part(&empty)), Some(empty));
    }

    #[test]
    fn the_layout_is_fixed_little_endian() {
        let part = part();
        let body = encode_part(&part);
        // The chunk word, the suspects' count and map (six doubles), then the ids column:
        // its count and the first id's 16 bytes.
        assert_eq!(body[..8], 42u64.to_le_bytes());
        assert_eq!(body[8..16], 1u64.to_le_bytes());
        assert_eq!(body[16..24], (-3.5f64).to_le_bytes());
        assert_eq!(body[56..64], f64::MIN_POSITIVE.to_le_bytes());
        assert_eq!(body[64..72], 2u64.to_le_bytes());
        assert_eq!(body[72..88], 3u128.to_le_bytes());
        // The summary reads from the first bytes alone.
        let mut start = ColumnReader::new(&body[..SUMMARY_BYTES]);
        let (chunk, summary) = read_summary(&mut start).expect("summary");
        assert_eq!(chunk, 42);
        assert_eq!(summary.suspects, 1);
        assert_eq!(summary.map, part.suspect_map);
    }
}
