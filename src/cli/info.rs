//! `octosurf info FILE`: what a point or mesh file holds, reading the header and streaming
//! the whole body once (positions for the bounding box, then the faces, so that `info`
//! refuses what `check` refuses). `octosurf info DIR` describes a job directory instead
//! (inputs, points, bounding box, depth, nodes per level, the progress of every stage and
//! where a killed run stopped, disk use). Output goes through one locked stdout whose
//! errors are returned, so a closed pipe ends the verb quietly (see `cli::report`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;

use octosurf::core::Aabb;
use octosurf::io::{self, SourceInfo};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A point or mesh file (.ply .off .obj .xyz .pcd .las .laz), or a job directory.
    pub file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Report {
    file: String,
    #[serde(flatten)]
    header: SourceInfo,
    points: u64,
    faces: Option<u64>,
    normals: bool,
    colors: bool,
    extras: Vec<String>,
    bounds_min: Option<[f64; 3]>,
    bounds_max: Option<[f64; 3]>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if args.file.is_dir() {
        return run_job(args);
    }
    let mut source = io::open_mesh(&args.file)?;
    let header = source.info();
    let schema = source.schema().clone();
    let (bounds, points) = io::scan_bounds(source.as_mut())
        .with_context(|| format!("reading {}", args.file.display()))?;
    let faces =
        count_faces(source.as_mut()).with_context(|| format!("reading {}", args.file.display()))?;
    let corner = |b: &Aabb, max: bool| {
        (!b.is_empty()).then(|| {
            if max {
                b.max.to_array()
            } else {
                b.min.to_array()
            }
        })
    };
    let report = Report {
        file: args.file.display().to_string(),
        header,
        points,
        faces,
        normals: schema.has_normals(),
        colors: schema.has_colors,
        extras: schema.extras.iter().map(|(n, _)| n.clone()).collect(),
        bounds_min: corner(&bounds, false),
        bounds_max: corner(&bounds, true),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        print_text(&mut out, &report)?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// Streams the faces (after the vertices) and counts them: `None` for point formats.
fn count_faces(source: &mut dyn io::MeshSource) -> octosurf::Result<Option<u64>> {
    let declared = source.face_count();
    let mut faces = octosurf::core::FaceList::new();
    let mut total = 0u64;
    while source.read_faces(&mut faces, io::DEFAULT_CHUNK)? > 0 {
        total += faces.len() as u64;
    }
    Ok(declared.map(|_| total))
}

fn print_text(out: &mut impl Write, r: &Report) -> std::io::Result<()> {
    writeln!(out, "file:      {}", r.file)?;
    writeln!(
        out,
        "format:    {} ({})",
        r.header.format, r.header.encoding
    )?;
    for c in &r.header.comments {
        writeln!(out, "header:    {c}")?;
    }
    for e in &r.header.elements {
        writeln!(out, "element:   {} × {}", e.name, e.count)?;
        for p in &e.properties {
            writeln!(out, "             {p}")?;
        }
    }
    writeln!(out, "points:    {}", r.points)?;
    if let Some(f) = r.faces {
        writeln!(out, "faces:     {f}")?;
    }
    writeln!(out, "normals:   {}", if r.normals { "yes" } else { "no" })?;
    writeln!(out, "colors:    {}", if r.colors { "yes" } else { "no" })?;
    if !r.extras.is_empty() {
        writeln!(out, "extras:    {}", r.extras.join(", "))?;
    }
    if let (Some(min), Some(max)) = (r.bounds_min, r.bounds_max) {
        writeln!(
            out,
            "bounds:    [{}, {}, {}] .. [{}, {}, {}]",
            min[0], min[1], min[2], max[0], max[1], max[2]
        )?;
    }
    Ok(())
}

fn run_job(args: &Args) -> anyhow::Result<ExitCode> {
    let summary = octosurf::pipeline::describe(&args.file)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &summary)?;
        writeln!(out)?;
        out.flush()?;
        return Ok(ExitCode::SUCCESS);
    }
    let show = |v: Option<u64>| v.map_or_else(|| "-".to_string(), |n| n.to_string());
    writeln!(out, "job:       {}", summary.job)?;
    for (i, input) in summary.inputs.iter().enumerate() {
        writeln!(
            out,
            "input {i}:   {} ({} bytes, {} points)",
            input.path,
            input.size,
            show(input.points)
        )?;
    }
    writeln!(
        out,
        "points:    {} stored of {} read",
        show(summary.points),
        show(summary.points_in)
    )?;
    writeln!(
        out,
        "dropped:   {} bad positions, {} bad normals, {} zero weights",
        show(summary.dropped_bad_positions),
        show(summary.dropped_bad_normals),
        show(summary.dropped_zero_weights)
    )?;
    let weighted = match summary.weighted {
        Some(true) => " (weighted store)",
        Some(false) => " (every point weighs 1)",
        None => "",
    };
    writeln!(
        out,
        "weights:   --confidence {}{weighted}",
        summary.confidence
    )?;
    if let (Some(min), Some(max)) = (summary.bounds_min, summary.bounds_max) {
        writeln!(
            out,
            "bounds:    [{}, {}, {}] .. [{}, {}, {}]",
            min[0], min[1], min[2], max[0], max[1], max[2]
        )?;
    }
    writeln!(out, "depth:     {}", summary.depth)?;
    for (d, n) in summary.nodes_per_level.iter().enumerate() {
        match summary.occupied_per_level.get(d) {
            Some(o) => writeln!(out, "level {d:2}:  {n} nodes, {o} with points")?,
            None => writeln!(out, "level {d:2}:  {n} nodes")?,
        }
    }
    for stage in &summary.status.stages {
        let begun = stage.state != octosurf::pipeline::StageState::NotStarted;
        let next = match (&stage.next, summary.status.running) {
            (Some(next), _) if !begun => format!("; starts at {next}"),
            (Some(next), None) => format!("; stopped before {next}"),
            (Some(next), Some(_)) => format!("; next {next}"),
            (None, _) => String::new(),
        };
        writeln!(out, "stage:     {}: {}{next}", stage.stage, stage.detail)?;
    }
    if let Some(position) = &summary.position {
        writeln!(out, "status:    {position}")?;
    }
    if let Some(flush) = &summary.store_flush {
        writeln!(out, "store:     {flush}")?;
    }
    writeln!(
        out,
        "disk:      {}",
        octosurf::memory::format_size(summary.disk_bytes)
    )?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}
