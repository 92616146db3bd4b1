//! Orientation of estimated normals: toward a sensor (a viewpoint, a direction, or one sensor
//! position per point) or, without a sensor, by propagation along a minimum spanning tree of the
//! neighbour graph with cost 1 − |nᵢ·nⱼ| (Hoppe et al.), one tree per connected component,
//! each seeded at its highest point whose normal is made to point up (+z).
//!
//! This module flips signs only; it never changes a normal's direction otherwise, and does no
//! neighbour search (it takes the graph from `estimate.rs`).
//!
//! # References
//! Hugues Hoppe, Tony DeRose, Tom Duchamp, John McDonald, Werner Stuetzle, "Surface
//! reconstruction from unorganized points", SIGGRAPH 1992, section 3.3.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::DVec3;

use super::estimate::Neighbourhoods;

/// Where orientation comes from.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Orientation {
    /// Leave the canonical sign of the estimate.
    None,
    /// Face this sensor position.
    Viewpoint(DVec3),
    /// Face this direction (a sensor infinitely far along it: `n · d ≥ 0`).
    Direction(DVec3),
    /// Face each point's own sensor position (`PointHints::sensors`; in files, the properties
    /// named by `SENSOR_PREFIXES`).
    Sensors,
    /// Propagate over the minimum spanning tree (Hoppe et al. 1992).
    #[default]
    Mst,
}

/// How normals were oriented, in words (for messages).
impl std::fmt::Display for Orientation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Orientation::Mst => write!(f, "oriented by MST propagation"),
            Orientation::Viewpoint(v) => write!(f, "facing the viewpoint {},{},{}", v.x, v.y, v.z),
            Orientation::Direction(d) => write!(f, "facing {},{},{}", d.x, d.y, d.z),
            Orientation::Sensors => write!(f, "facing each point's sensor"),
            Orientation::None => write!(f, "not oriented"),
        }
    }
}

/// Prefixes of the per-point sensor position properties recognised in files, each followed
/// by `x`, `y`, `z`: `sensor_x/y/z`, PCL's `vp_x/y/z` (`PointWithViewpoint`),
/// `viewpoint_x/y/z`.
pub const SENSOR_PREFIXES: [&str; 3] = ["sensor_", "vp_", "viewpoint_"];

/// The indices (among `names`, e.g. a schema's extras) of a per-point sensor position: the
/// first prefix of `SENSOR_PREFIXES` for which all three of `x`, `y`, `z` are present.
pub fn sensor_columns<'a>(names: impl Iterator<Item = &'a str> + Clone) -> Option<[usize; 3]> {
    SENSOR_PREFIXES.iter().find_map(|prefix| {
        let find = |axis: &str| {
            names
                .clone()
                .position(|name| name.strip_prefix(prefix) == Some(axis))
        };
        Some([find("x")?, find("y")?, find("z")?])
    })
}

/// Flips each normal to face `viewpoint`: afterwards `n · (viewpoint − p) ≥ 0`.
pub fn orient_toward_viewpoint(positions: &[DVec3], normals: &mut [DVec3], viewpoint: DVec3) {
    for (p, n) in positions.iter().zip(normals.iter_mut()) {
        if n.dot(viewpoint - *p) < 0.0 {
            *n = -*n;
        }
    }
}

/// Flips each normal to face its own sensor position.
pub fn orient_toward_sensors(positions: &[DVec3], normals: &mut [DVec3], sensors: &[DVec3]) {
    for ((p, n), s) in positions.iter().zip(normals.iter_mut()).zip(sensors) {
        if n.dot(*s - *p) < 0.0 {
            *n = -*n;
        }
    }
}

/// Flips each normal so that `n · direction ≥ 0`.
pub fn orient_along(normals: &mut [DVec3], direction: DVec3) {
    for n in normals.iter_mut() {
        if n.dot(direction) < 0.0 {
            *n = -*n;
        }
    }
}

/// The result of MST propagation: a component id per point (0-based, in order of each
/// component's seed) and the number of components.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Components {
    /// Component of each point.
    pub of: Vec<u32>,
    /// The seed (highest point) of each component.
    pub seeds: Vec<u32>,
}

impl Components {
    /// Number of connected components.
    pub fn count(&self) -> usize {
        self.seeds.len()
    }
}

/// Orients `normals` consistently by Hoppe's propagation over the symmetrised neighbour graph
/// `graph`. Each connected component is seeded at its point of largest z (ties: largest y,
/// x, then lowest index), whose normal is flipped to have `n.z ≥ 0`; Prim's algorithm then
/// grows the minimum spanning tree of cost 1 − |nᵢ·nⱼ| and each point added takes the sign
/// that agrees with its tree parent. Deterministic.
pub fn orient_mst(
    positions: &[DVec3],
    normals: &mut [DVec3],
    graph: &Neighbourhoods,
) -> Components {
    let n = positions.len().min(normals.len()).min(graph.len());
    let adjacency = symmetric_adjacency(graph, n);
    let order = seed_order(positions, n);
    let mut components = Components {
        of: vec![u32::MAX; n],
        seeds: Vec::new(),
    };
    let mut heap: BinaryHeap<Reverse<(u64, u32, u32)>> = BinaryHeap::new();
    for seed in order {
        if components.of[seed as usize] != u32::MAX {
            continue;
        }
        let id = components.seeds.len() as u32;
        components.seeds.push(seed);
        if normals[seed as usize].z < 0.0 {
            normals[seed as usize] = -normals[seed as usize];
        }
        components.of[seed as usize] = id;
        push_edges(&adjacency, normals, seed, &components.of, &mut heap);
        while let Some(Reverse((_, to, from))) = heap.pop() {
            if components.of[to as usize] != u32::MAX {
                continue;
            }
            components.of[to as usize] = id;
            if normals[to as usize].dot(normals[from as usize]) < 0.0 {
                normals[to as usize] = -normals[to as usize];
            }
            push_edges(&adjacency, normals, to, &components.of, &mut heap);
        }
    }
    components
}

/// Points sorted from highest to lowest: the candidates for component seeds.
fn seed_order(positions: &[DVec3], n: usize) -> Vec<u32> {
    let mut order: Vec<u32> = (0..n as u32).collect();
    order.sort_by(|&a, &b| {
        let (pa, pb) = (positions[a as usize], positions[b as usize]);
        pb.z.total_cmp(&pa.z)
            .then(pb.y.total_cmp(&pa.y))
            .then(pb.x.total_cmp(&pa.x))
            .then(a.cmp(&b))
    });
    order
}

/// Pushes the edges from `from` to unvisited neighbours, keyed by cost (as ordered bits) then
/// target index, so ties pop in a fixed order.
fn push_edges(
    adjacency: &Adjacency,
    normals: &[DVec3],
    from: u32,
    visited: &[u32],
    heap: &mut BinaryHeap<Reverse<(u64, u32, u32)>>,
) {
    let nf = normals[from as usize];
    for &to in adjacency.of(from as usize) {
        if visited[to as usize] == u32::MAX {
            let cost = (1.0 - nf.dot(normals[to as usize]).abs()).max(0.0);
            heap.push(Reverse((cost.to_bits(), to, from)));
        }
    }
}

/// The neighbour graph made symmetric (i ~ j when either lists the other), without self loops.
struct Adjacency {
    offsets: Vec<usize>,
    indices: Vec<u32>,
}

impl Adjacency {
    fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }
}

fn symmetric_adjacency(graph: &Neighbourhoods, n: usize) -> Adjacency {
    let mut degree = vec![0usize; n];
    let mut edges = 0usize;
    for i in 0..n {
        for &j in graph.of(i) {
            if (j as usize) < n && j as usize != i {
                degree[i] += 1;
                degree[j as usize] += 1;
                edges += 2;
            }
        }
    }
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0);
    for d in &degree {
        offsets.push(offsets.last().copied().unwrap_or(0) + d);
    }
    let mut fill = offsets.clone();
    let mut indices = vec![0u32; edges];
    for i in 0..n {
        for &j in graph.of(i) {
            if (j as usize) < n && j as usize != i {
                indices[fill[i]] = j;
                fill[i] += 1;
                indices[fill[j as usize]] = i as u32;
                fill[j as usize] += 1;
            }
        }
    }
    for i in 0..n {
        let row = &mut indices[offsets[i]..offsets[i + 1]];
        row.sort_unstable();
    }
    Adjacency { offsets, indices }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::normals::estimate::{neighbourhoods, NormalParams};

    #[test]
    fn viewpoint_and_direction_flip_toward_the_sensor() {
        let positions = [DVec3::ZERO, DVec3::X];
        let mut normals = [DVec3::Z, -DVec3::Z];
        orient_toward_viewpoint(&positions, &mut normals, DVec3::new(0.0, 0.0, -5.0));
        assert_eq!(normals, [-DVec3::Z, -DVec3::Z]);
        orient_along(&mut normals, DVec3::Z);
        assert_eq!(normals, [DVec3::Z, DVec3::Z]);
        orient_toward_sensors(&positions, &mut normals, &[DVec3::NEG_Z, DVec3::Z]);
        assert_eq!(normals, [-DVec3::Z, DVec3::Z]);
    }

    #[test]
    fn mst_makes_a_plane_with_random_signs_consistent_and_counts_components() {
        let mut rng = crate::sample::Rng::new(11);
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        for offset in [0.0, 100.0] {
            for i in 0..20 {
                for j in 0..20 {
                    positions.push(DVec3::new(offset + i as f64, j as f64, 0.01 * i as f64));
                    let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                    normals.push(DVec3::Z * sign);
                }
            }
        }
        let graph =
            neighbourhoods(&positions, &NormalParams { k: 8, radius: None }).expect("valid");
        let components = orient_mst(&positions, &mut normals, &graph);
        assert_eq!(components.count(), 2);
        assert!(normals.iter().all(|n| *n == DVec3::Z));
        assert_eq!(components.of[0], components.of[399]);
        assert_ne!(components.of[0], components.of[400]);
    }
}
