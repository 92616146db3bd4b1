//! `octosurf extract --job DIR -o OUT`: the mesh of χ = iso over the job's octree, by dual
//! marching cubes (`octosurf::dmc`), after `octosurf ingest` and `octosurf solve`; each chunk
//! saved in `DIR/extract/` (resumable), then streamed into the output's writer.
//! `--task K --tasks N` only contours chunks `K mod N` (one task of an array job). With
//! `--trim` or `--min-component`, a component task per chunk (`octosurf::dmc::components`,
//! saved in `DIR/extract/components/`) follows, then the kept mesh is streamed: never held
//! whole. This file only turns arguments into calls; the output goes through the writers'
//! atomic files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use octosurf::dmc::job::{fingerprint, ExtractDir, ExtractState};
use octosurf::dmc::stream::output_schema;
use octosurf::dmc::trim::TrimOptions;
use octosurf::dmc::{AssemblyReport, DualGrid, ExtractOptions};
use octosurf::io::{create_sink, WriteOptions};
use octosurf::memory;
use octosurf::octree::store::OctreeStore;
use octosurf::poisson::{load_solution_within, Solution, SolveDir};
use octosurf::progress;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The job directory (ingested and solved).
    #[arg(long, value_name = "DIR")]
    pub job: PathBuf,
    /// Output mesh, by extension (not with --task).
    #[arg(short, long, required_unless_present = "task")]
    pub output: Option<PathBuf>,
    /// Depth of the parallel chunks, at most the octree's depth (the output does not depend
    /// on it); default: the depth whose chunks hold about 1536 nodes each, from the tree's
    /// level sizes (chunks about 64 finest cells wide on a densely sampled surface, a few
    /// chunks for a sparse tree). Only chunks holding leaves exist.
    #[arg(long, value_name = "C")]
    pub chunk_depth: Option<u8>,
    /// Write per-vertex normals from ∇χ.
    #[arg(long)]
    pub normals: bool,
    /// Write each vertex's sampling density (samples per finest cell) as a `density` property.
    #[arg(long)]
    pub density: bool,
    /// Write vertex colours (red, green, blue): the mean colour of the samples around each
    /// vertex. The job's inputs must have had colours.
    #[arg(long)]
    pub colors: bool,
    /// Drop the triangles with a corner of density below T (caps over unsampled holes).
    /// Done chunk by chunk (components joined across chunks), the mesh is never held whole.
    #[arg(long, value_name = "T")]
    pub trim: Option<f64>,
    /// With --trim: drop components with less than this fraction of the kept area.
    #[arg(long, default_value_t = 0.001, value_name = "FRACTION")]
    pub min_island: f64,
    /// Drop whole components with less than this fraction of the largest component's area
    /// (the small closed bubbles sparse regions make); 0 keeps them all. Without --trim the
    /// mesh stays closed and manifold.
    #[arg(long, default_value_t = DEFAULT_MIN_COMPONENT, value_name = "FRACTION")]
    pub min_component: f64,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,
    /// Memory budget, e.g. 512M or 4G (default: a quarter of RAM); the solution's big
    /// per-node arrays go to scratch files in DIR/solve/scratch/ to stay within it.
    #[arg(long, value_name = "SIZE")]
    pub memory: Option<String>,
    /// Only contour the chunks at positions K modulo N of the job's list of occupied chunks
    /// (saved in DIR/extract/), write no output: one task of a cluster array job; tasks may
    /// run at once, and a last run without --task assembles.
    #[arg(long, value_name = "K", requires = "tasks", conflicts_with = "output")]
    pub task: Option<u64>,
    /// With --task: the number of tasks N.
    #[arg(long, value_name = "N", requires = "task")]
    pub tasks: Option<u64>,
    /// With --task: run the component tasks of --trim / --min-component (chunks K mod N)
    /// instead of the contouring tasks; every chunk must be contoured first (a second
    /// array job after the first), and a last run without --task assembles.
    #[arg(long, requires = "task")]
    pub component_tasks: bool,
}

/// The default of `--min-component`: the bubbles of the bunny scan at depth 10 are single-leaf
/// sign flips of 8 triangles, at most 5.5e-7 of the main surface's area (none at depths 8, 9);
/// 1e-4 drops them with a margin of 10 or more at depths 8-10 (see the README).
pub const DEFAULT_MIN_COMPONENT: f64 = 1e-4;

/// What to extract besides positions and faces.
#[derive(Clone, Copy, Debug, Default)]
pub struct Extras {
    pub normals: bool,
    pub density: bool,
    pub colors: bool,
    /// Trimming and small-component removal (`None`: neither).
    pub trim: Option<TrimOptions>,
    /// Memory budget in bytes (`None`: everything in anonymous memory).
    pub memory: Option<u64>,
}

/// A solved job, ready to extract from (`solution` is `None` when it was not loaded).
struct Solved {
    solution: Option<Solution>,
    store: OctreeStore,
    dir: ExtractDir,
}

/// Where an extraction gets the solution from.
pub enum SolutionSource {
    /// Not needed (the component tasks and the assembly work from the chunk files).
    None,
    /// Loaded from the job's finished solve.
    Load,
    /// The one `solve_job` just returned for this job, in this process (`reconstruct`): the
    /// same `Solution` a load would give, without building the hierarchy again.
    Given(Box<Solution>),
}

/// Opens a solved job's extraction, with the solution from `source` (contouring needs it,
/// the component tasks and the assembly do not).
fn open_solved(
    job: &Path,
    chunk_depth: Option<u8>,
    extras: &Extras,
    source: SolutionSource,
) -> anyhow::Result<Solved> {
    let solve_dir = SolveDir::in_job(job);
    let state = solve_dir.load_state().with_context(|| {
        format!(
            "{} has no finished solve; run `octosurf solve --job {}` first",
            job.display(),
            job.display()
        )
    })?;
    if usize::from(state.levels_done) < state.level_counts.len() {
        anyhow::bail!(
            "{}: the solve is not finished ({} of {} levels); run `octosurf solve --job {}`",
            job.display(),
            state.levels_done,
            state.level_counts.len(),
            job.display()
        );
    }
    let state_bytes = std::fs::read(solve_dir.state_path())
        .with_context(|| format!("reading {}", solve_dir.state_path().display()))?;
    let solution = match source {
        SolutionSource::None => None,
        SolutionSource::Load => Some(load_solution_within(job, extras.memory)?),
        SolutionSource::Given(solution) => Some(*solution),
    };
    let iso = match (&solution, state.iso_bits) {
        (Some(solution), _) => solution.iso_value(),
        (None, Some(bits)) => f64::from_bits(bits),
        (None, None) => anyhow::bail!(
            "{}: the solve state has no iso-value; run `octosurf solve --job {}` again",
            solve_dir.state_path().display(),
            job.display()
        ),
    };
    let store = OctreeStore::open(&job.join("octree"))?;
    // Contouring looks the store and the solution up chunk by chunk, not in file order.
    store.advise_random_access();
    if let Some(solution) = &solution {
        solution.advise_random_access();
    }
    if let Some(c) = chunk_depth.filter(|&c| c > store.depth()) {
        anyhow::bail!(
            "--chunk-depth {c}: chunks can be at most as deep as the job's octree ({}); \
             leave it out for chunks sized to the tree",
            store.depth()
        );
    }
    let options = ExtractOptions {
        iso,
        inside_below: false,
        chunk_depth: chunk_depth.unwrap_or_else(|| octosurf::dmc::default_chunk_depth(&store)),
        normals: extras.normals,
        density: extras.density || extras.trim.is_some_and(|t| t.threshold.is_some()),
        colors: extras.colors,
    };
    if extras.colors && store.colors().is_none() {
        anyhow::bail!(
            "{}: the job's points have no colours (none of its inputs had red/green/blue)",
            job.display()
        );
    }
    let state = ExtractState::new(&options, store.depth(), fingerprint(&state_bytes));
    let dir = ExtractDir::prepare(job, state, &store)?;
    Ok(Solved {
        solution,
        store,
        dir,
    })
}

/// Contours the chunks `select` accepts that are not saved yet.
fn run_chunks(solved: &Solved, select: impl Fn(u64) -> bool + Sync) -> anyhow::Result<()> {
    let Some(solution) = &solved.solution else {
        anyhow::bail!("contouring needs the solution, which was not loaded");
    };
    let grid = DualGrid::new(&solved.store);
    let report = solved.dir.run_chunks(&grid, solution, select)?;
    if report.damaged > 0 {
        eprintln!(
            "octosurf: {} damaged chunk files in {} were recomputed",
            report.damaged,
            solved.dir.root().display()
        );
    }
    if progress::enabled() {
        eprintln!(
            "octosurf: {} chunks contoured, {} already done",
            report.contoured, report.reused
        );
    }
    Ok(())
}

/// Extracts the surface of a solved job into `output`, streamed chunk by chunk through the
/// output's writer (with `extras.trim`, after the component tasks), with the solution from
/// `source` (`Load` or `Given`). Returns the vertex and triangle counts written, the
/// anonymous memory in use once the solution was loaded (before any chunk was contoured),
/// and its peak while contouring and writing.
pub fn extract_job_to(
    job: &Path,
    chunk_depth: Option<u8>,
    extras: Extras,
    output: &Path,
    write: &WriteOptions,
    source: SolutionSource,
) -> anyhow::Result<(u64, u64, u64, u64)> {
    let solved = open_solved(job, chunk_depth, &extras, source)?;
    let loaded = memory::status().rss_anon;
    let sampler = memory::PeakSampler::start(Duration::from_millis(10));
    run_chunks(&solved, |_| true)?;
    // The chunk files hold everything the rest needs: free the solution for the parts.
    let solved = Solved {
        solution: None,
        ..solved
    };
    let header = solved.store.header();
    let map = |p| header.to_input(p);
    let job_dir = octosurf::job::JobDir::new(job);
    let assembly = octosurf::pipeline::record::AssemblyRecord::start(&job_dir, output)?;
    let mut sink;
    let report = match &extras.trim {
        None => {
            let schema = output_schema(&solved.dir.state().options);
            sink = create_sink(output, &schema, write)
                .with_context(|| format!("creating {}", output.display()))?;
            solved
                .dir
                .assemble_into(&map, &mut sink)
                .with_context(|| format!("writing {}", output.display()))?
        }
        Some(trim) => {
            let components = solved
                .dir
                .components(trim.threshold)?
                .with_part_cache(part_cache_bytes(&extras));
            let tasks = components.run_tasks(&map, |_| true)?;
            if progress::enabled() {
                eprintln!(
                    "octosurf: {} chunks' components found, {} already done",
                    tasks.contoured, tasks.reused
                );
            }
            let mut options = solved.dir.state().options;
            options.density = extras.density;
            let schema = output_schema(&options);
            sink = create_sink(output, &schema, write)
                .with_context(|| format!("creating {}", output.display()))?;
            let (clean, report) = components
                .assemble_into(
                    trim.min_island,
                    trim.min_component,
                    extras.density,
                    &map,
                    &mut sink,
                )
                .with_context(|| format!("writing {}", output.display()))?;
            if trim.threshold.is_some() {
                eprintln!(
                    "octosurf: trimmed {} low-density triangles and {} islands ({} triangles)",
                    clean.low_density_faces, clean.islands, clean.island_faces
                );
            }
            eprintln!(
                "octosurf: {} components kept, {} small ones dropped ({} triangles); \
                 graph of {} chunk components and {} links",
                clean.kept_components,
                clean.small_components,
                clean.small_component_faces,
                clean.graph_nodes,
                clean.graph_links
            );
            if let Some(stats) = components.cache_stats().filter(|_| progress::enabled()) {
                eprintln!(
                    "octosurf: chunk parts decoded {} times, {} reads from memory (at most {})",
                    stats.decoded,
                    stats.hits,
                    memory::format_size(stats.peak_bytes)
                );
            }
            report
        }
    };
    sink.finish()
        .with_context(|| format!("writing {}", output.display()))?;
    assembly.finish(&job_dir, report.vertices, report.triangles)?;
    report_splits(&report);
    Ok((report.vertices, report.triangles, loaded, sampler.finish()))
}

/// The decoded chunk parts the component tasks and their assembly may hold: a quarter of
/// the memory budget (the solution is freed before them), 256 MiB without one.
fn part_cache_bytes(extras: &Extras) -> u64 {
    extras.memory.map_or(256 << 20, |budget| budget / 4)
}

fn report_splits(report: &AssemblyReport) {
    if report.split_vertices > 0 {
        eprintln!("octosurf: split {} pinched vertices", report.split_vertices);
    }
}

/// The trimming of `--trim`, `--min-island` and `--min-component` (`None`: none asked for;
/// `--min-island` only applies with `--trim`).
pub fn trim_options(trim: Option<f64>, min_island: f64, min_component: f64) -> Option<TrimOptions> {
    (trim.is_some() || min_component > 0.0).then_some(TrimOptions {
        threshold: trim,
        min_island: if trim.is_some() { min_island } else { 0.0 },
        min_component,
    })
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let extras = Extras {
        normals: args.normals,
        density: args.density,
        colors: args.colors,
        trim: trim_options(args.trim, args.min_island, args.min_component),
        memory: Some(match &args.memory {
            Some(text) => memory::parse_size(text)?,
            None => memory::default_budget(),
        }),
    };
    if let (Some(task), Some(tasks)) = (args.task, args.tasks) {
        if tasks == 0 || task >= tasks {
            anyhow::bail!("--task {task} --tasks {tasks}: K must be below N");
        }
        if args.component_tasks {
            let Some(trim) = &extras.trim else {
                anyhow::bail!(
                    "--component-tasks: there are no component tasks without --trim or \
                     --min-component above 0"
                );
            };
            let solved = open_solved(&args.job, args.chunk_depth, &extras, SolutionSource::None)?;
            let header = solved.store.header();
            let map = |p| header.to_input(p);
            let components = solved
                .dir
                .components(trim.threshold)?
                .with_part_cache(part_cache_bytes(&extras));
            let report = components.run_tasks(&map, |k| k % tasks == task)?;
            eprintln!(
                "octosurf: component task {task} of {tasks} done in {:.2} s ({} chunks, {} \
                 already done)",
                start.elapsed().as_secs_f64(),
                report.contoured,
                report.reused
            );
            return Ok(ExitCode::SUCCESS);
        }
        let solved = open_solved(&args.job, args.chunk_depth, &extras, SolutionSource::Load)?;
        run_chunks(&solved, |k| k % tasks == task)?;
        eprintln!(
            "octosurf: task {task} of {tasks} done in {:.2} s",
            start.elapsed().as_secs_f64()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let Some(output) = &args.output else {
        anyhow::bail!("give -o OUT (or --task K --tasks N)");
    };
    let options = WriteOptions { ascii: args.ascii };
    let (vertices, triangles, loaded, peak) = extract_job_to(
        &args.job,
        args.chunk_depth,
        extras,
        output,
        &options,
        SolutionSource::Load,
    )?;
    eprintln!(
        "octosurf: {vertices} vertices, {triangles} triangles to {} in {:.2} s",
        output.display(),
        start.elapsed().as_secs_f64()
    );
    eprintln!(
        "octosurf: anonymous memory {} once the solution was loaded, peak {} while contouring \
         and writing ({} more)",
        memory::format_size(loaded),
        memory::format_size(peak),
        memory::format_size(peak.saturating_sub(loaded))
    );
    Ok(ExitCode::SUCCESS)
}
