//! `octosurf render MESH -o PICTURE.png`: reads a mesh (or cloud) into memory and draws it
//! with `octosurf::render` from one or all standard views.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::io;
use octosurf::render::{self, RenderOptions, View};

/// Which view(s) to draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ViewArg {
    /// Looking along -z, y up.
    Front,
    /// Looking along -x, y up.
    Side,
    /// Looking down along -y.
    Top,
    /// Looking along -(1,1,1), y up.
    Iso,
    /// The four views above, side by side.
    All,
}

impl ViewArg {
    fn views(self) -> Vec<View> {
        match self {
            ViewArg::Front => vec![View::Front],
            ViewArg::Side => vec![View::Side],
            ViewArg::Top => vec![View::Top],
            ViewArg::Iso => vec![View::Iso],
            ViewArg::All => View::ALL.to_vec(),
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Mesh to draw (.ply .off .obj); a file without faces is drawn as splats.
    pub mesh: PathBuf,
    /// Output picture (PNG).
    #[arg(short, long, value_name = "PICTURE.png")]
    pub output: PathBuf,
    /// View to draw.
    #[arg(long, value_enum, default_value_t = ViewArg::All)]
    pub view: ViewArg,
    /// Size of each view, in pixels (with --view all the picture is 4W x H).
    #[arg(long, value_name = "WxH", default_value = "512x512", value_parser = parse_size, allow_hyphen_values = true)]
    pub size: (u32, u32),
    /// Overlay the polygon edges.
    #[arg(long)]
    pub edges: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

/// Parses `WxH` (e.g. `800x600`).
/// The largest side of a picture, in pixels (a view of 8192 x 8192 takes 512 MiB to draw).
const MAX_SIDE: u32 = 8192;

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH such as 800x600, got {text:?}"))?;
    let side = |s: &str| match s.trim().parse::<i64>() {
        Ok(n) if (1..=i64::from(MAX_SIDE)).contains(&n) => Ok(n as u32),
        _ => Err(format!(
            "bad size {s:?} in {text:?}: each side is a whole number of pixels from 1 to {MAX_SIDE}"
        )),
    };
    Ok((side(w)?, side(h)?))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.mesh], args.overwrite.force)?;
    let mesh = io::read_mesh(&args.mesh)
        .with_context(|| format!("reading the mesh {}", args.mesh.display()))?;
    let options = RenderOptions {
        width: args.size.0,
        height: args.size.1,
        views: args.view.views(),
        edges: args.edges,
        ..RenderOptions::default()
    };
    let picture = render::render(&mesh, &options)
        .with_context(|| format!("drawing {}", args.mesh.display()))?;
    picture.write_png(&args.output)?;
    note!(
        "wrote {} ({}x{})",
        args.output.display(),
        picture.width(),
        picture.height()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_as_width_by_height() {
        assert_eq!(parse_size("800x600"), Ok((800, 600)));
        assert_eq!(parse_size("64X32"), Ok((64, 32)));
        assert!(parse_size("800").is_err());
        assert!(parse_size("ax3").is_err());
    }
}
