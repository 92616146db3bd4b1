//! `octosurf convert IN OUT`: any supported format to any other, by extension, streaming
//! chunk by chunk; the output appears only when complete.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::io::{self, WriteOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input point or mesh file.
    pub input: PathBuf,
    /// Output file; its extension picks the format.
    pub output: PathBuf,
    /// Write a text encoding where the format has one (PLY, PCD).
    #[arg(long)]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.input], args.overwrite.force)?;
    let mut source = io::open_mesh(&args.input)?;
    let options = WriteOptions { ascii: args.ascii };
    let sink = io::create_sink(&args.output, source.schema(), &options)?;
    let (vertices, faces) = io::copy_stream(source.as_mut(), sink).with_context(|| {
        format!(
            "converting {} to {}",
            args.input.display(),
            args.output.display()
        )
    })?;
    note!(
        "wrote {} ({vertices} vertices, {faces} faces)",
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}
