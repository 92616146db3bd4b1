//! Trimming and small-component removal chunk by chunk: the same mesh as the in-memory
//! [`trim`](super::trim::trim) of the assembled mesh, without ever holding it.
//!
//! This module owns the per-chunk component task ([`chunk_components`]), the join of the
//! chunks' components over a small graph ([`TrimPlan`]) and the streamed output of the kept
//! faces and vertices ([`Trimmed`]). It does not contour (`stream`) and does not
//! touch files (`job` saves the tasks' results next to the chunk files).
//!
//! # Method
//! 1. **Per chunk** (a task, independent of the others): the chunk's faces are resolved to
//!    output vertices `(owner chunk, slot)` through the parts of the chunk, of the owners of
//!    its faces' corners, of the chunks whose faces use its vertices (`ChunkPart::reach`,
//!    from the chunk's halo) and of the owners of those faces' corners; in a dense tree these
//!    are among its 26 neighbours, in a sparse one a large leaf's faces reach farther. A
//!    face is *dense* when its three corners' densities reach the threshold (a local rule).
//!    The chunk's dense faces are joined into components by shared output vertices
//!    (union-find); each component (a *node*) records its area (an exact sum), its faces,
//!    its vertices, and *links*: the output vertices it shares with other chunks (a corner
//!    another chunk owns, or one of its vertices a dense face of another chunk uses). A vertex
//!    of the chunk used only by other chunks' dense faces gets a node of its own, linked to
//!    itself. The pinches the density cut leaves around the chunk's vertices are decided here
//!    too (`split::vertex_fans` over the dense faces around them, in global face order): all
//!    dense faces around an output vertex share it, so they are in one component and are
//!    kept or dropped together; the cut alone decides the fans.
//! 2. **Join**: union-find over all nodes, a link key (an output vertex) joining the nodes
//!    that name it. A global component is dropped when its area is below `min_island` × the
//!    kept area (an island) or below `min_component` × the largest component's area.
//! 3. **Output**, streamed in chunk order: the kept vertices (output vertices used by a kept
//!    face, in the untrimmed order), then the copies of the pinched vertices (by vertex,
//!    then fan), then the kept faces in order, corners renumbered.
//!
//! This is the order the in-memory `trim` produces, so the bytes are the same.
//!
//! # Areas
//! A component's area is summed exactly ([`ExactSum`]) and rounded once, so it does not
//! depend on the order in which triangles, chunks or nodes are added; the in-memory `trim`
//! uses the same sum, so both make the same decisions.
//!
//! # Memory
//! A task holds its chunk's part and its neighbours' (27 parts at most) and its result. The
//! join holds the graph: per node its area (34 words), counts and a flag, plus the links (one
//! per output vertex a component shares across a chunk border) and the pinch splits. The
//! output holds, like the plain assembly, the part being streamed and the neighbours its
//! faces reach into, each with its task result, plus the graph. None of it grows with the
//! mesh for a fixed chunk size except the graph, which grows with the chunk borders'
//! length through the surface (links) and the number of chunk components.

use std::collections::hash_map::Entry;
use std::collections::HashMap;
use std::sync::Arc;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::contour::{vertex_owner_key, FaceKey, VertexId};
use super::precision::{Pick, StarHints};
use super::stream::{skips_chunk, AssemblyOut, ChunkLayout, ChunkPart, NearFace, PartSource};
use crate::core::{FaceList, PointChunk, PointSchema};
use crate::error::{Error, Result};
use crate::mesh::split::vertex_fans;

/// An exact sum of non-negative finite `f64`s, independent of the order of the terms: a
/// fixed-point integer of 34 words, `Σ words[i] · 2^(64·i − 1074)`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExactSum {
    words: Vec<u64>,
}

const SUM_WORDS: usize = 34;

impl Default for ExactSum {
    fn default() -> Self {
        ExactSum {
            words: vec![0; SUM_WORDS],
        }
    }
}

impl ExactSum {
    /// Words in a sum.
    pub(crate) const WORDS: usize = SUM_WORDS;

    /// The sum's words, lowest first (what the component files store).
    pub(crate) fn words(&self) -> &[u64] {
        &self.words
    }

    /// The sum of these words (`None` unless there are [`ExactSum::WORDS`]).
    pub(crate) fn from_words(words: Vec<u64>) -> Option<ExactSum> {
        (words.len() == SUM_WORDS).then_some(ExactSum { words })
    }

    /// Adds `x`; negative, infinite and NaN terms are ignored (areas are none of these).
    pub fn add(&mut self, x: f64) {
        if !(x.is_finite() && x > 0.0) {
            return;
        }
        let bits = x.to_bits();
        let exponent = (bits >> 52) & 0x7ff;
        let fraction = bits & ((1u64 << 52) - 1);
        // x = mantissa · 2^(position − 1074).
        let (mantissa, position) = if exponent == 0 {
            (fraction, 0)
        } else {
            (fraction | (1u64 << 52), exponent - 1)
        };
        let word = (position / 64) as usize;
        let wide = u128::from(mantissa) << (position % 64);
        self.add_at(word, wide as u64);
        self.add_at(word + 1, (wide >> 64) as u64);
    }

    fn add_at(&mut self, mut word: usize, value: u64) {
        let mut carry = value;
        while carry != 0 && word < SUM_WORDS {
            let (sum, overflow) = self.words[word].overflowing_add(carry);
            self.words[word] = sum;
            carry = u64::from(overflow);
            word += 1;
        }
    }

    /// Adds another sum.
    pub fn merge(&mut self, other: &ExactSum) {
        for (i, &w) in other.words.iter().enumerate() {
            self.add_at(i, w);
        }
    }

    /// The sum rounded to the nearest `f64` (ties to even).
    pub fn value(&self) -> f64 {
        let Some(top) = self.words.iter().rposition(|&w| w != 0) else {
            return 0.0;
        };
        // The 64 bits ending at the highest set bit, the lowest made sticky for the bits
        // below, round correctly in one conversion.
        let high = self.words[top];
        let shift = high.leading_zeros();
        let below = if top > 0 { self.words[top - 1] } else { 0 };
        let window = if shift == 0 {
            high
        } else {
            (high << shift) | (below >> (64 - shift))
        };
        let lost_in_below = shift != 0 && (below << shift) != 0 || shift == 0 && below != 0;
        let sticky = lost_in_below || self.words[..top.saturating_sub(1)].iter().any(|&w| w != 0);
        let window = if sticky && top > 0 {
            window | 1
        } else {
            window
        };
        // window · 2^(64·top − shift − 1074) when top > 0; words[0] · 2^−1074 otherwise.
        let exponent = if top > 0 {
            64 * top as i32 - shift as i32 - 1074
        } else {
            -1074
        };
        let mantissa = if top > 0 { window } else { high };
        let half = exponent / 2;
        mantissa as f64 * 2f64.powi(half) * 2f64.powi(exponent - half)
    }
}

/// Area of a triangle.
pub fn triangle_area([a, b, c]: [DVec3; 3]) -> f64 {
    0.5 * (b - a).cross(c - a).length()
}

/// An output vertex of the untrimmed mesh: its owner chunk and its index among that chunk's
/// output vertices (split copies included).
pub type Slot = (u64, u32);

/// One component of a chunk's dense faces (or a vertex of the chunk only other chunks' dense
/// faces use).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChunkNode {
    /// Exact area (positions mapped to the output's coordinates).
    pub area: ExactSum,
    /// Faces of this chunk in it.
    pub faces: u64,
    /// Output vertices of this chunk in it.
    pub vertices: u64,
}

/// A pinched vertex the density cut leaves: its further fans.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrimSplit {
    /// The vertex's slot in its chunk.
    pub slot: u32,
    /// Number of fans (at least 2); fan 0 keeps the vertex.
    pub fans: u32,
    /// `(face, fan)` for every dense face around the vertex in fans `1..fans`, by face key.
    pub moved: Vec<(FaceKey, u32)>,
}

/// What the component task of one chunk found (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ChunkComponents {
    /// The chunk's index.
    pub chunk: u64,
    /// For each of the chunk's faces (part order), its node, or `None` when it is not dense.
    pub face_node: Vec<Option<u32>>,
    /// For each of the chunk's output vertices, its node, or `None` when no dense face uses it.
    pub vertex_node: Vec<Option<u32>>,
    /// The nodes.
    pub nodes: Vec<ChunkNode>,
    /// `(node, vertex)`: output vertices the nodes share with other chunks, increasing.
    pub links: Vec<(u32, Slot)>,
    /// The pinches the density cut leaves at the chunk's vertices, by slot.
    pub splits: Vec<TrimSplit>,
}

impl ChunkComponents {
    /// True when the node indices and slots are in range.
    pub fn is_well_formed(&self) -> bool {
        let n = self.nodes.len() as u32;
        let node_ok = |x: &Option<u32>| x.map_or(true, |v| v < n);
        self.face_node.iter().all(node_ok)
            && self.vertex_node.iter().all(node_ok)
            && self.links.iter().all(|l| l.0 < n)
            && self
                .splits
                .iter()
                .all(|s| (s.slot as usize) < self.vertex_node.len())
    }
}

/// The chunks owning the corners of `faces` other than `k`, increasing.
fn corner_owners<'f>(
    layout: ChunkLayout,
    faces: impl Iterator<Item = &'f [VertexId; 3]>,
    k: u64,
) -> Vec<u64> {
    let mut owners: Vec<u64> = faces
        .flatten()
        .map(|&id| layout.chunk_of(vertex_owner_key(id)))
        .filter(|&c| c != k)
        .collect();
    owners.sort_unstable();
    owners.dedup();
    owners
}

/// True when face `t` uses a vertex of chunk `k`.
fn uses_vertex_of(layout: ChunkLayout, t: &[VertexId; 3], k: u64) -> bool {
    t.iter()
        .any(|&id| layout.chunk_of(vertex_owner_key(id)) == k)
}

/// The parts of a chunk and of the chunks its faces and the faces around its vertices reach.
struct Neighbourhood {
    layout: ChunkLayout,
    parts: HashMap<u64, Arc<ChunkPart>>,
}

impl Neighbourhood {
    /// Chunk `k`'s part, the parts its faces' corners lie in, the parts of the chunks whose
    /// faces use its vertices (`ChunkPart::reach`) and the parts those faces' corners lie in.
    /// In a sparse tree a large leaf makes faces far from its own chunk, so these are found
    /// from the faces, not from the chunk's neighbours in the grid.
    fn load(parts: &dyn PartSource, layout: ChunkLayout, own: Arc<ChunkPart>) -> Result<Self> {
        let k = own.chunk;
        let mut near = Neighbourhood {
            layout,
            parts: HashMap::new(),
        };
        let mut wanted = corner_owners(layout, own.faces.iter(), k);
        wanted.extend(own.reach.iter().copied());
        near.parts.insert(k, Arc::clone(&own));
        near.insert_all(parts, wanted)?;
        let around: Vec<u64> = own
            .reach
            .iter()
            .flat_map(|n| {
                let faces = near.parts[n].faces.iter();
                corner_owners(layout, faces.filter(|t| uses_vertex_of(layout, t, k)), k)
            })
            .collect();
        near.insert_all(parts, around)?;
        Ok(near)
    }

    fn insert_all(&mut self, parts: &dyn PartSource, mut chunks: Vec<u64>) -> Result<()> {
        chunks.sort_unstable();
        chunks.dedup();
        for n in chunks {
            if let Entry::Vacant(slot) = self.parts.entry(n) {
                slot.insert(parts.load(n)?);
            }
        }
        Ok(())
    }

    /// The output vertex face `key` of chunk `chunk` uses for `id`, with its part and rank.
    fn resolve(
        &self,
        chunk: u64,
        id: VertexId,
        key: &FaceKey,
    ) -> Result<(Slot, &ChunkPart, usize)> {
        let owner = self.layout.chunk_of(vertex_owner_key(id));
        let missing = || {
            Error::InvalidArgument(format!(
                "chunk {chunk}: a face uses vertex {id:#x}, which chunk {owner} does not list"
            ))
        };
        let part = self.parts.get(&owner).ok_or_else(missing)?;
        let rank = part.ids.binary_search(&id).map_err(|_| missing())?;
        Ok(((owner, part.local_index_at(rank, id, key)), part, rank))
    }
}

/// Marks a vertex not numbered yet in [`chunk_components`].
const NO_INDEX: u32 = u32::MAX;

fn root(parent: &mut [u32], mut v: u32) -> u32 {
    while parent[v as usize] != v {
        parent[v as usize] = parent[parent[v as usize] as usize];
        v = parent[v as usize];
    }
    v
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (a, b) = (root(parent, a), root(parent, b));
    let (lo, hi) = (a.min(b), a.max(b));
    parent[hi as usize] = lo;
}

/// A resolved face: its key, its output vertices, and whether it is dense.
struct Resolved {
    key: FaceKey,
    corners: [u32; 3],
    dense: bool,
}

/// The component task of chunk `k`: its dense faces' components, their areas (positions
/// mapped by `map`), links and the pinches the cut leaves (see the module docs). With
/// `threshold` `None` every face is dense (small-component removal only).
///
/// # Errors
/// The errors of `parts`, and `Error::InvalidArgument` when a threshold is given but the
/// parts carry no densities, or a face uses a vertex no part lists.
pub fn chunk_components(
    parts: &dyn PartSource,
    layout: ChunkLayout,
    k: u64,
    threshold: Option<f64>,
    map: &dyn Fn(DVec3) -> DVec3,
) -> Result<ChunkComponents> {
    let own = parts.load(k)?;
    if own.faces.is_empty() && own.ids.is_empty() {
        return Ok(ChunkComponents {
            chunk: k,
            ..ChunkComponents::default()
        });
    }
    let near = Neighbourhood::load(parts, layout, Arc::clone(&own))?;
    if threshold.is_some() && own.densities.len() != own.ids.len() {
        return Err(Error::InvalidArgument(format!(
            "chunk {k}: trimming needs densities, which the chunk files do not carry"
        )));
    }
    // Output vertices met, numbered locally in the order met, with their mapped positions;
    // the chunk's own vertices (most of them) are found by slot, the others by hashing.
    let mut own_index: Vec<u32> = vec![NO_INDEX; own.vertex_count() as usize];
    let mut index: HashMap<Slot, u32> = HashMap::new();
    let mut slots: Vec<Slot> = Vec::new();
    let mut positions: Vec<DVec3> = Vec::new();
    let mut resolve_face = |chunk: u64, key: &FaceKey, t: &[VertexId; 3]| -> Result<Resolved> {
        let mut corners = [0u32; 3];
        let mut dense = true;
        for (c, &id) in corners.iter_mut().zip(t) {
            let (slot, part, rank) = near.resolve(chunk, id, key)?;
            if let Some(limit) = threshold {
                dense &= part.densities.get(rank).is_some_and(|&d| d >= limit);
            }
            let entry = match own_index.get_mut(slot.1 as usize) {
                Some(e) if slot.0 == k => e,
                _ => index.entry(slot).or_insert(NO_INDEX),
            };
            if *entry == NO_INDEX {
                slots.push(slot);
                positions.push(map(part.positions[rank]));
                *entry = (slots.len() - 1) as u32;
            }
            *c = *entry;
        }
        Ok(Resolved {
            key: *key,
            corners,
            dense,
        })
    };
    let mut faces = Vec::with_capacity(own.faces.len());
    for (t, key) in own.faces.iter().zip(&own.face_keys) {
        faces.push(resolve_face(k, key, t)?);
    }
    // Dense faces of other chunks around this chunk's vertices.
    let mut ring = Vec::new();
    for n in &own.reach {
        let part = &near.parts[n];
        for (t, key) in part.faces.iter().zip(&part.face_keys) {
            if uses_vertex_of(layout, t, k) {
                let r = resolve_face(*n, key, t)?;
                if r.dense {
                    ring.push(r);
                }
            }
        }
    }
    let own_vertices = own.vertex_count() as usize;
    let mut shared = vec![false; own_vertices];
    for r in &ring {
        for &c in &r.corners {
            if slots[c as usize].0 == k {
                shared[slots[c as usize].1 as usize] = true;
            }
        }
    }
    // Components of the dense faces.
    let mut parent: Vec<u32> = (0..slots.len() as u32).collect();
    for f in faces.iter().filter(|f| f.dense) {
        union(&mut parent, f.corners[0], f.corners[1]);
        union(&mut parent, f.corners[0], f.corners[2]);
    }
    let mut node_of_root: HashMap<u32, u32> = HashMap::new();
    let mut result = ChunkComponents {
        chunk: k,
        face_node: Vec::with_capacity(faces.len()),
        vertex_node: vec![None; own_vertices],
        ..ChunkComponents::default()
    };
    for f in &faces {
        if !f.dense {
            result.face_node.push(None);
            continue;
        }
        let r = root(&mut parent, f.corners[0]);
        let next = result.nodes.len() as u32;
        let node = *node_of_root.entry(r).or_insert(next);
        if node == next {
            result.nodes.push(ChunkNode::default());
        }
        let entry = &mut result.nodes[node as usize];
        entry
            .area
            .add(triangle_area(f.corners.map(|c| positions[c as usize])));
        entry.faces += 1;
        result.face_node.push(Some(node));
        for &c in &f.corners {
            let slot = slots[c as usize];
            if slot.0 == k {
                result.vertex_node[slot.1 as usize] = Some(node);
            }
            if slot.0 != k || shared[slot.1 as usize] {
                result.links.push((node, slot));
            }
        }
    }
    for (s, &is_shared) in shared.iter().enumerate() {
        if is_shared && result.vertex_node[s].is_none() {
            let node = result.nodes.len() as u32;
            result.nodes.push(ChunkNode::default());
            result.vertex_node[s] = Some(node);
            result.links.push((node, (k, s as u32)));
        }
    }
    for node in result.vertex_node.iter().flatten() {
        result.nodes[*node as usize].vertices += 1;
    }
    result.links.sort_unstable();
    result.links.dedup();
    if threshold.is_some() {
        result.splits = cut_pinches(k, &faces, ring, &slots);
    }
    Ok(result)
}

/// The fans of the chunk's vertices among the dense faces around them, in global face order.
fn cut_pinches(k: u64, faces: &[Resolved], ring: Vec<Resolved>, slots: &[Slot]) -> Vec<TrimSplit> {
    let mine = |c: u32| slots[c as usize].0 == k;
    let mut around: Vec<&Resolved> = faces
        .iter()
        .filter(|f| f.dense && f.corners.iter().any(|&c| mine(c)))
        .chain(ring.iter())
        .collect();
    around.sort_unstable_by_key(|f| f.key);
    let triangles: Vec<[u32; 3]> = around.iter().map(|f| f.corners).collect();
    let mut splits: Vec<TrimSplit> = vertex_fans(&triangles, mine)
        .into_iter()
        .map(|fans| TrimSplit {
            slot: slots[fans.vertex as usize].1,
            fans: fans.fans,
            moved: fans
                .moved
                .iter()
                .map(|&(f, fan)| (around[f as usize].key, fan))
                .collect(),
        })
        .collect();
    for s in &mut splits {
        s.moved.sort_unstable();
    }
    splits.sort_unstable_by_key(|s| s.slot);
    splits
}

/// Where the join and the output find the component tasks' results.
pub trait ComponentSource {
    /// The result of chunk `k`'s task.
    ///
    /// # Errors
    /// When it cannot be read or is malformed.
    fn load_components(&self, k: u64) -> Result<Arc<ChunkComponents>>;
}

/// What the chunked trim removed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CleanReport {
    /// Triangles dropped for low density.
    pub low_density_faces: u64,
    /// Components dropped as islands (below `min_island` × the kept area).
    pub islands: u64,
    /// Triangles in those islands.
    pub island_faces: u64,
    /// Further components dropped as small (below `min_component` × the largest one's area).
    pub small_components: u64,
    /// Triangles in those.
    pub small_component_faces: u64,
    /// Components kept.
    pub kept_components: u64,
    /// Vertices added by splitting the pinches the cut left.
    pub split_vertices: u64,
    /// Nodes of the join's graph (chunk components).
    pub graph_nodes: u64,
    /// Links of the join's graph (output vertices chunk components share across borders).
    pub graph_links: u64,
}

/// The join of all chunks' components: which nodes are kept, and where each chunk's kept
/// vertices and pinch copies go in the output.
#[derive(Clone, Debug, Default)]
pub struct TrimPlan {
    /// The chunks joined (the occupied ones), increasing; the per-chunk columns below follow
    /// their order.
    chunks: Vec<u64>,
    /// Per chunk, per node: kept.
    kept: Vec<Vec<bool>>,
    /// Per chunk: index of its first kept vertex in the output.
    vertex_base: Vec<u64>,
    /// Per chunk: index of its first pinch copy in the output.
    copy_base: Vec<u64>,
    /// Per chunk: its kept pinch splits.
    splits: Vec<Vec<TrimSplit>>,
    /// Output vertices.
    pub vertices: u64,
    /// What was removed.
    pub report: CleanReport,
}

impl TrimPlan {
    /// Joins the results of `chunks` (the occupied chunks, increasing): components below
    /// `min_island` × the kept area or `min_component` × the largest component's area are
    /// dropped.
    ///
    /// # Errors
    /// The errors of `source`; `Error::InvalidArgument` when the output would have more
    /// vertices than a `u32` index holds.
    pub fn join(
        source: &dyn ComponentSource,
        chunks: &[u64],
        min_island: f64,
        min_component: f64,
    ) -> Result<TrimPlan> {
        // The graph: nodes with their chunk's offset, links keyed by output vertex.
        let mut offsets = Vec::with_capacity(chunks.len() + 1);
        let mut areas: Vec<ExactSum> = Vec::new();
        let mut node_faces: Vec<u64> = Vec::new();
        let mut node_vertices: Vec<u64> = Vec::new();
        let mut parent: Vec<u32> = Vec::new();
        let mut first_at: HashMap<Slot, u32> = HashMap::new();
        let mut splits = Vec::with_capacity(chunks.len());
        let mut split_nodes = Vec::with_capacity(chunks.len());
        let mut plan = TrimPlan {
            chunks: chunks.to_vec(),
            ..TrimPlan::default()
        };
        for &k in chunks {
            let c = source.load_components(k)?;
            let base = areas.len() as u32;
            offsets.push(base);
            plan.report.low_density_faces +=
                c.face_node.iter().filter(|n| n.is_none()).count() as u64;
            for node in &c.nodes {
                areas.push(node.area.clone());
                node_faces.push(node.faces);
                node_vertices.push(node.vertices);
                parent.push(parent.len() as u32);
            }
            plan.report.graph_links += c.links.len() as u64;
            for &(node, slot) in &c.links {
                let global = base + node;
                match first_at.get(&slot) {
                    Some(&other) => union(&mut parent, other, global),
                    None => {
                        first_at.insert(slot, global);
                    }
                }
            }
            split_nodes.push(
                c.splits
                    .iter()
                    .map(|s| c.vertex_node[s.slot as usize].map(|n| base + n))
                    .collect::<Vec<_>>(),
            );
            splits.push(c.splits.clone());
        }
        offsets.push(areas.len() as u32);
        plan.report.graph_nodes = areas.len() as u64;
        drop(first_at);
        // Global components: exact areas, faces.
        let count = areas.len();
        let mut total = ExactSum::default();
        let mut root_area: HashMap<u32, ExactSum> = HashMap::new();
        let mut root_faces: HashMap<u32, u64> = HashMap::new();
        let mut roots = vec![0u32; count];
        for g in 0..count {
            let r = root(&mut parent, g as u32);
            roots[g] = r;
            total.merge(&areas[g]);
            root_area.entry(r).or_default().merge(&areas[g]);
            *root_faces.entry(r).or_default() += node_faces[g];
        }
        let total = total.value();
        let root_value: HashMap<u32, f64> =
            root_area.iter().map(|(&r, a)| (r, a.value())).collect();
        let largest = root_value.values().copied().fold(0.0, f64::max);
        let mut dropped: HashMap<u32, bool> = HashMap::new();
        let mut ordered: Vec<u32> = root_value.keys().copied().collect();
        ordered.sort_unstable();
        for r in ordered {
            let area = root_value[&r];
            let faces = root_faces[&r];
            let drop = if area < min_island * total {
                plan.report.islands += 1;
                plan.report.island_faces += faces;
                true
            } else if area < min_component * largest {
                plan.report.small_components += 1;
                plan.report.small_component_faces += faces;
                true
            } else {
                plan.report.kept_components += 1;
                false
            };
            dropped.insert(r, drop);
        }
        // Per chunk: kept nodes, kept vertices, kept splits.
        let mut next_vertex = 0u64;
        for k in 0..chunks.len() {
            let nodes = offsets[k]..offsets[k + 1];
            let kept: Vec<bool> = nodes
                .clone()
                .map(|g| !dropped[&roots[g as usize]])
                .collect();
            plan.vertex_base.push(next_vertex);
            next_vertex += nodes
                .zip(&kept)
                .filter(|(_, &keep)| keep)
                .map(|(g, _)| node_vertices[g as usize])
                .sum::<u64>();
            plan.kept.push(kept);
        }
        let mut next_copy = next_vertex;
        for (chunk_splits, nodes) in splits.into_iter().zip(split_nodes) {
            plan.copy_base.push(next_copy);
            let kept: Vec<TrimSplit> = chunk_splits
                .into_iter()
                .zip(nodes)
                .filter(|(_, node)| node.is_some_and(|g| !dropped[&roots[g as usize]]))
                .map(|(s, _)| s)
                .collect();
            let copies: u64 = kept.iter().map(|s| u64::from(s.fans) - 1).sum();
            next_copy += copies;
            plan.report.split_vertices += copies;
            plan.splits.push(kept);
        }
        plan.vertices = next_copy;
        if plan.vertices > u64::from(u32::MAX) {
            return Err(Error::InvalidArgument(format!(
                "the mesh would have {} vertices, more than a u32 index holds",
                plan.vertices
            )));
        }
        Ok(plan)
    }

    /// The position of chunk `k` among the joined chunks.
    fn position(&self, k: u64) -> Result<usize> {
        self.chunks
            .binary_search(&k)
            .map_err(|_| Error::InvalidArgument(format!("chunk {k} was not joined")))
    }

    fn node_kept(&self, position: usize, node: Option<u32>) -> bool {
        node.is_some_and(|n| self.kept[position][n as usize])
    }
}

/// The output index of every output vertex of a chunk (`u32::MAX` when dropped).
fn kept_indices(plan: &TrimPlan, c: &ChunkComponents) -> Result<Vec<u32>> {
    let position = plan.position(c.chunk)?;
    let mut next = plan.vertex_base[position];
    Ok(c.vertex_node
        .iter()
        .map(|&n| {
            if plan.node_kept(position, n) {
                next += 1;
                (next - 1) as u32
            } else {
                u32::MAX
            }
        })
        .collect())
}

/// Pushes output vertex `slot` of `part` (mapped by `map`) to `out`.
fn push_vertex(
    out: &mut PointChunk,
    part: &ChunkPart,
    slot: u32,
    map: &dyn Fn(DVec3) -> DVec3,
    density: bool,
) {
    // The rank whose copies hold the slot: `first` increases.
    let rank = part.first.partition_point(|&f| f <= slot) - 1;
    out.positions.push(map(part.positions[rank]));
    if let Some(&n) = part.normals.get(rank) {
        out.normals.push(n);
    }
    if density {
        if let (Some(column), Some(&d)) = (out.extras.first_mut(), part.densities.get(rank)) {
            column.push(d);
        }
    }
    if let Some(&c) = part.colors.get(rank) {
        out.colors.push(c);
    }
}

/// The streamed output of the kept part of the mesh ([`Trimmed::assemble_range`]): what it
/// reads, the parts, the components, their join, the chunking and the output's schema (whose
/// position type is the precision's; its density column only when the schema has one).
pub(crate) struct Trimmed<'a> {
    pub parts: &'a (dyn PartSource + Sync),
    pub source: &'a (dyn ComponentSource + Sync),
    pub plan: &'a TrimPlan,
    pub layout: ChunkLayout,
    pub schema: &'a PointSchema,
}

impl Trimmed<'_> {
    /// The kept part of the chunks at positions `range` of the plan's chunks, into `out` in
    /// the order of the module docs: their faces (with those `pick` picks for the float
    /// guard), their kept vertices, their pinch copies (indices into the whole kept mesh;
    /// unless `out` takes only faces). One process makes the guard's passes, then streams
    /// them, `stream::Streamed`.
    ///
    /// # Errors
    /// The errors of the sources and of `out`.
    pub(crate) fn assemble_range(
        &self,
        map: &(dyn Fn(DVec3) -> DVec3 + Sync),
        range: std::ops::Range<usize>,
        pick: Pick<'_>,
        out: &mut dyn AssemblyOut,
    ) -> Result<()> {
        let Trimmed {
            parts,
            source,
            plan,
            layout,
            schema,
        } = *self;
        let chunks = &plan.chunks;
        let density = !schema.extras.is_empty();
        // Pinch copies by output vertex: index of its first copy and its moved faces.
        let mut copies: HashMap<Slot, Copies<'_>> = HashMap::new();
        for (i, &k) in chunks.iter().enumerate() {
            let mut next = plan.copy_base[i];
            for s in &plan.splits[i] {
                copies.insert((k, s.slot), (next, &s.moved));
                next += u64::from(s.fans) - 1;
            }
        }
        let first = range.start;
        let every_face = out.wants_faces();
        let faces_of = |i| {
            let position = first + i;
            if !skips_chunk(parts, pick, every_face, chunks[position], map)? {
                let look = Look {
                    pick,
                    every_face,
                    map,
                };
                kept_faces(parts, source, plan, layout, &copies, look, position)
            } else {
                Ok(KeptFaces::default())
            }
        };
        in_windows(range.len(), faces_of, |(faces, near, hints)| {
            if !hints.is_empty() {
                out.star_hints(&hints);
            }
            out.faces(&faces, &near)
        })?;
        if !out.wants_vertices() {
            return Ok(());
        }
        in_windows(
            range.len(),
            |i| kept_vertices(parts, source, plan, schema, map, first + i),
            |chunk| out.vertices(chunk),
        )?;
        for i in range {
            if plan.splits[i].is_empty() {
                continue;
            }
            let part = parts.load(chunks[i])?;
            let mut chunk = PointChunk::for_schema(schema);
            for s in &plan.splits[i] {
                for _ in 1..s.fans {
                    push_vertex(&mut chunk, &part, s.slot, map, density);
                }
            }
            out.copies(chunk)?;
        }
        Ok(())
    }
}

/// Pinch copies of an output vertex: the index of its first copy and its moved faces.
type Copies<'p> = (u64, &'p [(FaceKey, u32)]);

/// The chunks at positions `0..n` made by `make` in parallel, a window of them at a time,
/// handed to `write` in chunk order (the output does not depend on the thread count).
fn in_windows<T: Send>(
    n: usize,
    make: impl Fn(usize) -> Result<T> + Sync,
    mut write: impl FnMut(T) -> Result<()>,
) -> Result<()> {
    use rayon::prelude::*;
    let window = 4 * rayon::current_num_threads().max(1);
    let mut first = 0;
    while first < n {
        let last = (first + window).min(n);
        let made: Vec<Result<T>> = (first..last).into_par_iter().map(&make).collect();
        for item in made {
            write(item?)?;
        }
        first = last;
    }
    Ok(())
}

/// The kept vertices of the chunk at `position` among the plan's chunks, in slot order.
fn kept_vertices(
    parts: &dyn PartSource,
    source: &dyn ComponentSource,
    plan: &TrimPlan,
    schema: &PointSchema,
    map: &dyn Fn(DVec3) -> DVec3,
    position: usize,
) -> Result<PointChunk> {
    let k = plan.chunks[position];
    let part = parts.load(k)?;
    let c = source.load_components(k)?;
    if c.chunk != k
        || c.face_node.len() != part.faces.len()
        || c.vertex_node.len() as u64 != part.vertex_count()
    {
        return Err(Error::InvalidArgument(format!(
            "chunk {k}: the components do not fit the chunk's part"
        )));
    }
    let density = !schema.extras.is_empty();
    let mut chunk = PointChunk::for_schema(schema);
    for (slot, &node) in c.vertex_node.iter().enumerate() {
        if plan.node_kept(position, node) {
            push_vertex(&mut chunk, &part, slot as u32, map, density);
        }
    }
    Ok(chunk)
}

/// The faces of a chunk with their output vertex indices (none when the pass takes only
/// the picked), those of them a pick picked (`dmc::precision::Pick`) with their corners'
/// output positions, and for a damage pass where the faces around the picked faces' corners
/// lie (`precision::StarHints`).
type KeptFaces = (FaceList, Vec<NearFace>, StarHints);

/// What a pass over a chunk's faces looks for: its pick, whether it numbers every face or
/// only the picked (a float guard's pass; a damage pass then looks at the part's suspects
/// alone, `ChunkPart::faces_to_check`), and the map of the output positions.
#[derive(Clone, Copy)]
struct Look<'a> {
    pick: Pick<'a>,
    every_face: bool,
    map: &'a (dyn Fn(DVec3) -> DVec3 + Sync),
}

/// The kept faces of the chunk at `position` among the plan's chunks, with their output
/// vertex indices, and the faces the look's pick picks with their corners' positions mapped
/// by its map (see [`KeptFaces`]).
fn kept_faces(
    parts: &dyn PartSource,
    source: &dyn ComponentSource,
    plan: &TrimPlan,
    layout: ChunkLayout,
    copies: &HashMap<Slot, Copies<'_>>,
    look: Look<'_>,
    position: usize,
) -> Result<KeptFaces> {
    let Look {
        pick,
        every_face,
        map,
    } = look;
    let damage = matches!(pick, Pick::Damaged);
    type Held = (Arc<ChunkPart>, Vec<u32>);
    let k = plan.chunks[position];
    let part = parts.load(k)?;
    let c = source.load_components(k)?;
    if c.face_node.len() != part.faces.len() {
        return Err(Error::InvalidArgument(format!(
            "chunk {k}: the components do not fit the chunk's part"
        )));
    }
    let indices = kept_indices(plan, &c)?;
    let mut neighbours: HashMap<u64, Held> = HashMap::new();
    let mut faces = FaceList::new();
    let mut near = Vec::new();
    let mut hints = StarHints::default();
    for f in part.faces_to_check(pick, every_face, map).iter() {
        let (triangle, key, node) = (&part.faces[f], &part.face_keys[f], c.face_node[f]);
        if !plan.node_kept(position, node) || (!every_face && !pick.may_pick(triangle)) {
            continue;
        }
        let mut corners = [0u32; 3];
        let mut found = [(k, 0usize); 3];
        for ((slot, found), &id) in corners.iter_mut().zip(&mut found).zip(triangle) {
            let owner = layout.chunk_of(vertex_owner_key(id));
            let (holder, held_indices): (&ChunkPart, &[u32]) = if owner == k {
                (&part, &indices)
            } else {
                let (p, i) = match neighbours.entry(owner) {
                    Entry::Occupied(held) => held.into_mut(),
                    Entry::Vacant(slot) => {
                        let p = parts.load(owner)?;
                        let i = kept_indices(plan, &*source.load_components(owner)?)?;
                        slot.insert((p, i))
                    }
                };
                (&**p, &i[..])
            };
            let rank = holder.ids.binary_search(&id).map_err(|_| {
                Error::InvalidArgument(format!(
                    "chunk {k}: a face uses vertex {id:#x}, which chunk {owner} does not list"
                ))
            })?;
            let local = holder.local_index_at(rank, id, key);
            let copy = if copies.is_empty() {
                None
            } else {
                copies.get(&(owner, local)).and_then(|(first, moved)| {
                    moved
                        .binary_search_by(|m| m.0.cmp(key))
                        .ok()
                        .map(|i| first + u64::from(moved[i].1) - 1)
                })
            };
            let index = match copy {
                Some(c) => c as u32,
                None => held_indices[local as usize],
            };
            if index == u32::MAX {
                return Err(Error::InvalidArgument(format!(
                    "chunk {k}: a kept face uses vertex {id:#x}, which its chunk dropped"
                )));
            }
            *slot = index;
            *found = (owner, rank);
        }
        // Positions only for the faces the pick looks at (every face for damage, the faces
        // touching a wanted vertex for stars): the look-up is most of a pass's time.
        if pick.looks_at(&corners) {
            let mut positions = [DVec3::ZERO; 3];
            for (position, &(owner, rank)) in positions.iter_mut().zip(&found) {
                // Every owner but this chunk was loaded into `neighbours` above.
                let holder: &ChunkPart = if owner == k {
                    &part
                } else {
                    neighbours.get(&owner).map_or(&part, |(p, _)| &**p)
                };
                *position = map(holder.positions[rank]);
            }
            if pick.picks(&corners, &positions) {
                near.push((corners, positions));
                if damage {
                    // The faces around a corner are its owner's and those of the chunks
                    // the owner's part reaches into.
                    for &(owner, _) in &found {
                        let holder: &ChunkPart = if owner == k {
                            &part
                        } else {
                            neighbours.get(&owner).map_or(&part, |(p, _)| &**p)
                        };
                        hints.chunks.push(owner);
                        hints.chunks.extend_from_slice(&holder.reach);
                    }
                    hints.ids.extend_from_slice(triangle);
                }
            }
        }
        if every_face {
            faces.push(&corners);
        }
    }
    Ok((faces, near, hints))
}
