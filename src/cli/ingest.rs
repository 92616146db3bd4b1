//! `octosurf ingest INPUT... --job DIR`: stream point clouds into a job's octree store,
//! resumably, under a memory budget (see `octosurf::ingest`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use octosurf::ingest::{self, Confidence, FileInputs, Outcome};
use octosurf::memory;
use octosurf::normals::NormalsMode;
use octosurf::octree::SyncPolicy;
use octosurf::pipeline::params::DEFAULT_NORMALS_K;
use octosurf::pipeline::{Job, NormalsOptions};

/// `--normals`: what to do with inputs' normals before ingest (shared with `reconstruct`).
#[derive(Debug, clap::Args)]
pub struct NormalsArgs {
    /// auto: estimate normals where an input has none (and say so); estimate: for every input;
    /// keep: use the inputs' normals only; reorient: keep the inputs' normal directions but
    /// re-decide their signs (for unoriented or partly flipped normals).
    #[arg(long, value_enum, default_value_t = NormalsChoice::Auto, help_heading = "Normals")]
    pub normals: NormalsChoice,
    /// Neighbours per plane fit when estimating normals, 3 to 1024.
    #[arg(long, default_value_t = DEFAULT_NORMALS_K as u64, value_name = "K", value_parser = super::values::whole(3, 1024), help_heading = "Normals")]
    pub normals_k: u64,
    /// Sensor position that estimated or reoriented normals face: once for all inputs, or
    /// repeated, one per input in order. Without it, per-point sensor properties
    /// (sensor_x/y/z, vp_x/y/z, viewpoint_x/y/z) or a PCD VIEWPOINT are used, else MST.
    #[arg(long, value_name = "X,Y,Z", value_parser = super::normals::parse_point, allow_hyphen_values = true, help_heading = "Normals")]
    pub viewpoint: Vec<glam::DVec3>,
    /// Per-point sample weight for the solver (PoissonRecon's --confidence): auto = a float
    /// vertex property `confidence` where an input has one (estimated normals always do),
    /// else 1; none = every point weighs 1; or the name of a vertex property every input has.
    /// Weights must be finite and ≥ 0; points of weight 0 are dropped.
    #[arg(long, default_value = "auto", value_name = "auto|none|PROPERTY", value_parser = Confidence::parse, help_heading = "Normals")]
    pub confidence: Confidence,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NormalsChoice {
    Auto,
    Estimate,
    Keep,
    Reorient,
}

impl NormalsArgs {
    /// The library's normals options these arguments name.
    pub fn options(&self) -> NormalsOptions {
        NormalsOptions {
            mode: match self.normals {
                NormalsChoice::Auto => NormalsMode::Auto,
                NormalsChoice::Estimate => NormalsMode::Estimate,
                NormalsChoice::Keep => NormalsMode::Keep,
                NormalsChoice::Reorient => NormalsMode::Reorient,
            },
            k: self.normals_k as usize,
            viewpoints: self.viewpoint.clone(),
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Point clouds (.ply .xyz .pcd .las ...; normals are estimated where missing, see
    /// --normals), merged into one cloud; each point keeps its input's index.
    /// `synthetic:sphere:N` makes a test cloud of N points instead.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// The job directory (created if missing; an existing job is continued).
    #[arg(long, value_name = "DIR", help_heading = "Job")]
    pub job: PathBuf,
    /// Discard an existing job in DIR and start over (not with --task).
    #[arg(long, help_heading = "Job", conflicts_with = "task")]
    pub force: bool,
    /// Finest octree depth, 1 to 19 (the ingest closure packs a parent key and its child
    /// mask in 64 bits).
    #[arg(long, short, default_value_t = ingest::DEFAULT_DEPTH, value_name = "D", value_parser = depth_parser(), help_heading = "Octree")]
    pub depth: u8,
    /// Memory budget, e.g. 512M or 4G (default: 512M, less on a small machine or in a small cgroup).
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory, allow_hyphen_values = true, help_heading = "Resources")]
    pub memory: Option<u64>,
    /// When the finished store is flushed to disk: `later` (the solve flushes it in the
    /// background; if the machine restarts first, the store is rebuilt), `now` (before ingest
    /// returns, also on a job ingested earlier: slower, durable at once) or `never` (left to
    /// the kernel; a restart still means a rebuild).
    #[arg(long, value_name = "WHEN", default_value = "later", value_parser = SyncPolicy::parse, help_heading = "Resources")]
    pub sync: SyncPolicy,
    /// The same as --sync never (kept for scripts).
    #[arg(long, help_heading = "Resources", conflicts_with = "sync")]
    pub no_sync: bool,
    #[command(flatten)]
    pub normals: NormalsArgs,
    #[command(flatten)]
    pub cluster: super::tasks::TaskArgs,
    /// With --task: run the scan tasks instead (the first array: the counts and bounds of
    /// the inputs K mod N, each first given estimated normals when it has none and --normals
    /// asks, into DIR/normals/ as one process does; the spill tasks and the finish read them).
    #[arg(long, requires = "task", help_heading = "Cluster")]
    pub scan_tasks: bool,
    /// With --task: run the merge tasks instead (the third array, after the spill tasks: the
    /// runs' points of the K-th of N ranges of keys merged into the point columns and the
    /// nodes of the finer levels, a part per task in DIR/work/tasks/).
    #[arg(long, requires = "task", conflicts_with_all = ["scan_tasks", "closure_tasks"], help_heading = "Cluster")]
    pub merge_tasks: bool,
    /// With --task: run the closure tasks instead (the fourth array, after the merge tasks:
    /// the levels at positions K mod N, the finest at position 0, each joined from the merge
    /// tasks' parts and closed under its neighbourhoods, and at the last position the point
    /// columns joined); the finish then writes the store's header.
    #[arg(
        long,
        requires = "task",
        conflicts_with = "scan_tasks",
        help_heading = "Cluster"
    )]
    pub closure_tasks: bool,
}

/// `--depth D`: 1 to the deepest store octosurf builds (`MAX_BUILD_DEPTH`, 19).
pub fn depth_parser() -> clap::builder::RangedI64ValueParser<u8> {
    clap::value_parser!(u8).range(1..=i64::from(octosurf::octree::MAX_BUILD_DEPTH))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let inputs: Vec<&Path> = args.inputs.iter().map(PathBuf::as_path).collect();
    super::guard::check_inputs(&inputs)?;
    let _interrupt = super::resume::on_interrupt_keep(&args.job, false);
    if let Some((task, tasks)) = args.cluster.pair()? {
        return run_task(args, task, tasks);
    }
    let memory = super::memory_budget(args.memory);
    let sync = if args.no_sync {
        SyncPolicy::Never
    } else {
        args.sync
    };
    // One lock over the normals and the ingest: both write the job.
    let job = Job::create(&args.job)?
        .with_memory(memory)
        .with_sync(sync)
        .locked()?;
    let confidence = &args.normals.confidence;
    let prepared = job.normals(
        &args.inputs,
        &args.normals.options(),
        confidence,
        args.force,
    )?;
    let inputs = FileInputs::new(prepared.paths);
    match job.ingest_from(&inputs, args.depth, confidence, args.force)? {
        Outcome::AlreadyDone => {
            note!(
                "octosurf: {} is already ingested with these inputs and options; nothing to do",
                args.job.display()
            );
        }
        Outcome::Built(r) => {
            let rate = r.points_in as f64 / r.wall_seconds.max(1e-9);
            note!(
                "octosurf: ingested {} points ({} dropped: {} bad positions, {} zero normals, {} zero weights) into {} at depth {}",
                r.points_in,
                r.points_in - r.points_kept,
                r.dropped_bad_positions,
                r.dropped_bad_normals,
                r.dropped_zero_weights,
                args.job.display(),
                args.depth
            );
            note!("octosurf: {}", describe_weights(&r));
            note!(
                "octosurf: {:.2} s wall, {:.2} s CPU, {:.2} M points/s, peak anonymous memory {} (budget {})",
                r.wall_seconds,
                r.cpu_seconds,
                rate / 1e6,
                memory::format_size(r.peak_rss_anon),
                memory::format_size(r.memory_budget)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `--task K --tasks N`: one scan, spill, merge or closure task, under the job's shared lock.
fn run_task(args: &Args, task: u64, tasks: u64) -> anyhow::Result<ExitCode> {
    use octosurf::ingest::IngestPhase;
    let phase = if args.scan_tasks {
        IngestPhase::Scan
    } else if args.merge_tasks {
        IngestPhase::Merge
    } else if args.closure_tasks {
        IngestPhase::Closure
    } else {
        IngestPhase::Spill
    };
    let start = std::time::Instant::now();
    let job = Job::create(&args.job)?.with_memory(super::memory_budget(args.memory));
    // A scan task makes the normals of its own inputs that lack them; the spill tasks and
    // the finish read those companions.
    let own = args.scan_tasks.then_some((task, tasks));
    let paths = job.normals_task(&args.inputs, &args.normals.options(), own)?;
    let inputs = FileInputs::new(paths);
    let report = job
        .ingest_task(
            &inputs,
            args.depth,
            &args.normals.confidence,
            phase,
            (task, tasks),
        )
        .map_err(|e| in_task_words(e, args))?;
    if report.finished {
        note!(
            "octosurf: {} is already ingested; {} task {task} of {tasks} has nothing to do",
            args.job.display(),
            phase.name()
        );
    } else {
        note!(
            "octosurf: ingest {} task {task} of {tasks} done in {:.2} s ({} units, {} already done, {} points read)",
            phase.name(),
            start.elapsed().as_secs_f64(),
            report.done,
            report.reused,
            report.points_read
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// A task's error, with what to do for an input without normals (only under
/// `--normals keep`: otherwise its scan task estimates them).
fn in_task_words(error: octosurf::Error, args: &Args) -> anyhow::Error {
    if matches!(error, octosurf::Error::Unsupported { .. })
        && error.to_string().contains("no normals")
    {
        return anyhow::anyhow!(
            "{error}\n--task with --normals keep reads the inputs' own normals; leave --normals \
             at auto for the scan tasks to estimate them (every task of job {} with the same \
             --normals options)",
            args.job.display()
        );
    }
    error.into()
}

/// Says how many points were dropped and why, when any were (`reconstruct`; `ingest`'s
/// summary line says it too).
pub fn say_dropped(r: &ingest::IngestReport) {
    let dropped = r.points_in - r.points_kept;
    if dropped > 0 {
        note!(
            "octosurf: dropped {dropped} of {} points: {} with a NaN or infinite coordinate, {} \
             with a zero or non-finite normal, {} of weight 0",
            r.points_in,
            r.dropped_bad_positions,
            r.dropped_bad_normals,
            r.dropped_zero_weights
        );
    }
}

/// One line saying what weighs the points of an ingest.
pub fn describe_weights(r: &ingest::IngestReport) -> String {
    let mut names: Vec<&str> = r
        .weight_properties
        .iter()
        .flatten()
        .map(String::as_str)
        .collect();
    names.dedup();
    match (names.is_empty(), r.weighted) {
        (true, _) => "sample weights: every point weighs 1".into(),
        (false, false) => format!(
            "sample weights: property {} is 1 for every kept point (an unweighted store)",
            names.join(", ")
        ),
        (false, true) => {
            let weighed = r.weight_properties.iter().filter(|p| p.is_some()).count();
            let total = r.weight_properties.len();
            let others = if weighed == total {
                String::new()
            } else {
                format!(" in {weighed} of {total} inputs (the others weigh 1)")
            };
            format!(
                "sample weights: vertex property {}{others}",
                names.join(", ")
            )
        }
    }
}
