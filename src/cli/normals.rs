//! `octosurf normals`: estimates and orients normals for a cloud (or for range scans registered
//! by a `.conf` file), or with `--reorient` keeps the cloud's normal directions and re-decides
//! their signs, and writes the cloud with normals and a `confidence` property. The geometry is
//! in `octosurf::normals`; this file maps arguments to its parameters and picks the in-memory
//! path or the out-of-core one from `--memory` (both keep the input's other properties).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use glam::DVec3;

use octosurf::core::{PointChunk, PointSchema, ScalarType};
use octosurf::io::{self, PointSource, WriteOptions, DEFAULT_CHUNK};
use octosurf::normals::{self, chunked, scans, ChunkedParams, NormalParams, Orientation};

/// How normals are oriented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OrientMode {
    /// Propagate over a minimum spanning tree of neighbours (Hoppe et al.), seeded upward.
    Mst,
    /// Face the sensor: --viewpoint, or the PCD header's VIEWPOINT.
    Viewpoint,
    /// Face each point's own sensor position (properties sensor_x/y/z, vp_x/y/z or
    /// viewpoint_x/y/z).
    Sensors,
    /// Leave the sign as estimated (largest component positive).
    None,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input cloud (any supported format), or give --scans.
    #[arg(required_unless_present = "scans", conflicts_with = "scans")]
    pub input: Option<PathBuf>,
    /// Range scans registered by a Stanford `.conf` file (`bmesh FILE tx ty tz qx qy qz qw`
    /// lines; `mesh` and `camera` lines name no scan); each scan's normals face its sensor
    /// (+z of the scan's frame).
    #[arg(long, value_name = "CONF")]
    pub scans: Option<PathBuf>,
    /// Output cloud; its extension picks the format.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,
    /// Neighbours per plane fit, the point included, 3 to 1024 (as `--normals-k` of ingest
    /// and reconstruct; `--k` is the old name).
    #[arg(long = "normals-k", alias = "k", default_value_t = 16, value_name = "K", value_parser = clap::value_parser!(u64).range(3..=1024), help_heading = "Estimation")]
    pub k: u64,
    /// Use only neighbours within this distance (still at most K).
    #[arg(long, value_name = "R", value_parser = super::values::positive, help_heading = "Estimation")]
    pub radius: Option<f64>,
    /// Keep the input's normal directions and decide only their signs (for unoriented or
    /// partly flipped normals); the confidence is still the plane fit's.
    #[arg(long, help_heading = "Orientation")]
    pub reorient: bool,
    /// Orientation (default: --viewpoint, else per-point sensor properties, else a PCD
    /// VIEWPOINT, else mst).
    #[arg(long, value_enum, help_heading = "Orientation")]
    pub orient: Option<OrientMode>,
    /// Sensor position for viewpoint orientation.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_point, help_heading = "Orientation")]
    pub viewpoint: Option<DVec3>,
    /// Memory budget, e.g. 512M or 2G; larger clouds are processed out of core in chunks.
    #[arg(long, default_value = "1G", value_parser = parse_memory, allow_hyphen_values = true, help_heading = "Resources")]
    pub memory: u64,
    /// Folder for temporary chunk files (default: the system's temporary folder).
    #[arg(long, value_name = "DIR", help_heading = "Resources")]
    pub workdir: Option<PathBuf>,
    /// Write a text encoding where the format has one (PLY, PCD).
    #[arg(long, help_heading = "Output")]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

/// Parses `X,Y,Z` (also `--viewpoint` of ingest and reconstruct).
pub(crate) fn parse_point(text: &str) -> Result<DVec3, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|w| w.trim().parse::<f64>().map_err(|e| format!("{w:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match values.as_slice() {
        [x, y, z] if values.iter().all(|v| v.is_finite()) => Ok(DVec3::new(*x, *y, *z)),
        _ => Err(format!("expected three finite numbers X,Y,Z, got {text:?}")),
    }
}

/// Parses `--memory` with the shared parser (`octosurf::memory::parse_size`).
fn parse_memory(text: &str) -> Result<u64, String> {
    octosurf::memory::parse_size(text).map_err(|e| e.to_string())
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let mut inputs: Vec<&Path> = args.input.as_deref().into_iter().collect();
    let scans = match &args.scans {
        Some(conf) => Some(scans::read_conf(conf)?),
        None => None,
    };
    inputs.extend(args.scans.as_deref());
    inputs.extend(
        scans
            .iter()
            .flat_map(|s| s.scans.iter().map(|e| e.file.as_path())),
    );
    super::guard::check_output(&args.output, &inputs, args.overwrite.force)?;
    let params = NormalParams {
        k: args.k as usize,
        radius: args.radius,
    };
    params.validate()?;
    let options = WriteOptions { ascii: args.ascii };
    if let (Some(conf), Some(set)) = (&args.scans, scans) {
        let sink = io::create_sink(&args.output, &scans::scan_schema(), &options)?;
        let count = scans::estimate_scans(&set, &params, sink)
            .with_context(|| format!("estimating normals of the scans of {}", conf.display()))?;
        note!(
            "{} points from {} scans, normals facing each scanner, written to {}",
            count,
            set.scans.len(),
            args.output.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let input = args
        .input
        .as_ref()
        .context("give an input cloud or --scans")?;
    let source = io::open_points(input)?;
    let orientation = orientation_for(args, input, source.schema())?;
    if args.reorient && !source.schema().has_normals() {
        anyhow::bail!("--reorient: {} has no normals to reorient", input.display());
    }
    let fits = source
        .point_count()
        .is_some_and(|n| n.saturating_mul(chunked::bytes_per_point(&params)) <= args.memory);
    if fits {
        in_memory(source, input, &params, &orientation, args, &options)
    } else {
        let chunked_params = ChunkedParams {
            normals: params,
            orientation,
            memory: args.memory,
            workdir: args.workdir.clone(),
            keep_directions: args.reorient,
        };
        drop(source);
        let stats = chunked::estimate_to_file(
            std::slice::from_ref(input),
            &chunked_params,
            &args.output,
            &options,
        )
        .with_context(|| format!("estimating normals of {}", input.display()))?;
        note!(
            "{} points ({} non-finite left out) in {} chunks (largest with halo: {} points, {} inexact neighbourhoods{}), written to {}",
            stats.points,
            stats.dropped,
            stats.chunks,
            stats.max_region,
            stats.inexact,
            if stats.over_budget { ", over the memory budget" } else { "" },
            args.output.display()
        );
        Ok(ExitCode::SUCCESS)
    }
}

/// The orientation the arguments ask for: `--orient`, else the best sensor known
/// (`normals::sensor_for`: `--viewpoint`, per-point sensors, a PCD VIEWPOINT other than the
/// default origin), else MST.
fn orientation_for(args: &Args, input: &Path, schema: &PointSchema) -> anyhow::Result<Orientation> {
    Ok(match args.orient {
        Some(OrientMode::None) => Orientation::None,
        Some(OrientMode::Mst) => Orientation::Mst,
        Some(OrientMode::Sensors) => Orientation::Sensors,
        Some(OrientMode::Viewpoint) => {
            Orientation::Viewpoint(args.viewpoint.or(normals::file_viewpoint(input)?).context(
                "--orient viewpoint needs --viewpoint X,Y,Z (or a PCD file with VIEWPOINT)",
            )?)
        }
        None => normals::sensor_for(input, schema, args.viewpoint)?,
    })
}

/// The per-point sensor positions of `cloud`, when its schema has them.
fn sensor_column(schema: &PointSchema, cloud: &PointChunk) -> Option<Vec<DVec3>> {
    let [x, y, z] = normals::sensor_columns(schema.extras.iter().map(|(n, _)| n.as_str()))?;
    let (xs, ys, zs) = (&cloud.extras[x], &cloud.extras[y], &cloud.extras[z]);
    Some(
        xs.iter()
            .zip(ys)
            .zip(zs)
            .map(|((x, y), z)| DVec3::new(*x, *y, *z))
            .collect(),
    )
}

fn in_memory(
    mut source: Box<dyn PointSource>,
    input: &Path,
    params: &NormalParams,
    orientation: &Orientation,
    args: &Args,
    options: &WriteOptions,
) -> anyhow::Result<ExitCode> {
    let mut schema = source.schema().clone();
    let mut cloud = PointChunk::for_schema(&schema);
    let mut chunk = PointChunk::for_schema(&schema);
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        cloud.extend_from(&chunk);
    }
    let dropped = drop_non_finite(&mut cloud);
    if dropped > 0 {
        note!("{dropped} points with a NaN or infinite coordinate left out");
    }
    let sensors = sensor_column(&schema, &cloud);
    let hints = normals::PointHints {
        directions: args.reorient.then_some(cloud.normals.as_slice()),
        sensors: sensors.as_deref(),
    };
    let estimate = normals::estimate_oriented_with(&cloud.positions, hints, params, orientation)
        .with_context(|| format!("estimating normals of {}", input.display()))?;
    if let Some(i) = schema
        .extras
        .iter()
        .position(|(name, _)| name == "confidence")
    {
        schema.extras.remove(i);
        cloud.extras.remove(i);
    }
    schema.normal_type = Some(ScalarType::F32);
    schema.extras.push(("confidence".into(), ScalarType::F32));
    cloud.normals = estimate.normals;
    cloud.extras.push(estimate.confidence);
    write_cloud(&args.output, &schema, &cloud, options)?;
    note!(
        "{} points, normals {}{}, written to {}",
        cloud.len(),
        if args.reorient { "reoriented, " } else { "" },
        orientation,
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Removes the points with a non-finite coordinate from every column; returns how many.
fn drop_non_finite(cloud: &mut PointChunk) -> usize {
    let keep: Vec<bool> = cloud.positions.iter().map(|p| p.is_finite()).collect();
    let dropped = keep.iter().filter(|k| !**k).count();
    if dropped > 0 {
        fn retain<T: Copy>(column: &mut Vec<T>, keep: &[bool]) {
            if column.len() == keep.len() {
                let mut flags = keep.iter();
                column.retain(|_| *flags.next().unwrap_or(&false));
            }
        }
        retain(&mut cloud.positions, &keep);
        retain(&mut cloud.normals, &keep);
        retain(&mut cloud.colors, &keep);
        for column in &mut cloud.extras {
            retain(column, &keep);
        }
    }
    dropped
}

fn write_cloud(
    path: &Path,
    schema: &PointSchema,
    cloud: &PointChunk,
    options: &WriteOptions,
) -> anyhow::Result<()> {
    let mut sink = io::create_sink(path, schema, options)?;
    sink.write_vertices(cloud)?;
    sink.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_points_parse() {
        assert_eq!(parse_memory("512M"), Ok(512 << 20));
        assert!(parse_memory("-1").is_err());
        assert_eq!(parse_point("1,2.5,-3"), Ok(DVec3::new(1.0, 2.5, -3.0)));
        assert!(parse_point("1,2").is_err());
    }
}
