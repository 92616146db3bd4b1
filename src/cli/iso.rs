//! `octosurf iso`: isosurfaces of a volume (NIfTI, MetaImage, NRRD, or raw with its layout
//! given) at one or more levels, in the volume's world frame (millimetres), one mesh per level.
//!
//! The work is `octosurf::volume_io` (reading) and `octosurf::grid::cubes` (extraction);
//! this file turns arguments into their parameters and names the outputs.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use glam::DVec3;
use octosurf::core::ScalarType;
use octosurf::grid::{closed_isosurface, marching_cubes, Inside, IsoParams, VoxelGeometry};
use octosurf::io::{write_mesh, WriteOptions};
use octosurf::volume_io::{read_raw, read_volume, RawSpec};

/// Sample types of raw volumes.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum RawType {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    F32,
    F64,
}

impl RawType {
    fn scalar(self) -> ScalarType {
        match self {
            RawType::U8 => ScalarType::U8,
            RawType::I8 => ScalarType::I8,
            RawType::U16 => ScalarType::U16,
            RawType::I16 => ScalarType::I16,
            RawType::U32 => ScalarType::U32,
            RawType::I32 => ScalarType::I32,
            RawType::F32 => ScalarType::F32,
            RawType::F64 => ScalarType::F64,
        }
    }
}

/// Which side of the level is the object.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Side {
    /// Values at or above the level (bright tissue in CT and MRI).
    Above,
    /// Values below the level (signed distance fields).
    Below,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The volume: .nii, .nii.gz, .mhd, .mha, .nrrd, .nhdr, or raw with --dims and --type.
    pub volume: PathBuf,
    /// Iso-level, within the volume's values; repeat for several surfaces (e.g. skin and
    /// bone of a CT).
    #[arg(long, required = true, allow_negative_numbers = true, value_parser = super::values::finite)]
    pub level: Vec<f64>,
    /// Output mesh, by extension. With several levels, `-<level>` is added before the
    /// extension of each (head.ply → head-40.ply, head-100.ply).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Which side of the level is the object (decides the orientation).
    #[arg(long, value_enum, default_value = "above")]
    pub inside: Side,
    /// Do not pad the volume with an outside layer (the surface may then be open where it
    /// reaches the border).
    #[arg(long)]
    pub no_pad: bool,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,

    /// Raw volume: samples along x, y and z.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_dims, allow_hyphen_values = true, help_heading = "Raw volumes")]
    pub dims: Option<[usize; 3]>,
    /// Raw volume: sample type.
    #[arg(long = "type", value_enum, help_heading = "Raw volumes")]
    pub sample_type: Option<RawType>,
    /// Raw volume: voxel spacing (mm).
    #[arg(long, value_name = "SX,SY,SZ", value_parser = parse_vec3, allow_hyphen_values = true, help_heading = "Raw volumes")]
    pub spacing: Option<DVec3>,
    /// Raw volume: world position of voxel (0, 0, 0) (mm).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true, help_heading = "Raw volumes")]
    pub origin: Option<DVec3>,
    /// Raw volume: samples are big-endian.
    #[arg(long, help_heading = "Raw volumes")]
    pub big_endian: bool,
    /// Raw volume: bytes to skip before the samples.
    #[arg(long, default_value_t = 0, help_heading = "Raw volumes")]
    pub header_bytes: usize,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

fn parse_triple<T: std::str::FromStr>(text: &str) -> Result<[T; 3], String> {
    let parts: Vec<T> = text
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<T>()
                .map_err(|_| format!("{p:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    <[T; 3]>::try_from(parts)
        .map_err(|_| format!("expected three comma-separated values, got {text:?}"))
}

/// `X,Y,Z` sample counts, each a whole number of at least 1.
fn parse_dims(text: &str) -> Result<[usize; 3], String> {
    let dims: [i128; 3] = parse_triple(text)?;
    let mut counts = [0usize; 3];
    for (count, n) in counts.iter_mut().zip(dims) {
        *count = usize::try_from(n)
            .ok()
            .filter(|&c| c >= 1)
            .ok_or_else(|| format!("{n} in {text:?} is not a sample count (at least 1)"))?;
    }
    Ok(counts)
}

fn parse_vec3(text: &str) -> Result<DVec3, String> {
    parse_triple::<f64>(text).map(DVec3::from_array)
}

/// `OUT` for one level; `OUT` with `-<level>` before its extension for several.
fn output_for(output: &Path, level: f64, several: bool) -> PathBuf {
    if !several {
        return output.to_path_buf();
    }
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match output.extension() {
        Some(ext) => format!("{stem}-{level}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{level}"),
    };
    output.with_file_name(name)
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let volume = match (args.dims, args.sample_type) {
        (Some(dims), Some(ty)) => {
            let spec = RawSpec {
                big_endian: args.big_endian,
                header_bytes: args.header_bytes,
                geometry: VoxelGeometry::aligned(
                    args.origin.unwrap_or(DVec3::ZERO),
                    args.spacing.unwrap_or(DVec3::ONE),
                ),
                ..RawSpec::new(dims, ty.scalar())
            };
            read_raw(&args.volume, &spec)?
        }
        (None, None) => read_volume(&args.volume)?,
        _ => anyhow::bail!("a raw volume needs both --dims and --type"),
    };
    super::guard::check_levels(
        &args.level,
        volume.values().iter().map(|&v| f64::from(v)),
        &args.volume,
    )?;
    let several = args.level.len() > 1;
    for &level in &args.level {
        let out = output_for(&args.output, level, several);
        super::guard::check_output(&out, &[&args.volume], args.overwrite.force)?;
    }
    let mut empty = Vec::new();
    let inside = match args.inside {
        Side::Above => Inside::Above,
        Side::Below => Inside::Below,
    };
    let options = WriteOptions { ascii: args.ascii };
    for &level in &args.level {
        let params = IsoParams::new(level, inside);
        let start = Instant::now();
        let mesh = if args.no_pad {
            marching_cubes(&volume, &params)
        } else {
            closed_isosurface(&volume, &params)
        };
        let seconds = start.elapsed().as_secs_f64();
        let out = output_for(&args.output, level, several);
        write_mesh(&out, &mesh, &options)
            .with_context(|| format!("writing the level-{level} surface"))?;
        if mesh.face_count() == 0 {
            empty.push(out.clone());
        }
        if super::bars::enabled() {
            note!(
                "level {level}: {} vertices, {} triangles, extracted in {seconds:.3} s -> {}",
                mesh.vertex_count(),
                mesh.face_count(),
                out.display()
            );
        }
    }
    if let Some(out) = empty.first() {
        return Ok(super::guard::empty_result(
            out,
            "no voxel cell crosses the level (it equals the data's bound?)",
        ));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn several_levels_get_their_own_files() {
        let out = Path::new("dir/head.ply");
        assert_eq!(output_for(out, 40.0, false), PathBuf::from("dir/head.ply"));
        assert_eq!(
            output_for(out, 40.0, true),
            PathBuf::from("dir/head-40.ply")
        );
        assert_eq!(
            output_for(out, 0.5, true),
            PathBuf::from("dir/head-0.5.ply")
        );
        assert_eq!(parse_dims("256,256,128"), Ok([256, 256, 128]));
        assert!(parse_dims("256,256").is_err());
    }
}
