//! `octosurf contour`: isocontours of a 2-D grid (PGM image or CSV) by marching squares or
//! marching triangles, written as JSON polylines or as an SVG drawing over the grey image.
//!
//! The contouring is `octosurf::grid::squares`; this file only reads arguments and renders.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use octosurf::grid::{contour, image2d, Grid2, Polyline, SquareMethod};
use octosurf::io::AtomicFile;

/// How cells are cut.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Method {
    /// Marching squares, saddles decided by the cell's centre value.
    Squares,
    /// Each cell split into two triangles (no ambiguous case).
    Triangles,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The grid: a PGM image (P2/P5, 8- or 16-bit) or a CSV of numbers.
    pub grid: PathBuf,
    /// Iso-level, within the grid's values; repeat for several contours.
    #[arg(long, required = true, allow_negative_numbers = true, value_parser = super::values::finite)]
    pub level: Vec<f64>,
    /// Output: `.json` (polylines in grid coordinates) or `.svg` (for looking at).
    #[arg(short, long)]
    pub output: PathBuf,
    /// How cells are cut.
    #[arg(long, value_enum, default_value = "squares")]
    pub method: Method,
    #[command(flatten)]
    pub overwrite: super::guard::Overwrite,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    super::guard::check_output(&args.output, &[&args.grid], args.overwrite.force)?;
    let grid = image2d::read_grid2(&args.grid)?;
    super::guard::check_levels(&args.level, grid.values().iter().copied(), &args.grid)?;
    let method = match args.method {
        Method::Squares => SquareMethod::Squares,
        Method::Triangles => SquareMethod::Triangles,
    };
    let contours: Vec<(f64, Vec<Polyline>)> = args
        .level
        .iter()
        .map(|&level| (level, contour(&grid, level, method)))
        .collect();
    let ext = args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let text = match ext.as_str() {
        "json" => to_json(&contours)?,
        "svg" => to_svg(&grid, &contours)?,
        _ => bail!(
            "{}: output must end in .json or .svg",
            args.output.display()
        ),
    };
    let mut file = AtomicFile::create(&args.output)?;
    file.write_all(text.as_bytes())?;
    file.commit()?;
    if contours.iter().all(|(_, lines)| lines.is_empty()) {
        return Ok(super::guard::empty_result(
            &args.output,
            "no cell of the grid crosses the levels",
        ));
    }
    if !super::bars::enabled() {
        return Ok(ExitCode::SUCCESS);
    }
    for (level, lines) in &contours {
        let closed = lines.iter().filter(|l| l.closed).count();
        note!(
            "level {level}: {closed} closed, {} open",
            lines.len() - closed
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// `{"polylines": [{"level": c, "closed": bool, "points": [[x, y], ...]}, ...]}`.
fn to_json(contours: &[(f64, Vec<Polyline>)]) -> anyhow::Result<String> {
    let polylines: Vec<serde_json::Value> = contours
        .iter()
        .flat_map(|(level, lines)| {
            lines.iter().map(move |l| {
                serde_json::json!({
                    "level": level,
                    "closed": l.closed,
                    "points": l.points.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>(),
                })
            })
        })
        .collect();
    Ok(serde_json::to_string(
        &serde_json::json!({ "polylines": polylines }),
    )?)
}

/// The grid as a grey PNG (min black, max white) under the contours, one colour per level.
fn to_svg(grid: &Grid2, contours: &[(f64, Vec<Polyline>)]) -> anyhow::Result<String> {
    let (w, h) = (grid.width(), grid.height());
    let scale = (800.0 / w.max(h) as f64).clamp(1.0, 40.0);
    let mut svg = String::new();
    writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.0}" height="{:.0}" viewBox="-0.5 -0.5 {w} {h}">"#,
        w as f64 * scale,
        h as f64 * scale
    )?;
    writeln!(
        svg,
        r#"<image x="-0.5" y="-0.5" width="{w}" height="{h}" style="image-rendering:pixelated" href="data:image/png;base64,{}"/>"#,
        base64(&grey_png(grid)?)
    )?;
    const COLOURS: [&str; 6] = [
        "#e41a1c", "#377eb8", "#4daf4a", "#984ea3", "#ff7f00", "#a65628",
    ];
    for (k, (_, lines)) in contours.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        for line in lines {
            let tag = if line.closed { "polygon" } else { "polyline" };
            let points: Vec<String> = line
                .points
                .iter()
                .map(|p| format!("{:.4},{:.4}", p.x, p.y))
                .collect();
            writeln!(
                svg,
                r#"<{tag} points="{}" fill="none" stroke="{colour}" stroke-width="{:.3}"/>"#,
                points.join(" "),
                1.5 / scale
            )?;
        }
    }
    svg.push_str("</svg>\n");
    Ok(svg)
}

fn grey_png(grid: &Grid2) -> anyhow::Result<Vec<u8>> {
    let finite = grid.values().iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let span = if hi > lo { hi - lo } else { 1.0 };
    let pixels: Vec<u8> = grid
        .values()
        .iter()
        .map(|&v| {
            if v.is_finite() {
                ((v - lo) / span * 255.0).round() as u8
            } else {
                0
            }
        })
        .collect();
    let mut bytes = Vec::new();
    let width = u32::try_from(grid.width()).context("grid too wide for PNG")?;
    let height = u32::try_from(grid.height()).context("grid too tall for PNG")?;
    let mut encoder = png::Encoder::new(&mut bytes, width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.write_header()?.write_image_data(&pixels)?;
    Ok(bytes)
}

/// Standard base64 with padding.
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foo"), "Zm9v");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }
}
