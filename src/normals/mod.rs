//! Normals for clouds that have none: estimation by local plane fits, orientation toward a
//! sensor or by minimum-spanning-tree propagation, an out-of-core driver that runs chunk by
//! chunk with a halo and makes the orientation consistent across chunks, and range scans
//! registered by a `.conf` file.
//!
//! `mod.rs` only re-exports and offers the in-memory entry points: `estimate_oriented`,
//! `estimate_oriented_with` (per-point sensors, directions to keep) and `reorient` (keep the
//! input's directions, re-decide their signs); `file.rs` a point file's normals written to a
//! point file, in memory or out of core by the budget (`estimate_file`, what the
//! `normals` verb runs). The neighbour search lives in `grid.rs` (with
//! the kd-tree of `kdtree.rs` for the points it cannot answer), the plane fits in `fit.rs`,
//! the neighbour graph and the unoriented normals in `estimate.rs`, orientation in
//! `orient.rs`, the out-of-core driver in `chunked.rs`, range scans in `scans.rs`.
//!
//! For the pipeline (`ingest`, `reconstruct`): `pipeline::prepare_inputs` gives every input
//! without normals a companion cloud with estimated normals in the job directory, within the
//! memory budget, and ingest reads that instead. Range scans with a `.conf` go through
//! `scans::estimate_scans` into any sink the same way.
//!
//! # References
//! Hugues Hoppe, Tony DeRose, Tom Duchamp, John McDonald, Werner Stuetzle, "Surface
//! reconstruction from unorganized points", SIGGRAPH 1992.

pub(crate) mod chunked;
pub(crate) mod estimate;
mod file;
pub(crate) mod fit;
mod grid;
pub(crate) mod kdtree;
pub(crate) mod orient;
pub(crate) mod pipeline;
pub(crate) mod scans;

use glam::DVec3;

use crate::error::{Error, Result};

pub use chunked::{
    bytes_per_point, estimate_chunked, estimate_to_file, output_schema, ChunkStats, ChunkedParams,
};
pub use estimate::{
    estimate_from, estimate_normals, neighbourhoods, Estimate, Neighbourhoods, NormalParams,
    DEFAULT_K,
};
pub use file::{estimate_file, estimate_scans_file, FileOptions, FileReport};
pub use fit::{plane_fit, symmetric_eigen3};
pub use kdtree::PointTree;
pub use orient::{
    orient_along, orient_mst, orient_toward_sensors, orient_toward_viewpoint, sensor_columns,
    Orientation, SENSOR_PREFIXES,
};
pub use pipeline::{
    file_viewpoint, prepare_inputs, prepare_inputs_task, sensor_for, Estimated, NormalsMode,
    PrepareOptions,
};
pub use scans::{estimate_scans, read_conf, read_positions, scan_schema, ScanEntry, ScanSet};

/// Per-point data that orientation may use besides the positions, in the positions' order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointHints<'a> {
    /// Directions to keep (`--normals reorient`): each point keeps its direction and only its
    /// sign is decided. A zero or non-finite direction is replaced by the estimated normal.
    pub directions: Option<&'a [DVec3]>,
    /// The sensor position of each point, for `Orientation::Sensors`.
    pub sensors: Option<&'a [DVec3]>,
}

/// Estimates normals for `positions` and orients them, all in memory.
///
/// # Errors
/// As `NormalParams::validate` and `kdtree::check_positions` (non-finite coordinates, too
/// many points).
pub fn estimate_oriented(
    positions: &[DVec3],
    params: &NormalParams,
    orientation: &Orientation,
) -> Result<Estimate> {
    Ok(fit_and_orient(positions, PointHints::default(), params, orientation)?.estimate)
}

/// Estimates normals for `positions` and orients them with the help of `hints` (directions to
/// keep, per-point sensors), all in memory.
///
/// # Errors
/// As `estimate_oriented`, plus `Error::InvalidArgument` when a hint column's length differs
/// from the number of points or `Orientation::Sensors` is asked without sensor positions.
pub fn estimate_oriented_with(
    positions: &[DVec3],
    hints: PointHints<'_>,
    params: &NormalParams,
    orientation: &Orientation,
) -> Result<Estimate> {
    Ok(fit_and_orient(positions, hints, params, orientation)?.estimate)
}

/// Keeps the directions of `normals` and re-decides their signs by `orientation` (a sensor
/// when known, else MST propagation): for clouds whose normals are unoriented or partly
/// flipped. The confidence is the plane fit's, as for estimated normals.
///
/// # Errors
/// As `estimate_oriented_with`.
pub fn reorient(
    positions: &[DVec3],
    normals: &[DVec3],
    params: &NormalParams,
    orientation: &Orientation,
) -> Result<Estimate> {
    let hints = PointHints {
        directions: Some(normals),
        sensors: None,
    };
    estimate_oriented_with(positions, hints, params, orientation)
}

/// What the in-memory and the chunked paths compute, in the input's order.
pub(crate) struct Fitted {
    pub estimate: Estimate,
    /// How far each neighbour search reached (see `Neighbourhoods::reach`).
    pub reach: Vec<f64>,
    /// MST component of each point (all 0 for other orientations).
    pub components: Vec<u32>,
}

/// Checks that each hint column has one entry per point.
fn check_hints(n: usize, hints: &PointHints<'_>, orientation: &Orientation) -> Result<()> {
    for (name, column) in [("directions", hints.directions), ("sensors", hints.sensors)] {
        if let Some(column) = column {
            if column.len() != n {
                return Err(Error::InvalidArgument(format!(
                    "{} {name} for {n} points",
                    column.len()
                )));
            }
        }
    }
    if *orientation == Orientation::Sensors && hints.sensors.is_none() {
        return Err(Error::InvalidArgument(
            "orientation toward per-point sensors, but the cloud has no sensor positions \
             (properties sensor_x/y/z, vp_x/y/z or viewpoint_x/y/z)"
                .into(),
        ));
    }
    Ok(())
}

/// Neighbours, plane fits and orientation. Orientations other than MST need no neighbour
/// graph: the grid search runs on the points as given (it orders them by cell itself) and
/// fits each plane as its neighbours are found. MST propagation runs on a Morton-ordered copy
/// of the points (so that neighbour lists and the heap are walked with cache locality), then
/// is put back in the input's order. Either way the normals and reaches are the same bits:
/// they depend only on the positions of the canonically ordered neighbours.
pub(crate) fn fit_and_orient(
    positions: &[DVec3],
    hints: PointHints<'_>,
    params: &NormalParams,
    orientation: &Orientation,
) -> Result<Fitted> {
    params.validate()?;
    kdtree::check_positions(positions)?;
    check_hints(positions.len(), &hints, orientation)?;
    if *orientation != Orientation::Mst {
        let (mut estimate, reach) = estimate::fits_and_reach(positions, params)?;
        if let Some(directions) = hints.directions {
            keep_directions(&mut estimate.normals, directions.iter().copied());
        }
        match orientation {
            Orientation::Viewpoint(v) => {
                orient_toward_viewpoint(positions, &mut estimate.normals, *v);
            }
            Orientation::Direction(d) => orient_along(&mut estimate.normals, *d),
            Orientation::Sensors => {
                let sensors = hints.sensors.unwrap_or(&[]);
                orient_toward_sensors(positions, &mut estimate.normals, sensors);
            }
            Orientation::None | Orientation::Mst => {}
        }
        return Ok(Fitted {
            estimate,
            reach,
            components: vec![0; positions.len()],
        });
    }
    let order = estimate::spatial_order(positions);
    let gather =
        |column: &[DVec3]| -> Vec<DVec3> { order.iter().map(|&i| column[i as usize]).collect() };
    let sorted = gather(positions);
    let (graph, mut fitted) = estimate::neighbourhoods_and_fits(&sorted, params)?;
    if let Some(directions) = hints.directions {
        keep_directions(
            &mut fitted.normals,
            order.iter().map(|&i| directions[i as usize]),
        );
    }
    let components = orient_mst(&sorted, &mut fitted.normals, &graph).of;
    let n = positions.len();
    let mut out = Fitted {
        estimate: Estimate {
            normals: vec![DVec3::Z; n],
            confidence: vec![0.0; n],
        },
        reach: vec![0.0; n],
        components: vec![0; n],
    };
    for (s, &i) in order.iter().enumerate() {
        let i = i as usize;
        out.estimate.normals[i] = fitted.normals[s];
        out.estimate.confidence[i] = fitted.confidence[s];
        out.reach[i] = graph.reach(s);
        out.components[i] = components[s];
    }
    Ok(out)
}

/// Replaces each normal by the kept direction given for it (`PointHints::directions`), in
/// canonical sign, unless that direction is zero or not finite.
fn keep_directions(normals: &mut [DVec3], directions: impl Iterator<Item = DVec3>) {
    for (n, d) in normals.iter_mut().zip(directions) {
        let length = d.length();
        if length.is_finite() && length > 0.0 {
            *n = fit::canonical_sign(d / length);
        }
    }
}
