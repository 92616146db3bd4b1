//! The library's error type: every failure names the file and, where it can, the line or the
//! element and index that was wrong, and what was expected.
//!
//! Library code returns `octosurf::Result`; only the binary uses `anyhow`.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in the library, with the context a user can act on.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system error on a file (open, read, write, rename).
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        #[source]
        /// What the operating system said.
        source: std::io::Error,
    },

    /// A text line that does not parse (1-based line number).
    #[error("{}:{line}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// The 1-based line number.
        line: u64,
        /// What was wrong.
        message: String,
    },

    /// An element of a file's body that is wrong or missing, e.g. a truncated vertex list.
    #[error("{}: {element} {index}: {message}", path.display())]
    Element {
        /// The file.
        path: PathBuf,
        /// The kind of element (`vertex`, `face`, `point`, ...).
        element: String,
        /// Its 0-based index.
        index: u64,
        /// What was wrong.
        message: String,
    },

    /// A file whose structure is not what its format requires (bad magic, bad header).
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },

    /// A point cloud without normals where oriented normals are needed and none are to be
    /// estimated.
    #[error(
        "{}: has no normals (nx, ny, nz); ingest needs oriented normals (a normals mode of \
         auto or estimate estimates them)",
        path.display()
    )]
    NoNormals {
        /// The cloud.
        path: PathBuf,
    },

    /// A file extension or format this build cannot read or write.
    #[error("{}: unsupported format: {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is not supported.
        message: String,
    },

    /// An argument or option value that cannot be used.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),

    /// A mesh that an operation cannot accept (e.g. non-manifold input to a halfedge builder).
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),

    /// A job directory that cannot be used as asked (wrong inputs, corrupt manifest).
    #[error("job {}: {message}", path.display())]
    Job {
        /// The job directory.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },

    /// A stage of the job in `path` that cannot run as asked, by stage and reason (in the
    /// library's terms: callers with their own option names, such as the command line, match
    /// on `error` to word it their way).
    #[error("job {}: {error}", path.display())]
    Stage {
        /// The job directory.
        path: PathBuf,
        /// The stage's reason.
        error: StageError,
    },
}

/// Why a stage of a job cannot run as asked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StageError {
    /// The job directory's own reasons.
    #[error(transparent)]
    Job(#[from] JobError),
    /// The ingest's reasons.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// The solve's reasons.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// The extraction's reasons.
    #[error(transparent)]
    Extract(#[from] ExtractError),
}

/// Why a job directory cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum JobError {
    /// The folder does not exist (nothing was ingested into it).
    #[error("no such job directory (ingest points into it first)")]
    Missing,
}

/// Why an ingest cannot continue the job as asked. Options are named by their field in the
/// library's parameters (`depth`, `confidence`, `force`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IngestError {
    /// The job was made with another value of an option.
    #[error("the job was made with {option} {was}, not {now}; ingest with force to start over")]
    OptionChanged {
        /// The option's field name (`depth`, `confidence`).
        option: &'static str,
        /// Its value in the job.
        was: String,
        /// The value asked for now.
        now: String,
    },
    /// The job was made from other inputs (their number, names or contents).
    #[error("{difference}; ingest with force to start over")]
    InputsChanged {
        /// What differs.
        difference: String,
    },
    /// A task of the ingest's arrays found the job, or one of its task files (`file`, in
    /// the job), made with another value of an option. A task never removes the other
    /// tasks' files: starting over is an ingest with force, not as a task.
    #[error(
        "{} made with {option} {was}, not {now}; ingest with force, not as a task, to start \
         over",
        file.as_ref().map_or("the job was".to_string(), |f| format!("{f} was"))
    )]
    TaskOptionChanged {
        /// The task file, relative to the job (`None`: the job's manifest).
        file: Option<String>,
        /// The option's field name (`depth`, `confidence`).
        option: &'static str,
        /// Its value in the job or the file.
        was: String,
        /// The value asked for now.
        now: String,
    },
    /// A task of the ingest's arrays, or the finish, found the job or the tasks' files at
    /// odds with the inputs or with each other (`reason`); starting over is an ingest with
    /// force, not as a task.
    #[error("{reason}; ingest with force, not as a task, to start over")]
    TaskConflict {
        /// What is at odds, naming the file.
        reason: String,
    },
    /// A step that needs every input scanned (the spill tasks, the finish) found scan task
    /// files missing.
    #[error("{step}: {}; run those scan tasks first", missing_files(files))]
    ScansMissing {
        /// The step refused (`the spill tasks need every input scanned`).
        step: String,
        /// Each missing file, relative to the job, with the task that makes it.
        files: Vec<String>,
    },
    /// The finish found spill task files (runs) missing.
    #[error("{step}: {}; run those spill tasks first", missing_files(files))]
    RunsMissing {
        /// The step refused (`the ingest cannot finish`).
        step: String,
        /// Each missing file, relative to the job, with the task that makes it.
        files: Vec<String>,
    },
    /// The merge tasks found no spill task's runs (no spill task has run).
    #[error(
        "the merge tasks need the spill tasks' runs, and no spill task has run; run the spill \
         tasks first"
    )]
    NoSpill,
    /// A step that needs every merge task's part (the closure tasks, the finish) found parts
    /// missing.
    #[error("{step}: {}; run those merge tasks first", missing_files(files))]
    PartsMissing {
        /// The step refused (`the closure tasks need every merge task's part`).
        step: String,
        /// Each missing file, relative to the job, with the task that makes it.
        files: Vec<String>,
    },
    /// The finish found closure task records missing.
    #[error("{step}: {}; run those closure tasks first", missing_files(files))]
    ClosuresMissing {
        /// The step refused (`the ingest cannot finish`).
        step: String,
        /// Each missing file, relative to the job, with the task that makes it.
        files: Vec<String>,
    },
    /// A merge or closure task run as one of another number of tasks than the files of its
    /// array already there were made by.
    #[error(
        "the {phase} tasks' files were made by {was} tasks, not {now}: run the {phase} tasks \
         as {was} tasks, or ingest with force, not as a task, to start over"
    )]
    TaskFilesOfOtherCount {
        /// The array (`merge`, `closure`).
        phase: &'static str,
        /// The number of tasks the files there were made by.
        was: u64,
        /// The number of tasks asked for now.
        now: u64,
    },
    /// The files of a merge or closure array were made by several numbers of tasks.
    #[error(
        "work/tasks holds {phase} tasks' files of {} numbers of tasks ({}); ingest with \
         force, not as a task, to start over",
        counts.len(),
        counts_in_words(counts)
    )]
    TaskFilesOfSeveralCounts {
        /// The array (`merge`, `closure`).
        phase: &'static str,
        /// The numbers of tasks found, ascending.
        counts: Vec<u64>,
    },
    /// A spill task run as one of another number of tasks than the first spill task dealt
    /// the pieces to.
    #[error(
        "the spill's pieces were dealt to {was} tasks, not {now}: run the spill tasks as {was} \
         tasks, or ingest with force, not as a task, to start over"
    )]
    PiecesDealtOtherwise {
        /// The number of tasks the pieces were dealt to.
        was: u64,
        /// The number of tasks asked for now.
        now: u64,
    },
}

/// Why a solve cannot run as asked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The slab tasks' files in `folder` cannot be assembled as they are (`reason`: files of
    /// several numbers of tasks, or the coarse levels missing or made otherwise).
    #[error(
        "{reason}: run the solve's slab tasks, every task of one number of tasks, with these \
         options, or remove {} to solve in one process",
        folder.display()
    )]
    SlabsUnusable {
        /// What is wrong with them.
        reason: String,
        /// The slab tasks' folder.
        folder: PathBuf,
    },
    /// Some of the slab tasks have not saved their slab.
    #[error(
        "{} of the {tasks} slab tasks have not finished; missing {}: run those slab tasks (of \
         {tasks}), then this again",
        missing.len(),
        missing.join(", ")
    )]
    SlabsMissing {
        /// The number of slab tasks.
        tasks: u32,
        /// The missing slab files.
        missing: Vec<String>,
    },
}

/// Why an extraction cannot run as asked.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExtractError {
    /// The job has no solve state (or one this build cannot read).
    #[error("the job has no finished solve; solve it first")]
    NotSolved,
    /// The solve stopped before its last level.
    #[error("the solve is not finished ({done} of {levels} levels); solve it again to finish")]
    SolveUnfinished {
        /// Levels solved.
        done: u8,
        /// Levels in all.
        levels: usize,
    },
    /// A finished solve whose state has no iso-value (a damaged state).
    #[error("the solve state has no iso-value; solve it again")]
    NoIsoValue,
    /// A chunk depth deeper than the octree.
    #[error(
        "chunk depth {asked}: chunks can be at most as deep as the job's octree ({max}); \
         leave it unset for chunks sized to the tree"
    )]
    ChunkDepthTooDeep {
        /// The depth asked for.
        asked: u8,
        /// The octree's depth.
        max: u8,
    },
    /// Component tasks asked for without trimming or component removal.
    #[error(
        "there are no component tasks without a density threshold or a minimum component \
         above 0"
    )]
    NoComponentTasks,
    /// Colours asked of points that have none.
    #[error("the job's points have no colours (none of its inputs had red/green/blue)")]
    NoColours,
    /// Float coordinates cannot keep a vertex apart from the vertices it shares triangles
    /// with (`dmc::precision`): coordinates too large for floats at this depth.
    #[error(
        "float coordinates cannot keep output vertex {vertex} (at {position:?}) apart from the \
         vertices it shares triangles with; write double coordinates"
    )]
    FloatsCollide {
        /// The output index of the vertex.
        vertex: u64,
        /// Its position.
        position: [f64; 3],
    },
    /// A task found the files of other tasks made with other extraction options.
    #[error(
        "its {what} in {} were made with other options (chunk_depth, normals, density, \
         colors, trim, or another solve); a task does not remove them while other tasks may \
         use them: run the tasks with the same options, or the extraction alone (no task) to \
         start over",
        folder.display()
    )]
    MadeOtherwise {
        /// What was found (`chunks`, `component files`).
        what: String,
        /// The folder holding them.
        folder: PathBuf,
    },
    /// Chunks this deep would be too many files for the tree (see
    /// `dmc::chunk_count_limit`).
    #[error(
        "chunk depth {asked} makes at least {chunks} chunks (a file each) for this octree, \
         more than the {limit} allowed; {}",
        deepest_hint(*deepest)
    )]
    TooManyChunks {
        /// The depth asked for.
        asked: u8,
        /// The chunks it makes, at least (the nodes of its level when they alone are too many).
        chunks: u64,
        /// The most chunks allowed for this tree.
        limit: u64,
        /// The deepest chunk depth within the limit.
        deepest: u8,
    },
    /// An assembly task's piece that cannot be read (`reason`).
    #[error(
        "{reason}; run assembly task {task} of {tasks} with the same options again, or remove \
         {} to assemble in one process",
        folder.display()
    )]
    PieceUnreadable {
        /// Why it cannot be read, naming the file.
        reason: String,
        /// The task that makes it.
        task: u64,
        /// Of how many tasks.
        tasks: u64,
        /// The assembly pieces' folder.
        folder: PathBuf,
    },
    /// Some of the assembly tasks of this output have not saved their piece.
    #[error(
        "{} of the {tasks} assembly tasks have not finished; missing {}: run those assembly \
         tasks (of {tasks}, with the same options), then this again, or remove {} to assemble \
         in one process",
        missing.len(),
        missing.join(", "),
        folder.display()
    )]
    PiecesMissing {
        /// The number of assembly tasks.
        tasks: u64,
        /// The missing piece files.
        missing: Vec<String>,
        /// The assembly pieces' folder.
        folder: PathBuf,
    },
}

/// What a too-deep chunk depth should be instead.
fn deepest_hint(deepest: u8) -> String {
    format!("ask for a chunk depth of at most {deepest}, or leave it unset for chunks sized to the tree")
}

/// Task files that are missing, in words: `1 task file is missing: A` or `2 task files are
/// missing: A, B` (the stage errors' and their front ends' words).
pub fn missing_files(files: &[String]) -> String {
    match files {
        [one] => format!("1 task file is missing: {one}"),
        _ => format!(
            "{} task files are missing: {}",
            files.len(),
            files.join(", ")
        ),
    }
}

/// Numbers of tasks in words: `2 and 4`.
pub fn counts_in_words(counts: &[u64]) -> String {
    let words: Vec<String> = counts.iter().map(u64::to_string).collect();
    words.join(" and ")
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// A syntax error at a 1-based `line` of `path`.
    pub fn syntax(path: impl AsRef<Path>, line: u64, message: impl Into<String>) -> Self {
        Error::Syntax {
            path: path.as_ref().to_path_buf(),
            line,
            message: message.into(),
        }
    }

    /// An error in element `index` of the element kind `element` in `path`.
    pub fn element(
        path: impl AsRef<Path>,
        element: impl Into<String>,
        index: u64,
        message: impl Into<String>,
    ) -> Self {
        Error::Element {
            path: path.as_ref().to_path_buf(),
            element: element.into(),
            index,
            message: message.into(),
        }
    }

    /// A structural error in `path`.
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// An unsupported format or feature in `path`.
    pub fn unsupported(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Unsupported {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// A stage error of the job in `path`.
    pub fn stage(path: impl AsRef<Path>, error: impl Into<StageError>) -> Self {
        Error::Stage {
            path: path.as_ref().to_path_buf(),
            error: error.into(),
        }
    }

    /// The extraction's reason, when this is one.
    pub fn extract_error(&self) -> Option<&ExtractError> {
        match self {
            Error::Stage {
                error: StageError::Extract(e),
                ..
            } => Some(e),
            _ => None,
        }
    }

    /// True when this is an `Io` error whose kind is `BrokenPipe` (not worth reporting).
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::BrokenPipe)
    }
}
