//! `octosurf voronoi POINTS -o OUT.{svg,json}`: the Voronoi cells of a point file's xy
//! coordinates, clipped to a box, drawn as SVG or listed as JSON
//! (`{"cells":[{"site":[x,y],"polygon":[[x,y],...]}]}`, one cell per distinct site).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use glam::DVec2;
use serde::Serialize;

use octosurf::delaunay::{self, svg, Rect};

use super::delaunay::{has_extension, is_svg, read_points, write_text};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point file (.csv with `x,y[,z]` lines, or any point format octosurf reads).
    pub input: PathBuf,
    /// Output: a drawing (.svg) or the cells as JSON (.json).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Clipping box margin around the sites, as a fraction of their extent.
    #[arg(long, default_value_t = 0.1, value_parser = super::values::non_negative, help_heading = "Clipping")]
    pub margin: f64,
    /// Clipping box `XMIN,YMIN,XMAX,YMAX` (instead of the margin around the sites).
    #[arg(
        long = "box",
        value_name = "XMIN,YMIN,XMAX,YMAX",
        value_parser = parse_box,
        allow_hyphen_values = true,
        help_heading = "Clipping"
    )]
    pub bounds: Option<[f64; 4]>,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

/// The JSON output: `{"cells":[{"site":[x,y],"polygon":[[x,y],...]}]}`.
#[derive(Serialize)]
struct DiagramJson {
    cells: Vec<CellJson>,
}

#[derive(Serialize)]
struct CellJson {
    site: [f64; 2],
    polygon: Vec<[f64; 2]>,
}

/// Parses `XMIN,YMIN,XMAX,YMAX`.
fn parse_box(text: &str) -> Result<[f64; 4], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}")))
        .collect::<Result<_, _>>()?;
    <[f64; 4]>::try_from(values)
        .map_err(|v| format!("expected 4 numbers XMIN,YMIN,XMAX,YMAX, got {}", v.len()))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.input], args.overwrite.force)?;
    let svg_out = is_svg(&args.output);
    if !svg_out && !has_extension(&args.output, "json") {
        anyhow::bail!(
            "{}: the output must end in .svg or .json",
            args.output.display()
        );
    }
    let points = read_points(&args.input)?;
    let triangulation = delaunay::triangulate_xy(&points)
        .with_context(|| format!("triangulating {}", args.input.display()))?;
    let bounds = match &args.bounds {
        Some(b) => Rect::new(DVec2::new(b[0], b[1]), DVec2::new(b[2], b[3]))?,
        None => Rect::around(triangulation.vertices(), args.margin),
    };
    let diagram = delaunay::voronoi(&triangulation, bounds);
    let text = if svg_out {
        svg::voronoi_svg(&diagram)
    } else {
        let cells = diagram
            .cells
            .iter()
            .map(|c| CellJson {
                site: [c.site.x, c.site.y],
                polygon: c.polygon.iter().map(|p| [p.x, p.y]).collect(),
            })
            .collect();
        serde_json::to_string(&DiagramJson { cells })? + "\n"
    };
    write_text(&args.output, &text)?;
    note!(
        "{} sites ({} duplicates merged); wrote {}",
        diagram.cells.len(),
        triangulation.duplicate_count(),
        args.output.display()
    );
    if diagram.cells.is_empty() {
        return Ok(super::guard::empty_result(
            &args.output,
            "no site to draw a cell of",
        ));
    }
    Ok(ExitCode::SUCCESS)
}
