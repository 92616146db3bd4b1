//! `octosurf delaunay POINTS -o OUT.{off,ply,obj,svg}`: the Delaunay triangulation of a point
//! file's xy coordinates (a terrain keeps its z), written as a mesh or drawn as SVG.
//!
//! Also the point loading that `voronoi` shares: any point format through
//! `octosurf::io::open_points`, plus `.csv` text (`x,y[,z]` per line) parsed here.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use glam::DVec3;

use octosurf::core::PointChunk;
use octosurf::delaunay::{self, svg};
use octosurf::io::AtomicFile;
use octosurf::io::{self, WriteOptions, DEFAULT_CHUNK};
use octosurf::{Error, Result};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point file (.csv with `x,y[,z]` lines, or any point or mesh format octosurf reads).
    pub input: PathBuf,
    /// Output: a mesh (.off, .ply, .obj) or a drawing (.svg).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write a text encoding where the mesh format has one (PLY).
    #[arg(long)]
    pub ascii: bool,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.input], args.overwrite.force)?;
    let points = read_points(&args.input)?;
    let triangulation = delaunay::triangulate_xy(&points)
        .with_context(|| format!("triangulating {}", args.input.display()))?;
    if is_svg(&args.output) {
        write_text(&args.output, &svg::triangulation_svg(&triangulation))?;
    } else {
        let mesh = triangulation.to_terrain(&points)?;
        let options = WriteOptions { ascii: args.ascii };
        io::write_mesh(&args.output, &mesh, &options)?;
    }
    note!(
        "{} points, {} distinct ({} duplicates merged), {} triangles{}; wrote {}",
        points.len(),
        triangulation.vertices().len(),
        triangulation.duplicate_count(),
        triangulation.triangles().len(),
        if triangulation.is_degenerate() {
            " (all points collinear)"
        } else {
            ""
        },
        args.output.display()
    );
    if triangulation.triangles().is_empty() {
        return Ok(super::guard::empty_result(
            &args.output,
            "no triangle: the distinct points are fewer than 3 or all on one line",
        ));
    }
    Ok(ExitCode::SUCCESS)
}

/// True when `path` ends in `.svg` (any case).
pub(super) fn is_svg(path: &Path) -> bool {
    has_extension(path, "svg")
}

pub(super) fn has_extension(path: &Path, wanted: &str) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case(wanted))
}

/// Writes `text` to `path` atomically.
pub(super) fn write_text(path: &Path, text: &str) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(text.as_bytes())?;
    file.commit()
}

/// All positions of a point file: `.csv` parsed here, anything else through `io`.
///
/// # Errors
/// The reader's errors; for CSV, `Error::Syntax` naming the line that does not parse.
pub(super) fn read_points(path: &Path) -> Result<Vec<DVec3>> {
    if has_extension(path, "csv") {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        return parse_csv(path, &text);
    }
    let mut source = io::open_points(path)?;
    let mut chunk = PointChunk::for_schema(source.schema());
    let mut points = Vec::new();
    while source.read_chunk(&mut chunk, DEFAULT_CHUNK)? > 0 {
        points.extend_from_slice(&chunk.positions);
    }
    Ok(points)
}

/// Parses `x y [z]` lines separated by commas, semicolons, tabs or spaces. Blank lines and
/// `#` comments are skipped, and so is a first line that is not numeric (a header).
fn parse_csv(path: &Path, text: &str) -> Result<Vec<DVec3>> {
    let mut points = Vec::new();
    let mut seen_data = false;
    for (index, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let numbers: std::result::Result<Vec<f64>, _> =
            fields.iter().map(|f| f.parse::<f64>()).collect();
        let line_number = index as u64 + 1;
        let numbers = match numbers {
            Ok(n) => n,
            Err(_) if !seen_data && points.is_empty() => {
                seen_data = true;
                continue;
            }
            Err(e) => {
                return Err(Error::syntax(
                    path,
                    line_number,
                    format!("expected numbers `x,y[,z]`, got {line:?} ({e})"),
                ))
            }
        };
        seen_data = true;
        let point = match numbers[..] {
            [x, y] => DVec3::new(x, y, 0.0),
            [x, y, z] => DVec3::new(x, y, z),
            _ => {
                return Err(Error::syntax(
                    path,
                    line_number,
                    format!("expected 2 or 3 numbers, got {}", numbers.len()),
                ))
            }
        };
        if !point.is_finite() {
            return Err(Error::syntax(
                path,
                line_number,
                "coordinates must be finite",
            ));
        }
        points.push(point);
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_accepts_header_comments_and_separators() {
        let text = "x,y,z\n# comment\n1,2,3\n\n4;5\n6\t7 8\n";
        let points = parse_csv(Path::new("p.csv"), text).expect("valid");
        assert_eq!(
            points,
            [
                DVec3::new(1.0, 2.0, 3.0),
                DVec3::new(4.0, 5.0, 0.0),
                DVec3::new(6.0, 7.0, 8.0)
            ]
        );
    }

    #[test]
    fn csv_error_names_the_line() {
        let err = parse_csv(Path::new("p.csv"), "1,2\n3,oops\n").expect_err("bad line");
        assert!(err.to_string().starts_with("p.csv:2:"), "{err}");
        let err = parse_csv(Path::new("p.csv"), "1,2\n3,4,5,6\n").expect_err("4 numbers");
        assert!(err.to_string().contains("p.csv:2:"), "{err}");
        let err = parse_csv(Path::new("p.csv"), "1,inf\n").expect_err("infinite");
        assert!(err.to_string().contains("p.csv:1:"), "{err}");
    }
}
