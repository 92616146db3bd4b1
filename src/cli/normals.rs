//! `octosurf normals`: estimates and orients normals for a cloud (or for range scans registered
//! by a `.conf` file), or with `--reorient` keeps the cloud's normal directions and re-decides
//! their signs, and writes the cloud with normals and a `confidence` property. The work is
//! `octosurf::normals::estimate_file` (in memory or out of core by `--memory`, the input's
//! other properties kept) and `estimate_scans_file`; this file maps arguments to their
//! options (and the orientation flags to an `Orientation`) and prints the report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use glam::DVec3;

use octosurf::core::PointSchema;
use octosurf::io::{self, WriteOptions};
use octosurf::normals::{self, FileOptions, FileReport, NormalParams, Orientation};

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
    #[arg(long = "normals-k", alias = "k", default_value_t = NormalParams::default().k as u64, value_name = "K", value_parser = super::values::whole(3, 1024), help_heading = "Estimation")]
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
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_point, allow_hyphen_values = true, help_heading = "Orientation")]
    pub viewpoint: Option<DVec3>,
    /// Memory budget, e.g. 512M or 2G; larger clouds are processed out of core in chunks
    /// (default: 512M, less on a small machine or in a small cgroup, as every stage's).
    #[arg(long, value_name = "SIZE", value_parser = parse_memory, allow_hyphen_values = true, help_heading = "Resources")]
    pub memory: Option<u64>,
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
        Some(conf) => Some(normals::read_conf(conf)?),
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
    let write = WriteOptions { ascii: args.ascii };
    if let (Some(conf), Some(set)) = (&args.scans, scans) {
        let count = normals::estimate_scans_file(&set, &args.output, &params, &write)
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
    let schema = io::open_points(input)?.schema().clone();
    let orientation = orientation_for(args, input, &schema)?;
    let options = FileOptions {
        normals: params,
        orientation: orientation.clone(),
        keep_directions: args.reorient,
        memory: args.memory.unwrap_or_else(octosurf::memory::default_budget),
        workdir: args.workdir.clone(),
        write,
    };
    let report = normals::estimate_file(input, &args.output, &options)
        .with_context(|| format!("estimating normals of {}", input.display()))?;
    match report {
        FileReport::InMemory { points, dropped } => {
            if dropped > 0 {
                note!("{dropped} points with a NaN or infinite coordinate left out");
            }
            note!(
                "{points} points, normals {}{orientation}, written to {}",
                if args.reorient { "reoriented, " } else { "" },
                args.output.display()
            );
        }
        FileReport::Chunked(stats) => note!(
            "{} points ({} non-finite left out) in {} chunks (largest with halo: {} points, {} inexact neighbourhoods{}), written to {}",
            stats.points,
            stats.dropped,
            stats.chunks,
            stats.max_region,
            stats.inexact,
            if stats.over_budget { ", over the memory budget" } else { "" },
            args.output.display()
        ),
    }
    Ok(ExitCode::SUCCESS)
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
