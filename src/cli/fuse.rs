//! `octosurf fuse FRAMES -o OUT`: depth frames with poses into a TSDF, then a mesh
//! (`octosurf::tsdf::fuse`); this file maps arguments to its options and prints the report.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::io::{self, WriteOptions};
use octosurf::tsdf::{self, FuseOptions, FusionParams};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A folder of frames (7-Scenes or TUM RGB-D layout, detected).
    pub frames: PathBuf,
    /// Output mesh (.ply .off .obj).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Voxel edge length in metres.
    #[arg(long, default_value_t = tsdf::DEFAULT_VOXEL, value_parser = super::values::positive, help_heading = "Fusion")]
    pub voxel: f64,
    /// Truncation distance in metres (default: 3 voxels).
    #[arg(long, value_parser = super::values::positive, help_heading = "Fusion")]
    pub truncation: Option<f64>,
    /// Stored depth units per metre (default: 1000 for 7-Scenes, 5000 for TUM).
    #[arg(long, value_parser = super::values::positive, help_heading = "Fusion")]
    pub depth_scale: Option<f64>,
    /// Ignore depths beyond this many metres.
    #[arg(long, default_value_t = FusionParams::default().max_depth, value_parser = super::values::positive, help_heading = "Fusion")]
    pub max_depth: f64,
    /// Cap on a voxel's weight (lower lets a changing scene update faster).
    #[arg(long, default_value_t = f64::from(FusionParams::default().max_weight), value_parser = super::values::positive, help_heading = "Fusion")]
    pub max_weight: f64,
    /// Fuse only the first N frames.
    #[arg(long, value_name = "N", value_parser = super::values::whole(1, u64::MAX), help_heading = "Fusion")]
    pub max_frames: Option<u64>,
    /// Job directory: the run is resumable there (frames already fused are not fused again).
    #[arg(long, help_heading = "Job")]
    pub job: Option<PathBuf>,
    /// Checkpoint the job every N frames.
    #[arg(long, value_name = "N", default_value_t = FuseOptions::default().checkpoint_every as u64, value_parser = super::values::whole(1, u64::MAX), help_heading = "Job")]
    pub checkpoint_every: u64,
    /// Memory for resident voxel blocks, e.g. 512M or 2G; others spill to disk (default:
    /// 512M, less on a small machine or in a small cgroup, as every stage's).
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true, help_heading = "Job")]
    pub memory: Option<u64>,
    /// Do not fuse colours even when the frames have colour images.
    #[arg(long = "no-colors", alias = "no-color", help_heading = "Fusion")]
    pub no_color: bool,
    /// Write ASCII where the format has it.
    #[arg(long)]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let _interrupt = args
        .job
        .as_deref()
        .map(|job| super::resume::on_interrupt_keep(job, false));
    super::guard::check_output(&args.output, &[], args.overwrite.force)?;
    let mut params = FusionParams::with_voxel(args.voxel);
    if let Some(t) = args.truncation {
        params.truncation = t;
    }
    params.max_depth = args.max_depth;
    params.max_weight = args.max_weight as f32;
    if !(params.voxel > 0.0 && params.truncation > 0.0) {
        anyhow::bail!("--voxel and --truncation must be positive");
    }
    let defaults = FuseOptions::with_voxel(args.voxel);
    let options = FuseOptions {
        params,
        depth_scale: args.depth_scale,
        memory: args.memory.unwrap_or(defaults.memory),
        job: args.job.clone(),
        max_frames: args.max_frames.map(|n| n as usize),
        checkpoint_every: args.checkpoint_every as usize,
        color: !args.no_color,
        ..defaults
    };
    let tsdf::Fused { mesh, report } = tsdf::fuse(&args.frames, &options)
        .with_context(|| format!("fusing {}", args.frames.display()))?;
    note!(
        "fused {} frames ({} resumed) into {} blocks ({} spilled, {} block updates) in {:.2} s",
        report.frames_fused,
        report.frames_skipped_resumed,
        report.blocks,
        report.blocks_spilled,
        report.block_updates,
        report.seconds,
    );
    io::write_mesh(&args.output, &mesh, &WriteOptions { ascii: args.ascii })?;
    note!(
        "wrote {} ({} vertices, {} faces)",
        args.output.display(),
        mesh.vertex_count(),
        mesh.face_count()
    );
    if mesh.face_count() == 0 {
        return Ok(super::guard::empty_result(
            &args.output,
            "no surface was fused (no depth within --max-depth, or poses that miss it)",
        ));
    }
    Ok(ExitCode::SUCCESS)
}
