//! `octosurf check MESH [--json] [--self-intersections] [--require P,...]`: reads a mesh
//! whole and prints `mesh::check`'s report (and `mesh::self_intersections`'), as text or as
//! one JSON object.
//!
//! The exit code is 0 whatever the report says, unless `--require` names properties the
//! mesh lacks (then 4, with what is missing on stderr, so it can gate a pipeline); a file
//! that cannot be read is an error (1). This file only formats; the checks are the
//! library's (`octosurf::mesh::check`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;

use octosurf::mesh::{self, IntersectionReport, MeshReport};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A mesh file (.ply .off .obj).
    pub mesh: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also look for faces that cross or touch each other (exact predicates; slower).
    #[arg(long)]
    pub self_intersections: bool,
    /// Exit with code 4 unless the mesh has all of these (comma-separated), saying which it
    /// lacks on stderr.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "PROPERTY,...")]
    pub require: Vec<Requirement>,
}

/// What `--require` can ask of a mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Requirement {
    /// Closed and manifold: no boundary edge, no non-manifold edge or vertex, some face.
    Watertight,
    /// No non-manifold edge or vertex (boundaries allowed).
    Manifold,
    /// Every edge traversed in opposite directions by its two faces.
    Oriented,
}

/// What `report` lacks of `required`, in words (empty when nothing).
fn shortfalls(required: &[Requirement], r: &MeshReport) -> Vec<String> {
    let mut missing = Vec::new();
    for requirement in required {
        match requirement {
            Requirement::Watertight if !r.watertight => missing.push(format!(
                "not watertight ({} boundary edges, {} non-manifold edges, {} non-manifold \
                 vertices, {} faces)",
                r.boundary_edges, r.nonmanifold_edges, r.nonmanifold_vertices, r.faces
            )),
            Requirement::Manifold if r.nonmanifold_edges > 0 || r.nonmanifold_vertices > 0 => {
                missing.push(format!(
                    "not manifold ({} non-manifold edges, {} non-manifold vertices)",
                    r.nonmanifold_edges, r.nonmanifold_vertices
                ))
            }
            Requirement::Oriented if !r.oriented => missing.push(format!(
                "not oriented ({} inconsistent edges)",
                r.inconsistent_edges
            )),
            _ => {}
        }
    }
    missing
}

#[derive(Serialize)]
struct Output<'a> {
    file: String,
    #[serde(flatten)]
    report: &'a MeshReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    self_intersections: Option<IntersectionReport>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let poly = octosurf::io::read_mesh(&args.mesh)
        .with_context(|| format!("reading {}", args.mesh.display()))?;
    let report = mesh::check(&poly);
    let crossings = args
        .self_intersections
        .then(|| mesh::self_intersections(&poly));
    let mut out = std::io::stdout().lock();
    if args.json {
        let output = Output {
            file: args.mesh.display().to_string(),
            report: &report,
            self_intersections: crossings,
        };
        serde_json::to_writer_pretty(&mut out, &output)?;
        writeln!(out)?;
    } else {
        write_text(&mut out, &args.mesh.display().to_string(), &report)?;
        if let Some(c) = &crossings {
            writeln!(out, "self-intersecting face pairs: {}", c.pairs)?;
            for (a, b) in &c.examples {
                writeln!(out, "  faces {a} and {b}")?;
            }
        }
    }
    out.flush()?;
    let missing = shortfalls(&args.require, &report);
    if !missing.is_empty() {
        let _ = writeln!(
            std::io::stderr(),
            "octosurf: {} is {}",
            args.mesh.display(),
            missing.join(", ")
        );
        return Ok(ExitCode::from(super::exit::REQUIREMENT_NOT_MET));
    }
    Ok(ExitCode::SUCCESS)
}

/// How many components the text report lists.
const COMPONENTS_SHOWN: usize = 10;

/// How many pinched (non-manifold) vertices the text report lists.
const PINCHES_SHOWN: usize = 10;

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

fn write_text(out: &mut impl Write, file: &str, r: &MeshReport) -> std::io::Result<()> {
    writeln!(out, "file:                 {file}")?;
    writeln!(out, "vertices:             {}", r.vertices)?;
    writeln!(out, "faces:                {}", r.faces)?;
    writeln!(out, "edges:                {}", r.edges)?;
    writeln!(out, "boundary edges:       {}", r.boundary_edges)?;
    writeln!(out, "non-manifold edges:   {}", r.nonmanifold_edges)?;
    writeln!(out, "non-manifold vertices: {}", r.nonmanifold_vertices)?;
    for p in r.pinched_vertices.iter().take(PINCHES_SHOWN) {
        let [x, y, z] = p.position;
        writeln!(
            out,
            "  pinched vertex {} at ({x}, {y}, {z}): {} fans of faces meet there",
            p.vertex, p.fans
        )?;
    }
    if r.nonmanifold_vertices > PINCHES_SHOWN {
        writeln!(
            out,
            "  ... {} more (all in --json, up to {})",
            r.nonmanifold_vertices - PINCHES_SHOWN,
            mesh::MAX_PINCHED_DETAILS
        )?;
    }
    writeln!(out, "inconsistent edges:   {}", r.inconsistent_edges)?;
    writeln!(out, "degenerate faces:     {}", r.degenerate_faces)?;
    writeln!(out, "duplicate faces:      {}", r.duplicate_faces)?;
    if r.out_of_range_faces > 0 {
        writeln!(out, "out-of-range faces:   {}", r.out_of_range_faces)?;
    }
    writeln!(out, "isolated vertices:    {}", r.isolated_vertices)?;
    writeln!(out, "components:           {}", r.components)?;
    writeln!(out, "euler (V-E+F):        {}", r.euler)?;
    let genus = r
        .genus
        .map_or("n/a (not closed, manifold and oriented)".to_string(), |g| {
            g.to_string()
        });
    writeln!(out, "genus:                {genus}")?;
    writeln!(out, "watertight:           {}", yes_no(r.watertight))?;
    writeln!(out, "oriented:             {}", yes_no(r.oriented))?;
    writeln!(out, "area:                 {}", r.area)?;
    if let Some(volume) = r.volume {
        writeln!(out, "volume:               {volume}")?;
    }
    if r.components > 1 {
        for (i, c) in r
            .component_details
            .iter()
            .take(COMPONENTS_SHOWN)
            .enumerate()
        {
            let genus = c.genus.map_or("-".to_string(), |g| g.to_string());
            writeln!(
                out,
                "  component {i}: {} vertices, {} faces, euler {}, {}, genus {genus}",
                c.vertices,
                c.faces,
                c.euler,
                if c.closed { "closed" } else { "open" }
            )?;
        }
        if r.components > COMPONENTS_SHOWN {
            writeln!(out, "  ... {} more", r.components - COMPONENTS_SHOWN)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use octosurf::core::PolyMesh;

    #[test]
    fn text_report_names_boundary_and_genus() {
        let square = PolyMesh::from_triangles(
            vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y],
            &[[0, 1, 2], [0, 2, 3]],
        );
        let mut text = Vec::new();
        write_text(&mut text, "square.ply", &mesh::check(&square)).expect("writes");
        let text = String::from_utf8(text).expect("utf-8");
        assert!(text.contains("boundary edges:       4"), "{text}");
        assert!(text.contains("genus:                n/a"), "{text}");
        assert!(text.contains("watertight:           no"), "{text}");
        assert!(!text.contains("volume"), "{text}");
        let report = mesh::check(&square);
        let all = [
            Requirement::Watertight,
            Requirement::Manifold,
            Requirement::Oriented,
        ];
        let missing = shortfalls(&all, &report);
        assert_eq!(missing.len(), 1, "{missing:?}");
        assert!(
            missing[0].starts_with("not watertight (4 boundary edges"),
            "{missing:?}"
        );
    }
}
