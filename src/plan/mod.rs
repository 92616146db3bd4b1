//! A job's run as a plan of stages for a cluster scheduler or a workstation: each stage
//! one `octosurf` command, run once or as an array of tasks (`--task K --tasks N`), each
//! stage after the one before has succeeded. `octosurf plan` builds the commands; this
//! module renders them: as plain shell commands with a GNU parallel line per array
//! (`local_script`), or as Slurm batch scripts chained by `--dependency=afterok` (`slurm`).
//!
//! It knows no stage's options: a stage's command is the arguments it is given, with
//! [`TASK`] where the task's number goes.

pub mod slurm;

use std::path::{Path, PathBuf};

/// Where a task's number goes in a stage's arguments.
pub const TASK: &str = "{K}";

/// One step of a plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlanStage {
    /// A short name (`ingest-scan`), for file names and job names.
    pub name: String,
    /// What the stage does, in words, for comments.
    pub what: String,
    /// `Some(n)`: an array of `n` tasks (`TASK` in `args` replaced by 0 … n−1); `None`: one
    /// process.
    pub tasks: Option<u64>,
    /// The command: the program, then its arguments.
    pub args: Vec<String>,
}

impl PlanStage {
    /// The command of task `task` (of a single stage: `task` is ignored).
    pub fn command_of(&self, task: u64) -> Vec<String> {
        self.args
            .iter()
            .map(|a| a.replace(TASK, &task.to_string()))
            .collect()
    }
}

/// A job's stages, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    /// The job directory the stages share (the Slurm scripts go in its `slurm/`).
    pub job: PathBuf,
    /// The stages, each after the one before.
    pub stages: Vec<PlanStage>,
}

impl Plan {
    /// The plan as a shell script for one machine: every command on its own line, in order
    /// (the tasks of an array one after the other), and before each array a commented GNU
    /// parallel line that runs its tasks at once instead.
    pub fn local_script(&self) -> String {
        let mut out = String::from("#!/bin/sh\n# octosurf plan, run on this machine: each line after the one before.\nset -e\n");
        for (i, stage) in self.stages.iter().enumerate() {
            out.push_str(&format!("\n# {}. {}: {}\n", i + 1, stage.name, stage.what));
            match stage.tasks {
                None => out.push_str(&format!("{}\n", shell_line(&stage.args))),
                Some(n) => {
                    let parallel: Vec<String> =
                        stage.args.iter().map(|a| a.replace(TASK, "{}")).collect();
                    out.push_str(&format!(
                        "# or, its {n} tasks at once: parallel --halt now,fail=1 {} ::: {}\n",
                        shell_line(&parallel),
                        (0..n).map(|k| k.to_string()).collect::<Vec<_>>().join(" ")
                    ));
                    for k in 0..n {
                        out.push_str(&format!("{}\n", shell_line(&stage.command_of(k))));
                    }
                }
            }
        }
        out
    }

    /// The folder of the Slurm scripts: `JOB/slurm/`.
    pub fn slurm_dir(&self) -> PathBuf {
        slurm_dir(&self.job)
    }
}

/// `JOB/slurm/`.
pub fn slurm_dir(job: &Path) -> PathBuf {
    job.join("slurm")
}

/// `args` as one shell command line, each argument quoted where it needs it.
pub fn shell_line(args: &[String]) -> String {
    args.iter()
        .map(|a| shell_quote(a))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `text` as one shell word: as it is when it holds only safe characters, else in single
/// quotes (a quote inside written `'\''`).
pub fn shell_quote(text: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "-_./:=,+@%{}".contains(c);
    if !text.is_empty() && text.chars().all(safe) {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        Plan {
            job: PathBuf::from("/j"),
            stages: vec![
                PlanStage {
                    name: "a".into(),
                    what: "first".into(),
                    tasks: Some(2),
                    args: ["octosurf", "x", "--task", TASK, "--tasks", "2"]
                        .map(String::from)
                        .to_vec(),
                },
                PlanStage {
                    name: "b".into(),
                    what: "second".into(),
                    tasks: None,
                    args: ["octosurf", "y", "it's here"].map(String::from).to_vec(),
                },
            ],
        }
    }

    #[test]
    fn the_local_script_has_every_task_in_order_and_a_parallel_line() {
        let text = plan().local_script();
        let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
        assert_eq!(
            lines,
            [
                "set -e",
                "",
                "octosurf x --task 0 --tasks 2",
                "octosurf x --task 1 --tasks 2",
                "",
                r"octosurf y 'it'\''s here'"
            ]
        );
        assert!(text.contains("parallel --halt now,fail=1 octosurf x --task {} --tasks 2 ::: 0 1"));
    }

    #[test]
    fn quoting_keeps_words_whole() {
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(shell_quote("/p/x.ply"), "/p/x.ply");
        assert_eq!(shell_quote("$HOME"), "'$HOME'");
    }
}
