//! The precision of the coordinates an extraction writes, and what keeps a float mesh as
//! sound as the double one it rounds.
//!
//! [`Precision::Single`] (the default) writes `f32` coordinates, as PoissonRecon does and
//! as viewers expect: half the bytes of [`Precision::Double`], which keeps the solver's
//! `f64`.
//!
//! # Rounding can fold the triangles of a vertex cluster
//! Vertices lie on dual edges, and where the surface passes within a float step of a leaf
//! centre the crossings on the dual edges around it are closer than a float step: a cluster
//! of vertices with triangles far smaller than the floats can tell apart (measured: on the
//! noisy 1M torus at depth 10, 27 faces with a longest edge under 1e-7 at coordinates near 1,
//! where a float step is 6e-8; on the 5M-point terrain at depth 11, 7 pairs of vertices that
//! round to one float). Rounded, two corners of such a triangle can become one point (a
//! degenerate face), or its corners can swap sides and the triangle turn over, so that it
//! and its neighbours cross (24 self-intersecting pairs on that torus, 0 in its double
//! output). The indices do not change, so the mesh stays watertight by index either way.
//!
//! # The guard: collapse what floats cannot hold
//! For floats the assembly walks the faces three times (twice when nothing is damaged), and
//! each walk hands the guard the faces a [`Pick`] picks, with their corners' output
//! positions (`stream::guard_positions`). The first keeps the *damaged* faces
//! ([`Pick::Damaged`], [`FloatGuard::record`]): two corners within two float steps of each
//! other on every axis after rounding (*near*), or a rounded triangle whose normal does not
//! point the way the exact one does. Then, when there are any, the second keeps every face
//! around their corners ([`Pick::Touching`], [`FloatGuard::star_face`]), so that the guard
//! holds those vertices' whole stars; the third writes. The first two are short: contouring
//! marks in each chunk's part the faces that may be damaged ([`is_suspect`], a slightly
//! wider test on the same positions, `stream::ChunkPart::suspects`), so the damage pass
//! opens only the chunks with suspects (a chunk file's first bytes say how many) and looks
//! at those faces alone; it notes where their corners' stars lie ([`StarHints`]), and the
//! star pass opens only those chunks and numbers only the faces holding a corner's id. On
//! the 1M-point torus at depth 10 they take about 0.1 and 0.2 s, where each was a whole
//! walk over the 2,307 chunks before. Assembly tasks save the damaged faces
//! of their chunks in their pieces (`dmc::pieces`); the finish takes them, then the faces
//! around their corners from the pieces' faces, in the same order, with the positions of the
//! pieces' unrounded vertices: the same faces as one process's passes, so the same bytes.
//! [`FloatGuard::resolve`]
//! collapses, on that local mesh, the shortest edge of each damaged face whose ends are
//! within four float steps of each other (`collapse.rs`): the lower-numbered vertex takes the
//! other in and sits at the mean of the exact positions it stands for; the two faces along
//! the edge go. A collapse is made only when it keeps the surface a manifold (the link
//! condition: the vertices next to both ends are the two opposite corners; the merged
//! vertex's faces one disk around it) and turns no face over (each face around it keeps the
//! side its exact normal points to); so a closed mesh stays closed, with its genus. The
//! written faces are renumbered past the removed vertices; each collapse removes one vertex
//! and two faces.
//!
//! What no collapse could mend is placed apart as before: near pairs of the remaining faces
//! join vertices into clusters, and the vertices are placed in increasing output index; a
//! vertex keeps its rounded position unless a vertex of its cluster placed before it took
//! it, and then takes the nearest free float position at most one step away on each axis, so
//! every triangle keeps three distinct corners. When a vertex has no free position (27
//! vertices of a cluster within a step) the extraction fails with
//! [`ExtractError::FloatsCollide`], which asks for doubles. Faces are recorded in output order
//! and everything is decided in index order, so the result does not depend on the thread
//! count.
//!
//! Not guarded: two vertices that round together without sharing a damaged triangle (two
//! sheets of the surface within a float step of each other). They stay distinct vertices
//! with their own triangles, but a reader that welds equal positions would join them.

mod collapse;

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::contour::VertexId;
use crate::core::{FaceList, PointChunk, ScalarType};
use crate::error::ExtractError;

/// The coordinate type of an extracted mesh's output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Precision {
    /// `f32` coordinates (rounded, with the guard of the module docs).
    #[default]
    Single,
    /// `f64` coordinates, as the extraction computes them.
    Double,
}

impl Precision {
    /// The scalar type of the output's `x y z`.
    pub fn scalar(self) -> ScalarType {
        match self {
            Precision::Single => ScalarType::F32,
            Precision::Double => ScalarType::F64,
        }
    }
}

/// Float steps on each axis within which two corners are near (see the module docs).
const NEAR_STEPS: u64 = 2;

/// A face the guard looks at: its output indices and its corners' output positions.
pub(crate) type Face = ([u32; 3], [DVec3; 3]);

/// A float's rank among the floats, monotone in its value (`-0.0` and `0.0` the same).
fn rank(value: f32) -> i64 {
    let value = if value == 0.0 { 0.0 } else { value };
    let bits = value.to_bits();
    if bits & 0x8000_0000 != 0 {
        -i64::from(bits & 0x7fff_ffff)
    } else {
        i64::from(bits)
    }
}

/// The float of rank `rank` (see [`rank`]).
fn unrank(rank: i64) -> f32 {
    if rank < 0 {
        f32::from_bits(0x8000_0000 | (-rank) as u32)
    } else {
        f32::from_bits(rank as u32)
    }
}

/// `p` rounded to floats.
fn round(p: DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// A float position as doubles.
fn widen(p: [f32; 3]) -> DVec3 {
    DVec3::from_array(p.map(f64::from))
}

/// The most float steps between two float positions on an axis.
fn rounded_steps(a: [f32; 3], b: [f32; 3]) -> u64 {
    (0..3)
        .map(|i| (rank(a[i]) - rank(b[i])).unsigned_abs())
        .max()
        .unwrap_or(0)
}

/// The most float steps between `a` and `b` on an axis, once rounded.
fn steps_apart(a: DVec3, b: DVec3) -> u64 {
    rounded_steps(round(a), round(b))
}

/// True when `a` and `b` are within [`NEAR_STEPS`] float steps on every axis.
fn near(a: [f32; 3], b: [f32; 3]) -> bool {
    rounded_steps(a, b) <= NEAR_STEPS
}

/// True when rounding damages the face with these corners (output positions): two corners
/// near, or the rounded triangle's normal not on the exact normal's side (see the module
/// docs). The faces [`FloatGuard::face`] keeps.
pub(crate) fn is_damaged(corners: &[DVec3; 3]) -> bool {
    let r = corners.map(round);
    near(r[0], r[1])
        || near(r[1], r[2])
        || near(r[0], r[2])
        || collapse::normal(r.map(widen)).dot(collapse::normal(*corners)) <= 0.0
}

/// True for every face [`is_damaged`] may call damaged, and for a few more: two corners
/// within one float step more than [`NEAR_STEPS`] of each other, or a rounded normal not
/// clearly on the exact one's side. Contouring marks these *suspects* in each chunk's part
/// (`stream::ChunkPart::suspects`), so the guard's damage pass looks at them alone: the
/// positions are the same bits there (every chunk computes a shared vertex's position the
/// same way, `contour`), so the wider test only keeps the marking safe against a change of
/// evaluation order.
pub(crate) fn is_suspect(corners: &[DVec3; 3]) -> bool {
    let r = corners.map(round);
    let close = |a, b| rounded_steps(a, b) <= NEAR_STEPS + 1;
    if close(r[0], r[1]) || close(r[1], r[2]) || close(r[0], r[2]) {
        return true;
    }
    let rounded = collapse::normal(r.map(widen));
    let exact = collapse::normal(*corners);
    rounded.dot(exact) <= 1e-6 * rounded.length() * exact.length()
}

/// The vertices whose stars the guard needs: the corners of the damaged faces.
#[derive(Clone, Debug, Default)]
pub(crate) struct Wanted(Vec<u32>);

impl Wanted {
    /// True when no face was damaged (the star pass can be skipped).
    pub(crate) fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// True when `v` is one of the vertices.
    pub(crate) fn contains(&self, v: u32) -> bool {
        self.0.binary_search(&v).is_ok()
    }

    /// True when a face with these corners touches one of the vertices.
    pub(crate) fn touches(&self, corners: &[u32; 3]) -> bool {
        !self.0.is_empty() && corners.iter().any(|&v| self.contains(v))
    }
}

/// Which faces an assembly pass hands the float guard with their corners' output positions
/// (the passes of the module docs).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Pick<'w> {
    /// None: doubles, or the pass that writes.
    Nothing,
    /// The damaged faces ([`is_damaged`]).
    Damaged,
    /// The faces touching the damaged faces' corners ([`Wanted::touches`]), looked for
    /// where the damage pass said they lie (`None`: everywhere).
    Touching(&'w Wanted, Option<&'w StarHints>),
}

/// Where a star pass finds the faces around the damaged faces' corners, from what the
/// damage pass saw of each damaged face: the chunks of its corners and the chunks those
/// reach into (`ChunkPart::reach`: every face around a vertex is its owner's or theirs),
/// and its corners' vertex ids (a face around a corner holds its id), so that the pass
/// skips the other chunks and numbers only the faces holding one of the ids.
#[derive(Clone, Debug, Default)]
pub(crate) struct StarHints {
    /// The chunks, increasing once [`StarHints::finish`]ed.
    pub(crate) chunks: Vec<u64>,
    /// The corners' ids, increasing once finished.
    pub(crate) ids: Vec<VertexId>,
}

impl StarHints {
    /// Adds what `other` holds.
    pub(crate) fn extend(&mut self, other: &StarHints) {
        self.chunks.extend_from_slice(&other.chunks);
        self.ids.extend_from_slice(&other.ids);
    }

    /// Sorts and deduplicates both lists.
    pub(crate) fn finish(&mut self) {
        self.chunks.sort_unstable();
        self.chunks.dedup();
        self.ids.sort_unstable();
        self.ids.dedup();
    }

    /// True when nothing was said.
    pub(crate) fn is_empty(&self) -> bool {
        self.chunks.is_empty() && self.ids.is_empty()
    }
}

impl Pick<'_> {
    /// The pick of an assembly task's piece, which saves the damaged faces for floats.
    pub(crate) fn damaged_for(precision: Precision) -> Pick<'static> {
        match precision {
            Precision::Single => Pick::Damaged,
            Precision::Double => Pick::Nothing,
        }
    }

    /// False when the pass may skip chunk `k`: a star pass that knows where the stars lie.
    pub(crate) fn visits(&self, k: u64) -> bool {
        match self {
            Pick::Touching(_, Some(hints)) => hints.chunks.binary_search(&k).is_ok(),
            _ => true,
        }
    }

    /// False when a pass that takes only the picked faces may skip the face with vertex ids
    /// `ids` without numbering it: a star pass that knows the corners' ids.
    pub(crate) fn may_pick(&self, ids: &[VertexId; 3]) -> bool {
        match self {
            Pick::Nothing => false,
            Pick::Damaged | Pick::Touching(_, None) => true,
            Pick::Touching(_, Some(hints)) => {
                ids.iter().any(|id| hints.ids.binary_search(id).is_ok())
            }
        }
    }

    /// True when the pass needs the faces' corner positions.
    pub(crate) fn needs_positions(&self) -> bool {
        !matches!(self, Pick::Nothing)
    }

    /// True when the face with output indices `corners` may be picked, so that its corners'
    /// positions are needed ([`Pick::picks`] then decides).
    pub(crate) fn looks_at(&self, corners: &[u32; 3]) -> bool {
        match self {
            Pick::Nothing => false,
            Pick::Damaged => true,
            Pick::Touching(wanted, _) => wanted.touches(corners),
        }
    }

    /// True when the face with output indices `corners` at output positions `positions` is
    /// picked.
    pub(crate) fn picks(&self, corners: &[u32; 3], positions: &[DVec3; 3]) -> bool {
        match self {
            Pick::Nothing => false,
            Pick::Damaged => is_damaged(positions),
            Pick::Touching(wanted, _) => wanted.touches(corners),
        }
    }
}

/// The damaged faces and the faces around their corners, recorded while the faces stream
/// (see the module docs).
#[derive(Debug)]
pub(crate) struct FloatGuard {
    precision: Precision,
    /// The damaged faces, in output order.
    damaged: Vec<Face>,
    /// Every face touching a corner of a damaged face, in output order.
    stars: Vec<Face>,
}

impl FloatGuard {
    /// A guard for output of `precision` (it records nothing for doubles).
    pub(crate) fn new(precision: Precision) -> FloatGuard {
        FloatGuard {
            precision,
            damaged: Vec::new(),
            stars: Vec::new(),
        }
    }

    /// True when the guard needs to see the faces (float output).
    pub(crate) fn looks(&self) -> bool {
        self.precision == Precision::Single
    }

    /// First pass, at each face: output indices `corners` at output positions `positions`
    /// (the assemblies pick the damaged faces as they resolve them, [`Pick::Damaged`], and
    /// hand them to [`FloatGuard::record`]).
    #[cfg(test)]
    pub(crate) fn face(&mut self, corners: [u32; 3], positions: [DVec3; 3]) {
        if self.looks() && is_damaged(&positions) {
            self.record(corners, positions);
        }
    }

    /// Records a damaged face (found by [`is_damaged`]).
    pub(crate) fn record(&mut self, corners: [u32; 3], positions: [DVec3; 3]) {
        if self.looks() {
            self.damaged.push((corners, positions));
        }
    }

    /// The vertices whose stars the second pass gathers (empty when nothing is damaged).
    pub(crate) fn wanted(&self) -> Wanted {
        let mut v: Vec<u32> = self.damaged.iter().flat_map(|f| f.0).collect();
        v.sort_unstable();
        v.dedup();
        Wanted(v)
    }

    /// Second pass, at each face that [`Wanted::touches`] the vertices of [`Self::wanted`].
    pub(crate) fn star_face(&mut self, corners: [u32; 3], positions: [DVec3; 3]) {
        if self.looks() {
            self.stars.push((corners, positions));
        }
    }

    /// Collapses and places the damaged faces' vertices (see the module docs): what to write.
    ///
    /// # Errors
    /// [`ExtractError::FloatsCollide`] when a vertex has no float position apart from the
    /// vertices of its cluster.
    pub(crate) fn resolve(self) -> Result<OutputPositions, ExtractError> {
        let mut out = OutputPositions {
            precision: self.precision,
            moved: BTreeMap::new(),
            merged: BTreeMap::new(),
            removed: Vec::new(),
            moved_count: 0,
        };
        if self.damaged.is_empty() {
            return Ok(out);
        }
        let seen = if self.stars.is_empty() {
            // The stars were not gathered: no collapse, the damaged faces placed apart.
            out.place_apart(&self.damaged, &BTreeMap::new())?;
            &self.damaged
        } else {
            let mut local = collapse::LocalMesh::new(&self.stars, &self.wanted());
            local.collapse_damaged();
            out.merged = local.merged();
            out.removed = out.merged.keys().copied().collect();
            let merged_positions = local.merged_positions();
            let remaining: Vec<Face> = local.alive_faces().filter(|f| has_near(&f.1)).collect();
            out.place_apart(&remaining, &merged_positions)?;
            for (v, p) in merged_positions {
                out.moved.entry(v).or_insert(round(p));
            }
            &self.stars
        };
        let exact: HashMap<u32, DVec3> = seen
            .iter()
            .flat_map(|(c, p)| c.iter().copied().zip(p.iter().copied()))
            .collect();
        out.moved_count = out
            .moved
            .iter()
            .filter(|(v, p)| exact.get(v).map_or(true, |e| round(*e) != **p))
            .count();
        Ok(out)
    }
}

/// True when two of a face's corners are near once rounded.
fn has_near(corners: &[DVec3; 3]) -> bool {
    let r = corners.map(round);
    near(r[0], r[1]) || near(r[1], r[2]) || near(r[0], r[2])
}

/// The vertices joined by near pairs (a union–find over recorded vertices' slots).
struct Clusters {
    parent: Vec<usize>,
}

impl Clusters {
    fn new(n: usize) -> Clusters {
        Clusters {
            parent: (0..n).collect(),
        }
    }

    fn root(&mut self, mut i: usize) -> usize {
        while self.parent[i] != i {
            self.parent[i] = self.parent[self.parent[i]];
            i = self.parent[i];
        }
        i
    }

    fn join(&mut self, a: usize, b: usize) {
        let (a, b) = (self.root(a), self.root(b));
        // The lower slot is the root, so roots do not depend on the order of joins.
        self.parent[a.max(b)] = a.min(b);
    }
}

/// The float positions at most one step from `rounded` (the rounding of `exact`) on each
/// axis, `rounded` first, then by distance to `exact` (ties in a fixed order).
fn candidates(exact: DVec3, rounded: [f32; 3]) -> Vec<[f32; 3]> {
    let mut all = Vec::with_capacity(27);
    for dz in -1..=1i64 {
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let shift = [dx, dy, dz];
                all.push(std::array::from_fn(|a| unrank(rank(rounded[a]) + shift[a])));
            }
        }
    }
    let distance = |p: &[f32; 3]| (widen(*p) - exact).length_squared();
    all.sort_by(|p, q| {
        (*p != rounded)
            .cmp(&(*q != rounded))
            .then(distance(p).total_cmp(&distance(q)))
    });
    all
}

/// What to write: every position rounded to the precision, the guard's moved and merged
/// vertices, and the faces renumbered past the removed ones.
#[derive(Clone, Debug)]
pub(crate) struct OutputPositions {
    precision: Precision,
    /// The float position of each vertex the guard placed (merged or moved).
    moved: BTreeMap<u32, [f32; 3]>,
    /// Each removed vertex and the vertex standing for it.
    merged: BTreeMap<u32, u32>,
    /// The removed vertices, increasing.
    removed: Vec<u32>,
    /// How many vertices are written off their own rounded position.
    moved_count: usize,
}

impl OutputPositions {
    /// Places the near corners of `faces` apart (the clusters of the module docs); the
    /// vertices of `merged` at their merged positions.
    fn place_apart(
        &mut self,
        faces: &[Face],
        merged: &BTreeMap<u32, DVec3>,
    ) -> Result<(), ExtractError> {
        let mut positions: BTreeMap<u32, DVec3> = BTreeMap::new();
        let mut pairs = Vec::new();
        for (corners, at) in faces {
            let rounded = at.map(round);
            for (a, b) in [(0, 1), (1, 2), (0, 2)] {
                if corners[a] != corners[b] && near(rounded[a], rounded[b]) {
                    pairs.push((corners[a].min(corners[b]), corners[a].max(corners[b])));
                    positions.insert(corners[a], at[a]);
                    positions.insert(corners[b], at[b]);
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let vertices: Vec<u32> = positions.keys().copied().collect();
        let slot = |v: u32| vertices.binary_search(&v).unwrap_or(0);
        let mut clusters = Clusters::new(vertices.len());
        for &(low, high) in &pairs {
            clusters.join(slot(low), slot(high));
        }
        let mut placed: HashMap<usize, HashSet<[u32; 3]>> = HashMap::new();
        for (i, (&vertex, &position)) in positions.iter().enumerate() {
            let position = merged.get(&vertex).copied().unwrap_or(position);
            let taken = placed.entry(clusters.root(i)).or_default();
            let rounded = round(position);
            let free = candidates(position, rounded)
                .into_iter()
                .find(|p| !taken.contains(&p.map(f32::to_bits)))
                .ok_or(ExtractError::FloatsCollide {
                    vertex: u64::from(vertex),
                    position: position.to_array(),
                })?;
            taken.insert(free.map(f32::to_bits));
            if free != rounded || merged.contains_key(&vertex) {
                self.moved.insert(vertex, free);
            }
        }
        Ok(())
    }

    /// Number of vertices written off their own rounded position (merged vertices included).
    pub(crate) fn moved(&self) -> usize {
        self.moved_count
    }

    /// Number of vertices the collapses removed (each with two faces).
    pub(crate) fn merged(&self) -> usize {
        self.removed.len()
    }

    /// The output index of vertex `v` (of the unmerged numbering) once merged and renumbered.
    fn index(&self, v: u32) -> u32 {
        let v = self.merged.get(&v).copied().unwrap_or(v);
        v - self.removed.partition_point(|&r| r < v) as u32
    }

    /// `faces` (triangles, unmerged numbering) as written: corners merged and renumbered,
    /// the faces a collapse removed left out.
    pub(crate) fn faces<'f>(&self, faces: &'f FaceList) -> Cow<'f, FaceList> {
        if self.removed.is_empty() {
            return Cow::Borrowed(faces);
        }
        let mut out = FaceList::new();
        for face in faces.iter() {
            let corners: Vec<u32> = face.iter().map(|&v| self.index(v)).collect();
            let distinct = (0..corners.len())
                .all(|i| (i + 1..corners.len()).all(|j| corners[i] != corners[j]));
            if distinct {
                out.push(&corners);
            }
        }
        Cow::Owned(out)
    }

    /// Rounds `chunk`'s positions, the output vertices from index `first` on (unmerged
    /// numbering), and leaves out the removed ones.
    pub(crate) fn apply(&self, chunk: &mut PointChunk, first: u64) {
        if self.precision == Precision::Double {
            return;
        }
        for p in chunk.positions.iter_mut() {
            *p = widen(round(*p));
        }
        let end = first + chunk.positions.len() as u64;
        let (Ok(low), Ok(high)) = (u32::try_from(first), u32::try_from(end)) else {
            // The assembly refuses meshes with more vertices than a u32 index holds.
            return;
        };
        for (&vertex, p) in self.moved.range(low..high) {
            chunk.positions[(vertex - low) as usize] = widen(*p);
        }
        let from = self.removed.partition_point(|&r| r < low);
        let to = self.removed.partition_point(|&r| r < high);
        if from < to {
            let gone: HashSet<usize> = self.removed[from..to]
                .iter()
                .map(|&r| (r - low) as usize)
                .collect();
            retain_points(chunk, |i| !gone.contains(&i));
        }
    }
}

/// Keeps the points `i` of `chunk` for which `keep(i)`, in every column.
fn retain_points(chunk: &mut PointChunk, keep: impl Fn(usize) -> bool) {
    fn retain<T>(column: &mut Vec<T>, keep: &impl Fn(usize) -> bool) {
        let mut i = 0;
        column.retain(|_| {
            i += 1;
            keep(i - 1)
        });
    }
    retain(&mut chunk.positions, &keep);
    retain(&mut chunk.normals, &keep);
    retain(&mut chunk.colors, &keep);
    for column in &mut chunk.extras {
        retain(column, &keep);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_are_monotone_and_invert() {
        let values = [
            -1.5f32, -1e-30, -0.0, 0.0, 1e-40, 1e-30, 1.0, 1.0000001, 3e38,
        ];
        for w in values.windows(2) {
            assert!(rank(w[0]) <= rank(w[1]), "{w:?}");
        }
        assert_eq!(rank(-0.0), rank(0.0));
        for v in values {
            assert_eq!(unrank(rank(v)), if v == 0.0 { 0.0 } else { v });
        }
        assert_eq!(unrank(rank(1.0) + 1), f32::from_bits(1.0f32.to_bits() + 1));
        assert_eq!(unrank(rank(0.0) - 1), -f32::from_bits(1));
    }

    /// Two corners of a triangle that round to the same float are kept apart: the second
    /// takes the nearest free float position (here one step along x, towards its exact
    /// position); a third corner far away is untouched.
    #[test]
    fn corners_that_round_together_are_kept_one_step_apart() {
        let base = 216.5625f64;
        let step = f64::from(unrank(rank(216.5625) + 1)) - base;
        // y and z as coarse as x, so that the nearest free position is along x.
        let a = DVec3::new(base, base, base);
        let b = DVec3::new(base + 0.3 * step, base, base);
        let c = DVec3::new(base + 1.0, base, base);
        assert_eq!(round(a), round(b));
        let mut guard = FloatGuard::new(Precision::Single);
        guard.face([7, 8, 9], [a, b, c]);
        let out = guard.resolve().expect("resolves");
        assert_eq!(out.moved(), 1);
        let mut chunk = PointChunk {
            positions: vec![a, b, c],
            ..PointChunk::default()
        };
        out.apply(&mut chunk, 7);
        assert_eq!(chunk.positions[0], a);
        assert_eq!(chunk.positions[1].x, base + step);
        assert_eq!(
            chunk.positions[2],
            DVec3::from_array(round(c).map(f64::from))
        );
        assert_ne!(chunk.positions[0], chunk.positions[1]);
    }

    /// A vertex whose cluster already holds every float position within a step of its own
    /// has none left: the error asks for doubles rather than writing a degenerate face.
    #[test]
    fn a_vertex_with_no_free_position_is_an_error_naming_it() {
        let p = DVec3::new(1.0, 1.0, 1.0);
        let r = round(p);
        let around = candidates(p, r);
        assert_eq!(around.len(), 27);
        assert_eq!(around[0], r);
        let guard_with = |taken: &[[f32; 3]]| {
            let mut guard = FloatGuard::new(Precision::Single);
            for (i, q) in taken.iter().enumerate() {
                let q = DVec3::from_array(q.map(f64::from));
                guard.face(
                    [i as u32, 100, 1000 + i as u32],
                    [q, p, p + DVec3::splat(1.0)],
                );
            }
            guard
        };
        let error = guard_with(&around).resolve().expect_err("no free position");
        assert!(error.to_string().contains("vertex 100"), "{error}");
        // With one position left, it takes it.
        let out = guard_with(&around[..26])
            .resolve()
            .expect("one position left");
        assert_eq!(out.moved(), 1);
        assert_eq!(out.moved[&100], around[26]);
    }

    /// Vertices that round together without sharing a triangle, joined through others that
    /// do (the crossings around a leaf centre the surface nearly passes through), are kept
    /// apart too.
    #[test]
    fn a_cluster_of_vertices_rounding_together_gets_distinct_positions() {
        let p = DVec3::new(40000.0, 40000.0, 40000.0);
        let tiny = |i: u32| p + DVec3::new(1e-4 * f64::from(i), 0.0, 0.0);
        let far = p + DVec3::splat(1.0);
        let mut guard = FloatGuard::new(Precision::Single);
        // A fan 0-1-2-3-4 around the centre: 0 and 2 share no triangle.
        for i in 0..4 {
            guard.face([i, i + 1, 10], [tiny(i), tiny(i + 1), far]);
        }
        let out = guard.resolve().expect("resolves");
        assert_eq!(out.moved(), 4);
        let mut seen: Vec<[u32; 3]> = (0..5)
            .map(|i| {
                out.moved
                    .get(&i)
                    .copied()
                    .unwrap_or(round(tiny(i)))
                    .map(f32::to_bits)
            })
            .collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), 5, "five distinct positions");
    }

    proptest::proptest! {
        /// Every face the damage test calls damaged is a suspect (contouring marks the
        /// suspects, and the damage pass looks at them alone): triangles of all sizes
        /// around a float step, at coordinates where a step is 1/256.
        #[test]
        fn every_damaged_face_is_a_suspect(
            base in proptest::array::uniform3(39_990.0f64..40_010.0),
            offsets in proptest::array::uniform6(-1.0f64..1.0),
            scale in -12i32..4,
        ) {
            let size = 2f64.powi(scale) / 256.0;
            let b = DVec3::from_array(base);
            let corners = [
                b,
                b + size * DVec3::new(offsets[0], offsets[1], offsets[2]),
                b + size * DVec3::new(offsets[3], offsets[4], offsets[5]),
            ];
            proptest::prop_assert!(!is_damaged(&corners) || is_suspect(&corners));
        }
    }

    /// An octahedron whose top vertex is a square far smaller than a float step (at 40000,
    /// where a step is 1/256), as the crossings around a leaf centre the surface nearly
    /// passes through: the three passes of an assembly collapse the square into one vertex,
    /// which leaves the octahedron, closed and without a degenerate or crossing face.
    #[test]
    fn a_sub_float_cluster_collapses_into_one_vertex_of_a_closed_mesh() {
        let centre = DVec3::splat(40_000.3);
        let tiny = 0.2 / 256.0;
        let ring = [DVec3::X, DVec3::Y, -DVec3::X, -DVec3::Y];
        let mut positions: Vec<DVec3> = ring.iter().map(|&d| centre + 10.0 * d).collect();
        let top = centre + DVec3::Z * 10.0;
        positions.extend(ring.iter().map(|&d| top + tiny * d));
        positions.push(centre - DVec3::Z * 10.0);
        let (e, q, bottom) = (|i: u32| i % 4, |i: u32| 4 + i % 4, 8u32);
        let mut triangles = vec![[q(0), q(1), q(2)], [q(0), q(2), q(3)]];
        for i in 0..4 {
            triangles.push([q(i), e(i), e(i + 1)]);
            triangles.push([q(i), e(i + 1), q(i + 1)]);
            triangles.push([bottom, e(i + 1), e(i)]);
        }
        let faces = FaceList::from_triangles(&triangles);
        let at = |t: &[u32]| -> ([u32; 3], [DVec3; 3]) {
            let c = [t[0], t[1], t[2]];
            (c, c.map(|v| positions[v as usize]))
        };
        let mut guard = FloatGuard::new(Precision::Single);
        for t in faces.iter() {
            let (c, p) = at(t);
            guard.face(c, p);
        }
        let wanted = guard.wanted();
        assert!(!wanted.is_empty());
        for t in faces.iter() {
            let (c, p) = at(t);
            if wanted.touches(&c) {
                guard.star_face(c, p);
            }
        }
        let out = guard.resolve().expect("resolves");
        assert_eq!(out.merged(), 3, "the square's four corners become one");
        let written = out.faces(&faces);
        assert_eq!(written.len(), faces.len() - 2 * out.merged());
        let mut vertices = PointChunk {
            positions: positions.clone(),
            ..PointChunk::default()
        };
        out.apply(&mut vertices, 0);
        assert_eq!(vertices.len(), positions.len() - out.merged());
        let merged = vertices.positions[4];
        assert!(
            (merged - top).abs().max_element() <= 2.0 / 256.0,
            "{merged}"
        );
        let mesh = crate::core::PolyMesh {
            schema: crate::core::PointSchema::positions(ScalarType::F32),
            vertices,
            faces: written.into_owned(),
        };
        let report = crate::mesh::check(&mesh);
        assert!(report.watertight && report.genus == Some(0), "{report:?}");
        assert_eq!(report.degenerate_faces, 0);
        assert_eq!(crate::mesh::self_intersections(&mesh).pairs, 0);
    }

    #[test]
    fn doubles_are_left_alone() {
        let a = DVec3::new(0.1, 0.2, 0.3);
        let mut guard = FloatGuard::new(Precision::Double);
        guard.face([0, 1, 2], [a, a, a]);
        let out = guard.resolve().expect("nothing to do");
        let mut chunk = PointChunk {
            positions: vec![a],
            ..PointChunk::default()
        };
        out.apply(&mut chunk, 0);
        assert_eq!(chunk.positions[0], a);
    }
}
