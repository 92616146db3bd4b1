//! The library's reasons in the command line's words: the library names its options by their
//! parameter fields (`depth`, `chunk_depth`, `force`) and its next steps by stage ("ingest
//! points into it first"); this file turns the typed ones into flags (`--depth`,
//! `--chunk-depth`, `--force`) and commands (`octosurf ingest INPUT... --job DIR`). Every
//! error `cli::report` prints goes through [`said`]; a reason without command-line words of
//! its own is printed as the library says it.

use octosurf::error::{
    counts_in_words, missing_files, ExtractError, IngestError, JobError, SolveError, StageError,
};
use octosurf::Error;

/// The flag of a library option field: `chunk_depth` is `--chunk-depth`.
pub fn flag(field: &str) -> String {
    format!("--{}", field.replace('_', "-"))
}

/// How the command line says `error` (without its causes).
pub fn said(error: &Error) -> String {
    match error {
        Error::Stage { path, error } => {
            format!("job {}: {}", path.display(), stage_said(error, path))
        }
        Error::NoNormals { path } => format!(
            "{}: has no normals (nx, ny, nz); ingest needs oriented normals (use --normals \
             auto or estimate to estimate them)",
            path.display()
        ),
        other => other.to_string(),
    }
}

/// How the command line says a stage's reason about the job in `job`.
fn stage_said(error: &StageError, job: &std::path::Path) -> String {
    match error {
        StageError::Job(JobError::Missing) => {
            "no such job directory (make one with `octosurf ingest INPUT... --job DIR`)".into()
        }
        StageError::Ingest(e) => ingest_said(e, job),
        StageError::Solve(e) => solve_said(e, job),
        StageError::Extract(e) => extract_said(e, job),
    }
}

/// What starts an ingest over when tasks ran: `--force` in one process.
const TASKS_START_OVER: &str = "start over with --force (without --task)";

/// How the command line says an ingest's reason.
fn ingest_said(error: &IngestError, job: &std::path::Path) -> String {
    let run_tasks = |step: &str, files: &[String], scan: &str| {
        format!(
            "{step}: {}; run those tasks (`octosurf ingest ... --job {} --task K --tasks \
             N{scan}`) first",
            missing_files(files),
            job.display()
        )
    };
    match error {
        IngestError::OptionChanged { option, was, now } => format!(
            "the job was made with {} {was}, not {now}; use --force to start over",
            flag(option)
        ),
        IngestError::InputsChanged { difference } => {
            format!("{difference}; use --force to start over")
        }
        IngestError::TaskOptionChanged {
            file,
            option,
            was,
            now,
        } => format!(
            "{} made with {} {was}, not {now}; {TASKS_START_OVER}",
            file.as_ref()
                .map_or("the job was".to_string(), |f| format!("{f} was")),
            flag(option)
        ),
        IngestError::TaskConflict { reason } => format!("{reason}; {TASKS_START_OVER}"),
        IngestError::ScansMissing { step, files } => run_tasks(step, files, " --scan-tasks"),
        IngestError::RunsMissing { step, files } => run_tasks(step, files, ""),
        IngestError::NoSpill => format!(
            "the merge tasks need the spill tasks' runs, and no spill task has run; run them \
             (`octosurf ingest ... --job {} --task K --tasks N`) first",
            job.display()
        ),
        IngestError::PartsMissing { step, files } => run_tasks(step, files, " --merge-tasks"),
        IngestError::ClosuresMissing { step, files } => run_tasks(step, files, " --closure-tasks"),
        IngestError::TaskFilesOfOtherCount { phase, was, now } => format!(
            "the {phase} tasks' files were made with --tasks {was}, not {now}: run the {phase} \
             tasks with --tasks {was}, or {TASKS_START_OVER}"
        ),
        IngestError::TaskFilesOfSeveralCounts { phase, counts } => format!(
            "work/tasks holds {phase} tasks' files of --tasks {}; {TASKS_START_OVER}",
            counts_in_words(counts)
        ),
        IngestError::PiecesDealtOtherwise { was, now } => format!(
            "the spill's pieces were dealt to --tasks {was}, not {now}: run the spill tasks \
             with --tasks {was}, or {TASKS_START_OVER}"
        ),
    }
}

/// How the command line says a solve's reason.
fn solve_said(error: &SolveError, job: &std::path::Path) -> String {
    match error {
        SolveError::SlabsUnusable { reason, folder } => format!(
            "{reason}: run `octosurf solve --job {} --task K --tasks N` for every K with these \
             options, or remove {} to solve in one process",
            job.display(),
            folder.display()
        ),
        SolveError::SlabsMissing { tasks, missing } => format!(
            "{} of the {tasks} slab tasks have not finished; missing {}: run `octosurf solve \
             --job {} --task K --tasks {tasks}` for them, then this again",
            missing.len(),
            missing.join(", "),
            job.display()
        ),
    }
}

/// How the command line says an extraction's reason.
fn extract_said(error: &ExtractError, job: &std::path::Path) -> String {
    match error {
        ExtractError::ChunkDepthTooDeep { asked, max } => format!(
            "--chunk-depth {asked}: chunks can be at most as deep as the job's octree ({max}); \
             leave it out for chunks sized to the tree"
        ),
        ExtractError::TooManyChunks {
            asked,
            chunks,
            limit,
            deepest,
        } => format!(
            "--chunk-depth {asked}: at least {chunks} chunks (a file each) for this octree, \
             more than the {limit} allowed; give --chunk-depth {deepest} or less, or leave it \
             out for chunks sized to the tree"
        ),
        ExtractError::NoComponentTasks => "--component-tasks: there are no component tasks \
             without --trim or --min-component above 0"
            .into(),
        ExtractError::NotSolved | ExtractError::SolveUnfinished { .. } => {
            format!("{error}: run `octosurf solve --job {}`", job.display())
        }
        ExtractError::MadeOtherwise { what, folder } => format!(
            "its {what} in {} were made with other options (--chunk-depth, --vertex-normals, \
             --density, --colors, --trim, or another solve); a task does not remove them \
             while other tasks may use them: run the tasks with the same options, or \
             `octosurf extract --job {} -o OUT` alone to start over",
            folder.display(),
            job.display()
        ),
        ExtractError::FloatsCollide { .. } => format!("{error}: give --double"),
        ExtractError::PieceUnreadable {
            reason,
            task,
            tasks,
            folder,
        } => format!(
            "{reason}; run `{}` with the same options again, or remove {} to assemble in one \
             process",
            assembly_task(job, task, *tasks),
            folder.display()
        ),
        ExtractError::PiecesMissing {
            tasks,
            missing,
            folder,
        } => format!(
            "{} of the {tasks} assembly tasks have not finished; missing {}: run `{}` (with the \
             same options) for each of them, then this again, or remove {} to assemble in one \
             process",
            missing.len(),
            missing.join(", "),
            assembly_task(job, "K", *tasks),
            folder.display()
        ),
        other => other.to_string(),
    }
}

/// The command that makes assembly piece `task` of `tasks` of job `job`.
fn assembly_task(job: &std::path::Path, task: impl std::fmt::Display, tasks: u64) -> String {
    format!(
        "octosurf extract --job {} --task {task} --tasks {tasks} --assembly-tasks",
        job.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The library's reasons name fields; the command line's name flags and commands.
    #[test]
    fn typed_reasons_are_said_with_flags_and_the_library_says_none() {
        assert_eq!(flag("samples_per_node"), "--samples-per-node");
        let changed = Error::stage(
            "J",
            IngestError::OptionChanged {
                option: "depth",
                was: "8".into(),
                now: "9".into(),
            },
        );
        assert!(!changed.to_string().contains("--"), "{changed}");
        assert_eq!(
            said(&changed),
            "job J: the job was made with --depth 8, not 9; use --force to start over"
        );
        let deep = Error::stage(
            "J",
            ExtractError::TooManyChunks {
                asked: 9,
                chunks: 300_000,
                limit: 65_536,
                deepest: 6,
            },
        );
        assert!(!deep.to_string().contains("--"), "{deep}");
        assert!(said(&deep).contains("--chunk-depth 9: at least 300000 chunks"));
        assert!(said(&deep).contains("--chunk-depth 6 or less"));
        let scans = Error::stage(
            "J",
            IngestError::ScansMissing {
                step: "the ingest cannot finish".into(),
                files: vec!["work/tasks/scan-000001.bin (scan task 1 of 2)".into()],
            },
        );
        assert_eq!(
            scans.to_string(),
            "job J: the ingest cannot finish: 1 task file is missing: work/tasks/scan-000001.bin \
             (scan task 1 of 2); run those scan tasks first"
        );
        assert!(said(&scans).ends_with(
            "; run those tasks (`octosurf ingest ... --job J --task K --tasks N --scan-tasks`) first"
        ));
        let confidence = Error::stage(
            "J",
            IngestError::TaskOptionChanged {
                file: Some("work/tasks/scan-000000.bin".into()),
                option: "confidence",
                was: "none".into(),
                now: "0.5".into(),
            },
        );
        assert!(!confidence.to_string().contains("--"), "{confidence}");
        assert_eq!(
            said(&confidence),
            "job J: work/tasks/scan-000000.bin was made with --confidence none, not 0.5; start \
             over with --force (without --task)"
        );
        let slabs = Error::stage(
            "J",
            SolveError::SlabsMissing {
                tasks: 4,
                missing: vec!["J/solve/slabs/slab-3-of-4.bin".into()],
            },
        );
        assert!(!slabs.to_string().contains("--"), "{slabs}");
        assert!(said(&slabs).contains("run `octosurf solve --job J --task K --tasks 4` for them"));
        let pieces = Error::stage(
            "J",
            ExtractError::PiecesMissing {
                tasks: 3,
                missing: vec!["J/extract/pieces/piece-0-of-3.bin".into()],
                folder: "J/extract/pieces".into(),
            },
        );
        assert!(!pieces.to_string().contains("--"), "{pieces}");
        assert!(said(&pieces)
            .contains("run `octosurf extract --job J --task K --tasks 3 --assembly-tasks`"));
        let missing = Error::stage("J", JobError::Missing);
        assert!(said(&missing).contains("`octosurf ingest INPUT... --job DIR`"));
        let bare = Error::NoNormals {
            path: "a.xyz".into(),
        };
        assert!(!bare.to_string().contains("--"));
        assert!(said(&bare).contains("use --normals auto or estimate"));
    }
}
