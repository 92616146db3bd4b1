//! The library's reasons in the command line's words: the library names its options by their
//! parameter fields (`depth`, `chunk_depth`, `force`) and its next steps by stage ("ingest
//! points into it first"); this file turns the typed ones into flags (`--depth`,
//! `--chunk-depth`, `--force`) and commands (`octosurf ingest INPUT... --job DIR`). Every
//! error `cli::report` prints goes through [`said`]; a reason without command-line words of
//! its own is printed as the library says it.

use octosurf::error::{ExtractError, IngestError, JobError, StageError};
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
        StageError::Ingest(IngestError::OptionChanged { option, was, now }) => format!(
            "the job was made with {} {was}, not {now}; use --force to start over",
            flag(option)
        ),
        StageError::Ingest(IngestError::InputsChanged { difference }) => {
            format!("{difference}; use --force to start over")
        }
        StageError::Extract(e) => extract_said(e, job),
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
        other => other.to_string(),
    }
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
        let missing = Error::stage("J", JobError::Missing);
        assert!(said(&missing).contains("`octosurf ingest INPUT... --job DIR`"));
        let bare = Error::NoNormals {
            path: "a.xyz".into(),
        };
        assert!(!bare.to_string().contains("--"));
        assert!(said(&bare).contains("use --normals auto or estimate"));
    }
}
