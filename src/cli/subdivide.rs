//! `octosurf subdivide MESH --scheme loop|catmull-clark|doo-sabin [--levels K] -o OUT`:
//! reads a mesh, subdivides it `K` times on the halfedge mesh and writes the result.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

use octosurf::io::{self, WriteOptions};
use octosurf::mesh::{HalfedgeMesh, NonManifold};
use octosurf::subdivision::{self, Scheme};

/// The schemes as the command line names them.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum SchemeArg {
    /// Loop (triangle meshes).
    Loop,
    /// Catmull–Clark (any polygons; the result is all quads).
    CatmullClark,
    /// Doo–Sabin (any polygons; the dual scheme).
    DooSabin,
}

impl From<SchemeArg> for Scheme {
    fn from(arg: SchemeArg) -> Scheme {
        match arg {
            SchemeArg::Loop => Scheme::Loop,
            SchemeArg::CatmullClark => Scheme::CatmullClark,
            SchemeArg::DooSabin => Scheme::DooSabin,
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Input mesh (an oriented 2-manifold, possibly with boundary).
    pub input: PathBuf,
    /// Output mesh; its extension picks the format.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Subdivision scheme.
    #[arg(long, value_enum)]
    pub scheme: SchemeArg,
    /// Number of subdivision steps (each multiplies the faces by about 4; at most what the
    /// memory budget holds for this input).
    #[arg(long, default_value_t = 1, value_name = "K", value_parser = super::values::whole(0, 64))]
    pub levels: u64,
    /// Memory budget for the result, e.g. 512M or 4G (default: 512M, less on a small machine or in a small cgroup).
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true)]
    pub memory: Option<u64>,
    /// Write a text encoding where the format has one (PLY).
    #[arg(long)]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

/// Bytes a face of the result takes while subdividing (halfedge mesh, the next level and
/// the written mesh): generous, so the bound errs on the side of refusing.
const BYTES_PER_FACE: u64 = 512;

/// The most steps a mesh of `corners` face corners (the sum of the faces' sizes: about the
/// faces after one step, each later step multiplying them by 4) can be subdivided within
/// `budget` bytes.
fn most_levels(corners: u64, budget: u64) -> u64 {
    let most_faces = (budget / BYTES_PER_FACE).max(1);
    if corners > most_faces {
        return 0;
    }
    let mut levels = 1;
    let mut faces = corners.max(1);
    while faces.saturating_mul(4) <= most_faces && levels < 64 {
        faces = faces.saturating_mul(4);
        levels += 1;
    }
    levels
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.input], args.overwrite.force)?;
    let input = io::read_mesh(&args.input)?;
    let budget = args.memory.unwrap_or_else(octosurf::memory::default_budget);
    let corners = input.faces.corner_count() as u64;
    let most = most_levels(corners, budget);
    if args.levels > most {
        anyhow::bail!(
            "--levels {}: {} with {corners} face corners would grow to about {corners} x 4^{} \
             faces; at most {most} levels fit the memory budget of {} (--memory)",
            args.levels,
            args.input.display(),
            args.levels - 1,
            octosurf::memory::format_size(budget)
        );
    }
    let (mesh, _) = HalfedgeMesh::from_poly(&input, NonManifold::Refuse)
        .with_context(|| format!("{} cannot be subdivided", args.input.display()))?;
    let scheme = Scheme::from(args.scheme);
    let result = subdivision::subdivide(&mesh, scheme, args.levels as usize)
        .with_context(|| format!("{scheme} subdivision of {}", args.input.display()))?;
    io::write_mesh(&args.output, &result, &WriteOptions { ascii: args.ascii })?;
    note!(
        "{scheme} x{}: {} vertices, {} faces -> {} vertices, {} faces; wrote {}",
        args.levels,
        input.vertex_count(),
        input.face_count(),
        result.vertex_count(),
        result.face_count(),
        args.output.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_level_bound_grows_the_faces_within_the_budget() {
        // 12 corners (a tetrahedron) and room for 1000 faces: 12, 48, 192, 768 faces after
        // 1..=4 steps (the first step makes about one face per corner).
        assert_eq!(most_levels(12, 1000 * BYTES_PER_FACE), 4);
        assert_eq!(most_levels(12, 11 * BYTES_PER_FACE), 0);
        assert_eq!(most_levels(12, 12 * BYTES_PER_FACE), 1);
    }
}
