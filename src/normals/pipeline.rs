//! Normals for the pipeline's inputs: before ingest, each input without normals (or every
//! input, when asked) gets a companion cloud with estimated (or reoriented) normals in
//! `JOB/normals/input-NNN.ply` (`input-NNN-reoriented.ply` for `reorient`), written by
//! write-then-rename, and ingest reads that instead.
//!
//! Each input is oriented toward its sensor when one is known, in this order: the viewpoint
//! given for it (`PrepareOptions::viewpoints`), per-point sensor positions in the file (the
//! properties of `orient::SENSOR_PREFIXES`), a PCD header's `VIEWPOINT` other than the default
//! origin; otherwise by MST propagation. `sensor_for` says which applies.
//!
//! A companion that exists is reused, so a rerun (or a resumed run) neither estimates again
//! nor changes what ingest sees; `--force` discards them (a companion made with other
//! options, e.g. another viewpoint, is reused too: force to redo it).

use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::core::PointSchema;
use crate::error::{Error, Result};
use crate::io::{self, pcd::PcdReader, Format};
use crate::normals::{estimate_to_file, sensor_columns, ChunkedParams, NormalParams, Orientation};

/// What to do with the inputs' normals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NormalsMode {
    /// Keep normals where an input has them, estimate them where it has none.
    #[default]
    Auto,
    /// Estimate (and orient) normals for every input, ignoring any it carries.
    Estimate,
    /// Use the inputs' normals; an input without them is refused by ingest.
    Keep,
    /// Keep the directions of the inputs' normals but re-decide their signs (sensor when
    /// known, else MST); inputs without normals are estimated as in `Auto`.
    Reorient,
}

/// Options of `prepare_inputs`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PrepareOptions {
    pub mode: NormalsMode,
    pub normals: NormalParams,
    /// Sensor positions: none, one for every input, or one per input in order.
    pub viewpoints: Vec<DVec3>,
    /// Memory budget of the estimator.
    pub memory: u64,
    /// Discard existing companions.
    pub force: bool,
}

/// An input that was given estimated normals.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimated {
    pub input: PathBuf,
    pub companion: PathBuf,
    /// False when the companion was already there from an earlier run.
    pub computed_now: bool,
    /// True when the input's directions were kept and only their signs decided.
    pub reoriented: bool,
    /// How the normals were oriented.
    pub orientation: Orientation,
}

/// Returns the paths ingest should read, estimating companions under `job/normals/` as
/// `options.mode` says. Names that are not files (`synthetic:...`) pass through unchanged.
///
/// # Errors
/// `Error::InvalidArgument` when the number of viewpoints is neither 0, 1 nor the number of
/// inputs; unreadable inputs (naming the file) and the estimator's errors.
pub fn prepare_inputs(
    inputs: &[PathBuf],
    job: &Path,
    options: &PrepareOptions,
) -> Result<(Vec<PathBuf>, Vec<Estimated>)> {
    let viewpoints = &options.viewpoints;
    if viewpoints.len() > 1 && viewpoints.len() != inputs.len() {
        return Err(Error::InvalidArgument(format!(
            "{} viewpoints for {} inputs: give one for all inputs or one per input, in order",
            viewpoints.len(),
            inputs.len()
        )));
    }
    let dir = job.join("normals");
    if options.force && dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    }
    let mut paths = Vec::with_capacity(inputs.len());
    let mut estimated = Vec::new();
    for (index, input) in inputs.iter().enumerate() {
        if options.mode == NormalsMode::Keep || !input.is_file() {
            paths.push(input.clone());
            continue;
        }
        let schema = io::open_points(input)?.schema().clone();
        let has_normals = schema.has_normals();
        if options.mode == NormalsMode::Auto && has_normals {
            paths.push(input.clone());
            continue;
        }
        let reoriented = options.mode == NormalsMode::Reorient && has_normals;
        let name = if reoriented {
            format!("input-{index:03}-reoriented.ply")
        } else {
            format!("input-{index:03}.ply")
        };
        let companion = dir.join(name);
        let given = viewpoints.get(index).or(viewpoints.first()).copied();
        let orientation = sensor_for(input, &schema, given)?;
        let computed_now = !companion.is_file();
        if computed_now {
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let params = ChunkedParams {
                normals: options.normals,
                orientation: orientation.clone(),
                memory: options.memory,
                workdir: Some(dir.clone()),
                keep_directions: reoriented,
            };
            estimate_to_file(
                std::slice::from_ref(input),
                &params,
                &companion,
                &io::WriteOptions::default(),
            )?;
        }
        paths.push(companion.clone());
        estimated.push(Estimated {
            input: input.clone(),
            companion,
            computed_now,
            reoriented,
            orientation,
        });
    }
    Ok((paths, estimated))
}

/// How the cloud `input` (of `schema`) is best oriented: toward `given` when set, else toward
/// its per-point sensor positions, else toward its file's viewpoint, else by MST.
///
/// # Errors
/// A PCD header that cannot be read.
pub fn sensor_for(input: &Path, schema: &PointSchema, given: Option<DVec3>) -> Result<Orientation> {
    if let Some(v) = given {
        return Ok(Orientation::Viewpoint(v));
    }
    if sensor_columns(schema.extras.iter().map(|(name, _)| name.as_str())).is_some() {
        return Ok(Orientation::Sensors);
    }
    Ok(file_viewpoint(input)?
        .filter(|v| *v != DVec3::ZERO)
        .map_or(Orientation::Mst, Orientation::Viewpoint))
}

/// The sensor position a file's header records: a PCD file's `VIEWPOINT` translation (which
/// is the origin when the writer did not know it). `None` for other formats.
///
/// # Errors
/// A PCD header that cannot be read.
pub fn file_viewpoint(input: &Path) -> Result<Option<DVec3>> {
    if Format::from_path(input).ok() != Some(Format::Pcd) {
        return Ok(None);
    }
    let reader = PcdReader::open(input)?;
    Ok(reader.viewpoint().map(|(t, _)| DVec3::from_array(t)))
}
