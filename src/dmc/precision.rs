//! The precision of the coordinates an extraction writes, and what keeps a float mesh as
//! sound as the double one it rounds.
//!
//! [`Precision::Single`] (the default) writes `f32` coordinates, as PoissonRecon does and
//! as viewers expect: half the bytes of [`Precision::Double`], which keeps the solver's
//! `f64`.
//!
//! # Rounding can join the corners of a triangle
//! Vertices lie on dual edges, and two crossings near the same leaf centre can be closer
//! than a float step: rounded to `f32`, two corners of a triangle would be the same point
//! (measured: 7 such pairs, 14 zero-length-edge triangles, on the 5M-point terrain at depth
//! 11, coordinates within ±220). The indices do not change, so the mesh stays watertight and
//! manifold by index, but a triangle with two equal corners is degenerate, and a reader that
//! welds equal positions would make it non-manifold.
//!
//! # The guard
//! The assembly streams the faces before the vertices. [`FloatGuard::record`] keeps each face
//! two of whose corners are *near*: within two float steps of each other on every axis
//! (after rounding). Near pairs join vertices into clusters (the crossings around a leaf
//! centre the surface nearly passes through form one, though not all of them share a
//! triangle). [`FloatGuard::resolve`] then places the recorded vertices in increasing output
//! index: a vertex keeps its rounded position unless a vertex of its cluster placed before it
//! took that position; it then takes the nearest free float position at most one step away on
//! each axis. A vertex moves at most one step on each axis, so two corners more than two steps
//! apart on some axis stay apart: every triangle keeps three distinct corners, the vertices of
//! a cluster stay distinct, and no coordinate is more than 1.5 steps from its double. Faces
//! are recorded in output order and placed in index order, so the result does not depend on
//! the thread count. When a vertex has no free position (27 vertices of a cluster within a
//! step: coordinates too large for floats at this depth) the extraction fails with
//! [`ExtractError::FloatsCollide`], which asks for doubles.
//!
//! Not guarded: two vertices that round together without being joined through near
//! triangle corners (two sheets of the surface within a float step of each other). They stay
//! distinct vertices with their own triangles, but a reader that welds equal positions would
//! join them.

use std::collections::{BTreeMap, HashMap, HashSet};

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::core::{PointChunk, ScalarType};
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
const NEAR_STEPS: u32 = 2;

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

/// True when `a` and `b` are within [`NEAR_STEPS`] float steps on every axis.
fn near(a: [f32; 3], b: [f32; 3]) -> bool {
    (0..3).all(|i| (rank(a[i]) - rank(b[i])).unsigned_abs() <= u64::from(NEAR_STEPS))
}

/// True when two of a face's corners (output positions) are near once rounded: the faces
/// [`FloatGuard::record`] needs.
pub(crate) fn has_near_corners(corners: &[DVec3; 3]) -> bool {
    let r = corners.map(round);
    near(r[0], r[1]) || near(r[1], r[2]) || near(r[0], r[2])
}

/// The faces with near corners, recorded while the faces stream (see the module docs).
#[derive(Debug)]
pub(crate) struct FloatGuard {
    precision: Precision,
    /// Each recorded vertex's output position, by output index.
    positions: BTreeMap<u32, DVec3>,
    /// The near pairs of recorded faces, `(lower, higher)` index.
    pairs: Vec<(u32, u32)>,
}

impl FloatGuard {
    /// A guard for output of `precision` (it records nothing for doubles).
    pub(crate) fn new(precision: Precision) -> FloatGuard {
        FloatGuard {
            precision,
            positions: BTreeMap::new(),
            pairs: Vec::new(),
        }
    }

    /// Looks at a face: output indices `corners` at output positions `positions` (records
    /// it when its corners are near; the assemblies find those faces as they resolve them and
    /// hand them to [`FloatGuard::record`]).
    #[cfg(test)]
    pub(crate) fn face(&mut self, corners: [u32; 3], positions: [DVec3; 3]) {
        if self.precision == Precision::Single && has_near_corners(&positions) {
            self.record(corners, positions);
        }
    }

    /// Records a face with near corners (found by [`has_near_corners`]).
    pub(crate) fn record(&mut self, corners: [u32; 3], positions: [DVec3; 3]) {
        if self.precision != Precision::Single {
            return;
        }
        let rounded = positions.map(round);
        for (a, b) in [(0, 1), (1, 2), (0, 2)] {
            if corners[a] != corners[b] && near(rounded[a], rounded[b]) {
                let pair = (corners[a].min(corners[b]), corners[a].max(corners[b]));
                self.pairs.push(pair);
                self.positions.insert(corners[a], positions[a]);
                self.positions.insert(corners[b], positions[b]);
            }
        }
    }

    /// Places the recorded vertices (see the module docs): the positions to write.
    ///
    /// # Errors
    /// [`ExtractError::FloatsCollide`] when a vertex has no float position apart from the
    /// vertices of its cluster.
    pub(crate) fn resolve(mut self) -> Result<OutputPositions, ExtractError> {
        self.pairs.sort_unstable();
        self.pairs.dedup();
        let vertices: Vec<u32> = self.positions.keys().copied().collect();
        let slot = |v: u32| vertices.binary_search(&v).expect("a recorded vertex");
        let mut clusters = Clusters::new(vertices.len());
        for &(low, high) in &self.pairs {
            clusters.join(slot(low), slot(high));
        }
        let mut placed: HashMap<usize, HashSet<[u32; 3]>> = HashMap::new();
        let mut moved = BTreeMap::new();
        for (i, (&vertex, &position)) in self.positions.iter().enumerate() {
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
            if free != rounded {
                moved.insert(vertex, free);
            }
        }
        Ok(OutputPositions {
            precision: self.precision,
            moved,
        })
    }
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
    let distance = |p: &[f32; 3]| (DVec3::from_array(p.map(f64::from)) - exact).length_squared();
    all.sort_by(|p, q| {
        (*p != rounded)
            .cmp(&(*q != rounded))
            .then(distance(p).total_cmp(&distance(q)))
    });
    all
}

/// The coordinates to write: every position rounded to the precision, and the guard's
/// moved vertices.
#[derive(Clone, Debug)]
pub(crate) struct OutputPositions {
    precision: Precision,
    moved: BTreeMap<u32, [f32; 3]>,
}

impl OutputPositions {
    /// Number of vertices the guard moved off their rounded position.
    pub(crate) fn moved(&self) -> usize {
        self.moved.len()
    }

    /// Rounds `chunk`'s positions, the output vertices from index `first` on.
    pub(crate) fn apply(&self, chunk: &mut PointChunk, first: u64) {
        if self.precision == Precision::Double {
            return;
        }
        for p in chunk.positions.iter_mut() {
            *p = DVec3::from_array(round(*p).map(f64::from));
        }
        let end = first + chunk.positions.len() as u64;
        let (Ok(low), Ok(high)) = (u32::try_from(first), u32::try_from(end)) else {
            // The assembly refuses meshes with more vertices than a u32 index holds.
            return;
        };
        for (&vertex, p) in self.moved.range(low..high) {
            chunk.positions[(vertex - low) as usize] = DVec3::from_array(p.map(f64::from));
        }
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
