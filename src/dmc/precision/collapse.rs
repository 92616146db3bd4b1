//! The collapse of the sub-float edges of a float mesh (see `dmc::precision`'s module docs):
//! on the faces around the vertices of the faces rounding damages, each short edge of a
//! damaged face is collapsed, when that keeps the mesh manifold and turns no face over.
//!
//! This module owns the local mesh (the faces around the editable vertices, with every
//! editable vertex's whole star) and the edge collapse on it. It does not round (the parent
//! does) and never sees the rest of the mesh: a vertex whose star it does not hold is never
//! moved or merged.

use std::collections::{BTreeMap, HashMap};

use glam::DVec3;

use super::{is_damaged, steps_apart, Face, Wanted};

/// Float steps on each axis within which an edge of a damaged face may be collapsed: twice
/// the near window, so that a vertex moves at most about two steps.
const COLLAPSE_STEPS: u64 = 4;

/// Rounds of collapses over the faces (a collapse may damage a face seen before it).
const MAX_ROUNDS: usize = 8;

/// A face of the local mesh.
#[derive(Clone, Debug)]
struct LocalFace {
    corners: [u32; 3],
    /// The face's normal (not unit) at its exact positions, before any collapse.
    reference: DVec3,
    alive: bool,
}

/// The faces around the editable vertices, as the collapses leave them.
#[derive(Debug)]
pub(super) struct LocalMesh {
    faces: Vec<LocalFace>,
    /// For each editable vertex still there, its alive faces, increasing.
    around: HashMap<u32, Vec<usize>>,
    /// The current position of every vertex of the faces (a merged vertex: the mean of the
    /// exact positions it took in).
    position: HashMap<u32, DVec3>,
    /// For each editable vertex, how many exact vertices it stands for.
    weight: HashMap<u32, u32>,
    /// Each removed vertex and the vertex it was merged into (itself perhaps merged later).
    merged: BTreeMap<u32, u32>,
}

/// The normal (not unit) of a triangle.
pub(super) fn normal(p: [DVec3; 3]) -> DVec3 {
    (p[1] - p[0]).cross(p[2] - p[0])
}

impl LocalMesh {
    /// The local mesh of `stars` (every face touching a vertex of `editable`, in output
    /// order); each editable vertex's faces must all be there.
    pub(super) fn new(stars: &[Face], editable: &Wanted) -> LocalMesh {
        let mut mesh = LocalMesh {
            faces: Vec::with_capacity(stars.len()),
            around: HashMap::new(),
            position: HashMap::new(),
            weight: HashMap::new(),
            merged: BTreeMap::new(),
        };
        for (f, (corners, positions)) in stars.iter().enumerate() {
            mesh.faces.push(LocalFace {
                corners: *corners,
                reference: normal(*positions),
                alive: true,
            });
            for (&v, &p) in corners.iter().zip(positions) {
                mesh.position.entry(v).or_insert(p);
                if editable.contains(v) {
                    let faces = mesh.around.entry(v).or_default();
                    if faces.last() != Some(&f) {
                        faces.push(f);
                    }
                    mesh.weight.insert(v, 1);
                }
            }
        }
        mesh
    }

    /// Collapses short edges of damaged faces until none is left that may be collapsed.
    pub(super) fn collapse_damaged(&mut self) {
        for _ in 0..MAX_ROUNDS {
            let mut changed = false;
            for f in 0..self.faces.len() {
                if !self.faces[f].alive || !is_damaged(&self.positions_of(f)) {
                    continue;
                }
                if let Some((u, v)) = self.shortest_editable_edge(f) {
                    changed |= self.try_collapse(u, v);
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// The current positions of face `f`'s corners.
    fn positions_of(&self, f: usize) -> [DVec3; 3] {
        self.faces[f].corners.map(|v| self.position[&v])
    }

    /// The shortest edge of face `f` between two editable vertices within
    /// [`COLLAPSE_STEPS`] of each other, `(lower, higher)`.
    fn shortest_editable_edge(&self, f: usize) -> Option<(u32, u32)> {
        let c = self.faces[f].corners;
        [(c[0], c[1]), (c[1], c[2]), (c[2], c[0])]
            .into_iter()
            .filter(|(a, b)| self.around.contains_key(a) && self.around.contains_key(b))
            .filter(|(a, b)| steps_apart(self.position[a], self.position[b]) <= COLLAPSE_STEPS)
            .map(|(a, b)| (a.min(b), a.max(b)))
            .min_by(|x, y| {
                let length =
                    |(a, b): (u32, u32)| self.position[&a].distance_squared(self.position[&b]);
                length(*x).total_cmp(&length(*y)).then(x.cmp(y))
            })
    }

    /// Merges `v` into `u` (`u < v`, both editable) when the mesh stays manifold and no face
    /// around them turns over or degenerates; true when it did.
    fn try_collapse(&mut self, u: u32, v: u32) -> bool {
        let (around_u, around_v) = (&self.around[&u], &self.around[&v]);
        let shared: Vec<usize> = around_u
            .iter()
            .copied()
            .filter(|f| around_v.contains(f))
            .collect();
        if shared.len() != 2 {
            return false;
        }
        let opposite: Vec<u32> = shared.iter().map(|&f| self.third_corner(f, u, v)).collect();
        if opposite[0] == opposite[1] || !self.common_neighbours_are(u, v, &opposite) {
            return false;
        }
        let (wu, wv) = (self.weight[&u], self.weight[&v]);
        let merged = (self.position[&u] * f64::from(wu) + self.position[&v] * f64::from(wv))
            / f64::from(wu + wv);
        let mut star: Vec<usize> = around_u
            .iter()
            .chain(around_v)
            .copied()
            .filter(|f| !shared.contains(f))
            .collect();
        star.sort_unstable();
        star.dedup();
        let renamed = |corners: [u32; 3]| corners.map(|c| if c == v { u } else { c });
        let at = |c: u32| if c == u { merged } else { self.position[&c] };
        // The faces that stay (no other corner within collapsing reach of the merged vertex)
        // must keep their side; the others are slivers of the cluster, which later collapses
        // remove or the placement keeps apart.
        let stays = |corners: [u32; 3]| {
            corners
                .iter()
                .all(|&c| c == u || steps_apart(at(c), merged) > COLLAPSE_STEPS)
        };
        let keeps_its_side = star.iter().all(|&f| {
            let face = &self.faces[f];
            let corners = renamed(face.corners);
            !stays(corners) || normal(corners.map(at)).dot(face.reference) > 0.0
        });
        let fan: Vec<[u32; 3]> = star
            .iter()
            .map(|&f| renamed(self.faces[f].corners))
            .collect();
        if !keeps_its_side || !is_one_disk_fan(u, &fan) {
            return false;
        }
        for &f in &shared {
            self.faces[f].alive = false;
        }
        for &x in &opposite {
            if let Some(faces) = self.around.get_mut(&x) {
                faces.retain(|f| !shared.contains(f));
            }
        }
        for &f in &star {
            self.faces[f].corners = renamed(self.faces[f].corners);
        }
        self.around.insert(u, star);
        self.around.remove(&v);
        self.position.insert(u, merged);
        self.weight.insert(u, wu + wv);
        self.merged.insert(v, u);
        true
    }

    /// The corner of face `f` other than `u` and `v`.
    fn third_corner(&self, f: usize, u: u32, v: u32) -> u32 {
        let c = self.faces[f].corners;
        c.into_iter().find(|&x| x != u && x != v).unwrap_or(c[0])
    }

    /// True when the vertices next to both `u` and `v` are exactly `opposite` (the link
    /// condition of an edge collapse on a closed surface).
    fn common_neighbours_are(&self, u: u32, v: u32, opposite: &[u32]) -> bool {
        let neighbours = |w: u32| -> Vec<u32> {
            let mut n: Vec<u32> = self.around[&w]
                .iter()
                .flat_map(|&f| self.faces[f].corners)
                .filter(|&x| x != u && x != v)
                .collect();
            n.sort_unstable();
            n.dedup();
            n
        };
        let of_v = neighbours(v);
        let mut common: Vec<u32> = neighbours(u)
            .into_iter()
            .filter(|x| of_v.binary_search(x).is_ok())
            .collect();
        let mut expected = opposite.to_vec();
        common.sort_unstable();
        expected.sort_unstable();
        common == expected
    }

    /// The faces still alive with their current corners, and the current positions.
    pub(super) fn alive_faces(&self) -> impl Iterator<Item = Face> + '_ {
        self.faces
            .iter()
            .filter(|f| f.alive)
            .map(|f| (f.corners, f.corners.map(|v| self.position[&v])))
    }

    /// Each removed vertex and the vertex that stands for it in the output, increasing.
    pub(super) fn merged(&self) -> BTreeMap<u32, u32> {
        self.merged
            .keys()
            .map(|&v| {
                let mut root = v;
                while let Some(&next) = self.merged.get(&root) {
                    root = next;
                }
                (v, root)
            })
            .collect()
    }

    /// The vertices that took others in, with their positions (the mean of the exact
    /// positions they stand for), increasing.
    pub(super) fn merged_positions(&self) -> BTreeMap<u32, DVec3> {
        self.weight
            .iter()
            .filter(|(v, &w)| w > 1 && !self.merged.contains_key(v))
            .map(|(&v, _)| (v, self.position[&v]))
            .collect()
    }
}

/// True when the faces `fan`, all with corner `u`, form one disk around it: each
/// neighbour of `u` follows exactly one other and is followed by exactly one, in one cycle.
fn is_one_disk_fan(u: u32, fan: &[[u32; 3]]) -> bool {
    let mut next: BTreeMap<u32, u32> = BTreeMap::new();
    let mut followed = BTreeMap::new();
    for corners in fan {
        let Some(i) = corners.iter().position(|&c| c == u) else {
            return false;
        };
        let (a, b) = (corners[(i + 1) % 3], corners[(i + 2) % 3]);
        if a == u || b == u || a == b {
            return false;
        }
        if next.insert(a, b).is_some() || followed.insert(b, a).is_some() {
            return false;
        }
    }
    let Some((&start, _)) = next.iter().next() else {
        return false;
    };
    let (mut at, mut steps) = (start, 0);
    loop {
        let Some(&b) = next.get(&at) else {
            return false;
        };
        (at, steps) = (b, steps + 1);
        if at == start {
            // One cycle through every face: none left out.
            return steps == fan.len();
        }
        if steps > fan.len() {
            return false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fan_is_one_disk_only_when_its_link_is_one_cycle() {
        let fan = [[0, 1, 2], [0, 2, 3], [0, 3, 1]];
        assert!(is_one_disk_fan(0, &fan));
        // Two cycles meeting at 0 (a pinch).
        let pinch = [
            [0, 1, 2],
            [0, 2, 3],
            [0, 3, 1],
            [0, 4, 5],
            [0, 5, 6],
            [0, 6, 4],
        ];
        assert!(!is_one_disk_fan(0, &pinch));
        // An open fan (a boundary).
        assert!(!is_one_disk_fan(0, &fan[..2]));
        // A face repeated.
        assert!(!is_one_disk_fan(0, &[[0, 1, 2], [0, 1, 2], [0, 2, 1]]));
    }
}
