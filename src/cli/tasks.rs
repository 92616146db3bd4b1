//! `--task K --tasks N`: the one pair of options that makes a run of `ingest`, `solve` or
//! `extract` one task of a cluster array job on a shared job directory (flattened into each
//! of those verbs' arguments; `plan`'s own `--tasks` is how many tasks it writes per stage).

/// Which task of an array job a run is: both options or neither.
#[derive(Debug, clap::Args)]
pub struct TaskArgs {
    /// Run task K of N of this stage only: the stage's units at positions K modulo N (which
    /// they are: see this verb's --help). Tasks may run at once and in any order, each writing
    /// only its own files; a last run without --task finishes the stage, refusing, naming
    /// them, while some task's files are missing.
    #[arg(long, value_name = "K", requires = "tasks", value_parser = super::values::whole(0, u64::MAX), help_heading = "Cluster")]
    pub task: Option<u64>,
    /// With --task: the number of tasks N (at least 1).
    #[arg(long, value_name = "N", requires = "task", value_parser = super::values::whole(1, u64::MAX), help_heading = "Cluster")]
    pub tasks: Option<u64>,
}

impl TaskArgs {
    /// `Some((K, N))` when this run is a task.
    ///
    /// # Errors
    /// When K is not below N.
    pub fn pair(&self) -> anyhow::Result<Option<(u64, u64)>> {
        match (self.task, self.tasks) {
            (Some(task), Some(tasks)) if task >= tasks => {
                anyhow::bail!("--task {task} --tasks {tasks}: K must be below N")
            }
            (Some(task), Some(tasks)) => Ok(Some((task, tasks))),
            _ => Ok(None),
        }
    }
}
