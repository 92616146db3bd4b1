//! Tests of the matrix-free relaxation and of the constraint sums it shares with
//! `system`: brute-force sums over every pair of nodes, and sweeps against assembled rows.

use glam::DVec3;

use crate::octree::build::{write_store, Frame};
use crate::octree::OctreeStore;
use crate::poisson::multigrid::{self, Blocks};
use crate::poisson::system::{self, Precision, RowLayout};
use crate::poisson::{PoissonParams, PoissonSolver, Scratch, TreeInput};

/// A solver (hierarchy, splat, constraints) over the octree of `sphere(points)` at `depth`.
fn sphere_solver(points: usize, depth: u8, params: &PoissonParams) -> PoissonSolver {
    let dir = tempfile::tempdir().expect("temp dir");
    write_store(dir.path(), &sphere(points), depth, &Frame::identity()).expect("store");
    let store = OctreeStore::open(dir.path()).expect("opens");
    let input = TreeInput::from_store(&store);
    PoissonSolver::new(&input, params).expect("solver")
}

/// Points on a sphere of radius 0.3 with outward normals (a fixed spiral, no RNG).
fn sphere(n: usize) -> Vec<(DVec3, DVec3, u16)> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * i as f64;
            let d = DVec3::new(r * t.cos(), r * t.sin(), z);
            (DVec3::splat(0.5) + 0.3 * d, d, 0)
        })
        .collect()
}

/// The divergence constraints (same-depth and parent-depth parts by dense block grids,
/// the rest by windows) equal a brute-force sum of `−v_q · ∫ B_q ∇B_n` over every pair of
/// field and constraint nodes, at every level (with a few more samples per node than the
/// default asks for, so that the sphere's samples splat across two depths).
#[test]
fn divergence_constraints_match_a_brute_force_sum_over_all_node_pairs() {
    let params = PoissonParams {
        samples_per_node: 4.0,
        ..PoissonParams::default()
    };
    let levels = divergence_against_brute_force(5, &params);
    assert!(
        levels.len() >= 2,
        "the field spans several depths: {levels:?}"
    );
}

/// As above with the field splatted coarse (many samples per node), so that levels
/// pull from fields four and more depths above them: through the dense grid of vectors.
#[test]
fn divergence_from_far_coarse_fields_matches_a_brute_force_sum() {
    let params = PoissonParams {
        samples_per_node: 150.0,
        ..PoissonParams::default()
    };
    let levels = divergence_against_brute_force(6, &params);
    assert!(
        levels.first().is_some_and(|&e| e <= 2),
        "a field four depths above the finest: {levels:?}"
    );
}

/// As the first, with Dirichlet faces (the mirrored functions change sign): the coarse
/// levels' functions reach the faces, so their pairings restrict through the mirrors.
#[test]
fn divergence_with_dirichlet_faces_matches_a_brute_force_sum() {
    let params = PoissonParams {
        boundary: crate::poisson::Boundary::Dirichlet,
        ..PoissonParams::default()
    };
    let levels = divergence_against_brute_force(5, &params);
    assert!(
        levels.len() >= 2,
        "the field spans several depths: {levels:?}"
    );
}

/// Checks every level's constraints against the brute-force sum; returns the depths
/// that have field.
fn divergence_against_brute_force(depth: u8, params: &PoissonParams) -> Vec<u8> {
    let solver = sphere_solver(2500, depth, params);
    let tree = &solver.tree;
    let fields: Vec<(u8, [u32; 3], [f64; 3])> = (0..=tree.depth())
        .flat_map(|e| {
            let level = tree.level(e);
            solver.splat.field[usize::from(e)]
                .iter()
                .enumerate()
                .filter(|(_, v)| **v != [0.0; 3])
                .map(move |(q, v)| (e, level.coords[q], *v))
                .collect::<Vec<_>>()
        })
        .collect();
    let levels_with_field = fields
        .iter()
        .map(|f| f.0)
        .collect::<std::collections::BTreeSet<_>>();
    // Per level, the largest difference and the largest sum of the terms' sizes. The far
    // levels' constraints are restricted from finer pairings, whose sizes bound their
    // rounding: on a closed surface the terms cancel at the coarse levels (the Neumann
    // depth-0 function is constant, its constraint zero), so each level is held to the
    // largest size at it and below it.
    let mut errors = Vec::new();
    for d in 0..=tree.depth() {
        let level = tree.level(d);
        let b = &solver.constraints[usize::from(d)];
        let mut size = 0.0f64;
        let mut worst = 0.0f64;
        for (n, &cn) in level.coords.iter().enumerate() {
            let (mut reference, mut magnitude) = (0.0, 0.0f64);
            for &(e, cq, v) in &fields {
                let g = solver.elements.value_gradient_pairing(e, cq, d, cn);
                let term = v[0] * g[0] + v[1] * g[1] + v[2] * g[2];
                reference -= term;
                magnitude += term.abs();
            }
            size = size.max(magnitude);
            worst = worst.max((reference - b[n]).abs());
        }
        assert!(size > 0.0 || d == 0, "level {d} has constraints");
        errors.push((d, worst, size));
    }
    let mut scale = 0.0f64;
    for &(d, worst, size) in errors.iter().rev() {
        scale = scale.max(size);
        assert!(
            worst <= 1e-12 * scale,
            "level {d}: off by {worst} (terms up to {size}, finer levels' up to {scale})"
        );
    }
    levels_with_field.into_iter().collect()
}

/// Fixed pseudo-random coefficients in `[−½, ½)` on every level (`salt` varies them).
fn random_coefficients(
    tree: &crate::poisson::Hierarchy,
    scratch: &Scratch,
    salt: u64,
) -> Vec<crate::poisson::scratch::MappedVec<f64>> {
    (0..=tree.depth())
        .map(|d| {
            let mut x = scratch.zeroed(tree.len(d), "coefficients").expect("zeroed");
            for (i, v) in x.iter_mut().enumerate() {
                let h = (i as u64 + salt).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ u64::from(d);
                *v = (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            }
            x
        })
        .collect()
}

/// The correction of a level's constraints for the coarser levels' coefficients (the
/// depths right above by dense block grids, the rest by windows) equals a brute-force sum
/// of `x_q ∫ ∇B_n·∇B_q` over every pair of nodes, at every level.
#[test]
fn coarser_correction_matches_a_brute_force_sum_over_all_node_pairs() {
    let solver = sphere_solver(2500, 5, &PoissonParams::default());
    let tree = &solver.tree;
    let scratch = Scratch::in_memory();
    let solution = random_coefficients(tree, &scratch, 1);
    for d in 1..=tree.depth() {
        let rings = system::sample_rings(tree, &solver.elements, &solver.screen, d, &scratch)
            .expect("rings");
        let mut rhs = vec![0.0; tree.len(d)];
        system::correct_for_coarser(
            tree,
            &solver.elements,
            &solver.screen,
            &rings,
            0.0,
            d,
            &solution,
            &mut rhs,
        );
        let level = tree.level(d);
        let (mut scale, mut worst) = (0.0f64, 0.0f64);
        for (n, &cn) in level.coords.iter().enumerate() {
            let mut reference = 0.0;
            for c in 0..d {
                let coarse = tree.level(c);
                for (q, &cq) in coarse.coords.iter().enumerate() {
                    reference -=
                        solution[usize::from(c)][q] * solver.elements.stiffness(d, cn, c, cq);
                }
            }
            scale = scale.max(reference.abs());
            worst = worst.max((reference - rhs[n]).abs());
        }
        assert!(scale > 0.0, "level {d} is coupled to the coarser ones");
        assert!(
            worst <= 1e-12 * scale,
            "level {d}: off by {worst} (scale {scale})"
        );
    }
}

/// The coarser levels' χ at every screening sample is the same read through the dense
/// grid of the levels above (as the correction does) as summed level by level.
#[test]
fn coarser_values_through_the_dense_grid_match_level_by_level_sums() {
    use crate::poisson::prolong::{DenseCoarse, MAX_DENSE_DEPTH};
    let solver = sphere_solver(2500, 6, &PoissonParams::default());
    let tree = &solver.tree;
    let scratch = Scratch::in_memory();
    let solution = random_coefficients(tree, &scratch, 7);
    let mut compared = 0;
    for d in 2..=tree.depth() {
        for top in 0..d.min(MAX_DENSE_DEPTH + 1) {
            let basis = solver.elements.basis();
            let grid = DenseCoarse::new(tree, basis, &solution, top).expect("nested basis");
            for s in solver.screen.samples[usize::from(d)].iter() {
                let (node, p) = (s.node, s.position);
                let by_levels =
                    system::coarser_value(tree, &solver.elements, &solution, None, d, node, p);
                let by_grid = system::coarser_value(
                    tree,
                    &solver.elements,
                    &solution,
                    Some(&grid),
                    d,
                    node,
                    p,
                );
                assert!(
                    (by_levels - by_grid).abs() <= 1e-12 * (1.0 + by_levels.abs()),
                    "depth {d}, grid at {top}: {by_levels} vs {by_grid}"
                );
                compared += 1;
            }
        }
    }
    assert!(compared > 1000, "only {compared} samples compared");
}

/// The matrix-free sweeps give what sweeps over the assembled rows (f64) give, in the
/// same block order, on every Gauss–Seidel level, with and without screening; so the
/// stencil, the boundary windows, the halo grids and the running sample values are right.
#[test]
fn matrix_free_sweeps_match_sweeps_over_assembled_rows() {
    let dir = tempfile::tempdir().expect("temp dir");
    write_store(dir.path(), &sphere(6000), 6, &Frame::identity()).expect("store");
    let store = OctreeStore::open(dir.path()).expect("opens");
    let input = TreeInput::from_store(&store);
    let files = tempfile::tempdir().expect("scratch dir");
    for point_weight in [0.0, 4.0] {
        let params = PoissonParams {
            point_weight,
            ..PoissonParams::default()
        };
        // With screening, every array in scratch files (threshold 0).
        let scratch = if point_weight > 0.0 {
            Scratch::files(files.path(), 0).expect("scratch")
        } else {
            Scratch::in_memory()
        };
        let solver = PoissonSolver::new_in(&input, &params, scratch.clone()).expect("solver");
        for d in 2..=6u8 {
            let alpha = solver.alpha(d);
            let rings =
                system::sample_rings(&solver.tree, &solver.elements, &solver.screen, d, &scratch)
                    .expect("rings");
            let rows = system::assemble(
                &solver.tree,
                &solver.elements,
                &solver.screen,
                &rings,
                alpha,
                d,
                RowLayout {
                    scratch: None,
                    precision: Precision::Double,
                },
            )
            .expect("rows");
            let b = &solver.constraints[usize::from(d)];
            let op = super::LevelOperator::new(
                &solver.tree,
                &solver.elements,
                d,
                alpha,
                &solver.screen.samples[usize::from(d)],
                &solver.screen.index_of[usize::from(d)],
                &rings,
            );
            let mut free = vec![0.0; b.len()];
            let chi = op.gauss_seidel(b, &mut free, 3, &scratch).expect("sweeps");
            let blocks = Blocks::new(&solver.tree.level(d).coords, d, &rows);
            let mut stored = vec![0.0; b.len()];
            multigrid::gauss_seidel(&rows, b, &mut stored, &blocks, 3);
            let scale = stored.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(scale > 0.0, "level {d} has a non-trivial solution");
            let diff = free
                .iter()
                .zip(&stored)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(
                diff <= 1e-9 * scale,
                "level {d}, α {point_weight}: matrix-free differs by {diff} (scale {scale})"
            );
            // Sweeps fused into walks of any length give the same bits, and the fused
            // residual is the stand-alone one.
            for group in [1, 2, 3, 8] {
                let mut fused = vec![0.0; b.len()];
                let (_, residual) = op
                    .relax_in_walks(b, &mut fused, 3, true, group, &scratch)
                    .expect("fused sweeps");
                let same = fused
                    .iter()
                    .zip(&free)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "level {d}: walks of {group} sweeps change x");
                let alone = op.residual_norm(b, &free, &chi);
                assert_eq!(
                    residual.map(f64::to_bits),
                    Some(alone.to_bits()),
                    "level {d}"
                );
                // The same walks over the arrays copied in walk order: the same
                // coefficients, sample values and residual, from zero and from the result.
                for start in [vec![0.0; b.len()], free.clone()] {
                    let (mut plain, mut copied) = (start.clone(), start);
                    let (chi_plain, r_plain) = op
                        .relax_in_walks(b, &mut plain, 2, true, group, &scratch)
                        .expect("sweeps");
                    let (chi_copied, r_copied) = op
                        .relax_row_major(b, &mut copied, 2, true, group, &scratch)
                        .expect("row-major sweeps");
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&plain), bits(&copied), "level {d}, walks of {group}");
                    assert_eq!(
                        bits(&chi_plain),
                        bits(&chi_copied),
                        "level {d}: sample values"
                    );
                    assert_eq!(r_plain.map(f64::to_bits), r_copied.map(f64::to_bits));
                }
            }
            let r_free = op.residual_norm(b, &free, &chi);
            let r_stored = multigrid::residual_norm(&rows, &stored, b);
            assert!(
                (r_free - r_stored).abs() <= 1e-6 * r_stored.max(1e-300),
                "level {d}: residual {r_free} vs {r_stored}"
            );
        }
    }
}

/// The sweep's wavefront order over a sparse set of blocks: each block once, each phase one
/// colour on one row, and every pair of neighbouring blocks in colour order (what makes the
/// result that of the colour-by-colour sweep).
#[test]
fn wavefront_relaxes_each_block_once_after_its_lower_coloured_neighbours() {
    use super::{wavefront, Block};
    let rows = 8i64;
    let side = 4i64;
    // A sparse level: some blocks hold no node.
    let mut state = 99u64;
    let colours = coloured_blocks([rows; 3], side, || lcg(&mut state) % 3 != 0);
    let schedule = wavefront(&colours, rows as usize);
    let cell = |b: &Block| b.origin.map(|v| v / side);
    let colour = |b: &Block| {
        let c = cell(b);
        ((c[0] & 1) | (c[1] & 1) << 1 | (c[2] & 1) << 2) as usize
    };
    let mut phase_of = std::collections::HashMap::new();
    for (p, phase) in schedule.iter().enumerate() {
        assert!(!phase.is_empty());
        for b in phase {
            assert_eq!(colour(b), colour(&phase[0]), "one colour per phase");
            assert_eq!(cell(b)[2], cell(&phase[0])[2], "one row per phase");
            assert!(phase_of.insert(cell(b), p).is_none(), "block twice");
        }
    }
    let all: Vec<&Block> = colours.iter().flatten().collect();
    assert_eq!(phase_of.len(), all.len(), "every block relaxed");
    for a in &all {
        for b in &all {
            let (ca, cb) = (cell(a), cell(b));
            let near = (0..3).all(|k| (ca[k] - cb[k]).abs() <= 1) && ca != cb;
            if near && colour(a) < colour(b) {
                assert!(
                    phase_of[&ca] < phase_of[&cb],
                    "block {ca:?} (colour {}) must come before {cb:?} (colour {})",
                    colour(a),
                    colour(b)
                );
            }
        }
    }
}

/// Fused passes (`fused_order`): every block once per pass, and for every pair of blocks
/// that are neighbours or the same block, their (pass, colour) visits in lexicographic
/// order, which is what makes the fused walk equal to the passes one after the other.
#[test]
fn fused_passes_keep_every_neighbour_pair_in_pass_then_colour_order() {
    use super::{fused_order, wavefront_steps, Block};
    let rows = 8i64;
    let side = 4i64;
    let mut state = 7u64;
    let colours = coloured_blocks([rows; 3], side, || lcg(&mut state) % 4 != 0);
    let all: Vec<Block> = colours.iter().flatten().copied().collect();
    let steps = wavefront_steps(&colours, rows as usize);
    let cell = |b: &Block| b.origin.map(|v| v / side);
    let colour = |c: [i64; 3]| ((c[0] & 1) | (c[1] & 1) << 1 | (c[2] & 1) << 2) as usize;
    for passes in [1usize, 2, 3, 5] {
        let mut at = std::collections::HashMap::new();
        for (position, (pass, phase)) in fused_order(&steps, passes).into_iter().enumerate() {
            for b in phase {
                assert!(
                    at.insert((pass, cell(b)), position).is_none(),
                    "block twice"
                );
            }
        }
        assert_eq!(at.len(), passes * all.len(), "every block in every pass");
        for a in &all {
            for b in &all {
                let (ca, cb) = (cell(a), cell(b));
                if !(0..3).all(|k| (ca[k] - cb[k]).abs() <= 1) {
                    continue;
                }
                for p in 0..passes {
                    for q in 0..passes {
                        if (p, colour(ca)) < (q, colour(cb)) {
                            assert!(
                                at[&(p, ca)] < at[&(q, cb)],
                                "{passes} passes: {ca:?} in pass {p} must come before {cb:?} in pass {q}"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Fused passes stay in a window along z: no pass lags more than about two rows per pass
/// behind the furthest row reached, so out of core the walk reads each row about once
/// instead of once per pass (passes one after the other would go back to row 0).
#[test]
fn fused_passes_walk_the_level_once_in_a_bounded_window() {
    use super::{fused_order, wavefront_steps};
    let (rows, across, side) = (40i64, 4i64, 4i64);
    let colours = coloured_blocks([across, across, rows], side, || true);
    let steps = wavefront_steps(&colours, rows as usize);
    for passes in [1usize, 2, 3, 5, 8] {
        let mut furthest = 0;
        for (_, phase) in fused_order(&steps, passes) {
            let row = phase[0].origin[2] / side;
            furthest = furthest.max(row);
            assert!(
                furthest - row <= 2 * passes as i64 + 1,
                "{passes} passes: row {row} visited after row {furthest}"
            );
        }
        assert_eq!(furthest, rows - 1);
    }
}

/// The next value (its high bits) of a linear congruential sequence.
fn lcg(state: &mut u64) -> u64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    *state >> 33
}

/// One one-node block per cell of a `dims` grid of blocks `side` cells a side (x fastest),
/// kept where `keep()` says so, by colour (the parity of the block's coordinates).
fn coloured_blocks(
    dims: [i64; 3],
    side: i64,
    mut keep: impl FnMut() -> bool,
) -> Vec<Vec<super::Block>> {
    let mut colours = vec![Vec::new(); 8];
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                if !keep() {
                    continue;
                }
                let c = ((x & 1) | (y & 1) << 1 | (z & 1) << 2) as usize;
                let first = colours.iter().map(Vec::len).sum::<usize>();
                colours[c].push(super::Block {
                    first,
                    end: first + 1,
                    origin: [x * side, y * side, z * side],
                    side,
                    rank: first,
                });
            }
        }
    }
    colours
}

/// What keeps the out-of-core relaxation sequential: over the copies `RowMajorLevel` makes,
/// every pass of a fused walk visits the blocks front to back (increasing node and sample
/// ranges), and the passes in flight stay within a few rows of each other; over the
/// level's key order the same walk jumps back and forth. A change that sent the walks back
/// to key order (to random access out of core) fails here.
#[test]
fn walks_over_the_row_major_copies_read_them_front_to_back() {
    let params = PoissonParams::default();
    let solver = sphere_solver(20_000, 7, &params);
    let d = 7u8;
    let scratch = Scratch::in_memory();
    let rings = system::sample_rings(&solver.tree, &solver.elements, &solver.screen, d, &scratch)
        .expect("rings");
    let op = super::LevelOperator::new(
        &solver.tree,
        &solver.elements,
        d,
        solver.alpha(d),
        &solver.screen.samples[usize::from(d)],
        &solver.screen.index_of[usize::from(d)],
        &rings,
    );
    let n = solver.tree.len(d);
    let zeros = vec![0.0; n];
    let chi = vec![0.0; op.samples.len()];
    let copies = super::RowMajorLevel::new(&op, &zeros, &zeros, &chi, &scratch).expect("copies");
    let rows = copies.blocks.steps.len();
    assert!(rows >= 4, "the level has {rows} steps along z");
    // Whether each pass's blocks come in increasing node order.
    let in_order = |blocks: &super::LevelBlocks, passes: usize| {
        let mut last = vec![0usize; passes];
        blocks.fused(passes).iter().all(|&(pass, phase)| {
            phase.iter().all(|b| {
                let ok = b.first >= last[pass];
                last[pass] = b.end;
                ok
            })
        })
    };
    for passes in 1..=4 {
        assert!(
            in_order(&copies.blocks, passes),
            "{passes} passes over the copies"
        );
        // Passes in flight: when pass p starts a block, pass 0 is at most 2p + 3 rows
        // ahead (two rows per step, one step per pass, and the step being done).
        let row_of = |b: &super::Block| (b.origin[2] / b.side) as usize;
        let mut ahead = 0usize;
        for &(pass, phase) in &copies.blocks.fused(passes) {
            for b in phase {
                if pass == 0 {
                    ahead = ahead.max(row_of(b));
                } else {
                    assert!(ahead <= row_of(b) + 2 * pass + 3, "pass {pass} lags");
                }
            }
        }
        assert!(
            !in_order(&op.blocks, passes),
            "key order is the walk order here"
        );
    }
    // The copies hold every node and sample once.
    let moved: usize = copies.moves.iter().map(|m| m.nodes).sum();
    let samples: usize = copies.moves.iter().map(|m| m.samples).sum();
    assert_eq!((moved, samples), (n, op.samples.len()));
    // A slab task's region (relaxed z-cells, measured z-cells) over the copies: the same
    // coefficients and residual as over the level's arrays.
    let b = &solver.constraints[usize::from(d)];
    let slab = super::LevelOperator::new(
        &solver.tree,
        &solver.elements,
        d,
        solver.alpha(d),
        &solver.screen.samples[usize::from(d)],
        &solver.screen.index_of[usize::from(d)],
        &rings,
    )
    .within_z(40, 90)
    .measuring_z(48, 80);
    let (mut plain, mut copied) = (vec![0.0; n], vec![0.0; n]);
    let (_, r_plain) = slab
        .relax_in_walks(b, &mut plain, 3, true, 2, &scratch)
        .expect("sweeps");
    let (_, r_copied) = slab
        .relax_row_major(b, &mut copied, 3, true, 2, &scratch)
        .expect("row-major sweeps");
    assert!(plain.iter().any(|&v| v != 0.0) && plain.contains(&0.0));
    let same = plain
        .iter()
        .zip(&copied)
        .all(|(a, b)| a.to_bits() == b.to_bits());
    assert!(same, "a slab's region relaxed over the copies differs");
    assert_eq!(r_plain.map(f64::to_bits), r_copied.map(f64::to_bits));
}
