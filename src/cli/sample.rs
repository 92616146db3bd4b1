//! `octosurf sample`: writes a test cloud with exact normals, from an analytic shape or a
//! mesh's surface, streaming seeded chunks into any point format. The geometry is in
//! `octosurf::sample`; this file only maps arguments to `SampleOptions`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::core::{PointSchema, ScalarType};
use octosurf::io::{self, WriteOptions};
use octosurf::sample::{
    self, MeshRayCaster, MeshSampler, Noise, PointSampler, RayTarget, SampleOptions, ScanOptions,
    Shape, Terrain, Uneven,
};

/// The analytic shapes (see `octosurf::sample::Shape::standard`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ShapeName {
    /// Sphere of radius SCALE (genus 0).
    Sphere,
    /// Torus around z, major radius SCALE, minor 0.3 SCALE (genus 1).
    Torus,
    /// Genus-2 offset surface of a stadium with two holes, about 3.6 x 2 x 0.4 SCALE.
    DoubleTorus,
    /// The cube [-SCALE, SCALE]^3 (genus 0, face normals).
    Cube,
    /// An airborne-lidar-like terrain with buildings, 400 SCALE square, about 8 SCALE of
    /// relief: an open surface sampled from above, walls sparsely (`octosurf::sample::Terrain`).
    Terrain,
}

impl ShapeName {
    fn library_name(self) -> &'static str {
        match self {
            ShapeName::Sphere => "sphere",
            ShapeName::Torus => "torus",
            ShapeName::DoubleTorus => "double-torus",
            ShapeName::Cube => "cube",
            ShapeName::Terrain => "terrain",
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Analytic shape to sample (or give --mesh instead).
    #[arg(value_enum, required_unless_present = "mesh", conflicts_with = "mesh")]
    pub shape: Option<ShapeName>,
    /// Sample the surface of this mesh (area-weighted) instead of an analytic shape.
    #[arg(long, value_name = "FILE")]
    pub mesh: Option<PathBuf>,
    /// Output cloud; its extension picks the format.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,
    /// Number of points.
    #[arg(
        short = 'n',
        long = "count",
        default_value_t = SampleOptions::default().count,
        value_name = "N",
        value_parser = super::values::whole(1, u64::MAX)
    )]
    pub count: u64,
    /// Seed: the same seed gives the same bytes, whatever the thread count.
    #[arg(long, default_value_t = SampleOptions::default().seed, value_parser = super::values::whole(0, u64::MAX))]
    pub seed: u64,
    /// Size of the analytic shape (sphere radius, torus major radius, cube half side).
    #[arg(long, default_value_t = 1.0, value_parser = super::values::positive)]
    pub scale: f64,
    /// Gaussian noise on positions: standard deviation as a fraction of the bounding-box
    /// diagonal (or an absolute distance with --absolute-noise).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "SIGMA",
        value_parser = super::values::non_negative,
        help_heading = "Noise"
    )]
    pub noise: f64,
    /// Read --noise as an absolute distance.
    #[arg(long, help_heading = "Noise")]
    pub absolute_noise: bool,
    /// Tilt normals randomly by about this many degrees (per tangent axis).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "DEGREES",
        value_parser = super::values::non_negative,
        help_heading = "Noise"
    )]
    pub normal_noise: f64,
    /// Replace this fraction of points by uniform outliers in the (grown) bounding box.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "FRACTION",
        value_parser = super::values::fraction,
        help_heading = "Noise"
    )]
    pub outliers: f64,
    /// Make the half of smaller x (below the bounding box's centre) this many times sparser
    /// than the other half (1: even density). Area-uniform samples only.
    #[arg(long, value_name = "RATIO", help_heading = "Noise")]
    pub uneven: Option<f64>,
    /// Instead of area-uniform samples, a virtual range scan from this many sensors around the
    /// shape or mesh (rays sphere-traced on a shape, cast on a mesh; occluded parts unsampled,
    /// --noise along the rays); --count is then the number of rays, so fewer points come out.
    #[arg(long, value_name = "K", value_parser = super::values::whole(1, 10_000), help_heading = "Scan")]
    pub scan_views: Option<u64>,
    /// Store positions as doubles (default: floats). Normals are always floats.
    #[arg(long, help_heading = "Output")]
    pub f64: bool,
    /// Write a text encoding where the format has one (PLY, PCD).
    #[arg(long, help_heading = "Output")]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

/// Rays of a virtual scan at most: the scan is held whole (about 100 bytes a point).
const MAX_SCAN_RAYS: u64 = 100_000_000;

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let inputs: Vec<&std::path::Path> = args.mesh.as_deref().into_iter().collect();
    super::guard::check_output(&args.output, &inputs, args.overwrite.force)?;
    if args.shape == Some(ShapeName::Terrain) && args.scan_views.is_some() {
        anyhow::bail!("--scan-views: the terrain is already an airborne scan (sampled from above)");
    }
    let mesh = match &args.mesh {
        Some(path) => Some((
            path,
            io::read_mesh(path).with_context(|| format!("reading the mesh {}", path.display()))?,
        )),
        None => None,
    };
    if let Some(views) = args.scan_views {
        if args.uneven.is_some() {
            anyhow::bail!("--uneven is for area-uniform samples, not --scan-views");
        }
        if args.count > MAX_SCAN_RAYS {
            anyhow::bail!(
                "--count {} with --scan-views: a virtual scan is held in memory; at most \
                 {MAX_SCAN_RAYS} rays",
                args.count
            );
        }
        let views = views as usize;
        return match (&mesh, args.shape) {
            (Some((path, mesh)), _) => {
                let caster = MeshRayCaster::new(mesh)
                    .with_context(|| format!("scanning {}", path.display()))?;
                write_scan(args, &caster, views)
            }
            (None, Some(name)) => {
                let shape = Shape::standard(name.library_name(), args.scale)?;
                write_scan(args, shape.surface(), views)
            }
            (None, None) => anyhow::bail!("give a SHAPE or --mesh FILE"),
        };
    }
    let shape;
    let mesh_sampler;
    let terrain;
    let sampler: &dyn PointSampler = match (&mesh, args.shape) {
        (Some((path, mesh)), _) => {
            mesh_sampler =
                MeshSampler::new(mesh).with_context(|| format!("sampling {}", path.display()))?;
            &mesh_sampler
        }
        (None, Some(ShapeName::Terrain)) => {
            if !(args.scale.is_finite() && args.scale > 0.0) {
                anyhow::bail!("--scale {}: must be a positive number", args.scale);
            }
            terrain = Terrain::standard(args.scale);
            &terrain
        }
        (None, Some(name)) => {
            shape = Shape::standard(name.library_name(), args.scale)?;
            &shape
        }
        (None, None) => anyhow::bail!("give a SHAPE or --mesh FILE"),
    };
    let uneven;
    let sampler: &dyn PointSampler = match args.uneven {
        Some(ratio) => {
            uneven = Uneven::new(sampler, ratio)?;
            &uneven
        }
        None => sampler,
    };
    let diagonal = sampler.bounds().diagonal();
    let options = SampleOptions {
        count: args.count,
        seed: args.seed,
        noise: Noise {
            position_sigma: if args.absolute_noise {
                args.noise
            } else {
                args.noise * diagonal
            },
            normal_sigma_degrees: args.normal_noise,
            outlier_fraction: args.outliers,
        },
    };
    options.noise.validate()?;
    let schema = output_schema(args);
    let write_options = WriteOptions { ascii: args.ascii };
    let mut sink = io::create_sink(&args.output, &schema, &write_options)?;
    let bar = super::bars::bar(args.count, "sampling");
    let written = sample::stream_samples(sampler, &options, &mut |chunk| {
        bar.inc(chunk.len() as u64);
        sink.write_vertices(chunk)
    })
    .with_context(|| format!("writing {}", args.output.display()))?;
    sink.finish()
        .with_context(|| format!("finishing {}", args.output.display()))?;
    bar.finish_and_clear();
    note!("wrote {} ({written} points)", args.output.display());
    Ok(ExitCode::SUCCESS)
}

fn output_schema(args: &Args) -> PointSchema {
    PointSchema {
        position_type: if args.f64 {
            ScalarType::F64
        } else {
            ScalarType::F32
        },
        normal_type: Some(ScalarType::F32),
        ..PointSchema::default()
    }
}

/// `--scan-views K`: a virtual scan of the analytic shape or mesh written in one go.
fn write_scan<T: RayTarget + ?Sized>(
    args: &Args,
    target: &T,
    views: usize,
) -> anyhow::Result<ExitCode> {
    let diagonal = target.bounds().diagonal();
    if args.normal_noise != 0.0 || args.outliers != 0.0 {
        anyhow::bail!("--scan-views takes --noise only (range noise along the rays)");
    }
    let options = ScanOptions {
        views,
        range_sigma: if args.absolute_noise {
            args.noise
        } else {
            args.noise * diagonal
        },
        seed: args.seed,
        ..ScanOptions::default()
    }
    .with_total_rays(args.count);
    let cloud = sample::virtual_scan(target, &options)?;
    let write_options = WriteOptions { ascii: args.ascii };
    let mut sink = io::create_sink(&args.output, &output_schema(args), &write_options)?;
    sink.write_vertices(&cloud)
        .with_context(|| format!("writing {}", args.output.display()))?;
    sink.finish()
        .with_context(|| format!("finishing {}", args.output.display()))?;
    note!(
        "wrote {} ({} points from {views} views of {} rays)",
        args.output.display(),
        cloud.len(),
        options.rays * options.rays
    );
    Ok(ExitCode::SUCCESS)
}
