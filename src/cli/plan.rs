//! `octosurf plan INPUT... --job DIR -o OUT [options] --slurm|--local`: a job's whole run as
//! stages of tasks on a shared job directory: the ingest's scan, spill, merge and closure
//! tasks and its finish, the solve's coarse levels, its slab tasks and their assembly (or one solve), the extraction's chunk
//! tasks, the component tasks (with --trim or --min-component), the assembly tasks (a piece of the
//! mesh each) and their finish into OUT. `--slurm` writes batch scripts into
//! `DIR/slurm/` (`octosurf::plan::slurm`) and prints the one `sbatch` command that submits
//! the chain; `--local` prints the same plan as shell commands for one machine. This file
//! turns the options into each stage's command line; it runs nothing.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use octosurf::plan::slurm::{self, SlurmOptions};
use octosurf::plan::{Plan, PlanStage, TASK};
use octosurf::poisson::{Boundary, Degree};

use super::ingest::{NormalsArgs, NormalsChoice};
use super::solve::SolverArgs;

#[derive(Debug, clap::Args)]
#[command(group = clap::ArgGroup::new("where").required(true).args(["slurm", "local"]))]
pub struct Args {
    /// Point clouds (as `ingest`: the scan tasks estimate the normals of inputs without them).
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// The job directory every task shares (on a file system all nodes see).
    #[arg(long, value_name = "DIR")]
    pub job: PathBuf,
    /// The output mesh, by extension.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Finest octree depth.
    #[arg(long, short, default_value_t = octosurf::ingest::DEFAULT_DEPTH, value_parser = super::ingest::depth_parser())]
    pub depth: u8,
    /// Every task's memory budget (octosurf's --memory), e.g. 4G; with --slurm also each
    /// task's --mem unless --mem is given (then --memory defaults to it). With --local
    /// the commands' default (512M, less on a small machine or in a small cgroup) when left out.
    #[arg(long, value_name = "SIZE", value_parser = super::values::memory)]
    pub memory: Option<u64>,
    /// The inputs' normals and sample weights, as `ingest`'s.
    #[command(flatten)]
    pub normals: NormalsArgs,
    #[command(flatten)]
    pub solver: SolverArgs,
    /// Write per-vertex normals (as `extract --vertex-normals`).
    #[arg(long = "vertex-normals")]
    pub vertex_normals: bool,
    /// Write each vertex's sampling density (as `extract --density`).
    #[arg(long)]
    pub density: bool,
    /// Write vertex colours (as `extract --colors`).
    #[arg(long)]
    pub colors: bool,
    /// Drop triangles of density below T (as `extract --trim`).
    #[arg(long, value_name = "T", value_parser = super::values::non_negative)]
    pub trim: Option<f64>,
    /// As `extract --min-island`.
    #[arg(long, value_name = "FRACTION", value_parser = super::values::fraction)]
    pub min_island: Option<f64>,
    /// As `extract --min-component` (0: no component tasks).
    #[arg(long, value_name = "FRACTION", value_parser = super::values::fraction)]
    pub min_component: Option<f64>,
    /// As `extract --chunk-depth`.
    #[arg(long, value_name = "C")]
    pub chunk_depth: Option<u8>,
    /// Write ASCII where the format has both encodings.
    #[arg(long)]
    pub ascii: bool,
    /// As `extract --double`: the mesh's coordinates as doubles (f64), not floats.
    #[arg(long)]
    pub double: bool,
    /// Tasks per stage (the scan tasks: at most one per input).
    #[arg(long, default_value_t = 4, value_name = "N", value_parser = super::values::whole(1, 100_000), help_heading = "Plan")]
    pub tasks: u64,
    /// Slab tasks of the solve (the coarse levels once, the fine levels on z-slabs with
    /// halos; default: --tasks); 1 solves in one process, and the mesh is then the bytes of
    /// one `reconstruct` (slab tasks agree with it within 1.02 × its error).
    #[arg(long, value_name = "S", value_parser = clap::value_parser!(u32).range(1..=65_536), help_heading = "Plan")]
    pub solve_tasks: Option<u32>,
    /// Write Slurm batch scripts into DIR/slurm/ and print the sbatch command that submits
    /// them as one chain of array jobs.
    #[arg(long, help_heading = "Plan")]
    pub slurm: bool,
    /// Print the plan as shell commands for this machine (one after the other, with a GNU
    /// parallel line for each stage of tasks).
    #[arg(long, help_heading = "Plan")]
    pub local: bool,
    /// Slurm partition.
    #[arg(long, value_name = "P", requires = "slurm", help_heading = "Plan")]
    pub partition: Option<String>,
    /// Slurm time limit of each task (e.g. 02:00:00).
    #[arg(long, value_name = "T", requires = "slurm", help_heading = "Plan")]
    pub time: Option<String>,
    /// Slurm memory of each task (default: --memory).
    #[arg(long, value_name = "M", requires = "slurm", value_parser = super::values::memory, help_heading = "Plan")]
    pub mem: Option<u64>,
    /// Slurm account.
    #[arg(long, value_name = "A", requires = "slurm", help_heading = "Plan")]
    pub account: Option<String>,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let memory = match (args.slurm, args.memory, args.mem) {
        (true, None, None) => {
            anyhow::bail!("--slurm: give --memory (every task's budget, and its --mem) or --mem")
        }
        (_, Some(m), _) | (true, None, Some(m)) => Some(m),
        (false, None, _) => None,
    };
    let job = absolute(&args.job)?;
    let plan = Plan {
        job: job.clone(),
        stages: stages(args, &job, memory)?,
    };
    if args.local {
        print!("{}", plan.local_script());
        return Ok(ExitCode::SUCCESS);
    }
    let options = SlurmOptions {
        partition: args.partition.clone(),
        time: args.time.clone(),
        mem: args.mem.or(memory).unwrap_or_default(),
        account: args.account.clone(),
    };
    std::fs::create_dir_all(&job).with_context(|| format!("creating {}", job.display()))?;
    let command = slurm::write_scripts(&plan, &options)?;
    note!(
        "octosurf: wrote the scripts of {} stages into {}; submit them with:",
        plan.stages.len(),
        plan.slurm_dir().display()
    );
    println!("{command}");
    Ok(ExitCode::SUCCESS)
}

fn absolute(path: &Path) -> anyhow::Result<PathBuf> {
    std::path::absolute(path)
        .with_context(|| format!("{}: cannot make it absolute", path.display()))
}

/// A size as `--memory` reads it back exactly: `4G`, `1536M` or bytes.
fn size_word(bytes: u64) -> String {
    match bytes {
        b if b % (1 << 30) == 0 => format!("{}G", b >> 30),
        b if b % (1 << 20) == 0 => format!("{}M", b >> 20),
        b => b.to_string(),
    }
}

fn text(path: &Path) -> String {
    path.display().to_string()
}

/// Every stage's command line.
fn stages(args: &Args, job: &Path, memory: Option<u64>) -> anyhow::Result<Vec<PlanStage>> {
    let exe = std::env::current_exe().context("finding the octosurf binary")?;
    let program = |verb: &str| vec![text(&exe), verb.to_string(), "--job".into(), text(job)];
    let with_memory = |mut argv: Vec<String>| {
        if let Some(m) = memory {
            argv.extend(["--memory".into(), size_word(m)]);
        }
        argv
    };
    let tasks_of = |n: u64, mut argv: Vec<String>| {
        argv.extend([
            "--task".into(),
            TASK.into(),
            "--tasks".into(),
            n.to_string(),
        ]);
        argv
    };
    let n = args.tasks;
    let mut ingest = program("ingest");
    for input in &args.inputs {
        let name = input.to_string_lossy();
        ingest.push(if name.starts_with("synthetic:") {
            name.into_owned()
        } else {
            text(&absolute(input)?)
        });
    }
    ingest.extend(["--depth".into(), args.depth.to_string()]);
    ingest.extend(normals_args(&args.normals));
    let ingest = with_memory(ingest);
    let scan_tasks = n.min(args.inputs.len() as u64);
    let mut stages = vec![
        PlanStage {
            name: "ingest-scan".into(),
            what: "the inputs' counts and bounds, an input per task".into(),
            tasks: Some(scan_tasks),
            args: [
                tasks_of(scan_tasks, ingest.clone()),
                vec!["--scan-tasks".into()],
            ]
            .concat(),
        },
        PlanStage {
            name: "ingest-spill".into(),
            what: "the inputs cut into pieces, each sorted into a run".into(),
            tasks: Some(n),
            args: tasks_of(n, ingest.clone()),
        },
        PlanStage {
            name: "ingest-merge".into(),
            what: "the runs' points of range K of the keys merged into a part".into(),
            tasks: Some(n),
            args: [tasks_of(n, ingest.clone()), vec!["--merge-tasks".into()]].concat(),
        },
        PlanStage {
            name: "ingest-closure".into(),
            what: "the levels K mod N closed (and the point columns joined)".into(),
            tasks: Some(n),
            args: [tasks_of(n, ingest.clone()), vec!["--closure-tasks".into()]].concat(),
        },
        PlanStage {
            name: "ingest".into(),
            what: "the tasks' files adopted: the octree store".into(),
            tasks: None,
            args: ingest,
        },
    ];
    let solve = with_memory(
        [
            program("solve"),
            solver_args(&args.solver),
            vec!["--keep-hierarchy".into()],
        ]
        .concat(),
    );
    let slabs = args.solve_tasks.map_or(n, u64::from);
    if slabs > 1 {
        stages.push(PlanStage {
            name: "solve-coarse".into(),
            what: "the coarse levels the slab tasks share, solved once".into(),
            tasks: None,
            args: with_memory(
                [
                    program("solve"),
                    solver_args(&args.solver),
                    vec!["--coarse-levels".into()],
                ]
                .concat(),
            ),
        });
        stages.push(PlanStage {
            name: "solve-slabs".into(),
            what: "the fine levels on z-slab K with its halo".into(),
            tasks: Some(slabs),
            args: tasks_of(
                slabs,
                with_memory([program("solve"), solver_args(&args.solver)].concat()),
            ),
        });
        stages.push(PlanStage {
            name: "solve".into(),
            what: "the slabs assembled into the solve".into(),
            tasks: None,
            args: solve,
        });
    } else {
        stages.push(PlanStage {
            name: "solve".into(),
            what: "the screened Poisson solve, level by level".into(),
            tasks: None,
            args: solve,
        });
    }
    let extract = with_memory([program("extract"), extract_args(args)].concat());
    stages.push(PlanStage {
        name: "extract".into(),
        what: "dual marching cubes, the chunks K mod N".into(),
        tasks: Some(n),
        args: tasks_of(n, extract.clone()),
    });
    let cleans = args.trim.is_some()
        || args
            .min_component
            .unwrap_or(octosurf::pipeline::params::DEFAULT_MIN_COMPONENT)
            > 0.0;
    if cleans {
        stages.push(PlanStage {
            name: "components".into(),
            what: "trimming and the components of the chunks K mod N".into(),
            tasks: Some(n),
            args: [
                tasks_of(n, extract.clone()),
                vec!["--component-tasks".into()],
            ]
            .concat(),
        });
    }
    let mut pieces = [tasks_of(n, extract), vec!["--assembly-tasks".into()]].concat();
    if args.double {
        pieces.push("--double".into());
    }
    stages.push(PlanStage {
        name: "assemble-pieces".into(),
        what: "the mesh's part of the chunks in range K of N, into a piece".into(),
        tasks: Some(n),
        args: pieces,
    });
    let mut assemble = [
        program("extract"),
        vec!["-o".into(), text(&absolute(&args.output)?)],
        extract_args(args),
    ]
    .concat();
    if args.ascii {
        assemble.push("--ascii".into());
    }
    if args.double {
        assemble.push("--double".into());
    }
    stages.push(PlanStage {
        name: "assemble".into(),
        what: "the assembly tasks' pieces streamed into the output mesh".into(),
        tasks: None,
        args: with_memory(assemble),
    });
    Ok(stages)
}

/// The solver's options as `solve` arguments (every one, so the plan does not depend on
/// the defaults of the build that runs it).
fn solver_args(solver: &SolverArgs) -> Vec<String> {
    let params = solver.params();
    let degree = match params.degree {
        Degree::Linear => "1",
        Degree::Quadratic => "2",
    };
    let boundary = match params.boundary {
        Boundary::Neumann => "neumann",
        Boundary::Dirichlet => "dirichlet",
        Boundary::Free => "free",
    };
    [
        ("--degree", degree.to_string()),
        ("--point-weight", params.point_weight.to_string()),
        ("--iters", params.iters.to_string()),
        ("--full-depth", params.full_depth.to_string()),
        ("--samples-per-node", params.samples_per_node.to_string()),
        ("--refine-passes", params.refine_passes.to_string()),
        ("--boundary", boundary.to_string()),
    ]
    .into_iter()
    .flat_map(|(name, value)| [name.to_string(), value])
    .collect()
}

/// The normals options as `ingest` arguments (every one, as [`solver_args`]).
fn normals_args(normals: &NormalsArgs) -> Vec<String> {
    let mode = match normals.normals {
        NormalsChoice::Auto => "auto",
        NormalsChoice::Estimate => "estimate",
        NormalsChoice::Keep => "keep",
        NormalsChoice::Reorient => "reorient",
    };
    let mut out = vec![
        "--normals".to_string(),
        mode.to_string(),
        "--normals-k".into(),
        normals.normals_k.to_string(),
        "--confidence".into(),
        normals.confidence.to_string(),
    ];
    for v in &normals.viewpoint {
        // One word, so that a negative coordinate is not read as a flag.
        out.push(format!("--viewpoint={},{},{}", v.x, v.y, v.z));
    }
    out
}

/// The extraction's options as `extract` arguments (the same for its tasks and assembly).
fn extract_args(args: &Args) -> Vec<String> {
    let mut out = Vec::new();
    for (flag, on) in [
        ("--vertex-normals", args.vertex_normals),
        ("--density", args.density),
        ("--colors", args.colors),
    ] {
        if on {
            out.push(flag.to_string());
        }
    }
    let values = [
        ("--trim", args.trim),
        ("--min-island", args.min_island),
        ("--min-component", args.min_component),
    ];
    for (name, value) in values {
        if let Some(v) = value {
            out.extend([name.to_string(), v.to_string()]);
        }
    }
    if let Some(c) = args.chunk_depth {
        out.extend(["--chunk-depth".into(), c.to_string()]);
    }
    out
}
