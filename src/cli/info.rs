//! `octosurf info FILE`: what a point or mesh file holds, reading the header and streaming
//! the positions once for the bounding box. `octosurf info DIR` describes a job directory
//! instead (inputs, points, bounding box, depth, nodes per level, the progress of every
//! stage and where a killed run stopped, disk use).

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
    let faces = source.face_count();
    let (bounds, points) = io::scan_bounds(source.as_mut())
        .with_context(|| format!("reading {}", args.file.display()))?;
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
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report);
    }
    Ok(ExitCode::SUCCESS)
}

fn print_text(r: &Report) {
    println!("file:      {}", r.file);
    println!("format:    {} ({})", r.header.format, r.header.encoding);
    for c in &r.header.comments {
        println!("header:    {c}");
    }
    for e in &r.header.elements {
        println!("element:   {} × {}", e.name, e.count);
        for p in &e.properties {
            println!("             {p}");
        }
    }
    println!("points:    {}", r.points);
    if let Some(f) = r.faces {
        println!("faces:     {f}");
    }
    println!("normals:   {}", if r.normals { "yes" } else { "no" });
    println!("colors:    {}", if r.colors { "yes" } else { "no" });
    if !r.extras.is_empty() {
        println!("extras:    {}", r.extras.join(", "));
    }
    if let (Some(min), Some(max)) = (r.bounds_min, r.bounds_max) {
        println!(
            "bounds:    [{}, {}, {}] .. [{}, {}, {}]",
            min[0], min[1], min[2], max[0], max[1], max[2]
        );
    }
}

fn run_job(args: &Args) -> anyhow::Result<ExitCode> {
    let summary = octosurf::pipeline::describe(&args.file)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(ExitCode::SUCCESS);
    }
    let show = |v: Option<u64>| v.map_or_else(|| "-".to_string(), |n| n.to_string());
    println!("job:       {}", summary.job);
    for (i, input) in summary.inputs.iter().enumerate() {
        println!(
            "input {i}:   {} ({} bytes, {} points)",
            input.path,
            input.size,
            show(input.points)
        );
    }
    println!(
        "points:    {} stored of {} read",
        show(summary.points),
        show(summary.points_in)
    );
    println!(
        "dropped:   {} bad positions, {} bad normals, {} zero weights",
        show(summary.dropped_bad_positions),
        show(summary.dropped_bad_normals),
        show(summary.dropped_zero_weights)
    );
    let weighted = match summary.weighted {
        Some(true) => " (weighted store)",
        Some(false) => " (every point weighs 1)",
        None => "",
    };
    println!("weights:   --confidence {}{weighted}", summary.confidence);
    if let (Some(min), Some(max)) = (summary.bounds_min, summary.bounds_max) {
        println!(
            "bounds:    [{}, {}, {}] .. [{}, {}, {}]",
            min[0], min[1], min[2], max[0], max[1], max[2]
        );
    }
    println!("depth:     {}", summary.depth);
    for (d, n) in summary.nodes_per_level.iter().enumerate() {
        match summary.occupied_per_level.get(d) {
            Some(o) => println!("level {d:2}:  {n} nodes, {o} with points"),
            None => println!("level {d:2}:  {n} nodes"),
        }
    }
    for stage in &summary.status.stages {
        let next = match (&stage.next, summary.status.running) {
            (Some(next), None) => format!("; stopped before {next}"),
            (Some(next), Some(_)) => format!("; next {next}"),
            (None, _) => String::new(),
        };
        println!("stage:     {}: {}{next}", stage.stage, stage.detail);
    }
    if let Some(position) = &summary.position {
        println!("status:    {position}");
    }
    if let Some(flush) = &summary.store_flush {
        println!("store:     {flush}");
    }
    println!(
        "disk:      {}",
        octosurf::memory::format_size(summary.disk_bytes)
    );
    Ok(ExitCode::SUCCESS)
}
